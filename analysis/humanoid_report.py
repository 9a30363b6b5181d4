"""The report's Humanoid section: the learning curve against timesteps and hours, and the time
to 6,000 of each run beside the paper's (1,440 and 18 CPUs, and A3C on 32 cores).

Numbers from analysis/humanoid.py; this module draws the figure (figures/humanoid_curve.png and
.svg) and words the section. It appears only when the runs include MuJoCo Humanoid runs.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.ticker

from analysis import humanoid
from analysis.humanoid import STANDING, WALKING
from analysis.runs import Run

FIGURE_PREFIX = "humanoid_"
FIGURE = f"{FIGURE_PREFIX}curve"
HEADING = "## Humanoid: 3D humanoid walking, time to 6,000\n"
AXES = (
    ("timesteps", 1e6, "timesteps of every rollout (millions)"),
    ("hours", 1.0, "hours of training on this machine (wall_s / 3600)"),
)


def label(run: Run) -> str:
    so_far = "" if run.state == "finished" else f" ({run.state})"
    return f"{run.budget}, seed {run.seed}{so_far}"


def _lines(ax, runs: list[Run], column: str, scale: float, legend: bool) -> float:
    """Each run's eval_return_mean, its population mean lighter, a circle where it first
    reached 6,000; the highest value drawn."""
    top = 0.0
    for i, run in enumerate(runs):
        c = humanoid.curve(run)
        if not len(c):
            continue
        color = f"C{i % 10}"
        top = max(top, float(c["eval"].max()), float(c["pop"].max()))
        x = c[column].to_numpy(float) / scale
        names = (
            (f"{label(run)}: eval_return_mean", "its pop_return_mean") if legend else (None,) * 2
        )
        ax.plot(x, c["eval"], color=color, lw=1.4, label=names[0])
        ax.plot(x, c["pop"], color=color, lw=1.1, alpha=0.4, label=names[1])
        hit = c[c["eval"] >= WALKING].head(1)
        if len(hit):
            ax.plot(hit[column] / scale, hit["eval"], "o", color=color, ms=6)
    return top


def _ars(ax, logs: dict[str, Any], column: str, scale: float, legend: bool) -> None:
    """ARS's logged curves, thin and grey, behind ours."""
    for i, df in enumerate(logs.values()):
        name = "ARS's published Humanoid-v1 logs (48 CPUs)" if legend and i == 0 else None
        ax.plot(df[column] / scale, df["eval"], color="0.6", lw=0.6, alpha=0.6, label=name)


def _paper_points(ax, legend: bool) -> None:
    """The times to 6,000 the papers give, on the hours axis: ES on 18 CPUs, ARS on 48."""
    for row, marker in zip(humanoid.paper().itertuples(), ("s", "^", "D", "v"), strict=False):
        if row.cpus == 1440:  # 10 minutes: on this axis a point at the origin says nothing
            continue
        name = f"{row.method}: 6,000 at {row.minutes_to_6000 / 60:.2f} h" if legend else None
        ax.plot(row.minutes_to_6000 / 60, WALKING, marker, color="k", ms=6, mfc="none", label=name)


