"""Table 2 reproduced, the win/loss counts, human-normalised scores, and the cells above random
play (the aggregates over games with their intervals: analysis/aggregates.py).

Ours: one column per budget. A cell is the mean over seeds of the game's runs with a Table 2
evaluation (results); a game whose runs have none yet shows their last logged score instead,
marked provisional, and is counted nowhere. Pipeline checks (smoke budget, shortened evaluation)
never reach these tables (analysis.runs.select). Every count and aggregate uses `counted`, the
results only, so that each table draws on the same numbers.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from analysis import reference
from analysis.fmt import CAPPED_MARK
from analysis.reference import PAPER_COLUMNS
from analysis.runs import RESULT, Run, select

PAPER_ES = "es_ff_1hour"
PAPER_FRAMES = 1e9  # the paper's ES FF column: 1 billion training frames per game
# "Clearly above random play": a one-sided one-sample t-test of a cell's evaluation episodes
# (every episode of its seeds' Table 2 evaluations) against the game's no-op random score.
ABOVE_RANDOM_ALPHA = 0.05
ABOVE_RANDOM_TEST = (
    "a one-sided one-sample t-test of the cell's Table 2 evaluation episodes (10 per seed, "
    "pooled over its seeds) against the no-op random score, p < 0.05; a cell whose episodes "
    "all score the same is above random when that score is"
)


# reference/table2_paper.csv's sign_note: a note with this word flags a game whose HyperNEAT and
# A2C FF signs could not be verified; other notes (Skiing's) record a sign that was fixed.
UNVERIFIED = "unverified"
# A cell is "capped" when more than half of its evaluation episodes (pooled over its seeds) hit
# the evaluation's frame cap. One long episode is ordinary in a long game, but when most of them
# run to the cap the mean is mostly of games cut short (Tennis's -1.0: a policy that stalls the
# game), not of games played out, so it is marked and never counted as beating the paper's ES.
CAPPED_SHARE = 0.5
CAPPED_TEST = (
    "more than half of the cell's Table 2 evaluation episodes (pooled over its seeds) ran to the "
    "evaluation's frame cap (108,000 frames) instead of ending with the game"
)


def sign_unverified(note: object) -> bool:
    """Whether a sign_note flags the game's HyperNEAT and A2C FF signs as unverified."""
    return isinstance(note, str) and UNVERIFIED in note.lower()


def capped_episodes(evaluation: dict | None) -> tuple[int, int]:
    """(episodes that hit the frame cap, episodes) of an eval.json. Each episode's frames against
    the protocol's max_frames where both are recorded, else its truncated flag (the episode was
    cut, not ended by the game); (0, 0) without an evaluation."""
    if not evaluation:
        return 0, 0
    n = len(evaluation.get("scores") or [])
    frames = evaluation.get("episode_frames")
    cap = (evaluation.get("protocol") or {}).get("max_frames")
    if frames and cap is not None:
        return sum(int(f) >= int(cap) for f in frames), len(frames)
    truncated = evaluation.get("truncated")
    if truncated:
        return sum(bool(t) for t in truncated), len(truncated)
    return 0, n


def is_capped(capped: float, episodes: float) -> bool:
    return bool(episodes > 0 and capped > CAPPED_SHARE * episodes)


def ours_column(budget: str) -> str:
    return f"ours_{budget}"


def our_scores(runs: list[Run]) -> pd.DataFrame:
    """One row per selected run (analysis.runs.select: no pipeline checks, one run per game,
    budget and seed) with its score, where it came from, and whether it is a result."""
    columns = [
        "game",
        "known_game",
        "seed",
        "budget",
        "state",
        "role",
        "score",
        "source",
        "frames",
        "hours",
        "episodes",
        "capped_episodes",
        "path",
    ]
    rows = []
    for run in select(runs):
        game = reference.paper_name(run.game)
        score, source = run.score()
        capped, episodes = capped_episodes(run.evaluation if run.role == RESULT else None)
        rows.append(
            {
                "game": game or run.game,
                "known_game": game is not None,
                "seed": run.seed,
                "budget": run.budget,
                "state": run.state,
                "role": run.role,
                "score": score,
                "source": source,
                "frames": run.score_frames,  # of the evaluated theta
                "hours": run.hours,
                "episodes": episodes,
                "capped_episodes": capped,
                "path": str(run.path),
            }
        )
    return pd.DataFrame(rows, columns=columns)


