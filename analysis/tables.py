"""Table 2 reproduced, the win/loss counts, and human-normalised scores."""

from __future__ import annotations

import numpy as np
import pandas as pd

from analysis import reference
from analysis.reference import OURS, PAPER_COLUMNS
from analysis.runs import Run, select


def our_scores(runs: list[Run]) -> pd.DataFrame:
    """One row per selected run (analysis.runs.select: a game's largest budget, one run per
    seed) with its Table 2 score and where it came from."""
    rows = []
    for run in select(runs):
        game = reference.paper_name(run.game)
        score, source = run.score()
        rows.append(
            {
                "game": game or run.game,
                "known_game": game is not None,
                "seed": run.seed,
                "budget": run.budget,
                "state": run.state,
                "score": score,
                "source": source,
                "frames": run.frames,
                "hours": run.hours,
                "path": str(run.path),
            }
        )
    columns = [
        "game",
        "known_game",
        "seed",
        "budget",
        "state",
        "score",
        "source",
        "frames",
        "hours",
        "path",
    ]
    return pd.DataFrame(rows, columns=columns)


def table2(runs: list[Run]) -> pd.DataFrame:
    """The paper's 50 rows, its five signed columns, and ours: mean and spread over seeds."""
    paper = reference.table2().copy()
    scores = our_scores(runs)
    scored = scores[scores["known_game"] & scores["score"].notna()]
    grouped = scored.groupby("game")
    ours = pd.DataFrame(
        {
            OURS: grouped["score"].mean(),
            "ours_std": grouped["score"].std(ddof=1),
            "ours_min": grouped["score"].min(),
            "ours_max": grouped["score"].max(),
            "ours_seeds": grouped["score"].count(),
            "ours_frames": grouped["frames"].mean(),
            "ours_from_eval": grouped["source"].agg(lambda s: bool((s == "eval.json").all())),
            "ours_budget": grouped["budget"].first(),
        }
    )
    table = paper.merge(ours, how="left", left_on="game", right_index=True)
    columns = list(PAPER_COLUMNS)
    table["best_paper"] = table[columns].idxmax(axis=1, skipna=True)  # from the signed values
    table["ours_beats_best"] = table[OURS] > table[columns].max(axis=1)
    return table


def win_loss(table: pd.DataFrame, column: str) -> pd.DataFrame:
    """For each paper column: on how many games `column` scores higher, lower, or ties."""
    rows = []
    for other, (label, _) in PAPER_COLUMNS.items():
        if other == column:
            continue
        both = table[[column, other]].dropna()
        rows.append(
            {
                "versus": label,
                "games": len(both),
                "better": int((both[column] > both[other]).sum()),
                "worse": int((both[column] < both[other]).sum()),
                "tied": int((both[column] == both[other]).sum()),
            }
        )
    return pd.DataFrame(rows)


def normalised_columns(table: pd.DataFrame) -> pd.DataFrame:
    """Human-normalised score of every column, each with its own protocol's Random/Human pair
    (ours: no-op starts, as our evaluation)."""
    out = pd.DataFrame({"game": table["game"]})
    for column, (_, protocol) in [*PAPER_COLUMNS.items(), (OURS, ("ours", "noop"))]:
        protocol = protocol[1] if isinstance(protocol, tuple) else protocol
        out[column] = [
            reference.normalise(s, g, protocol) if pd.notna(s) else np.nan
            for g, s in zip(table["game"], table[column], strict=True)
        ]
    return out


def normalised_summary(normalised: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for column, (label, protocol) in [*PAPER_COLUMNS.items(), (OURS, ("ES (ours)", "noop"))]:
        values = normalised[column].dropna()
        rows.append(
            {
                "column": label,
                "protocol": protocol,
                "games": len(values),
                "median": float(values.median()) if len(values) else np.nan,
                "mean": float(values.mean()) if len(values) else np.nan,
            }
        )
    return pd.DataFrame(rows)


def aggregate_with_ci(runs: list[Run], reps: int = 2000, seed: int = 0) -> dict | None:
    """Median, mean and interquartile mean of our human-normalised scores, with 95% stratified
    bootstrap confidence intervals (rliable; Agarwal et al. 2021). rliable needs the same number
    of runs on every game: the first k seeds of each game are used, k the smallest count."""
    scores = our_scores(runs)
    scores = scores[scores["known_game"] & scores["score"].notna()]
    if scores.empty:
        return None
    per_game = {g: df.sort_values("seed") for g, df in scores.groupby("game")}
    k = min(len(df) for df in per_game.values())
    names = sorted(per_game)
    matrix = np.array(
        [[reference.normalise(s, g, "noop") for s in per_game[g]["score"].iloc[:k]] for g in names]
    ).T  # (runs, games)

    from rliable import library as rly
    from rliable import metrics

    def aggregates(x):
        return np.array(
            [metrics.aggregate_median(x), metrics.aggregate_mean(x), metrics.aggregate_iqm(x)]
        )

    np.random.seed(seed)  # noqa: NPY002  (rliable draws from numpy's global generator)
    point, interval = rly.get_interval_estimates({"ours": matrix}, aggregates, reps=reps)
    labels = ("median", "mean", "iqm")
    return {
        "games": names,
        "runs_per_game": k,
        "reps": reps,
        **{
            name: {
                "value": float(point["ours"][i]),
                "ci95": [float(interval["ours"][0][i]), float(interval["ours"][1][i])],
            }
            for i, name in enumerate(labels)
        },
    }
