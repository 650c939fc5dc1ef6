"""The study's aggregate tables (umf, mixing, transitions parquet) and Ca_g on the measured dry bed.

A synthetic 3 x 6 study (surface tension x gas velocity, test-bed with [gas]) runs through
`run_study` on an in-process Dask client; only the case runner is synthetic. It writes each case's
summary.json and timeseries.parquet as the engine does: the mixing fit of analysis/mixing.py on an
intensity series with a known rate, the pressure-drop statistics over the run's window, and a bed
void fraction that is known below and above u_mf.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import t as student_t

from fluidsweep import numbers
from fluidsweep.analysis.mixing import RANDOM_INTENSITY, fit_mixing_rate, mixing_progress, mixing_time
from fluidsweep.io.files import write_parquet
from fluidsweep.scene import Scene
from fluidsweep.sweep import cases as cs
from fluidsweep.sweep.execute import run_study
from fluidsweep.sweep.study import Study
from fluidsweep.sweep.studyrun import StudyRun
from fluidsweep.sweep.tables import TABLES

GAMMAS = (0.0, 1e-3, 1e-2)
VELOCITIES = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
SETTLE, STARTUP, DT_OUT, N_RUN = 0.02, 0.05, 1e-3, 200
UMF = {0.0: 0.35, 1e-3: 0.35, 1e-2: 0.455}  # m/s: +30 % at the largest gamma
FAILS = {(1e-3, u) for u in (0.2, 0.3, 0.4, 0.6)}  # gamma 1e-3 keeps two velocities: too few for u_mf
COHESIVE_SLOWDOWN = 8.0  # the rate at gamma 1e-2 is the dry one over this
NOISE_I, R = 0.003, 5e-4
T_5 = student_t.ppf(1 - 0.5e-3, 5)  # 6.87


def eps_bed(gamma: float, u: float) -> float:
    """The bed's void fraction: 0.44 + 0.01 U in the fixed bed (U < u_mf), 0.5 fluidised."""
    return 0.44 + 0.01 * u if u < UMF[gamma] else 0.5


def rate(gamma: float, u: float) -> float:
    return 30.0 * u / (COHESIVE_SLOWDOWN if gamma >= 1e-2 else 1.0)


def runner(task):
    """A synthetic run: I(t) = I_r + (0.5 - I_r) exp(-k t) plus white noise, Delta p white noise of
    std sqrt(5^2 + 400^2 max(0, U - u_mf)^2) Pa; seeded by the case, so a rerun writes the same."""
    directory = Path(task.directory)
    scene = Scene.from_toml(directory / "scene.toml")
    gamma, u = scene["liquid"]["surface_tension"], scene["gas"]["inlet_velocity"]
    if (gamma, u) in FAILS:
        return {"status": cs.FAILED, "error": "injected failure", "attempt_wall_s": 0.0}
    rng = np.random.default_rng(int(scene.hash()[:8], 16))
    t = SETTLE + DT_OUT * np.arange(N_RUN)
    k = rate(gamma, u)
    intensity = RANDOM_INTENSITY + (0.5 - RANDOM_INTENSITY) * np.exp(-k * (t - SETTLE))
    intensity += NOISE_I * rng.standard_normal(N_RUN)
    std = math.hypot(5.0, 400.0 * max(0.0, u - UMF[gamma]))
    dp = 900.0 * min(1.0, u / UMF[gamma]) + std * rng.standard_normal(N_RUN)
    write_parquet(
        directory / "timeseries.parquet",
        pd.DataFrame({"t": t, "segregation_intensity": intensity, "pressure_drop_pa": dp}),
    )
    fit = fit_mixing_rate(t, intensity)
    window = dp[t >= SETTLE + STARTUP - 1e-12]
    summary = {
        "status": "ok",
        "scene_hash": scene.hash(),
        "ranks": 1,
        "wall_time_s": 1.0,
        "n_particles": 60,
        "pressure_drop_mean_pa": float(window.mean()),
        "pressure_drop_std_pa": float(window.std(ddof=1)),
        "mixing_rate_per_s": fit["mixing_rate_per_s"],
        "mixing_rate_stderr": fit["mixing_rate_stderr"],
        "mixing_fit_status": fit["status"],
        "segregation_intensity_random": RANDOM_INTENSITY,
        "segregation_intensity_first": float(intensity[0]),
        "segregation_intensity_last": float(intensity[-1]),
        "mixing_time_s": mixing_time(t, intensity, RANDOM_INTENSITY),
        "mixing_progress": mixing_progress(intensity),
        "bed_void_fraction": eps_bed(gamma, u),
    }
    (directory / "summary.json").write_text(json.dumps(summary, allow_nan=True))
    return {"status": cs.OK, "error": None, "attempt_wall_s": 0.0}


