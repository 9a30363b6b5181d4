"""`python -m es_atari.evaluate <run_dir> [evaluate.checkpoint=N] [evaluate.video=true] ...`

Scores a run's parameters the way Table 2 scores ES (Salimans et al. 2017: the deterministic
policy "averaged over 10 re-runs with up to 30 random initial no-ops"): theta with no noise,
`evaluate.episodes` episodes, each started with 1..`evaluate.noop_max` random no-op frames,
capped at `evaluate.max_frames` emulated frames (108,000, 30 minutes of play), raw unclipped game
score. No-op counts come from the evaluation's own random stream (es_atari/core/streams.py) and are
recorded per episode. The episodes are dealt to a backend's workers (es_atari/core/backends/) like
training's. Evaluation frames are counted there, apart from training frames. (A MuJoCo run is
evaluated as `_evaluate_mujoco` says: theta, noise-free, normalised by the observation
statistics that go with it, `evaluate.episodes` episodes; no no-ops or video.)

Which theta (`evaluate.checkpoint`):

    (not given)  theta_final.npy if the run has finished training, else its newest valid
                 checkpoint: a run still training, or one stopped mid-way, can be watched
    final        theta_final.npy
    N            the checkpoint of generation N (checkpoints/ckpt-<N>.npz, its sha256 checked)

Where the result goes:

    final theta  eval.json in the run directory: the final evaluation, the one the report
                 reads (an earlier eval.json is kept in evaluations/), with
                 eval_episode0.gif/.mp4 when evaluate.video=true
    checkpoint   never into the run directory (it may be training): by default a directory
                 beside it named for the checkpoint, <run_dir>.eval/ckpt-<N>/ (ckpt-<N>-2/ ...
                 when that one holds a result already), with checkpoint_eval.json and, with
                 evaluate.video=true, episode0.gif/.mp4. evaluate.out=DIR puts them in DIR
                 instead (inside the run directory only if DIR says so)

Videos: the first episode's first `evaluate.video_max_steps` agent steps (es_atari/core/video.py).
Which theta and where its result goes: es_atari/core/snapshot.py.
"""

from __future__ import annotations

import functools
import json
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.core import runlog
from es_atari.core.progress import evaluation_line
from es_atari.core.snapshot import (
    CHECKPOINT_EVAL_FILE,
    CHECKPOINT_VIDEO,
    EvaluationError,
    Theta,
    check_writable,
    load_theta,
    output_dir,
    select_theta,
)
from es_atari.core.video import ScoredScreens, write_videos

log = logging.getLogger("es_atari")

# Keys of `python -m es_atari.evaluate` besides the protocol's (config.py EvaluateConfig).
SELECT_KEYS = ("checkpoint", "out")


@dataclass(frozen=True)
class EvaluationTask:
    episode: int
    noops: int
    video_path: str | None = None  # write this episode's first steps here (.gif and .mp4)
    video_label: str = ""  # drawn beside the score


class EvaluationWorker:
    """Plays theta, noise-free, under the evaluation protocol (a backend's worker)."""

    def __init__(
        self, config: Any, ale_id: str, run_dir: str, theta_path: str | None = None
    ) -> None:
        from es_atari.atari.replica import make_eval_env, run_policy

        self.config = config
        self.env = make_eval_env(config, ale_id)
        self.policy = run_policy(config, self.env.n_actions, run_dir)
        self.theta = load_theta(Path(theta_path or Path(run_dir) / runlog.FINAL_THETA_FILE))

    def theta_sha256(self) -> str:
        from es_atari.core.strategy import sha256_of

        return sha256_of(self.theta)

    def run(self, task: EvaluationTask) -> dict[str, Any]:
        from es_atari.atari.replica import freeze
        from es_atari.atari.rollout import run_episode

        screens = ScoredScreens(self.env) if task.video_path else None
        frozen = freeze(self.policy, self.theta, self.config)
        max_screens = self.config.evaluate.video_max_steps
        # no step cap: the protocol's frame cap (the environment's) ends long episodes
        episode = run_episode(self.env, frozen, task.noops, sys.maxsize, screens, max_screens)
        if task.video_path and screens:
            write_videos(Path(task.video_path), screens, screens.scores, task.video_label)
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


def _split_overrides(
    overrides: list[str] | tuple[str, ...],
) -> tuple[list[str], dict[str, str]]:
    """The protocol's overrides (for the run's config) and the selection keys, checked."""
    from es_atari.core.config import EvaluateConfig

    keys = [*EvaluateConfig.__dataclass_fields__, *SELECT_KEYS]
    protocol, select = [], {}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key.startswith("evaluate."):
            raise EvaluationError(
                f"unknown argument {item!r}; valid: evaluate.<key>=<value> "
                f"(keys: {', '.join(keys)})"
            )
        name = key.removeprefix("evaluate.")
        if name not in keys:
            raise EvaluationError(
                f"unknown key {key!r}; valid: {', '.join('evaluate.' + k for k in keys)}"
            )
        if name in SELECT_KEYS:
            select[name] = value.strip("'\"")
        else:
            protocol.append(item)
    return protocol, select


