"""One replica of the paper's Algorithm 2 for the MuJoCo tasks (Table 1, arXiv:1703.03864 §4.1),
and the worker that evaluates a finished MuJoCo run.

As es_atari/atari/replica.py does for Atari: a replica holds its own theta and Adam state, an
env and the MLP; a task names a population member, its noise-table index and its step cap, and the
result carries back a return, a step count and, for the 1% of training rollouts that record
them, the rollout's observation-statistics increments (per-dimension sums: never parameters).
The driver merges those in task order and broadcasts the resulting normalisation with `tell`,
so every replica normalises observations identically, and `tell` applies the same update.

The rollout follows the reference code (openai/evolution-strategies-starter, es_distributed/
es.py `run_worker`, `rollout_and_update_ob_stat`; policies.py `MujocoPolicy`): training rollouts
add N(0, ac_noise_std^2) to every action and record with probability calc_obstat_prob;
evaluation rollouts (the unperturbed theta) have neither. Every draw of a rollout comes from its
own stream (es_atari/core/streams.py ROLLOUT), keyed by generation and task, so an episode does not
depend on which worker plays it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from es_atari.blocks.mlp import MLP
from es_atari.blocks.normalised import NormalisedSpec
from es_atari.blocks.obstat import ObNorm, ObStat
from es_atari.core.config import Config, PlayConfig
from es_atari.core.generation import Episode
from es_atari.core.replica import EVAL_MEMBER, ReplicaCore, RolloutTask
from es_atari.mujoco.env import MujocoEnv, run_episode
from es_atari.mujoco.tasks import ControlTask, task

NO_RUN_STATE = np.zeros((0,), np.uint8)  # a checkpoint's slot for Atari's VBN batch: empty


class MujocoTask(RolloutTask):
    """A MuJoCo rollout: its env steps capped, its draws from its own stream."""


@dataclass(frozen=True)
class MujocoResult:
    task: MujocoTask
    episode: Episode
    seconds: float
    obstat: ObStat | None  # this rollout's observation increments, if it recorded
    cpu_seconds: float = 0.0  # its process's CPU time on the task (time.process_time)


def make_env(config: Config | PlayConfig, **make_kwargs: Any) -> MujocoEnv:
    """The run's env; `make_kwargs` go to gymnasium.make (a video's render mode and size)."""
    env = config.env
    return MujocoEnv(
        task(config.game).env_id,
        max_episode_steps=env.max_episode_steps,
        clip_actions=env.clip_actions,
        **make_kwargs,
    )


def make_policy(config: Config | PlayConfig, game: ControlTask) -> MLP:
    """The run's MLP, sized from the task table: the paper's 64-64 tanh network, with the task's
    action mode unless policy.ac_bins overrides it."""
    ac_bins = config.policy.ac_bins or game.ac_bins
    return MLP.for_env(game.ob_dim, game.ac_low, game.ac_high, ac_bins, tuple(config.policy.hidden))


class MujocoReplica(ReplicaCore):
    """A MuJoCo replica: the env, the MLP and the observation normalisation in force."""

    env: MujocoEnv
    run_state = NO_RUN_STATE

    def __init__(self, spec: NormalisedSpec) -> None:
        cfg = self.config = spec.config
        self.env = make_env(cfg)
        self.policy = make_policy(cfg, task(cfg.game))
        self.norm = spec.norm
        init = None if spec.resume_from else self.policy.init(cfg.seed)
        self.start_es(cfg, init, spec.resume_from, self.policy.num_params, spec.run_dir)

    def run(self, t: MujocoTask) -> MujocoResult:
        start, cpu = time.perf_counter(), time.process_time()
        theta = self.theta_for(t)
        training = t.member != EVAL_MEMBER
        out = run_episode(
            self.env,
            self.policy,
            theta,
            self.norm,
            t.rng(self.config.seed),
            self.config.policy.ac_noise_std if training else 0.0,
            t.step_cap,
            record_prob=self.config.es.calc_obstat_prob if training else 0.0,
        )
        # The training return the update sees: the task's, less es.reward_shift a step (ARS's
        # shift of Humanoid's survival bonus); evaluation episodes keep the task's own.
        ret = out.ret - self.config.es.reward_shift * out.steps if training else out.ret
        episode = Episode(ret, out.steps, out.steps, out.truncated)
        seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu
        return MujocoResult(t, episode, seconds, out.obstat, cpu_seconds)

    def receive(self, shared: ObNorm) -> None:
        """The normalisation of the next generation, broadcast with the tell (the reference's
        master sets it after the update: es.py run_master, set_ob_stat)."""
        self.norm = shared
