"""The aggregates of our human-normalised results over games (rliable's median, IQM, mean and
optimality gap), with intervals from a bootstrap over games and runs, and the performance profile.

They draw on the same numbers as Table 2's counted cells (analysis.tables `cell_scores`, results
only), each game the mean of its runs, beside the paper's ES on the same games.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd

from analysis import reference
from analysis.runs import RESULT, Run
from analysis.tables import PAPER_ES, budget_order, cell_scores, our_scores

# Below this many games a bootstrap over games says next to nothing (with 2 games its interval
# is the two values): no interval is given.
MIN_GAMES_FOR_INTERVAL = 3
INTERVAL_METHOD = "95% CI, percentile bootstrap over games and runs"


def metrics() -> dict[str, Callable[[np.ndarray], float]]:
    """rliable's aggregate metrics, in the order of its figures; each takes (runs, games)."""
    from rliable import metrics as m  # here, not at the top: rliable is slow to import

    return {
        "median": m.aggregate_median,
        "iqm": m.aggregate_iqm,
        "mean": m.aggregate_mean,
        "optimality_gap": m.aggregate_optimality_gap,
    }


def bootstrap_games_and_runs(
    per_game: list[np.ndarray], reps: int, rng: np.random.Generator
) -> np.ndarray:
    """(reps, games) resampled game scores: each row draws the games with replacement, then each
    drawn game's runs with replacement, and holds the mean of each drawn game's runs. rliable's
    stratified bootstrap resamples runs within games only, so with one run per game its interval
    has zero width; drawing the games too gives the spread a new set of games would show."""
    n = len(per_game)
    drawn = rng.integers(n, size=(reps, n))
    out = np.empty((reps, n))
    for i, runs in enumerate(per_game):
        where = drawn == i
        k = len(runs)
        out[where] = runs[rng.integers(k, size=(int(where.sum()), k))].mean(axis=1)
    return out


def _estimates(per_game: list[np.ndarray], reps: int, rng: np.random.Generator) -> dict:
    """Point estimates on the per-game means (the Table 2 cells) and, from enough games,
    bootstrap intervals of the same statistics."""
    point = np.array([runs.mean() for runs in per_game])[None, :]  # (1, games)
    boot = (
        bootstrap_games_and_runs(per_game, reps, rng)
        if len(per_game) >= MIN_GAMES_FOR_INTERVAL
        else None
    )
    out = {}
    for name, fn in metrics().items():
        ci = None
        if boot is not None:
            values = np.array([fn(row[None, :]) for row in boot])
            ci = [float(v) for v in np.percentile(values, [2.5, 97.5])]
        out[name] = {"value": float(fn(point)), "ci95": ci}
    return out


def normalised_results(runs: list[Run]) -> dict[str, dict[str, np.ndarray]]:
    """Per budget (Table 2's order), per game: the human-normalised scores (no-op pair) of its
    result runs, the numbers behind Table 2's counted cells."""
    cells = cell_scores(our_scores(runs))
    used = cells[cells["role"] == RESULT]
    out: dict[str, dict[str, np.ndarray]] = {}
    for budget in budget_order(cells):
        if not (used["budget"] == budget).any():
            continue  # provisional scores only: nothing to count
        games = used[used["budget"] == budget].groupby("game")
        out[budget] = {
            g: np.array([reference.normalise(s, g, "noop") for s in games.get_group(g)["score"]])
            for g in sorted(games.groups)
        }
    return out


def paper_es_normalised(games: list[str]) -> dict[str, np.ndarray]:
    """The paper's ES FF scores, normalised with the no-op pair, as one run per game."""
    paper = reference.table2().set_index("game")[PAPER_ES]
    return {
        g: np.array([reference.normalise(paper[g], g, "noop")])
        for g in games
        if pd.notna(paper.get(g))
    }


def aggregate_with_ci(runs: list[Run], reps: int = 2000, seed: int = 0) -> dict[str, dict]:
    """Per budget: median, IQM, mean and optimality gap of our human-normalised results (no-op
    pair) over games, each game the mean of its runs (so the same numbers as Table 2 and the
    normalised summary), with 95% percentile intervals from a bootstrap over games and runs
    (none below MIN_GAMES_FOR_INTERVAL games); and the same for the paper's ES on those games
    (one published score per game: a bootstrap over games)."""
    out: dict[str, dict] = {}
    for budget, results in normalised_results(runs).items():
        rng = np.random.default_rng(seed)
        names = list(results)
        per_game = list(results.values())
        paper = paper_es_normalised(names)
        out[budget] = {
            "games": names,
            "runs_per_game": {g: len(v) for g, v in zip(names, per_game, strict=True)},
            "reps": reps,
            "interval": INTERVAL_METHOD if len(names) >= MIN_GAMES_FOR_INTERVAL else None,
            **_estimates(per_game, reps, rng),
            "paper_es_same_games": {
                "games": list(paper),
                **_estimates(list(paper.values()), reps, rng),
            },
        }
    return out


def performance_profile(
    per_game: list[np.ndarray], taus: np.ndarray, reps: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray | None]:
    """Fraction of games whose mean normalised score exceeds each tau, with a 95% interval from
    the same bootstrap over games and runs (None below MIN_GAMES_FOR_INTERVAL games)."""
    point = np.array([runs.mean() for runs in per_game])
    profile = (point[:, None] > taus[None, :]).mean(axis=0)
    if len(per_game) < MIN_GAMES_FOR_INTERVAL:
        return profile, None
    boot = bootstrap_games_and_runs(per_game, reps, rng)
    fractions = (boot[:, :, None] > taus[None, None, :]).mean(axis=1)  # (reps, taus)
    return profile, np.percentile(fractions, [2.5, 97.5], axis=0)