def _load_config(run_dir: Path, overrides: list[str]) -> Any:
    from omegaconf.errors import OmegaConfBaseException

    from es_atari.core.config import ConfigError, load_run_config
    from es_atari.core.validation import validate_evaluation

    try:
        config = load_run_config(run_dir, overrides)
        validate_evaluation(config.evaluate)
    except (ConfigError, OmegaConfBaseException) as e:
        raise EvaluationError(str(e).splitlines()[0]) from None
    return config


def evaluate_run(run_dir: Path, overrides: list[str] | tuple[str, ...] = ()) -> dict[str, Any]:
    """Evaluate `run_dir`'s final theta (eval.json) or one of its checkpoints (outside the run
    directory by default); the report's `path` says where it was written."""
    from es_atari.atari.env import noop_counts
    from es_atari.atari.games import resolve_game
    from es_atari.core.config import kind
    from es_atari.core.streams import Stream, generator

    run_dir = Path(run_dir)
    if not (run_dir / runlog.CONFIG_DIR / "config.yaml").exists():
        raise EvaluationError(f"{run_dir} is not a run directory (no .hydra/config.yaml)")
    protocol, select = _split_overrides(overrides)
    theta = select_theta(run_dir, select.get("checkpoint"))
    config = _load_config(run_dir, protocol)
    if theta.generation is None and not select.get("out"):
        out_dir = run_dir  # the final evaluation: eval.json, as the report reads it
    else:
        out_dir = output_dir(run_dir, theta, select.get("out"))
        check_writable(out_dir)
    result = out_dir / (runlog.EVAL_FILE if theta.generation is None else CHECKPOINT_EVAL_FILE)
    if kind(config) == "mujoco":
        return _evaluate_mujoco(config, run_dir, theta, result)
    ev = config.evaluate
    game = resolve_game(config.game)
    noops = noop_counts(generator(config.seed, Stream.EVALUATION), ev.episodes, ev.noop_max)
    stem = runlog.VIDEO_FILE if theta.generation is None else CHECKPOINT_VIDEO
    video = str(out_dir / Path(stem).stem) if ev.video else None
    label = f"{game.name}, {theta.label}"
    tasks = [
        EvaluationTask(i, int(n), video if i == 0 else None, label) for i, n in enumerate(noops)
    ]
    factory = functools.partial(
        EvaluationWorker, config, game.ale_id, str(run_dir), str(theta.path)
    )
    results, sha, seconds = _play(config, factory, tasks, "frames")
    scores = np.array([r["score"] for r in results], dtype=np.float64)
    report = {
        "game": game.name,
        "ale_id": game.ale_id,
        **_summary(scores),
        "noops": [r["noops"] for r in results],
        "episode_frames": [r["frames"] for r in results],
        "episode_steps": [r["steps"] for r in results],
        "truncated": [r["truncated"] for r in results],
        "frames": int(sum(r["frames"] for r in results)),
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
        "video": (
            [f"{Path(video).name}.gif", f"{Path(video).name}.mp4"] if video is not None else None
        ),
    }
    return _finish(report, run_dir, theta, sha, seconds, result)


def _evaluate_mujoco(config: Any, run_dir: Path, theta: Theta, result: Path) -> dict[str, Any]:
    """A MuJoCo run's evaluation (es_atari/mujoco/replica.py): theta, no noise, normalised by
    the statistics that go with it (obstat_final.json, or the checkpoint's), `evaluate.episodes`
    episodes to the env's step limit, each from an env seed of the evaluation's own stream."""
    from es_atari.mujoco import replica as mujoco_replica

    if theta.generation is None:
        if not (run_dir / runlog.OBSTAT_FILE).exists():
            raise EvaluationError(f"{run_dir} has no {runlog.OBSTAT_FILE}: a MuJoCo theta needs it")
        factory: Any = functools.partial(
            mujoco_replica.MujocoEvaluationWorker, config, str(run_dir)
        )
    else:
        if theta.obstat is None:
            raise EvaluationError(
                f"checkpoint {theta.generation} of {run_dir} holds no observation statistics"
            )
        factory = functools.partial(
            mujoco_replica.MujocoEvaluationWorker,
            config,
            str(run_dir),
            str(theta.path),
            theta.obstat,
        )
    tasks = mujoco_replica.evaluation_tasks(config)
    results, sha, seconds = _play(config, factory, tasks, "timesteps")
    report = mujoco_replica.evaluation_report(config, results, sha)
    if theta.generation is not None:
        report["obstat"] = f"{runlog.CHECKPOINT_DIR}/{theta.path.with_suffix('.json').name}"
    return _finish(report, run_dir, theta, sha, seconds, result)


