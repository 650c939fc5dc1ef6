"""SLURM: job scripts rendered from a study's options and its site's commands; the dask-jobqueue cluster.

Two scripts (the files in the repository's `slurm/` folder are these, rendered for studies/quick.toml):
- `run.sbatch`: one simulation on ranks_per_case MPI ranks, `sbatch run.sbatch SCENE OUT [--set k=v ...]`.
- `sweep.sbatch`: a whole study inside one allocation: a Dask scheduler on the batch node, one
  single-threaded worker per task started with srun, and `fluidsweep sweep --scheduler FILE`.
`--slurm` instead lets dask-jobqueue submit worker jobs from where `fluidsweep sweep` runs.
"""

from __future__ import annotations

import math
import shlex
import subprocess
import sys
from pathlib import Path

from dask.utils import parse_bytes

from fluidsweep.errors import StudyError
from fluidsweep.sweep.execute import quiet_dask_exports
from fluidsweep.sweep.study import Study

TRUSTED = "the study file (--trust-study-commands)"  # commands["source"] of a trusted study


def slurm_memory(text: str) -> str:
    """SLURM's --mem value for a Dask memory string, rounded up as dask-jobqueue does ("8GB" -> "8G")."""
    try:
        n = parse_bytes(text)
    except ValueError:
        raise StudyError(f'slurm.memory = {text!r}: expected an amount like "8GB" or "500MB"') from None
    for unit, size in (("G", 1024**3), ("M", 1024**2)):
        if n >= size:
            return f"{math.ceil(n / size)}{unit}"
    return f"{math.ceil(n / 1024)}K"


def cores_per_job(study: Study) -> int:
    """Cores of one job: [slurm] cores, or 4 cases' worth (4 x ranks_per_case)."""
    ranks = study.options["execution"]["ranks_per_case"]
    cores = study.options["slurm"]["cores"] or 4 * ranks
    if cores % ranks:
        raise StudyError(
            f"slurm.cores = {cores} is not a multiple of execution.ranks_per_case = {ranks}; "
            "make each job hold whole cases"
        )
    return cores


def setup_lines(study: Study) -> list[str]:
    """The set-up lines of every job: the site's `setup`, else this Python's environment on PATH."""
    if study.commands["setup"]:
        return [f"# Set-up from {study.commands.get('source', 'the site file')}:", *study.commands["setup"]]
    bindir = shlex.quote(str(Path(sys.executable).parent))
    return [
        "# No setup lines in a site file: the Python environment that wrote this script.",
        f'export PATH={bindir}:"$PATH"',
    ]


def _header(study: Study, job_name: str, lines: list[str]) -> list[str]:
    s = study.options["slurm"]
    out = ["#!/bin/bash", f"#SBATCH --job-name={job_name}"]
    if s["queue"]:
        out.append(f"#SBATCH --partition={s['queue']}")
    if s["account"]:
        out.append(f"#SBATCH --account={s['account']}")
    out += [f"#SBATCH {line}" for line in lines]
    out += [f"#SBATCH --mem={slurm_memory(s['memory'])}", f"#SBATCH --time={s['walltime']}"]
    out += [f"#SBATCH --output={job_name}-%j.log", "", "set -euo pipefail"]
    return out + setup_lines(study)


def launcher(study: Study, ranks: str) -> str:
    """The MPI launcher line's start: the site's `mpiexec`, else the one matching this mpi4py."""
    if study.commands["mpiexec"]:
        return study.commands["mpiexec"].format(ranks=ranks)
    from fluidsweep.parallel.launcher import LauncherError, find_mpiexec

    try:
        return f"{shlex.join(find_mpiexec())} -n {ranks}"
    except LauncherError as exc:
        raise StudyError(f"ranks_per_case > 1 needs an MPI launcher: {exc}; or set mpiexec in a site file") \
            from None


def render_run_job(study: Study) -> str:
    """The job script of one simulation on ranks_per_case ranks, under the site's MPI launcher."""
    ranks = study.options["execution"]["ranks_per_case"]
    usage = "usage: sbatch run.sbatch SCENE OUT [--set table.key=value ...]"
    lines = _header(study, "fluidsweep-run", [f"--ntasks={ranks}", "--cpus-per-task=1"])
    lines += ["", f'scene="${{1:?{usage}}}"', f'out="${{2:?{usage}}}"', "shift 2"]
    run = 'python -m fluidsweep.cli run "$scene" --out "$out" --quiet "$@"'
    if ranks > 1:
        lines.append("# One slab per rank, started by the site's mpiexec (or the one matching mpi4py).")
        run = launcher(study, '"$SLURM_NTASKS"') + " " + run
    return "\n".join(lines + [run]) + "\n"


