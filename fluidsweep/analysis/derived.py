"""Study-level tables derived from a study's results table (and the long time series): functions of
DataFrames, the analysis of a study's results (the sweep writes them, the report reads them).

A line is one combination of some swept keys; which ones depends on the result:
- `umf_lines`: u_mf of every line of the swept keys other than the gas velocity (e.g. one surface
  tension), both definitions (analysis/umf.py, via `umf_by_surface_tension`), and the change from
  the dry line that shares its other keys;
- `dry_bed`: the measured dry bed of each line of the keys other than gamma and velocity: u_mf
  and eps_mf of its dry velocity series (the eps of Ca_g, PHYSICS.md 9);
- `mixing_table`: each case's mixing rate, relative to the dry case at the same velocity, and the
  cohesive verdicts;
- `measured_transition`: per line of the keys other than the refined one (gamma), the bracket of
  the cohesive transition, cohesion measured as a metric below `threshold` times dry.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from fluidsweep import numbers
from fluidsweep.analysis.umf import eps_mf, umf_from_series

GAMMA_KEY = "liquid.surface_tension"
VELOCITY_KEY = "gas.inlet_velocity"
DRY_THRESHOLD = 0.5  # cohesive when the mixing rate is below half the dry one at the same velocity
VARIANT = "variant"  # the column of a study's [variants] (sweep.study)
MEASURED, STUDY_VOIDAGE = "dry_measured", "study_voidage"  # eps_source: where a row's eps came from


def swept_columns(frame: pd.DataFrame) -> list[str]:
    """The swept-parameter columns of a results table: the study's `variant` where it has
    [variants], then the dotted scene keys."""
    return [c for c in frame.columns if c == VARIANT or "." in c]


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


def bed_keys(results: pd.DataFrame) -> list[str]:
    """The swept columns other than gamma and the gas velocity: one dry bed per combination."""
    return [c for c in swept_columns(results) if c not in (GAMMA_KEY, VELOCITY_KEY)]


def groups(frame: pd.DataFrame, keys: list[str]):
    """(values of `keys` as a dict, rows) for each combination in `frame`; one group without keys."""
    if not keys:
        yield {}, frame
        return
    for key, rows in frame.groupby(keys, dropna=False, sort=True):
        yield dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True)), rows


def dry_reference(results: pd.DataFrame, columns, by, reference: str = "surface_tension") -> pd.DataFrame:
    """For each row, the mean of `columns` over the ok cases on its line (`by`) with reference = 0
    (the dry ones), and their count `_n`; NaN (count 0) where the line has none."""
    by = list(by)
    dry = results[(results["status"] == "ok") & (results[reference] == 0)]
    table = dry.groupby(by, dropna=False)[list(columns)].mean()
    table["_n"] = dry.groupby(by, dropna=False).size()
    merged = results[by].merge(table.reset_index(), on=by, how="left").set_index(results.index)
    merged["_n"] = merged["_n"].fillna(0)
    return merged


def mixing_relative_to_dry(
    results: pd.DataFrame, metric: str = "mixing_rate_per_s", by=None, reference: str = "surface_tension"
) -> pd.Series:
    """metric / metric of the dry (reference = 0) ok cases on the same line (mean if several).

    `by`: the line's columns (default `line_keys`). NaN where the line has no dry case, or for a
    case that is not ok.
    """
    by = list(by) if by is not None else line_keys(results)
    dry = dry_reference(results, [metric], by, reference)[metric].to_numpy(dtype=float)
    ok = results["status"] == "ok"
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = results[metric].to_numpy(dtype=float) / dry
    return pd.Series(np.where(ok, ratio, np.nan), index=results.index, name=f"{metric}_rel_dry")


def umf_by_surface_tension(
    results: pd.DataFrame, timeseries: pd.DataFrame, start_up: float = 0.0
) -> pd.DataFrame:
    """u_mf per surface tension from its velocity series, both definitions, and the change from dry.

    The pressure-drop window of each case starts `start_up` seconds after its gas start
    (`gas_start_s`); only finite samples enter. The statistics and locators are analysis/umf.py's.
    change_percent is the fluctuation u_mf against the dry one (NaN unless both are located). A
    surface tension whose series cannot give statistics (a window too short) has a row with status
    "not_enough_data" and the reason in its message.
    """
    if "pressure_drop_pa" not in timeseries:
        raise ValueError("the time series have no pressure_drop_pa: the cases ran without gas")
    ok = results[results["status"] == "ok"][["case_id", "surface_tension", "velocity", "gas_start_s"]]
    if ok.duplicated(["surface_tension", "velocity"]).any():
        raise ValueError(
            "several ok cases share a surface tension and a velocity (another swept key, "
            "e.g. run.seed): pass the results of one series at a time"
        )
    finite = timeseries[np.isfinite(timeseries["pressure_drop_pa"].to_numpy(dtype=float))]
    series = finite.merge(ok, on="case_id")
    series = series.assign(t=series["t"] - series["gas_start_s"])
    rows = []
    dry_umf = dry_err = None
    for gamma, group in sorted(series.groupby("surface_tension"), key=lambda g: g[0]):
        row = {
            "surface_tension": gamma,
            "n_velocities": group["velocity"].nunique(),
            "window_start_s": start_up,
        }
        try:
            found = umf_from_series(
                group[["velocity", "t", "pressure_drop_pa"]], start_up, dry_umf, dry_err or 0.0
            )
        except ValueError as exc:
            rows.append(row | no_umf(str(exc)))
            continue
        fluct, classical = found["fluctuation"], found["classical"]
        reference = gamma == 0 and fluct["status"] == "located"  # the dry line: change 0 by definition
        if reference:
            dry_umf, dry_err = fluct["u_mf"], fluct["uncertainty"]
        rows.append(
            row
            | {
                "window_samples": int(found["n"].min()),
                "u_mf": fluct["u_mf"],
                "u_mf_err": fluct["uncertainty"],
                "u_mf_status": fluct["status"],
                "u_mf_classical": classical["u_mf"],
                "u_mf_classical_err": classical["uncertainty"],
                "u_mf_classical_status": classical["status"],
                "change_percent": found.get("change_percent", 0.0 if reference else math.nan),
                "change_percent_err": found.get("change_percent_err", 0.0 if reference else math.nan),
                "message": fluct["message"],
                "message_classical": classical["message"],
            }
        )
    return pd.DataFrame(rows) if rows else pd.DataFrame(columns=["surface_tension"])  # no ok case yet


def no_umf(reason: str) -> dict:
    """The u_mf columns of a line where neither definition could be tried, and why."""
    nan = math.nan
    return {"window_samples": 0, "u_mf": nan, "u_mf_err": nan, "u_mf_status": "not_enough_data",
            "u_mf_classical": nan, "u_mf_classical_err": nan, "u_mf_classical_status": "not_enough_data",
            "change_percent": nan, "change_percent_err": nan, "message": reason, "message_classical": reason}


def umf_lines(results: pd.DataFrame, timeseries: pd.DataFrame) -> pd.DataFrame:
    """u_mf of every line of the swept keys other than the gas velocity: one row each, every line.

    Within one dry bed (`bed_keys`), `umf_by_surface_tension` gives each surface tension's u_mf and
    its change from the dry one. The window starts at the largest gas.startup_time (`startup_s`) of
    the bed's ok cases. A line without ok cases, or a study without gas, still has its row, with
    status "not_enough_data" and the reason in `message`.
    """
    keys = bed_keys(results)
    rows = []
    for values, bed in groups(results, keys):
        ok = bed[bed["status"] == "ok"]
        start = ok["startup_s"].max() if "startup_s" in ok else math.nan
        start = float(start) if math.isfinite(start) else 0.0
        try:
            found = umf_by_surface_tension(ok, timeseries, start).set_index("surface_tension")
            reason = None
        except ValueError as exc:
            found, reason = pd.DataFrame(), str(exc)
        for gamma, line in bed.groupby("surface_tension", sort=True):
            row = dict(values)
            if GAMMA_KEY in results:
                row[GAMMA_KEY] = gamma
            row |= {
                "surface_tension": gamma,
                "cases": len(line),
                "cases_ok": int((line["status"] == "ok").sum()),
            }
            if gamma in found.index:
                row |= found.loc[gamma].to_dict()
            else:
                why = (
                    reason or f"no ok case with a pressure-drop series ({row['cases_ok']} of {len(line)} ok)"
                )
                row |= no_umf(why) | {"n_velocities": 0, "window_start_s": start}
            rows.append(row)
    frame = pd.DataFrame(rows)
    if len(frame):
        frame["n_velocities"] = frame["n_velocities"].astype(int)
        frame["window_samples"] = frame["window_samples"].astype(int)
    return frame


def dry_bed(results: pd.DataFrame, umf: pd.DataFrame) -> pd.DataFrame:
    """Per case, the measured dry bed of its `bed_keys` line: u_mf_dry_measured (the dry line's
    fluctuation u_mf) and eps_dry_measured (`analysis.umf.eps_mf`: the mean bed_void_fraction of the
    dry ok cases at U <= that u_mf), each with its standard error; NaN where not measured."""
    keys = bed_keys(results)
    dry_umf = umf[umf["surface_tension"] == 0] if len(umf) else umf
    rows = []
    for values, bed in groups(results, keys):
        line = dry_umf
        for key, value in values.items():
            line = line[(line[key] == value) | (line[key].isna() & pd.isna(value))]
        located = len(line) == 1 and line["u_mf_status"].iloc[0] == "located"
        u_mf = float(line["u_mf"].iloc[0]) if located else math.nan
        dry = bed[(bed["status"] == "ok") & (bed["surface_tension"] == 0)]
        eps = eps_mf(dry["velocity"], dry["bed_void_fraction"], u_mf)
        measured = {
            "eps_dry_measured": eps["eps"],
            "eps_dry_measured_err": eps["stderr"],
            "u_mf_dry_measured": u_mf,
            "u_mf_dry_measured_err": float(line["u_mf_err"].iloc[0]) if located else math.nan,
        }
        rows += [{"case_id": cid} | measured for cid in bed["case_id"]]
    columns = [
        "case_id",
        "eps_dry_measured",
        "eps_dry_measured_err",
        "u_mf_dry_measured",
        "u_mf_dry_measured_err",
    ]
    return pd.DataFrame(rows, columns=columns)


def umf_numbers(umf: pd.DataFrame, results: pd.DataFrame) -> pd.DataFrame:
    """umf with each line's eps (and its source), the dry line's u_mf, Bo_g, and Ca_g_at_umf: eq 4-8
    at the slip U = the line's fluctuation u_mf, with the gas and particle constants of its cases."""
    if umf.empty:
        return umf
    first = results.groupby(bed_keys(results) + ["surface_tension"], dropna=False, sort=False).head(1)
    keys = [c for c in bed_keys(results)] + ["surface_tension"]
    columns = [
        "eps",
        "eps_source",
        "u_mf_dry_measured",
        "u_mf_dry_measured_err",
        "eps_dry_measured",
        "Bo_g",
        "radius",
        "gas_density",
        "gas_viscosity",
    ]
    merged = umf.merge(first[keys + columns], on=keys, how="left")
    with np.errstate(divide="ignore", invalid="ignore"):
        merged["Ca_g_at_umf"] = numbers.capillary_number(
            merged["eps"],
            merged["surface_tension"],
            merged["gas_viscosity"],
            merged["gas_density"],
            merged["u_mf"],
            merged["radius"],
        )
    return merged.drop(columns=["radius", "gas_density", "gas_viscosity"])


