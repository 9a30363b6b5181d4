"""The Atari kind (es_atari/core/kinds.py's `Kind`): the paper's A3C FF policy with virtual
batch norm (Salimans et al. 2017, §2.2) on the Table 2 games, whose reference batch is collected
once from random play before the replicas start, and the evaluate step that plays a generation's
2n perturbed episodes and theta's evaluation episodes in one map. Light to import: the emulator
and torch load where a method needs them."""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from es_atari.atari.config import SCHEMAS
from es_atari.atari.files import REFERENCE_BATCH_FILE, save_reference_batch
from es_atari.atari.games import Game, UnknownGameError, resolve_game
from es_atari.core import batches
from es_atari.core.backends import Backend
from es_atari.core.checkpoint import ReplicaStart
from es_atari.core.config import Config, ConfigError, PlayConfig
from es_atari.core.generation import Ask, Generation
from es_atari.core.kinds import lazy
from es_atari.core.replica import EVAL_MEMBER
from es_atari.core.rundir import RunDir, write_run_info
from es_atari.core.streams import Stream, generator

if TYPE_CHECKING:
    from es_atari.atari.replica import AtariTask

log = logging.getLogger("es_atari")


def generation_tasks(
    config: Config, generation: int, indices: np.ndarray, step_cap: int
) -> list[AtariTask]:
    """The population's 2n episodes (member m plays pair m // 2's noise, + for even m), then the
    unperturbed theta's evaluation episodes, each with its no-op count at reset."""
    from es_atari.atari.env import noop_counts
    from es_atari.atari.replica import AtariTask

    es, members = config.es, 2 * len(indices)  # es.population, or more (first_to_finish)
    rng = generator(config.seed, Stream.EPISODE_STARTS, generation)
    noops = noop_counts(rng, members + es.eval_episodes, config.env.noop_max)
    member_noops = noops[:members]
    if es.pair_starts == "shared":  # both members of pair i start from member 2i's draw
        member_noops = np.repeat(member_noops[::2], 2)
    tasks = [
        AtariTask(generation, m, int(indices[m // 2]), int(n), step_cap)
        for m, n in enumerate(member_noops)
    ]
    evaluation = noops[members:]
    tasks += [AtariTask(generation, EVAL_MEMBER, -1, int(n), step_cap) for n in evaluation]
    return tasks


class AtariKind:
    """The Atari side of es_atari/core/kinds.py's `Kind`: A3C FF with VBN, whose reference batch
    is collected once, on the Table 2 games."""

    name = "atari"
    schemas = SCHEMAS
    budgets = ("smoke", "local", "survey", "paper", "paper_lengths")  # conf/budget/ presets
    unit = "frames"
    packages = ("torch", "ale-py", "gymnasium", "opencv-python-headless")
    policy_files = (REFERENCE_BATCH_FILE,)
    keys_added_later: ClassVar[dict[str, Any]] = {
        "es.pair_starts": "independent",
        "es.update": "openai",
        "es.top_directions": None,
        "es.batch_rule": "members",
        "es.draw": 2.0,
    }

    @staticmethod
    def resolve(game: str) -> Game:
        """The game `game` names; a ConfigError with the closest names if none."""
        try:
            return resolve_game(game)
        except UnknownGameError as e:
            raise ConfigError(str(e)) from None

    validate = staticmethod(lazy("es_atari.atari.validation:validate"))

    @staticmethod
    def play(config: Config, backend: Backend, ask: Ask) -> Generation:
        """The population's episodes and theta's evaluation episodes, in one map (Atari keeps
        no state of its own between generations)."""
        tasks = generation_tasks(config, ask.generation, ask.indices, ask.cap)
        if config.es.batch_rule == "first_to_finish":  # the population's pairs, whichever
            members = 2 * len(ask.indices)
            whole = config.es.population // 2
            played = batches.play(
                backend, tasks[:members], tasks[members:], lambda p, _: p >= whole, ask.replay
            )
            return batches.generation_of(ask.generation, played)
        return Generation.of(ask.generation, backend.map(tasks), config.es.population)

    @staticmethod
    def num_params(config: Config, game: Game) -> int:
        from es_atari.atari.replica import make_policy

        return make_policy(config, game.n_actions).num_params

    @staticmethod
    def checkpoint_bytes(config: Config) -> int:
        env, pol = config.env, config.policy  # the VBN reference batch, uint8 frames
        return pol.reference_batch_size * env.frame_stack * env.screen_size**2

    @staticmethod
    def prepare(
        config: Config, game: Game, run: RunDir, n_params: int, workers: int | None
    ) -> None:
        if not (run.path / REFERENCE_BATCH_FILE).exists():
            _collect_reference_batch(config, game, run, n_params, workers)

    @staticmethod
    def replica_factory(
        config: Config, game: Game, run_dir: Path, start: ReplicaStart | None
    ) -> Callable[[], Any]:
        from es_atari.atari.replica import Replica, ReplicaSpec

        npz = start.npz_path if start else None
        spec = ReplicaSpec(PlayConfig.of(config), game.ale_id, str(run_dir), npz)
        return functools.partial(Replica, spec)

    @staticmethod
    def broadcast(config: Config, kind_state: dict[str, Any] | None) -> None:
        return None  # the VBN batch is fixed for the run: the returns are all a tell needs

    @staticmethod
    def finish(run: RunDir, kind_state: dict[str, Any] | None, config: Config) -> None:
        return None  # theta_final.npy (the core's) and vbn_reference.npz are the whole policy

    evaluation = staticmethod(lazy("es_atari.atari.evaluation:evaluation_plan"))


ATARI = AtariKind()


def _collect_reference_batch(
    config: Config, game: Game, run: RunDir, n_params: int, workers: int | None
) -> None:
    """The VBN reference batch, from random play seeded by the config; and run.json."""
    from es_atari.atari.replica import make_env
    from es_atari.atari.rollout import collect_reference_batch

    env = make_env(config, game.ale_id)
    rng = generator(config.seed, Stream.RUN_SETUP)
    pol = config.policy
    batch, frames = collect_reference_batch(
        env, pol.reference_batch_size, pol.reference_keep_prob, rng, config.env.noop_max
    )
    env.close()
    save_reference_batch(run.path / REFERENCE_BATCH_FILE, batch)
    fields = {"game": game.name, "ale_id": game.ale_id, "n_actions": game.n_actions}
    write_run_info(run, config, fields, n_params, workers=workers, reference_batch_frames=frames)
    log.info(
        "%s (%s): %d actions; VBN batch of %d from %s random-play frames",
        game.name,
        game.ale_id,
        game.n_actions,
        len(batch),
        f"{frames:,}",
    )
