"""es-atari: evolution strategies on Atari (Salimans et al. 2017, arXiv:1703.03864).

Layers, one module each (follow one generation through them in this order):
    train.py       the driver's loop, Algorithm 2 top to bottom: ask, evaluate, tell, log
    generation.py  one generation's results; the Kind protocol (what Atari or MuJoCo supplies)
    atari_train.py the Atari kind: a generation's tasks, the VBN reference batch
    strategy.py    the ES core (numpy only): ask / tell, ranks, gradient, Adam, episode cap
    backends/      serial, process-pool and Ray transports: tasks out, scalars back, never
                   theta; recovery.py: a worker that dies is replaced and caught up
    replica_core.py what every replica holds: theta, Adam state, the noise table, tell
    replica.py     one Atari replica of Algorithm 2: emulator and policy, plays a task
    rollout.py     the one episode loop, and the random play behind the VBN batch
    policy.py      the A3C FF network with virtual batch norm; flat float32 theta in and out
    kernels.py     the per-step forward, incremental, in numba
    atari.py       the emulator and Mnih-style preprocessing; the no-op draw
    noise.py       the shared Gaussian noise table
    streams.py     every random stream of a run, by purpose
    threads.py     one thread per process
    rundir.py      the run directory's lifecycle: new, resumed, refused; status; signals
    runlog.py      the run directory's files and the progress.csv schema
    checkpoint.py  checkpoints and what a resume may change
    config.py      the config schema, and old run configs migrated on load
    validation.py  every range and cross-field rule, checked before any work
    games.py       paper game names <-> ALE ids
    evaluate.py    the Table 2 evaluation (python -m es_atari.evaluate)
    snapshot.py    which theta an evaluation plays (final or a checkpoint), where it writes
    video.py       GIF and MP4 of an evaluation episode, the running score drawn on
    progress.py    share of the budget done and the time left, for the terminal lines
    tensorboard.py optional live curves: each progress.csv row as TensorBoard scalars
    sweep.py       a sweep's jobs and their state (python -m es_atari.sweep)
    bench.py       the throughput benchmark (python -m es_atari.bench)

MuJoCo (Table 1), the same loop with another `Kind` (docs/mujoco.md):
    mujoco_train.py   the MuJoCo kind: the batch in fixed waves, the observation statistics
    mujoco_replica.py one MuJoCo replica, and the evaluation worker
    mlp.py            the 64-64 tanh MLP on a flat theta
    obstat.py         exact running observation statistics
    mujoco.py         the six -v5 tasks, the env wrapper, the episode runner
    bench_mujoco.py   training's steps/s beside bare env.step (python -m es_atari.bench_mujoco)
"""

from es_atari.core.threads import default_single_threaded

default_single_threaded()  # before numpy loads, in every process that imports the package

import es_atari.kinds  # noqa: E402, F401  (registers the kinds by name; imports none of them)

__version__ = "0.1.0"
