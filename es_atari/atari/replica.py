"""One replica of the paper's Algorithm 2: its own theta and optimizer state, an emulator, and
the policy. Backends run one replica per worker (or one in-process); the driver talks to them in
scalars only: a task names a population member, its noise-table index and its episode start,
and a result carries back a return; then the driver broadcasts every return and each replica
applies the same `tell` itself.

A replica is built from a `ReplicaSpec`: the run's config and its directory. It derives its
initial theta from the config's seed and reads the VBN reference batch from the run directory,
so no parameter vector crosses a process boundary, not even at start-up.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from es_atari.atari.env import AtariEnv, Preprocessing
from es_atari.atari.files import REFERENCE_BATCH_FILE, load_reference_batch
from es_atari.atari.policy import AtariPolicy, FrozenPolicy, TorchFrozenPolicy
from es_atari.atari.rollout import run_episode
from es_atari.core.config import Config, PlayConfig
from es_atari.core.generation import Episode
from es_atari.core.replica import MemberTask, ReplicaCore


@dataclass(frozen=True)
class ReplicaSpec:
    config: PlayConfig  # what a replica uses of the run's config
    ale_id: str
    run_dir: str
    resume_from: str | None = None  # a checkpoint npz: start from its state, not from the seed


@dataclass(frozen=True)
class AtariTask(MemberTask):
    noops: int  # no-op frames at reset
    step_cap: int  # agent steps


@dataclass(frozen=True)
class AtariResult:
    task: AtariTask
    episode: Episode
    seconds: float  # time the replica spent on the task (perturbation, VBN, episode)
    cpu_seconds: float = 0.0  # its process's CPU time on the task (time.process_time)


def make_env(config: Config | PlayConfig, ale_id: str) -> AtariEnv:
    """The training environment: `config.env` as it stands."""
    return AtariEnv(ale_id, Preprocessing(**asdict(config.env)), seed=config.seed)


def make_eval_env(config: Config, ale_id: str) -> AtariEnv:
    """The Table 2 evaluation environment: `config.env` under the `config.evaluate` protocol.

    The evaluation's frame cap replaces training's, and its no-op range must fit inside the
    environment's (reset refuses a no-op count above `noop_max`).
    """
    env, protocol = asdict(config.env), config.evaluate
    eval_env = dict(
        env,
        max_episode_frames=protocol.max_frames,
        noop_max=max(env["noop_max"], protocol.noop_max),
    )
    return AtariEnv(ale_id, Preprocessing(**eval_env), seed=config.seed)


def make_policy(config: Config | PlayConfig, n_actions: int) -> AtariPolicy:
    env, pol = config.env, config.policy
    return AtariPolicy(n_actions, env.frame_stack, env.screen_size, pol.padding, pol.vbn_epsilon)


def run_policy(config: Config | PlayConfig, n_actions: int, run_dir: str | Path) -> AtariPolicy:
    """The run's policy, with the VBN reference batch its run directory holds."""
    policy = make_policy(config, n_actions)
    policy.set_reference_batch(load_reference_batch(Path(run_dir) / REFERENCE_BATCH_FILE))
    return policy


def freeze(
    policy: AtariPolicy, theta: np.ndarray, config: Config | PlayConfig
) -> FrozenPolicy | TorchFrozenPolicy:
    """The policy for one episode of `theta`, VBN statistics refreshed, as the config asks."""
    return policy.freeze(theta, config.policy.forward, config.policy.refresh_every)


class Replica(ReplicaCore):
    """An Atari replica: the emulator and the A3C FF policy with its VBN reference batch."""

    env: AtariEnv

    def __init__(self, spec: ReplicaSpec) -> None:
        cfg = self.config = spec.config
        self.env = make_env(cfg, spec.ale_id)
        self.policy = run_policy(cfg, self.env.n_actions, spec.run_dir)
        batch = self.policy.reference_batch
        assert batch is not None, "run_policy sets it"
        self.run_state = batch  # the VBN batch: a resume must find it
        init = None if spec.resume_from else self.policy.init_theta(cfg.seed)
        self.start_es(cfg, init, spec.resume_from, self.policy.num_params, spec.run_dir)

    def run(self, task: AtariTask) -> AtariResult:
        start, cpu = time.perf_counter(), time.process_time()
        theta = self.theta_for(task)
        episode = run_episode(
            self.env, freeze(self.policy, theta, self.config), task.noops, task.step_cap
        )
        seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu
        return AtariResult(task, episode, seconds, cpu_seconds)
