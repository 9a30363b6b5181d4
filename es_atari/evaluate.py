"""`python -m es_atari.evaluate <run_dir> [evaluate.episodes=10] [evaluate.video=true] ...`

Scores a run's final parameters the way Table 2 scores ES (Salimans et al. 2017: the
deterministic policy "averaged over 10 re-runs with up to 30 random initial no-ops"): the final
theta with no noise, `evaluate.episodes` episodes, each started with 1..`evaluate.noop_max`
random no-op frames, capped at `evaluate.max_frames` emulated frames (108,000, 30 minutes of
play), raw unclipped game score. No-op counts come from SeedSequence([seed, 3]) and are recorded
per episode. Writes eval.json into the run directory (and eval_episode0.gif with
evaluate.video=true). Evaluation frames are counted there, apart from training frames.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from multiprocessing import get_context  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from es_atari import runlog  # noqa: E402

STREAM_EVALUATION = 3
EVAL_FILE = "eval.json"
ARCHIVE_DIR = "evaluations"  # earlier eval.json files of this run
VIDEO_FILE = "eval_episode0.gif"


class EvaluationError(RuntimeError):
    """A run that cannot be evaluated; the message is one line."""


_worker: dict[str, Any] = {}


def _init_worker(config: dict[str, Any], ale_id: str, run_dir: str) -> None:
    import cv2
    import torch

    from es_atari.replica import make_eval_env, make_policy
    from es_atari.strategy import sha256_of

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    env = make_eval_env(config, ale_id)
    policy = make_policy(config, env.n_actions)
    policy.set_reference_batch(
        runlog.load_reference_batch(Path(run_dir) / runlog.REFERENCE_BATCH_FILE)
    )
    theta = np.load(Path(run_dir) / runlog.FINAL_THETA_FILE)
    _worker.update(env=env, policy=policy, theta=theta, config=config, sha=sha256_of(theta))


def _episode(args: tuple[int, int, bool, str]) -> dict[str, Any]:
    index, noops, video, video_path = args
    env, policy, config = _worker["env"], _worker["policy"], _worker["config"]
    pol = config["policy"]
    frozen = policy.freeze(_worker["theta"], pol["forward"], pol["refresh_every"])
    images = []
    max_images = config["evaluate"]["video_max_steps"]
    obs = env.reset(noops)
    done = env.terminated or env.truncated
    while not done:
        if video and len(images) < max_images:
            images.append(env.ale.getScreenRGB().copy())
        obs, _, done = env.step(frozen.act(obs))
    if video and images:
        _write_gif(Path(video_path), images)
    return {
        "episode": index,
        "score": env.episode_return,
        "noops": noops,
        "frames": env.episode_frames,
        "steps": env.episode_steps,
        "truncated": not env.terminated,
    }


def _write_gif(path: Path, images: list[np.ndarray]) -> None:
    from PIL import Image

    frames = [Image.fromarray(im) for im in images]
    tmp = path.with_suffix(".tmp.gif")
    # one image per agent step (4 emulator frames at 60 Hz): 15 images per second is real time
    frames[0].save(tmp, save_all=True, append_images=frames[1:], duration=67, loop=0)
    os.replace(tmp, path)


def evaluate_run(run_dir: Path, overrides: list[str] | tuple[str, ...] = ()) -> dict[str, Any]:
    """Run the Table 2 evaluation of `run_dir`'s final theta and write eval.json."""
    from es_atari.config import default_workers
    from es_atari.games import resolve_game

    run_dir = Path(run_dir)
    config_path = run_dir / runlog.CONFIG_DIR / "config.yaml"
    if not config_path.exists():
        raise EvaluationError(f"{run_dir} is not a run directory (no .hydra/config.yaml)")
    if not (run_dir / runlog.FINAL_THETA_FILE).exists():
        raise EvaluationError(
            f"{run_dir} has no {runlog.FINAL_THETA_FILE}: the run has not finished training"
        )
    cfg = OmegaConf.load(config_path)
    if "evaluate" not in cfg:  # a run from before the evaluation existed: the default protocol
        defaults = OmegaConf.load(Path(__file__).resolve().parents[1] / "conf" / "config.yaml")
        cfg.evaluate = defaults.evaluate
    for item in overrides:
        key, _, _ = item.partition("=")
        if not key.startswith("evaluate.") or "=" not in item:
            raise EvaluationError(
                f"unknown argument {item!r}; valid: evaluate.<key>=<value> "
                f"(keys: {', '.join(cfg.evaluate.keys())})"
            )
        if key.removeprefix("evaluate.") not in cfg.evaluate:
            raise EvaluationError(
                f"unknown key {key!r}; valid: {', '.join('evaluate.' + k for k in cfg.evaluate)}"
            )
    cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(list(overrides)))
    config: dict[str, Any] = OmegaConf.to_container(cfg, resolve=True)  # type: ignore[assignment]
    ev = config["evaluate"]
    if ev["episodes"] < 1 or ev["max_frames"] < 1 or ev["noop_max"] < 0:
        raise EvaluationError(
            "evaluate.episodes >= 1, evaluate.max_frames >= 1 and "
            "evaluate.noop_max >= 0 are required"
        )
    game = resolve_game(config["game"])
    rng = np.random.default_rng([config["seed"], STREAM_EVALUATION])
    episodes = ev["episodes"]
    noops = rng.integers(1, ev["noop_max"] + 1, size=episodes) if ev["noop_max"] else [0] * episodes
    video_path = str(run_dir / VIDEO_FILE)
    tasks = [(i, int(noops[i]), bool(ev["video"]) and i == 0, video_path) for i in range(episodes)]
    workers = min(ev["workers"] or default_workers(), episodes)
    start = time.perf_counter()
    if workers == 1:
        _init_worker(config, game.ale_id, str(run_dir))
        results = [_episode(t) for t in tasks]
        sha = _worker["sha"]
    else:
        with get_context("spawn").Pool(
            workers, initializer=_init_worker, initargs=(config, game.ale_id, str(run_dir))
        ) as pool:
            results = pool.map(_episode, tasks, chunksize=1)
        from es_atari.strategy import sha256_of

        sha = sha256_of(np.load(run_dir / runlog.FINAL_THETA_FILE))
    scores = np.array([r["score"] for r in results], dtype=np.float64)
    report = {
        "game": game.name,
        "ale_id": game.ale_id,
        "mean": float(scores.mean()),
        "std": float(scores.std(ddof=1)) if episodes > 1 else 0.0,
        "min": float(scores.min()),
        "max": float(scores.max()),
        "scores": scores.tolist(),
        "noops": [r["noops"] for r in results],
        "episode_frames": [r["frames"] for r in results],
        "episode_steps": [r["steps"] for r in results],
        "truncated": [r["truncated"] for r in results],
        "frames": int(sum(r["frames"] for r in results)),
        "protocol": {
            "description": "deterministic policy (final theta, no noise, greedy actions), "
            "each episode starting with a random number of no-op frames, raw unclipped score; "
            "std is the sample standard deviation over episodes",
            "episodes": episodes,
            "noop_max": ev["noop_max"],
            "max_frames": ev["max_frames"],
            "table2": episodes == 10 and ev["noop_max"] == 30 and ev["max_frames"] == 108_000,
            "noop_seed": [config["seed"], STREAM_EVALUATION],
        },
        "theta": runlog.FINAL_THETA_FILE,
        "theta_sha256": sha,
        "training_frames": _training_frames(run_dir),
        "video": VIDEO_FILE if ev["video"] else None,
        "wall_s": round(time.perf_counter() - start, 2),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    _archive_previous(run_dir)
    runlog.write_json(run_dir / EVAL_FILE, report)
    return report


def _archive_previous(run_dir: Path) -> None:
    """Keep an earlier eval.json (a run extended by a larger budget, or evaluated again) as
    evaluations/eval-<its training frames>.json, so that no evaluation is lost."""
    previous = run_dir / EVAL_FILE
    if not previous.exists():
        return
    data = previous.read_bytes()
    try:
        frames = json.loads(data).get("training_frames")
    except ValueError:
        frames = None
    stem = f"eval-{frames if frames is not None else 'unknown'}"
    archive = run_dir / ARCHIVE_DIR / f"{stem}.json"
    n = 1
    while archive.exists() and archive.read_bytes() != data:
        n += 1
        archive = archive.with_name(f"{stem}-{n}.json")
    runlog.write_bytes(archive, data)


def _training_frames(run_dir: Path) -> int | None:
    try:
        return int(runlog.read_json(run_dir / runlog.STATUS_FILE)["frames"])
    except (OSError, KeyError, ValueError):
        return None


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0].startswith("-"):
        print(
            "usage: python -m es_atari.evaluate <run_dir> [evaluate.<key>=<value> ...]",
            file=sys.stderr,
        )
        return 2
    try:
        report = evaluate_run(Path(args[0]), args[1:])
    except EvaluationError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(
        f"{report['game']}: mean {report['mean']:.1f} +- {report['std']:.1f} over "
        f"{len(report['scores'])} episodes ({report['frames']:,} frames) -> "
        f"{Path(args[0]) / EVAL_FILE}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