def cell_scores(scores: pd.DataFrame) -> pd.DataFrame:
    """The runs behind each (game, budget) cell of Table 2: its results, or, where it has none,
    its provisional scores."""
    s = scores[scores["known_game"] & scores["score"].notna()]
    if s.empty:
        return s
    has_result = s.groupby(["game", "budget"])["role"].transform(lambda r: (r == RESULT).any())
    return s[(s["role"] == RESULT) | ~has_result.astype(bool)]


def budget_order(cells: pd.DataFrame) -> list[str]:
    """The budgets with a cell in Table 2 (cell_scores), fewest mean training frames first."""
    return list(cells.groupby("budget")["frames"].mean().sort_values(kind="stable").index)


def budgets_of(table: pd.DataFrame) -> list[str]:
    """The budgets with a column of ours in `table`, in the table's order."""
    head, tail = "ours_", "_from_eval"
    return [
        c[len(head) : -len(tail)] for c in table.columns if c.startswith(head) and c.endswith(tail)
    ]


def table2(runs: list[Run]) -> pd.DataFrame:
    """The paper's 50 rows and five signed columns, the no-op random score, and per budget
    (fewest mean training frames first) ours: mean, spread and count over seeds, the frames
    behind it, the share of the paper's ES it reaches, and its episodes at the frame cap (capped:
    CAPPED_TEST); and whether each game's HyperNEAT and A2C FF signs are unverified."""
    table = reference.table2().copy()
    table["sign_unverified"] = table["sign_note"].map(sign_unverified)
    table["random_noop"] = table["game"].map(reference.random_human("noop")["random"])
    used = cell_scores(our_scores(runs))
    for budget in budget_order(used):
        c = ours_column(budget)
        grouped = used[used["budget"] == budget].groupby("game")
        block = pd.DataFrame(
            {
                c: grouped["score"].mean(),
                f"{c}_std": grouped["score"].std(ddof=1),
                f"{c}_min": grouped["score"].min(),
                f"{c}_max": grouped["score"].max(),
                f"{c}_seeds": grouped["score"].count(),
                f"{c}_frames": grouped["frames"].mean(),
                f"{c}_from_eval": grouped["role"].agg(lambda r: bool((r == RESULT).all())),
                f"{c}_episodes": grouped["episodes"].sum(),
                f"{c}_capped_episodes": grouped["capped_episodes"].sum(),
            }
        )
        block[f"{c}_capped"] = [
            is_capped(k, n)
            for k, n in zip(block[f"{c}_capped_episodes"], block[f"{c}_episodes"], strict=True)
        ]
        table = table.merge(block, how="left", left_on="game", right_index=True)
        table[f"{c}_share_of_paper_es"] = share_of_paper_es(table, table[c])
        table[f"{c}_share_of_paper_frames"] = table[f"{c}_frames"] / PAPER_FRAMES
    columns = list(PAPER_COLUMNS)
    table["best_paper"] = table[columns].idxmax(axis=1, skipna=True)  # from the signed values
    return table


def share_of_paper_es(table: pd.DataFrame, ours: pd.Series) -> pd.Series:
    """(ours - random) / (paper ES - random), no-op random: the share of the paper's ES gain over
    random play that ours reaches; equal to our human-normalised score over the paper ES's.
    Undefined (blank) where the paper's ES scores no better than random."""
    gain = table[PAPER_ES] - table["random_noop"]
    return ((ours - table["random_noop"]) / gain).where(gain > 0)


def counted(table: pd.DataFrame, budget: str) -> pd.Series:
    """A budget's column of ours with the provisional cells blanked: what every count uses."""
    c = ours_column(budget)
    return table[c].where(table[f"{c}_from_eval"].eq(True))


