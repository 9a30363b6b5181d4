"""One replica of the paper's Algorithm 2 for the MuJoCo tasks (Table 1, arXiv:1703.03864 §4.1),
and the worker that evaluates a finished MuJoCo run.

As es_atari/atari/replica.py does for Atari: a replica holds its own theta and Adam state, an env and
the MLP; a task names a population member, its noise-table index and its step cap, and the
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
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.core import runlog, strategy
from es_atari.core.config import Config
from es_atari.core.replica import EVAL_MEMBER, ReplicaCore
from es_atari.core.streams import Stream, generator
from es_atari.mujoco.env import MujocoEnv, Task, run_episode, task
from es_atari.mujoco.obstat import ObNorm, ObStat
from es_atari.mujoco.policy import MLP

NO_REFERENCE_BATCH = np.zeros((0,), np.uint8)  # a checkpoint's VBN slot: no VBN for MuJoCo


@dataclass(frozen=True)
class MujocoSpec:
    config: Config
    run_dir: str
    norm: ObNorm  # the observation normalisation in force: from the driver's statistics
    resume_from: str | None = None  # a checkpoint npz: start from its state, not from the seed


@dataclass(frozen=True)
class MujocoTask:
    generation: int
    member: int  # 0..2n-1 (pair member // 2; + for even, - for odd) or EVAL_MEMBER
    noise_index: int  # where the pair's eps starts in the noise table (unused for EVAL_MEMBER)
    step_cap: int  # env steps
    eval_index: int = 0  # which of the generation's evaluation episodes (EVAL_MEMBER only)

    @property
    def sign(self) -> int:
        return 0 if self.member == EVAL_MEMBER else 1 - 2 * (self.member % 2)


@dataclass(frozen=True)
class Episode:
    """A rollout in the fields the training loop reads (es_atari/atari/rollout.py's Episode)."""

    episode_return: float
    steps: int  # env steps (timesteps)
    frames: int  # the same: for MuJoCo a frame is a timestep
    truncated: bool  # stopped by the step cap, not by the env terminating


@dataclass(frozen=True)
class MujocoResult:
    task: MujocoTask
    episode: Episode
    seconds: float
    obstat: ObStat | None  # this rollout's observation increments, if it recorded


def rollout_rng(seed: int, t: MujocoTask) -> np.random.Generator:
    """A task's stream: training member m is (generation, 0, m), evaluation episode e is
    (generation, 1, e)."""
    if t.member == EVAL_MEMBER:
        return generator(seed, Stream.ROLLOUT, t.generation, 1, t.eval_index)
    return generator(seed, Stream.ROLLOUT, t.generation, 0, t.member)


def make_env(config: Config) -> MujocoEnv:
    env = config.env
    return MujocoEnv(
        task(config.game).env_id,
        max_episode_steps=env.max_episode_steps,
        clip_actions=env.clip_actions,
    )


def make_policy(config: Config, game: Task, env: MujocoEnv | None = None) -> MLP:
    """The run's MLP for `env` (built here if not given): the paper's 64-64 tanh network, with
    the task's action mode unless policy.ac_bins overrides it."""
    if env is None:
        with MujocoEnv(game.env_id) as built:
            return make_policy(config, game, built)
    ac_bins = config.policy.ac_bins or game.ac_bins
    return MLP.for_env(env.ob_dim, env.ac_low, env.ac_high, ac_bins, tuple(config.policy.hidden))


class MujocoReplica(ReplicaCore):
    """A MuJoCo replica: the env, the MLP and the observation normalisation in force."""

    reference_batch = NO_REFERENCE_BATCH

    def __init__(self, spec: MujocoSpec) -> None:
        cfg = self.config = spec.config
        self.env = make_env(cfg)
        self.policy = make_policy(cfg, task(cfg.game), self.env)
        self.norm = spec.norm
        init = None if spec.resume_from else self.policy.init(cfg.seed)
        self.start_es(cfg, init, spec.resume_from, self.policy.num_params)

    def run(self, t: MujocoTask) -> MujocoResult:
        start = time.perf_counter()
        theta = self.theta_for(t)
        training = t.member != EVAL_MEMBER
        out = run_episode(
            self.env,
            self.policy,
            theta,
            self.norm,
            rollout_rng(self.config.seed, t),
            self.config.policy.ac_noise_std if training else 0.0,
            t.step_cap,
            record_prob=self.config.es.calc_obstat_prob if training else 0.0,
        )
        episode = Episode(out.ret, out.steps, out.steps, out.truncated)
        return MujocoResult(t, episode, time.perf_counter() - start, out.obstat)

    def tell(  # type: ignore[override]
        self, generation: int, indices: np.ndarray, returns: np.ndarray, norm: ObNorm
    ) -> strategy.TellInfo:
        """The update from the broadcast returns, and the normalisation of the next generation
        (the reference's master sets it after the update: es.py run_master, set_ob_stat)."""
        info = super().tell(generation, indices, returns)
        self.norm = norm
        return info


# --- the statistics a run's theta goes with --------------------------------------------------


def initial_obstat(config: Config) -> ObStat:
    """The master's starting statistic (sum 0, sumsq and count 1e-2: es.py run_master)."""
    with make_env(config) as env:
        return ObStat.initial(env.ob_dim)


def obstat_of(config: Config, saved: dict[str, Any] | None) -> ObStat:
    """The driver's statistics from a checkpoint's `driver.obstat` (None: a fresh run)."""
    return initial_obstat(config) if saved is None else ObStat.from_dict(saved)


def write_final_obstat(path: Path, stat: ObStat) -> None:
    """obstat_final.json: the exact statistics theta_final.npy goes with, and its mean / std."""
    norm = stat.normalization()
    runlog.write_json(
        path,
        {
            "count": stat.n,  # observations recorded, plus the prior 1e-2
            "mean": norm.mean.tolist(),
            "std": norm.std.tolist(),
            "exact": stat.to_dict(),  # es_atari/mujoco/obstat.py ObStat.from_dict
        },
    )


def read_final_norm(run_dir: Path) -> ObNorm:
    return ObStat.from_dict(runlog.read_json(run_dir / runlog.OBSTAT_FILE)["exact"]).normalization()


# --- evaluation (python -m es_atari.evaluate RUN_DIR) ----------------------------------------


@dataclass(frozen=True)
class EvaluationTask:
    episode: int
    env_seed: int


class MujocoEvaluationWorker:
    """Plays the final theta (or a checkpoint's: `theta_path` and its `obstat`), noise-free (no
    parameter or action noise), normalised by the statistics it goes with, to the env's own
    step limit (a backend's worker)."""

    def __init__(
        self,
        config: Config,
        run_dir: str,
        theta_path: str | None = None,
        obstat: dict[str, Any] | None = None,
    ) -> None:
        from es_atari.core.snapshot import load_theta

        self.config = config
        self.env = make_env(config)
        self.policy = make_policy(config, task(config.game), self.env)
        self.theta = load_theta(Path(theta_path or Path(run_dir) / runlog.FINAL_THETA_FILE))
        if obstat is None:
            self.norm = read_final_norm(Path(run_dir))
        else:
            self.norm = ObStat.from_dict(obstat).normalization()

    def theta_sha256(self) -> str:
        return strategy.sha256_of(self.theta)

    def run(self, t: EvaluationTask) -> dict[str, Any]:
        rng = np.random.default_rng(0)  # not drawn from: the seed is given, no noise, no record
        out = run_episode(self.env, self.policy, self.theta, self.norm, rng, seed=t.env_seed)
        return {
            "episode": t.episode,
            "score": out.ret,
            "env_seed": t.env_seed,
            "steps": out.steps,
            "truncated": out.truncated,
        }

    def close(self) -> None:
        self.env.close()


def evaluation_tasks(config: Config) -> list[EvaluationTask]:
    """`evaluate.episodes` episodes, env seeds from the evaluation's own stream."""
    rng = generator(config.seed, Stream.EVALUATION)
    seeds = rng.integers(2**31, size=config.evaluate.episodes)
    return [EvaluationTask(i, int(s)) for i, s in enumerate(seeds)]


def evaluation_report(config: Config, results: list[dict[str, Any]], sha: str) -> dict[str, Any]:
    """eval.json's fields for a MuJoCo run (es_atari/evaluate.py adds the common ones)."""
    t = task(config.game)
    scores = np.array([r["score"] for r in results], dtype=np.float64)
    with make_env(config) as env:
        max_steps = env.max_episode_steps
    return {
        "game": t.name,
        "env_id": t.env_id,
        "mean": float(scores.mean()),
        "std": float(scores.std(ddof=1)) if len(scores) > 1 else 0.0,
        "min": float(scores.min()),
        "max": float(scores.max()),
        "scores": scores.tolist(),
        "env_seeds": [r["env_seed"] for r in results],
        "episode_steps": [r["steps"] for r in results],
        "truncated": [r["truncated"] for r in results],
        "frames": int(sum(r["steps"] for r in results)),  # MuJoCo: frames are timesteps
        "protocol": {
            "description": "final theta, no parameter or action noise, observations "
            "normalised by the run's final statistics (obstat_final.json), up to the env's "
            "step limit, undiscounted return; std is the sample standard deviation over "
            "episodes",
            "episodes": config.evaluate.episodes,
            "max_steps": max_steps,
            "table2": False,  # an Atari protocol; MuJoCo's Table 1 reads the learning curves
            "env_seed_stream": [config.seed, int(Stream.EVALUATION)],
        },
        "theta": runlog.FINAL_THETA_FILE,
        "theta_sha256": sha,
        "obstat": runlog.OBSTAT_FILE,
    }
