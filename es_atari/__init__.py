"""es-atari: evolution strategies on Atari and MuJoCo (Salimans et al. 2017, arXiv:1703.03864).

Four layers, and a module's folder says what it may import:

    core/     Algorithm 2 for any environment, importing no kind: the loop (loop.py: ask,
              evaluate, tell, log), the ES strategy (strategy.py), the Kind protocol and its
              registry (kinds.py), replicas (replica.py), the backends that move tasks and
              scalars (backends/), the noise table, the run directory and checkpoints, the
              config schema and rules every kind shares, the evaluation of a theta, videos
    blocks/   what any kind may import and no kind owns: the paper's MLP, the exact observation
              statistics, and the Kind methods of a kind whose state is those statistics
    atari/    the Atari kind: games, ALE preprocessing, the A3C FF network with VBN, its
              replica, the Table 2 evaluation protocol (kind.py is its Kind)
    mujoco/   the MuJoCo kind: Table 1's tasks and Humanoid, the reference's batch rule, its
              replica and evaluation (kind.py is its Kind)
    ...       every other kind: a package of the same shape and one line in kinds.py
              (README.md, "Adding a kind")

kinds.py registers the kinds by name; the tools sit on top: __main__.py (training and sweeps),
evaluate.py, sweep.py, bench.py, bench_mujoco.py.
"""

from es_atari.core.threads import default_single_threaded

default_single_threaded()  # before numpy loads, in every process that imports the package

import es_atari.kinds  # noqa: E402, F401  (registers the kinds by name; imports none of them)

__version__ = "0.1.0"