def mixing_table(
    results: pd.DataFrame, metric: str = "mixing_rate_per_s", threshold: float = DRY_THRESHOLD
) -> pd.DataFrame:
    """One row per case: its mixing rate, the rate relative to the dry case at the same velocity
    (with its error, propagated from both rates' standard errors), mixing time and progress, Ca_g,
    Bo_g, the predicted verdict and the measured one (`metric` / dry below `threshold`), and the
    u_mf,dry of the regime map's x axis (measured where the study has it, else Wen & Yu)."""
    by = line_keys(results)
    frame = results.assign(_var=results["mixing_rate_stderr"] ** 2)
    ref = dry_reference(frame, ["mixing_rate_per_s", "_var"], by)
    rate = results["mixing_rate_per_s"].to_numpy(dtype=float)
    rel = mixing_relative_to_dry(results, "mixing_rate_per_s", by)
    with np.errstate(divide="ignore", invalid="ignore"):
        dry_err = np.sqrt(ref["_var"].to_numpy(dtype=float) / ref["_n"].to_numpy(dtype=float))
        rel_err = np.abs(rel) * np.hypot(
            results["mixing_rate_stderr"].to_numpy(dtype=float) / rate,
            dry_err / ref["mixing_rate_per_s"].to_numpy(dtype=float),
        )
    judged = mixing_relative_to_dry(results, metric, by)
    measured = results["u_mf_dry_measured"].to_numpy(dtype=float)
    u_dry = np.where(np.isfinite(measured), measured, results["u_mf_wen_yu"].to_numpy(dtype=float))
    keep = [
        "case_id",
        *swept_columns(results),
        "status",
        "surface_tension",
        "velocity",
        "mixing_rate_per_s",
        "mixing_rate_stderr",
        "mixing_fit_status",
    ]
    alone = (results["surface_tension"] == 0).to_numpy() & (ref["_n"] == 1).to_numpy()  # dry over itself
    table = results[keep].assign(
        mixing_rate_rel_dry=rel,
        mixing_rate_rel_dry_err=np.where(np.isfinite(rel), np.where(alone, 0.0, rel_err), np.nan),
        mixing_time_s=results["mixing_time_s"],
        mixing_progress=results["mixing_progress"],
        mixing_progress_rel_dry=mixing_relative_to_dry(results, "mixing_progress", by),
        **{
            c: results[c]
            for c in (
                "segregation_intensity_first",
                "segregation_intensity_last",
                "segregation_intensity_random",
                "Ca_g",
                "Ca_g_interstitial",
                "eps",
                "eps_source",
                "Bo_g",
                "Co",
                "cohesive_predicted",
            )
        },
        cohesive_measured=pd.array(np.where(np.isfinite(judged), judged < threshold, None), dtype="boolean"),
        u_mf_dry=u_dry,
        u_mf_dry_source=np.where(np.isfinite(measured), "measured", "Wen & Yu"),
        velocity_over_u_mf_dry=results["velocity"].to_numpy(dtype=float) / u_dry,
    )
    return table.sort_values(
        [*bed_keys(results), "surface_tension", "velocity"], kind="stable", ignore_index=True
    )


