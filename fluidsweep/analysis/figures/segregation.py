"""Figs 4.4 and 4.5: the segregation intensity against time, at several gas velocities and at
several surface tensions."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from fluidsweep.analysis.figures.common import (
    I_LABEL,
    T_LABEL,
    artist_data,
    at_value,
    axis_labels,
    case_series,
    default_surface_tension,
    default_velocity,
    gamma_label,
    new_figure,
    ok_cases,
    one_per,
    palette,
    save,
    velocity_label,
)
from fluidsweep.analysis.mixing import NEIGHBOURS
from fluidsweep.errors import MissingData

RANDOM_MIXTURE = math.sqrt(0.25 / NEIGHBOURS)  # I of a random mixture with p = 1/2 (PHYSICS.md 10)


def _segregation(cases: pd.DataFrame, timeseries: pd.DataFrame, labels, colour_of, title: str, stem) -> dict:
    """I(t) of each case, with its fitted I_inf + (I_0 - I_inf) exp(-k (t - t_0)) dashed where k is known."""
    if "segregation_intensity" not in timeseries:
        raise MissingData("the time series have no segregation_intensity")
    fig = new_figure(8.0)
    ax = fig.add_subplot()
    lines = []
    for (_, case), label, colour in zip(cases.iterrows(), labels, colour_of, strict=True):
        t, intensity = case_series(timeseries, case, "segregation_intensity")
        if t.size == 0:
            continue
        (drawn,) = ax.plot(t, intensity, "-", color=colour, lw=1.2, label=label)
        line = {
            "case_id": case["case_id"],
            "label": label,
            "t": artist_data(drawn, "x"),
            "intensity": artist_data(drawn, "y"),
        }
        rate = float(case["mixing_rate_per_s"])
        if math.isfinite(rate):
            # results.parquet before issue 13 had the fitted values under the old names
            i0 = case.get("segregation_intensity_fit_initial", case.get("segregation_intensity_initial"))
            i_inf = case.get("segregation_intensity_fit_asymptote", case.get("segregation_intensity_final"))
            i0, i_inf = float(i0), float(i_inf)
            tt = np.linspace(t[0], t[-1], 200)
            (fit,) = ax.plot(
                tt, i_inf + (i0 - i_inf) * np.exp(-rate * (tt - t[0])), "--", color=colour, lw=0.8
            )
            line["fit"] = {"t": artist_data(fit, "x"), "intensity": artist_data(fit, "y"), "rate": rate}
        lines.append(line)
    if not lines:
        raise MissingData("no finite segregation intensity after the gas start")
    ax.axhline(
        RANDOM_MIXTURE,
        color="0.5",
        ls=":",
        lw=1.0,
        label=f"random mixture, √(0.25/{NEIGHBOURS}) = {RANDOM_MIXTURE:.3f}",
    )
    ax.plot([], [], "--", color="0.3", lw=0.8, label=r"fit $I_\infty + (I_0 - I_\infty)\,e^{-kt}$")
    ax.set_xlabel(T_LABEL)
    ax.set_ylabel(I_LABEL)
    ax.set_ylim(bottom=0.0)
    ax.set_title(title)
    fig.legend(loc="outside right upper", fontsize="small")
    return {"lines": lines, **axis_labels(ax), "files": save(fig, stem)}


def segregation_by_velocity(results, timeseries, stem, surface_tension: float | None = None) -> dict:
    """Fig 4.4: I(t) at each gas velocity, at one surface tension (dry by default)."""
    ok = ok_cases(results)
    gamma = default_surface_tension(ok) if surface_tension is None else surface_tension
    cases = one_per(at_value(ok, "surface_tension", gamma), "velocity")
    if cases.empty:
        raise MissingData(f"no ok case at {gamma_label(gamma)}")
    shade = palette(cases["velocity"])
    drawn = _segregation(
        cases,
        timeseries,
        [velocity_label(u) for u in cases["velocity"]],
        [shade(u) for u in cases["velocity"]],
        f"Mixing at several gas velocities, {gamma_label(gamma)}",
        stem,
    )
    return {"surface_tension": gamma, **drawn}


def segregation_by_surface_tension(results, timeseries, stem, velocity: float | None = None) -> dict:
    """Fig 4.5: I(t) at each surface tension, at one gas velocity (`default_velocity`)."""
    ok = ok_cases(results)
    u = default_velocity(ok) if velocity is None else velocity
    cases = one_per(at_value(ok, "velocity", u), "surface_tension")
    if (cases["surface_tension"] > 0).sum() == 0:
        raise MissingData(f"no wet ok case at {velocity_label(u)}")
    shade = palette(cases["surface_tension"], "plasma", dry_black=True)
    labels = [
        gamma_label(g) + ("" if g == 0 or not math.isfinite(ca) else f" ($\\mathrm{{Ca}}_g$ = {ca:.2g})")
        for g, ca in zip(cases["surface_tension"], cases["Ca_g"], strict=True)
    ]
    drawn = _segregation(
        cases,
        timeseries,
        labels,
        [shade(g) for g in cases["surface_tension"]],
        f"Mixing at several surface tensions, {velocity_label(u)}",
        stem,
    )
    return {"velocity": u, **drawn}
