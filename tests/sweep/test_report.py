"""`fluidsweep report`: every figure drawn from a generated study, and the data drawn equals the tables.

The study directory is made the way a sweep makes it: cases from a real `Study` (test-bed with
[gas] and [liquid]), each case directory written by `cases.prepare`, the tables by
`tables.write_tables` (as the sweep writes them after every case), snapshots by the run's
`SnapshotWriter`. Only the runs are
synthetic: their time series follow known laws, and the summaries are computed from those series
as the engine computes them (mixing fit of analysis/mixing.py, pressure-drop window statistics).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fluidsweep import numbers
from fluidsweep.analysis.derived import umf_by_surface_tension
from fluidsweep.analysis.mixing import RANDOM_INTENSITY, fit_mixing_rate
from fluidsweep.analysis.report import FIGURES, write_report
from fluidsweep.cli import main
from fluidsweep.io.files import write_json, write_parquet
from fluidsweep.io.snapshots import SnapshotWriter
from fluidsweep.sweep import cases as cs
from fluidsweep.sweep.study import Study
from fluidsweep.sweep.tables import write_tables

GAMMAS = (0.0, 1e-3, 1e-2)
VELOCITIES = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
SETTLE, STARTUP, DT_OUT, N_RUN = 0.02, 0.05, 1e-3, 200  # s, s, s, output rows after the gas start
UMF_DRY, UMF_CHANGE_TOP = 0.35, 30.0  # m/s; % change of u_mf at the largest gamma (linear in gamma)
FAILED = (1e-3, 0.3)  # (gamma, U) of the case that failed
UNRESOLVED = (1e-2, 0.3)  # (gamma, U) of a case whose fit is taken as unresolved (rate NaN)
SNAPSHOT_TIMES = (0.0, 0.01, 0.02, 0.07, 0.12, 0.17, 0.22)
N_PARTICLES, RADIUS, WIDTH = 40, 5e-4, 0.01
BED_EPS = 0.42  # every case's bed void fraction: the measured dry eps_mf of Ca_g


def true_umf(gamma: float) -> float:
    return UMF_DRY * (1.0 + UMF_CHANGE_TOP / 100.0 * gamma / max(GAMMAS))


def synthetic_series(gamma: float, u: float, ca: float, rng) -> pd.DataFrame:
    """Settling rows (NaN segregation and pressure), then I(t) = 0.11 + 0.37 exp(-k t) with
    k = 40 U / (1 + Ca_g^2), and Delta p white noise of std sqrt(5^2 + 400^2 max(0, U - u_mf)^2) Pa
    around a mean that rises to the bed weight (900 Pa) at u_mf."""
    t_settle = np.arange(0.0, SETTLE - 1e-12, 0.005)
    t_run = SETTLE + DT_OUT * np.arange(N_RUN)
    umf = true_umf(gamma)
    rate = 40.0 * u / (1.0 + ca**2)
    intensity = 0.11 + 0.37 * np.exp(-rate * (t_run - SETTLE)) + 0.004 * rng.standard_normal(N_RUN)
    std = math.hypot(5.0, 400.0 * max(0.0, u - umf))
    dp = 900.0 * min(1.0, u / umf) + std * rng.standard_normal(N_RUN)
    n_settle, nan = t_settle.size, np.full(t_settle.size, np.nan)
    t = np.concatenate([t_settle, t_run])
    return pd.DataFrame(
        {
            "t": t,
            "step": np.arange(t.size) * 100,
            "phase": ["settle"] * n_settle + ["run"] * N_RUN,
            "kinetic_energy_j": np.full(t.size, 1e-7),
            "n_contacts": np.full(t.size, 90),
            "max_overlap_ratio": np.full(t.size, 0.01),
            "segregation_intensity": np.concatenate([nan, intensity]),
            "n_bridges": np.full(t.size, 30 if gamma > 0 else 0),
            "pressure_drop_pa": np.concatenate([nan, dp]),
            "gas_iterations": np.full(t.size, 5),
        }
    )


def summary_of(case_id: str, series: pd.DataFrame) -> dict:
    """The summary metrics the engine derives from its time series (engine._mixing_summary and
    engine._pressure_summary): the fit over the rows from the gas start, std with ddof = 1 over
    t >= t_gas + startup_time."""
    main = series[series["t"] >= SETTLE - 1e-12]
    fit = fit_mixing_rate(main["t"], main["segregation_intensity"])
    window = series.loc[series["t"] >= SETTLE + STARTUP - 1e-12, "pressure_drop_pa"].to_numpy()
    return {
        "status": "ok",
        "scene_hash": case_id,
        "n_particles": 60,
        "ranks": 1,
        "dem_dt": 1e-6,
        "steps": 22000,
        "simulated_time_s": SETTLE + DT_OUT * N_RUN,
        "particle_steps_per_s": 1e6,
        "wall_time_s": 3.0,
        "pressure_drop_mean_pa": float(window.mean()),
        "pressure_drop_std_pa": float(window.std(ddof=1)),
        "mixing_rate_per_s": fit["mixing_rate_per_s"],
        "mixing_rate_stderr": fit["mixing_rate_stderr"],
        "mixing_fit_status": fit["status"],
        "segregation_intensity_fit_initial": fit["intensity_fit_initial"],
        "segregation_intensity_fit_asymptote": fit["intensity_fit_asymptote"],
        "segregation_intensity_random": RANDOM_INTENSITY,
        "bed_void_fraction": BED_EPS,
        "max_overlap_ratio": 0.01,
    }


def write_snapshots(directory, rng) -> None:
    """Random beds at SNAPSHOT_TIMES, coloured by side at the gas start (as the engine does)."""
    frames = [
        np.column_stack(
            [
                rng.uniform(RADIUS, WIDTH - RADIUS, N_PARTICLES),
                rng.uniform(RADIUS, 0.008, N_PARTICLES),
                np.full(N_PARTICLES, 5e-4),
            ]
        )
        for _ in SNAPSHOT_TIMES
    ]
    ids = np.arange(N_PARTICLES)
    color = (frames[SNAPSHOT_TIMES.index(SETTLE)][:, 0] >= 0.5 * WIDTH).astype(np.int8)
    writer = SnapshotWriter(directory / "snapshots.h5", ids, np.full(N_PARTICLES, RADIUS), color)
    zero = np.zeros((N_PARTICLES, 3))
    for t, x in zip(SNAPSHOT_TIMES, frames, strict=True):
        writer.append(t, ids, color, x, zero, zero)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A 4 x 6 study of surface tension and gas velocity, one case failed; snapshots at U = 0.7."""
    root = tmp_path_factory.mktemp("study")
    definition = Study.from_dict(
        {
            "name": "report-test",
            "scene": "test-bed",
            "set": {
                "run.settle_time": SETTLE,
                "run.duration": DT_OUT * N_RUN,
                "run.output_interval": DT_OUT,
                "gas.startup_time": STARTUP,
            },
            "sweep": {"liquid.surface_tension": list(GAMMAS), "gas.inlet_velocity": list(VELOCITIES)},
        }
    )
    rng = np.random.default_rng(11)
    cases, records, series = {}, {}, {}
    for case in definition.cases():
        cid, directory = case.case_id, cs.prepare(root, case)
        gamma, u = case.params["liquid.surface_tension"], case.params["gas.inlet_velocity"]
        record = {
            "status": "ok",
            "error": None,
            "attempts": 1,
            "wall_time_s": 3.0,
            "log": f"cases/{cid}/run.log",
            "case_dir": f"cases/{cid}",
        }
        if (gamma, u) == FAILED:
            record |= {"status": "failed", "error": "exit code 1: run failed: overlap above 10 %"}
            summary = None
        else:  # the synthetic rate law's Ca_g, at the eps the study measures (BED_EPS)
            ca = numbers.capillary_number(
                BED_EPS, gamma, numbers.GAS_VISCOSITY, numbers.GAS_DENSITY, u, RADIUS
            )
            series[cid] = synthetic_series(gamma, u, ca, rng)
            summary = summary_of(cid, series[cid])
            if (gamma, u) == UNRESOLVED:
                summary |= {"mixing_rate_per_s": math.nan, "mixing_rate_stderr": math.nan,
                            "mixing_fit_status": "unresolved"}
            write_json(directory / "summary.json", summary)
            if u == max(VELOCITIES):
                write_snapshots(directory, rng)
        cases[cid], records[cid] = case, record | {"summary": summary}
    write_tables(root, cases, records, series, definition.options)
    return root


