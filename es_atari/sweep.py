"""`python -m es_atari.sweep {list,status} +sweep=<name> [overrides ...]`

Expands a sweep exactly as Hydra's basic sweeper does (the sweep file's hydra.sweeper.params,
then the command line's overrides, the later value of a key winning) without running it, and
shows each job's run directory:

    list     one line per job: its overrides and its directory
    status   each job as done, running, interrupted, failed or missing, with frames and the
             latest score (eval.json's mean, else the last logged unperturbed-theta return)
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser

from es_atari import runlog

CONF = Path(__file__).resolve().parents[1] / "conf"
STALE_AFTER_S = 3600.0


@dataclass(frozen=True)
class Job:
    overrides: tuple[str, ...]  # this job's own key=value overrides, in the sweep's order
    run_dir: Path


def jobs(overrides: list[str]) -> list[Job]:
    """The jobs of the multirun that `python -m es_atari <overrides>` would launch."""
    import es_atari.__main__  # noqa: F401  (the config schema and the slug resolver)

    parser = OverridesParser.create()
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF)):
        fixed = [o for o in overrides if not parser.parse_override(o).is_sweep_override()]
        base = compose(config_name="config", overrides=fixed, return_hydra_config=True)
        params = {k: str(v) for k, v in (base.hydra.sweeper.params or {}).items()}
        # A job's own overrides: the sweep file's params, replaced by the command line's value
        # of the same key, and the command line's sweeps; everything else is fixed for all jobs.
        varying = []
        for text in overrides:
            parsed = parser.parse_override(text)
            if parsed.is_sweep_override() or parsed.key_or_group in params:
                varying.append(text)
        fixed = [o for o in overrides if o not in varying]
        parsed = parser.parse_overrides([f"{k}={v}" for k, v in params.items()] + varying)
        batches = BasicSweeper.split_arguments(parsed, max_batch_size=None)
        out = []
        for job in (j for batch in batches for j in batch):
            cfg = compose(
                config_name="config", overrides=fixed + list(job), return_hydra_config=True
            )
            out.append(Job(tuple(job), Path(cfg.hydra.sweep.dir) / str(cfg.hydra.sweep.subdir)))
        return out


def job_state(run_dir: Path) -> dict[str, object]:
    status_path = run_dir / runlog.STATUS_FILE
    if not status_path.exists():
        return {"state": "missing", "frames": 0, "score": None, "score_from": ""}
    status = json.loads(status_path.read_text())
    state = status.get("state", "unknown")
    if state == "finished":
        state = "done"
    elif state == "running" and time.time() - float(status.get("updated", 0)) > STALE_AFTER_S:
        state = "stale"
    score, source = None, ""
    if (run_dir / runlog.EVAL_FILE).exists():
        score = json.loads((run_dir / runlog.EVAL_FILE).read_text())["mean"]
        source = runlog.EVAL_FILE
    elif (run_dir / runlog.PROGRESS_FILE).exists():
        import pandas as pd

        logged = pd.read_csv(run_dir / runlog.PROGRESS_FILE)["eval_return_mean"].dropna()
        if len(logged):
            score, source = float(logged.iloc[-1]), "last logged eval"
    return {
        "state": state,
        "frames": int(status.get("frames", 0)),
        "score": score,
        "score_from": source,
    }


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] not in ("list", "status"):
        print(
            "usage: python -m es_atari.sweep {list,status} +sweep=<name> [overrides ...]",
            file=sys.stderr,
        )
        return 2
    from hydra.errors import HydraException

    try:
        found = jobs(args[1:])
    except HydraException as e:
        print(f"error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    if args[0] == "list":
        for job in found:
            print(f"{' '.join(job.overrides):<40} {job.run_dir}")
        print(f"{len(found)} jobs")
        return 0
    counts: dict[str, int] = {}
    print(f"{'job':<36} {'state':<12} {'frames':>14} {'score':>10}  from")
    for job in found:
        s = job_state(job.run_dir)
        counts[str(s["state"])] = counts.get(str(s["state"]), 0) + 1
        score = "" if s["score"] is None else f"{s['score']:.1f}"
        print(
            f"{' '.join(job.overrides):<36} {s['state']:<12} {s['frames']:>14,} {score:>10}  "
            f"{s['score_from']}"
        )
    print(f"{len(found)} jobs: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
