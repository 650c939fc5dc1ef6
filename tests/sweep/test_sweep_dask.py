"""Studies on a local Dask cluster of two worker processes: real `fluidsweep run` cases of ~1-3 s each."""

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from fluidsweep import numbers
from fluidsweep.scene import Scene
from fluidsweep.sweep import Study, local_client, run_study
from fluidsweep.sweep import cases as cs
from fluidsweep.sweep.results import METRICS

TINY = '[set]\n"run.settle_time" = 0.005\n"run.duration" = 0.005\n"output.snapshots" = false\n'


@pytest.fixture(scope="module")
def client():
    with local_client(2) as c:
        yield c


def write_study(tmp_path, sweep, extra="", name="s"):
    path = tmp_path / f"{name}.toml"
    path.write_text(f'name = "{name}"\nscene = "test-bed"\n' + TINY + "[sweep]\n" + sweep + extra)
    return Study.from_toml(path)


def mtimes(out):
    return {p.parent.name: p.stat().st_mtime_ns for p in Path(out).glob("cases/*/summary.json")}


# Runners injected into studies: module-level, so that worker processes import them by name.
# Real cases cost 2-8 s each on this shared machine, so the tests of the bookkeeping (retries,
# resuming, adaptive refinement) run this synthetic case instead, through the same Dask path.
FRICTION_AT_TRANSITION = {0: 0.1, 1: 0.25}  # synthetic transition per line (run.seed)


def synthetic_runner(task):
    """No simulation: an ok summary whose mixing rate drops tenfold above the line's transition."""
    scene = Scene.from_toml(Path(task.directory) / "scene.toml")
    friction, seed = scene["particles"]["friction"], scene["run"]["seed"]
    rate = 2.0 if friction < FRICTION_AT_TRANSITION.get(seed, 0.1) else 0.2
    summary = {"status": "ok", "scene_hash": scene.hash(), "ranks": 1, "mixing_rate_per_s": rate}
    summary["wall_time_s"] = 0.0
    (Path(task.directory) / "summary.json").write_text(json.dumps(summary))
    return {"status": cs.OK, "error": None, "attempt_wall_s": 0.0}


def flaky_runner(task):
    """Fails a case's first attempt (a marker file remembers it across processes), then succeeds."""
    marker = Path(task.directory) / "flaky-attempted"
    if not marker.exists():
        marker.touch()
        return {"status": cs.FAILED, "error": "injected failure", "attempt_wall_s": 0.0}
    return synthetic_runner(task)


def counting_runner(task):
    """Leaves a mark of having run the case."""
    (Path(task.directory) / "counted").touch()
    return synthetic_runner(task)


def test_two_by_two_study_then_nothing_then_only_what_changed(tmp_path, client):
    study = write_study(tmp_path, '"particles.friction" = [0.2, 0.4]\n"run.seed" = [0, 1]\n')
    out = tmp_path / "out"
    report = run_study(study, out, client)
    assert len(report.ran) == 4 and not report.skipped and not report.failed
    results = pd.read_parquet(out / "results.parquet")
    assert list(results["status"]) == ["ok"] * 4
    expected = {"case_id", "particles.friction", "run.seed", "surface_tension", "velocity", "eps"}
    expected |= {"Bo_g", "Co", "Ca_g", "cohesive_predicted", "wall_time_s", "case_dir", "log", "attempts"}
    assert expected | set(METRICS) <= set(results.columns)
    for row in results.itertuples():
        scene = Scene.from_toml(
            "test-bed", {**dict(study.fixed), "particles.friction": row[2], "run.seed": row[3]}
        )
        assert row.case_id == scene.hash() and row.case_dir == f"cases/{scene.hash()}"
        assert (out / row.log).is_file() and row.attempts == 1
    assert results["steps"].gt(0).all() and results["n_particles"].eq(60).all()
    assert results["eps"].eq(0.4).all() and results["Bo_g"].eq(0.0).all()  # dry: gamma = 0
    assert results["Ca_g"].isna().all() and results["velocity"].isna().all()  # no [gas] yet
    wen_yu = numbers.u_mf_wen_yu(5e-4, 2600.0, numbers.GAS_DENSITY, numbers.GAS_VISCOSITY)
    assert results["u_mf_wen_yu"].eq(wen_yu).all()
    series = pd.read_parquet(out / "timeseries.parquet")
    assert set(series["case_id"]) == set(results["case_id"])
    assert series.groupby("case_id").size().eq(3).all()  # t = 0, 0.005, 0.01
    before = mtimes(out)

    again = run_study(study, out, client)  # everything is complete: nothing runs
    assert again.ran == [] and len(again.skipped) == 4 and mtimes(out) == before
    assert pd.read_parquet(out / "results.parquet")["status"].eq("ok").all()

    changed = write_study(tmp_path, '"particles.friction" = [0.2, 0.5]\n"run.seed" = [0, 1]\n', name="s")
    third = run_study(changed, out, client, runner=counting_runner)
    new = {c.case_id for c in changed.cases() if c.params["particles.friction"] == 0.5}
    assert set(third.ran) == new and len(third.skipped) == 2
    assert {p.parent.name for p in out.glob("cases/*/counted")} == new
    assert all(mtimes(out)[k] == v for k, v in before.items())  # the untouched cases were not rerun