def plot(runs: list[Run], stem: Path, ars: dict[str, Any] | None = None) -> list[Path]:
    """Two panels (timesteps, hours): per run its eval_return_mean, its population mean lighter,
    a circle where it first reached 6,000; ARS's logged curves in grey where given, and on the
    hours panel the papers' times to 6,000; the 6,000 and 5,000 lines; when every curve stays
    far below them, an inset with the curves at their own scale. PNG and SVG."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.0))
    for n, (ax, (column, scale, xlabel)) in enumerate(zip(axes, AXES, strict=True)):
        if ars:
            _ars(ax, ars, column, scale, legend=n == 0)
        if column == "hours":
            _paper_points(ax, legend=True)
        top = _lines(ax, runs, column, scale, legend=n == 0)
        ax.axhline(WALKING, color="k", ls="--", lw=1, label="6,000: the paper's walking score")
        ax.axhline(STANDING, color="0.5", ls=":", lw=1.2, label="5,000: standing still (5 a step)")
        ax.set_ylim(min(0.0, ax.get_ylim()[0]), max(top, WALKING) * 1.08)
        ax.set_xlim(left=0)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("episode return")
        ax.yaxis.set_major_formatter(matplotlib.ticker.StrMethodFormatter("{x:,.0f}"))
        ax.grid(alpha=0.3)
        if 0 < top < STANDING / 2:  # the curves at their own scale, in the space below 5,000
            inset = ax.inset_axes((0.09, 0.2, 0.88, 0.52))
            _lines(inset, runs, column, scale, legend=False)
            inset.set_xlim(left=0)
            inset.set_title("the same, at its own scale", fontsize=7)
            inset.tick_params(labelsize=7)
            inset.grid(alpha=0.3)
    axes[0].set_title("Humanoid-v5 against timesteps")
    axes[1].set_title("Humanoid-v5 against hours (measured on this machine)")
    if ars:  # ARS's slowest logs run to 3e8: keep our curves readable, ARS's median in view
        ours = [humanoid.curve(r)["timesteps"].max() for r in runs if len(humanoid.curve(r))]
        median = humanoid.ars_summary(ars)["timesteps_median"] or 0.0
        axes[0].set_xlim(0, 1.1 * max([median, *ours]) / AXES[0][1])
    handles, labels = axes[0].get_legend_handles_labels()
    more = [(h, t) for h, t in zip(*axes[1].get_legend_handles_labels(), strict=True)]
    more = [(h, t) for h, t in more if t not in labels]  # the papers' points: the hours panel's
    fig.legend(
        handles + [h for h, _ in more],
        labels + [t for _, t in more],
        loc="lower center",
        ncol=3,
        fontsize=7,
        frameon=False,
    )
    fig.tight_layout(rect=(0, 0.13, 1, 1))
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    fig.savefig(paths[0], dpi=110)
    fig.savefig(paths[1], metadata={"Date": None})
    plt.close(fig)
    return paths


def _n(x: Any, digits: int = 0) -> str:
    return "–" if x is None else f"{x:,.{digits}f}"


def at(timesteps: int, hours: float) -> str:
    """A point of a run's log: '1,234,567 timesteps, 0.42 h'."""
    return f"{timesteps:,} timesteps, {hours:.2f} h"


def time_to(row: dict[str, Any]) -> str:
    """The time-to-6,000 cell: the first crossing's point, or how far the run got without one."""
    if row["reached"]:
        return at(row["reached_timesteps"], row["reached_hours"])
    so_far = "" if row["finished"] else " so far"
    return f"not reached in {row['timesteps']:,} timesteps ({row['hours']:.2f} h){so_far}"


def cpu_minutes_to(row: dict[str, Any]) -> str:
    """cores x hours, and beside it the workers' own CPU time where progress.csv logs it."""
    measured = row["reached_cpu_minutes_measured" if row["reached"] else "cpu_minutes_measured"]
    cell = _cpu_minutes_to(row)
    return cell if measured is None else f"{cell} ({_n(measured)} of the workers' CPU time)"


def _cpu_minutes_to(row: dict[str, Any]) -> str:
    if row["cpu_minutes"] is None:
        return "unknown (no cpus in run.json)"
    if row["reached"]:
        return _n(row["reached_cpu_minutes"])
    return f"not reached in {_n(row['cpu_minutes'])}{'' if row['finished'] else ' so far'}"


def state(row: dict[str, Any]) -> str:
    return "finished" if row["finished"] else f"{row['state']}: numbers so far"


def final(row: dict[str, Any]) -> str:
    if row["final_mean"] is None:
        return "–"
    return f"{row['final_mean']:,.1f} ± {row['final_std']:,.1f} ({row['final_episodes'] or '?'})"


