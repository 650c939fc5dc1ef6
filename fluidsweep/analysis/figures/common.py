"""What the report's figures share: choosing cases from a results table, labels and colours, and
drawing and saving a figure whose data can be read back.

Each figure function takes the study's tables, writes STEM.png and STEM.svg, and returns the data it
plotted, read back from the matplotlib artists, so a test can compare the figure with the tables.
A figure whose data the study lacks (no wet case, no gas, no snapshots) raises `MissingData`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from fluidsweep.errors import MissingData

T_LABEL = r"time since gas start $t - t_\mathrm{gas}$ [s]"
I_LABEL = r"intensity of segregation $I$ [–]"
U_LABEL = r"superficial gas velocity $U$ [m/s]"
CA_LABEL = r"granular capillary number $\mathrm{Ca}_g$ (eq 4-8) [–]"


def ok_cases(results: pd.DataFrame) -> pd.DataFrame:
    return results[results["status"] == "ok"]


def at_value(frame: pd.DataFrame, column: str, value: float) -> pd.DataFrame:
    """Rows whose `column` equals `value` (relative 1e-9, for values read back from files); NaN: NaN."""
    v = frame[column].to_numpy(dtype=float)
    same = np.isnan(v) if math.isnan(value) else np.isclose(v, value, rtol=1e-9, atol=0.0)
    return frame[same]


def default_velocity(ok: pd.DataFrame) -> float:
    """The velocity with the most surface tensions among ok cases, the highest on a tie (NaN: no gas)."""
    counts = ok.groupby("velocity", dropna=False)["surface_tension"].nunique()
    if counts.empty:
        raise MissingData("no ok case")
    best = counts[counts == counts.max()].index.to_numpy(dtype=float)
    return float(np.nanmax(best)) if np.isfinite(best).any() else math.nan


def default_surface_tension(ok: pd.DataFrame) -> float:
    """Dry (0) where the study has an ok dry case, else the smallest surface tension."""
    if ok.empty:
        raise MissingData("no ok case")
    return float(ok["surface_tension"].min())


def one_per(frame: pd.DataFrame, column: str) -> pd.DataFrame:
    """One case per value of `column` (the first in the table), sorted by it."""
    return frame.drop_duplicates(subset=[column], keep="first").sort_values(column, kind="stable")


def case_series(timeseries: pd.DataFrame, case, column: str) -> tuple[np.ndarray, np.ndarray]:
    """(t - t_gas, values) of one case's finite `column` samples, in time order."""
    rows = timeseries[timeseries["case_id"] == case["case_id"]].sort_values("t", kind="stable")
    t = rows["t"].to_numpy(dtype=float) - float(case["gas_start_s"])
    y = rows[column].to_numpy(dtype=float)
    keep = np.isfinite(y)
    return t[keep], y[keep]


def gamma_label(gamma: float) -> str:
    return "dry" if gamma == 0 else f"γ = {gamma:.3g} N/m"


def velocity_label(u: float) -> str:
    return "no gas" if math.isnan(u) else f"U = {u:.3g} m/s"


def palette(values, cmap: str = "viridis", dry_black: bool = False):
    """colour(v): one colour of `cmap` per distinct finite value (in order); 0 black when `dry_black`."""
    import matplotlib

    v = np.asarray(values, dtype=float)
    ramp = np.unique(v[np.isfinite(v) & ~(dry_black & (v == 0))])
    shades = matplotlib.colormaps[cmap](np.linspace(0.0, 0.85, max(ramp.size, 1)))

    def colour(value: float):
        if dry_black and value == 0:
            return "k"
        if not math.isfinite(value):
            return "0.5"
        return tuple(shades[int(np.searchsorted(ramp, value))])

    return colour


def new_figure(width: float = 6.4, height: float = 4.4):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def save(fig, stem: str | Path) -> list[Path]:
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    files = [stem.with_name(f"{stem.name}.{ext}") for ext in ("png", "svg")]
    fig.savefig(files[0], dpi=150)
    fig.set_layout_engine("none")  # the layout the PNG drew is kept: the SVG need not solve it again
    fig.savefig(files[1])
    return files


def artist_data(line, axis: str) -> np.ndarray:
    """The x or y data of a drawn Line2D, as floats: what the figure shows."""
    return np.asarray(line.get_xdata() if axis == "x" else line.get_ydata(), dtype=float)


def axis_labels(ax) -> dict:
    return {"xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel()}
