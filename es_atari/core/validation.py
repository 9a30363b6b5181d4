"""Every range and cross-field rule of a run's config, checked before any work: one line naming
the bad value and the valid choices (`ConfigError`), never a traceback. Atari's keys here;
MuJoCo's below, with the same shared checks (`Checks`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from es_atari.atari.games import Game, UnknownGameError, resolve_game
from es_atari.atari.policy import FORWARDS, PADDINGS
from es_atari.core.config import (
    ATARI_BUDGETS,
    BACKENDS,
    MUJOCO,
    MUJOCO_BUDGETS,
    MUJOCO_GROUPS,
    PAIR_STARTS,
    RAY_ADDRESS,
    Config,
    ConfigError,
    EvaluateConfig,
    group_schemas,
    kind,
)
from es_atari.core.strategy import EPISODE_CAP_MODES, RANK_TIES

if TYPE_CHECKING:
    from es_atari.mujoco.env import Task


class Checks:
    """The one-line refusals every validation shares: `key=value is invalid; valid: ...`."""

    @staticmethod
    def need(ok: bool, key: str, value: object, valid: str) -> None:
        if not ok:
            raise ConfigError(f"{key}={value!r} is invalid; valid: {valid}")

    def integer(self, key: str, value: object, low: int, high: int | None = None) -> None:
        valid = f"an integer >= {low}" if high is None else f"an integer in {low}..{high}"
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= low
        self.need(ok and (high is None or value <= high), key, value, valid)  # type: ignore[operator]

    def even(self, key: str, value: int, meaning: str) -> None:
        """A positive even count: episodes that come in antithetic pairs."""
        ok = isinstance(value, int) and value > 0 and value % 2 == 0
        self.need(ok, key, value, f"a positive even number ({meaning})")

    def number(self, key: str, value: float, valid: str, ok: bool) -> None:
        """A finite float: NaN and infinity pass every comparison check unnoticed otherwise."""
        self.need(math.isfinite(value) and ok, key, value, f"a finite number, {valid}")

    def es_core(self, es: Any) -> None:
        """The ES core's keys, common to Atari's es group and MuJoCo's."""
        self.number("es.sigma", es.sigma, "> 0", es.sigma > 0)
        self.number("es.learning_rate", es.learning_rate, "> 0", es.learning_rate > 0)
        self.number("es.beta1", es.beta1, "0 <= beta1 < 1", 0 <= es.beta1 < 1)
        self.number("es.beta2", es.beta2, "0 <= beta2 < 1", 0 <= es.beta2 < 1)
        self.number("es.adam_epsilon", es.adam_epsilon, "> 0", es.adam_epsilon > 0)
        self.number("es.l2", es.l2, ">= 0", es.l2 >= 0)
        self.need(es.rank_ties in RANK_TIES, "es.rank_ties", es.rank_ties, ", ".join(RANK_TIES))
        self.integer("es.eval_episodes", es.eval_episodes, 0)
        cap = es.episode_cap
        modes = EPISODE_CAP_MODES
        self.need(cap.mode in modes, "es.episode_cap.mode", cap.mode, ", ".join(modes))
        self.integer("es.episode_cap.minimum", cap.minimum, 1)
        self.need(
            cap.maximum >= cap.minimum,
            "es.episode_cap.maximum",
            cap.maximum,
            f"an integer >= es.episode_cap.minimum ({cap.minimum})",
        )
        self.need(
            cap.minimum <= cap.initial <= cap.maximum,
            "es.episode_cap.initial",
            cap.initial,
            f"between minimum ({cap.minimum}) and maximum ({cap.maximum})",
        )
        self.number("es.episode_cap.ratio", cap.ratio, "> 0", cap.ratio > 0)
        self.integer("es.noise.size", es.noise.size, 1)
        self.integer("es.noise.seed", es.noise.seed, 0, 2**32 - 1)  # RandomState's seed range

    def run(self, cfg: Config) -> None:
        """The budget, the backend, checkpoints and the evaluation: the same for every kind."""
        self.integer("budget.frames", cfg.budget.frames, 1)
        gens = cfg.budget.generations
        self.need(gens is None or gens >= 1, "budget.generations", gens, "null or an integer >= 1")
        be = cfg.backend
        self.need(be.name in BACKENDS, "backend.name", be.name, ", ".join(BACKENDS))
        self.need(
            be.workers is None or be.workers >= 1,
            "backend.workers",
            be.workers,
            "an integer >= 1, or null for one per core",
        )
        self.integer("backend.max_failures_per_generation", be.max_failures_per_generation, 0)
        self.need(
            be.address is None or RAY_ADDRESS.fullmatch(be.address) is not None,
            "backend.address",
            be.address,
            "null (start a local Ray), auto, host:port or ray://host:port",
        )
        self.need(
            be.actors is None or be.actors >= 1,
            "backend.actors",
            be.actors,
            "an integer >= 1, or null for the cluster's CPUs / backend.cpus_per_actor",
        )
        self.number("backend.cpus_per_actor", be.cpus_per_actor, "> 0", be.cpus_per_actor > 0)
        self.integer("checkpoint.every", cfg.checkpoint.every, 1)
        self.integer("checkpoint.keep", cfg.checkpoint.keep, 1)
        validate_evaluation(cfg.evaluate)

    def noise_holds(self, size: int, dim: int, name: str) -> None:
        """The table must hold a whole perturbation of the policy."""
        valid = f"at least the policy's {dim:,} parameters for {name}"
        self.need(size >= dim, "es.noise.size", size, valid)


