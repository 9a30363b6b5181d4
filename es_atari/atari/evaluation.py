"""The Table 2 evaluation of an Atari theta (`python -m es_atari.evaluate RUN_DIR`): the
deterministic policy, each episode after a random number of no-op frames (up to 30), the raw
score, episodes cut at the protocol's frame cap (108,000 frames: Mnih et al. 2015); the first
episode optionally as a video."""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from es_atari.atari.env import noop_counts
from es_atari.atari.games import resolve_game
from es_atari.atari.replica import freeze, make_eval_env, run_policy
from es_atari.atari.rollout import run_episode
from es_atari.core import runlog
from es_atari.core.config import Config
from es_atari.core.evaluation import episode_fields
from es_atari.core.kinds import EvaluationPlan
from es_atari.core.snapshot import CHECKPOINT_VIDEO, Theta, load_theta
from es_atari.core.strategy import sha256_of
from es_atari.core.streams import Stream, generator
from es_atari.core.video import ScoredScreens, write_videos

VIDEO_FPS = 15  # one image per agent step of 4 emulator frames at 60 Hz: real time


def evaluation_plan(config: Config, run_dir: Path, theta: Theta, out_dir: Path) -> EvaluationPlan:
    """The workers, tasks and report of one theta's evaluation (es_atari/evaluate.py plays it)."""
    ev = config.evaluate
    game = resolve_game(config.game)
    noops = noop_counts(generator(config.seed, Stream.EVALUATION), ev.episodes, ev.noop_max)
    stem = runlog.VIDEO_FILE if theta.generation is None else CHECKPOINT_VIDEO
    video = str(out_dir / Path(stem).stem) if ev.video else None
    label = f"{game.name}, {theta.label}"
    tasks = [
        AtariEvaluationTask(i, int(n), video if i == 0 else None, label)
        for i, n in enumerate(noops)
    ]
    factory = functools.partial(
        AtariEvaluationWorker, config, game.ale_id, str(run_dir), str(theta.path)
    )

    def report(results: list[dict[str, Any]], sha: str) -> dict[str, Any]:
        return {
            "game": game.name,
            "ale_id": game.ale_id,
            **episode_fields(results, unit="frames"),
            "noops": [r["noops"] for r in results],
            "episode_frames": [r["frames"] for r in results],
            "protocol": {
                "description": "deterministic policy (theta, no noise, greedy actions), "
                "each episode starting with a random number of no-op frames, raw unclipped score; "
                "std is the sample standard deviation over episodes",
                "episodes": ev.episodes,
                "noop_max": ev.noop_max,
                "max_frames": ev.max_frames,
                "table2": ev.episodes == 10 and ev.noop_max == 30 and ev.max_frames == 108_000,
                "noop_seed": [config.seed, int(Stream.EVALUATION)],
            },
            "video": None
            if video is None
            else [f"{Path(video).name}{s}" for s in (".gif", ".mp4")],
        }

    return EvaluationPlan(factory, tasks, "frames", report)


@dataclass(frozen=True)
class AtariEvaluationTask:
    episode: int
    noops: int
    video_path: str | None = None  # write this episode's first steps here (.gif and .mp4)
    video_label: str = ""  # drawn beside the score


class AtariEvaluationWorker:
    """Plays theta, noise-free, under the evaluation protocol (a backend's worker)."""

    def __init__(
        self, config: Any, ale_id: str, run_dir: str, theta_path: str | None = None
    ) -> None:
        self.config = config
        self.env = make_eval_env(config, ale_id)
        self.policy = run_policy(config, self.env.n_actions, run_dir)
        self.theta = load_theta(Path(theta_path or Path(run_dir) / runlog.FINAL_THETA_FILE))

    def theta_sha256(self) -> str:
        return sha256_of(self.theta)

    def run(self, task: AtariEvaluationTask) -> dict[str, Any]:
        screens = ScoredScreens(self.env) if task.video_path else None
        frozen = freeze(self.policy, self.theta, self.config)
        max_screens = self.config.evaluate.video_max_steps
        # no step cap: the protocol's frame cap (the environment's) ends long episodes
        episode = run_episode(self.env, frozen, task.noops, sys.maxsize, screens, max_screens)
        if task.video_path and screens:
            stem = Path(task.video_path)
            write_videos(stem, screens, screens.scores, task.video_label, VIDEO_FPS)
        return {
            "episode": task.episode,
            "score": episode.episode_return,
            "noops": task.noops,
            "frames": episode.frames,
            "steps": episode.steps,
            "truncated": episode.truncated,
        }

    def close(self) -> None:
        self.env.close()
