"""One generation as the training loop sees it: the episodes of its evaluate step as every kind
reports them (`Episode`, `Result`), and their figures computed once (`Generation`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class Episode:
    """One episode in the fields the loop reads, whatever the kind."""

    episode_return: float  # the raw score (Atari) or the undiscounted return (MuJoCo)
    steps: int  # agent steps chosen by the policy (MuJoCo: env steps, the timesteps)
    frames: int  # Atari: every emulated frame, no-ops and FIRE at reset included; MuJoCo: steps
    truncated: bool  # stopped by a step or frame cap, not by the game or the env


class Result(Protocol):
    """What a replica returns for one task (a kind's result type may carry more)."""

    @property
    def episode(self) -> Episode: ...
    @property
    def seconds(self) -> float: ...  # the replica's time on the task
    @property
    def cpu_seconds(self) -> float: ...  # its process's CPU time on it (other load excluded)


@dataclass(frozen=True)
class Ask:
    """What the loop asks a kind's evaluate step (`Kind.play`) to play: the generation, its
    antithetic pairs' noise indices (strategy.ask's, in pair order), the episode cap in force
    and the kind's own state before the generation (None: a fresh run's, or a kind without)."""

    generation: int
    indices: np.ndarray
    cap: int
    kind_state: dict[str, Any] | None = None
    replay: np.ndarray | None = None  # first_to_finish: a resumed run's logged pairs to play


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
    cpu_s: float  # the workers' CPU time on the tasks: what the generation cost, whatever else ran
    steps: int  # agent steps counted (Atari: the population's; MuJoCo: every rollout's)
    # the kind's state after this generation (checkpoint.DriverState.kind_state); None: none
    kind_state: dict[str, Any] | None = None
    maps: int = 1  # the backend's maps (driver-wide barriers) this generation took
    unused_episodes: int = 0  # played for this theta but beyond the batch: not in the update
    # first_to_finish (es_atari/core/batches.py): the batch's pairs, sorted (None: the first
    # `pairs` of the ask's), and its members dealt but cut short or never played
    pair_ids: np.ndarray | None = None
    cut_episodes: int = 0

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
            cpu_s=sum(r.cpu_seconds for r in results),
            steps=sum(r.episode.steps for r in pop),
        )

    @property
    def returns_by_pair(self) -> np.ndarray:
        return self.returns.reshape(-1, 2)  # [+eps, -eps] per pair

    @property
    def pairs(self) -> int:
        return len(self.population) // 2

    def used(self, indices: np.ndarray) -> np.ndarray:
        """The noise indices of the batch's pairs, in the order of returns_by_pair."""
        return indices[: self.pairs] if self.pair_ids is None else indices[self.pair_ids]