@pytest.fixture(scope="module")
def client():
    from distributed import Client

    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as c:
        yield c


def make_study(tmp_path) -> Study:
    return Study.from_dict(
        {
            "name": "tables-test",
            "scene": "test-bed",
            "set": {
                "run.settle_time": SETTLE,
                "run.duration": DT_OUT * N_RUN,
                "run.output_interval": DT_OUT,
                "gas.startup_time": STARTUP,
            },
            "sweep": {"liquid.surface_tension": list(GAMMAS), "gas.inlet_velocity": list(VELOCITIES)},
            "execution": {"retries": 0},
        }
    )


def read(out: Path) -> dict[str, pd.DataFrame]:
    return {name: pd.read_parquet(out / f"{name}.parquet") for name in TABLES}


def raw(out: Path) -> dict[str, bytes]:
    return {name: (out / f"{name}.parquet").read_bytes() for name in ("umf", "mixing", "transitions")}


@pytest.fixture(scope="module")
def finished(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    report = run_study(make_study(out), out, client, runner=runner)
    return out, report, read(out)


def test_umf_table_has_the_known_hinges_and_a_row_for_the_short_line(finished):
    """u_mf within 3 of its standard errors of the synthetic one (white noise, 150 samples a
    velocity; 3 sigma fails a correct locator in < 0.3 % of seeds), the change from dry within 3 of
    its propagated error of +30 %; the line with two ok velocities has a row saying why."""
    _, _, tables = finished
    umf = tables["umf"].set_index("surface_tension")
    assert list(umf.index) == list(GAMMAS)  # every line, none missing
    for gamma in (0.0, 1e-2):
        row = umf.loc[gamma]
        assert row["u_mf_status"] == "located", row["message"]
        assert abs(row["u_mf"] - UMF[gamma]) < 3 * row["u_mf_err"]
        assert row["n_velocities"] == 6 and row["cases_ok"] == 6 and row["window_start_s"] == STARTUP
        assert row["window_samples"] == N_RUN - round(STARTUP / DT_OUT)
    top = umf.loc[1e-2]
    assert abs(top["change_percent"] - 30.0) < 3 * top["change_percent_err"]
    assert umf.loc[0.0, "change_percent"] == 0.0
    short = umf.loc[1e-3]
    assert short["u_mf_status"] == "not_enough_data" and short["n_velocities"] == 2
    assert "2 velocities given" in short["message"] and short["cases"] == 6 and short["cases_ok"] == 2
    assert math.isnan(short["u_mf"]) and math.isnan(short["change_percent"])
    assert (umf["liquid.surface_tension"] == umf.index).all()  # the line's swept value, dotted name


def test_results_use_the_measured_dry_bed(finished):
    """eps = mean bed void fraction of the dry cases at U <= the dry u_mf (0.2 and 0.3 m/s:
    0.442 and 0.443); Ca_g and Ca_g_interstitial written out from eq 4-8 (PHYSICS.md 9) at it."""
    _, _, tables = finished
    results, umf = tables["results"], tables["umf"].set_index("surface_tension")
    eps = (0.442 + 0.443) / 2
    assert results["eps_source"].eq("dry_measured").all()
    np.testing.assert_allclose(results["eps"], eps, rtol=1e-12)
    np.testing.assert_allclose(results["eps_dry_measured"], eps, rtol=1e-12)
    assert results["eps_dry_measured_err"].iloc[0] == pytest.approx(
        0.0005, rel=1e-9
    )  # sd 0.001 / sqrt 2, over sqrt 2
    assert (results["u_mf_dry_measured"] == umf.loc[0.0, "u_mf"]).all()
    assert (results["u_mf_dry_measured_err"] == umf.loc[0.0, "u_mf_err"]).all()
    mu, rho = numbers.GAS_VISCOSITY, numbers.GAS_DENSITY

    def eq_4_8(gamma, slip):
        return 12 * eps**3 * gamma / ((1 - eps) * slip) / (300 * (1 - eps) * mu + 7 * rho * slip * R)

    for row in results.itertuples():
        assert row.Ca_g == pytest.approx(eq_4_8(row.surface_tension, row.velocity), rel=1e-12, abs=0)
        assert row.Ca_g_interstitial == pytest.approx(
            eq_4_8(row.surface_tension, row.velocity / eps), rel=1e-12, abs=0
        )
    wet = umf.loc[1e-2]
    assert wet["eps"] == pytest.approx(eps, rel=1e-12) and wet["eps_source"] == "dry_measured"
    assert wet["Ca_g_at_umf"] == pytest.approx(eq_4_8(1e-2, wet["u_mf"]), rel=1e-12)


def test_mixing_table_has_the_known_rates_and_their_ratio_to_dry(finished):
    """Fitted k within T_5 stated errors of the synthetic k: the error is a batch-means estimate with
    5 degrees of freedom (analysis/mixing.py), so deviation / error follows Student's t_5, whose
    two-sided 1e-3 quantile is T_5. rel = k / k_dry with the error propagated from both rates."""
    _, _, tables = finished
    mixing = tables["mixing"]
    assert len(mixing) == 18 and (mixing["status"] == "failed").sum() == len(FAILS)
    ok = mixing[mixing["status"] == "ok"].set_index(["surface_tension", "velocity"])
    for (gamma, u), row in ok.iterrows():
        assert row["mixing_fit_status"] == "ok"
        assert abs(row["mixing_rate_per_s"] - rate(gamma, u)) < T_5 * row["mixing_rate_stderr"]
        dry = ok.loc[(0.0, u)]
        expected = row["mixing_rate_per_s"] / dry["mixing_rate_per_s"]
        assert row["mixing_rate_rel_dry"] == pytest.approx(expected, rel=1e-12)
        err = expected * math.hypot(
            row["mixing_rate_stderr"] / row["mixing_rate_per_s"],
            dry["mixing_rate_stderr"] / dry["mixing_rate_per_s"],
        )
        assert row["mixing_rate_rel_dry_err"] == (pytest.approx(err, rel=1e-12) if gamma else 0.0)
        assert row["cohesive_measured"] == (gamma >= 1e-2)  # 1/8 of dry, threshold 0.5
        assert row["u_mf_dry_source"] == "measured"
        assert row["velocity_over_u_mf_dry"] == pytest.approx(u / row["u_mf_dry"], rel=1e-12)
        t90 = math.log(10.0) / rate(gamma, u)  # 90 % of the way to I_r
        if t90 < 0.8 * DT_OUT * N_RUN:
            assert row["mixing_time_s"] == pytest.approx(t90, rel=0.2)  # noise 0.003 at the crossing
        elif t90 > 1.2 * DT_OUT * N_RUN:
            assert math.isnan(row["mixing_time_s"])
    failed = mixing[mixing["status"] == "failed"]
    assert failed["mixing_rate_per_s"].isna().all() and failed["cohesive_measured"].isna().all()


def test_transitions_table_brackets_the_cohesive_gamma(finished):
    _, report, tables = finished
    transitions = tables["transitions"].set_index("velocity")
    results = tables["results"].set_index(["surface_tension", "velocity"])
    assert list(transitions.index) == list(VELOCITIES)
    for u, line in transitions.iterrows():
        assert line["method"] == "grid" and line["cases"] == 3
        if (1e-3, u) in FAILS:  # no ok non-cohesive wet case below 1e-2
            assert line["status"] == "not_bracketed" and math.isnan(line["lo"]) and line["hi"] == 1e-2
            continue
        assert line["status"] == "bracketed" and (line["lo"], line["hi"]) == (1e-3, 1e-2)
        assert line["Ca_g_lo"] == results.loc[(1e-3, u), "Ca_g"]
        assert line["Ca_g_hi"] == results.loc[(1e-2, u), "Ca_g"]
        assert line["Ca_g_transition"] == pytest.approx(
            math.sqrt(line["Ca_g_lo"] * line["Ca_g_hi"]), rel=1e-12
        )


def test_rerunning_a_finished_study_leaves_the_tables_byte_identical(finished, client):
    out, _, _ = finished
    before = raw(out)
    again = run_study(make_study(out), out, client, runner=runner)
    failed = {
        c.case_id
        for c in make_study(out).cases()
        if (c.params["liquid.surface_tension"], c.params["gas.inlet_velocity"]) in FAILS
    }
    assert set(again.ran) == failed and len(again.skipped) == 18 - len(FAILS)  # the failed rerun, fail again
    assert raw(out) == before


def test_a_study_killed_between_cases_keeps_tables_of_its_finished_cases(finished, client, tmp_path):
    """Stop after 7 cases (the generator abandoned: what a kill between cases leaves), then resume:
    the interim tables count exactly the finished cases; the resumed ones equal the uninterrupted."""
    study = make_study(tmp_path)
    run = StudyRun(study, tmp_path, client, runner)
    for case in study.cases():
        run.add(case)
    done = {}
    for case, record in run.completed():
        done[case.case_id] = record["status"]
        if len(done) == 7:
            break
    tables = read(tmp_path)
    results = tables["results"].set_index("case_id")
    finished_ok = {cid for cid, s in done.items() if s == "ok"}
    assert set(results.index[results["status"] == "ok"]) == finished_ok
    mixing = tables["mixing"].set_index("case_id")
    assert set(mixing.index[mixing["mixing_rate_per_s"].notna()]) <= finished_ok
    assert (mixing.loc[sorted(set(mixing.index) - set(done)), "status"] == "pending").all()
    umf = tables["umf"].set_index("surface_tension")
    for gamma in GAMMAS:
        ids = results.index[results["surface_tension"] == gamma]
        assert umf.loc[gamma, "cases_ok"] == len(finished_ok & set(ids))
    transitions = tables["transitions"]
    assert transitions["cases_ok"].sum() == len(finished_ok)
    run_study(study, tmp_path, client, runner=runner)
    out, _, _ = finished
    assert raw(tmp_path) == raw(out)


def test_a_study_with_variants_has_one_umf_line_and_dry_bed_per_variant(client, tmp_path):
    """[variants] (sweep.study): the dry and the gamma 1e-2 lines once per variant, each variant's
    u_mf located on its own cases (the synthetic runner ignores the seed, so both variants have the
    known hinges) and its change from its own dry line (+30 %, as above)."""
    data = {
        "name": "variants-test",
        "scene": "test-bed",
        "set": {"run.settle_time": SETTLE, "run.duration": DT_OUT * N_RUN, "run.output_interval": DT_OUT,
                "gas.startup_time": STARTUP},
        "sweep": {"liquid.surface_tension": [0.0, 1e-2], "gas.inlet_velocity": list(VELOCITIES)},
        "variants": {"seed-1": {"run.seed": 1}},
        "execution": {"retries": 0},
    }
    run_study(Study.from_dict(data), tmp_path, client, runner=runner)
    tables = read(tmp_path)
    assert sorted(tables["results"]["variant"].value_counts().items()) == [("base", 12), ("seed-1", 12)]
    umf = tables["umf"].set_index(["variant", "surface_tension"]).sort_index()
    assert list(umf.index) == [(v, g) for v in ("base", "seed-1") for g in (0.0, 1e-2)]
    for (variant, gamma), row in umf.iterrows():
        assert row["u_mf_status"] == "located", (variant, row["message"])
        assert abs(row["u_mf"] - UMF[gamma]) < 3 * row["u_mf_err"]
        assert row["cases_ok"] == 6
    for variant in ("base", "seed-1"):
        top = umf.loc[(variant, 1e-2)]
        assert abs(top["change_percent"] - 30.0) < 3 * top["change_percent_err"]
    assert set(tables["mixing"]["variant"]) == {"base", "seed-1"}
