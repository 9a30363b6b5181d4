"""The report's Table 1 section: the MuJoCo runs against TRPO's learning-progress levels.

Paper §4.1 and supplement Table 3 (arXiv:1703.03864 v2): for each task, the timesteps ES needs
to reach 25/50/75/100% of TRPO's progress at 5M timesteps, beside TRPO's. For every budget with
MuJoCo runs: each task's mean learning curve over its seeds (analysis/table1.py `mean_curve`),
the first timestep it reaches each level (`compare`: "not reached in N timesteps" otherwise),
the paper's TRPO and ES timesteps, both ratios, the curves with the four levels, and the
environment-version caveats of the tasks shown (docs/mujoco.md has the sources).

The curve of a run is its `eval_return_mean` (the unperturbed theta without action noise, the
reference's EvalEpRewMean) against `steps`, which for MuJoCo counts the timesteps of every
rollout, evaluation rollouts included (the reference's TimestepsSoFar), and ends with the final
theta's evaluation (`curve`). Runs of a pipeline
budget (mujoco_smoke) are listed and counted nowhere. Reads run directories only.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from analysis import table1
from analysis.runs import Run, is_pipeline_budget

MUJOCO = "mujoco"
FIGURE_PREFIX = "table1_"
# gymnasium -v5 against the paper's gym -v1, per task (docs/mujoco.md, "-v5 against -v1").
CAVEATS = {
    "Hopper": "no healthy reward on the terminating step (a terminating episode scores 1 lower)",
    "Walker2d": "both feet have friction 1.9 (v1: right foot 0.9), and no healthy reward on the "
    "terminating step",
    "InvertedPendulum": "controls are clamped to ±3 (v1 applied them unclamped), and no reward "
    "on the terminating step",
    "InvertedDoublePendulum": "9 observations instead of 11 (two always-zero constraint forces "
    "dropped: 4,865 parameters instead of 4,993), and no alive bonus (10) on the terminating step",
}
ALL_TASKS = "every task: MuJoCo 4.0 instead of 1.31 (different solver and contact details)"


def mujoco_runs(runs: list[Run]) -> list[Run]:
    return [r for r in runs if r.kind == MUJOCO]


def curve(run: Run) -> table1.Curve | None:
    """(timesteps, eval_return_mean) of one run; None if it logged no evaluation yet. A logged
    generation evaluates the theta it started from, so the theta its last update made appears
    in the log only through the run's final evaluation (eval.json): that is the curve's last
    point, placed after the run's timesteps and the evaluation's own, when it is of that theta."""
    p = run.progress
    if not len(p) or "eval_return_mean" not in p:
        return None
    steps = (p["steps"] if "steps" in p else p["frames"]).to_numpy()
    returns = p["eval_return_mean"].to_numpy()
    final = run.evaluation
    if (
        final is not None
        and "theta_sha256" in p
        and final.get("theta_sha256") == p["theta_sha256"].iloc[-1]
        and final.get("training_frames") == int(steps[-1])
    ):
        steps = np.append(steps, steps[-1] + int(final["frames"]))
        returns = np.append(returns, float(final["mean"]))
    c = table1.Curve.of((steps, returns))
    return c if c.timesteps.size else None


def _by_task(runs: list[Run]) -> dict[str, list[Run]]:
    out: dict[str, list[Run]] = {}
    for run in sorted(runs, key=lambda r: (r.seed, str(r.path))):
        try:
            out.setdefault(table1.task_name(run.game), []).append(run)
        except KeyError:
            continue  # not a Table 1 task: listed with the runs, in no table
    return {t: out[t] for t in table1.TASKS if t in out}


def _final_score(run: Run) -> str:
    """The final theta's evaluation (eval.json): a seed stuck below the mean curve shows here."""
    final = run.evaluation
    if not final or final.get("mean") is None:
        return "–"
    n = len(final.get("scores") or []) or (final.get("protocol") or {}).get("episodes", "?")
    return f"{float(final['mean']):.1f} ± {float(final.get('std') or 0.0):.1f} ({n})"


