"""Studies without a cluster: study file, case identity, derived results, regime map, SLURM scripts."""

import argparse
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fluidsweep import numbers
from fluidsweep.analysis.derived import (
    bed_keys,
    first_cohesive_bracket,
    line_keys,
    measured_transition,
    mixing_relative_to_dry,
    umf_by_surface_tension,
)
from fluidsweep.analysis.umf import umf_from_series
from fluidsweep.scene import Scene, SceneError
from fluidsweep.sweep import cases as cs
from fluidsweep.sweep.cli import add_regime_map_parser, add_sweep_parser
from fluidsweep.sweep.regime import regime_map
from fluidsweep.sweep.results import case_numbers
from fluidsweep.sweep.slurm import cluster_options, render_run_job, render_sweep_job, slurm_memory
from fluidsweep.sweep.study import Study, StudyError

ROOT = Path(__file__).resolve().parents[2]
TINY = {"run.settle_time": 0.005, "run.duration": 0.005}


def study(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return Study.from_toml(path)


BASE = 'scene = "test-bed"\n[set]\n"run.duration" = 0.005\n'


def test_expansion_is_the_cartesian_product_with_set_beneath(tmp_path):
    s = study(tmp_path, BASE + '[sweep]\n"particles.friction" = [0.1, 0.2, 0.3]\nrun.seed = [0, 1]\n')
    cases = s.cases()
    assert [c.params for c in cases] == [
        {"particles.friction": f, "run.seed": seed} for f in (0.1, 0.2, 0.3) for seed in (0, 1)
    ]
    for c in cases:  # identity is the hash of the fully resolved scene, the same as `fluidsweep run` gives
        assert c.scene["run"]["duration"] == 0.005
        expected = Scene.from_toml("test-bed", {"run.duration": 0.005, **c.params})
        assert c.case_id == expected.hash()
        assert cs.case_dir(tmp_path, c.case_id) == tmp_path / "cases" / expected.hash()
    assert s.name == "s"  # the file's stem without a name key


def test_changing_one_value_changes_only_the_cases_it_touches(tmp_path):
    a = study(tmp_path, BASE + '[sweep]\n"particles.friction" = [0.1, 0.2]\nrun.seed = [0, 1]\n', "a.toml")
    b = study(tmp_path, BASE + '[sweep]\n"particles.friction" = [0.1, 0.5]\nrun.seed = [0, 1]\n', "b.toml")
    ids_a, ids_b = {c.case_id for c in a.cases()}, {c.case_id for c in b.cases()}
    assert len(ids_a & ids_b) == 2 and len(ids_b - ids_a) == 2


def test_variants_run_every_combination_once_per_variant_over_the_same_base(tmp_path):
    text = BASE + (
        '[sweep]\n"particles.friction" = [0.1, 0.2]\n'
        '[variants]\ndt-half = { "numerics.dt_safety" = 0.1 }\nsoft = { numerics.stiffness_scale = 0.01 }\n'
    )
    s = study(tmp_path, text)
    cases = s.cases()
    assert [c.params for c in cases] == [
        {"variant": v, "particles.friction": f} for v in ("base", "dt-half", "soft") for f in (0.1, 0.2)
    ]
    overrides = {
        "base": {}, "dt-half": {"numerics.dt_safety": 0.1}, "soft": {"numerics.stiffness_scale": 0.01}
    }
    for c in cases:  # each case is the [set], its variant's overrides and its swept values, nothing else
        swept = {k: v for k, v in c.params.items() if k != "variant"}
        given = {"run.duration": 0.005, **overrides[c.params["variant"]], **swept}
        expected = Scene.from_toml("test-bed", given)
        assert c.case_id == expected.hash()
    plain = study(tmp_path, BASE + '[sweep]\n"particles.friction" = [0.1, 0.2]\n', "plain.toml")
    base_ids = {c.case_id for c in cases if c.params["variant"] == "base"}
    assert base_ids == {c.case_id for c in plain.cases()}  # the base cases are the study without variants


def test_results_lines_and_dry_beds_are_per_variant():
    frame = pd.DataFrame(
        {"variant": ["base", "soft"], "liquid.surface_tension": [0.0, 0.0], "velocity": [1, 1]}
    )
    assert line_keys(frame) == ["variant", "velocity"]
    assert bed_keys(frame) == ["variant"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('scene = "test-bed"\n[sweeps]\n"run.seed" = [1]\n', "did you mean 'sweep'"),
        ('[sweep]\n"run.seed" = [1]\n', "scene is required"),
        ('scene = "no-such-bed"\n', "no built-in scene"),
        (BASE + '[sweep]\n"particles.frictoin" = [0.1]\n', "did you mean 'friction'"),
        (BASE + '[sweep]\n"particles.friction" = [0.1, -0.2]\n', "value -0.2"),
        (BASE + '[sweep]\n"particles.friction" = 0.1\n', "non-empty list"),
        (BASE + '[sweep]\n"run.duration" = [0.1]\n', "both [set] and [sweep]"),
        (BASE + '[sweep]\n"particles.friction" = [1, 1.0]\n', "same scene"),
        (BASE + '[sweep]\nmode = "bisect"\n', "sweep.mode"),
        (BASE + "[execution]\nretries = -1\n", "execution.retries"),
        (BASE + '[execution]\nmpiexec = "srun -n {ranks}"\n', "cannot run commands"),
        (BASE + '[slurm]\nsetup = ["module load x"]\n', "--trust-study-commands"),
        (BASE + '[sweep]\nmode = "adaptive"\n"run.seed" = [0]\n', "liquid.surface_tension"),
        ('scene = "test-bed"\n[set]\n"gas.inlet_velocity" = -1.0\n"run.duration" = 0.1\n',
         "gas.inlet_velocity"),
        ('scene = "test-bed"\nx = 1 +\n', "not valid TOML"),
        (BASE + '[variants]\nbase = { "run.seed" = 1 }\n', 'the name "base" is the [set] alone'),
        (BASE + '[variants]\nv = 0.1\n', "give a table of scene overrides"),
        (BASE + '[variants]\nv = { "numerics.dt_safetey" = 0.1 }\n', "[variants] v"),
        (BASE + '[variants]\nv = { "run.seed" = 0 }\n', "changes nothing"),
        (BASE + '[sweep]\n"run.seed" = [0, 1]\n[variants]\nv = { "run.seed" = 2 }\n', "swept in [sweep]"),
    ],
)
def test_study_errors_name_the_key_and_the_fix(tmp_path, text, message):
    with pytest.raises(StudyError, match=None) as err:
        study(tmp_path, text)
    assert message in str(err.value)
    assert isinstance(err.value, SceneError)  # the command exits 2 for it, without a traceback


