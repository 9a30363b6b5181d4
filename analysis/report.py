"""The report: one Markdown page with the tables, figures, protocol, budgets and versions."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pandas as pd

from analysis import aggregate_figures, curves, table1_report, tables
from analysis.fmt import CAPPED_MARK, LOGGED_MARK, SIGN_MARK
from analysis.fmt import fmt as _fmt
from analysis.fmt import frames as _frames
from analysis.fmt import markdown as _md
from analysis.fmt import share as _share
from analysis.reference import PAPER_COLUMNS
from analysis.run_tables import configs as _configs
from analysis.run_tables import pipeline_table as _pipeline_table
from analysis.run_tables import runs_table as _runs_table
from analysis.run_tables import versions as _versions
from analysis.runs import Run, pipeline_checks, select

# Figures this module writes; older ones of these kinds that a new report does not rewrite are
# stale (a game or budget gone from the runs) and are removed so the page never links them.
FIGURE_PREFIXES = ("curves_", "grid_", "runs_", "aggregates_", "profile_", "table1_")


def _from_eval(row: pd.Series, budget: str) -> bool:
    """Whether a cell of ours is a result (not provisional); NaN (no cell) is not."""
    value = row[f"{tables.ours_column(budget)}_from_eval"]
    return bool(value) if pd.notna(value) else False


def _capped(row: pd.Series, budget: str) -> bool:
    """Whether a cell of ours is capped (tables.CAPPED_TEST); NaN (no cell) is not."""
    value = row[f"{tables.ours_column(budget)}_capped"]
    return bool(value) if pd.notna(value) else False


def _game_cell(row: pd.Series) -> str:
    return row["game"] + (f" {SIGN_MARK}" if row["sign_unverified"] else "")


def _ours_cell(row: pd.Series, budget: str) -> str:
    c = tables.ours_column(budget)
    if pd.isna(row[c]):
        return ""
    cell = _fmt(row[c])
    if row[f"{c}_seeds"] > 1:
        cell += f" ± {_fmt(row[f'{c}_std'])}"
    if not _from_eval(row, budget):
        cell += LOGGED_MARK
    if _capped(row, budget):
        cell += CAPPED_MARK
    return cell


def _seeds(row: pd.Series, budget: str) -> str:
    n = row[f"{tables.ours_column(budget)}_seeds"]
    return "" if pd.isna(n) else str(int(n))


def table2_markdown(table: pd.DataFrame) -> str:
    budgets = tables.budgets_of(table)
    head = ["game", *(label for label, _ in PAPER_COLUMNS.values())]
    for b in budgets:
        head += [f"ES (ours, {b})", f"seeds ({b})", f"frames ({b})"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for _, row in table.iterrows():
        cells = [_game_cell(row)]
        for column in PAPER_COLUMNS:
            value = _fmt(row[column])
            cells.append(f"**{value}**" if value and row["best_paper"] == column else value)
        for b in budgets:
            frames = row[f"{tables.ours_column(b)}_frames"]
            cells += [_ours_cell(row, b), _seeds(row, b), _frames(frames)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table2_latex(table: pd.DataFrame) -> str:
    budgets = tables.budgets_of(table)
    labels = [label for label, _ in PAPER_COLUMNS.values()]
    ours = [f"ES (ours, {b}) & seeds & frames" for b in budgets]
    lines = [
        "\\begin{tabular}{l" + "r" * (len(labels) + 3 * len(budgets)) + "}",
        "\\toprule",
        " & ".join(["Game", *labels, *ours]) + " \\\\",
        "\\midrule",
    ]
    for _, row in table.iterrows():
        cells = [
            row["game"].replace("&", "\\&") + ("$^\\dagger$" if row["sign_unverified"] else "")
        ]
        for column in PAPER_COLUMNS:
            value = _fmt(row[column])
            cells.append(f"\\textbf{{{value}}}" if value and row["best_paper"] == column else value)
        for b in budgets:
            cell = _ours_cell(row, b).replace("±", "$\\pm$").replace(LOGGED_MARK, "$^*$")
            cell = cell.replace(CAPPED_MARK, "$^\\ddagger$")
            cells += [cell, _seeds(row, b), _frames(row[f"{tables.ours_column(b)}_frames"])]
        lines.append(" & ".join(cells) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"


def beside_paper(table: pd.DataFrame) -> pd.DataFrame:
    """Each of our scores beside random play and the paper's ES at 1 billion frames: the share
    of the paper's gain over random that ours reaches, and our share of its frames."""
    rows = []
    for b in tables.budgets_of(table):
        c = tables.ours_column(b)
        for _, row in table[table[c].notna()].iterrows():
            rows.append(
                {
                    "budget": b,
                    "game": row["game"],
                    "ES (ours)": _ours_cell(row, b),
                    "seeds": _seeds(row, b),
                    "random (no-op)": row["random_noop"],
                    "ES FF, 1 hour (paper)": row[tables.PAPER_ES],
                    "share of paper ES's gain over random": _share(row[f"{c}_share_of_paper_es"])
                    + ("" if _from_eval(row, b) else LOGGED_MARK),
                    "our frames": _frames(row[f"{c}_frames"]),
                    "share of paper's 1e9 frames": _share(row[f"{c}_share_of_paper_frames"]),
                }
            )
    return pd.DataFrame(rows)


