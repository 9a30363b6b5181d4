"""The configuration schema (Hydra structured configs) and the one place values are checked.

The dataclasses give every group a schema, so Hydra itself refuses a misspelt key or a value of
the wrong type. The values, each with its source, live in conf/. `validate` checks ranges and
cross-field rules once, before any work, and raises ConfigError with a one-line message naming
the bad value and the valid choices.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from es_atari.games import Game, UnknownGameError, resolve_game
from es_atari.policy import FORWARDS, PADDINGS
from es_atari.strategy import EPISODE_CAP_MODES, RANK_TIES

# How a generation's episodes start (the training loop's choice, not the ES core's): a no-op
# draw per member, or one per antithetic pair.
PAIR_STARTS = ("independent", "shared")


class ConfigError(ValueError):
    """An invalid configuration value; the message is one line, fit to show the user."""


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
class EpisodeCapConfig:
    mode: str = MISSING
    initial: int = MISSING
    ratio: float = MISSING
    minimum: int = MISSING
    maximum: int = MISSING


@dataclass
class NoiseConfig:
    size: int = MISSING
    seed: int = MISSING
    cache_dir: str = MISSING


@dataclass
class ESConfig:
    population: int = MISSING
    sigma: float = MISSING
    learning_rate: float = MISSING
    beta1: float = MISSING
    beta2: float = MISSING
    adam_epsilon: float = MISSING
    l2: float = MISSING
    rank_ties: str = MISSING
    pair_starts: str = MISSING
    eval_episodes: int = MISSING
    episode_cap: EpisodeCapConfig = field(default_factory=EpisodeCapConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)


@dataclass
class BudgetConfig:
    name: str = MISSING
    frames: int = MISSING  # stop once this many training frames have been emulated
    generations: int | None = None  # and/or after this many generations


@dataclass
class BackendConfig:
    name: str = MISSING
    workers: int | None = None  # pool: None means one worker per core
    address: str | None = None  # ray (later): cluster address


@dataclass
class CheckpointConfig:
    every: int = MISSING  # generations between checkpoints (and one at every exit)
    keep: int = MISSING  # newest checkpoints kept


@dataclass
class EvaluateConfig:
    at_end: bool = MISSING  # run the evaluation when training finishes
    episodes: int = MISSING
    noop_max: int = MISSING
    max_frames: int = MISSING
    workers: int | None = None  # None: one per core
    video: bool = MISSING
    video_max_steps: int = MISSING


@dataclass
class ResumeConfig:
    allow_config_change: bool = False  # resume even if result-changing keys differ


@dataclass
class Config:
    game: str = MISSING
    seed: int = MISSING
    env: EnvConfig = field(default_factory=EnvConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    es: ESConfig = field(default_factory=ESConfig)
    budget: BudgetConfig = field(default_factory=BudgetConfig)
    backend: BackendConfig = field(default_factory=BackendConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    resume: ResumeConfig = field(default_factory=ResumeConfig)


BACKENDS = ("serial", "pool")


def register_configs() -> None:
    ConfigStore.instance().store(name="base_config", node=Config)


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def validate(cfg: Config) -> Game:
    """Check every range and cross-field rule; return the resolved game."""
    try:
        game = resolve_game(cfg.game)
    except UnknownGameError as e:
        raise ConfigError(str(e)) from None

    def need(ok: bool, key: str, value: object, valid: str) -> None:
        if not ok:
            raise ConfigError(f"{key}={value!r} is invalid; valid: {valid}")

    es, env, pol = cfg.es, cfg.env, cfg.policy
    need(
        es.population > 0 and es.population % 2 == 0,
        "es.population",
        es.population,
        "a positive even number (episodes per generation, in antithetic pairs)",
    )
    need(es.sigma > 0, "es.sigma", es.sigma, "a number > 0")
    need(es.learning_rate > 0, "es.learning_rate", es.learning_rate, "a number > 0")
    need(0 <= es.beta1 < 1, "es.beta1", es.beta1, "0 <= beta1 < 1")
    need(0 <= es.beta2 < 1, "es.beta2", es.beta2, "0 <= beta2 < 1")
    need(es.adam_epsilon > 0, "es.adam_epsilon", es.adam_epsilon, "a number > 0")
    need(es.l2 >= 0, "es.l2", es.l2, "a number >= 0")
    need(es.rank_ties in RANK_TIES, "es.rank_ties", es.rank_ties, ", ".join(RANK_TIES))
    need(es.pair_starts in PAIR_STARTS, "es.pair_starts", es.pair_starts, ", ".join(PAIR_STARTS))
    need(es.eval_episodes >= 0, "es.eval_episodes", es.eval_episodes, "an integer >= 0")
    cap = es.episode_cap
    need(
        cap.mode in EPISODE_CAP_MODES, "es.episode_cap.mode", cap.mode, ", ".join(EPISODE_CAP_MODES)
    )
    need(cap.minimum >= 1, "es.episode_cap.minimum", cap.minimum, "an integer >= 1")
    need(
        cap.maximum >= cap.minimum,
        "es.episode_cap.maximum",
        cap.maximum,
        f"an integer >= es.episode_cap.minimum ({cap.minimum})",
    )
    need(
        cap.minimum <= cap.initial <= cap.maximum,
        "es.episode_cap.initial",
        cap.initial,
        f"between minimum ({cap.minimum}) and maximum ({cap.maximum})",
    )
    need(cap.ratio > 0, "es.episode_cap.ratio", cap.ratio, "a number > 0")
    need(es.noise.size > 0, "es.noise.size", es.noise.size, "a positive integer")
    need(env.frame_skip >= 1, "env.frame_skip", env.frame_skip, "an integer >= 1")
    need(env.noop_max >= 0, "env.noop_max", env.noop_max, "an integer >= 0")
    need(env.frame_stack >= 1, "env.frame_stack", env.frame_stack, "an integer >= 1")
    need(
        env.max_episode_frames >= 1,
        "env.max_episode_frames",
        env.max_episode_frames,
        "an integer >= 1",
    )
    need(
        env.repeat_action_probability == 0.0,
        "env.repeat_action_probability",
        env.repeat_action_probability,
        "0.0 (the paper's protocol; sticky actions break the determinism Algorithm 2 relies on)",
    )
    need(
        env.screen_size == 84, "env.screen_size", env.screen_size, "84 (the A3C FF network's input)"
    )
    need(pol.name == "a3c_ff", "policy.name", pol.name, "a3c_ff")
    need(pol.padding in PADDINGS, "policy.padding", pol.padding, ", ".join(PADDINGS))
    need(pol.forward in FORWARDS, "policy.forward", pol.forward, ", ".join(FORWARDS))
    need(pol.refresh_every >= 1, "policy.refresh_every", pol.refresh_every, "an integer >= 1")
    need(pol.vbn_epsilon > 0, "policy.vbn_epsilon", pol.vbn_epsilon, "a number > 0")
    need(
        pol.reference_batch_size >= 2,
        "policy.reference_batch_size",
        pol.reference_batch_size,
        "an integer >= 2",
    )
    need(
        0 < pol.reference_keep_prob <= 1,
        "policy.reference_keep_prob",
        pol.reference_keep_prob,
        "0 < p <= 1",
    )
    need(cfg.budget.frames > 0, "budget.frames", cfg.budget.frames, "a positive integer")
    gens = cfg.budget.generations
    need(gens is None or gens >= 1, "budget.generations", gens, "null or an integer >= 1")
    be = cfg.backend
    need(be.name in BACKENDS, "backend.name", be.name, ", ".join(BACKENDS))
    need(
        be.workers is None or be.workers >= 1,
        "backend.workers",
        be.workers,
        "an integer >= 1, or null for one per core",
    )

    ck, ev = cfg.checkpoint, cfg.evaluate
    need(ck.every >= 1, "checkpoint.every", ck.every, "an integer >= 1 (generations)")
    need(ck.keep >= 1, "checkpoint.keep", ck.keep, "an integer >= 1")
    need(ev.episodes >= 1, "evaluate.episodes", ev.episodes, "an integer >= 1")
    need(ev.noop_max >= 0, "evaluate.noop_max", ev.noop_max, "an integer >= 0")
    need(ev.max_frames >= 1, "evaluate.max_frames", ev.max_frames, "an integer >= 1")
    need(
        ev.workers is None or ev.workers >= 1,
        "evaluate.workers",
        ev.workers,
        "an integer >= 1, or null for one per core",
    )
    need(ev.video_max_steps >= 1, "evaluate.video_max_steps", ev.video_max_steps, "an integer >= 1")

    from es_atari.policy import AtariPolicy  # the table must hold a whole perturbation

    dim = AtariPolicy(game.n_actions, env.frame_stack, env.screen_size, pol.padding).num_params
    need(
        es.noise.size >= dim,
        "es.noise.size",
        es.noise.size,
        f"at least the policy's {dim:,} parameters for {game.name}",
    )
    return game