def test_a_study_file_is_data_not_code(tmp_path):
    """A string that would run if evaluated is only ever a (bad) value."""
    marker = tmp_path / "ran"
    code = f"__import__('pathlib').Path({str(marker)!r}).touch()"
    with pytest.raises(StudyError, match="expected"):
        study(tmp_path, BASE + f'[sweep]\n"particles.friction" = ["{code}"]\n')
    assert not marker.exists()


def test_scene_path_is_relative_to_the_study_file(tmp_path):
    (tmp_path / "beds").mkdir()
    shutil.copy(ROOT / "fluidsweep/scenes/test-bed.toml", tmp_path / "beds/bed.toml")
    s = study(tmp_path, 'scene = "beds/bed.toml"\n[sweep]\n"run.seed" = [3]\n')
    assert s.cases()[0].scene["run"]["seed"] == 3 and s.cases()[0].scene.name == "test-bed"


def test_completeness_needs_an_ok_summary_of_the_same_scene(tmp_path):
    case = study(tmp_path, BASE + '[sweep]\n"run.seed" = [0]\n').cases()[0]
    directory = cs.prepare(tmp_path, case)
    assert not cs.is_complete(directory, case.case_id)  # nothing run yet
    for status, scene_hash, complete in [
        ("running", case.case_id, False),  # a killed run
        ("failed", case.case_id, False),
        ("ok", "0" * 16, False),  # another scene's run directory
        ("ok", case.case_id, True),
    ]:
        (directory / "summary.json").write_text(json.dumps({"status": status, "scene_hash": scene_hash}))
        assert cs.is_complete(directory, case.case_id) is complete
    (directory / "summary.json").write_text('{"status": "ok", ')  # half written
    assert not cs.is_complete(directory, case.case_id)


