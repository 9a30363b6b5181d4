"""Every range and cross-field rule of a run's config, checked before any work: one line naming
the bad value and the valid choices (`ConfigError`), never a traceback. The rules every kind
shares are here (`Checks`); a kind checks its own keys with them (`Kind.validate`)."""

from __future__ import annotations

import math
from typing import Any

from es_atari.core import kinds
from es_atari.core.backends import BACKENDS
from es_atari.core.batches import BATCH_RULES
from es_atari.core.config import RAY_ADDRESS, Config, ConfigError, EvaluateConfig
from es_atari.core.kinds import Kind, Target
from es_atari.core.strategy import EPISODE_CAP_MODES, RANK_TIES, UPDATES


class Checks:
    """The one-line refusals every validation shares: `key=value is invalid; valid: ...`."""

    @staticmethod
    def need(ok: bool, key: str, value: object, valid: str) -> None:
        if not ok:
            raise ConfigError(f"{key}={value!r} is invalid; valid: {valid}")

    def integer(self, key: str, value: object, low: int, high: int | None = None) -> None:
        valid = f"an integer >= {low}" if high is None else f"an integer in {low}..{high}"
        ok = (
            isinstance(value, int)
            and not isinstance(value, bool)
            and value >= low
            and (high is None or value <= high)
        )
        self.need(ok, key, value, valid)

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
        self.need(es.update in UPDATES, "es.update", es.update, ", ".join(UPDATES))
        rules = BATCH_RULES
        self.need(es.batch_rule in rules, "es.batch_rule", es.batch_rule, ", ".join(rules))
        self.number("es.draw", es.draw, ">= 1", es.draw >= 1)
        pairs = es.population // 2
        self.need(
            es.top_directions is None
            or (isinstance(es.top_directions, int) and 1 <= es.top_directions <= pairs),
            "es.top_directions",
            es.top_directions,
            f"null (every pair) or an integer in 1..{pairs} (es.population / 2)",
        )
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
        target = cfg.budget.target_return
        self.need(
            target is None or math.isfinite(target),
            "budget.target_return",
            target,
            "null (train to budget.frames) or a finite score",
        )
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
        self.need(
            be.replicas_per_actor >= 1,
            "backend.replicas_per_actor",
            be.replicas_per_actor,
            "an integer >= 1 (1: one replica per actor; k: a pool of k replicas per actor)",
        )
        timeout = be.connect_timeout_s
        self.number("backend.connect_timeout_s", timeout, "> 0", timeout > 0)
        self.need(be.placement in PLACEMENTS, "backend.placement", be.placement, "fit, all")
        self.need(
            be.deadline_s is None or (math.isfinite(be.deadline_s) and be.deadline_s > 0),
            "backend.deadline_s",
            be.deadline_s,
            "null (from the run's median answers) or a number of seconds > 0",
        )
        self.number("backend.deadline_factor", be.deadline_factor, ">= 1", be.deadline_factor >= 1)
        for key in ("deadline_min_s", "deadline_first_s"):
            value = getattr(be, key)
            self.number(f"backend.{key}", value, "> 0", value > 0)
        self.integer("checkpoint.every", cfg.checkpoint.every, 1)
        self.integer("checkpoint.keep", cfg.checkpoint.keep, 1)
        validate_evaluation(cfg.evaluate)

    def noise_holds(self, size: int, dim: int, name: str) -> None:
        """The table must hold a whole perturbation of the policy."""
        valid = f"at least the policy's {dim:,} parameters for {name}"
        self.need(size >= dim, "es.noise.size", size, valid)


PLACEMENTS = ("fit", "all")  # backend.placement (conf/backend/ray.yaml)


def validate(cfg: Config) -> Target:
    """Check every range and cross-field rule; return the target the run trains on (an Atari
    game, a MuJoCo task), resolved by its kind."""
    kind = check_kinds(cfg)  # env, policy and es of one kind
    target = resolve_for(kind, cfg.game)  # first: an unknown game says so, with the valid ones
    checks = Checks()
    for other in kinds.names():
        if other != kind.name and cfg.budget.name in kinds.get(other).budgets:
            valid = f"{', '.join(kind.budgets)} with env={kind.name}"  # its es.* would not fit
            raise ConfigError(f"budget={cfg.budget.name} is invalid; valid: {valid}")
    checks.integer("seed", cfg.seed, 0)
    kind.validate(cfg, checks, target)
    checks.es_core(cfg.es)
    checks.run(cfg)
    checks.noise_holds(cfg.es.noise.size, kind.num_params(cfg, target), target.name)
    return target


def resolve_for(kind: Kind, game: str) -> Target:
    """The target `game` names in `kind`; where another kind knows it (game=Hopper with the
    default Atari kind), the one line says which `kind=` to add."""
    try:
        return kind.resolve(game)
    except ConfigError:
        for other in kinds.names():
            if other == kind.name:
                continue
            try:
                found = kinds.get(other).resolve(game)
            except ConfigError:
                continue
            raise ConfigError(
                f"game={game!r} is {other}'s {found.name}, not a target of env={kind.name}; "
                f"add kind={other} (python -m es_atari kind={other} game={found.name})"
            ) from None
        raise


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


def check_kinds(cfg: Config) -> Kind:
    """policy and es of the env's kind (a MuJoCo env with the A3C FF network cannot run)."""
    try:
        kind = kinds.of(cfg)
    except KeyError as e:
        raise ConfigError(str(e.args[0])) from None
    for group in ("policy", "es"):
        chosen = type(getattr(cfg, group))
        if chosen is not kind.schemas[group][1]:  # a schema two kinds share is either's
            option = next(
                (
                    o
                    for k in kinds.names()
                    for o, node in [kinds.get(k).schemas[group]]
                    if node is chosen
                ),
                chosen.__name__,
            )
            raise ConfigError(
                f"{group}={option} is invalid with env={kind.name}; valid: {kinds.choice(kind)}"
            )
    return kind
