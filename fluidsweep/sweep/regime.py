"""The Ca_g regime map of a study: Ca_g (log) against U / u_mf,dry, coloured by mixing rate relative to dry.

Each wet case is a point: its marker is the cohesive verdict of the numbers (all of Bo_g, Co, Ca_g
above 1; thesis 4.1), its colour the measured mixing rate over the dry one at the same velocity.
The Ca_g = 1 line is the predicted transition; the measured one (from an adaptive study's
transitions.json, else bracketed from the grid) is drawn with its bracket as error bars.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from fluidsweep.sweep.derived import DRY_THRESHOLD, measured_transition, mixing_relative_to_dry

MARKERS = {
    True: ("^", "cohesive (Bo_g, Co, Ca_g > 1)"),
    False: ("o", "not cohesive"),
    None: ("s", "undetermined"),
}


METRIC_LABELS = {"mixing_rate_per_s": "mixing rate", "mixing_progress": "mixing progress"}


def dry_umf(results: pd.DataFrame, umf: float | None = None) -> tuple[float, str]:
    """The u_mf,dry of the x axis and where it came from: given, else Wen & Yu for the bed's particles."""
    if umf is not None:
        return float(umf), "measured"
    values = results["u_mf_wen_yu"].dropna().unique()
    if len(values) != 1:
        raise ValueError(
            f"the cases have {len(values)} different Wen-Yu u_mf values; give u_mf,dry (--umf-dry)"
        )
    return float(values[0]), "Wen & Yu"


def regime_map(
    results: pd.DataFrame,
    out: str | Path,
    umf: float | None = None,
    transitions: list[dict] | None = None,
    threshold: float = DRY_THRESHOLD,
    metric: str = "mixing_rate_per_s",
) -> dict:
    """Draw the map into `out` (any matplotlib format, by its suffix); return the plotted data.

    `transitions`: the lines of an adaptive study's transitions.json (velocity, Ca_g_lo, Ca_g_hi,
    Ca_g_transition); without it the transition is bracketed from the grid (`measured_transition`).
    """
    from matplotlib.figure import Figure

    u_dry, source = dry_umf(results, umf)
    frame = results.assign(rel=mixing_relative_to_dry(results, metric))
    wet = frame[(frame["status"] == "ok") & (frame["Ca_g"] > 0) & np.isfinite(frame["velocity"])]
    if wet.empty:
        raise ValueError("no ok wet case with a gas velocity: nothing to map (Ca_g needs gamma > 0 and U)")
    if transitions is None:
        found = measured_transition(results, threshold, metric)
    else:
        found = pd.DataFrame(transitions, columns=["velocity", "Ca_g_lo", "Ca_g_hi", "Ca_g_transition"])
    found = found.dropna(subset=["velocity", "Ca_g_transition"]).astype(float).sort_values("velocity")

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
        x = part["velocity"].to_numpy(dtype=float) / u_dry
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
        x = found["velocity"].to_numpy() / u_dry
        y = found["Ca_g_transition"].to_numpy()
        err = np.vstack([y - found["Ca_g_lo"].to_numpy(), found["Ca_g_hi"].to_numpy() - y])
        line = ax.errorbar(
            x, y, yerr=err, color="crimson", marker="D", ms=4, capsize=3, label="measured transition"
        )
        plotted["transition"] = {"x": line.lines[0].get_xdata(), "y": line.lines[0].get_ydata()}
    ax.set_yscale("log")
    ax.set_xlabel(f"U / u_mf,dry  (u_mf,dry = {u_dry:.3g} m/s, {source})")
    ax.set_ylabel("granular capillary number Ca_g (eq 4-8)")
    label = METRIC_LABELS.get(metric, metric)
    ax.set_title(f"Ca_g regime map: cohesive below the {label} ratio {threshold:g}")
    if scatter is not None:
        fig.colorbar(scatter, ax=ax, label=f"{label} / dry at the same U")
    ax.legend(fontsize="small", loc="best")
    fig.savefig(out, dpi=150)
    return {"u_mf_dry": u_dry, "u_mf_dry_source": source, "points": plotted}


def transitions_beside(results_path: Path) -> list[dict] | None:
    """The adaptive transitions.json next to a results table, if there is one."""
    import json

    path = Path(results_path).with_name("transitions.json")
    if not path.is_file():
        return None
    return [
        {k: (math.nan if v is None else v) for k, v in line.items()}
        for line in json.loads(path.read_text())["lines"]
    ]