def test_task_command_runs_the_case_under_mpiexec_when_ranks_exceed_one(tmp_path):
    from fluidsweep.parallel.launcher import mpiexec_command

    plain = cs.Task("abc", str(tmp_path))
    assert plain.command()[-5:] == ["run", str(tmp_path / "scene.toml"), "--out", str(tmp_path), "--quiet"]
    mpi = cs.Task("abc", str(tmp_path), ranks=3, mpiexec="srun --exact -n {ranks}")
    assert mpi.command()[:4] == ["srun", "--exact", "-n", "3"] and mpi.command()[4:] == plain.command()
    default = cs.Task("abc", str(tmp_path), ranks=2)  # no site launcher: the one matching mpi4py
    assert default.command() == mpiexec_command(2) + plain.command()


@pytest.mark.parametrize(
    ("summary", "attempt", "status", "message"),
    [
        ({"status": "ok", "ranks": 2}, "timeout", "ok", None),  # timed out while exiting: still ok
        ({"status": "ok", "ranks": 2}, "failed", "ok", None),
        ({"status": "ok", "ranks": 1}, "ok", "failed", "ranks = 1, but ranks_per_case = 2"),
        ({"status": "running", "ranks": 2}, "ok", "failed", "without an ok summary"),
        ({"status": "running", "ranks": 2}, "timeout", "timeout", "timed out"),
        ({"status": "failed", "ranks": 2, "error": "NaN in u"}, "failed", "failed", "NaN in u"),
    ],
)
def test_the_run_directory_settles_a_case(tmp_path, summary, attempt, status, message):
    (tmp_path / "summary.json").write_text(json.dumps(summary | {"scene_hash": "abc"}))
    got, error = cs.settle(tmp_path, "abc", 2, attempt, "timed out" if attempt == "timeout" else "exit 1")
    assert got == status and (message is None and error is None or message in error)
    if "ranks = 1" in (error or ""):
        assert "srun --mpi=pmi2 -n {ranks}" in error  # the launcher fix for the pip mpich under SLURM
        assert not cs.is_complete(tmp_path, "abc", 2)  # so a rerun runs it again instead of skipping it


def test_case_numbers_follow_the_printed_equations():
    """Eq 4-8 and Bo_g written out here from PHYSICS.md 9, against the sweep's row (1e-12: round-off)."""
    scene = Scene.from_toml("test-bed").to_dict()
    scene["liquid"] = {"surface_tension": 0.01}
    scene["gas"] = {"inlet_velocity": 0.9, "density": 1.2, "viscosity": 1.8e-5}
    got = case_numbers(scene, voidage=0.45)
    R, rho, g, gamma, U, eps = 5e-4, 2600.0, 9.81, 0.01, 0.9, 0.45
    bond = 2 * math.pi * R * gamma / (4 / 3 * math.pi * R**3 * rho * g)
    ca = 12 * eps**3 * gamma / ((1 - eps) * U) / (300 * (1 - eps) * 1.8e-5 + 7 * 1.2 * U * R)
    height = 60 * 4 / 3 * math.pi * R**3 / ((1 - eps) * 0.010 * 0.001)
    co = bond * (height / R) ** 2 / (U**2 / (g * R))
    assert got["Bo_g"] == pytest.approx(bond, rel=1e-12)
    assert got["Ca_g"] == pytest.approx(ca, rel=1e-12)
    assert got["Co"] == pytest.approx(co, rel=1e-12)
    assert (got["eps"], got["velocity"], got["surface_tension"]) == (0.45, 0.9, 0.01)
    assert got["cohesive_predicted"] is (min(bond, co, ca) > 1)
    dry = case_numbers(Scene.from_toml("test-bed").to_dict())  # no [gas]: no velocity, no Ca_g
    assert dry["Bo_g"] == 0 and math.isnan(dry["Ca_g"]) and math.isnan(dry["velocity"])
    assert dry["cohesive_predicted"] is False  # Bo_g = 0 <= 1 decides


