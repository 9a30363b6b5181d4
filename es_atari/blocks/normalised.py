"""What a kind whose only state between generations is the observation statistics gives the core
(es_atari/core/kinds.py `Kind.broadcast` and `Kind.finish`), for MuJoCo, classic control and any
kind that plays the MLP on normalised observations.

The state is `ObStat.to_state()` (es_atari/blocks/obstat.py), merged by the kind's `play` from
its rollouts' increments; every tell carries the normalisation it gives (two float32 vectors,
never parameters), and a finished run writes the exact statistics beside theta_final.npy, so
that the final theta is played with them. A kind mixes this in and says its observation size.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from es_atari.core import runlog
from es_atari.core.config import PlayConfig
from es_atari.core.errors import ConfigError
from es_atari.core.rundir import write_run_info

if TYPE_CHECKING:
    from es_atari.blocks.obstat import ObNorm, ObStat
    from es_atari.core.checkpoint import ReplicaStart
    from es_atari.core.config import Config
    from es_atari.core.rundir import RunDir

OBSTAT_FILE = "obstat_final.json"  # beside theta_final.npy: what it is played with


@dataclass(frozen=True)
class NormalisedSpec:
    """What such a kind's replica is built from."""

    config: PlayConfig  # what a replica uses of the run's config
    run_dir: str
    norm: ObNorm  # the normalisation in force, from the driver's statistics
    resume_from: str | None = None  # a checkpoint npz: start from its state, not from the seed


def read_final_norm(run_dir: Path) -> ObNorm:
    """The normalisation theta_final.npy is played with: what `finish` wrote."""
    from es_atari.blocks.obstat import ObStat

    return ObStat.from_record(runlog.read_json(run_dir / OBSTAT_FILE)).normalization()


class NormalisedObservations:
    """`replica_factory`, `broadcast` and `finish` from the statistics (a mix-in: the kind's
        `find_task` and `tasks` give the targets, whose `ob_dim` sizes them, `replica` names its
    replica class)."""

    name: str
    tasks: dict[str, Any]  # the kind's task table by name: what `resolve` lists when refusing
    unit = "timesteps"  # a gymnasium task counts its env's steps
    policy_files: tuple[str, ...] = (OBSTAT_FILE,)  # a theta is played with its statistics
    # "module:function" building the kind's MLP from (config, task), its size from the table
    policy: str

    # the task a name names, in any spelling the kind accepts; KeyError if none
    find_task: Callable[[str], Any]

    def num_params(self, config: Config, game: Any) -> int:
        from es_atari.core.kinds import lazy

        return int(lazy(self.policy)(config, game).num_params)

    def resolve(self, game: str) -> Any:
        """The kind's target (`Kind.resolve`), whose `ob_dim` sizes the statistics; a
        ConfigError naming every task if none."""
        try:
            return self.find_task(game)
        except KeyError:
            valid = f"a task of kind={self.name}: {', '.join(self.tasks)}"
            raise ConfigError(f"game={game!r} is invalid; valid: {valid}") from None

    @staticmethod
    def checkpoint_bytes(config: Config) -> int:
        return 0  # the statistics are in the manifest

    @staticmethod
    def task_fields(config: Config, task: Any) -> dict[str, Any]:
        """run.json's fields on a gymnasium task from a kind's task table (name, env_id,
        ob_dim, ac_dim, max_episode_steps), so that no env is made for them."""
        return {
            "game": task.name,
            "env_id": task.env_id,
            "ob_dim": task.ob_dim,
            "ac_dim": task.ac_dim,
            "max_episode_steps": config.env.max_episode_steps or task.max_episode_steps,
        }

    replica: str  # "module:Class" of the kind's replica, built from a NormalisedSpec

    def task_extras(self, config: Config, task: Any) -> dict[str, Any]:
        """run.json's fields beside `task_fields` (a kind's action mode)."""
        return {}

    def prepare(
        self, config: Config, task: Any, run: RunDir, n_params: int, workers: int | None
    ) -> None:
        """run.json, once, from the task table: no env is made for it."""
        if not (run.path / runlog.RUN_FILE).exists():
            fields = {**self.task_fields(config, task), **self.task_extras(config, task)}
            write_run_info(run, config, fields, n_params, workers=workers)

    def replicas(
        self, config: Config, run_dir: str, norm: ObNorm, resume_from: str | None
    ) -> Callable[[], Any]:
        """What builds the kind's replica with this normalisation (from a checkpoint's npz
        where `resume_from` names one); the class is imported here, in the driver only."""
        module, _, name = self.replica.partition(":")
        replica = getattr(importlib.import_module(module), name)
        spec = NormalisedSpec(PlayConfig.of(config), run_dir, norm, resume_from)
        return functools.partial(replica, spec)

    def replica_factory(
        self, config: Config, target: Any, run_dir: Path, start: ReplicaStart | None
    ) -> Callable[[], Any]:
        """Replicas from the seed, or from a checkpoint: its npz, and the normalisation the
        statistics kept with it give."""
        if start is None:
            return self.replicas(config, str(run_dir), self.broadcast(config, None), None)
        norm = self.broadcast(config, start.kind_state)
        return self.replicas(config, str(run_dir), norm, start.npz_path)

    def statistics(self, config: Config, kind_state: dict[str, Any] | None) -> ObStat:
        """The driver's statistics in the kind's state (None, a fresh run: the prior)."""
        from es_atari.blocks.obstat import ObStat  # numba kernels: loaded where first used

        return ObStat.of_state(kind_state, self.resolve(config.game).ob_dim)

    def broadcast(self, config: Config, kind_state: dict[str, Any] | None) -> ObNorm:
        """The normalisation the statistics give, for every replica's tell."""
        return self.statistics(config, kind_state).normalization()

    def finish(self, run: RunDir, kind_state: dict[str, Any] | None, config: Config) -> None:
        """obstat_final.json: the exact statistics theta_final.npy goes with, and its mean and
        std for a reader."""
        runlog.write_json(run.path / OBSTAT_FILE, self.statistics(config, kind_state).record())
