"""The Humanoid section's numbers: each Humanoid run's curve, best score and time to 6,000, and
the paper's times to 6,000 (analysis/reference/humanoid_paper.csv).

The paper's headline result (arXiv:1703.03864 §4.1, Figure 1) is 3D Humanoid walking, a score of
6,000, in a median 10 minutes on 1,440 CPUs and 657 minutes on 18 CPU cores, against about 10
hours for A3C on 32 cores: wall-clock on its cluster, no timesteps. Ours are read from the run
directories only: `eval_return_mean` (the unperturbed theta, no action noise) against the
timesteps of every rollout (`steps`, else `frames`) and the hours of training (`wall_s`), the
run's state (a run not finished has numbers so far), its final evaluation (eval.json) and the
machine's cores (run.json `cpus`). 6,000 counts as reached at the first logged generation at or
above it, no interpolation. CPU-minutes (cpus x minutes) set the two kinds of machine side by
side.
"""

from __future__ import annotations

import json
import math
import statistics
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.reference import read_csv
from analysis.runs import Run, is_pipeline_budget
from es_atari.core.names import task_key

MUJOCO = "mujoco"
TASK = "Humanoid"
WALKING = 6000.0  # the paper's "3D humanoid walking" score (§4.1, Figure 1)
STANDING = 5000.0  # what standing still for all 1,000 steps pays: 5 a step
# Written by another module (a projection of our curve); absent: the report says nothing of it.
PROJECTION_FILE = Path(__file__).resolve().parents[1] / "docs/figures/humanoid_projection.json"


def is_humanoid(run: Run) -> bool:
    """A MuJoCo run of Humanoid ("Humanoid", "Humanoid-v5", ...; not HumanoidStandup)."""
    return run.kind == MUJOCO and task_key(run.game) == task_key(TASK)


def humanoid_runs(runs: list[Run]) -> list[Run]:
    return sorted(
        (r for r in runs if is_humanoid(r)), key=lambda r: (r.budget, r.seed, str(r.path))
    )


def counted(runs: list[Run]) -> list[Run]:
    """The learning runs: pipeline budgets (mujoco_smoke) left out."""
    return [r for r in runs if not is_pipeline_budget(r.budget)]


@cache
def paper() -> pd.DataFrame:
    """The paper's times to 6,000, one row per method, with cpu_minutes (cpus x minutes)."""
    df = read_csv("humanoid_paper.csv")
    df["cpu_minutes"] = df["cpus"] * df["minutes_to_6000"]
    return df


def timesteps(progress: pd.DataFrame) -> np.ndarray:
    """Timesteps of every rollout so far, per logged generation (`steps`, else `frames`)."""
    if "steps" in progress and progress["steps"].notna().all():
        return progress["steps"].to_numpy(np.float64)
    return progress["frames"].to_numpy(np.float64)


def curve(run: Run) -> pd.DataFrame:
    """The logged generations with an evaluation: timesteps, hours, eval and pop means."""
    p = run.progress
    if not len(p):
        return pd.DataFrame(columns=["timesteps", "hours", "eval", "pop"])
    df = pd.DataFrame(
        {
            "timesteps": timesteps(p),
            "hours": p["wall_s"].to_numpy(np.float64) / 3600,
            "eval": p["eval_return_mean"].to_numpy(np.float64),
            "pop": p["pop_return_mean"].to_numpy(np.float64),
        }
    )
    return df.dropna(subset=["eval"]).reset_index(drop=True)


def cpu_minutes_logged(progress: pd.DataFrame) -> np.ndarray | None:
    """The workers' CPU time so far, in minutes, per logged generation (progress.csv `cpu_s`,
    process time: other load on the cores does not count); None where a row lacks it."""
    if "cpu_s" not in progress or not len(progress) or progress["cpu_s"].isna().any():
        return None
    return progress["cpu_s"].to_numpy(np.float64).cumsum() / 60


def cpus(run: Run) -> int | None:
    """The machine's cores as run.json records them (os.cpu_count() at the run's start)."""
    n = run.info.get("cpus")
    return int(n) if isinstance(n, int | float) and not isinstance(n, bool) and n > 0 else None


def _nan(x: Any) -> Any:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x