def _above_summary(above: pd.DataFrame) -> pd.DataFrame:
    """Per budget: how many counted games are clearly above random play, which games' means
    beat the paper's ES at 1 billion frames outright, and which are capped (never counted as
    beating it)."""
    rows = []
    for budget, group in above.groupby("budget", sort=False):
        beats = group[group["beats_paper_es"]]["game"]
        rows.append(
            {
                "budget": budget,
                "games": len(group),
                "clearly above random": int(group["above_random"].sum()),
                "not": ", ".join(group[~group["above_random"]]["game"]) or "none",
                "beat the paper's ES (1e9 frames) outright": ", ".join(beats) or "none",
                f"capped ({CAPPED_MARK}), not counted as beating it": ", ".join(
                    group[group["capped"]]["game"]
                )
                or "none",
            }
        )
    return pd.DataFrame(rows)


def _aggregate_md(budget: str, agg: dict[str, Any]) -> str:
    ours, paper = aggregate_figures.labels(budget)
    rows = []
    for name in aggregate_figures.METRIC_LABELS:
        for label, est in ((ours, agg), (paper, agg["paper_es_same_games"])):
            ci = est[name]["ci95"]
            rows.append(
                {
                    "statistic": aggregate_figures.METRIC_LABELS[name],
                    "column": label,
                    "value": est[name]["value"],
                    "95% CI low": ci[0] if ci else None,
                    "95% CI high": ci[1] if ci else None,
                }
            )
    return _md(pd.DataFrame(rows), 3)


def _remove_stale_figures(figures: Path, written: set[Path]) -> None:
    for path in figures.glob("*"):
        stale = path.suffix in {".png", ".svg"} and path.name.startswith(FIGURE_PREFIXES)
        if stale and path not in written:
            path.unlink()


