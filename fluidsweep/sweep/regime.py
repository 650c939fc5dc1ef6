"""The Ca_g regime map of a study: Ca_g (log) against U / u_mf,dry, coloured by mixing rate relative to dry.

Each wet case is a point: its marker is the cohesive verdict of the numbers (all of Bo_g, Co, Ca_g
above 1; thesis 4.1), its colour the measured mixing rate over the dry one at the same velocity.
The Ca_g = 1 line is the predicted transition; the measured one (the study's transitions.parquet
when its metric and threshold are the map's, else bracketed from the grid) is drawn with its
bracket as error bars. u_mf,dry is the one given, else the study's measured dry u_mf
(results.parquet's u_mf_dry_measured, each case its own dry bed's), else Wen & Yu's.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from fluidsweep.analysis.derived import DRY_THRESHOLD, measured_transition, mixing_relative_to_dry

MARKERS = {
    True: ("^", "cohesive (Bo_g, Co, Ca_g > 1)"),
    False: ("o", "not cohesive"),
    None: ("s", "undetermined"),
}


METRIC_LABELS = {"mixing_rate_per_s": "mixing rate", "mixing_progress": "mixing progress"}


def dry_umf(results: pd.DataFrame, umf: float | None = None) -> tuple[pd.Series, str]:
    """Each case's u_mf,dry of the x axis and where it came from: given; else measured, when every
    case with a gas velocity has its dry bed's measured u_mf; else Wen & Yu for the bed's particles."""
    if umf is not None:
        return pd.Series(float(umf), index=results.index), "given"
    gas = results[np.isfinite(results["velocity"].to_numpy(dtype=float))]
    if "u_mf_dry_measured" in results and len(gas) and gas["u_mf_dry_measured"].notna().all():
        return results["u_mf_dry_measured"].astype(float), "measured"
    values = results["u_mf_wen_yu"].dropna().unique()
    if len(values) != 1:
        raise ValueError(
            f"the cases have {len(values)} different Wen-Yu u_mf values; give u_mf,dry (--umf-dry)"
        )
    return pd.Series(float(values[0]), index=results.index), "Wen & Yu"


def regime_map(
    results: pd.DataFrame,
    out: str | Path,
    umf: float | None = None,
    transitions: pd.DataFrame | None = None,
    threshold: float = DRY_THRESHOLD,
    metric: str = "mixing_rate_per_s",
) -> dict:
    """Draw the map into `out` (any matplotlib format, by its suffix); return the plotted data.

    `transitions`: the study's transitions table (`transitions_beside`: velocity, Ca_g_lo, Ca_g_hi,
    Ca_g_transition, and the metric and threshold it was judged by); it is used when it was judged
    as this map is, else the transition is bracketed from the grid (`measured_transition`).
    """
    from matplotlib.figure import Figure

    u_dry, source = dry_umf(results, umf)
    frame = results.assign(rel=mixing_relative_to_dry(results, metric), _u_dry=u_dry)
    wet = frame[(frame["status"] == "ok") & (frame["Ca_g"] > 0) & np.isfinite(frame["velocity"])]
    if wet.empty:
        raise ValueError("no ok wet case with a gas velocity: nothing to map (Ca_g needs gamma > 0 and U)")
    judged = (("metric", metric), ("threshold", threshold))
    same = transitions is not None and all(
        c not in transitions or (transitions[c] == v).all() for c, v in judged
    )
    found = transitions if same else measured_transition(results, threshold, metric)
    found = found.dropna(subset=["velocity", "Ca_g_transition"])
    line_u_dry = wet.groupby("velocity")["_u_dry"].mean()  # the u_mf,dry of the cases at that velocity
    found = found.assign(_u_dry=found["velocity"].map(line_u_dry)).dropna(subset=["_u_dry"])
    found = found.sort_values("velocity")

    fig = Figure(figsize=(6.4, 4.8), constrained_layout=True)  # no pyplot: the user's backend is left alone
    ax = fig.add_subplot()
    colour_range = np.nanmax(np.append(wet["rel"].to_numpy(dtype=float), 1.0))
    scatter = None
    plotted = {}
    flag = wet["cohesive_predicted"].astype("boolean")
    masks = {True: flag.eq(True), False: flag.eq(False), None: flag.isna()}
    for verdict, (marker, label) in MARKERS.items():
        part = wet[masks[verdict].fillna(False).astype(bool)]
        if part.empty:
            continue
        x = part["velocity"].to_numpy(dtype=float) / part["_u_dry"].to_numpy(dtype=float)
        y = part["Ca_g"].to_numpy(dtype=float)
        scatter = ax.scatter(
            x,
            y,
            c=part["rel"],
            cmap="viridis",
            vmin=0.0,
            vmax=colour_range,
            marker=marker,
            edgecolors="k",
            linewidths=0.5,
            s=50,
            label=label,
            plotnonfinite=True,
        )
        offsets = scatter.get_offsets()  # read back from the artist: what the figure shows
        plotted[label] = {
            "x": np.asarray(offsets[:, 0]),
            "y": np.asarray(offsets[:, 1]),
            "colour": np.asarray(scatter.get_array()),
            "case_id": part["case_id"].to_list(),
        }
    ax.axhline(1.0, color="0.3", linestyle="--", linewidth=1.0, label="Ca_g = 1")
    if len(found):
        x = found["velocity"].to_numpy(dtype=float) / found["_u_dry"].to_numpy(dtype=float)
        y = found["Ca_g_transition"].to_numpy(dtype=float)
        lo, hi = (found[c].to_numpy(dtype=float) for c in ("Ca_g_lo", "Ca_g_hi"))
        err = np.vstack([y - lo, hi - y])
        line = ax.errorbar(
            x, y, yerr=err, color="crimson", marker="D", ms=4, capsize=3, label="measured transition"
        )
        plotted["transition"] = {"x": line.lines[0].get_xdata(), "y": line.lines[0].get_ydata()}
    ax.set_yscale("log")
    values = wet["_u_dry"].unique()
    shown = f"{values[0]:.3g} m/s" if len(values) == 1 else "each case's dry bed"
    ax.set_xlabel(f"U / u_mf,dry  (u_mf,dry = {shown}, {source})")
    ax.set_ylabel("granular capillary number Ca_g (eq 4-8)")
    label = METRIC_LABELS.get(metric, metric)
    ax.set_title(f"Ca_g regime map: cohesive below the {label} ratio {threshold:g}")
    if scatter is not None:
        fig.colorbar(scatter, ax=ax, label=f"{label} / dry at the same U")
    ax.legend(fontsize="small", loc="best")
    fig.savefig(out, dpi=150)
    return {"u_mf_dry": float(values[0]) if len(values) == 1 else math.nan, "u_mf_dry_source": source,
            "points": plotted}


def transitions_beside(results_path: Path) -> pd.DataFrame | None:
    """The study's transitions.parquet next to a results table; an old adaptive study's
    transitions.json (its lines) where there is no parquet; None when there is neither."""
    import json

    path = Path(results_path).with_name("transitions.parquet")
    if path.is_file():
        return pd.read_parquet(path)
    old = path.with_suffix(".json")
    if not old.is_file():
        return None
    lines = json.loads(old.read_text())["lines"]
    frame = pd.DataFrame([{k: (math.nan if v is None else v) for k, v in line.items()} for line in lines])
    return frame.reindex(columns=["velocity", "Ca_g_lo", "Ca_g_hi", "Ca_g_transition"]).astype(float)
