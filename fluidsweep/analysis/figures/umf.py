"""Fig 4.9: the change of the minimum fluidisation velocity from dry against Ca_g."""

from __future__ import annotations

import numpy as np
import pandas as pd

from fluidsweep.analysis.figures.common import artist_data, axis_labels, new_figure, save
from fluidsweep.errors import MissingData


def umf_change_vs_capillary(umf: pd.DataFrame, stem) -> dict:
    """Fig 4.9: percentage change of u_mf from dry (± its standard error) against Ca_g at u_mf, log x."""
    wet = umf[(umf["surface_tension"] > 0) & np.isfinite(umf["change_percent"]) & (umf["Ca_g_at_umf"] > 0)]
    if wet.empty:
        raise MissingData(
            "no wet surface tension with a located u_mf, a located dry u_mf to compare with, "
            "and a Ca_g at u_mf (from its scene.toml)"
        )
    wet = wet.sort_values("Ca_g_at_umf", kind="stable")
    fig = new_figure()
    ax = fig.add_subplot()
    bars = ax.errorbar(
        wet["Ca_g_at_umf"],
        wet["change_percent"],
        yerr=wet["change_percent_err"],
        marker="o",
        ms=5,
        capsize=3,
        color="crimson",
        ls="-",
        lw=0.8,
        label=r"fluctuation $u_\mathrm{mf}$",
    )
    ax.axhline(0.0, color="k", lw=0.8, label="dry")
    ax.axvline(1.0, color="0.3", ls=":", lw=1.0, label=r"$\mathrm{Ca}_g = 1$")
    ax.set_xscale("log")
    ax.set_xlabel(r"granular capillary number $\mathrm{Ca}_g$ at $U = u_\mathrm{mf}$ (eq 4-8) [–]")
    ax.set_ylabel(r"change of $u_\mathrm{mf}$ from dry, $100\,(u_\mathrm{mf} / u_\mathrm{mf,dry} - 1)$ [%]")
    ax.set_title(r"Minimum fluidisation velocity against $\mathrm{Ca}_g$")
    ax.legend(fontsize="small")
    return {
        "surface_tension": wet["surface_tension"].to_numpy(),
        "Ca_g": artist_data(bars.lines[0], "x"),
        "change_percent": artist_data(bars.lines[0], "y"),
        **axis_labels(ax),
        "files": save(fig, stem),
    }