def numbers(run: Run, threshold: float = WALKING) -> dict[str, Any]:
    """One run's row: state, so-far totals, best score and where, time to `threshold`, CPU-minutes,
    final evaluation. Times and timesteps are those of the logged generation (no interpolation)."""
    p = run.progress
    steps = int(timesteps(p)[-1]) if len(p) else 0
    hours = float(p["wall_s"].iloc[-1]) / 3600 if len(p) else 0.0
    c = curve(run)
    n = cpus(run)
    row: dict[str, Any] = {
        "budget": run.budget,
        "seed": run.seed,
        "state": run.state,
        "finished": run.state == "finished",
        "generations": len(p),
        "timesteps": steps,
        "hours": hours,
        "cpus": n,
        "workers": run.workers,
        "cpu_minutes": n * hours * 60 if n else None,
        "cpu_minutes_measured": None,
        "best": None,
        "best_timesteps": None,
        "best_hours": None,
        "reached": False,
        "reached_timesteps": None,
        "reached_hours": None,
        "reached_cpu_minutes": None,
        "reached_cpu_minutes_measured": None,
        "final_mean": None,
        "final_std": None,
        "final_episodes": None,
    }
    measured = cpu_minutes_logged(p)
    if measured is not None:
        row["cpu_minutes_measured"] = float(measured[-1])
    if len(c):
        best = int(c["eval"].to_numpy().argmax())
        row.update(
            best=float(c["eval"].iloc[best]),
            best_timesteps=int(c["timesteps"].iloc[best]),
            best_hours=float(c["hours"].iloc[best]),
        )
        hit = c.index[c["eval"] >= threshold]
        if len(hit):
            t, h = int(c["timesteps"].iloc[hit[0]]), float(c["hours"].iloc[hit[0]])
            row.update(
                reached=True,
                reached_timesteps=t,
                reached_hours=h,
                reached_cpu_minutes=n * h * 60 if n else None,
            )
            if measured is not None:  # the generation's row in progress.csv is c's row hit[0]
                at_row = int(np.flatnonzero(timesteps(p) == t)[0])
                row["reached_cpu_minutes_measured"] = float(measured[at_row])
    final = run.evaluation
    if final and final.get("mean") is not None:
        episodes = len(final.get("scores") or []) or (final.get("protocol") or {}).get("episodes")
        row.update(
            final_mean=float(final["mean"]),
            final_std=float(final.get("std") or 0.0),
            final_episodes=episodes,
        )
    return {k: _nan(v) for k, v in row.items()}


def median_seed(rows: list[dict[str, Any]], key: str) -> float | None:
    """The median seed's `key` at its first 6,000, a seed without one counted above every seed
    with one; None where the median falls on a seed without one (or between it and another)."""
    values = [float(r[key]) if r["reached"] and r[key] is not None else math.inf for r in rows]
    middle = statistics.median(values) if values else math.inf
    return None if math.isinf(middle) else middle


def medians(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per budget: its seeds, how many reached 6,000, and the median seed's time to it."""
    out = []
    for budget in sorted({r["budget"] for r in rows}):
        seeds = [r for r in rows if r["budget"] == budget]
        out.append(
            {
                "budget": budget,
                "seeds": len(seeds),
                "reached": sum(r["reached"] for r in seeds),
                # seeds not there yet that may still get there: the median is at most so far
                "unfinished": sum(not r["reached"] and not r["finished"] for r in seeds),
                **{
                    f"median_{key}": median_seed(seeds, f"reached_{key}")
                    for key in ("timesteps", "hours", "cpu_minutes", "cpu_minutes_measured")
                },
            }
        )
    return out


# ARS's published Humanoid-v1 training logs (Mania, Guy and Recht 2018; modestyachts/ARS,
# trained_policies/Humanoid-v1/*/log.txt, tab-separated): read from a checkout the user names
# (`python -m analysis --ars-logs DIR`), never copied into this repository.
ARS_COLUMNS = ("Time", "Iteration", "AverageReward", "timesteps")


def ars_logs(folder: Path) -> dict[str, pd.DataFrame]:
    """Each ARS log under `folder` (a checkout of modestyachts/ARS or any folder above its
    logs), by its path below Humanoid-v1: timesteps, hours on ARS's machine, reward (ARS's
    AverageReward: the policy's own return, no shift). Files of another shape are skipped."""
    logs: dict[str, pd.DataFrame] = {}
    for path in sorted(Path(folder).rglob("log.txt")):
        if "Humanoid" not in str(path):
            continue
        try:
            df = pd.read_csv(path, sep="\t")
        except (OSError, ValueError):
            continue
        if not set(ARS_COLUMNS) <= set(df.columns):
            continue
        name = str(path.parent).split("Humanoid-v1/")[-1]
        logs[name] = pd.DataFrame(
            {
                "timesteps": df["timesteps"].to_numpy(np.float64),
                "hours": df["Time"].to_numpy(np.float64) / 3600,
                "eval": df["AverageReward"].to_numpy(np.float64),
            }
        )
    return logs


def ars_summary(logs: dict[str, pd.DataFrame], threshold: float = WALKING) -> dict[str, Any]:
    """How many ARS logs reach `threshold`, and their timesteps and hours at the first logged
    point at or above it (no interpolation, as for our runs)."""
    reached = []
    for df in logs.values():
        hit = df.index[df["eval"] >= threshold]
        if len(hit):
            reached.append((float(df["timesteps"][hit[0]]), float(df["hours"][hit[0]])))
    steps = sorted(t for t, _ in reached)
    hours = sorted(h for _, h in reached)
    return {
        "logs": len(logs),
        "reached": len(reached),
        "timesteps_min": steps[0] if steps else None,
        "timesteps_median": float(np.median(steps)) if steps else None,
        "timesteps_max": steps[-1] if steps else None,
        "hours_median": float(np.median(hours)) if hours else None,
    }


def projection(path: Path | None = None) -> dict[str, Any] | None:
    """The projection another module writes (PROJECTION_FILE); None when absent or unreadable:
    the report then says nothing about projections."""
    path = PROJECTION_FILE if path is None else Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data else None