def write_report(runs: list[Run], out: Path, command: str, reps: int = 2000) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    figures = out / "figures"
    mujoco = table1_report.mujoco_runs(runs)  # Table 1, in its own section; the rest: Table 2
    runs = [run for run in runs if run not in mujoco]
    table1_md, table1_figures, table1_numbers = (
        table1_report.write_section(mujoco, out) if mujoco else ([], [], {})
    )
    table = tables.table2(runs)
    budgets = tables.budgets_of(table)
    table.to_csv(out / "table2.csv", index=False)
    (out / "table2.md").write_text(table2_markdown(table))
    (out / "table2.tex").write_text(table2_latex(table))
    runs_df = _runs_table(runs, out)
    runs_df.to_csv(out / "runs.csv", index=False)
    paper_es = tables.win_loss(table, tables.PAPER_ES)
    ours_vs = {b: tables.ours_win_loss(table, b) for b in budgets}
    normalised = tables.normalised_columns(table)
    normalised.to_csv(out / "human_normalised.csv", index=False)
    norm_summary = tables.normalised_summary(normalised, budgets)
    above = tables.above_random(runs, table)
    above.to_csv(out / "above_random.csv", index=False)
    aggregate = tables.aggregate_with_ci(runs, reps=reps)
    checks = pipeline_checks(runs)
    written = curves.write_figures(runs, figures)
    compared = curves.write_run_comparison(runs, figures)
    agg_figures = aggregate_figures.write_aggregate_figures(runs, aggregate, figures, reps)
    _remove_stale_figures(
        figures,
        {*written, *compared, *table1_figures, *(p for ps in agg_figures.values() for p in ps)},
    )
    summary = {
        "paper_es_vs": paper_es.to_dict("records"),
        "budgets": budgets,
        "ours_vs": {b: df.to_dict("records") for b, df in ours_vs.items()},
        "human_normalised": norm_summary.to_dict("records"),
        "above_random": _above_summary(above).to_dict("records"),
        "ours_aggregate": aggregate,
        "pipeline_checks": _pipeline_table(checks, out).to_dict("records"),
        "runs": len(runs) + len(mujoco),
        **({"table1": table1_report.summary_records(table1_numbers)} if mujoco else {}),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")

    md: list[str] = []
    md.append(f"# es-atari report: Table 2{', Table 1' if mujoco else ''} and learning curves\n")
    md.append(
        f"Generated {time.strftime('%Y-%m-%d %H:%M')} by `{command}` from "
        f"{len(runs) + len(mujoco)} run "
        "directories. Regenerate it at any time with the same command; it reads run "
        "directories only.\n"
    )
    behind = select(runs)
    if behind:
        most = max(run.score_frames for run in behind)
        md.append(
            "**Read our columns for what they are**: one per budget, each from the runs listed "
            f"below, of {most / 1e6:,.1f}M training frames at most (the `frames` columns; each "
            "game's share of the paper's frames is in the table after Table 2); the paper's "
            "ES FF column is 1 billion frames per game on 720 CPUs. Pipeline checks (smoke "
            "budget, shortened evaluation) are listed in their own section and counted nowhere.\n"
        )
    else:
        md.append("**No results yet**: no run outside the pipeline checks.\n")
    md.append("## Runs\n")
    none = "No Atari runs; the MuJoCo runs are in Table 1 below" if mujoco else "No runs found"
    md.append(_md(runs_df) if len(runs_df) else f"{none}.\n")
    states = runs_df["state"].value_counts().to_dict() if len(runs_df) else {}
    roles = runs_df["counted as"].value_counts().to_dict() if len(runs_df) else {}
    md.append(
        f"States: {', '.join(f'{k}: {v}' for k, v in states.items()) or 'none'}. "
        f"Counted as: {', '.join(f'{k}: {v}' for k, v in roles.items()) or 'none'}. "
        "A result has a Table 2 evaluation; a provisional score is the last logged evaluation "
        "of the unperturbed theta of a run without one (unfinished or failed runs: listed, "
        f"curves drawn, marked `{LOGGED_MARK}` in Table 2, counted nowhere); a pipeline check "
        "is a smoke-budget run or one evaluated under a shortened protocol.\n"
    )
    md.append("## Table 2, reproduced\n")
    md.append(
        "The paper's five columns (signed; see the caveats below) and ours, one column per "
        "budget with the seeds and the training frames behind each cell (the mean over seeds; "
        "a budget's games can differ in frames and config: see Protocol, budgets and "
        "versions). Ours: the mean of the Table 2 evaluation (`eval.json`: 10 episodes, up to "
        "30 no-ops, 108,000-frame cap, final theta) over seeds, ± the standard deviation across "
        f"seeds; `{LOGGED_MARK}` marks a provisional score (the last logged evaluation, under "
        "the training episode cap) where no run of that game and budget has a Table 2 "
        "evaluation yet; it is not counted below. Bold: the best of the paper's five columns, "
        f"recomputed from the signed values. `{SIGN_MARK}`: the HyperNEAT and A2C FF signs of "
        "this game could not be verified (reference/README.md). "
        f"`{CAPPED_MARK}`: capped, {tables.CAPPED_TEST}: the score is mostly of games cut "
        "short (a policy can stall a game, as in Tennis), not of games played out; it stands "
        "as the protocol's score in the counts below but never as beating the paper's ES. "
        "Games we have not run are blank. Also as [CSV](table2.csv) and [LaTeX](table2.tex).\n"
    )
    md.append(table2_markdown(table))
    beside = beside_paper(table)
    if len(beside):
        md.append("### Our scores beside random play and the paper's ES\n")
        md.append(
            "Share of the paper ES's gain over random: (ours - random) / (paper ES - random), "
            "with the no-op random score; it equals our human-normalised score over the paper "
            "ES's (the human score cancels), so 100% is the paper's ES at 1 billion frames and "
            "0% is random play (blank where the paper's ES is no better than random). Share of "
            f"the paper's frames: our training frames / 1e9. `{LOGGED_MARK}`, `{CAPPED_MARK}`: "
            "as in Table 2.\n"
        )
        md.append(_md(beside, 1))
    if len(above):
        md.append("### Above random play, and beyond the paper's ES\n")
        md.append(
            f"Clearly above random play: {tables.ABOVE_RANDOM_TEST}. Beating the paper's ES "
            f"outright: a mean above its score, not capped ({CAPPED_MARK}: {tables.CAPPED_TEST}). "
            "Per game: [above_random.csv](above_random.csv).\n"
        )
        md.append(_md(_above_summary(above), 0))
    md.append("## Summary\n")
    md.append(
        "The paper's ES FF 1 hour column against the others, on the 50 rows (a check of "
        "this stage: the paper reports 23 better and 28 worse against A3C FF over 51 games; "
        "on these 50 rows it is 22 and 28):\n"
    )
    md.append(_md(paper_es, 0))
    for b, df in ours_vs.items():
        n = int(tables.counted(table, b).notna().sum())
        md.append(f"Our ES ({b} budget) against each paper column, on its {n} counted game(s):\n")
        md.append(_md(df, 0))
    md.append(
        "Human-normalised scores, (score - random) / (human - random), each column with "
        "its own protocol's Random/Human pair (DQN and A3C FF: human starts; ES FF, A2C FF "
        "and ours: no-op starts; HyperNEAT's protocol is neither and uses the no-op pair); "
        "ours per budget on its counted games, beside the paper's ES on the same games. "
        "Video Pinball's no-op random score is 16,256.9 (dqn_zoo); its human-random span is "
        "small, so its normalised scores are extreme. Per game: "
        "[human_normalised.csv](human_normalised.csv).\n"
    )
    md.append(_md(norm_summary))
    for b, agg in aggregate.items():
        games = agg["games"]
        runs_each = ", ".join(f"{g} {n}" for g, n in agg["runs_per_game"].items())
        if agg["interval"]:
            how = (
                f"{agg['interval']} ({agg['reps']:,} resamples: the games drawn with "
                "replacement, then each drawn game's runs; rliable's metrics)"
            )
        else:
            how = (
                f"no interval: fewer than {tables.MIN_GAMES_FOR_INTERVAL} games, too few for a "
                "bootstrap over games to mean anything"
            )
        md.append(
            f"Aggregates, {b} budget: {len(games)} game(s), runs per game: {runs_each}; "
            "every game scored by the mean of its runs (the "
            f"Table 2 cell), human-normalised with the no-op pair; {how}:\n"
        )
        md.append(_aggregate_md(b, agg))
        for path in agg_figures.get(b, []):
            if path.suffix == ".png":
                md.append(f"![{path.stem}](figures/{path.name})\n")
        if b in agg_figures:
            md.append(
                "Figures drawn with rliable's `plot_interval_estimates` and "
                "`plot_performance_profiles` from the numbers above (SVG beside each PNG).\n"
            )
    md.append("## Pipeline checks\n")
    if checks:
        md.append(
            "Runs that show the pipeline works end to end and are no result: smoke-budget runs "
            "(a few generations of short episodes) and runs evaluated under a shortened "
            "protocol. They are not in Table 2, the counts or the aggregates.\n"
        )
        md.append(_md(_pipeline_table(checks, out)))
    else:
        md.append("None among these runs.\n")
    md.append("## Learning curves\n")
    md.append(
        "The unperturbed theta's score (`eval_return_mean`, a few episodes per generation, "
        "training episode cap) and the population's mean return, against training frames "
        "and wall-clock hours, for each game's runs behind Table 2 (the budget with the most "
        "frames); seeds as a min-max band; the dashed line is the paper's ES FF 1 hour score "
        "at 1 billion frames.\n"
    )
    for path in written:
        if path.suffix == ".png" and path.stem.startswith("grid_"):
            md.append(f"![{path.stem}](figures/{path.name})\n")
    for path in written:
        if path.suffix == ".png" and path.stem.startswith("curves_"):
            md.append(f"![{path.stem}](figures/{path.name})\n")
    compared_png = [p for p in compared if p.suffix == ".png"]
    if compared_png:
        md.append(
            "Every run of a game, one line each, whatever its budget, pipeline checks included "
            "(the plots above show only the runs behind Table 2):\n"
        )
        md.extend(f"![{path.stem}](figures/{path.name})\n" for path in compared_png)
    md += table1_md
    md.append("## Protocol, budgets and versions\n")
    md.append(
        "Training: OpenAI-ES with antithetic sampling, centered ranks, Adam and weight "
        "decay, the A3C FF network with virtual batch norm, Mnih preprocessing (see the "
        "project README). Evaluation: `python -m es_atari.evaluate`, the protocol recorded "
        "in each run's `eval.json`.\n"
    )
    configs = _configs(runs)
    if len(configs):
        md.append(
            "One row per distinct resolved config under a budget name (each run's "
            "`.hydra/config.yaml`, or its last `resumed-*.yaml`), with the runs that used it: "
            "`frames used` is what each trained (in the order of `runs`), `budget.frames` the "
            "limit it ran under, `generations` a limit where set; `evaluation` is the protocol "
            "in its `eval.json`, or the configured one where it has none.\n"
        )
        md.append(_md(configs))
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
    md.append(f"```\n{command}\n```\n")  # make report runs it for runs/results -> report
    page = out / "README.md"
    page.write_text("\n".join(md))
    return page
