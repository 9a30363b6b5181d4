"""What a kind of environment gives the core, and where the core finds it.

The core (es_atari/core/) runs Algorithm 2 for any kind: the loop, the ES strategy, the
backends and the run directory never name Atari or MuJoCo. Everything that differs between
kinds is a `Kind`: its config schemas and validation, the target a run trains on (an Atari
game, a MuJoCo task), the replicas and the evaluate step, what a run writes once, the
evaluation at the end and its report. A kind is a package (es_atari/atari/, es_atari/mujoco/)
with one `Kind` object, registered by es_atari/kinds.py as "module:attribute", so that
importing the core imports no kind and a MuJoCo worker never loads the Atari stack.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from es_atari.core.errors import ConfigError

if TYPE_CHECKING:
    from es_atari.core.backends import Backend
    from es_atari.core.checkpoint import ReplicaStart
    from es_atari.core.config import Config
    from es_atari.core.generation import Ask, Generation
    from es_atari.core.rundir import RunDir
    from es_atari.core.snapshot import Theta
    from es_atari.core.validation import Checks


class Target(Protocol):
    """What a run trains on (an Atari game, a MuJoCo task): its canonical name and the
    directory-safe name sweeps use."""

    name: str
    slug: str


@dataclass(frozen=True)
class EvaluationPlan:
    """A kind's evaluation of one theta: the workers (a backend's factory), their tasks, the
    unit its progress counts ("frames", "timesteps") and the report built from the results."""

    factory: Callable[[], Any]
    tasks: list[Any]
    unit: str
    report: Callable[[list[dict[str, Any]], str], dict[str, Any]]  # (results, theta sha256)


class Kind(Protocol):
    """One kind of environment, as the core and the tools see it."""

    name: str  # env.kind in a config
    # group -> (the option of conf/<group>/ this kind's schema types, the schema dataclass)
    schemas: dict[str, tuple[str, type]]
    budgets: tuple[str, ...]  # conf/budget/ presets written for this kind
    unit: str  # what its progress.csv `frames` count: "frames" (emulator frames), "timesteps"
    # result-changing keys added since this kind's first runs, with the value they used then
    keys_added_later: dict[str, Any]
    # the libraries its episodes run on, whose versions a run records (es_atari/core/versions.py)
    packages: tuple[str, ...]
    # the files beside theta_final.npy that playing the trained policy needs
    policy_files: tuple[str, ...]

    def resolve(self, game: str) -> Target:
        """The target `game` names (any spelling the kind accepts); a ConfigError naming the
        valid ones if none. Light: it loads no emulator, simulator or network."""

    def validate(self, config: Config, checks: Checks, target: Any) -> None:
        """Check the kind's keys with `checks` (ConfigError on the first bad one)."""

    def num_params(self, config: Config, target: Any) -> int: ...

    def checkpoint_bytes(self, config: Config) -> int:
        """What a checkpoint holds beside theta and Adam's moments (Atari: the VBN batch)."""

    def prepare(
        self, config: Config, target: Any, run: RunDir, n: int, workers: int | None
    ) -> None:
        """What a new run writes before its replicas start (run.json, Atari's VBN batch);
        `workers` None: ray's actors unset (the cluster's CPUs decide)."""

    def replica_factory(
        self, config: Config, target: Any, run_dir: Path, start: ReplicaStart | None
    ) -> Callable[[], Any]:
        """What builds a replica: from the seed (`start` None), or from a checkpoint and the
        kind's state at it."""

    def play(self, config: Config, backend: Backend, ask: Ask) -> Generation:
        """Algorithm 2's evaluate step: the episodes `ask` names, played by `backend`, from the
        kind's state before them; the Generation carries the state after them."""

    def broadcast(self, config: Config, kind_state: dict[str, Any] | None) -> Any:
        """What every replica's `tell` receives beside the returns, from the kind's state after
        the generation (MuJoCo: the observation normalisation; Atari: None). Never theta."""

    def finish(self, run: RunDir, kind_state: dict[str, Any] | None, config: Config) -> None:
        """What a finished run writes beside theta_final.npy (which the core writes), from the
        kind's final state: what the final theta is played with."""

    def evaluation(
        self, config: Config, run_dir: Path, theta: Theta, out_dir: Path
    ) -> EvaluationPlan: ...


def lazy(target: str) -> Callable[..., Any]:
    """The function "module:name", imported at its first call: what a kind's methods hand on
    to its heavier modules, so that naming a kind loads none of them."""
    module, _, name = target.partition(":")

    def call(*args: Any, **kwargs: Any) -> Any:
        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    call.__qualname__ = call.__name__ = name
    return call


_REGISTERED: dict[str, str] = {}
DEFAULT: list[str] = []  # the kind of a saved config without env.kind (set by es_atari/kinds.py)


def register(name: str, target: str, *, default: bool = False) -> None:
    """Register a kind by name as "module:attribute", imported on first use."""
    _REGISTERED[name] = target
    if default:
        DEFAULT[:] = [name]


def names() -> tuple[str, ...]:
    return tuple(_REGISTERED)


@functools.cache
def get(name: str) -> Kind:
    """The kind registered as `name`; a KeyError names the registered ones."""
    if name not in _REGISTERED:
        raise KeyError(f"env.kind={name!r} is invalid; valid: {', '.join(_REGISTERED)}")
    module, _, attribute = _REGISTERED[name].partition(":")
    return getattr(importlib.import_module(module), attribute)


def choice(kind: Kind) -> str:
    """How the command line chooses `kind`, for error messages: its `kind=` preset and the
    groups and budgets it stands for (conf/kind/<name>.yaml)."""
    groups = " ".join(f"{group}={option}" for group, (option, _) in kind.schemas.items())
    return f"kind={kind.name} ({groups}; budgets {', '.join(kind.budgets)})"


def kind_name(config: Any) -> str:
    """The kind a config (or a saved config's dict) runs: its env.kind, or the default kind for
    configs written before env.kind existed."""
    env = config.get("env", {}) if isinstance(config, dict) else config.env
    value = env.get("kind") if isinstance(env, dict) else getattr(env, "kind", None)
    return str(value or DEFAULT[0])


def of(config: Any) -> Kind:
    return get(kind_name(config))


def find_target(game: str) -> tuple[Kind, Target] | None:
    """The first registered kind that knows `game`, and its target."""
    for name in _REGISTERED:
        kind = get(name)
        try:
            return kind, kind.resolve(game)
        except ConfigError:
            continue
    return None
