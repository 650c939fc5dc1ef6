"""Figs 4.7 and 4.8: the bed pressure drop against time, and its standard deviation against the gas
velocity."""

from __future__ import annotations

import math

import pandas as pd

from fluidsweep.analysis.figures.common import (
    T_LABEL,
    U_LABEL,
    artist_data,
    at_value,
    axis_labels,
    case_series,
    default_surface_tension,
    gamma_label,
    new_figure,
    ok_cases,
    one_per,
    palette,
    save,
    velocity_label,
)
from fluidsweep.errors import MissingData


def pressure_drop_traces(
    results, timeseries, stem, surface_tension: float | None = None, start_up: float = 0.0
) -> dict:
    """Fig 4.7: Delta p(t) at each velocity at one surface tension; inset: its mean against U.

    The inset's means are results.parquet's pressure_drop_mean_pa (the run's window from
    t_gas + startup_time); the dashed line marks the start of that window.
    """
    if "pressure_drop_pa" not in timeseries:
        raise MissingData("the time series have no pressure_drop_pa (the cases ran without gas)")
    ok = ok_cases(results)
    gamma = default_surface_tension(ok) if surface_tension is None else surface_tension
    cases = one_per(at_value(ok, "surface_tension", gamma).dropna(subset=["velocity"]), "velocity")
    fig = new_figure(8.0)
    ax = fig.add_subplot()
    shade = palette(cases["velocity"])
    traces = []
    for _, case in cases.iterrows():
        t, dp = case_series(timeseries, case, "pressure_drop_pa")
        if t.size:
            (line,) = ax.plot(
                t, dp, lw=0.8, color=shade(case["velocity"]), label=velocity_label(case["velocity"])
            )
            traces.append(
                {
                    "case_id": case["case_id"],
                    "velocity": float(case["velocity"]),
                    "t": artist_data(line, "x"),
                    "pressure_drop": artist_data(line, "y"),
                }
            )
    if not traces:
        raise MissingData(f"no finite pressure drop at {gamma_label(gamma)}")
    low, high = ax.get_ylim()
    ax.set_ylim(low, high + 0.8 * (high - low))  # headroom for the inset
    ax.axvline(start_up, color="0.4", ls="--", lw=0.8, label="statistics from here")
    ax.set_xlabel(T_LABEL)
    ax.set_ylabel(r"bed pressure drop $\Delta p$ [Pa]")
    ax.set_title(f"Pressure drop at several gas velocities, {gamma_label(gamma)}")
    fig.legend(loc="outside right upper", fontsize="small")
    means = at_value(ok, "surface_tension", gamma).dropna(subset=["velocity", "pressure_drop_mean_pa"])
    means = means.sort_values("velocity", kind="stable")
    inset = ax.inset_axes([0.62, 0.6, 0.35, 0.35])
    (mean_line,) = inset.plot(means["velocity"], means["pressure_drop_mean_pa"], "o-k", ms=3, lw=0.8)
    inset.set_xlabel("$U$ [m/s]", fontsize="x-small")
    inset.set_ylabel(r"mean $\Delta p$ [Pa]", fontsize="x-small")
    inset.tick_params(labelsize="x-small")
    return {
        "surface_tension": gamma,
        "traces": traces,
        "inset": {
            "case_id": means["case_id"].to_list(),
            "velocity": artist_data(mean_line, "x"),
            "mean": artist_data(mean_line, "y"),
            "xlabel": inset.get_xlabel(),
            "ylabel": inset.get_ylabel(),
        },
        **axis_labels(ax),
        "files": save(fig, stem),
    }


def pressure_std_vs_velocity(results, stem, umf: pd.DataFrame | None = None) -> dict:
    """Fig 4.8: std of Delta p (results.parquet) against U for every surface tension, dry and wet.

    With `umf` (`umf_table`), each located fluctuation u_mf is a dotted line of its series' colour.
    """
    ok = ok_cases(results).dropna(subset=["velocity", "pressure_drop_std_pa"])
    if ok.empty:
        raise MissingData("no ok case with a gas velocity and a pressure-drop standard deviation")
    fig = new_figure(8.0)
    ax = fig.add_subplot()
    shade = palette(ok["surface_tension"], "plasma", dry_black=True)
    located = {} if umf is None else dict(zip(umf["surface_tension"], umf["u_mf"], strict=True))
    series = []
    for gamma, group in ok.groupby("surface_tension", sort=True):
        group = group.sort_values("velocity", kind="stable")
        (line,) = ax.plot(
            group["velocity"],
            group["pressure_drop_std_pa"],
            "o-",
            ms=4,
            color=shade(gamma),
            label=gamma_label(gamma),
        )
        entry = {
            "surface_tension": float(gamma),
            "case_id": group["case_id"].to_list(),
            "velocity": artist_data(line, "x"),
            "std": artist_data(line, "y"),
        }
        u_mf = located.get(gamma, math.nan)
        if math.isfinite(u_mf):
            entry["u_mf"] = float(ax.axvline(u_mf, color=shade(gamma), ls=":", lw=1.0).get_xdata()[0])
        series.append(entry)
    if located:
        ax.plot([], [], ":", color="0.3", label=r"$u_\mathrm{mf}$ (fluctuation)")
    ax.set_xlabel(U_LABEL)
    ax.set_ylabel(r"standard deviation of $\Delta p$ [Pa]")
    ax.set_title("Pressure-drop fluctuations against gas velocity")
    fig.legend(loc="outside right upper", fontsize="small")
    return {"series": series, **axis_labels(ax), "files": save(fig, stem)}