def _play(
    config: Any, factory: Any, tasks: list[Any], unit: str
) -> tuple[list[dict[str, Any]], str, float]:
    """Every task's result (in task order), theta's sha256 and the seconds it took, a progress
    line after each wave of one episode per worker."""
    from es_atari.core.backends import make_backend
    from es_atari.core.config import default_workers

    ev = config.evaluate
    workers = min(ev.workers or default_workers(), ev.episodes)
    start = time.perf_counter()
    backend = make_backend("serial" if workers == 1 else "pool", factory, workers)
    results: list[dict[str, Any]] = []
    try:
        for first in range(0, len(tasks), workers):
            results += backend.map(tasks[first : first + workers])
            frames = sum(int(r.get("frames", r.get("steps", 0))) for r in results)
            seconds = time.perf_counter() - start
            log.info("%s", evaluation_line(len(results), len(tasks), frames, seconds, unit))
        sha = backend.call("theta_sha256")
    finally:
        backend.close()
    return results, sha, time.perf_counter() - start


def _summary(scores: np.ndarray) -> dict[str, Any]:
    return {
        "mean": float(scores.mean()),
        "std": float(scores.std(ddof=1)) if len(scores) > 1 else 0.0,
        "min": float(scores.min()),
        "max": float(scores.max()),
        "scores": scores.tolist(),
    }


def _finish(
    report: dict[str, Any], run_dir: Path, theta: Theta, sha: str, seconds: float, result: Path
) -> dict[str, Any]:
    """The fields every evaluation has; writes the report (eval.json: the final theta's, an
    earlier one archived first; checkpoint_eval.json: a checkpoint's)."""
    final = theta.generation is None
    theta_file = runlog.FINAL_THETA_FILE if final else f"{runlog.CHECKPOINT_DIR}/{theta.path.name}"
    report.update(
        theta=theta_file,
        theta_sha256=sha,
        checkpoint=theta.generation,  # None: the final theta
        training_frames=theta.training_frames,  # timesteps, for MuJoCo
        wall_s=round(seconds, 2),
        time=time.strftime("%Y-%m-%dT%H:%M:%S"),
    )
    if not final:
        report["run_dir"] = str(run_dir.resolve())
    if result.name == runlog.EVAL_FILE and result.parent == run_dir:
        _archive_previous(run_dir)
    runlog.write_json(result, report)
    report["path"] = str(result)
    return report


def _archive_previous(run_dir: Path) -> None:
    """Keep an earlier eval.json (a run extended by a larger budget, or evaluated again) as
    evaluations/eval-<its training frames>.json, so that no evaluation is lost."""
    previous = run_dir / runlog.EVAL_FILE
    if not previous.exists():
        return
    data = previous.read_bytes()
    try:
        frames = json.loads(data).get("training_frames")
    except ValueError:
        frames = None
    stem = f"eval-{frames if frames is not None else 'unknown'}"
    archive = run_dir / runlog.EVAL_ARCHIVE_DIR / f"{stem}.json"
    n = 1
    while archive.exists() and archive.read_bytes() != data:
        n += 1
        archive = archive.with_name(f"{stem}-{n}.json")
    runlog.write_bytes(archive, data)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0].startswith("-"):
        print(
            "usage: python -m es_atari.evaluate <run_dir> [evaluate.<key>=<value> ...]\n"
            "  evaluate.checkpoint=final|latest|N  which theta (default: final if the run "
            "finished, else the newest checkpoint)\n"
            "  evaluate.out=DIR  where a checkpoint's evaluation goes (default: "
            "<run_dir>.eval/ckpt-<N>/)\n"
            "  evaluate.video=true  also eval_episode0.gif and .mp4 (a checkpoint: episode0.*)",
            file=sys.stderr,
        )
        return 2
    if not logging.getLogger().handlers and not log.handlers:
        logging.basicConfig(
            level=logging.INFO, format="[%(asctime)s] %(message)s", datefmt="%H:%M:%S"
        )
    try:
        report = evaluate_run(Path(args[0]), args[1:])
    except EvaluationError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    what = "final theta" if report["checkpoint"] is None else f"checkpoint {report['checkpoint']}"
    print(
        f"{report['game']} ({what}): mean {report['mean']:.1f} +- {report['std']:.1f} over "
        f"{len(report['scores'])} episodes ({report['frames']:,} "
        f"{'timesteps' if 'env_id' in report else 'frames'}) -> {report['path']}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