def test_failed_and_timed_out_cases_are_recorded_and_the_rest_complete(tmp_path, client):
    # E softened 1e8-fold: the pour's overlap passes 10 % within 30 steps and the run fails
    study = write_study(tmp_path, '"numerics.stiffness_scale" = [1e-3, 1e-8]\n', "[execution]\nretries = 0\n")
    out = tmp_path / "out"
    report = run_study(study, out, client)
    results = pd.read_parquet(out / "results.parquet").set_index("numerics.stiffness_scale")
    assert results.loc[1e-3, "status"] == "ok"
    bad = results.loc[1e-8]
    assert bad["status"] == "failed" and bad["attempts"] == 1
    assert "overlap of" in bad["error"]  # the run's RunFailed message, from its summary
    assert results.loc[1e-3, "n_particles"] == 60 and bad["n_particles"] == 60
    assert "overlap of" in (out / bad["log"]).read_text()
    assert report.failed == [bad["case_id"]]

    slow = write_study(tmp_path, '"run.seed" = [0]\n', "[execution]\nretries = 0\ntimeout_s = 0.05\n", "t")
    timed = run_study(slow, tmp_path / "slow", client)
    row = pd.read_parquet(tmp_path / "slow/results.parquet").iloc[0]
    assert row["status"] == "timeout" and "0.05 s" in row["error"] and timed.failed == [row["case_id"]]


def test_a_retried_case_succeeds(tmp_path, client):
    study = write_study(tmp_path, '"run.seed" = [0, 1]\n', "[execution]\nretries = 1\n")
    report = run_study(study, tmp_path / "out", client, runner=flaky_runner)
    results = pd.read_parquet(tmp_path / "out/results.parquet")
    assert list(results["status"]) == ["ok", "ok"] and list(results["attempts"]) == [2, 2]
    assert not report.failed
    no_retry = run_study(study, tmp_path / "again", client, runner=flaky_runner, retries=0)
    assert len(no_retry.failed) == 2
    assert set(pd.read_parquet(tmp_path / "again/results.parquet")["error"]) == {"injected failure"}


KILLABLE = """
import sys
from distributed import Client
from fluidsweep.sweep import Study, run_study
if __name__ == "__main__":  # one in-process worker thread: cases run one after another
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as client:
        run_study(Study.from_toml(sys.argv[1]), sys.argv[2], client)
"""


def test_a_killed_study_resumes_without_recomputing_finished_cases(tmp_path, client):
    study = write_study(tmp_path, '"run.seed" = [0, 1, 2]\n')
    out = tmp_path / "out"
    script = tmp_path / "study.py"
    script.write_text(textwrap.dedent(KILLABLE))
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path / "s.toml"), str(out)],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        done = set()
        deadline = time.monotonic() + 120
        while not done and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            try:
                table = pd.read_parquet(out / "results.parquet")
            except (FileNotFoundError, OSError):
                continue
            done = set(table.loc[table["status"] == "ok", "case_id"])
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the study, its cluster and its running case, all at once
        proc.wait()
    assert 1 <= len(done) < 3, "the study should be killed part-way"
    before = {k: v for k, v in mtimes(out).items() if k in done}
    report = run_study(study, out, client, runner=counting_runner)
    counted = {p.parent.name for p in out.glob("cases/*/counted")}
    assert (
        set(report.skipped) == done
        and counted == set(report.ran) == {c.case_id for c in study.cases()} - done
    )
    assert pd.read_parquet(out / "results.parquet")["status"].eq("ok").all()
    assert all(mtimes(out)[k] == v for k, v in before.items())


def test_adaptive_mode_brackets_a_synthetic_transition_to_its_tolerance(tmp_path, client):
    tolerance = 0.05
    study = write_study(
        tmp_path,
        '"particles.friction" = [0.01, 1.0]\n"run.seed" = [0, 1]\n'
        f'mode = "adaptive"\nrefine = "particles.friction"\ntolerance = {tolerance}\n',
    )
    report = run_study(study, tmp_path / "out", client, runner=synthetic_runner)
    lines = {line["run.seed"]: line for line in report.extra["transitions"]}
    for seed, friction in FRICTION_AT_TRANSITION.items():
        line = lines[seed]
        assert line["status"] == "bracketed", line["message"]
        assert line["lo"] < friction <= line["hi"] and line["hi"] / line["lo"] - 1 <= tolerance
        # bisection in log scale from [0.01, 1]: the ratio 100 halves in log each step
        assert line["refinements"] == math.ceil(math.log2(math.log(100) / math.log(1 + tolerance)))
    saved = pd.read_parquet(tmp_path / "out/transitions.parquet").set_index("run.seed")
    assert (saved["method"] == "adaptive").all() and (saved["status"] == "bracketed").all()
    assert all((saved.loc[s, "lo"], saved.loc[s, "hi"]) == (lines[s]["lo"], lines[s]["hi"]) for s in lines)
    results = pd.read_parquet(tmp_path / "out/results.parquet")
    assert results["status"].eq("ok").all() and len(results) == sum(line["cases"] for line in lines.values())
    again = run_study(study, tmp_path / "out", client, runner=synthetic_runner)  # same bisection, all done
    assert again.ran == [] and len(again.skipped) == len(results)


def test_without_the_dashboard_dask_listens_on_localhost_only_and_serves_nothing(client):
    """distributed always opens an HTTP listener: here on 127.0.0.1, and the scheduler's has no pages."""
    import urllib.error
    import urllib.request

    scheduler = client.cluster.scheduler
    assert scheduler.http_server.address == "127.0.0.1"
    for path in ("health", "status", "api/v1"):
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(f"http://127.0.0.1:{scheduler.http_server.port}/{path}", timeout=10)
        assert err.value.code == 404
    workers = client.run(lambda dask_worker: dask_worker.http_server.address)
    assert set(workers.values()) == {"127.0.0.1"}
