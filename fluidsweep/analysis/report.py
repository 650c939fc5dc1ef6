"""`fluidsweep report DIR --out FOLDER`: the thesis' figures 4.3 to 4.9 from a study, and summary.md.

Each figure function takes the study's tables, writes STEM.png and STEM.svg, and returns the data it
plotted, read back from the matplotlib artists, so a test can compare the figure with the tables.
A figure whose data the study lacks (no wet case, no gas, no snapshots) raises `MissingData`;
`write_report` then skips it and says why in summary.md.

Choices (also stated in summary.md):
- times are measured from the gas start (`gas_start_s`, when the bed is coloured by side);
- one case per condition in the time-series figures (the first in results.parquet when other swept
  keys, e.g. a seed, repeat a surface tension and velocity);
- 4.3 and 4.5 use one velocity: the one with the most surface tensions, the highest on a tie;
  4.4 and 4.7 one surface tension: dry where there is a dry case, else the smallest;
- 4.9's Ca_g is eq 4-8 at the slip velocity U = that surface tension's own (fluctuation) u_mf, on
  the eps of the study's umf.parquet (the measured dry eps_mf, else [numbers] voidage; results.parquet's
  Ca_g column is at each case's inlet velocity instead).
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

from fluidsweep.analysis.mixing import NEIGHBOURS
from fluidsweep.scene import SceneError

FIGURES = {
    "fig4_3_bed_snapshots": "4.3 Bed snapshots coloured by side, dry against wet",
    "fig4_4_segregation_by_velocity": "4.4 Segregation intensity against time at several gas velocities",
    "fig4_5_segregation_by_surface_tension": "4.5 Segregation intensity against time at several "
    "surface tensions",
    "fig4_6_mixing_rate_vs_capillary": "4.6 Mixing rate against Ca_g",
    "fig4_7_pressure_drop": "4.7 Pressure drop against time, mean against velocity inset",
    "fig4_8_pressure_std": "4.8 Standard deviation of the pressure drop against velocity",
    "fig4_9_umf_change": "4.9 Change of u_mf from dry against Ca_g",
}
RANDOM_MIXTURE = math.sqrt(0.25 / NEIGHBOURS)  # I of a random mixture with p = 1/2 (PHYSICS.md 10)
SIDE_COLOURS = ("tab:blue", "tab:orange")  # particle colour 0 (left at gas start), 1 (right)
UMF_SHOWN = ("surface_tension", "n_velocities", "window_start_s", "u_mf", "u_mf_err", "u_mf_status",
             "u_mf_classical", "u_mf_classical_err", "change_percent", "change_percent_err", "eps",
             "eps_source", "Ca_g_at_umf")
T_LABEL = r"time since gas start $t - t_\mathrm{gas}$ [s]"
I_LABEL = r"intensity of segregation $I$ [–]"
U_LABEL = r"superficial gas velocity $U$ [m/s]"
CA_LABEL = r"granular capillary number $\mathrm{Ca}_g$ (eq 4-8) [–]"


class ReportError(SceneError):
    """Bad input to the report (no study directory, no results table): the command exits 2."""


class MissingData(ValueError):
    """The study lacks the data of one figure; the report skips the figure and notes why."""


# --- selecting cases --------------------------------------------------------------------------------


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


def _figure(width: float = 6.4, height: float = 4.4):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _save(fig, stem: str | Path) -> list[Path]:
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    files = [stem.with_name(f"{stem.name}.{ext}") for ext in ("png", "svg")]
    fig.savefig(files[0], dpi=150)
    fig.set_layout_engine("none")  # the layout the PNG drew is kept: the SVG need not solve it again
    fig.savefig(files[1])
    return files


def _data(line, axis: str) -> np.ndarray:
    """The x or y data of a drawn Line2D, as floats: what the figure shows."""
    return np.asarray(line.get_xdata() if axis == "x" else line.get_ydata(), dtype=float)


def _labels(ax) -> dict:
    return {"xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel()}


# --- figures ----------------------------------------------------------------------------------------


def read_snapshots(root: Path, case) -> dict:
    """time, position (S, N, 3), radius, color of a case's snapshots.h5 (MissingData when absent)."""
    import h5py

    path = Path(root) / case["case_dir"] / "snapshots.h5"
    if not path.is_file():
        raise MissingData(f"{path} does not exist (a study run with output.snapshots = false has none)")
    with h5py.File(path, "r") as h5:
        return {
            "time": h5["time"][...],
            "position": h5["particles/position"][...],
            "radius": h5["particles/radius"][...],
            "color": h5["particles/color"][...],
        }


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
    snaps = [read_snapshots(root, case) for case in pair]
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
    fig = _figure(panel * n + 0.9, 2 * height + 1.1)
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
    files = _save(fig, stem)
    return {
        "velocity": u,
        "cases": [c["case_id"] for c in pair],
        "panels": panels,
        "xlabel": "x [mm]",
        "ylabel": "y [mm]",
        "files": files,
    }