def render_sweep_job(study: Study, study_path: str, out: str, site: str | None = None) -> str:
    """The job script of a Dask sweep inside one allocation of [slurm] jobs nodes.

    The scheduler listens on a free port (its address goes to the scheduler file); its and the
    workers' HTTP servers listen on 127.0.0.1 with no dashboard. Dask's logs go to
    OUT/dask-JOBID/, so the job's log holds only the sweep's own lines; a scheduler that dies at
    start-up ends the job at once with its log's tail. At the end the sweep shuts the cluster down,
    so the workers' step ends by itself.
    """
    s, ranks = study.options["slurm"], study.options["execution"]["ranks_per_case"]
    workers = cores_per_job(study) // ranks
    directives = [f"--nodes={s['jobs']}", f"--ntasks-per-node={workers}", f"--cpus-per-task={ranks}"]
    sweep_flags = ' --site "$site"' if site else ""
    if study.commands.get("source") == TRUSTED:
        sweep_flags += " --trust-study-commands"
    lines = _header(study, f"fluidsweep-{study.name}", directives)
    lines += [
        "",
        f"study=${{1:-{shlex.quote(study_path)}}}",
        f"out=${{2:-{shlex.quote(out)}}}",
        *([f"site={shlex.quote(site)}"] if site else []),
        'logs="$out/dask-$SLURM_JOB_ID"',
        'mkdir -p "$logs"',
        'scheduler="$logs/scheduler.json"',
        "export DASK_DISTRIBUTED__SCHEDULER__HTTP__ROUTES='[]'  # no HTTP routes without the dashboard",
        "# Dask's housekeeping slowed (fluidsweep.sweep.execute.QUIET_DASK): its wake-ups cost the cases",
        *quiet_dask_exports(),
        'python -m distributed.cli.dask_scheduler --scheduler-file "$scheduler" --port 0 \\',
        '    --no-dashboard --dashboard-address 127.0.0.1:0 >"$logs/scheduler.log" 2>&1 &',
        "scheduler_pid=$!",
        "started=$SECONDS",
        'until [ -s "$scheduler" ]; do',
        '    if ! kill -0 "$scheduler_pid" 2>/dev/null || (( SECONDS - started > 120 )); then',
        '        echo "error: the Dask scheduler did not start; the end of $logs/scheduler.log:" >&2',
        '        tail -n 20 "$logs/scheduler.log" >&2',
        '        kill "$scheduler_pid" 2>/dev/null || true',
        "        exit 1",
        "    fi",
        "    sleep 0.5",
        "done",
        "# One single-threaded worker per task; each runs its cases as subprocesses (mpiexec if ranks > 1).",
        'srun --overlap python -m distributed.cli.dask_worker --scheduler-file "$scheduler" \\',
        '    --nthreads 1 --nworkers 1 --no-dashboard --dashboard-address 127.0.0.1:0 \\',
        '    >"$logs/workers.log" 2>&1 &',
        "workers_pid=$!",
        "status=0",
        f'python -m fluidsweep.cli sweep "$study" --out "$out" --scheduler "$scheduler"{sweep_flags} \\',
        "    --shutdown-cluster || status=$?",
        "# The scheduler and workers are shut down by the sweep; wait for them, or end them on failure.",
        'if [ "$status" -ne 0 ]; then kill "$workers_pid" "$scheduler_pid" 2>/dev/null || true; fi',
        'wait "$workers_pid" "$scheduler_pid" 2>/dev/null || true',
        'exit "$status"',
    ]
    return "\n".join(lines) + "\n"


def cluster_options(study: Study, dashboard: str | None = None) -> dict:
    """Keyword arguments of dask_jobqueue.SLURMCluster: one process per case, one thread each.

    dashboard: the dashboard's address (None: no dashboard, and the scheduler's HTTP server on
    127.0.0.1 with no routes; the workers' HTTP servers always on their node's 127.0.0.1).
    """
    s, ranks = study.options["slurm"], study.options["execution"]["ranks_per_case"]
    cores = cores_per_job(study)
    return {
        "queue": s["queue"],
        "account": s["account"],
        "walltime": s["walltime"],
        "cores": cores // ranks,  # Dask's "cores" are threads: one per worker, one case at a time
        "processes": cores // ranks,
        "job_cpu": cores,  # the cores SLURM gives the job (--cpus-per-task): ranks_per_case per worker
        "memory": s["memory"],
        "job_name": f"fluidsweep-{study.name}",
        "job_script_prologue": setup_lines(study) + quiet_dask_exports(),
        "worker_extra_args": ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"],
        "scheduler_options": {"dashboard_address": dashboard or "127.0.0.1:0", "dashboard": bool(dashboard)},
    }


def slurm_cluster(study: Study, dashboard: str | None = None):
    """A dask-jobqueue SLURMCluster scaled to [slurm] jobs worker jobs (import only when asked for)."""
    try:
        from dask_jobqueue import SLURMCluster
    except ImportError:
        raise StudyError(
            "--slurm needs dask-jobqueue: pip install 'fluidsweep[slurm]' (or pip install dask-jobqueue)"
        ) from None
    import dask

    routes = {} if dashboard else {"distributed.scheduler.http.routes": []}
    with dask.config.set(routes):
        cluster = SLURMCluster(**cluster_options(study, dashboard))
    cluster.scale(jobs=study.options["slurm"]["jobs"])
    return cluster


def job_ids(cluster) -> list[str]:
    """The SLURM job ids of a SLURMCluster's worker jobs (submitted so far)."""
    return [job.job_id for job in cluster.workers.values() if getattr(job, "job_id", None)]


def jobs_alive(ids: list[str]) -> bool:
    """True while any of these jobs is pending or running (squeue; unknown ids are ended jobs)."""
    if not ids:
        return False
    states = "PENDING,RUNNING,CONFIGURING,COMPLETING,SUSPENDED,REQUEUED,RESIZING"
    proc = subprocess.run(
        ["squeue", "-h", "-o", "%i", "-t", states, "-j", ",".join(ids)], capture_output=True, text=True
    )
    if proc.returncode and "Invalid job id" not in proc.stderr:
        return True  # squeue itself failed: do not call the jobs lost on that
    return bool(proc.stdout.strip())