def _table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def comparison_md(rows: list[dict[str, Any]]) -> str:
    """Time to 6,000 and CPU-minutes: the paper's rows, then ours."""
    head = ["run", "where", "CPUs", "time to 6,000", "CPU-minutes to 6,000", "source"]
    out = []
    for p in humanoid.paper().itertuples():
        about = "about " if p.approximate else ""
        out.append(
            [
                p.method,
                p.measured,
                f"{p.cpus:,}",
                f"{about}{p.minutes_to_6000:,} min ({p.minutes_to_6000 / 60:.2f} h)",
                f"{about}{p.cpu_minutes:,}",
                p.source,
            ]
        )
    for r in rows:
        cores = f"{r['cpus']} cores" if r["cpus"] else "cores unknown"
        out.append(
            [
                f"ES (ours), {r['budget']}, seed {r['seed']} ({state(r)})",
                f"measured on this machine ({cores})",
                str(r["cpus"]) if r["cpus"] else "unknown",
                time_to(r),
                cpu_minutes_to(r),
                "this run's progress.csv and run.json",
            ]
        )
    return _table(head, out)


def medians_md(found: list[dict[str, Any]]) -> str:
    head = [
        "budget",
        "seeds",
        "reached 6,000",
        "the median seed's time to 6,000",
        "its CPU-minutes",
    ]
    lines = []
    for m in found:
        if m["median_hours"] is None:
            when = "not reached by the median seed (yet)"
            cpu = "–"
        else:
            when = at(int(m["median_timesteps"]), m["median_hours"])
            if m["unfinished"]:
                when += f" (at most: {m['unfinished']} seed(s) without 6,000 still to go on)"
            cpu = _n(m["median_cpu_minutes"]) if m["median_cpu_minutes"] is not None else "unknown"
            if m["median_cpu_minutes_measured"] is not None:
                cpu += f" ({_n(m['median_cpu_minutes_measured'])} of the workers' CPU time)"
        lines.append([m["budget"], str(m["seeds"]), str(m["reached"]), when, cpu])
    return _table(head, lines)


def runs_md(runs: list[Run], rows: list[dict[str, Any]], out: Path) -> str:
    head = [
        "budget",
        "seed",
        "state",
        "generations",
        "timesteps so far",
        "hours so far",
        "CPUs (workers)",
        "CPU-minutes so far",
        "best eval_return_mean (at)",
        "time to 6,000",
        "final evaluation (episodes)",
        "run",
    ]
    lines = []
    for run, r in zip(runs, rows, strict=True):
        best = "–"
        if r["best"] is not None:
            best = f"{r['best']:,.1f} ({at(r['best_timesteps'], r['best_hours'])})"
        lines.append(
            [
                r["budget"],
                str(r["seed"]),
                state(r),
                str(r["generations"]),
                f"{r['timesteps']:,}",
                f"{r['hours']:.2f}",
                f"{r['cpus'] or 'unknown'} ({r['workers'] if r['workers'] is not None else '?'})",
                _n(r["cpu_minutes"]) if r["cpu_minutes"] is not None else "unknown",
                best,
                time_to(r),
                final(r),
                os.path.relpath(run.path, out),
            ]
        )
    return _table(head, lines)


def projection_md(data: dict[str, Any] | None) -> list[str]:
    """The hook for a projection another module provides (humanoid.PROJECTION_FILE): nothing
    when it is absent; else its text, or its top-level numbers and strings, as that file says."""
    if not data:
        return []
    md = [
        "### Projection\n",
        "From `docs/figures/humanoid_projection.json`, written by another module: a "
        "projection, not a measurement of these runs.\n",
    ]
    if isinstance(data.get("text"), str):
        md.append(data["text"].strip() + "\n")
    scalars = [
        [str(k), f"{v:,}" if isinstance(v, int | float) and not isinstance(v, bool) else str(v)]
        for k, v in data.items()
        if k != "text" and isinstance(v, str | int | float | bool)
    ]
    if scalars:
        md.append(_table(["field", "value"], scalars))
    return md


def ars_md(ars: dict[str, Any]) -> str:
    """What ARS's logs say, computed from them (humanoid.ars_summary)."""
    s = humanoid.ars_summary(ars)
    if not s["reached"]:
        return f"ARS's logs read: {s['logs']}; none reaches 6,000.\n"
    return (
        f"ARS's published Humanoid-v1 logs (modestyachts/ARS, "
        f"`trained_policies/Humanoid-v1/*/log.txt`, read with `--ars-logs`, not copied here; "
        f"their `AverageReward` is the policy's own return): {s['reached']} of {s['logs']} "
        f"reach 6,000, at {s['timesteps_min']:,.0f} to {s['timesteps_max']:,.0f} timesteps "
        f"(median {s['timesteps_median']:,.0f}; {s['hours_median']:.2f} h median on their "
        "machine).\n"
    )


