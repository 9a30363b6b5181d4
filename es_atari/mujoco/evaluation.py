"""The evaluation of a finished MuJoCo run (`python -m es_atari.evaluate RUN_DIR`): theta, no
parameter or action noise, normalised by the statistics it goes with (obstat_final.json, or the
checkpoint's), `evaluate.episodes` episodes to the env's step limit, each from an env seed of
the evaluation's own stream."""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.blocks.obstat import ObStat
from es_atari.core import runlog, strategy
from es_atari.core.config import Config
from es_atari.core.evaluation import env_seeds, seeded_report, seeded_result
from es_atari.core.kinds import EvaluationPlan
from es_atari.core.snapshot import CHECKPOINT_VIDEO, EvaluationError, Theta, load_theta
from es_atari.core.streams import Stream
from es_atari.core.video import ScoredScreens, write_videos
from es_atari.mujoco.env import run_episode
from es_atari.mujoco.files import OBSTAT_FILE, read_final_norm
from es_atari.mujoco.replica import make_env, make_policy
from es_atari.mujoco.tasks import task

VIDEO_SIZE = 480  # pixels square: the walker and its floor readable (its cost: docs/performance.md)
# Debian's packages that give MuJoCo an offscreen OpenGL without a display, by MUJOCO_GL
GL_PACKAGES = {
    "egl": "apt-get install --no-install-recommends libegl1 libgl1-mesa-dri",
    "osmesa": "apt-get install --no-install-recommends libosmesa6",
}


def check_offscreen_gl() -> None:
    """Refuse a video, in one line naming the fix, where MuJoCo cannot render offscreen: a
    tiny context for $MUJOCO_GL (egl unless set), made and freed."""
    backend = os.environ.setdefault("MUJOCO_GL", "egl")
    if backend not in GL_PACKAGES:
        raise EvaluationError(
            f"MUJOCO_GL={backend!r} is invalid for a video; valid: {', '.join(GL_PACKAGES)}"
        )
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        else:
            from mujoco.osmesa import GLContext
        context = GLContext(16, 16)
        context.make_current()
        context.free()
    except Exception as e:  # no libEGL or EGL device, no OSMesa: each library says it its way
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise EvaluationError(
            f"MuJoCo cannot render offscreen with MUJOCO_GL={backend} ({first}); "
            f"install it: {GL_PACKAGES[backend]}"
        ) from None


def evaluation_plan(config: Config, run_dir: Path, theta: Theta, out_dir: Path) -> EvaluationPlan:
    """The workers, tasks and report of one theta's evaluation (es_atari/evaluate.py plays it)."""
    video = None
    if config.evaluate.video:
        check_offscreen_gl()
        stem = runlog.VIDEO_FILE if theta.generation is None else CHECKPOINT_VIDEO
        video = str(out_dir / Path(stem).stem)
    if theta.generation is None:
        if not (run_dir / OBSTAT_FILE).exists():
            raise EvaluationError(f"{run_dir} has no {OBSTAT_FILE}: a MuJoCo theta needs it")
        factory = functools.partial(MujocoEvaluationWorker, config, str(run_dir))
    else:
        stats = (theta.kind_state or {}).get("obstat")
        if stats is None:
            raise EvaluationError(
                f"checkpoint {theta.generation} of {run_dir} holds no observation statistics"
            )
        factory = functools.partial(
            MujocoEvaluationWorker, config, str(run_dir), str(theta.path), stats
        )

    def report(results: list[dict[str, Any]], sha: str) -> dict[str, Any]:
        out = evaluation_report(config, results, sha)
        out["video"] = results[0].get("video")
        if theta.generation is not None:
            out["obstat"] = f"{runlog.CHECKPOINT_DIR}/{theta.path.with_suffix('.json').name}"
        return out

    tasks = evaluation_tasks(config)
    if video is not None:
        label = f"{task(config.game).name}, {theta.label}"
        tasks[0] = replace(tasks[0], video_path=video, video_label=label)
    return EvaluationPlan(factory, tasks, "timesteps", report)


@dataclass(frozen=True)
class MujocoEvaluationTask:
    episode: int
    env_seed: int
    video_path: str | None = None  # render this episode and write <path>.mp4
    video_label: str = ""  # drawn beside the score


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
        self.config = config
        self.env = make_env(config)
        self.policy = make_policy(config, task(config.game))
        self.theta = load_theta(Path(theta_path or Path(run_dir) / runlog.FINAL_THETA_FILE))
        if obstat is None:
            self.norm = read_final_norm(Path(run_dir))
        else:
            self.norm = ObStat.from_dict(obstat).normalization()

    def theta_sha256(self) -> str:
        return strategy.sha256_of(self.theta)

    def run(self, t: MujocoEvaluationTask) -> dict[str, Any]:
        rng = np.random.default_rng(0)  # not drawn from: the seed is given, no noise, no record
        if t.video_path is None:
            out = run_episode(self.env, self.policy, self.theta, self.norm, rng, seed=t.env_seed)
            return self._result(t, out)
        os.environ.setdefault("MUJOCO_GL", "egl")  # before the first render makes a context
        size = {"render_mode": "rgb_array", "width": VIDEO_SIZE, "height": VIDEO_SIZE}
        with make_env(self.config, **size) as env:
            screens = ScoredScreens(env)
            steps = self.config.evaluate.video_max_steps
            out = run_episode(
                env, self.policy, self.theta, self.norm, rng, seed=t.env_seed,
                screens=screens, max_screens=steps,
            )  # fmt: skip
            stem = Path(t.video_path)
            names = write_videos(stem, screens, screens.scores, t.video_label, env.steps_per_second)
        return {**self._result(t, out), "video": names}

    @staticmethod
    def _result(t: MujocoEvaluationTask, out: Any) -> dict[str, Any]:
        return seeded_result(t.episode, t.env_seed, out.ret, out.steps, out.truncated)

    def close(self) -> None:
        self.env.close()


def evaluation_tasks(config: Config) -> list[MujocoEvaluationTask]:
    """`evaluate.episodes` episodes, env seeds from the evaluation's own stream."""
    return [MujocoEvaluationTask(i, s) for i, s in enumerate(env_seeds(config))]


def evaluation_report(config: Config, results: list[dict[str, Any]], sha: str) -> dict[str, Any]:
    """eval.json's fields for a MuJoCo run (es_atari/evaluate.py adds the common ones)."""
    t = task(config.game)
    max_steps = config.env.max_episode_steps or t.max_episode_steps
    return {
        **seeded_report(t.name, t.env_id, results),  # MuJoCo: frames are timesteps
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
        "obstat": OBSTAT_FILE,
    }
