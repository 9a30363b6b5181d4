"""The report's section for every kind that has no table of the paper's: its runs and learning
curves, read from the run directories alone.

Atari's runs make Table 2 (analysis/tables.py) and MuJoCo's Table 1 and the Humanoid section
(analysis/table1_report.py, analysis/humanoid_report.py). A run of any other kind, one the paper
never ran, gets a section of its own here, keyed by the `env.kind` its config saved: a table of
its runs and a figure of their curves, in the unit its run.json names. Adding a kind to
es_atari therefore needs no change to the analysis.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

from analysis.fmt import markdown
from analysis.runs import Run

# The kinds that have sections of their own (Table 2, and Table 1 with the Humanoid section).
PAPER_KINDS = frozenset({"atari", "mujoco"})
FIGURE_PREFIX = "kind_"


def other_runs(runs: list[Run]) -> list[Run]:
    return [run for run in runs if run.kind not in PAPER_KINDS]


def unit(run: Run) -> str:
    """What the run's `frames` count: run.json's `unit` (eval.json's for an older run), else
    frames."""
    return str(run.info.get("unit") or (run.evaluation or {}).get("unit") or "frames")


def runs_table(runs: list[Run], out: Path) -> pd.DataFrame:
    """One row per run: where it is, how far it got, and its score with its source."""
    rows = []
    for run in sorted(runs, key=lambda r: (r.game, r.budget, r.seed, str(r.path))):
        score, source = run.score()
        if run.evaluation is not None:  # the kind's own protocol, no shortened Table 2 one
            source = "eval.json"
        logged = run.progress["eval_return_mean"].dropna() if len(run.progress) else []
        rows.append(
            {
                "game": run.game,
                "budget": run.budget,
                "seed": run.seed,
                "state": run.state,
                "generations": len(run.progress),
                unit(run): run.frames,
                "best logged eval": float(max(logged)) if len(logged) else None,
                "score": score,
                "score from": source,
                "run": os.path.relpath(run.path, out),
            }
        )
    return pd.DataFrame(rows)


def curves_figure(kind: str, runs: list[Run], figures: Path) -> list[Path]:
    """Every run's logged evaluation (the unperturbed theta) against its unit, one panel per
    game; nothing when no run logged one."""
    games = sorted({r.game for r in runs if r.progress["eval_return_mean"].notna().any()})
    if not games:
        return []
    figures.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(games), figsize=(5 * len(games), 3.8), squeeze=False)
    for ax, game in zip(axes[0], games, strict=True):
        for run in sorted((r for r in runs if r.game == game), key=lambda r: (r.budget, r.seed)):
            df = run.progress.dropna(subset=["eval_return_mean"])
            ax.plot(df["frames"], df["eval_return_mean"], label=f"{run.budget}, seed {run.seed}")
        ax.set_title(game)
        ax.set_xlabel(unit(runs[0]))
        ax.set_ylabel("eval_return_mean")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"kind={kind}: the unperturbed theta's return per generation")
    fig.tight_layout()
    paths = [figures / f"{FIGURE_PREFIX}{kind}.png", figures / f"{FIGURE_PREFIX}{kind}.svg"]
    fig.savefig(paths[0], dpi=110)
    fig.savefig(paths[1], metadata={"Date": None})
    plt.close(fig)
    return paths


def write_section(runs: list[Run], out: Path) -> tuple[list[str], list[Path], dict]:
    """The Markdown of the section, its figures and its numbers for summary.json; nothing when
    every run is Atari's or MuJoCo's."""
    by_kind: dict[str, list[Run]] = {}
    for run in other_runs(runs):
        by_kind.setdefault(run.kind, []).append(run)
    if not by_kind:
        return [], [], {}
    md = [
        "## Other kinds\n",
        "Runs of kinds the paper has no table for, each with its runs and curves. A score is "
        "eval.json's mean (the kind's own evaluation protocol), else the last logged "
        "`eval_return_mean`.\n",
    ]
    written: list[Path] = []
    numbers: dict[str, list[dict]] = {}
    for kind, kind_runs in sorted(by_kind.items()):
        table = runs_table(kind_runs, out)
        table.to_csv(out / f"kind_{kind}.csv", index=False)
        numbers[kind] = table.to_dict("records")
        md += [f"### kind={kind}\n", markdown(table, digits=1)]
        paths = curves_figure(kind, kind_runs, out / "figures")
        written += paths
        md += [f"![{p.stem}](figures/{p.name})\n" for p in paths if p.suffix == ".png"]
    return md, written, numbers
