"""The configuration schema (Hydra structured configs).

The dataclasses give every group a schema, so Hydra itself refuses a misspelt key or a value of
the wrong type; the rest of the package is handed a `Config` instance, never a dict. The values,
each with its source, live in conf/. es_atari/core/validation.py checks ranges,
finiteness and cross-field rules once, before any work, and raises ConfigError with a one-line
message naming the bad value and the valid choices. `migrate_saved_config` reads the config an
older run directory saved.
"""

from __future__ import annotations

import copy
import functools
import os
import re
import shlex
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import InterpolationResolutionError

from es_atari.core import kinds
from es_atari.core.confdir import CONF_DIR, default  # CONF_DIR: __main__ imports it from here
from es_atari.core.errors import ConfigError
from es_atari.core.runlog import CONFIG_DIR
from es_atari.core.strategy import ESParams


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
class ESCoreConfig:
    """The ES core's keys, common to Atari's es group (ESConfig) and MuJoCo's."""

    population: int = MISSING
    sigma: float = MISSING
    learning_rate: float = MISSING
    beta1: float = MISSING
    beta2: float = MISSING
    adam_epsilon: float = MISSING
    l2: float = MISSING
    rank_ties: str = MISSING
    update: str = "openai"  # "openai" (the paper's) or "ars" (es_atari/core/strategy.py)
    top_directions: int | None = None  # ars: the b best pairs kept; None keeps all
    # "members" (a batch that is a function of the config and the returns) or
    # "first_to_finish" (the reference's: the first whole pairs back; es_atari/core/batches.py)
    batch_rule: str = "members"
    draw: float = 2.0  # first_to_finish: the members dealt, as a multiple of es.population
    eval_episodes: int = MISSING
    episode_cap: EpisodeCapConfig = field(default_factory=EpisodeCapConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)


@dataclass
class BudgetConfig:
    name: str = MISSING
    frames: int = MISSING  # stop once this many training frames have been emulated
    generations: int | None = None  # and/or after this many generations
    # and/or after the first generation whose eval_return_mean reaches this (None: never)
    target_return: float | None = None
    per_game: dict[str, int] = field(default_factory=dict)  # frames by game, for ${per_game:...}


@dataclass
class BackendConfig:
    name: str = MISSING
    workers: int | None = None  # pool: None means one worker per core
    max_failures_per_generation: int = 3  # pool, ray: worker deaths survived per generation
    address: str | None = None  # ray: a cluster to join (auto, host:port, ray://...); None: local
    actors: int | None = None  # ray: None means the cluster's CPUs / cpus_per_actor
    cpus_per_actor: float = 1.0  # ray
    # ray: 1, one replica per actor; k > 1, each actor a pool of k replicas on its node, fed
    # each generation's tasks range after range as its replicas free (ray_actor.NodePool.feed)
    replicas_per_actor: int = 1
    connect_timeout_s: float = 30.0  # ray: joining the cluster; refused past it (ray.yaml)
    placement: str = "fit"  # ray: fit (what fits, idle CPUs said) or all (ray.yaml)
    # pool, ray: how long a worker may stay silent before it is taken for hung; the values and
    # their meaning are config.yaml's backend block, the one place for every backend
    deadline_s: float | None = MISSING
    deadline_factor: float = MISSING
    deadline_min_s: float = MISSING
    deadline_first_s: float = MISSING


