"""What every replica of the paper's Algorithm 2 holds, whatever it plays (Salimans et al. 2017,
§2.1): its own theta and Adam state, the shared noise table, and the `tell` that applies the
broadcast returns, with the gradient its machine's workers computed between them beforehand
(`share_gradient`, es_atari/core/shared_gradient.py). es_atari/atari/replica.py (Atari) and
es_atari/mujoco/replica.py (MuJoCo) add an environment, a policy and the episode a task plays.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from es_atari.core import checkpoint, runlog, strategy
from es_atari.core.config import PlayConfig, es_params
from es_atari.core.noise import NoiseTable
from es_atari.core.shared_gradient import (
    SharedGradient,
    fallback_reason,
    off_memory,
    segment_path,
    tag_of,
)
from es_atari.core.streams import Stream, generator

EVAL_MEMBER = -1  # a task whose member is EVAL_MEMBER plays the unperturbed theta


@dataclass(frozen=True)
class MemberTask:
    """What every kind's task names: a population member of a generation and its noise; a
    kind's task adds how its episode starts and ends."""

    generation: int
    member: int  # 0..2n-1 (pair member // 2; + for even, - for odd) or EVAL_MEMBER
    noise_index: int  # where the pair's eps starts in the noise table (unused for EVAL_MEMBER)

    @property
    def sign(self) -> int:
        return 0 if self.member == EVAL_MEMBER else 1 - 2 * (self.member % 2)


@dataclass(frozen=True)
class RolloutTask(MemberTask):
    """A task of a kind whose episodes end by the env or a step cap and draw from the task's own
    stream (MuJoCo, classic control): the cap, and which evaluation episode it is."""

    step_cap: int  # env steps
    eval_index: int = 0  # which of the generation's evaluation episodes (EVAL_MEMBER only)

    def rng(self, seed: int) -> np.random.Generator:
        """The rollout's stream: training member m draws from (generation, 0, m), evaluation
        episode e from (generation, 1, e); never from the worker that plays it."""
        if self.member == EVAL_MEMBER:
            return generator(seed, Stream.ROLLOUT, self.generation, 1, self.eval_index)
        return generator(seed, Stream.ROLLOUT, self.generation, 0, self.member)


class Closable(Protocol):
    def close(self) -> None: ...


class ReplicaCore:
    """The ES side of a replica. A subclass sets `env` and `run_state` (what a checkpoint
    stores beside the state: Atari's VBN batch; MuJoCo has none) and calls `start_es`."""

    env: Closable
    run_state: np.ndarray  # fixed for the run, checked on resume (Atari: the VBN batch)

    def start_es(
        self,
        config: PlayConfig,
        init_theta: np.ndarray | None,
        resume_from: str | None,
        size: int,
        run_dir: str,
    ) -> None:
        """From the seed's theta (`init_theta`), or from a checkpoint that must be this run's:
        a theta of `size` parameters and the same reference batch. `run_dir` names the
        gradient file this run's workers of one machine share."""
        noise = config.es.noise
        self.noise = NoiseTable.open(noise.cache_dir, noise.size, noise.seed)
        self.params = es_params(config)
        self.run_dir = run_dir
        self.shared: SharedGradient | None = None  # set by the first share_gradient
        if resume_from is None:
            assert init_theta is not None
            self.state = strategy.init_state(init_theta)
            return
        self.state, batch = checkpoint.load_replica_state(Path(resume_from))
        if self.state.theta.shape != (size,) or not np.array_equal(batch, self.run_state):
            raise RuntimeError(f"checkpoint {resume_from} does not belong to this run")

    def theta_sha256(self) -> str:
        return strategy.sha256_of(self.state.theta)

    def theta_for(self, task: Any) -> np.ndarray:
        """The theta `task` plays: the replica's, perturbed by the task's noise and sign."""
        if task.generation != self.state.generation:
            raise RuntimeError(
                f"task for generation {task.generation} sent to a replica at "
                f"generation {self.state.generation}"
            )
        if not task.sign:
            return self.state.theta
        return strategy.perturb(
            self.state.theta, self.noise, task.noise_index, task.sign, self.params.sigma
        )

    def share_gradient(
        self,
        generation: int,
        indices: np.ndarray,
        returns: np.ndarray,
        part: int,
        parts: int,
        machine: str,
    ) -> list[str]:
        """Compute this worker's part of the generation's gradient into its machine's file
        (the backend's split: es_atari/core/shared_gradient.py); its theta is left as it is.
        Returns why it could not share through memory ([] when it did): the driver says it
        and counts it (progress.csv's shared_fallbacks)."""
        dim = self.state.theta.size
        path = segment_path(self.run_dir, machine, dim)
        if self.shared is None or self.shared.path != path:
            if self.shared is not None:
                self.shared.close()
            try:
                self.shared = SharedGradient(path, dim)
            except OSError as e:  # no room for it: this worker's tell computes the gradient
                self.shared = None
                return [fallback_reason(path, e)]

        def compute(lo: int, hi: int) -> np.ndarray:
            return strategy.estimate_gradient(
                returns, indices, self.noise, dim, self.params, lo, hi
            )

        self.shared.write(tag_of(generation, indices, returns), part, parts, compute)
        return off_memory(path)

    def tell(
        self, generation: int, indices: np.ndarray, returns: np.ndarray, shared: Any = None
    ) -> strategy.TellInfo:
        """Apply the update, with the machine's shared gradient where it holds this
        generation's (else computed here: the same values, bit for bit); then take `shared`,
        what the kind broadcasts beside the returns (`receive`)."""
        if generation != self.state.generation:
            raise RuntimeError(f"tell for generation {generation} at {self.state.generation}")
        tag = tag_of(generation, indices, returns)
        gradient = self.shared.read(tag) if self.shared is not None else None
        self.state, info = strategy.tell(
            self.state, self.params, self.noise, indices, returns, gradient=gradient
        )
        self.receive(shared)
        return info

    def receive(self, shared: Any) -> None:
        """Take what the kind broadcasts with the tell (`Kind.broadcast`); a kind whose replicas
        need nothing beside the returns keeps this no-op."""

    def save_checkpoint(self, path: str) -> str:
        """Write this replica's ES state; return the file's sha256."""
        return checkpoint.save_replica_state(Path(path), self.state, self.run_state)

    def save_theta(self, path: str) -> None:
        runlog.save_array(Path(path), self.state.theta)

    def close(self) -> None:
        self.env.close()
        if self.shared is not None:  # the others may have it mapped still: theirs stays valid
            self.shared.close(unlink=True)
