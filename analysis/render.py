"""The report page's Markdown, section by section, from a computed `analysis.report.Report`.

Text only: every number and table comes computed (analysis/report.py `compute`); a section here
words them, formats them (analysis/fmt.py, analysis/table2_text.py) and links the figures.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from analysis import aggregate_figures, aggregates, tables
from analysis.fmt import CAPPED_MARK, LOGGED_MARK, SIGN_MARK
from analysis.fmt import markdown as _md
from analysis.table2_text import beside_paper, table2_markdown

if TYPE_CHECKING:
    from analysis.report import Report


def page(report: Report) -> str:
    """The whole page (README.md of the report directory)."""
    md = [
        *_head(report),
        *_runs(report),
        *_table2(report),
        *_summary(report),
        *_aggregates(report),
        *_pipeline_checks(report),
        *_learning_curves(report),
        *report.table1_md,
        *report.humanoid_md,
        *report.other_kinds_md,
        *_protocol(report),
        *_sources(report),
    ]
    return "\n".join(md)


def _image(path: Path) -> str:
    return f"![{path.stem}](figures/{path.name})\n"


def _head(r: Report) -> list[str]:
    parts = [
        "Table 2",
        *(["Table 1"] if r.table1_md else []),
        *(["Humanoid"] if r.humanoid_md else []),
        *(["other kinds"] if r.other_kinds_md else []),
    ]
    md = [f"# es-atari report: {', '.join(parts)} and learning curves\n"]
    md.append(
        f"Generated {time.strftime('%Y-%m-%d %H:%M')} by `{r.command}` from "
        f"{len(r.runs) + len(r.mujoco) + len(r.others)} run "
        "directories. Regenerate it at any time with the same command; it reads run "
        "directories only.\n"
    )
    if r.most_frames is not None:
        md.append(
            "**Read our columns for what they are**: one per budget, each from the runs listed "
            f"below, of {r.most_frames / 1e6:,.1f}M training frames at most (the `frames` "
            "columns; each game's share of the paper's frames is in the table after Table 2); "
            "the paper's ES FF column is 1 billion frames per game on 720 CPUs. Pipeline checks "
            "(smoke budget, shortened evaluation) are listed in their own section and counted "
            "nowhere.\n"
        )
    else:
        md.append("**No results yet**: no run outside the pipeline checks.\n")
    return md


def _runs(r: Report) -> list[str]:
    md = ["## Runs\n"]
    sections = (
        ("Table 1", r.table1_md),
        ("the Humanoid section", r.humanoid_md),
        ("Other kinds", r.other_kinds_md),
    )
    below = " and ".join(s for s, md in sections if md)
    none = f"No Atari runs; the other runs are in {below} below" if below else "No runs found"
    md.append(_md(r.runs_table) if len(r.runs_table) else f"{none}.\n")
    md.append(
        f"States: {', '.join(f'{k}: {v}' for k, v in r.states.items()) or 'none'}. "
        f"Counted as: {', '.join(f'{k}: {v}' for k, v in r.roles.items()) or 'none'}. "
        "A result has a Table 2 evaluation; a provisional score is the last logged evaluation "
        "of the unperturbed theta of a run without one (unfinished or failed runs: listed, "
        f"curves drawn, marked `{LOGGED_MARK}` in Table 2, counted nowhere); a pipeline check "
        "is a smoke-budget run or one evaluated under a shortened protocol.\n"
    )
    return md


def _table2(r: Report) -> list[str]:
    md = ["## Table 2, reproduced\n"]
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
    md.append(table2_markdown(r.table))
    beside = beside_paper(r.table)
    if len(beside):
        heading = "### Our scores beside random play and the paper's ES\n"
        md += _block(
            heading,
            "Share of the paper ES's gain over random: (ours - random) / (paper ES - random), "
            "with the no-op random score; it equals our human-normalised score over the paper "
            "ES's (the human score cancels), so 100% is the paper's ES at 1 billion frames and "
            "0% is random play (blank where the paper's ES is no better than random). Share of "
            f"the paper's frames: our training frames / 1e9. `{LOGGED_MARK}`, `{CAPPED_MARK}`: "
            "as in Table 2.\n",
            _md(beside, 1),
        )
    if len(r.above):
        md += _block(
            "### Above random play, and beyond the paper's ES\n",
            f"Clearly above random play: {tables.ABOVE_RANDOM_TEST}. Beating the paper's ES "
            f"outright: a mean above its score, not capped ({CAPPED_MARK}: {tables.CAPPED_TEST}). "
            "Per game: [above_random.csv](above_random.csv).\n",
            _md(r.above_summary, 0),
        )
    return md


def _block(heading: str, text: str, table: str) -> list[str]:
    """A heading, the paragraph that says how to read its table, and the table."""
    return [heading, text, table]


def _summary(r: Report) -> list[str]:
    md = ["## Summary\n"]
    md.append(
        "The paper's ES FF 1 hour column against the others, on the 50 rows (a check of "
        "this stage: the paper reports 23 better and 28 worse against A3C FF over 51 games; "
        "on these 50 rows it is 22 and 28):\n"
    )
    md.append(_md(r.paper_es, 0))
    for b, df in r.ours_vs.items():
        n = r.counted_games[b]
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
    md.append(_md(r.normalised_summary))
    return md


def _aggregate_md(budget: str, agg: dict[str, Any]) -> str:
    """One budget's aggregates, ours beside the paper's ES on the same games, as a table."""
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


def _aggregates(r: Report) -> list[str]:
    """Under Summary: per budget, the aggregates over games and their figures."""
    md = []
    for b, agg in r.aggregate.items():
        games = agg["games"]
        runs_each = ", ".join(f"{g} {n}" for g, n in agg["runs_per_game"].items())
        if agg["interval"]:
            how = (
                f"{agg['interval']} ({agg['reps']:,} resamples: the games drawn with "
                "replacement, then each drawn game's runs; rliable's metrics)"
            )
        else:
            how = (
                f"no interval: fewer than {aggregates.MIN_GAMES_FOR_INTERVAL} games, too few "
                "for a bootstrap over games to mean anything"
            )
        md.append(
            f"Aggregates, {b} budget: {len(games)} game(s), runs per game: {runs_each}; "
            "every game scored by the mean of its runs (the "
            f"Table 2 cell), human-normalised with the no-op pair; {how}:\n"
        )
        md.append(_aggregate_md(b, agg))
        md += [_image(path) for path in r.figures.aggregates.get(b, []) if path.suffix == ".png"]
        if b in r.figures.aggregates:
            md.append(
                "Figures drawn with rliable's `plot_interval_estimates` and "
                "`plot_performance_profiles` from the numbers above (SVG beside each PNG).\n"
            )
    return md


def _pipeline_checks(r: Report) -> list[str]:
    md = ["## Pipeline checks\n"]
    if len(r.checks):
        md.append(
            "Runs that show the pipeline works end to end and are no result: smoke-budget runs "
            "(a few generations of short episodes) and runs evaluated under a shortened "
            "protocol. They are not in Table 2, the counts or the aggregates.\n"
        )
        md.append(_md(r.checks))
    else:
        md.append("None among these runs.\n")
    return md


def _learning_curves(r: Report) -> list[str]:
    md = ["## Learning curves\n"]
    md.append(
        "The unperturbed theta's score (`eval_return_mean`, a few episodes per generation, "
        "training episode cap) and the population's mean return, against training frames "
        "and wall-clock hours, for each game's runs behind Table 2 (the budget with the most "
        "frames); seeds as a min-max band; the dashed line is the paper's ES FF 1 hour score "
        "at 1 billion frames.\n"
    )
    for prefix in ("grid_", "curves_"):
        md += [
            _image(path)
            for path in r.figures.curves
            if path.suffix == ".png" and path.stem.startswith(prefix)
        ]
    compared_png = [p for p in r.figures.compared if p.suffix == ".png"]
    if compared_png:
        md.append(
            "Every run of a game, one line each, whatever its budget, pipeline checks included "
            "(the plots above show only the runs behind Table 2):\n"
        )
        md += [_image(path) for path in compared_png]
    return md


def _protocol(r: Report) -> list[str]:
    md = ["## Protocol, budgets and versions\n"]
    md.append(
        "Training: OpenAI-ES with antithetic sampling, centered ranks, Adam and weight "
        "decay, the A3C FF network with virtual batch norm, Mnih preprocessing (see the "
        "project README). Evaluation: `python -m es_atari.evaluate`, the protocol recorded "
        "in each run's `eval.json`.\n"
    )
    if len(r.configs):
        md.append(
            "One row per distinct resolved config under a budget name (each run's "
            "`.hydra/config.yaml`, or its last `resumed-*.yaml`), with the runs that used it: "
            "`frames used` is what each trained (in the order of `runs`), `budget.frames` the "
            "limit it ran under, `generations` a limit where set; `evaluation` is the protocol "
            "in its `eval.json`, or the configured one where it has none.\n"
        )
        md.append(_md(r.configs))
    if r.versions:
        md.append(
            "Versions (from the runs' run.json): "
            + ", ".join(f"{k} {'/'.join(v)}" for k, v in r.versions.items())
            + ".\n"
        )
    return md


def _sources(r: Report) -> list[str]:
    return [
        "## Sources\n",
        "Table 2 of Salimans et al. 2017 (arXiv:1703.03864 v2) with signs restored from "
        "v1; Random/Human scores: dqn_zoo `atari_data.py` / Wang et al. 2016 (no-op starts) "
        "and Wang et al. 2016 Table 3 (human starts). Provenance and caveats: "
        "`analysis/reference/README.md`.\n",
        "## Regenerate\n",
        f"```\n{r.command}\n```\n",  # make report runs it for runs/results -> report
    ]