def _segregation(cases: pd.DataFrame, timeseries: pd.DataFrame, labels, colour_of, title: str, stem) -> dict:
    """I(t) of each case, with its fitted I_inf + (I_0 - I_inf) exp(-k (t - t_0)) dashed where k is known."""
    if "segregation_intensity" not in timeseries:
        raise MissingData("the time series have no segregation_intensity")
    fig = _figure(8.0)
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
            "t": _data(drawn, "x"),
            "intensity": _data(drawn, "y"),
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
            line["fit"] = {"t": _data(fit, "x"), "intensity": _data(fit, "y"), "rate": rate}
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
    return {"lines": lines, **_labels(ax), "files": _save(fig, stem)}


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


def mixing_rate_vs_capillary(results, stem) -> dict:
    """Fig 4.6: mixing rate k (± its standard error) of every wet ok case against its Ca_g, log x.

    One series per velocity; the dry rate at that velocity is a dashed line of the same colour
    (Ca_g = 0 is off a log axis); Ca_g = 1 is marked. Cases without a fitted rate are not drawn.
    """
    ok = ok_cases(results)
    wet = ok[(ok["surface_tension"] > 0) & (ok["Ca_g"] > 0) & np.isfinite(ok["mixing_rate_per_s"])]
    if wet.empty:
        raise MissingData("no wet ok case with a Ca_g (gas) and a fitted mixing rate")
    fig = _figure(8.0)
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
                "Ca_g": _data(bars.lines[0], "x"),
                "mixing_rate": _data(bars.lines[0], "y"),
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
    return {"series": series, "dry": dry_rates, "omitted": omitted, **_labels(ax), "files": _save(fig, stem)}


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
    fig = _figure(8.0)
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
                    "t": _data(line, "x"),
                    "pressure_drop": _data(line, "y"),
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
            "velocity": _data(mean_line, "x"),
            "mean": _data(mean_line, "y"),
            "xlabel": inset.get_xlabel(),
            "ylabel": inset.get_ylabel(),
        },
        **_labels(ax),
        "files": _save(fig, stem),
    }


def pressure_std_vs_velocity(results, stem, umf: pd.DataFrame | None = None) -> dict:
    """Fig 4.8: std of Delta p (results.parquet) against U for every surface tension, dry and wet.

    With `umf` (`umf_table`), each located fluctuation u_mf is a dotted line of its series' colour.
    """
    ok = ok_cases(results).dropna(subset=["velocity", "pressure_drop_std_pa"])
    if ok.empty:
        raise MissingData("no ok case with a gas velocity and a pressure-drop standard deviation")
    fig = _figure(8.0)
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
            "velocity": _data(line, "x"),
            "std": _data(line, "y"),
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
    return {"series": series, **_labels(ax), "files": _save(fig, stem)}


def umf_table(results: pd.DataFrame, timeseries: pd.DataFrame, root, start_up: float | None = None):
    """The study's u_mf per surface tension: its umf.parquet, or with `start_up` (a window other than
    the cases' own) `derived.umf_lines` recomputed from the time series. One row per surface tension:
    the first line's where other swept keys (a seed) repeat it. Ca_g_at_umf is eq 4-8 at U = that
    u_mf, on the eps the study used (`eps_source`)."""
    from fluidsweep.sweep.derived import umf_lines, umf_numbers

    path = Path(root) / "umf.parquet"
    if start_up is None and path.is_file():
        table = pd.read_parquet(path)
    else:
        if "pressure_drop_pa" not in timeseries:
            raise MissingData("the time series have no pressure_drop_pa (the cases ran without gas)")
        frame = results if start_up is None else results.assign(startup_s=start_up)
        try:
            table = umf_numbers(umf_lines(frame, timeseries), frame)
        except KeyError as exc:
            raise MissingData(f"{path} is missing and results.parquet lacks {exc}: rerun the sweep to "
                              "rewrite its tables") from None
    table = table[table["cases_ok"] > 0]
    if table.empty:
        raise MissingData("no ok case with a pressure-drop series")
    return one_per(table, "surface_tension").reset_index(drop=True)