def validate(cfg: Config) -> Game | Task:
    """Check every range and cross-field rule; return the resolved game (or MuJoCo task)."""
    check_kinds(cfg)  # env, policy and es of one kind
    if kind(cfg) == MUJOCO:
        return validate_mujoco(cfg)
    try:
        game = resolve_game(cfg.game)
    except UnknownGameError as e:
        raise ConfigError(str(e)) from None

    c = Checks()
    need, integer, number = c.need, c.integer, c.number
    es, env, pol = cfg.es, cfg.env, cfg.policy
    integer("seed", cfg.seed, 0)
    c.even("es.population", es.population, "episodes per generation, in antithetic pairs")
    c.es_core(es)
    need(es.pair_starts in PAIR_STARTS, "es.pair_starts", es.pair_starts, ", ".join(PAIR_STARTS))
    integer("env.frame_skip", env.frame_skip, 1)
    integer("env.noop_max", env.noop_max, 0)
    integer("env.frame_stack", env.frame_stack, 1)
    integer("env.max_episode_frames", env.max_episode_frames, 1)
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
    integer("policy.refresh_every", pol.refresh_every, 1)
    number("policy.vbn_epsilon", pol.vbn_epsilon, "> 0", pol.vbn_epsilon > 0)
    integer("policy.reference_batch_size", pol.reference_batch_size, 2)
    keep = pol.reference_keep_prob
    number("policy.reference_keep_prob", keep, "0 < p <= 1", 0 < keep <= 1)
    c.run(cfg)

    from es_atari.atari.replica import make_policy

    c.noise_holds(es.noise.size, make_policy(cfg, game.n_actions).num_params, game.name)
    return game


def validate_evaluation(ev: EvaluateConfig) -> None:
    """The evaluation's own keys (also checked when `python -m es_atari.evaluate` overrides
    them)."""
    for key in ("episodes", "max_frames", "video_max_steps"):
        value = getattr(ev, key)
        if not value >= 1:
            raise ConfigError(f"evaluate.{key}={value!r} is invalid; valid: an integer >= 1")
    if not ev.noop_max >= 0:
        raise ConfigError(f"evaluate.noop_max={ev.noop_max!r} is invalid; valid: an integer >= 0")
    if not (ev.workers is None or ev.workers >= 1):
        raise ConfigError(
            f"evaluate.workers={ev.workers!r} is invalid; valid: an integer >= 1, or null for "
            "one per core"
        )


# --- MuJoCo (Table 1) ---------------------------------------------------------------------


def check_kinds(cfg: Config) -> None:
    """policy and es of the env's kind (a MuJoCo env with the A3C FF network cannot run)."""
    schemas = group_schemas()
    options = {node: (k, option) for k, gs in schemas.items() for option, node in gs.values()}
    for group in ("policy", "es"):
        found, option = options[type(getattr(cfg, group))]
        if found != kind(cfg):
            valid = MUJOCO_GROUPS if found == "atari" else "policy=a3c_ff es=openai"
            raise ConfigError(f"{group}={option} is invalid with env={kind(cfg)}; valid: {valid}")


def validate_mujoco(cfg: Config) -> Task:
    """Check a MuJoCo run's values (`validate` dispatches here); return its task."""
    from es_atari.mujoco.env import TASKS, task
    from es_atari.mujoco.policy import parse_ac_bins
    from es_atari.mujoco.replica import make_policy

    c = Checks()
    need, integer, number = c.need, c.integer, c.number
    try:
        found = task(cfg.game)
    except KeyError:
        valid = f"a MuJoCo task with env=mujoco: {', '.join(TASKS)}"
        raise ConfigError(f"game={cfg.game!r} is invalid; valid: {valid}") from None
    if cfg.budget.name in ATARI_BUDGETS:  # it set Atari's population and episode cap
        valid = f"{', '.join(MUJOCO_BUDGETS)} with env=mujoco"
        raise ConfigError(f"budget={cfg.budget.name} is invalid; valid: {valid}")
    env, pol, es = cfg.env, cfg.policy, cfg.es
    integer("seed", cfg.seed, 0)
    need(env.kind == MUJOCO, "env.kind", env.kind, MUJOCO)
    if env.max_episode_steps is not None:
        integer("env.max_episode_steps", env.max_episode_steps, 1)
    need(pol.name == "mlp", "policy.name", pol.name, "mlp")
    need(
        len(pol.hidden) >= 1 and all(isinstance(h, int) and h >= 1 for h in pol.hidden),
        "policy.hidden",
        list(pol.hidden),
        "a non-empty list of integers >= 1",
    )
    try:
        parse_ac_bins(pol.ac_bins)
    except ValueError:
        need(False, "policy.ac_bins", pol.ac_bins, "null (the task's own), continuous:, uniform:K")
    noise_std = pol.ac_noise_std
    number("policy.ac_noise_std", noise_std, ">= 0", noise_std >= 0)

    c.even("es.population", es.population, "the most training episodes a batch may hold")
    integer("es.episodes_per_batch", es.episodes_per_batch, 1, es.population)
    integer("es.timesteps_per_batch", es.timesteps_per_batch, 1)
    c.even("es.wave_episodes", es.wave_episodes, "whole antithetic pairs per wave")
    c.es_core(es)
    p = es.calc_obstat_prob
    number("es.calc_obstat_prob", p, "0 <= p <= 1", 0 <= p <= 1)
    c.run(cfg)
    c.noise_holds(es.noise.size, make_policy(cfg, found).num_params, found.name)
    return found
