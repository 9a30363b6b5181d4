"""Every random draw of a run, named by its purpose.

Each stream is a numpy Generator seeded with SeedSequence([seed, stream, *keys]), so a draw
depends on the config's seed, its purpose and (where given) the generation only: never on the
number of workers, on which worker ran which episode, or on where a run was stopped and resumed.
There is no random state to checkpoint.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Stream(IntEnum):
    NOISE_INDICES = 0  # per generation: each antithetic pair's noise-table slice (strategy.ask)
    REFERENCE_BATCH = 1  # random play for the VBN reference batch
    NOOPS = 2  # per generation: the no-op count at reset of every training episode
    EVALUATION = 3  # the Table 2 evaluation's no-op counts (MuJoCo: each episode's env seed)
    # Per generation and task, a MuJoCo rollout's draws in es_atari/mujoco/env.py run_episode's
    # order:
    # whether it records observation statistics (p = es.calc_obstat_prob, the reference's
    # calc_obstat_prob 0.01), its env seed, then its action noise.
    ROLLOUT = 4


def generator(seed: int, stream: Stream, *keys: int) -> np.random.Generator:
    return np.random.default_rng([seed, int(stream), *keys])
