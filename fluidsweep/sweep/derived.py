"""Per-study results computed from the results table (and the long time series): functions of DataFrames.

- `mixing_relative_to_dry`: each case's mixing rate over the dry case's at the same velocity.
- `umf_by_surface_tension`: u_mf per surface tension from its velocity series (analysis/umf.py),
  and its change from the dry u_mf.
- `measured_transition`: per velocity, the Ca_g bracket between the last non-cohesive and the first
  cohesive case, cohesion measured as a mixing rate below `threshold` times dry.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from fluidsweep.analysis.umf import umf_from_series
from fluidsweep.sweep.results import swept_columns

GAMMA_KEY = "liquid.surface_tension"
VELOCITY_KEY = "gas.inlet_velocity"
DRY_THRESHOLD = 0.5  # cohesive when the mixing rate is below half the dry one at the same velocity


def first_cohesive_bracket(values, cohesive) -> tuple[float | None, float | None]:
    """(lo, hi): hi the smallest value flagged cohesive, lo the largest non-cohesive value below it.

    None for an end that does not exist (no cohesive value; cohesive from the smallest).
    """
    pairs = sorted(zip(values, cohesive, strict=True))
    hi = next((v for v, c in pairs if c), None)
    below = [v for v, c in pairs if (hi is None or v < hi) and not c]
    return (below[-1] if below else None), hi


def line_keys(results: pd.DataFrame) -> list[str]:
    """The columns that make a line at one velocity: the swept ones other than gamma, and velocity."""
    return [c for c in swept_columns(results) if c != GAMMA_KEY] + ["velocity"]


def mixing_relative_to_dry(results: pd.DataFrame, metric: str = "mixing_rate_per_s", by=None) -> pd.Series:
    """metric / metric of the dry (surface_tension = 0) ok cases on the same line (mean if several).

    `by`: the line's columns (default `line_keys`). NaN where the line has no dry case, or for a
    case that is not ok.
    """
    by = list(by) if by is not None else line_keys(results)
    ok = results["status"] == "ok"
    dry = results[ok & (results["surface_tension"] == 0)]
    reference = dry.groupby(by, dropna=False)[metric].mean().rename("_dry").reset_index()
    merged = results[by].merge(reference, on=by, how="left")
    ratio = results[metric].to_numpy(dtype=float) / merged["_dry"].to_numpy(dtype=float)
    return pd.Series(np.where(ok, ratio, np.nan), index=results.index, name=f"{metric}_rel_dry")


def umf_by_surface_tension(
    results: pd.DataFrame, timeseries: pd.DataFrame, start_up: float = 0.0
) -> pd.DataFrame:
    """u_mf per surface tension from its velocity series, both definitions, and the change from dry.

    The pressure-drop window of each case starts `start_up` seconds after its gas start
    (`gas_start_s`); the statistics and locators are analysis/umf.py's. change_percent is the
    fluctuation u_mf against the dry one (NaN unless both are located).
    """
    if "pressure_drop_pa" not in timeseries:
        raise ValueError("the time series have no pressure_drop_pa: the cases ran without gas")
    ok = results[results["status"] == "ok"][["case_id", "surface_tension", "velocity", "gas_start_s"]]
    if ok.duplicated(["surface_tension", "velocity"]).any():
        raise ValueError("several ok cases share a surface tension and a velocity (another swept key, "
                         "e.g. run.seed): pass the results of one series at a time")
    series = timeseries.merge(ok, on="case_id")
    series = series.assign(t=series["t"] - series["gas_start_s"])
    rows = []
    dry_umf = dry_err = None
    for gamma, group in sorted(series.groupby("surface_tension"), key=lambda g: g[0]):
        found = umf_from_series(
            group[["velocity", "t", "pressure_drop_pa"]], start_up, dry_umf, dry_err or 0.0
        )
        fluct, classical = found["fluctuation"], found["classical"]
        reference = gamma == 0 and fluct["status"] == "located"  # the dry line: change 0 by definition
        if reference:
            dry_umf, dry_err = fluct["u_mf"], fluct["uncertainty"]
        rows.append(
            {
                "surface_tension": gamma,
                "n_velocities": len(found["velocity"]),
                "u_mf": fluct["u_mf"],
                "u_mf_err": fluct["uncertainty"],
                "u_mf_status": fluct["status"],
                "u_mf_classical": classical["u_mf"],
                "u_mf_classical_err": classical["uncertainty"],
                "change_percent": found.get("change_percent", 0.0 if reference else math.nan),
                "change_percent_err": found.get("change_percent_err", 0.0 if reference else math.nan),
                "message": fluct["message"],
            }
        )
    return pd.DataFrame(rows)


def measured_transition(
    results: pd.DataFrame, threshold: float = DRY_THRESHOLD, metric: str = "mixing_rate_per_s"
) -> pd.DataFrame:
    """Per line (velocity), the Ca_g bracket of the transition; cohesive when metric / dry < threshold.

    Columns: the line's keys, Ca_g_lo, Ca_g_hi, Ca_g_transition (their geometric mean, NaN unless
    both exist), cases (wet ok cases used).
    """
    frame = results.assign(_rel=mixing_relative_to_dry(results, metric))
    wet = frame[(frame["surface_tension"] > 0) & frame["_rel"].notna() & (frame["Ca_g"] > 0)]
    by = line_keys(results)
    rows = []
    for key, group in wet.groupby(by, dropna=False):
        lo, hi = first_cohesive_bracket(group["Ca_g"], group["_rel"] < threshold)
        row = dict(zip(by, key if isinstance(key, tuple) else (key,), strict=True))
        both = lo is not None and hi is not None
        row |= {
            "Ca_g_lo": math.nan if lo is None else lo,
            "Ca_g_hi": math.nan if hi is None else hi,
            "Ca_g_transition": math.sqrt(lo * hi) if both else math.nan,
            "cases": len(group),
        }
        rows.append(row)
    columns = by + ["Ca_g_lo", "Ca_g_hi", "Ca_g_transition", "cases"]
    return pd.DataFrame(rows, columns=columns)