def write_section(
    runs: list[Run],
    out: Path,
    projection_file: Path | None = None,
    ars_logs: Path | None = None,
) -> tuple[list[str], list[Path], dict]:
    """The Markdown of the section for the Humanoid runs among `runs` (none: no section), the
    figures it wrote and its numbers for summary.json; ARS's logs drawn beside ours when
    `ars_logs` names a folder that holds them."""
    found = humanoid.humanoid_runs(runs)
    if not found:
        return [], [], {}
    learning = humanoid.counted(found)
    checks = [r for r in found if r not in learning]
    md = [HEADING]
    md.append(
        "The paper's headline result (§4.1, Figure 1): ES reaches a score of 6,000 on 3D "
        "Humanoid in a median 10 minutes on 1,440 CPUs and 657 minutes on 18 CPU cores (7 runs "
        "each), against about 10 hours for A3C with 32 workers on one machine; wall-clock on "
        "the paper's cluster, no timesteps given. Ours: gymnasium's Humanoid-v5 (what differs "
        "from the paper's -v1: docs/mujoco.md, \"Humanoid: the paper's headline task\"), "
        "`eval_return_mean` (the unperturbed theta without action noise, a few episodes per "
        "generation) against the timesteps of every rollout, evaluation rollouts included, and "
        "against the hours of training measured on this machine (`wall_s`). 6,000 counts as "
        "reached at the first logged generation at or above it (no interpolation). 5,000 is "
        "what standing still for all 1,000 steps pays (5 a step): a score above it needs "
        "forward motion. A run not finished shows its numbers so far.\n"
    )
    rows = [humanoid.numbers(r) for r in learning]
    ars = humanoid.ars_logs(ars_logs) if ars_logs is not None else {}
    written: list[Path] = []
    if learning:
        if any(len(humanoid.curve(r)) for r in learning):
            figures = out / "figures"
            figures.mkdir(parents=True, exist_ok=True)
            written = plot(learning, figures / FIGURE, ars)
            md.append(f"![Humanoid learning curve](figures/{FIGURE}.png)\n")
            md.append(
                "Each run a colour: `eval_return_mean` (solid), the population's mean return "
                "(lighter); a circle where a run first reached 6,000; dashed, 6,000; dotted, "
                "5,000; where every curve stays below 2,500, an inset draws them at their own "
                "scale. Left against timesteps, right against hours on this machine. A run with "
                "`es.reward_shift` (humanoid_walk: ARS's shift of the survival bonus, 5 a step) "
                "logs its population's training returns less the shift; its eval_return_mean is "
                "the task's own reward, as everywhere.\n"
            )
        md.append(
            "Time to 6,000, the paper's rows beside ours. The paper's times are wall-clock on "
            "its cluster; ours are measured on this machine. CPU-minutes (CPUs x minutes) is "
            "the fairer comparison across machines of different sizes; our CPUs are run.json's "
            "`cpus` (the machine's cores when the run started, not its workers: runs side by "
            "side share them), unknown where run.json has none.\n"
        )
        md.append(comparison_md(rows))
        md.append(
            "Each budget's median seed (each quantity's median over the seeds on its own; a "
            "seed that has not reached 6,000 counts above every seed that has):\n"
        )
        md.append(medians_md(humanoid.medians(rows)))
        if ars:
            md.append(ars_md(ars))
        md.append("The Humanoid runs, from their run directories:\n")
        md.append(runs_md(learning, rows, out))
    else:
        md.append("No Humanoid run outside the pipeline checks.\n")
    if checks:
        names = ", ".join(f"{r.budget} seed {r.seed}" for r in checks)
        md.append(f"Humanoid pipeline checks (listed, counted nowhere): {names}.\n")
    md += projection_md(humanoid.projection(projection_file))
    paper = json.loads(humanoid.paper().to_json(orient="records"))  # NaN as null
    numbers = {"runs": rows, "medians": humanoid.medians(rows), "paper": paper}
    if ars:
        numbers["ars_logs"] = humanoid.ars_summary(ars)
    return md, written, numbers