def _scene(root, case) -> dict:
    path = Path(root) / case["case_dir"] / "scene.toml"
    try:
        return tomllib.loads(path.read_text())
    except (FileNotFoundError, tomllib.TOMLDecodeError) as exc:
        raise MissingData(f"{path}: cannot read the case's scene ({exc})") from None


def umf_change_vs_capillary(umf: pd.DataFrame, stem) -> dict:
    """Fig 4.9: percentage change of u_mf from dry (± its standard error) against Ca_g at u_mf, log x."""
    wet = umf[(umf["surface_tension"] > 0) & np.isfinite(umf["change_percent"]) & (umf["Ca_g_at_umf"] > 0)]
    if wet.empty:
        raise MissingData(
            "no wet surface tension with a located u_mf, a located dry u_mf to compare with, "
            "and a Ca_g at u_mf (from its scene.toml)"
        )
    wet = wet.sort_values("Ca_g_at_umf", kind="stable")
    fig = _figure()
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
        "Ca_g": _data(bars.lines[0], "x"),
        "change_percent": _data(bars.lines[0], "y"),
        **_labels(ax),
        "files": _save(fig, stem),
    }


# --- the report -------------------------------------------------------------------------------------


def load_tables(root) -> tuple[pd.DataFrame, pd.DataFrame]:
    """results.parquet and timeseries.parquet of a study directory (ReportError when it has none)."""
    root = Path(root)
    if not root.is_dir():
        raise ReportError(f"{root}: no such study directory; give the --out DIR of a fluidsweep sweep")
    path = root / "results.parquet"
    if not path.is_file():
        raise ReportError(f"{path}: no results table; run `fluidsweep sweep STUDY --out {root}` first")
    results = pd.read_parquet(path)
    missing = {"case_id", "status", "surface_tension", "velocity", "gas_start_s", "case_dir"} - set(results)
    if missing:
        raise ReportError(f"{path} lacks the columns {sorted(missing)}: not a fluidsweep results table")
    series = root / "timeseries.parquet"
    timeseries = pd.read_parquet(series) if series.is_file() else pd.DataFrame({"case_id": [], "t": []})
    return results, timeseries


def study_start_up(results: pd.DataFrame, root) -> tuple[float, str]:
    """The pressure-drop window's start after the gas start: the cases' gas.startup_time (the largest)."""
    values = set()
    for _, case in ok_cases(results).iterrows():
        try:
            gas = _scene(root, case).get("gas")
        except MissingData:
            continue
        if gas:
            values.add(float(gas["startup_time"]))
    if not values:
        return 0.0, "no case scene with [gas]: 0"
    return max(values), "gas.startup_time of the cases" + (
        f" (largest of {sorted(values)})" if len(values) > 1 else ""
    )


def write_report(
    root,
    out,
    velocity: float | None = None,
    surface_tension: float | None = None,
    start_up: float | None = None,
) -> dict:
    """Every figure into `out` (PNG and SVG), and summary.md beside them.

    Returns {figure name: the data it plotted, or {"skipped": why}}.
    """
    root, out = Path(root), Path(out)
    results, timeseries = load_tables(root)
    ok = ok_cases(results)
    if velocity is not None and at_value(ok, "velocity", velocity).empty:
        raise ReportError(
            f"--velocity {velocity:g}: no ok case; velocities: {sorted(ok['velocity'].unique())}"
        )
    if surface_tension is not None and at_value(ok, "surface_tension", surface_tension).empty:
        raise ReportError(
            f"--surface-tension {surface_tension:g}: no ok case; surface tensions: "
            f"{sorted(ok['surface_tension'].unique())}"
        )
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out}: a file, not a folder")
    given, source = start_up, "--start-up"
    if start_up is None:
        start_up, source = study_start_up(results, root)
    out.mkdir(parents=True, exist_ok=True)
    umf, umf_note = None, None
    try:
        umf = umf_table(results, timeseries, root, given)
    except MissingData as exc:
        umf_note = str(exc)
    makers = {
        "fig4_3_bed_snapshots": lambda s: bed_snapshots(results, root, s, velocity),
        "fig4_4_segregation_by_velocity": lambda s: segregation_by_velocity(
            results, timeseries, s, surface_tension
        ),
        "fig4_5_segregation_by_surface_tension": lambda s: segregation_by_surface_tension(
            results, timeseries, s, velocity
        ),
        "fig4_6_mixing_rate_vs_capillary": lambda s: mixing_rate_vs_capillary(results, s),
        "fig4_7_pressure_drop": lambda s: pressure_drop_traces(
            results, timeseries, s, surface_tension, start_up
        ),
        "fig4_8_pressure_std": lambda s: pressure_std_vs_velocity(results, s, umf),
        "fig4_9_umf_change": lambda s: _needs(umf, umf_note, lambda t: umf_change_vs_capillary(t, s)),
    }
    drawn = {}
    for name, make in makers.items():
        try:
            drawn[name] = make(out / name)
        except MissingData as exc:
            drawn[name] = {"skipped": str(exc)}
    mixing = root / "mixing.parquet"
    mixing = pd.read_parquet(mixing) if mixing.is_file() else None
    (out / "summary.md").write_text(
        summary_markdown(root, results, drawn, umf, umf_note, start_up, source, mixing)
    )
    return drawn