def measured_transition(
    results: pd.DataFrame,
    threshold: float = DRY_THRESHOLD,
    metric: str = "mixing_rate_per_s",
    refine: str = GAMMA_KEY,
    method: str = "grid",
    tolerance: float | None = None,
) -> pd.DataFrame:
    """Per line (the swept keys other than `refine`), the bracket of the cohesive transition.

    A case is cohesive when `metric` over its line's dry value (refine = 0) is below `threshold`.
    lo is the largest non-cohesive value of `refine` below hi, the smallest cohesive one
    (`first_cohesive_bracket`), transition their geometric mean; Ca_g_lo, Ca_g_hi those cases' Ca_g
    and Ca_g_transition their geometric mean. status: "bracketed" (in adaptive mode only once
    hi / lo - 1 <= tolerance, else "open"), "not_bracketed" (no cohesive value, or cohesive from
    the lowest), "no_dry_case" or "not_enough_data", with a message. cases: the line's cases in
    the table (any status), cases_ok: those ok.
    """
    column = refine if refine in results else "surface_tension"
    by = [c for c in swept_columns(results) if c != refine] + (["velocity"] if "velocity" in results else [])
    by = list(dict.fromkeys(by))
    frame = results.assign(_rel=mixing_relative_to_dry(results, metric, by, reference=column))
    rows = []
    for values, line in groups(frame, by):
        ok = line[line["status"] == "ok"]
        wet = ok[(ok[column] > 0) & np.isfinite(ok["_rel"].to_numpy(dtype=float))]
        lo, hi = first_cohesive_bracket(wet[column], wet["_rel"] < threshold)
        status, message = _transition_status(ok, column, metric, lo, hi, method, tolerance)
        ca = wet.set_index(column)["Ca_g"]
        ca_lo, ca_hi = (float(ca.loc[v]) if v is not None else math.nan for v in (lo, hi))
        rows.append(
            values
            | {
                "velocity": values.get("velocity", math.nan),
                "refine": refine,
                "metric": metric,
                "threshold": threshold,
                "method": method,
                "lo": math.nan if lo is None else lo,
                "hi": math.nan if hi is None else hi,
                "transition": math.sqrt(lo * hi) if lo is not None and hi is not None else math.nan,
                "Ca_g_lo": ca_lo,
                "Ca_g_hi": ca_hi,
                "Ca_g_transition": math.sqrt(ca_lo * ca_hi) if ca_lo > 0 and ca_hi > 0 else math.nan,
                "status": status,
                "message": message,
                "cases": len(line),
                "cases_ok": len(ok),
            }
        )
    columns = by + [
        "refine",
        "metric",
        "threshold",
        "method",
        "lo",
        "hi",
        "transition",
        "Ca_g_lo",
        "Ca_g_hi",
        "Ca_g_transition",
        "status",
        "message",
        "cases",
        "cases_ok",
    ]
    return pd.DataFrame(rows, columns=list(dict.fromkeys(columns)))


def _transition_status(ok, column, metric, lo, hi, method, tolerance) -> tuple[str, str]:
    dry = ok.loc[ok[column] == 0, metric].to_numpy(dtype=float)
    if not (dry.size and np.all(dry > 0)):
        return "no_dry_case", f"no ok dry case ({column} = 0) with a positive {metric}"
    if lo is None and hi is None:
        return "not_enough_data", f"no ok case with {column} > 0 and a finite {metric}"
    if hi is None:
        return "not_bracketed", f"no cohesive case up to {column} = {lo:.6g}"
    if lo is None:
        return "not_bracketed", f"cohesive already at the lowest {column} = {hi:.6g}"
    if method == "adaptive" and tolerance is not None and hi / lo - 1.0 > tolerance:
        return "open", f"between {lo:.6g} and {hi:.6g}, wider than the tolerance {tolerance:g}"
    return "bracketed", f"transition between {lo:.6g} and {hi:.6g}"