@pytest.fixture(scope="module")
def report(study, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    drawn = write_report(study, out)
    results = pd.read_parquet(study / "results.parquet")
    return out, drawn, results, pd.read_parquet(study / "timeseries.parquet")


@pytest.fixture(scope="module")
def derived_umf(report):
    """umf_by_surface_tension on the study's finite pressure-drop samples, indexed by gamma."""
    _, _, results, timeseries = report
    finite = timeseries[timeseries["pressure_drop_pa"].notna()]
    return umf_by_surface_tension(results, finite, STARTUP).set_index("surface_tension")


def series_of(timeseries, results, case_id, column):
    """What the figures must show for one case: its finite samples, t measured from its gas start."""
    gas_start = results.set_index("case_id").loc[case_id, "gas_start_s"]
    rows = timeseries[(timeseries["case_id"] == case_id) & timeseries[column].notna()]
    return rows["t"].to_numpy() - gas_start, rows[column].to_numpy()


def case_at(results, gamma, u):
    row = results[(results["surface_tension"] == gamma) & (results["velocity"] == u)]
    assert len(row) == 1
    return row.iloc[0]


def test_every_figure_is_written_as_png_and_svg_with_units(report):
    out, drawn, _, _ = report
    assert set(drawn) == set(FIGURES)
    for name, data in drawn.items():
        assert "skipped" not in data, (name, data.get("skipped"))
        assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert "<svg" in (out / f"{name}.svg").read_text()
        for axis in ("xlabel", "ylabel"):
            assert "[" in data[axis] and data[axis].endswith("]"), (name, data[axis])


def test_segregation_figures_plot_the_time_series(report):
    _, drawn, results, timeseries = report
    by_velocity = drawn["fig4_4_segregation_by_velocity"]
    assert by_velocity["surface_tension"] == 0.0  # dry by default
    expected = [case_at(results, 0.0, u)["case_id"] for u in VELOCITIES]
    by_surface_tension = drawn["fig4_5_segregation_by_surface_tension"]
    assert by_surface_tension["velocity"] == max(VELOCITIES)  # every gamma there, the highest U
    assert [line["case_id"] for line in by_velocity["lines"]] == expected
    assert [line["case_id"] for line in by_surface_tension["lines"]] == [
        case_at(results, g, max(VELOCITIES))["case_id"] for g in GAMMAS
    ]
    for line in by_velocity["lines"] + by_surface_tension["lines"]:
        t, intensity = series_of(timeseries, results, line["case_id"], "segregation_intensity")
        assert t.size == N_RUN
        np.testing.assert_array_equal(line["t"], t)  # the same floats: no arithmetic but t - t_gas
        np.testing.assert_array_equal(line["intensity"], intensity)
        case = results.set_index("case_id").loc[line["case_id"]]
        if math.isfinite(case["mixing_rate_per_s"]):
            # the dashed fit starts at I_0 and decays at k: I_0 exactly at t_0 (exp(0) = 1), and
            # (I - I_inf) / (I_0 - I_inf) = exp(-k (t - t_0)) to rounding (1e-9 relative)
            fit = line["fit"]
            i0, i_inf = case["segregation_intensity_fit_initial"], case["segregation_intensity_fit_asymptote"]
            assert fit["intensity"][0] == pytest.approx(i0, rel=1e-12)
            ratio = (fit["intensity"] - i_inf) / (i0 - i_inf)
            np.testing.assert_allclose(ratio, np.exp(-case["mixing_rate_per_s"] * fit["t"]), rtol=1e-9)
        else:
            assert "fit" not in line


def test_mixing_rate_figure_plots_every_wet_case_with_a_rate(report):
    _, drawn, results, _ = report
    data = drawn["fig4_6_mixing_rate_vs_capillary"]
    ok = results[results["status"] == "ok"]
    wet = ok[ok["surface_tension"] > 0]
    plotted = {cid for s in data["series"] for cid in s["case_id"]}
    assert plotted == set(wet.loc[wet["mixing_rate_per_s"].notna(), "case_id"])
    assert set(data["omitted"]) == set(wet.loc[wet["mixing_rate_per_s"].isna(), "case_id"])
    assert data["omitted"] == [case_at(results, *UNRESOLVED)["case_id"]]  # the note's path
    for s in data["series"]:
        table = results.set_index("case_id").loc[s["case_id"]]
        assert (table["velocity"] == s["velocity"]).all()
        np.testing.assert_array_equal(s["Ca_g"], table["Ca_g"])
        np.testing.assert_array_equal(s["mixing_rate"], table["mixing_rate_per_s"])
        assert np.all(np.diff(s["Ca_g"]) > 0)
        assert data["dry"][s["velocity"]] == case_at(results, 0.0, s["velocity"])["mixing_rate_per_s"]


def test_pressure_figures_plot_the_series_and_the_table(report, derived_umf):
    _, drawn, results, timeseries = report
    traces = drawn["fig4_7_pressure_drop"]
    assert [tr["velocity"] for tr in traces["traces"]] == list(VELOCITIES)
    for tr in traces["traces"]:
        assert tr["case_id"] == case_at(results, 0.0, tr["velocity"])["case_id"]
        t, dp = series_of(timeseries, results, tr["case_id"], "pressure_drop_pa")
        np.testing.assert_array_equal(tr["t"], t)
        np.testing.assert_array_equal(tr["pressure_drop"], dp)
    np.testing.assert_array_equal(traces["inset"]["velocity"], VELOCITIES)
    np.testing.assert_array_equal(
        traces["inset"]["mean"], [case_at(results, 0.0, u)["pressure_drop_mean_pa"] for u in VELOCITIES]
    )
    assert "[m/s]" in traces["inset"]["xlabel"] and "[Pa]" in traces["inset"]["ylabel"]

    umf = derived_umf
    spread = drawn["fig4_8_pressure_std"]["series"]
    assert [s["surface_tension"] for s in spread] == list(GAMMAS)
    for s in spread:
        ok = results[(results["status"] == "ok") & (results["surface_tension"] == s["surface_tension"])]
        ok = ok.sort_values("velocity")
        assert s["case_id"] == ok["case_id"].to_list()
        np.testing.assert_array_equal(s["velocity"], ok["velocity"])
        np.testing.assert_array_equal(s["std"], ok["pressure_drop_std_pa"])
        assert s["u_mf"] == umf.loc[s["surface_tension"], "u_mf"]


def test_umf_change_figure_plots_the_derived_table(report, derived_umf, study):
    """Points: derived.umf_by_surface_tension's change against eq 4-8 at U = u_mf; and the largest
    gamma's change is the synthetic +30 % within 3 of its propagated standard errors (the fixed
    noise seed makes this deterministic; 3 sigma, so a correct pipeline fails for < 0.3 % of seeds)."""
    out, drawn, _, _ = report
    wet = derived_umf[derived_umf.index > 0]
    assert (wet["u_mf_status"] == "located").all()
    data = drawn["fig4_9_umf_change"]
    gammas = data["surface_tension"]
    np.testing.assert_array_equal(data["change_percent"], wet.loc[gammas, "change_percent"])
    umf_table = pd.read_parquet(study / "umf.parquet")
    assert (umf_table["eps_source"] == "dry_measured").all()  # the dry series measures eps_mf
    expected_ca = [
        numbers.capillary_number(
            BED_EPS, g, numbers.GAS_VISCOSITY, numbers.GAS_DENSITY, wet.loc[g, "u_mf"], RADIUS
        )
        for g in gammas
    ]
    np.testing.assert_allclose(data["Ca_g"], expected_ca, rtol=1e-12)  # same formula, same inputs
    top = wet.loc[max(GAMMAS)]
    assert abs(top["change_percent"] - UMF_CHANGE_TOP) < 3 * top["change_percent_err"]
    summary = (out / "summary.md").read_text()
    assert f"{top['u_mf']:.4g}" in summary and f"{top['change_percent']:.4g}" in summary


def test_snapshot_figure_shows_dry_and_wettest_beds_after_the_gas_start(report, study):
    import h5py

    _, drawn, results, _ = report
    data = drawn["fig4_3_bed_snapshots"]
    u = max(VELOCITIES)
    assert data["cases"] == [case_at(results, 0.0, u)["case_id"], case_at(results, max(GAMMAS), u)["case_id"]]
    panels = data["panels"]
    assert len(panels) == 8
    after = [t - SETTLE for t in SNAPSHOT_TIMES if t >= SETTLE]
    for panel in panels:
        with h5py.File(study / "cases" / panel["case_id"] / "snapshots.h5", "r") as h5:
            x = h5["particles/position"][panel["frame"]]
            color = h5["particles/color"][...]
            t = h5["time"][panel["frame"]] - SETTLE
        assert panel["time"] == t and t >= -1e-12
        for side in (0, 1):
            np.testing.assert_array_equal(panel[f"colour{side}"], 1e3 * x[color == side, :2])  # mm
    # four times evenly from the gas start to the last frame: 0, 0.067, 0.133, 0.2 s -> the nearest frames
    assert [p["time"] for p in panels[:4]] == pytest.approx(
        [after[0], after[1], after[3], after[4]], abs=1e-12
    )


def test_summary_lists_the_tables_and_the_failed_case(report):
    out, _, results, _ = report
    summary = (out / "summary.md").read_text()
    for title in FIGURES.values():
        assert f"## {title}" in summary
    failed = results[results["status"] == "failed"]
    assert len(failed) == 1 and f"| {failed['case_id'].iloc[0]} | failed |" in summary
    for _, case in results[results["status"] == "ok"].iterrows():
        assert case["case_id"] in summary


def test_a_dry_study_skips_the_wet_figures_with_a_note(study, tmp_path, capsys):
    root = tmp_path / "dry-study"
    root.mkdir()
    results = pd.read_parquet(study / "results.parquet")
    write_parquet(root / "results.parquet", results[results["surface_tension"] == 0])
    write_parquet(root / "timeseries.parquet", pd.read_parquet(study / "timeseries.parquet"))
    (root / "cases").symlink_to(study / "cases")
    out = tmp_path / "figures"
    assert main(["report", str(root), "--out", str(out)]) == 0
    summary = (out / "summary.md").read_text()
    skipped = {
        "fig4_3_bed_snapshots",
        "fig4_5_segregation_by_surface_tension",
        "fig4_6_mixing_rate_vs_capillary",
        "fig4_9_umf_change",
    }
    for name, title in FIGURES.items():
        section = summary.split(f"## {title}")[1].split("##")[0]
        assert ("Skipped:" in section) == (name in skipped), name
        assert (out / f"{name}.png").exists() == (name not in skipped)
    assert capsys.readouterr().out.count("skipped") == len(skipped)


def test_bad_input_exits_2_with_a_clear_message(study, tmp_path, capsys):
    assert main(["report", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    assert "no such study directory" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no results table" in capsys.readouterr().err
    assert main(["report", str(study), "--out", str(tmp_path / "o"), "--velocity", "0.45"]) == 2
    assert "--velocity 0.45: no ok case" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert main(["report", str(study), "--out", str(tmp_path / "file")]) == 2
    assert "a file, not a folder" in capsys.readouterr().err