# --- derived results on synthetic tables ----------------------------------------------------------

CA_CRIT = 1.5  # the synthetic bed turns cohesive here


def synthetic_results(gammas=(0.0, 0.002, 0.005, 0.01, 0.02, 0.05), velocities=(0.6, 0.9, 1.2)):
    """A results table with Ca_g from eq 4-8; mixing rate k = U (dry), and 0.1 U once Ca_g >= CA_CRIT."""
    rows = []
    for u in velocities:
        for gamma in gammas:
            ca = numbers.capillary_number(0.4, gamma, numbers.GAS_VISCOSITY, numbers.GAS_DENSITY, u, 5e-4)
            rows.append(
                {
                    "case_id": f"u{u}-g{gamma}",
                    "liquid.surface_tension": gamma,
                    "gas.inlet_velocity": u,
                    "surface_tension": gamma,
                    "velocity": u,
                    "Ca_g": ca,
                    "cohesive_predicted": ca > 1 if gamma > 0 else False,
                    "u_mf_wen_yu": 0.5,
                    "gas_start_s": 0.1,
                    "mixing_rate_per_s": u * (0.1 if ca >= CA_CRIT else 1.0),
                    "status": "ok",
                }
            )
    return pd.DataFrame(rows)


def test_mixing_relative_to_dry_at_the_same_velocity():
    results = synthetic_results()
    results.loc[3, "status"] = "failed"
    rel = mixing_relative_to_dry(results)
    expected = np.where(results["Ca_g"] >= CA_CRIT, 0.1, 1.0)
    ok = results["status"] == "ok"
    np.testing.assert_allclose(rel[ok], expected[ok], rtol=1e-12)
    assert math.isnan(rel[3])


def test_measured_transition_brackets_the_synthetic_one():
    results = synthetic_results()
    found = measured_transition(results).set_index("velocity")
    for u, group in results.groupby("velocity"):
        ca = group["Ca_g"][group["surface_tension"] > 0]
        lo, hi = ca[ca < CA_CRIT].max(), ca[ca >= CA_CRIT].min()
        assert (found.loc[u, "Ca_g_lo"], found.loc[u, "Ca_g_hi"]) == (lo, hi)
        assert found.loc[u, "Ca_g_transition"] == pytest.approx(math.sqrt(lo * hi), rel=1e-12)
    assert first_cohesive_bracket([3, 1, 2], [True, False, False]) == (2, 3)
    assert first_cohesive_bracket([1, 2], [True, True]) == (None, 1)
    assert first_cohesive_bracket([1, 2], [False, False]) == (2, None)


