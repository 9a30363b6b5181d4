"""Table 2 as text: its cells of ours (mean ± spread, the provisional and capped marks), the
table in Markdown and in LaTeX, and our scores beside random play and the paper's ES."""

from __future__ import annotations

import pandas as pd

from analysis import tables
from analysis.fmt import CAPPED_MARK, LOGGED_MARK, SIGN_MARK
from analysis.fmt import fmt as _fmt
from analysis.fmt import frames as _frames
from analysis.fmt import share as _share
from analysis.reference import PAPER_COLUMNS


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
