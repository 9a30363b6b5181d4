"""Episodes: the one loop in which a frozen policy plays an AtariEnv, and the random play behind
the VBN reference batch."""

from __future__ import annotations

import numpy as np

from es_atari.atari.env import AtariEnv, noop_counts
from es_atari.atari.policy import FrozenPolicy, TorchFrozenPolicy
from es_atari.core.generation import Episode


def run_episode(
    env: AtariEnv,
    policy: FrozenPolicy | TorchFrozenPolicy,
    noops: int,
    step_cap: int,
    screens: list[np.ndarray] | None = None,
    max_screens: int = 0,
) -> Episode:
    """Play greedily from a reset with `noops` no-ops until game over, the environment's frame
    cap or `step_cap` agent steps. With `screens`, the RGB screen before each of the first
    `max_screens` steps is appended to it (for a video)."""
    obs = env.reset(noops)
    done = env.terminated or env.truncated
    while not done and env.episode_steps < step_cap:
        if screens is not None and len(screens) < max_screens:
            screens.append(env.ale.getScreenRGB().copy())
        obs, _, done = env.step(policy.act(obs))
    return Episode(env.episode_return, env.episode_steps, env.episode_frames, not env.terminated)


def collect_reference_batch(
    env: AtariEnv, size: int, keep_prob: float, rng: np.random.Generator, noop_max: int
) -> tuple[np.ndarray, int]:
    """`size` observations from uniformly random play, each step kept with probability
    `keep_prob` (the reference code keeps 1%, so the batch spans many game situations).
    Returns the (size, 4, 84, 84) uint8 batch and the frames emulated to collect it."""
    batch: list[np.ndarray] = []
    frames = 0
    while len(batch) < size:
        obs = env.reset(int(noop_counts(rng, 1, noop_max)[0]))
        done = False
        while not done and len(batch) < size:
            obs, _, done = env.step(int(rng.integers(env.n_actions)))
            if rng.random() < keep_prob:
                batch.append(obs.copy())
        frames += env.episode_frames
    return np.stack(batch), frames
