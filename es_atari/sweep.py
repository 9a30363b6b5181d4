"""`python -m es_atari.sweep {list,status} +sweep=<name> [overrides ...]`, or
`python -m es_atari.sweep status SWEEP_DIR`

Expands a sweep exactly as Hydra's basic sweeper does (the sweep file's hydra.sweeper.params,
then the command line's overrides, the later value of a key winning) without running it, and
shows each job's run directory:

    list     one line per job: its overrides and its directory
    status   each job as done, running, interrupted, failed, stale (status.json says running
             but has not changed for an hour: its process is gone) or missing, with frames, the
             share of its budget done and the latest score (eval.json's mean, else the last
             logged unperturbed-theta return); then the time the rest will take at the rate
             measured so far (each job's own; a job not started yet at the sweep's mean)

Given a directory, `status` reads the sweep it holds from the multirun.yaml Hydra writes there
when the sweep is launched (its command line's overrides, so the jobs of the last launch), or,
before that, from its path: runs/sweeps/<sweep>/<budget> is `+sweep=<sweep> budget=<budget>`.
"""

from __future__ import annotations

import copy
import functools
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypedDict

# Hydra's own compose, not config.compose: jobs() composes every job inside one
# initialize_config_dir, which is what keeps a 150-job sweep's listing fast.
from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.types import Override, OverrideType
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from es_atari.core import config, runlog
from es_atari.core.confdir import CONF_DIR
from es_atari.core.config import override_parser, unreadable_override
from es_atari.core.progress import Budget, duration, remaining

STALE_AFTER_S = 3600.0


@dataclass(frozen=True)
class Job:
    overrides: tuple[str, ...]  # this job's own key=value overrides, in the sweep's order
    run_dir: Path
    budget: Budget = field(default_factory=lambda: Budget(0))
    at_once: int = 1  # jobs the sweep's launcher runs side by side (joblib's n_jobs)


class JobState(TypedDict):
    """What `status` shows of one job (job_state)."""

    state: str
    frames: int
    score: float | None
    score_from: str
    generations: int
    wall_s: float


class SweepDirError(ValueError):
    """A directory that holds no sweep `status` can read; the message is one line."""


def overrides_of(sweep_dir: Path) -> list[str]:
    """The overrides of the sweep in `sweep_dir` (see the module's docstring)."""
    saved = sweep_dir / "multirun.yaml"
    if saved.exists():
        task = OmegaConf.load(saved).hydra.overrides.task
        return [str(o) for o in task if not str(o).startswith("hydra.sweep.dir=")]
    names = sorted(p.stem for p in (CONF_DIR / "sweep").glob("*.yaml"))
    parts = sweep_dir.resolve().parts
    for i in range(len(parts) - 2):
        if parts[i] == "sweeps" and parts[i + 1] in names:
            return [f"+sweep={parts[i + 1]}", f"budget={parts[i + 2]}"]
    raise SweepDirError(
        f"{sweep_dir} holds no multirun.yaml and is not runs/sweeps/<sweep>/<budget>; valid "
        f"sweeps: {', '.join(names)}. Or pass the sweep's overrides: status +sweep=<name> ..."
    )


def is_multirun(overrides: list[str]) -> bool:
    """Whether `python -m es_atari <overrides>` runs a sweep (a sweep file sets hydra.mode)."""
    return config.compose(overrides, with_hydra=True).hydra.mode == RunMode.MULTIRUN


