"""One replica of the seed's Algorithm 2: its own theta and optimizer state, an emulator, and
the policy. Backends run one replica per worker (or one in-process); the driver talks to them in
scalars only: it hands out member numbers and gets back returns, then broadcasts every return
and each replica applies the same `tell` itself.

A replica is built from a `ReplicaSpec`: the run's resolved config and its directory. It
derives its initial theta from the config's seed and reads the VBN reference batch from the run
directory, so no parameter vector crosses a process boundary, not even at start-up.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from es_atari import checkpoint, strategy
from es_atari.atari import AtariEnv, Preprocessing
from es_atari.noise import NoiseTable
from es_atari.policy import AtariPolicy
from es_atari.rollout import Episode, run_episode
from es_atari.runlog import REFERENCE_BATCH_FILE, load_reference_batch

EVAL_MEMBER = -1  # a task whose member is EVAL_MEMBER plays the unperturbed theta


@dataclass(frozen=True)
class ReplicaSpec:
    config: dict[str, Any]  # the resolved run config (plain containers, picklable)
    ale_id: str
    run_dir: str
    resume_from: str | None = None  # a checkpoint npz: start from its state, not from the seed


@dataclass(frozen=True)
class Task:
    generation: int
    member: int  # 0..2n-1 (pair member // 2, sign + for even, - for odd) or EVAL_MEMBER
    noops: int  # no-op frames at reset
    step_cap: int  # agent steps
    slot: int = 0  # which evaluation episode, for EVAL_MEMBER tasks


@dataclass(frozen=True)
class Result:
    task: Task
    episode: Episode
    seconds: float  # time the replica spent on the task (perturbation, VBN, episode)


def es_params(config: dict[str, Any]) -> strategy.ESParams:
    es = config["es"]
    return strategy.ESParams(
        population=es["population"],
        sigma=es["sigma"],
        learning_rate=es["learning_rate"],
        beta1=es["beta1"],
        beta2=es["beta2"],
        adam_epsilon=es["adam_epsilon"],
        l2=es["l2"],
        rank_ties=es["rank_ties"],
        seed=config["seed"],
    )


def make_env(config: dict[str, Any], ale_id: str) -> AtariEnv:
    """The training environment: `config.env` as it stands."""
    return AtariEnv(ale_id, Preprocessing(**config["env"]), seed=config["seed"])


def make_eval_env(config: dict[str, Any], ale_id: str) -> AtariEnv:
    """The Table 2 evaluation environment: `config.env` under the `config.evaluate` protocol.

    The evaluation's frame cap replaces training's, and its no-op range must fit inside the
    environment's (reset refuses a no-op count above `noop_max`).
    """
    env, protocol = config["env"], config["evaluate"]
    eval_env = dict(
        env,
        max_episode_frames=protocol["max_frames"],
        noop_max=max(env["noop_max"], protocol["noop_max"]),
    )
    return AtariEnv(ale_id, Preprocessing(**eval_env), seed=config["seed"])


def make_policy(config: dict[str, Any], n_actions: int) -> AtariPolicy:
    env, pol = config["env"], config["policy"]
    return AtariPolicy(
        n_actions, env["frame_stack"], env["screen_size"], pol["padding"], pol["vbn_epsilon"]
    )


class Replica:
    def __init__(self, spec: ReplicaSpec) -> None:
        # One thread each: workers are processes, one per core, and identical thread counts
        # keep every replica's arithmetic identical.
        torch.set_num_threads(1)
        cv2.setNumThreads(1)
        cfg = self.config = spec.config
        self.env = make_env(cfg, spec.ale_id)
        self.policy = make_policy(cfg, self.env.n_actions)
        self.reference_batch = load_reference_batch(Path(spec.run_dir) / REFERENCE_BATCH_FILE)
        self.policy.set_reference_batch(self.reference_batch)
        noise = cfg["es"]["noise"]
        self.noise = NoiseTable.open(noise["cache_dir"], noise["size"], noise["seed"])
        self.params = es_params(cfg)
        if spec.resume_from is None:
            self.state = strategy.init_state(self.policy.init_theta(cfg["seed"]))
        else:
            self.state, batch = checkpoint.load_replica_state(Path(spec.resume_from))
            if self.state.theta.shape != (self.policy.num_params,) or not np.array_equal(
                batch, self.reference_batch
            ):
                raise RuntimeError(f"checkpoint {spec.resume_from} does not belong to this run")
        self._ask()

    def _ask(self) -> None:
        self.indices = strategy.ask(self.state, self.params, self.noise.size, self.state.theta.size)

    @property
    def theta_sha256(self) -> str:
        return strategy.sha256_of(self.state.theta)

    def run(self, task: Task) -> Result:
        if task.generation != self.state.generation:
            raise RuntimeError(
                f"task for generation {task.generation} sent to a replica at "
                f"generation {self.state.generation}"
            )
        start = time.perf_counter()
        if task.member == EVAL_MEMBER:
            theta = self.state.theta
        else:
            pair, sign = divmod(task.member, 2)
            theta = strategy.perturb(
                self.state.theta,
                self.noise,
                int(self.indices[pair]),
                1 - 2 * sign,
                self.params.sigma,
            )
        episode = self.play(theta, task.noops, task.step_cap)
        return Result(task, episode, time.perf_counter() - start)

    def play(self, theta: np.ndarray, noops: int, step_cap: int) -> Episode:
        """One greedy episode of the policy with parameters `theta` (VBN statistics refreshed)."""
        pol = self.config["policy"]
        frozen = self.policy.freeze(theta, pol["forward"], pol["refresh_every"])
        return run_episode(self.env, frozen, noops, step_cap)

    def tell(self, generation: int, returns: np.ndarray) -> strategy.TellInfo:
        if generation != self.state.generation:
            raise RuntimeError(f"tell for generation {generation} at {self.state.generation}")
        self.state, info = strategy.tell(self.state, self.params, self.noise, self.indices, returns)
        self._ask()
        return info

    def save_checkpoint(self, path: str) -> str:
        """Write this replica's ES state; return the file's sha256."""
        return checkpoint.save_replica_state(Path(path), self.state, self.reference_batch)

    def save_theta(self, path: str) -> None:
        from es_atari.runlog import save_array

        save_array(Path(path), self.state.theta)
