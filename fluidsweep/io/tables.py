"""Tables that the benchmarks and verification studies print and write: markdown for people, CSV for
tools."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def fmt(v) -> str:
    """A cell: strings, booleans and integers as they are, other numbers to 4 digits, NaN as -."""
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int | np.integer):
        return str(v)
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.4g}"


def markdown(rows: list[dict], columns: dict[str, str]) -> str:
    """A markdown table of `rows` with the given {key: header} columns."""
    lines = ["| " + " | ".join(columns.values()) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(k)) for k in columns) + " |" for r in rows]
    return "\n".join(lines)


def write_csv(path: Path, rows: list[dict]) -> None:
    import pandas as pd

    pd.DataFrame(rows).to_csv(path, index=False)
