"""Fig 4.6: the mixing rate against the granular capillary number."""

from __future__ import annotations

import numpy as np

from fluidsweep.analysis.figures.common import (
    CA_LABEL,
    artist_data,
    at_value,
    axis_labels,
    new_figure,
    ok_cases,
    palette,
    save,
    velocity_label,
)
from fluidsweep.errors import MissingData


def mixing_rate_vs_capillary(results, stem) -> dict:
    """Fig 4.6: mixing rate k (± its standard error) of every wet ok case against its Ca_g, log x.

    One series per velocity; the dry rate at that velocity is a dashed line of the same colour
    (Ca_g = 0 is off a log axis); Ca_g = 1 is marked. Cases without a fitted rate are not drawn.
    """
    ok = ok_cases(results)
    wet = ok[(ok["surface_tension"] > 0) & (ok["Ca_g"] > 0) & np.isfinite(ok["mixing_rate_per_s"])]
    if wet.empty:
        raise MissingData("no wet ok case with a Ca_g (gas) and a fitted mixing rate")
    fig = new_figure(8.0)
    ax = fig.add_subplot()
    shade = palette(wet["velocity"])
    series, dry_rates = [], {}
    for u, group in wet.groupby("velocity", sort=True):
        group = group.sort_values("Ca_g", kind="stable")
        bars = ax.errorbar(
            group["Ca_g"],
            group["mixing_rate_per_s"],
            yerr=group["mixing_rate_stderr"],
            marker="o",
            ms=4,
            capsize=3,
            color=shade(u),
            label=velocity_label(u),
        )
        series.append(
            {
                "velocity": float(u),
                "case_id": group["case_id"].to_list(),
                "Ca_g": artist_data(bars.lines[0], "x"),
                "mixing_rate": artist_data(bars.lines[0], "y"),
            }
        )
        dry = at_value(ok[ok["surface_tension"] == 0], "velocity", u)["mixing_rate_per_s"].dropna()
        if len(dry):
            dry_rates[float(u)] = float(
                ax.axhline(dry.mean(), color=shade(u), ls="--", lw=0.8).get_ydata()[0]
            )
    ax.axvline(1.0, color="0.3", ls=":", lw=1.0, label=r"$\mathrm{Ca}_g = 1$")
    ax.plot([], [], "--", color="0.3", lw=0.8, label="dry, same $U$")
    ax.set_xscale("log")
    ax.set_xlabel(CA_LABEL)
    ax.set_ylabel(r"mixing rate constant $k$ [1/s]")
    ax.set_ylim(bottom=0.0)
    ax.set_title("Mixing rate against the granular capillary number")
    fig.legend(loc="outside right upper", fontsize="small")
    omitted = ok[(ok["surface_tension"] > 0) & ~np.isfinite(ok["mixing_rate_per_s"])]["case_id"].to_list()
    return {"series": series, "dry": dry_rates, "omitted": omitted, **axis_labels(ax),
            "files": save(fig, stem)}
