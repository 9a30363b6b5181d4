"""The Atari kind's config schema (Hydra structured configs): conf/env/atari.yaml,
conf/policy/a3c_ff.yaml and conf/es/openai.yaml are typed by these; the groups
every kind shares are es_atari/core/config.py's."""

from __future__ import annotations

from dataclasses import dataclass

from omegaconf import MISSING

from es_atari.core.config import ESCoreConfig

# How a generation's episodes start (the training loop's choice, not the ES core's): a no-op
# draw per member, or one per antithetic pair.
PAIR_STARTS = ("independent", "shared")


@dataclass
class EnvConfig:
    frame_skip: int = MISSING
    noop_max: int = MISSING
    screen_size: int = MISSING
    frame_stack: int = MISSING
    fire_reset: bool = MISSING
    max_episode_frames: int = MISSING
    repeat_action_probability: float = MISSING


@dataclass
class PolicyConfig:
    name: str = MISSING
    padding: str = MISSING
    vbn_epsilon: float = MISSING
    reference_batch_size: int = MISSING
    reference_keep_prob: float = MISSING
    forward: str = MISSING
    refresh_every: int = MISSING


@dataclass
class ESConfig(ESCoreConfig):
    pair_starts: str = MISSING


# group -> (its option in conf/<group>/, its schema), registered as schema/<group>/<option>
SCHEMAS: dict[str, tuple[str, type]] = {
    "env": ("atari", EnvConfig),
    "policy": ("a3c_ff", PolicyConfig),
    "es": ("openai", ESConfig),
}