def _needs(table, note, make):
    if table is None:
        raise MissingData(note)
    return make(table)


# --- summary.md -------------------------------------------------------------------------------------


def _cell(value) -> str:
    if value is None or (isinstance(value, float | np.floating) and math.isnan(value)):
        return "–"
    if isinstance(value, float | np.floating):
        return f"{value:.4g}"
    return str(value).replace("|", "\\|").replace("\n", " ")


def markdown_table(frame: pd.DataFrame) -> str:
    """A GitHub Markdown table of `frame`, floats to 4 significant digits, NaN as –."""
    lines = ["| " + " | ".join(map(str, frame.columns)) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines)


def _cases_table(results: pd.DataFrame, ids, columns) -> str:
    rows = results.set_index("case_id").loc[list(ids)].reset_index()
    return markdown_table(rows[[c for c in columns if c in rows]])


def summary_markdown(root, results, drawn, umf, umf_note, start_up, source, mixing=None) -> str:
    """The tables behind each figure, what each figure chose, and why a skipped one was skipped.

    `mixing`: the study's mixing.parquet (`derived.mixing_table`, computed here when None)."""
    from fluidsweep.sweep.derived import mixing_table

    if mixing is None:
        try:
            mixing = mixing_table(results)
        except KeyError:  # a results table older than mixing.parquet: only the cases' own columns
            mixing = results.assign(mixing_rate_rel_dry=math.nan)
    ok = ok_cases(results)
    text = [
        f"# Report of the study in `{root}`",
        "",
        f"{len(results)} cases, {len(ok)} ok. Times are from the gas start t_gas. Pressure-drop "
        f"statistics start {start_up:g} s after it ({source}). Figures: PNG and SVG beside this file.",
        "",
    ]
    bad = results[results["status"] != "ok"]
    if len(bad):
        text += ["Cases left out (not ok):", "", markdown_table(bad[["case_id", "status", "error"]]), ""]
    fits = [
        "case_id",
        "surface_tension",
        "velocity",
        "Ca_g",
        "mixing_rate_per_s",
        "mixing_rate_stderr",
        "segregation_intensity_fit_initial",
        "segregation_intensity_fit_asymptote",
    ]
    for name, title in FIGURES.items():
        data = drawn[name]
        text += [f"## {title}", ""]
        if "skipped" in data:
            text += [f"Skipped: {data['skipped']}.", ""]
            continue
        text += [f"Files: `{name}.png`, `{name}.svg`.", ""]
        if name == "fig4_3_bed_snapshots":
            shown = pd.DataFrame(data["panels"])[["case_id", "surface_tension", "frame", "time"]]
            text += [
                f"Velocity: {velocity_label(data['velocity'])}. The dry case and the wettest one, particle "
                "colour 0/1 = left/right of W/2 at the gas start.",
                "",
                markdown_table(shown.rename(columns={"time": "t - t_gas [s]"})),
            ]
        elif name in ("fig4_4_segregation_by_velocity", "fig4_5_segregation_by_surface_tension"):
            fixed = (
                f"Surface tension: {gamma_label(data['surface_tension'])}"
                if "surface_tension" in data
                else f"Gas velocity: {velocity_label(data['velocity'])}"
            )
            text += [
                f"{fixed}. The mixing-rate fit of each run (dashed in the figure):",
                "",
                _cases_table(results, [line["case_id"] for line in data["lines"]], fits),
            ]
        elif name == "fig4_6_mixing_rate_vs_capillary":
            table = mixing[mixing["status"] == "ok"]
            table = table.sort_values(["velocity", "surface_tension"], kind="stable")
            columns = ["case_id", "surface_tension", "velocity", "Ca_g", "mixing_rate_per_s",
                       "mixing_rate_stderr", "mixing_rate_rel_dry", "mixing_rate_rel_dry_err",
                       "mixing_time_s", "cohesive_measured"]
            text += [
                "Every ok case (the study's mixing.parquet); mixing_rate_rel_dry is k over the dry k at "
                "the same velocity, with its propagated standard error.",
                "",
                markdown_table(table[[c for c in columns if c in table]]),
            ]
            if data["omitted"]:
                text += ["", f"Wet cases without a fitted rate, not drawn: {', '.join(data['omitted'])}."]
        elif name == "fig4_7_pressure_drop":
            inset = data["inset"]["case_id"]
            text += [
                f"Surface tension: {gamma_label(data['surface_tension'])}. The inset: each run's mean "
                "over its window:",
                "",
                _cases_table(
                    results, inset, ["case_id", "velocity", "pressure_drop_mean_pa", "pressure_drop_std_pa"]
                ),
            ]
        elif name == "fig4_8_pressure_std":
            ids = [c for s in data["series"] for c in s["case_id"]]
            text += [
                _cases_table(results, ids, ["case_id", "surface_tension", "velocity", "pressure_drop_std_pa"])
            ]
        elif name == "fig4_9_umf_change":
            text += [
                "u_mf per surface tension (the study's umf.parquet: the fluctuation u_mf, hinge fit of "
                "std Δp, beside the classical maximum of mean Δp), its change from dry, and Ca_g (eq 4-8) "
                "at U = that u_mf on the eps in its eps column: the table below.",
                "",
            ]
        text.append("")
    if umf is not None:
        text += [
            "## u_mf per surface tension",
            "",
            markdown_table(umf[[c for c in UMF_SHOWN if c in umf]]),
            "",
            "Locator messages:",
            "",
        ]
        text += [
            f"- {gamma_label(g)}: {m}" for g, m in zip(umf["surface_tension"], umf["message"], strict=True)
        ]
    else:
        text += ["## u_mf per surface tension", "", f"Not computed: {umf_note}."]
    return "\n".join(text) + "\n"


