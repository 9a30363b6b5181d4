"""One classic-control episode: gymnasium's env, the MLP's action, and the observations it
records for the running statistics.

The MLP (es_atari/blocks/mlp.py) gives `ac_dim` outputs: a discrete task plays their argmax,
a continuous one the outputs themselves, clipped to the action bounds (as gymnasium's Pendulum
clips its torque). Draws from the rollout's stream, in this order: whether it records
observations (only when record_prob > 0), the env seed, then ac_dim normals per step when
action_noise > 0; so (theta, normalisation, stream) give one episode, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium
import numpy as np

from es_atari.blocks.mlp import MLP
from es_atari.blocks.obstat import ObNorm, ObStat
from es_atari.classic.tasks import ClassicTask
from es_atari.core.config import Config, PlayConfig


def make_policy(task: ClassicTask, hidden: tuple[int, ...]) -> MLP:
    """The task's MLP, from the task table's sizes (no env is made)."""
    if task.actions is None:
        return MLP.for_env(task.ob_dim, np.array(task.ac_low), np.array(task.ac_high), None, hidden)
    ones = np.ones(task.actions)  # unused bounds: the outputs are scores, the action their argmax
    return MLP.for_env(task.ob_dim, -ones, ones, None, hidden)


def policy_for(config: Config | PlayConfig, task: ClassicTask) -> MLP:
    """The run's MLP for `task`: its hidden sizes from the config."""
    return make_policy(task, tuple(config.policy.hidden))


def make_env(task: ClassicTask, max_episode_steps: int | None) -> gymnasium.Env:
    return gymnasium.make(task.env_id, max_episode_steps=max_episode_steps or None)


@dataclass(frozen=True)
class EpisodeResult:
    ret: float
    steps: int
    truncated: bool  # ended by the step limit, not by the task
    obstat: ObStat | None  # the observations' increments, if this episode recorded


def run_episode(
    env: gymnasium.Env,
    task: ClassicTask,
    policy: MLP,
    theta: np.ndarray,
    norm: ObNorm,
    rng: np.random.Generator,
    *,
    action_noise: float = 0.0,
    step_cap: int | None = None,
    record_prob: float = 0.0,
    seed: int | None = None,
) -> EpisodeResult:
    """Play one episode of `policy` at `theta` (the module docstring says what it draws)."""
    record = record_prob > 0 and bool(rng.random() < record_prob)
    env_seed = int(rng.integers(2**31)) if seed is None else int(seed)
    act = policy.forward(policy.unflatten(theta), norm)
    ob, _ = env.reset(seed=env_seed)
    seen: list[np.ndarray] = []
    ret, steps, terminated, truncated = 0.0, 0, False, False
    while not (terminated or truncated):
        ob = np.asarray(ob, dtype=np.float64)
        if record:
            seen.append(ob)
        out = act.float64(ob)
        if action_noise > 0:
            out += action_noise * rng.standard_normal(out.shape)
        if task.actions is None:
            action = np.clip(out, task.ac_low, task.ac_high).astype(np.float32)
        else:
            action = int(np.argmax(out))
        ob, reward, terminated, truncated, _ = env.step(action)
        ret += float(reward)
        steps += 1
        if step_cap is not None and steps >= step_cap and not terminated:
            truncated = True
    increments = ObStat.from_observations(np.stack(seen)) if record else None
    return EpisodeResult(ret, steps, truncated and not terminated, increments)
