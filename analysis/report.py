"""The report: one Markdown page with the tables, figures, protocol, budgets and versions.

Assembly only: `compute` derives every table and number the page shows from the runs,
`draw_figures` draws the figures, `write_report` writes the data files (CSV, Table 2 as Markdown
and LaTeX, summary.json) and the page, whose text analysis/render.py writes from a `Report`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from analysis import (
    aggregate_figures,
    aggregates,
    curves,
    humanoid,
    humanoid_report,
    other_kinds,
    render,
    table1_report,
    tables,
)
from analysis.run_tables import configs, pipeline_table, runs_table, versions
from analysis.runs import Run, pipeline_checks, select
from analysis.table2_text import table2_latex, table2_markdown

# Figures this module writes; older ones of these kinds that a new report does not rewrite are
# stale (a game or budget gone from the runs) and are removed so the page never links them.
FIGURE_PREFIXES = (
    "curves_",
    "grid_",
    "runs_",
    "aggregates_",
    "profile_",
    "table1_",
    humanoid_report.FIGURE_PREFIX,
    other_kinds.FIGURE_PREFIX,
)


@dataclass
class Figures:
    """The figures written (PNG and SVG paths), by the part of the page that shows them."""

    curves: list[Path] = field(default_factory=list)  # grid_* and curves_*: runs behind Table 2
    compared: list[Path] = field(default_factory=list)  # runs_*: every run of a game
    aggregates: dict[str, list[Path]] = field(default_factory=dict)  # per budget
    table1: list[Path] = field(default_factory=list)
    humanoid: list[Path] = field(default_factory=list)
    other_kinds: list[Path] = field(default_factory=list)

    def all(self) -> set[Path]:
        return {
            *self.curves,
            *self.compared,
            *self.table1,
            *self.humanoid,
            *self.other_kinds,
            *(p for ps in self.aggregates.values() for p in ps),
        }


@dataclass
class Report:
    """What the page shows, computed from the runs (Atari runs: Table 2; MuJoCo: Table 1)."""

    command: str
    runs: list[Run]  # the Atari runs
    mujoco: list[Run]
    others: list[Run]  # runs of every other kind (analysis/other_kinds.py)
    table: pd.DataFrame  # tables.table2
    budgets: list[str]
    runs_table: pd.DataFrame
    states: dict[str, int]  # runs per state, and per role ("counted as")
    roles: dict[str, int]
    most_frames: int | None  # the most training frames behind a score of ours; None: no results
    paper_es: pd.DataFrame  # the paper's ES against its other columns
    ours_vs: dict[str, pd.DataFrame]  # per budget: ours against each paper column
    counted_games: dict[str, int]  # per budget: the games with a result
    normalised: pd.DataFrame
    normalised_summary: pd.DataFrame
    above: pd.DataFrame
    above_summary: pd.DataFrame
    aggregate: dict[str, dict]  # aggregates.aggregate_with_ci
    checks: pd.DataFrame  # the pipeline checks' table
    configs: pd.DataFrame
    versions: dict[str, list[str]]
    table1_md: list[str] = field(default_factory=list)  # the Table 1 section, when MuJoCo runs
    table1_numbers: dict = field(default_factory=dict)
    humanoid_md: list[str] = field(default_factory=list)  # the Humanoid section, when any
    humanoid_numbers: dict = field(default_factory=dict)
    other_kinds_md: list[str] = field(default_factory=list)  # the Other kinds section, when any
    other_kinds_numbers: dict = field(default_factory=dict)
    figures: Figures = field(default_factory=Figures)

    def summary(self) -> dict[str, Any]:
        """summary.json: the counts and aggregates of the page, as records."""
        return {
            "paper_es_vs": self.paper_es.to_dict("records"),
            "budgets": self.budgets,
            "ours_vs": {b: df.to_dict("records") for b, df in self.ours_vs.items()},
            "human_normalised": self.normalised_summary.to_dict("records"),
            "above_random": self.above_summary.to_dict("records"),
            "ours_aggregate": self.aggregate,
            "pipeline_checks": self.checks.to_dict("records"),
            "runs": len(self.runs) + len(self.mujoco) + len(self.others),
            **(
                {"table1": table1_report.summary_records(self.table1_numbers)}
                if self.table1_md
                else {}
            ),
            **({"humanoid": self.humanoid_numbers} if self.humanoid_numbers else {}),
            **({"other_kinds": self.other_kinds_numbers} if self.other_kinds_numbers else {}),
        }


def compute(runs: list[Run], out: Path, command: str, reps: int = 2000) -> Report:
    """Every table and number of the report, for the Atari runs among `runs` (the MuJoCo runs
    are set aside for Table 1's section, those of other kinds for theirs); run paths are given
    relative to `out`."""
    mujoco = table1_report.mujoco_runs(runs)
    others = other_kinds.other_runs(runs)
    runs = [run for run in runs if run not in mujoco and run not in others]
    table = tables.table2(runs)
    budgets = tables.budgets_of(table)
    runs_df = runs_table(runs, out)
    normalised = tables.normalised_columns(table)
    above = tables.above_random(runs, table)
    behind = select(runs)
    return Report(
        command=command,
        runs=runs,
        mujoco=mujoco,
        others=others,
        table=table,
        budgets=budgets,
        runs_table=runs_df,
        states=runs_df["state"].value_counts().to_dict() if len(runs_df) else {},
        roles=runs_df["counted as"].value_counts().to_dict() if len(runs_df) else {},
        most_frames=max(run.score_frames for run in behind) if behind else None,
        paper_es=tables.win_loss(table, tables.PAPER_ES),
        ours_vs={b: tables.ours_win_loss(table, b) for b in budgets},
        counted_games={b: int(tables.counted(table, b).notna().sum()) for b in budgets},
        normalised=normalised,
        normalised_summary=tables.normalised_summary(normalised, budgets),
        above=above,
        above_summary=tables.above_random_summary(above),
        aggregate=aggregates.aggregate_with_ci(runs, reps=reps),
        checks=pipeline_table(pipeline_checks(runs), out),
        configs=configs(runs),
        versions=versions(runs),
    )


def draw_figures(report: Report, figures: Path, reps: int, table1: list[Path]) -> Figures:
    """The learning curves, the run comparisons and the aggregates' figures of `report`'s runs,
    written to `figures`; with `table1`, the Table 1 section's own."""
    return Figures(
        curves=curves.write_figures(report.runs, figures),
        compared=curves.write_run_comparison(report.runs, figures),
        aggregates=aggregate_figures.write_aggregate_figures(
            report.runs, report.aggregate, figures, reps
        ),
        table1=list(table1),
    )


def write_tables(report: Report, out: Path) -> None:
    """Table 2 (CSV, Markdown, LaTeX) and the per-run and per-game tables behind the page."""
    report.table.to_csv(out / "table2.csv", index=False)
    (out / "table2.md").write_text(table2_markdown(report.table))
    (out / "table2.tex").write_text(table2_latex(report.table))
    report.runs_table.to_csv(out / "runs.csv", index=False)
    report.normalised.to_csv(out / "human_normalised.csv", index=False)
    report.above.to_csv(out / "above_random.csv", index=False)


def _remove_stale_figures(figures: Path, written: set[Path]) -> None:
    for path in figures.glob("*"):
        stale = path.suffix in {".png", ".svg"} and path.name.startswith(FIGURE_PREFIXES)
        if stale and path not in written:
            path.unlink()


def write_report(
    runs: list[Run], out: Path, command: str, reps: int = 2000, ars_logs: Path | None = None
) -> Path:
    """The report of `runs` in `out`: README.md (the page, returned), its figures, and the data
    behind it as files (table2.csv/.md/.tex, runs.csv, human_normalised.csv, above_random.csv,
    summary.json; Table 1's files when MuJoCo runs are among them, the Humanoid section's
    figure when Humanoid runs are)."""
    out.mkdir(parents=True, exist_ok=True)
    report = compute(runs, out, command, reps)
    table1_figures: list[Path] = []
    # Humanoid is no Table 1 task: its runs have their own section (humanoid_report), the
    # other MuJoCo runs Table 1's; each computes, writes and words itself.
    table1_runs = [r for r in report.mujoco if not humanoid.is_humanoid(r)]
    if table1_runs:
        report.table1_md, table1_figures, report.table1_numbers = table1_report.write_section(
            table1_runs, out
        )
    report.humanoid_md, humanoid_figures, report.humanoid_numbers = humanoid_report.write_section(
        report.mujoco, out, ars_logs=ars_logs
    )
    report.other_kinds_md, other_figures, report.other_kinds_numbers = other_kinds.write_section(
        report.others, out
    )
    write_tables(report, out)
    figures = out / "figures"
    report.figures = draw_figures(report, figures, reps, table1_figures)
    report.figures.humanoid = humanoid_figures
    report.figures.other_kinds = other_figures
    _remove_stale_figures(figures, report.figures.all())
    summary = json.dumps(report.summary(), indent=2, default=str)
    (out / "summary.json").write_text(summary + "\n")
    page = out / "README.md"
    page.write_text(render.page(report))
    return page
