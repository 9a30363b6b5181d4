"""The classic-control kind's evaluation of one theta (es_atari/evaluate.py plays it): the final
theta, or a checkpoint's, with no parameter or action noise, normalised by the statistics it
goes with, `evaluate.episodes` episodes to the task's step limit."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.blocks.normalised import OBSTAT_FILE, read_final_norm
from es_atari.blocks.obstat import ObNorm, ObStat
from es_atari.classic.env import make_env, policy_for, run_episode
from es_atari.classic.tasks import task
from es_atari.core import strategy
from es_atari.core.config import Config
from es_atari.core.evaluation import env_seeds, seeded_report, seeded_result
from es_atari.core.kinds import EvaluationPlan
from es_atari.core.snapshot import EvaluationError, Theta, load_theta
from es_atari.core.streams import Stream


def evaluation_plan(config: Config, run_dir: Path, theta: Theta, out_dir: Path) -> EvaluationPlan:
    if config.evaluate.video:
        raise EvaluationError(
            "evaluate.video=true is invalid for kind=classic; valid: false (gymnasium's "
            "classic-control renderer needs pygame, which es-atari does not install)"
        )
    if theta.generation is None:
        if not (run_dir / OBSTAT_FILE).exists():
            raise EvaluationError(f"{run_dir} has no {OBSTAT_FILE}: a classic theta needs it")
        norm = read_final_norm(run_dir)
    elif theta.kind_state is None:
        raise EvaluationError(f"checkpoint {theta.generation} of {run_dir} holds no statistics")
    else:
        norm = ObStat.of_state(theta.kind_state, task(config.game).ob_dim).normalization()
    factory = functools.partial(EvaluationWorker, config, str(theta.path), norm)
    tasks = [EvaluationTask(i, s) for i, s in enumerate(env_seeds(config))]

    def report(results: list[dict[str, Any]], sha: str) -> dict[str, Any]:
        game = task(config.game)
        return {
            **seeded_report(game.name, game.env_id, results),
            "protocol": {
                "description": "no parameter or action noise, observations normalised by the "
                "statistics the theta goes with, up to the task's step limit, undiscounted "
                "return; std is the sample standard deviation over episodes",
                "episodes": config.evaluate.episodes,
                "table2": False,  # no table of the paper's: the report's Other kinds section
                "env_seed_stream": [config.seed, int(Stream.EVALUATION)],
            },
        }

    return EvaluationPlan(factory, tasks, "timesteps", report)


@dataclass(frozen=True)
class EvaluationTask:
    episode: int
    env_seed: int


class EvaluationWorker:
    """Plays one theta noise-free (a backend's worker)."""

    def __init__(self, config: Config, theta_path: str, norm: ObNorm) -> None:
        self.task = task(config.game)
        self.env = make_env(self.task, config.env.max_episode_steps)
        self.policy = policy_for(config, self.task)
        self.theta = load_theta(Path(theta_path))
        self.norm = norm

    def theta_sha256(self) -> str:
        return strategy.sha256_of(self.theta)

    def run(self, t: EvaluationTask) -> dict[str, Any]:
        rng = np.random.default_rng(0)  # not drawn from: the seed is given, no noise, no record
        out = run_episode(
            self.env, self.task, self.policy, self.theta, self.norm, rng, seed=t.env_seed
        )
        return seeded_result(t.episode, t.env_seed, out.ret, out.steps, out.truncated)

    def close(self) -> None:
        self.env.close()
