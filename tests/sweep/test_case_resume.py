"""A study case that was interrupted restarts from its own checkpoint (issue 13 item 5).

The case is test-bed (60 soft spheres) poured for 40 ms and run for 160 ms more without gas,
outputs every 10 ms (a checkpoint at each). Its `fluidsweep run` subprocess is SIGKILLed once its
checkpoint is past 50 ms; the next attempt (`Task.command`) resumes from that checkpoint and ends
bit for bit where the uninterrupted run ends, listing the time it resumed from. A directory whose
summary names another scene hash starts afresh.
"""

import json
import os
import shutil
import signal
import subprocess
import time

import h5py
import numpy as np
import pandas as pd
import pytest

from fluidsweep import Scene, run
from fluidsweep.io.checkpoint import read_checkpoint
from fluidsweep.sweep import cases as cs
from fluidsweep.sweep.study import Case

SCENE = {"run.settle_time": 0.04, "run.duration": 0.16, "run.output_interval": 0.01,
         "output.snapshots": False}
KILL_AFTER_S = 0.05  # simulated time of the checkpoint after which the run is killed


def checkpoint_time(directory) -> float:
    try:
        with h5py.File(directory / "checkpoint.h5", "r") as h5:
            return float(h5.attrs["time"])
    except (OSError, KeyError):  # not written yet
        return -1.0


def same_end(a, b):
    sa, _ = read_checkpoint(a / "checkpoint.h5")
    sb, _ = read_checkpoint(b / "checkpoint.h5")
    for name, array in sa.arrays().items():
        if name != "x_build":  # a resume rebuilds the lists once; x_build never enters a force
            assert np.array_equal(array, sb.arrays()[name]), name
    assert (sa.step, sa.time) == (sb.step, sb.time)
    pd.testing.assert_frame_equal(pd.read_parquet(a / "timeseries.parquet"),
                                  pd.read_parquet(b / "timeseries.parquet"), check_exact=True)


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """(case directory of the killed attempt, its task, the uninterrupted run's directory)."""
    base = tmp_path_factory.mktemp("case_resume")
    case = Case({}, Scene.from_toml("test-bed", SCENE))
    full = run(case.scene, base / "full", quiet=True).path
    directory = cs.prepare(base / "study", case)
    task = cs.Task(case.case_id, str(directory))
    assert "--resume" not in task.command()  # nothing to resume yet
    proc = subprocess.Popen(task.command(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while checkpoint_time(directory) < KILL_AFTER_S and proc.poll() is None:
        assert time.monotonic() < deadline, "the case wrote no checkpoint past 50 ms in 120 s"
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    return directory, task, full


def test_killed_case_resumes_from_its_checkpoint_and_ends_as_the_uninterrupted_run(killed):
    directory, task, full = killed
    work = directory.parent / "resumed"
    shutil.copytree(directory, work)
    task = cs.Task(task.case_id, str(work))
    summary = json.loads((work / "summary.json").read_text())
    assert summary["status"] == "running"  # what a SIGKILL leaves
    t_killed = checkpoint_time(work)
    assert KILL_AFTER_S <= t_killed < 0.2
    command = task.command()
    assert command[command.index("run") + 1:] == ["--resume", str(work), "--quiet"]
    outcome = cs.run_subprocess(task)
    assert outcome["status"] == cs.OK, outcome
    done = json.loads((work / "summary.json").read_text())
    assert done["status"] == "ok" and done["resumed_from_s"] == [t_killed]
    assert cs.is_complete(work, task.case_id)
    same_end(work, full)


def test_a_checkpoint_of_another_scene_hash_starts_afresh(killed):
    directory, task, full = killed
    work = directory.parent / "changed"
    shutil.copytree(directory, work)
    summary = json.loads((work / "summary.json").read_text())
    summary["scene_hash"] = "0" * 16  # an attempt of a scene that has since changed
    (work / "summary.json").write_text(json.dumps(summary))
    task = cs.Task(task.case_id, str(work))
    assert "--resume" not in task.command()
    assert cs.run_subprocess(task)["status"] == cs.OK
    done = json.loads((work / "summary.json").read_text())
    assert done["status"] == "ok" and done["resumed_from_s"] == []
    same_end(work, full)


def test_a_complete_case_is_not_run_again(killed):
    """A task run a second time (Dask recomputes a result lost with its worker) keeps the finished
    case as it is: its summary, time series and checkpoint untouched, no subprocess started."""
    directory, task, full = killed
    work = directory.parent / "complete"
    shutil.copytree(full, work)
    task = cs.Task(task.case_id, str(work))
    assert cs.is_complete(work, task.case_id)
    before = {name: (work / name).read_bytes() for name in ("summary.json", "timeseries.parquet",
                                                            "checkpoint.h5")}
    outcome = cs.run_subprocess(task)
    assert outcome["status"] == cs.OK and outcome["returncode"] == 0
    assert {name: (work / name).read_bytes() for name in before} == before
    assert (work / "run.log").read_text().endswith("complete already, not run again\n")

