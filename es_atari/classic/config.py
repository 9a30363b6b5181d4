"""The classic-control kind's config schema (values: conf/env/classic.yaml,
conf/policy/classic_mlp.yaml, conf/es/classic.yaml); the groups every kind
shares are es_atari/core/config.py's."""

from __future__ import annotations

from dataclasses import dataclass, field

from omegaconf import MISSING

from es_atari.core.config import ESCoreConfig

CLASSIC = "classic"  # env.kind of a classic-control run


@dataclass
class ClassicEnvConfig:
    kind: str = CLASSIC  # saved in config.yaml: the kind a saved run is of
    max_episode_steps: int | None = None  # None: the task's own TimeLimit


@dataclass
class ClassicPolicyConfig:
    name: str = MISSING
    hidden: list[int] = field(default_factory=lambda: [16])
    ac_noise_std: float = MISSING  # added to the network's outputs in training rollouts


@dataclass
class ClassicESConfig(ESCoreConfig):
    # population: the training episodes of every generation (population / 2 antithetic pairs)
    calc_obstat_prob: float = MISSING


# group -> (its option in conf/<group>/, its schema), registered as schema/<group>/<option>
SCHEMAS: dict[str, tuple[str, type]] = {
    "env": (CLASSIC, ClassicEnvConfig),
    "policy": ("classic_mlp", ClassicPolicyConfig),
    "es": (CLASSIC, ClassicESConfig),
}
