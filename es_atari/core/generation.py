"""One generation as the training loop sees it: the results of its evaluate step, computed
once (`Generation`), and what a kind of environment supplies around the loop (`Kind`: Atari's in
es_atari/atari/kind.py, MuJoCo's in es_atari/mujoco/kind.py)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from es_atari.atari.replica import Result
from es_atari.core.backends import Backend
from es_atari.core.checkpoint import DriverState
from es_atari.core.config import Config
from es_atari.core.rundir import RunDir


class NonFiniteError(RuntimeError):
    """A return, the update or theta is not finite; nothing non-finite is checkpointed."""


@dataclass(frozen=True)
class Generation:
    """One generation's results, split into the population (member order) and the evaluation
    of the unperturbed theta; the figures the update and the log need, computed once."""

    population: list[Result]
    evaluation: list[Result]
    returns: np.ndarray  # float64, member order
    lengths: np.ndarray  # agent steps, member order
    frames: int  # counted towards the budget (MuJoCo: timesteps of every rollout)
    eval_frames: int
    busy_s: float
    steps: int  # agent steps counted (Atari: the population's; MuJoCo: every rollout's)
    shared: tuple[Any, ...] = ()  # broadcast with tell after the returns (MuJoCo: the ob norm)
    obstat: dict[str, Any] | None = None  # the driver's statistics after it (MuJoCo)

    @classmethod
    def of(cls, generation: int, results: list[Result], population: int) -> Generation:
        pop, evals = results[:population], results[population:]  # map keeps task order
        returns = np.array([r.episode.episode_return for r in pop], dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(returns))
        if bad.size:
            raise NonFiniteError(
                f"generation {generation}: member {bad[0]}'s return is {returns[bad[0]]}; "
                "stopped before the update"
            )
        return cls(
            population=pop,
            evaluation=evals,
            returns=returns,
            lengths=np.array([r.episode.steps for r in pop]),
            frames=sum(r.episode.frames for r in pop),
            eval_frames=sum(r.episode.frames for r in evals),
            busy_s=sum(r.seconds for r in results),
            steps=sum(r.episode.steps for r in pop),
        )

    @property
    def returns_by_pair(self) -> np.ndarray:
        return self.returns.reshape(-1, 2)  # [+eps, -eps] per pair

    @property
    def pairs(self) -> int:
        return len(self.population) // 2


class Kind(Protocol):
    """What differs between Atari and MuJoCo: the policy's size, what a run writes once before
    its replicas start, a replica factory (from the seed or a checkpoint manifest), `play` (the
    evaluate step) and what the evaluation reads at the end (the loop around them does not)."""

    play: Callable[..., Generation]  # (config, backend, generation, indices, cap, driver)

    def num_params(self, config: Config, game: Any) -> int: ...
    def prepare(self, config: Config, game: Any, run: RunDir, n: int, workers: int) -> None: ...
    def replica_factory(
        self, config: Config, game: Any, run_dir: Path, resume: dict[str, Any] | None
    ) -> Callable[[], Any]: ...
    def finish(
        self, backend: Backend, run: RunDir, driver: DriverState, config: Config
    ) -> None: ...