def _runs_md(runs: list[Run], out: Path) -> str:
    head = (
        "| task | seed | budget | state | generations | timesteps | of budget "
        "| final score (episodes) | run |"
    )
    lines = [head, "|" + " --- |" * 9]
    for r in sorted(runs, key=lambda r: (r.budget, r.game, r.seed)):
        logged = len(r.progress) and "steps" in r.progress
        steps = int(r.progress["steps"].iloc[-1]) if logged else r.frames
        path = os.path.relpath(r.path, out)
        limit = (r.config.get("budget") or {}).get("frames")
        of = f"{limit:,}" if isinstance(limit, int) else ""
        lines.append(
            f"| {r.game} | {r.seed} | {r.budget} | {r.state} | {len(r.progress)} | {steps:,} "
            f"| {of} | {_final_score(r)} | {path} |"
        )
    return "\n".join(lines) + "\n"


def write_section(runs: list[Run], out: Path) -> tuple[list[str], list[Path], dict]:
    """The Markdown of the section, the figures it wrote and its numbers for summary.json."""
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    md = ["## Table 1: MuJoCo, timesteps to TRPO's learning-progress levels\n"]
    md.append(
        "Paper §4.1 and Table 3: the timesteps ES needs to reach 25/50/75/100% of TRPO's "
        "progress at 5M timesteps. Ours: per task, the mean over seeds of the learning curve "
        "(`eval_return_mean`, the unperturbed theta without action noise, "
        "`es.eval_episodes` episodes per generation, ending with the final theta's "
        "evaluation, `eval.json`) against timesteps of every rollout, evaluation rollouts "
        "included, as the reference counts them; the mean runs over the "
        "span every seed covers. A level counts as reached at the first logged generation at or "
        "above it (no interpolation); `≤` where that is the first logged generation (an upper "
        "bound, not a measured crossing). `Ours / TRPO` is the analogue of the paper's Table 1; "
        "`Ours / ES (paper)` sets ours beside the paper's ES.\n"
    )
    written: list[Path] = []
    numbers: dict[str, list[dict]] = {}
    counted = [r for r in runs if not is_pipeline_budget(r.budget)]
    for budget in sorted({r.budget for r in counted}):
        tasks = _by_task([r for r in counted if r.budget == budget])
        curves, seed_curves = {}, {}
        for name, task_runs in tasks.items():
            found = [c for c in map(curve, task_runs) if c is not None]
            if found:
                curves[name] = table1.mean_curve(found)
                seed_curves[name] = found
        md.append(f"### {budget} budget\n")
        if not curves:
            md.append("No logged evaluation yet.\n")
            continue
        seeds = ", ".join(f"{t} {len(tasks[t])}" for t in curves)
        md.append(f"Seeds per task: {seeds}.\n")
        table = table1.compare(curves)
        table.to_csv(out / f"table1_{budget}.csv", index=False)
        md.append(table1.to_markdown(table))
        notes = [f"- {t}: {CAVEATS[t]}" for t in curves if t in CAVEATS]
        md.append("Where the -v5 tasks differ from the paper's -v1 (docs/mujoco.md):\n")
        md.append("\n".join([*notes, f"- {ALL_TASKS}"]) + "\n")
        path = figures / f"{FIGURE_PREFIX}{budget}.png"
        table1.plot(curves, path, seeds=seed_curves)
        written.append(path)
        md.append(f"![Table 1 curves, {budget}](figures/{path.name})\n")
        md.append(
            "Each panel: our mean curve over the seeds (thin grey: each seed); dashed, TRPO's "
            "four levels; triangles, where the paper's ES reached each level; circles, where "
            "the mean curve did. Also as "
            f"[CSV](table1_{budget}.csv).\n"
        )
        numbers[budget] = table.to_dict("records")
    checks = [r for r in runs if is_pipeline_budget(r.budget)]
    if counted:
        md += ["MuJoCo runs behind this section:\n", _runs_md(counted, out)]
    else:
        md.append("No MuJoCo run outside the pipeline checks.\n")
    if checks:
        md.append("MuJoCo pipeline checks (smoke budget: listed, counted nowhere):\n")
        md.append(_runs_md(checks, out))
    return md, written, numbers


def summary_records(numbers: dict) -> dict[str, list[dict]]:
    """JSON-safe: NaN (a level not reached) as None."""

    def clean(v: object) -> object:
        return None if isinstance(v, float) and pd.isna(v) else v

    return {b: [{k: clean(v) for k, v in r.items()} for r in rows] for b, rows in numbers.items()}