def test_umf_per_surface_tension_and_its_change_from_dry():
    """Std of Delta P = sqrt(a^2 + k^2 max(0, u - u_mf)^2) with u_mf 0.63 dry and 0.819 wet (+30 %).

    White noise of that std, 400 samples per velocity (t shifted by the gas start). Each group's
    result must be analysis/umf.py's for that group's series alone, with the change from the dry
    u_mf within 3 of its propagated standard errors of +30 %.
    """
    rng = np.random.default_rng(7)
    velocities = np.linspace(0.3, 1.4, 12)
    rows, series = [], []
    for gamma, umf in ((0.0, 0.63), (0.01, 0.819)):
        for u in velocities:
            cid = f"g{gamma}-u{u:.3f}"
            rows.append(
                {"case_id": cid, "surface_tension": gamma, "velocity": u, "gas_start_s": 0.2, "status": "ok"}
            )
            std = math.hypot(5.0, 400.0 * max(0.0, u - umf))
            t = 0.2 + np.arange(400) * 1e-3
            series.append(
                pd.DataFrame(
                    {"case_id": cid, "t": t, "pressure_drop_pa": 900 + std * rng.standard_normal(400)}
                )
            )
    table = umf_by_surface_tension(pd.DataFrame(rows), pd.concat(series), start_up=0.0).set_index(
        "surface_tension"
    )
    assert list(table["u_mf_status"]) == ["located", "located"]
    long = pd.concat(series).merge(pd.DataFrame(rows), on="case_id")
    dry = umf_from_series(long[long["surface_tension"] == 0].assign(t=lambda f: f["t"] - 0.2), 0.0)
    wet = umf_from_series(
        long[long["surface_tension"] > 0].assign(t=lambda f: f["t"] - 0.2),
        0.0,
        dry["fluctuation"]["u_mf"],
        dry["fluctuation"]["uncertainty"],
    )
    for gamma, found in ((0.0, dry), (0.01, wet)):
        assert table.loc[gamma, "u_mf"] == found["fluctuation"]["u_mf"]
        np.testing.assert_equal(table.loc[gamma, "u_mf_classical"], found["classical"]["u_mf"])  # NaN too
    assert table.loc[0.01, "change_percent"] == wet["change_percent"]
    change, err = table.loc[0.01, "change_percent"], table.loc[0.01, "change_percent_err"]
    assert abs(change - 30.0) < 3 * err and err < 15.0
    assert table.loc[0.0, "change_percent"] == 0.0


def test_regime_map_plots_the_table(tmp_path):
    results = synthetic_results()
    out = tmp_path / "map.png"
    drawn = regime_map(results, out)
    assert out.stat().st_size > 10_000 and drawn["u_mf_dry"] == 0.5 and drawn["u_mf_dry_source"] == "Wen & Yu"
    wet = results[results["surface_tension"] > 0].set_index("case_id")
    rel = mixing_relative_to_dry(results).set_axis(results["case_id"])
    seen = []
    for label, points in drawn["points"].items():
        if label == "transition":
            continue
        ids = points["case_id"]
        seen += ids
        np.testing.assert_allclose(points["x"], wet.loc[ids, "velocity"] / 0.5, rtol=1e-12)
        np.testing.assert_allclose(points["y"], wet.loc[ids, "Ca_g"], rtol=1e-12)
        np.testing.assert_allclose(points["colour"], rel[ids], rtol=1e-12)
        assert (wet.loc[ids, "cohesive_predicted"] == (label.startswith("cohesive"))).all()
    assert sorted(seen) == sorted(wet.index)
    transition = measured_transition(results)
    np.testing.assert_allclose(drawn["points"]["transition"]["y"], transition["Ca_g_transition"], rtol=1e-12)
    np.testing.assert_allclose(drawn["points"]["transition"]["x"], transition["velocity"] / 0.5, rtol=1e-12)


def test_regime_map_command(tmp_path):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    add_regime_map_parser(sub)
    synthetic_results().to_parquet(tmp_path / "results.parquet")
    args = parser.parse_args(
        ["regime-map", str(tmp_path / "results.parquet"), "--out", str(tmp_path / "m.svg")]
    )
    assert args.func(args) == 0 and (tmp_path / "m.svg").read_text().startswith("<?xml")
    args = parser.parse_args(["regime-map", str(tmp_path / "none.parquet"), "--out", str(tmp_path / "m.png")])
    with pytest.raises(StudyError, match="no such results table"):
        args.func(args)
    dry = synthetic_results(gammas=(0.0,))
    dry.to_parquet(tmp_path / "dry.parquet")
    args = parser.parse_args(["regime-map", str(tmp_path / "dry.parquet"), "--out", str(tmp_path / "m.png")])
    with pytest.raises(StudyError, match="nothing to map"):
        args.func(args)


# --- SLURM ----------------------------------------------------------------------------------------

SLURM_STUDY = (
    BASE
    + """[sweep]
"run.seed" = [0, 1]
[execution]
ranks_per_case = 2
[slurm]
walltime = "00:30:00"
cores = 8
memory = "16GB"
jobs = 3
"""
)
SITE = """mpiexec = "srun --exact -n {ranks}"
setup = ["module load openmpi", "source $HOME/venv/bin/activate"]
[slurm]
queue = "short"
account = "proj42"
walltime = "02:00:00"
"""


