"""Studies on a real SLURM (issue 15): job scripts under sbatch, two sweeps at once, lost workers, MPI.

They need a SLURM that accepts jobs on this machine (`.ci/slurm-up` starts a one-node cluster;
`.ci/run` does so before the tests). Without one they skip, except under CI=true, where they fail.
Cases are the built-in test bed for 5 ms, a few seconds each.
"""

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

pytestmark = pytest.mark.slurm
JOB_TIMEOUT_S = 600  # a job's cases compile numba kernels where the cache is cold: minutes on a busy machine
WORKER_TIMEOUT_S = 10  # --worker-timeout of the lost-workers test
LOST_WITHIN_S = WORKER_TIMEOUT_S + 30  # polls every 5 s, then closes the cluster


def slurm_problem() -> str | None:
    if shutil.which("sbatch") is None:
        return "needs SLURM: sbatch is not on PATH (.ci/slurm-up starts a one-node cluster)"
    try:
        proc = subprocess.run(["sinfo", "-h", "-o", "%T"], capture_output=True, text=True, timeout=15)
    except subprocess.TimeoutExpired:
        return "needs a SLURM that answers: sinfo did not within 15 s (no slurmctld, or no slurm.conf)"
    if proc.returncode or not re.search(r"idle|mixed|allocated", proc.stdout):
        return f"needs a SLURM node that takes jobs; sinfo says: {(proc.stdout + proc.stderr).strip()}"
    return None


@pytest.fixture(scope="module")
def slurm():
    problem = slurm_problem()
    if problem and os.environ.get("CI") == "true":
        pytest.fail(f"CI=true and {problem}", pytrace=False)
    if problem:
        pytest.skip(problem)


@pytest.fixture
def env(tmp_path):
    """The tests' environment for commands and jobs: no user site file; the venv first on PATH."""
    bindir = Path(sys.executable).parent
    env = dict(os.environ, HOME=str(tmp_path / "home"), PATH=f"{bindir}:{os.environ['PATH']}")
    env.pop("FLUIDSWEEP_SITE", None)
    return env


def study(tmp_path, name, sweep='"run.seed" = [0, 1]', extra="", duration=0.005):
    path = tmp_path / f"{name}.toml"
    path.write_text(
        f'name = "{name}"\nscene = "test-bed"\n[set]\n"run.settle_time" = 0.005\n'
        f'"run.duration" = {duration}\n"output.snapshots" = false\n[sweep]\n{sweep}\n'
        f'[slurm]\ncores = 2\nmemory = "1GB"\nwalltime = "00:10:00"\n{extra}'
    )
    return path


