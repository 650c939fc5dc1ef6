"""`fluidsweep report DIR --out FOLDER`: the thesis' figures 4.3 to 4.9 from a study, and summary.md.

The figures are drawn by analysis/figures/ (one module per figure or pair; each returns the data it
plotted); this module reads the study directory through io/, assembles them, and writes summary.md.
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

import math
from pathlib import Path

import numpy as np
import pandas as pd

from fluidsweep.analysis.derived import mixing_table, umf_lines, umf_numbers
from fluidsweep.analysis.figures.common import (
    at_value,
    gamma_label,
    ok_cases,
    one_per,
    velocity_label,
)
from fluidsweep.analysis.figures.mixing import mixing_rate_vs_capillary
from fluidsweep.analysis.figures.pressure import pressure_drop_traces, pressure_std_vs_velocity
from fluidsweep.analysis.figures.segregation import segregation_by_surface_tension, segregation_by_velocity
from fluidsweep.analysis.figures.snapshots import bed_snapshots
from fluidsweep.analysis.figures.umf import umf_change_vs_capillary
from fluidsweep.errors import MissingData, ReportError
from fluidsweep.io.readers import read_scene, read_table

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
UMF_SHOWN = ("surface_tension", "n_velocities", "window_start_s", "u_mf", "u_mf_err", "u_mf_status",
             "u_mf_classical", "u_mf_classical_err", "change_percent", "change_percent_err", "eps",
             "eps_source", "Ca_g_at_umf")


def umf_table(results: pd.DataFrame, timeseries: pd.DataFrame, root, start_up: float | None = None):
    """The study's u_mf per surface tension: its umf.parquet, or with `start_up` (a window other than
    the cases' own) `analysis.derived.umf_lines` recomputed from the time series. One row per surface
    tension: the first line's where other swept keys (a seed) repeat it. Ca_g_at_umf is eq 4-8 at U = that
    u_mf, on the eps the study used (`eps_source`)."""
    path = Path(root) / "umf.parquet"
    table = read_table(path) if start_up is None else None
    if table is None:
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
    path = Path(root) / case["case_dir"]
    try:
        return read_scene(path)
    except (FileNotFoundError, ValueError) as exc:  # ValueError: tomllib.TOMLDecodeError
        raise MissingData(f"{path / 'scene.toml'}: cannot read the case's scene ({exc})") from None


def load_tables(root) -> tuple[pd.DataFrame, pd.DataFrame]:
    """results.parquet and timeseries.parquet of a study directory (ReportError when it has none)."""
    root = Path(root)
    if not root.is_dir():
        raise ReportError(f"{root}: no such study directory; give the --out DIR of a fluidsweep sweep")
    path = root / "results.parquet"
    if not path.is_file():
        raise ReportError(f"{path}: no results table; run `fluidsweep sweep STUDY --out {root}` first")
    results = read_table(path)
    missing = {"case_id", "status", "surface_tension", "velocity", "gas_start_s", "case_dir"} - set(results)
    if missing:
        raise ReportError(f"{path} lacks the columns {sorted(missing)}: not a fluidsweep results table")
    timeseries = read_table(root / "timeseries.parquet")
    if timeseries is None:
        timeseries = pd.DataFrame({"case_id": [], "t": []})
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
    mixing = read_table(root / "mixing.parquet")
    (out / "summary.md").write_text(
        summary_markdown(root, results, drawn, umf, umf_note, start_up, source, mixing)
    )
    return drawn


def _needs(table, note, make):
    if table is None:
        raise MissingData(note)
    return make(table)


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

    `mixing`: the study's mixing.parquet (`analysis.derived.mixing_table`, computed here when None)."""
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