def jobs(overrides: list[str], root: Path | None = None) -> list[Job]:
    """The jobs of the multirun that `python -m es_atari <overrides>` would launch (their
    directories under `root` instead of the sweep's hydra.sweep.dir, if given)."""
    config.register_configs()
    parser = override_parser()
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR)):
        fixed = [o for o in overrides if not parser.parse_override(o).is_sweep_override()]
        base = hydra_compose(config_name="config", overrides=fixed, return_hydra_config=True)
        params = {k: str(v) for k, v in (base.hydra.sweeper.params or {}).items()}
        # A job's own overrides: the sweep file's params, replaced by the command line's value
        # of the same key, and the command line's sweeps; everything else is fixed for all jobs.
        varying = []
        for text in overrides:
            parsed = parser.parse_override(text)
            if parsed.is_sweep_override() or parsed.key_or_group in params:
                varying.append(text)
        fixed = [o for o in overrides if o not in varying]
        swept = parser.parse_overrides([f"{k}={v}" for k, v in params.items()] + varying)
        batches = BasicSweeper.split_arguments(swept, max_batch_size=None)
        shared: dict[tuple[str, ...], DictConfig | None] = {}  # group choices -> their tree
        out = []
        for job in (j for batch in batches for j in batch):
            cfg = _job_config(fixed, list(job), shared)
            top = root if root is not None else Path(cfg.hydra.sweep.dir)
            budget = Budget(int(cfg.budget.frames), cfg.budget.generations)
            at_once = int(OmegaConf.select(cfg, "hydra.launcher.n_jobs", default=1) or 1)
            out.append(Job(tuple(job), top / str(cfg.hydra.sweep.subdir), budget, at_once))
        return out


# What jobs() reads of a job's config.
_READ = (
    "hydra.sweep.dir",
    "hydra.sweep.subdir",
    "budget.frames",
    "budget.generations",
    "hydra.launcher.n_jobs",
)


def _read(cfg: DictConfig) -> tuple[str, ...]:
    return tuple(str(OmegaConf.select(cfg, path, default=None)) for path in _READ)


def _job_config(
    fixed: list[str], job: list[str], shared: dict[tuple[str, ...], DictConfig | None]
) -> DictConfig:
    """The job's config, as jobs() reads it. Hydra's compose is most of a listing's time
    (docs/performance.md, "Costs the design rests on"), and a plain value override (`seed=1`)
    does to the composed tree what OmegaConf.update does: so jobs that differ only in values
    share one compose per set of config-group choices. The
    first such job is composed in full as well and compared, so a sweep whose directories read
    more than the tree (hydra's job.override_dirname) composes every job."""
    parser = override_parser()
    groups: list[tuple[str, Override]] = []
    values: list[tuple[str, Override]] = []
    for text in job:
        o = parser.parse_override(text)
        plain = (
            o.type == OverrideType.CHANGE
            and o.package is None
            and not o.key_or_group.startswith("hydra")
            and not (CONF_DIR / o.key_or_group.replace(".", "/")).is_dir()
        )
        (values if plain else groups).append((text, o))
    key = tuple(fixed + [text for text, _ in groups])
    full = functools.partial(
        hydra_compose, config_name="config", overrides=fixed + job, return_hydra_config=True
    )
    if key not in shared:
        base = hydra_compose(config_name="config", overrides=list(key), return_hydra_config=True)
        cfg = full()
        shared[key] = base if _read(_updated(base, values)) == _read(cfg) else None
        return cfg
    tree = shared[key]
    return full() if tree is None else _updated(tree, values)


def _updated(base: DictConfig, values: list[tuple[str, Override]]) -> DictConfig:
    cfg = copy.deepcopy(base)
    for _, o in values:
        OmegaConf.update(cfg, o.key_or_group, o.value(), merge=False)
    return cfg


def job_state(run_dir: Path) -> JobState:
    status_path = run_dir / runlog.STATUS_FILE
    if not status_path.exists():
        return {
            "state": "missing",
            "frames": 0,
            "score": None,
            "score_from": "",
            "generations": 0,
            "wall_s": 0.0,
        }
    status = json.loads(status_path.read_text())
    state = status.get("state", "unknown")
    if state == "finished":
        state = "done"
    elif state == "running" and time.time() - float(status.get("updated", 0)) > STALE_AFTER_S:
        state = "stale"
    score, source, generations, wall_s = None, "", 0, 0.0
    if (run_dir / runlog.PROGRESS_FILE).exists():
        import pandas as pd

        try:
            progress = pd.read_csv(run_dir / runlog.PROGRESS_FILE)
        except pd.errors.EmptyDataError:
            progress = pd.DataFrame(columns=["eval_return_mean", "wall_s"])
        logged = progress["eval_return_mean"].dropna()
        if len(logged):
            score, source = float(logged.iloc[-1]), "last logged eval"
        if len(progress):
            generations, wall_s = len(progress), float(progress["wall_s"].iloc[-1])
    if (run_dir / runlog.EVAL_FILE).exists():
        score = json.loads((run_dir / runlog.EVAL_FILE).read_text())["mean"]
        source = runlog.EVAL_FILE
    return {
        "state": state,
        "frames": int(status.get("frames", 0)),
        "score": score,
        "score_from": source,
        "generations": generations,
        "wall_s": wall_s,
    }


