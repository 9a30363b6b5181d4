"""A classic-control replica (es_atari/core/replica.py's `ReplicaCore` plus an env and the MLP):
it plays one training or evaluation rollout per task and takes the normalisation broadcast
with each tell."""

from __future__ import annotations

import time
from dataclasses import dataclass

import gymnasium
import numpy as np

from es_atari.blocks.normalised import NormalisedSpec
from es_atari.blocks.obstat import ObNorm, ObStat
from es_atari.classic.env import make_env, policy_for, run_episode
from es_atari.classic.tasks import task
from es_atari.core.generation import Episode
from es_atari.core.replica import EVAL_MEMBER, ReplicaCore, RolloutTask

NO_RUN_STATE = np.zeros((0,), np.uint8)  # nothing fixed for the run beside theta


@dataclass(frozen=True)
class ClassicResult:
    task: RolloutTask
    episode: Episode
    seconds: float
    cpu_seconds: float
    obstat: ObStat | None


class ClassicReplica(ReplicaCore):
    env: gymnasium.Env
    run_state = NO_RUN_STATE

    def __init__(self, spec: NormalisedSpec) -> None:
        cfg = self.config = spec.config
        self.task = task(cfg.game)
        self.env = make_env(self.task, cfg.env.max_episode_steps)
        self.policy = policy_for(cfg, self.task)
        self.norm = spec.norm
        init = None if spec.resume_from else self.policy.init(cfg.seed)
        self.start_es(cfg, init, spec.resume_from, self.policy.num_params, spec.run_dir)

    def run(self, t: RolloutTask) -> ClassicResult:
        start, cpu = time.perf_counter(), time.process_time()
        training = t.member != EVAL_MEMBER
        out = run_episode(
            self.env, self.task, self.policy, self.theta_for(t), self.norm,
            t.rng(self.config.seed),
            action_noise=self.config.policy.ac_noise_std if training else 0.0,
            step_cap=t.step_cap,
            record_prob=self.config.es.calc_obstat_prob if training else 0.0,
        )  # fmt: skip
        episode = Episode(out.ret, out.steps, out.steps, out.truncated)
        seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu
        return ClassicResult(t, episode, seconds, cpu_seconds, out.obstat)

    def receive(self, shared: ObNorm) -> None:
        """The next generation's normalisation (Kind.broadcast)."""
        self.norm = shared
