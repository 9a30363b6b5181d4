"""Cell formatting shared by the report's tables: numbers, frames, shares, Markdown."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

SIGN_MARK = "†"  # a sign the paper's text lost and that could not be verified
LOGGED_MARK = "*"  # a provisional score: the last logged evaluation, not a Table 2 one
CAPPED_MARK = "‡"  # a result whose evaluation episodes mostly ran to the frame cap


def fmt(x: Any, digits: int = 1) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    if isinstance(x, bool | np.bool_):
        return str(bool(x))
    if isinstance(x, int | np.integer):
        return f"{int(x)}"
    if isinstance(x, float | np.floating):
        return f"{float(x):,.{digits}f}"
    return str(x)


def frames(x: Any) -> str:
    if x is None or pd.isna(x):
        return ""
    return f"{x / 1e6:,.1f}M" if x >= 1e6 else f"{int(x):,}"


def share(x: Any) -> str:
    return "" if x is None or pd.isna(x) else f"{100 * x:,.1f}%"


def markdown(df: pd.DataFrame, digits: int = 2) -> str:
    head = list(df.columns)
    lines = ["| " + " | ".join(map(str, head)) + " |", "|" + " --- |" * len(head)]
    for _, row in df.iterrows():
        lines.append("| " + " | ".join(fmt(v, digits) for v in row) + " |")
    return "\n".join(lines) + "\n"