def above_random(runs: list[Run], table: pd.DataFrame) -> pd.DataFrame:
    """Per budget and counted game (results only): the evaluation episodes behind the cell, the
    ABOVE_RANDOM_TEST's p-value, whether it is clearly above random play, whether it is capped
    (CAPPED_TEST), and whether its mean beats the paper's ES at 1 billion frames outright (never
    a capped cell's)."""
    by_game = table.set_index("game")
    cells = cell_scores(our_scores(runs))
    results = cells[cells["role"] == RESULT]
    runs_by_path = {str(run.path): run for run in runs}
    rows = []
    for (budget, game), group in results.groupby(["budget", "game"], sort=False):
        episodes = np.concatenate(
            [np.asarray(runs_by_path[p].evaluation["scores"], float) for p in group["path"]]
        )
        capped = int(group["capped_episodes"].sum())
        is_cut = is_capped(capped, int(group["episodes"].sum()))
        random, paper = by_game.loc[game, "random_noop"], by_game.loc[game, PAPER_ES]
        if np.ptp(episodes) == 0 or len(episodes) < 2:  # no spread: the score decides
            p_value = 0.0 if episodes.mean() > random else 1.0
        else:
            p_value = float(stats.ttest_1samp(episodes, random, alternative="greater").pvalue)
        rows.append(
            {
                "budget": budget,
                "game": game,
                "episodes": len(episodes),
                "mean": float(episodes.mean()),
                "random_noop": random,
                "p_value": p_value,
                "above_random": p_value < ABOVE_RANDOM_ALPHA,
                "capped_episodes": capped,
                "capped": is_cut,
                "paper_es": paper,
                "beats_paper_es": bool(episodes.mean() > paper) and not is_cut,
            }
        )
    columns = ["budget", "game", "episodes", "mean", "random_noop", "p_value", "above_random"]
    columns += ["capped_episodes", "capped"]
    return pd.DataFrame(rows, columns=[*columns, "paper_es", "beats_paper_es"])


def above_random_summary(above: pd.DataFrame) -> pd.DataFrame:
    """Per budget, from above_random: how many counted games are clearly above random play,
    which games' means beat the paper's ES at 1 billion frames outright, and which are capped
    (never counted as beating it)."""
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


def ours_win_loss(table: pd.DataFrame, budget: str) -> pd.DataFrame:
    """win_loss of a budget's results (provisional cells left out)."""
    c = ours_column(budget)
    return win_loss(table.assign(**{c: counted(table, budget)}), c)


def normalised_columns(table: pd.DataFrame) -> pd.DataFrame:
    """Human-normalised score of every column, each with its own protocol's Random/Human pair;
    ours (results only, per budget) with the no-op pair, as our evaluation uses no-op starts."""
    out = pd.DataFrame({"game": table["game"]})
    values = {column: (table[column], protocol) for column, (_, protocol) in PAPER_COLUMNS.items()}
    for budget in budgets_of(table):
        values[ours_column(budget)] = (counted(table, budget), "noop")
    for column, (scores, protocol) in values.items():
        out[column] = [
            reference.normalise(s, g, protocol) if pd.notna(s) else np.nan
            for g, s in zip(table["game"], scores, strict=True)
        ]
    return out


def normalised_summary(normalised: pd.DataFrame, budgets: list[str]) -> pd.DataFrame:
    """Median and mean of each column's normalised scores on the games it has; per budget ours,
    and the paper's ES on the same games (the fair comparison)."""
    rows = []

    def row(label: str, protocol: str, values: pd.Series) -> None:
        values = values.dropna()
        rows.append(
            {
                "column": label,
                "protocol": protocol,
                "games": len(values),
                "median": float(values.median()) if len(values) else np.nan,
                "mean": float(values.mean()) if len(values) else np.nan,
            }
        )

    for column, (label, protocol) in PAPER_COLUMNS.items():
        row(label, protocol, normalised[column])
    for budget in budgets:
        ours = normalised[ours_column(budget)]
        row(f"ES (ours, {budget})", "noop", ours)
        label = f"{PAPER_COLUMNS[PAPER_ES][0]} (paper), same games"
        row(label, PAPER_COLUMNS[PAPER_ES][1], normalised[PAPER_ES].where(ours.notna()))
    return pd.DataFrame(rows)