def site_study(tmp_path, text=SLURM_STUDY, site=SITE, flags=None):
    """A study with a site file's commands and SLURM defaults applied, as `fluidsweep sweep` does."""
    from fluidsweep.sweep.cli import apply_site
    from fluidsweep.sweep.site import load_site

    s = study(tmp_path, text)
    (tmp_path / "site.toml").write_text(site)
    args = argparse.Namespace(**dict.fromkeys(("queue", "walltime", "cores", "memory", "jobs", "account")))
    vars(args).update(flags or {})
    apply_site(s, load_site(str(tmp_path / "site.toml")), args)
    return s


def test_job_scripts_render_the_study_options_and_parse(tmp_path):
    s = site_study(tmp_path)
    run_job, sweep_job = render_run_job(s), render_sweep_job(s, "/data/my study.toml", "/scratch/out")
    for name, text in (("run.sbatch", run_job), ("sweep.sbatch", sweep_job)):
        path = tmp_path / name
        path.write_text(text)
        done = subprocess.run(["bash", "-n", str(path)], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        for line in (
            "#SBATCH --partition=short",
            "#SBATCH --account=proj42",
            "#SBATCH --time=00:30:00",  # the study's walltime over the site's
            "#SBATCH --mem=15G",
            "module load openmpi",
        ):  # 16e9 B = 14.9 GiB, rounded up
            assert line in text.splitlines(), (name, line)
    assert "#SBATCH --ntasks=2" in run_job
    assert 'srun --exact -n "$SLURM_NTASKS" python -m fluidsweep.cli run "$scene"' in run_job
    for line in ("#SBATCH --nodes=3", "#SBATCH --ntasks-per-node=4", "#SBATCH --cpus-per-task=2"):
        assert line in sweep_job.splitlines()  # 8 cores / 2 ranks per case = 4 workers per node
    assert "study=${1:-'/data/my study.toml'}" in sweep_job
    assert '--scheduler "$scheduler"' in sweep_job


def test_checked_in_job_scripts_are_the_quick_study_rendered(tmp_path):
    """Rendered with a site file of one setup line, for sbatch from the repository's root."""
    quick = (ROOT / "studies/quick.toml").read_text()
    s = site_study(tmp_path, quick, 'setup = ["source .venv/bin/activate"]\n')
    s.commands["source"] = "~/.config/fluidsweep/site.toml"
    assert (ROOT / "slurm/run.sbatch").read_text() == render_run_job(s)
    assert (ROOT / "slurm/sweep.sbatch").read_text() == render_sweep_job(
        s, "studies/quick.toml", "runs/quick"
    )


def test_dask_jobqueue_job_header(tmp_path):
    pytest.importorskip("dask_jobqueue")
    from dask_jobqueue.slurm import SLURMJob

    s = site_study(tmp_path)
    options = cluster_options(s)
    # no dashboard unless asked for, and the HTTP server that Dask always starts on 127.0.0.1
    assert options["scheduler_options"] == {"dashboard_address": "127.0.0.1:0", "dashboard": False}
    assert cluster_options(s, "0.0.0.0:8787")["scheduler_options"]["dashboard_address"] == "0.0.0.0:8787"
    job = SLURMJob(
        scheduler="tcp://127.0.0.1:8786",
        name="w",
        **{k: v for k, v in options.items() if k != "scheduler_options"},
    )
    script = job.job_script().splitlines()
    for line in (
        "#SBATCH -J fluidsweep-s",
        "#SBATCH -p short",
        "#SBATCH -A proj42",
        "#SBATCH -t 00:30:00",
        "#SBATCH --cpus-per-task=8",
        f"#SBATCH --mem={slurm_memory('16GB')}",
        "module load openmpi",
    ):
        assert line in script, line
    worker = script[-1]
    assert "--nworkers 4" in worker and "--nthreads 1" in worker  # one process per 2-rank case


def test_slurm_flag_without_dask_jobqueue_is_a_clear_error(tmp_path, monkeypatch):
    import sys

    from fluidsweep.sweep.slurm import slurm_cluster

    monkeypatch.setitem(sys.modules, "dask_jobqueue", None)  # as if not installed
    with pytest.raises(StudyError, match=r"pip install 'fluidsweep\[slurm\]'"):
        slurm_cluster(site_study(tmp_path))


def test_sweep_command_writes_job_scripts_and_checks_flags(tmp_path, capsys, monkeypatch):
    parser = argparse.ArgumentParser()
    add_sweep_parser(parser.add_subparsers())
    path = tmp_path / "s.toml"
    path.write_text(SLURM_STUDY)
    (tmp_path / "site.toml").write_text(SITE)
    monkeypatch.chdir(tmp_path)
    args = parser.parse_args(
        ["sweep", "s.toml", "--out", "out", "--write-jobs", "jobs", "--queue", "long", "--site", "site.toml"]
    )
    assert args.func(args) == 0
    sweep_job = (tmp_path / "jobs/sweep.sbatch").read_text()
    assert "#SBATCH --partition=long" in sweep_job and "#SBATCH --account=proj42" in sweep_job
    assert f"study=${{1:-{tmp_path / 's.toml'}}}" in sweep_job  # absolute: sbatch may run elsewhere
    assert f"out=${{2:-{tmp_path / 'out'}}}" in sweep_job
    assert f"site={tmp_path / 'site.toml'}" in sweep_job and '--site "$site"' in sweep_job
    assert f"from {tmp_path / 'site.toml'}" in capsys.readouterr().out  # says which site file it used
    args = parser.parse_args(["sweep", str(path), "--write-jobs", str(tmp_path / "j"), "--walltime", "soon"])
    with pytest.raises(StudyError, match="slurm.walltime"):
        args.func(args)
    with pytest.raises(SystemExit):  # one place to run: --workers and --slurm exclude each other
        parser.parse_args(["sweep", str(path), "--workers", "2", "--slurm"])


def test_written_jobs_hold_the_site_commands_and_none_from_the_study(tmp_path, capsys):
    """The study names commands too: refused, and with trust they are printed before anything."""
    from fluidsweep.cli import main

    (tmp_path / "site.toml").write_text(SITE)
    (tmp_path / "s.toml").write_text(SLURM_STUDY)
    assert main(["sweep", str(tmp_path / "s.toml"), "--site", str(tmp_path / "site.toml"),
                 "--write-jobs", str(tmp_path / "jobs")]) == 0
    texts = {p.name: p.read_text() for p in (tmp_path / "jobs").iterdir()}
    for text in texts.values():
        assert "module load openmpi" in text and "source $HOME/venv/bin/activate" in text
    assert 'srun --exact -n "$SLURM_NTASKS" python -m fluidsweep.cli run' in texts["run.sbatch"]

    evil = SLURM_STUDY.replace("[slurm]", '[slurm]\nsetup = ["touch /tmp/owned"]').replace(
        "[execution]", '[execution]\nmpiexec = "env EVIL={ranks}"'
    )
    (tmp_path / "evil.toml").write_text(evil)
    capsys.readouterr()
    argv = ["sweep", str(tmp_path / "evil.toml"), "--site", str(tmp_path / "site.toml"),
            "--write-jobs", str(tmp_path / "evil-jobs")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "[execution] mpiexec and [slurm] setup" in err and "~/.config/fluidsweep/site.toml" in err
    assert 'mpiexec = "env EVIL={ranks}"' in err and 'setup = ["touch /tmp/owned"]' in err  # what to write
    assert not (tmp_path / "evil-jobs").exists()
    assert main([*argv, "--trust-study-commands"]) == 0
    printed = capsys.readouterr()
    assert "env EVIL={ranks}" in printed.err and "touch /tmp/owned" in printed.err
    assert "--trust-study-commands" in (tmp_path / "evil-jobs/sweep.sbatch").read_text()
