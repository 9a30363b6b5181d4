"""es-atari: evolution strategies on Atari (Salimans et al. 2017, arXiv:1703.03864).

Layers, one module each (follow one generation through them in this order):
    games.py       paper game names <-> ALE ids
    atari.py       the emulator and Mnih-style preprocessing
    policy.py      the A3C FF network with virtual batch norm; flat float32 theta in and out
    kernels.py     the per-step forward, incremental, in numba
    noise.py       the shared Gaussian noise table
    strategy.py    the ES core (numpy only): ask / tell, ranks, gradient, Adam
    replica.py     one replica of Algorithm 2: theta, optimizer state, env, rollouts
    backends/      serial and process-pool transports; they move scalars only
    train.py       the generation loop: thin glue
    runlog.py      the run directory files and the progress.csv schema
    checkpoint.py  checkpoints and what a resume may change
    evaluate.py    the Table 2 evaluation (python -m es_atari.evaluate)
    sweep.py       a sweep's jobs and their state (python -m es_atari.sweep)
    bench.py       the throughput benchmark (python -m es_atari.bench)
"""

__version__ = "0.1.0"
