"""Fig 4.3: the bed at several times from the gas start, dry against wet, coloured by side."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from fluidsweep.analysis.figures.common import (
    at_value,
    default_velocity,
    gamma_label,
    new_figure,
    ok_cases,
    save,
    velocity_label,
)
from fluidsweep.errors import MissingData
from fluidsweep.io.readers import read_snapshots

SIDE_COLOURS = ("tab:blue", "tab:orange")  # particle colour 0 (left at gas start), 1 (right)


def case_snapshots(root, case) -> dict:
    """time, position (S, N, 3), radius, color of a case's snapshots.h5 (MissingData when absent)."""
    path = Path(root) / case["case_dir"] / "snapshots.h5"
    if not path.is_file():
        raise MissingData(f"{path} does not exist (a study run with output.snapshots = false has none)")
    return read_snapshots(path)


def bed_snapshots(results: pd.DataFrame, root, stem, velocity: float | None = None, n_times: int = 4) -> dict:
    """Fig 4.3: the dry and the wettest case at one velocity, at n_times times from the gas start.

    Each particle is a disc of its radius at its (x, y), coloured by its side at the gas start
    (/particles/color). The times are evenly spaced from the gas start to the end of the shorter
    run; each panel shows the frame nearest to its time.
    """
    ok = ok_cases(results)
    u = default_velocity(ok) if velocity is None else velocity
    line = at_value(ok, "velocity", u)
    dry, wet = line[line["surface_tension"] == 0], line[line["surface_tension"] > 0]
    if dry.empty or wet.empty:
        raise MissingData(f"no dry and wet ok cases at {velocity_label(u)}")
    pair = [dry.iloc[0], wet.sort_values("surface_tension", kind="stable").iloc[-1]]
    snaps = [case_snapshots(root, case) for case in pair]
    after = []
    for case, snap in zip(pair, snaps, strict=True):
        t = snap["time"] - float(case["gas_start_s"])
        frames = np.flatnonzero(t >= -1e-9)  # output times are sums of dt: allow rounding at t_gas
        if frames.size == 0:
            raise MissingData(f"case {case['case_id']} has no snapshot after the gas start")
        after.append((t, frames))
    n = min(n_times, *(f.size for _, f in after))
    end = min(t[f[-1]] for t, f in after)
    targets = np.linspace(0.0, end, n)

    xy_all = np.concatenate([s["position"][..., :2].reshape(-1, 2) for s in snaps])
    r_max = max(float(s["radius"].max()) for s in snaps)
    x_lo, x_hi = 1e3 * (xy_all[:, 0].min() - r_max), 1e3 * (xy_all[:, 0].max() + r_max)
    y_hi = 1e3 * (xy_all[:, 1].max() + r_max)
    panel = 1.9
    height = float(np.clip(panel * y_hi / (x_hi - x_lo), 1.2, 4.0))
    fig = new_figure(panel * n + 0.9, 2 * height + 1.1)
    axes = fig.subplots(2, n, sharex=True, sharey=True, squeeze=False)
    panels = []
    from matplotlib.collections import EllipseCollection
    from matplotlib.lines import Line2D

    for row, (case, snap, (t, frames)) in enumerate(zip(pair, snaps, after, strict=True)):
        diameter = 2e3 * snap["radius"]
        for col, target in enumerate(targets):
            k = int(frames[np.argmin(np.abs(t[frames] - target))])
            ax = axes[row, col]
            xy = 1e3 * snap["position"][k, :, :2]
            drawn = {}
            for side in (0, 1):
                mask = snap["color"] == side
                discs = EllipseCollection(
                    diameter[mask],
                    diameter[mask],
                    np.zeros(mask.sum()),
                    units="xy",
                    offsets=xy[mask],
                    offset_transform=ax.transData,
                    facecolors=SIDE_COLOURS[side],
                    edgecolors="none",
                )
                ax.add_collection(discs)
                drawn[side] = np.asarray(discs.get_offsets())
            ax.set_xlim(x_lo, x_hi)
            ax.set_ylim(0.0, y_hi)
            ax.set_aspect("equal")
            ax.set_title(
                f"{gamma_label(case['surface_tension'])}, $t - t_\\mathrm{{gas}}$ = {t[k]:.3g} s",
                fontsize="small",
            )
            if row == 1:
                ax.set_xlabel("x [mm]")
            if col == 0:
                ax.set_ylabel("y [mm]")
            panels.append(
                {
                    "case_id": case["case_id"],
                    "surface_tension": float(case["surface_tension"]),
                    "frame": k,
                    "time": float(t[k]),
                    "colour0": drawn[0],
                    "colour1": drawn[1],
                }
            )
    handles = [Line2D([], [], ls="", marker="o", color=c) for c in SIDE_COLOURS]
    fig.legend(
        handles,
        ["colour 0: left of W/2 at gas start", "colour 1: right of W/2"],
        loc="outside lower center",
        ncols=2,
        fontsize="small",
    )
    fig.suptitle(f"Bed snapshots at {velocity_label(u)}: dry (top) against wet (bottom)")
    files = save(fig, stem)
    return {
        "velocity": u,
        "cases": [c["case_id"] for c in pair],
        "panels": panels,
        "xlabel": "x [mm]",
        "ylabel": "y [mm]",
        "files": files,
    }