def fluidsweep(env, cwd, *args, expect=0):
    proc = subprocess.run(
        [sys.executable, "-m", "fluidsweep.cli", *map(str, args)], cwd=cwd, env=env,
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == expect, proc.stdout + proc.stderr
    return proc


def sbatch_wait(env, cwd, *args) -> subprocess.Popen:
    return subprocess.Popen(["sbatch", "--wait", *map(str, args)], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def finished(proc: subprocess.Popen) -> tuple[int, str]:
    try:
        out, _ = proc.communicate(timeout=JOB_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail(f"sbatch --wait still waiting after {JOB_TIMEOUT_S} s")
    return proc.returncode, out


def job_log(folder: Path, sbatch_output: str) -> str:
    job = re.search(r"Submitted batch job (\d+)", sbatch_output).group(1)
    (log,) = folder.glob(f"*-{job}.log")
    return log.read_text()


def assert_quiet_success(log: str, out: Path):
    """The job's log holds the sweep's lines only; the scheduler took a free port, not Dask's 8786."""
    for noise in ("error", "Traceback", "CANCELLED", "forcing job termination", "CommClosedError"):
        assert noise not in log, log
    assert "0 failed" in log, log
    scheduler = next(out.glob("dask-*/scheduler.log")).read_text()
    assert re.search(r"Scheduler at: +tcp://[\d.]+:\d+", scheduler) and ":8786" not in scheduler


def probe_job(tmp_path) -> int:
    done = subprocess.run(["sbatch", "--parsable", "-o", "/dev/null", "--wrap", "true"], cwd=tmp_path,
                          capture_output=True, text=True, check=True)
    return int(done.stdout.split(";")[0])


def test_a_study_through_written_jobs_and_sbatch(slurm, tmp_path, env):
    """Relative --out and study, sbatch from another folder: the written paths are absolute. Then,
    with nothing left to run, --slurm submits nothing: probe jobs just before and after it have
    consecutive ids."""
    study(tmp_path, "one")
    fluidsweep(env, tmp_path, "sweep", "one.toml", "--out", "out", "--write-jobs", "jobs")
    (tmp_path / "elsewhere").mkdir()
    code, output = finished(sbatch_wait(env, tmp_path / "elsewhere", tmp_path / "jobs/sweep.sbatch"))
    log = job_log(tmp_path / "elsewhere", output)
    assert code == 0, log
    results = pd.read_parquet(tmp_path / "out/results.parquet")
    assert len(results) == 2 and results["status"].eq("ok").all()
    assert_quiet_success(log, tmp_path / "out")

    before = probe_job(tmp_path)
    proc = fluidsweep(env, tmp_path, "sweep", "one.toml", "--out", "out", "--slurm")
    assert "2 already done" in proc.stdout
    assert probe_job(tmp_path) == before + 1


def test_two_sweep_jobs_at_once_on_one_node(slurm, tmp_path, env):
    """Each scheduler takes a free port: the second job on the node does not collide with the first."""
    jobs = []
    for name in ("first", "second"):
        study(tmp_path, name, '"run.seed" = [0]')
        fluidsweep(env, tmp_path, "sweep", f"{name}.toml", "--out", name, "--write-jobs", f"jobs-{name}")
        jobs.append(sbatch_wait(env, tmp_path, f"jobs-{name}/sweep.sbatch"))
    for name, proc in zip(("first", "second"), jobs, strict=True):
        code, output = finished(proc)
        log = job_log(tmp_path, output)
        assert code == 0, log
        assert pd.read_parquet(tmp_path / name / "results.parquet")["status"].eq("ok").all()
        assert_quiet_success(log, tmp_path / name)


def test_a_scheduler_that_cannot_start_ends_the_job_at_once_with_its_cause(slurm, tmp_path, env):
    """A site setup that breaks `python`: the job ends in seconds with the scheduler's own error."""
    study(tmp_path, "broken")
    (tmp_path / "site.toml").write_text('setup = ["python() { echo no python here >&2; return 127; }"]\n')
    fluidsweep(env, tmp_path, "sweep", "broken.toml", "--write-jobs", "jobs", "--site", "site.toml")
    start = time.monotonic()
    code, output = finished(sbatch_wait(env, tmp_path, "jobs/sweep.sbatch"))
    log = job_log(tmp_path, output)
    assert code != 0 and time.monotonic() - start < 60, log
    assert "the Dask scheduler did not start" in log and "no python here" in log


def test_slurm_client_exits_when_its_worker_job_is_cancelled(slurm, tmp_path, env):
    """scancel of the only worker job mid-study: exit 3 with a message within LOST_WITHIN_S."""
    study(tmp_path, "lost", '"run.seed" = [0, 1, 2, 3]', duration=0.2)
    proc = subprocess.Popen(
        [sys.executable, "-m", "fluidsweep.cli", "sweep", "lost.toml", "--out", "out", "--slurm",
         "--cores", "1", "--worker-timeout", str(WORKER_TIMEOUT_S)],
        cwd=tmp_path, env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + JOB_TIMEOUT_S
        while not list(tmp_path.glob("out/cases/*/run.log")):  # a worker took a case
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.5)
        jobs = subprocess.run(["squeue", "-h", "-n", "fluidsweep-lost", "-o", "%i"],
                              capture_output=True, text=True).stdout.split()
        assert len(jobs) == 1, jobs
        subprocess.run(["scancel", jobs[0]], check=True)
        cancelled = time.monotonic()
        out, err = proc.communicate(timeout=LOST_WITHIN_S)
        took = time.monotonic() - cancelled
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 3, out + err
    assert f"worker jobs ({jobs[0]}) are gone" in err and "run the same command again" in err
    assert took < LOST_WITHIN_S
    print(f"--slurm exited {took:.1f} s after scancel (worker timeout {WORKER_TIMEOUT_S} s)")


@pytest.mark.parametrize(
    ("site", "ranks"),
    [(None, 2), ('mpiexec = "srun --mpi=pmi2 -n {ranks}"\n', 2)],
    ids=["default-launcher", "srun-pmi2"],
)
def test_a_two_rank_case_under_run_sbatch(slurm, tmp_path, env, site, ranks):
    """The pip mpich's ranks make one run under its own mpiexec and under srun with PMI2. (Plain
    `srun -n 2` starts two one-rank copies in one directory, which may or may not crash each other;
    the study's ranks check fails such a case: tests/sweep/test_site.py.)"""
    study(tmp_path, "mpi", '"run.seed" = [0]', "[execution]\nranks_per_case = 2\n")
    flags = []
    if site:
        (tmp_path / "site.toml").write_text(site)
        flags = ["--site", "site.toml"]
    fluidsweep(env, tmp_path, "sweep", "mpi.toml", "--write-jobs", "jobs", *flags)
    run = ["test-bed", tmp_path / "run", "--set", "run.settle_time=0.005", "--set", "run.duration=0.005"]
    code, output = finished(sbatch_wait(env, tmp_path, "jobs/run.sbatch", *run))
    log = job_log(tmp_path, output)
    assert code == 0, log
    summary = pd.read_json(tmp_path / "run/summary.json", typ="series")
    assert summary["status"] == "ok" and summary["ranks"] == ranks, log
