"""Numbers and tables for the comparisons and findings.md texts of the paper's studies."""

from __future__ import annotations

import math

import pandas as pd


def fmt_value(x, f: str = ".3g") -> str:
    """``format(x, f)``; '' for None or NaN, ``str(x)`` for what ``f`` cannot format."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    try:
        return format(x, f)
    except (TypeError, ValueError):
        return str(x)


def value_range(x, f: str = ".2f") -> str:
    """'a to b' of a series (or 'a' when both ends format alike), NaN-safe; 'n/a' if empty."""
    x = pd.Series(x).dropna()
    if x.empty:
        return "n/a"
    lo, hi = fmt_value(float(x.min()), f), fmt_value(float(x.max()), f)
    return lo if lo == hi else f"{lo} to {hi}"


def md_cell(x) -> str:
    """A Markdown table cell: a ``|`` inside the text (``max|tau_11|``) escaped, so that
    it does not split the cell."""
    return str(x).replace("|", "\\|")


def md_table(df: pd.DataFrame, fmt: dict[str, str] | None = None) -> str:
    """A Markdown table of ``df``; float columns formatted by ``fmt[column]`` (default .3g)."""
    fmt = fmt or {}
    cols = list(df.columns)
    lines = ["| " + " | ".join(md_cell(c) for c in cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in df.itertuples(index=False):
        cells = []
        for c, v in zip(cols, r):
            if isinstance(v, float):
                cells.append("" if math.isnan(v) else format(v, fmt.get(c, ".3g")))
            else:
                cells.append(md_cell(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def pct_dev(a: float, b: float) -> float:
    """Signed deviation of ``a`` from the reference ``b`` in percent, 100 (a - b) / b (NaN for b = 0)."""
    return 100.0 * (a - b) / b if b != 0 else math.nan
