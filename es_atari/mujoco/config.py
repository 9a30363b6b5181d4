"""The MuJoCo kind's config schema (paper §4.1; values: conf/env/mujoco.yaml,
conf/policy/mlp.yaml, conf/es/mujoco.yaml); the groups every kind shares are
es_atari/core/config.py's."""

from __future__ import annotations

from dataclasses import dataclass, field

from omegaconf import MISSING

from es_atari.core.config import ESCoreConfig

MUJOCO = "mujoco"  # env.kind of a MuJoCo run


@dataclass
class MujocoEnvConfig:
    kind: str = MUJOCO  # saved in config.yaml: how the analysis tells a MuJoCo run
    max_episode_steps: int | None = None  # None: the env's own limit (1000 for all six)
    clip_actions: bool = MISSING


@dataclass
class MLPPolicyConfig:
    name: str = MISSING
    hidden: list[int] = field(default_factory=lambda: [64, 64])
    ac_bins: str | None = None  # None: the task's own (es_atari/mujoco/tasks.py TASKS)
    ac_noise_std: float = MISSING


@dataclass
class MujocoESConfig(ESCoreConfig):
    # population: the most training episodes one batch may hold
    episodes_per_batch: int = MISSING  # a batch ends once it has at least this many episodes
    timesteps_per_batch: int = MISSING  # ... and at least this many training timesteps
    wave_episodes: int = MISSING  # a batch is a whole number of these episodes
    calc_obstat_prob: float = MISSING
    # subtracted from every step's reward of training rollouts only (ARS's `shift`, Mania et al.
    # 2018 §4.2: Humanoid's survival bonus, 5); evaluation scores the task's own reward
    reward_shift: float = 0.0


# group -> (its option in conf/<group>/, its schema), registered as schema/<group>/<option>
SCHEMAS: dict[str, tuple[str, type]] = {
    "env": ("mujoco", MujocoEnvConfig),
    "policy": ("mlp", MLPPolicyConfig),
    "es": ("mujoco", MujocoESConfig),
}