@dataclass
class CheckpointConfig:
    every: int = MISSING  # generations between checkpoints (and one at the start and every exit)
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
    # Typed by the chosen group option's schema (conf/<group>/<option>.yaml names it): a
    # kind's (es_atari/core/kinds.py `Kind.schemas`). env.kind says which kind.
    env: Any = MISSING
    policy: Any = MISSING
    es: Any = MISSING
    budget: BudgetConfig = field(default_factory=BudgetConfig)
    backend: BackendConfig = field(default_factory=BackendConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    resume: ResumeConfig = field(default_factory=ResumeConfig)


@dataclass(frozen=True)
class PlayConfig:
    """What a replica uses of a run's config: the target, the seed, and the kind's env, policy
    and es groups. The driver's groups (budget, backend, checkpoints, evaluation, resume) stay
    with the driver: a worker is handed, and pickled, only what decides its episodes and its
    update."""

    game: str
    seed: int
    env: Any
    policy: Any
    es: Any

    @classmethod
    def of(cls, config: Config | PlayConfig) -> PlayConfig:
        return cls(config.game, config.seed, config.env, config.policy, config.es)


# backend.address: what ray.init accepts to join a cluster (its docs, "ray.init")
RAY_ADDRESS = re.compile(r"auto|ray://\S+|[A-Za-z0-9.\-\[\]:]+:\d{1,5}")


def group_schemas() -> dict[str, dict[str, tuple[str, type]]]:
    """kind -> group -> (the option of conf/<group>/ it types, its schema)."""
    return {name: kinds.get(name).schemas for name in kinds.names()}


def register_configs() -> None:
    """The schema and the resolvers the yaml files in conf/ use; idempotent."""
    store = ConfigStore.instance()
    store.store(name="base_config", node=Config)
    # Each group option's yaml starts from its schema: `- /schema/<group>/<option>@_here_`.
    for groups in group_schemas().values():
        for group, (option, node) in groups.items():
            store.store(group=f"schema/{group}", name=option, node=node)
    if not OmegaConf.has_resolver("per_game"):
        OmegaConf.register_new_resolver("per_game", per_game)
    if not OmegaConf.has_resolver("slug"):
        OmegaConf.register_new_resolver("slug", slug)


def compose(overrides: Sequence[str] = (), *, with_hydra: bool = False) -> DictConfig:
    """The config `python -m es_atari <overrides>` runs with, composed as Hydra composes it but
    outside the app: for tools, benchmarks, tests and the checks made before Hydra starts. A
    sweep override (`seed=0,1`) is left out, so a sweep gives what its jobs share; `with_hydra`
    keeps the `hydra` node (mode, launcher, sweep directory)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    register_configs()
    plain = [o for o in overrides if not override_parser().parse_override(o).is_sweep_override()]
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR)):
        return hydra_compose(config_name="config", overrides=plain, return_hydra_config=with_hydra)


def slug(name: object) -> str:
    """The resolver `${slug:${game}}`, a directory-safe game name: the kind's own for a target
    it knows ("Q*Bert" -> "Qbert"), else the name with runs of other characters as "_"."""
    found = kinds.find_target(str(name))
    if found is not None:
        return found[1].slug
    return re.sub(r"[^A-Za-z0-9]+", "_", str(name)).strip("_") or "game"


def per_game(table: Any, game: str) -> int:
    """The resolver `${per_game:${budget.per_game},${game}}`: a budget's frames for this game,
    by its canonical name (conf/budget/table1.yaml: timesteps per MuJoCo task)."""
    found = kinds.find_target(str(game))
    name = found[1].name if found is not None else str(game)
    if name not in table:
        hint = f" ({name} is {found[0].name}'s: kind={found[0].name})" if found is not None else ""
        raise ConfigError(
            f"game={game!r} has no budget.per_game entry; valid: {', '.join(table)}{hint}"
        )
    return int(table[name])


def to_config(cfg: DictConfig) -> Config:
    """The typed config of a composed one; an interpolation that fails (a budget without an
    entry for the game) is a ConfigError."""
    try:
        # a Config: config.yaml's schema is base_config, Config itself (register_configs)
        return cast(Config, OmegaConf.to_object(cfg))
    except InterpolationResolutionError as e:
        cause = e.__cause__
        message = str(cause) if isinstance(cause, ConfigError) else str(e).splitlines()[0]
        raise ConfigError(message) from None


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def es_params(config: Config | PlayConfig) -> ESParams:
    """The ES core's parameters, from the config: the one place they are assembled."""
    es = config.es
    return ESParams(
        population=es.population,
        sigma=es.sigma,
        learning_rate=es.learning_rate,
        beta1=es.beta1,
        beta2=es.beta2,
        adam_epsilon=es.adam_epsilon,
        l2=es.l2,
        rank_ties=es.rank_ties,
        seed=config.seed,
        update=es.update,
        top_directions=es.top_directions,
        draw=es.draw if es.batch_rule == "first_to_finish" else 1.0,
    )


# Keys removed from the schema since run directories were first written (a kind's result-changing
# keys added later are its `Kind.keys_added_later`), so that an old run's saved config still
# loads, compares and resumes: it is migrated on load, never refused for its age.
KEYS_REMOVED: tuple[str, ...] = ()  # backend.address was removed, then came back with ray


def migrate_saved_config(saved: Any) -> dict[str, Any]:
    """An older run directory's saved config in today's shape (a new dict)."""
    out: dict[str, Any] = copy.deepcopy(saved)
    for dotted, value in kinds.of(out).keys_added_later.items():
        *parents, leaf = dotted.split(".")
        node = out
        for key in parents:
            node = node.setdefault(key, {})
        node.setdefault(leaf, value)
    for dotted in KEYS_REMOVED:
        *parents, leaf = dotted.split(".")
        node = out
        for key in parents:
            node = node.get(key, {})
        node.pop(leaf, None)
    # Groups that change no result and that the earliest runs predate (the evaluation, the
    # checkpoints, resume), and the backend's deadlines, added since: today's defaults.
    for group, values in _neutral_defaults().items():
        node = out.setdefault(group, {})
        for key, value in values.items():
            node.setdefault(key, copy.deepcopy(value))
    return out


def _neutral_defaults() -> dict[str, dict[str, Any]]:
    """conf/config.yaml's evaluate, checkpoint, resume and backend groups (read once per
    process: every config comparison and checkpoint migrates its config)."""
    return {group: default(group) for group in ("evaluate", "checkpoint", "resume", "backend")}


def load_run_config(run_dir: Path, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """The typed config a run directory saved (migrated), with dotted overrides applied."""
    saved = OmegaConf.to_container(OmegaConf.load(Path(run_dir) / CONFIG_DIR / "config.yaml"))
    schema = OmegaConf.structured(Config)
    for group, (_, node) in kinds.of(saved).schemas.items():
        schema[group] = OmegaConf.structured(node)
    merged = OmegaConf.merge(
        schema, migrate_saved_config(saved), OmegaConf.from_dotlist(list(overrides))
    )
    return cast(Config, OmegaConf.to_object(merged))  # a Config: the schema above is one


def hydra_value(value: str) -> str:
    """`value` as a Hydra override value (the part after `key=`): bare where the grammar allows
    it, else double-quoted, so that a path ending in seed=<n> or a name with a quote survives."""
    if re.fullmatch(r"[\w/.-]+", value):
        return value
    # Inside quotes Hydra reads a backslash as an escape only before a quote or the end.
    escaped = re.sub(r'(\\*)("|$)', lambda m: m[1] * 2 + ("\\" + m[2] if m[2] else ""), value)
    return f'"{escaped}"'


@functools.cache
def override_parser() -> OverridesParser:
    """Hydra's parser of command-line overrides (stateless; built once per process)."""
    return OverridesParser.create()


def unreadable_override(overrides: list[str]) -> str | None:
    """One line for the first override Hydra's grammar refuses (which, why, and the quoted form
    that it reads), or None when all parse."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    for arg in overrides:
        try:
            override_parser().parse_override(arg)
        except (HydraException, OmegaConfBaseException) as e:
            key, sep, value = arg.partition("=")
            why = next((ln.strip() for ln in str(e).splitlines() if ln.strip()), type(e).__name__)
            if not sep:
                return f"cannot read the override {arg!r} ({why}); an override is key=value"
            bare = value.strip("'\"")  # the user's own quotes, as the shell passed them
            fix = shlex.quote(f"{key}={hydra_value(bare)}")
            return f"Hydra cannot read the override {arg!r} ({why}); quote its value: {fix}"
    return None