def time_left(found: list[Job], states: list[JobState]) -> tuple[float, int]:
    """Seconds of training the jobs not done yet need at the measured rates (each job's own,
    or the sweep's mean for a job not measured yet), and how many jobs that is."""
    measured = [(j, s) for j, s in zip(found, states, strict=True) if float(s["wall_s"]) > 0]
    frames = sum(int(s["frames"]) for _, s in measured)
    gens = sum(int(s["generations"]) for _, s in measured)
    wall = sum(float(s["wall_s"]) for _, s in measured)
    total, left = 0.0, sum(s["state"] != "done" for s in states)
    for job, s in zip(found, states, strict=True):
        if s["state"] == "done":
            continue
        own = remaining(int(s["generations"]), int(s["frames"]), float(s["wall_s"]), job.budget)
        if own.seconds is not None:
            total += own.seconds
        elif own.unit == "frames" and frames:
            total += (job.budget.frames - int(s["frames"])) * wall / frames
        elif own.unit == "generations" and gens:
            total += ((job.budget.generations or 0) - int(s["generations"])) * wall / gens
        else:
            return float("nan"), left  # nothing measured yet
    return total, left


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] not in ("list", "status"):
        print(
            "usage: python -m es_atari.sweep {list,status} +sweep=<name> [overrides ...]\n"
            "       python -m es_atari.sweep status SWEEP_DIR",
            file=sys.stderr,
        )
        return 2
    from hydra.errors import HydraException

    overrides, root = args[1:], None
    if args[0] == "status" and len(args) == 2 and "=" not in args[1]:
        root = Path(args[1])
        if not root.is_dir():
            print(f"error: {root} is not a directory; valid: a sweep's directory", file=sys.stderr)
            return 2
    if root is None and (unreadable := unreadable_override(overrides)) is not None:
        print(f"error: {unreadable}", file=sys.stderr)
        return 2
    if root is None and not any(a.startswith("+sweep=") for a in overrides):
        names = sorted(f.stem for f in (CONF_DIR / "sweep").glob("*.yaml"))
        print(f"error: +sweep=<name> is required; valid: {', '.join(names)}", file=sys.stderr)
        return 2
    try:
        if root is not None:
            overrides = overrides_of(root)
        found = jobs(overrides, root)
    except (HydraException, SweepDirError) as e:
        print(f"error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    if args[0] == "list":
        for job in found:
            print(f"{' '.join(job.overrides):<40} {job.run_dir}")
        print(f"{len(found)} jobs")
        return 0
    if root is not None:
        print(f"{root}: {' '.join(overrides)}")
    counts: dict[str, int] = {}
    states = [job_state(job.run_dir) for job in found]
    print(f"{'job':<36} {'state':<12} {'frames':>14} {'done':>6} {'score':>10}  from")
    for job, s in zip(found, states, strict=True):
        counts[str(s["state"])] = counts.get(str(s["state"]), 0) + 1
        score = "" if s["score"] is None else f"{s['score']:.1f}"
        share = remaining(int(s["generations"]), int(s["frames"]), 0.0, job.budget).fraction
        print(
            f"{' '.join(job.overrides):<36} {s['state']:<12} {s['frames']:>14,} "
            f"{100 * share:>5.0f}% {score:>10}  {s['score_from']}"
        )
    print(f"{len(found)} jobs: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    seconds, left = time_left(found, states)
    if left:
        at_once = max(job.at_once for job in found)
        side = f"; {duration(seconds / at_once)} with {at_once} at once" if at_once > 1 else ""
        rate = "nothing measured yet" if seconds != seconds else "at the rate measured so far"
        print(f"rest: {left} jobs, {duration(seconds)} of training {rate}{side}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
