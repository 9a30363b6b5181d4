"""The report's tables about runs: every run and what it counts as, the resolved configs under
each budget, the package versions, and the pipeline checks."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pandas as pd

from analysis import reference
from analysis.fmt import LOGGED_MARK, fmt
from analysis.fmt import frames as fmt_frames
from analysis.runs import PIPELINE, PROVISIONAL, RESULT, Run

COUNTED_AS = {RESULT: "result", PROVISIONAL: f"provisional ({LOGGED_MARK})", PIPELINE: PIPELINE}


def _eval_protocol(run: Run) -> str:
    """The evaluation a run had (eval.json's protocol), else the one its config sets."""
    if run.evaluation is not None:
        p = run.evaluation.get("protocol", {})
        if "table2" not in p:
            return "eval.json without a protocol"
        kind = "Table 2" if p.get("table2") else "shortened"
    else:
        p = run.config.get("evaluate", {})
        kind = "configured; no eval.json yet"
    max_frames = p.get("max_frames")
    cap = f"{max_frames:,}-frame cap" if isinstance(max_frames, int) else "no frame cap"
    return f"{p.get('episodes')} episodes, up to {p.get('noop_max')} no-ops, {cap} ({kind})"


def _episode_cap(es: dict[str, Any]) -> str:
    cap = es.get("episode_cap", {})
    initial = fmt(cap.get("initial"))
    return initial if cap.get("mode", "fixed") == "fixed" else f"{cap.get('mode')}, from {initial}"


def _identity(run: Run) -> dict[str, Any]:
    """The columns that name a run in every table of runs."""
    name = reference.paper_name(run.game) or run.game
    return {"game": name, "seed": run.seed, "budget": run.budget, "state": run.state}


def runs_table(runs: list[Run], out: Path) -> pd.DataFrame:
    """Every run: what it is, how far it got, its score and what it counts as."""
    return pd.DataFrame([_run_row(run, out) for run in runs])


def _run_row(run: Run, out: Path) -> dict[str, Any]:
    score, source = run.score()
    progress = {"generations": len(run.progress), "frames": run.frames}
    return (
        _identity(run)
        | {"backend": run.backend, **progress, "hours": round(run.hours, 2)}
        | {"score": score, "score from": source, "counted as": COUNTED_AS[run.role]}
        | {"run": os.path.relpath(run.path, out)}
    )


def configs(runs: list[Run]) -> pd.DataFrame:
    """One row per distinct resolved config (the one each run ended under) within a budget
    name, with the runs that used it and the frames each actually trained."""
    groups: dict[tuple[str, ...], list[Run]] = {}
    for run in sorted(runs, key=lambda r: (r.budget, r.game, r.seed, str(r.path))):
        es = run.config.get("es", {})
        budget = run.config.get("budget", {})
        key = (
            run.budget,
            fmt_frames(budget.get("frames")),
            fmt(budget.get("generations")),
            fmt(es.get("population")),
            f"{es.get('sigma'):g}" if es.get("sigma") is not None else "",
            f"{es.get('learning_rate'):g}" if es.get("learning_rate") is not None else "",
            _episode_cap(es),
            _eval_protocol(run),
        )
        groups.setdefault(key, []).append(run)
    rows = []
    for key, group in groups.items():
        names = [f"{reference.paper_name(r.game) or r.game} s{r.seed}" for r in group]
        frames = [r.frames for r in group]
        used = (
            ", ".join(fmt_frames(f) for f in frames)
            if len(group) <= 4  # beyond a few runs a list is unreadable: the range
            else f"{fmt_frames(min(frames))} to {fmt_frames(max(frames))}"
        )
        rows.append(
            {
                "budget": key[0],
                "runs": ", ".join(names),
                "frames used": used,
                "budget.frames": key[1],
                "generations": key[2],
                "population": key[3],
                "sigma": key[4],
                "learning rate": key[5],
                "episode cap (steps)": key[6],
                "evaluation": key[7],
            }
        )
    return pd.DataFrame(rows)


def versions(runs: list[Run]) -> dict[str, list[str]]:
    out: dict[str, set[str]] = {}
    for run in runs:
        for name, version in run.info.get("versions", {}).items():
            out.setdefault(name, set()).add(version)
    return {k: sorted(v) for k, v in sorted(out.items())}


def pipeline_table(checks: list[Run], out: Path) -> pd.DataFrame:
    """The pipeline checks: smoke runs and shortened protocols, and why none is a result."""
    why = {id(run): run.role_and_reason()[1] for run in checks}
    return pd.DataFrame(
        [
            _identity(run)
            | {"frames": fmt_frames(run.frames), "score": run.score()[0]}
            | {"evaluation": _eval_protocol(run), "why not a result": why[id(run)]}
            | {"run": os.path.relpath(run.path, out)}
            for run in checks
        ]
    )
