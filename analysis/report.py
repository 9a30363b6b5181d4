"""The report: one Markdown page with the tables, figures, protocol, budgets and versions."""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any

import pandas as pd

from analysis import curves, reference, tables
from analysis.reference import OURS, PAPER_COLUMNS
from analysis.runs import Run

SIGN_MARK = "†"
LOGGED_MARK = "*"


def _fmt(x: Any, digits: int = 1) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    if isinstance(x, float):
        return f"{x:,.{digits}f}"
    return str(x)


def _ours_cell(row: pd.Series) -> str:
    if pd.isna(row[OURS]):
        return ""
    cell = _fmt(row[OURS])
    if row["ours_seeds"] > 1:
        cell += f" ± {_fmt(row['ours_std'])}"
    if not row["ours_from_eval"]:
        cell += LOGGED_MARK
    return cell


def table2_markdown(table: pd.DataFrame) -> str:
    labels = [label for label, _ in PAPER_COLUMNS.values()]
    head = ["game", *labels, "ES (ours)", "seeds", "our budget", "our frames"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for _, row in table.iterrows():
        cells = [row["game"] + (f" {SIGN_MARK}" if isinstance(row["sign_note"], str) else "")]
        for column in PAPER_COLUMNS:
            value = _fmt(row[column])
            cells.append(f"**{value}**" if value and row["best_paper"] == column else value)
        cells.append(_ours_cell(row))
        cells.append(str(int(row["ours_seeds"])) if not pd.isna(row["ours_seeds"]) else "")
        cells.append(row["ours_budget"] if isinstance(row["ours_budget"], str) else "")
        cells.append(f"{row['ours_frames'] / 1e6:,.2f}M" if not pd.isna(row["ours_frames"]) else "")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table2_latex(table: pd.DataFrame) -> str:
    labels = [label for label, _ in PAPER_COLUMNS.values()]
    lines = [
        "\\begin{tabular}{l" + "r" * (len(labels) + 2) + "}",
        "\\toprule",
        "Game & " + " & ".join(labels) + " & ES (ours) & seeds \\\\",
        "\\midrule",
    ]
    for _, row in table.iterrows():
        cells = [
            row["game"].replace("&", "\\&")
            + ("$^\\dagger$" if isinstance(row["sign_note"], str) else "")
        ]
        for column in PAPER_COLUMNS:
            value = _fmt(row[column])
            cells.append(f"\\textbf{{{value}}}" if value and row["best_paper"] == column else value)
        cells.append(_ours_cell(row).replace("±", "$\\pm$").replace(LOGGED_MARK, "$^*$"))
        cells.append(str(int(row["ours_seeds"])) if not pd.isna(row["ours_seeds"]) else "")
        lines.append(" & ".join(cells) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"


def _md(df: pd.DataFrame, digits: int = 2) -> str:
    head = list(df.columns)
    lines = ["| " + " | ".join(map(str, head)) + " |", "|" + " --- |" * len(head)]
    for _, row in df.iterrows():
        lines.append("| " + " | ".join(_fmt(v, digits) for v in row) + " |")
    return "\n".join(lines) + "\n"


def _runs_table(runs: list[Run], out: Path) -> pd.DataFrame:
    rows = []
    for run in runs:
        score, source = run.score()
        rows.append(
            {
                "game": reference.paper_name(run.game) or run.game,
                "seed": run.seed,
                "budget": run.budget,
                "backend": run.backend,
                "state": run.state,
                "generations": len(run.progress),
                "frames": run.frames,
                "hours": round(run.hours, 2),
                "score": score,
                "score from": source,
                "run": os.path.relpath(run.path, out),
            }
        )
    return pd.DataFrame(rows)


def _budgets(runs: list[Run]) -> pd.DataFrame:
    seen: dict[str, dict[str, Any]] = {}
    for run in runs:
        es = run.config.get("es", {})
        budget = run.config.get("budget", {})
        seen.setdefault(
            run.budget,
            {
                "budget": run.budget,
                "frames": budget.get("frames"),
                "generations": budget.get("generations"),
                "population": es.get("population"),
                "sigma": es.get("sigma"),
                "learning rate": es.get("learning_rate"),
                "episode cap (steps)": es.get("episode_cap", {}).get("initial"),
                "eval episodes": run.config.get("evaluate", {}).get("episodes"),
                "eval frame cap": run.config.get("evaluate", {}).get("max_frames"),
            },
        )
    return pd.DataFrame(list(seen.values()))


def _versions(runs: list[Run]) -> dict[str, list[str]]:
    out: dict[str, set[str]] = {}
    for run in runs:
        for name, version in run.info.get("versions", {}).items():
            out.setdefault(name, set()).add(version)
    return {k: sorted(v) for k, v in sorted(out.items())}


def write_report(runs: list[Run], out: Path, command: str, reps: int = 2000) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    figures = out / "figures"
    table = tables.table2(runs)
    table.to_csv(out / "table2.csv", index=False)
    (out / "table2.md").write_text(table2_markdown(table))
    (out / "table2.tex").write_text(table2_latex(table))
    runs_df = _runs_table(runs, out)
    runs_df.to_csv(out / "runs.csv", index=False)
    paper_es = tables.win_loss(table, "es_ff_1hour")
    ours = (
        tables.win_loss(table.assign(**{"ours_vs": table[OURS]}), OURS)
        if len(table[OURS].dropna())
        else pd.DataFrame()
    )
    normalised = tables.normalised_columns(table)
    normalised.to_csv(out / "human_normalised.csv", index=False)
    norm_summary = tables.normalised_summary(normalised)
    aggregate = tables.aggregate_with_ci(runs, reps=reps)
    written = curves.write_figures(runs, figures)
    summary = {
        "paper_es_vs": paper_es.to_dict("records"),
        "ours_vs": ours.to_dict("records") if len(ours) else [],
        "human_normalised": norm_summary.to_dict("records"),
        "ours_aggregate": aggregate,
        "runs": len(runs),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")

    md: list[str] = []
    md.append("# es-atari report: Table 2 and learning curves\n")
    md.append(
        f"Generated {time.strftime('%Y-%m-%d %H:%M')} by `{command}` from {len(runs)} run "
        "directories. Regenerate it at any time with the same command; it reads run "
        "directories only.\n"
    )
    most_frames = max((run.frames for run in runs), default=0)
    md.append(
        "**Read our column for what it is**: our scores come from the runs listed below, "
        f"of {most_frames / 1e6:,.1f}M training frames at most (their `frames` column); the "
        "paper's ES FF column is 1 billion frames per game on 720 CPUs.\n"
    )
    md.append("## Runs\n")
    md.append(_md(runs_df) if len(runs_df) else "No runs found.\n")
    states = runs_df["state"].value_counts().to_dict() if len(runs_df) else {}
    md.append(
        f"States: {', '.join(f'{k}: {v}' for k, v in states.items()) or 'none'}. "
        "Unfinished and failed runs are listed and their curves drawn; their score is the "
        "last logged evaluation of the unperturbed theta, marked `*` in Table 2.\n"
    )
    md.append("## Table 2, reproduced\n")
    md.append(
        "The paper's five columns (signed; see the caveats below) and ours: the mean of "
        "the Table 2 evaluation (`eval.json`: 10 episodes, up to 30 no-ops, 108,000-frame "
        f"cap, final theta) over seeds, ± the standard deviation across seeds; `{LOGGED_MARK}` "
        "marks a score taken from the last logged evaluation instead (unfinished runs, or "
        "runs whose evaluation used a shortened protocol, like the smoke budget's). A game's row "
        "uses the runs of its largest budget. Bold: the best of the paper's five "
        f"columns, recomputed from the signed values. `{SIGN_MARK}`: the HyperNEAT and A2C "
        "FF signs of this game could not be verified (reference/README.md). Games we have "
        "not run are blank. Also as [CSV](table2.csv) and [LaTeX](table2.tex).\n"
    )
    md.append(table2_markdown(table))
    md.append("## Summary\n")
    md.append(
        "The paper's ES FF 1 hour column against the others, on the 50 rows (a check of "
        "this stage: the paper reports 23 better and 28 worse against A3C FF over 51 games; "
        "on these 50 rows it is 22 and 28):\n"
    )
    md.append(_md(paper_es, 0))
    if len(ours):
        md.append("Our ES against each paper column, on the games we ran:\n")
        md.append(_md(ours, 0))
    md.append(
        "Human-normalised scores, (score - random) / (human - random), each column with "
        "its own protocol's Random/Human pair (DQN and A3C FF: human starts; ES FF, A2C FF "
        "and ours: no-op starts; HyperNEAT's protocol is neither and uses the no-op pair). "
        "Video Pinball's no-op random score is 16,256.9 (dqn_zoo); its human-random span is "
        "small, so its normalised scores are extreme. Per game: "
        "[human_normalised.csv](human_normalised.csv).\n"
    )
    md.append(_md(norm_summary))
    if aggregate:
        md.append(
            f"Our runs, aggregated over {len(aggregate['games'])} game(s) with "
            f"{aggregate['runs_per_game']} run(s) each (human-normalised, no-op pair; 95% "
            f"stratified bootstrap confidence intervals, {aggregate['reps']:,} resamples, "
            "rliable):\n"
        )
        agg = pd.DataFrame(
            [
                {
                    "statistic": name,
                    "value": aggregate[name]["value"],
                    "95% CI low": aggregate[name]["ci95"][0],
                    "95% CI high": aggregate[name]["ci95"][1],
                }
                for name in ("median", "mean", "iqm")
            ]
        )
        md.append(_md(agg, 3))
    md.append("## Learning curves\n")
    md.append(
        "The unperturbed theta's score (`eval_return_mean`, a few episodes per generation, "
        "training episode cap) and the population's mean return, against training frames "
        "and wall-clock hours; seeds as a min-max band; the dashed line is the paper's ES FF "
        "1 hour score at 1 billion frames.\n"
    )
    for path in written:
        if path.suffix == ".png" and path.stem.startswith("grid_"):
            md.append(f"![{path.stem}](figures/{path.name})\n")
    for path in written:
        if path.suffix == ".png" and path.stem.startswith("curves_"):
            md.append(f"![{path.stem}](figures/{path.name})\n")
    compared = [p for p in curves.write_run_comparison(runs, figures) if p.suffix == ".png"]
    if compared:
        md.append(
            "Every run of a game, one line each, whatever its budget (the plots above show "
            "only the runs behind Table 2):\n"
        )
        md.extend(f"![{path.stem}](figures/{path.name})\n" for path in compared)
    md.append("## Protocol, budgets and versions\n")
    md.append(
        "Training: OpenAI-ES with antithetic sampling, centered ranks, Adam and weight "
        "decay, the A3C FF network with virtual batch norm, Mnih preprocessing (see the "
        "project README). Evaluation: `python -m es_atari.evaluate`, the protocol recorded "
        "in each run's `eval.json`.\n"
    )
    budgets = _budgets(runs)
    if len(budgets):
        md.append(_md(budgets, 3))
    versions = _versions(runs)
    if versions:
        md.append(
            "Versions (from the runs' run.json): "
            + ", ".join(f"{k} {'/'.join(v)}" for k, v in versions.items())
            + ".\n"
        )
    md.append("## Sources\n")
    md.append(
        "Table 2 of Salimans et al. 2017 (arXiv:1703.03864 v2) with signs restored from "
        "v1; Random/Human scores: dqn_zoo `atari_data.py` / Wang et al. 2016 (no-op starts) "
        "and Wang et al. 2016 Table 3 (human starts). Provenance and caveats: "
        "`analysis/reference/README.md`.\n"
    )
    md.append("## Regenerate\n")
    md.append(f"```\n{command}\nmake report   # the same for runs/ -> report/\n```\n")
    page = out / "README.md"
    page.write_text("\n".join(md))
    return page
