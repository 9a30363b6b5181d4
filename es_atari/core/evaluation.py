"""The evaluation of one theta of a run, for every kind: which theta (es_atari/core/snapshot.py),
the kind's plan (its workers, tasks and report: `Kind.evaluation`), the episodes dealt to a
backend's workers like training's, and the report written beside what it evaluated.
`python -m es_atari.evaluate` (es_atari/evaluate.py) is its command line; the training loop
calls `evaluate_run` when a run finishes."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.core import kinds, runlog
from es_atari.core.progress import evaluation_line
from es_atari.core.snapshot import (
    CHECKPOINT_EVAL_FILE,
    EvaluationError,
    Theta,
    check_writable,
    output_dir,
    select_theta,
)
from es_atari.core.streams import Stream, generator

log = logging.getLogger("es_atari")

# Keys of `python -m es_atari.evaluate` besides the protocol's (config.py EvaluateConfig).
SELECT_KEYS = ("checkpoint", "out")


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
    plan = kinds.of(config).evaluation(config, run_dir, theta, out_dir)
    results, sha, seconds = _play(config, plan.factory, plan.tasks, plan.unit)
    report = {"kind": kinds.kind_name(config), "unit": plan.unit, **plan.report(results, sha)}
    return _finish(report, run_dir, theta, sha, seconds, result)


def score_summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The fields of every kind's report on its episodes' scores (std: the sample std)."""
    scores = np.array([r["score"] for r in results], dtype=np.float64)
    return {
        "mean": float(scores.mean()),
        "std": float(scores.std(ddof=1)) if len(scores) > 1 else 0.0,
        "min": float(scores.min()),
        "max": float(scores.max()),
        "scores": scores.tolist(),
    }


def episode_fields(results: list[dict[str, Any]], unit: str = "steps") -> dict[str, Any]:
    """The fields every kind's report has on its episodes: the scores' summary, each episode's
    agent steps and whether a cap cut it, and the evaluation's frames (`unit`: the results' key
    they are counted in, "frames" or "steps")."""
    return {
        **score_summary(results),
        "episode_steps": [r["steps"] for r in results],
        "truncated": [r["truncated"] for r in results],
        "frames": int(sum(r[unit] for r in results)),
    }


def env_seeds(config: Any) -> list[int]:
    """`evaluate.episodes` env seeds from the evaluation's own stream, for a kind whose episodes
    start from a seeded env reset (MuJoCo, classic control)."""
    rng = generator(config.seed, Stream.EVALUATION)
    return [int(s) for s in rng.integers(2**31, size=config.evaluate.episodes)]


def seeded_report(name: str, env_id: str, results: list[dict[str, Any]]) -> dict[str, Any]:
    """The report's fields on such a kind's episodes (gymnasium's id, frames in timesteps)."""
    return {
        "game": name,
        "env_id": env_id,
        **episode_fields(results),
        "env_seeds": [r["env_seed"] for r in results],
    }


def seeded_result(episode: int, env_seed: int, score: float, steps: int, truncated: bool) -> dict:
    """One episode's result as such a kind's evaluation worker returns it."""
    return {
        "episode": episode,
        "score": score,
        "env_seed": env_seed,
        "steps": steps,
        "truncated": truncated,
    }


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