# --- command line -----------------------------------------------------------------------------------


def add_report_parser(subparsers) -> None:
    """Register `fluidsweep report DIR --out FOLDER` on the main command's subparsers."""
    p = subparsers.add_parser(
        "report",
        help="the thesis' figures 4.3 to 4.9 from a study",
        description="From a study directory (its results.parquet, timeseries.parquet and the cases' "
        "snapshots.h5), draw the thesis' figures 4.3 to 4.9 as PNG and SVG into FOLDER with summary.md, "
        "the tables behind them. A figure the study has no data for is skipped with a note.",
    )
    p.add_argument("dir", metavar="DIR", help="the study directory (fluidsweep sweep --out DIR)")
    p.add_argument("--out", required=True, metavar="FOLDER", help="folder for the figures and summary.md")
    p.add_argument(
        "--velocity",
        type=float,
        metavar="U",
        help="U [m/s] of figs 4.3 and 4.5 (default: the most surface tensions)",
    )
    p.add_argument(
        "--surface-tension",
        type=float,
        metavar="GAMMA",
        help="gamma [N/m] of figs 4.4 and 4.7 (default: dry)",
    )
    p.add_argument(
        "--start-up",
        type=float,
        metavar="S",
        help="u_mf from the pressure drop from t_gas + S on [s] (default: the cases' gas.startup_time; "
        "results.parquet's mean and std keep the run's own window)",
    )
    p.set_defaults(func=_cmd_report)


def _cmd_report(args: argparse.Namespace) -> int:
    try:
        drawn = write_report(args.dir, args.out, args.velocity, args.surface_tension, args.start_up)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    made = [name for name, data in drawn.items() if "skipped" not in data]
    print(f"report in {args.out}: {len(made)} of {len(drawn)} figures, summary.md")
    for name, data in drawn.items():
        if "skipped" in data:
            print(f"  skipped {name}: {data['skipped']}")
    return 0
