"""SLURM: job scripts rendered from a study's [slurm] and [execution] options, and the dask-jobqueue cluster.

Two scripts (the files in the repository's `slurm/` folder are these, rendered for studies/quick.toml):
- `run.sbatch`: one simulation on ranks_per_case MPI ranks, `sbatch run.sbatch SCENE OUT [--set k=v ...]`.
- `sweep.sbatch`: a whole study inside one allocation: a Dask scheduler on the batch node, one
  single-threaded worker per task started with srun, and `fluidsweep sweep --scheduler FILE`.
`--slurm` instead lets dask-jobqueue submit worker jobs from where `fluidsweep sweep` runs.
"""

from __future__ import annotations

import math
import shlex

from dask.utils import parse_bytes

from fluidsweep.sweep.study import Study, StudyError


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
    out += ["# Site set-up (modules, Python environment): [slurm] setup in the study file."]
    out += s["setup"] or ["# module load python openmpi   # adapt to your site"]
    return out


def render_run_job(study: Study) -> str:
    """The job script of one MPI simulation, ranks_per_case ranks, under the study's MPI launcher."""
    ranks = study.options["execution"]["ranks_per_case"]
    launcher = study.options["execution"]["mpiexec"].format(ranks='"$SLURM_NTASKS"')
    usage = "usage: sbatch run.sbatch SCENE OUT [--set table.key=value ...]"
    lines = _header(study, "fluidsweep-run", [f"--ntasks={ranks}", "--cpus-per-task=1"])
    lines += [
        "",
        f'scene="${{1:?{usage}}}"',
        f'out="${{2:?{usage}}}"',
        "shift 2",
        "# One slab per rank; the launcher is [execution] mpiexec (srun where the MPI is built for it).",
        f'{launcher} python -m fluidsweep.cli run "$scene" --out "$out" --quiet "$@"',
    ]
    return "\n".join(lines) + "\n"


def render_sweep_job(study: Study, study_path: str, out: str) -> str:
    """The job script of a Dask sweep inside one allocation of [slurm] jobs nodes."""
    s, ranks = study.options["slurm"], study.options["execution"]["ranks_per_case"]
    workers = cores_per_job(study) // ranks
    directives = [f"--nodes={s['jobs']}", f"--ntasks-per-node={workers}", f"--cpus-per-task={ranks}"]
    lines = _header(study, f"fluidsweep-{study.name}", directives)
    lines += [
        "",
        f"study=${{1:-{shlex.quote(study_path)}}}",
        f"out=${{2:-{shlex.quote(out)}}}",
        'mkdir -p "$out"',
        'scheduler="$out/scheduler-$SLURM_JOB_ID.json"',
        "# The scheduler runs on the batch node, without a dashboard.",
        'python -m distributed.cli.dask_scheduler --scheduler-file "$scheduler" --no-dashboard &',
        "scheduler_pid=$!",
        'for _ in $(seq 120); do [ -f "$scheduler" ] && break; sleep 1; done',
        '[ -f "$scheduler" ] || { echo "error: the Dask scheduler did not start" >&2; exit 1; }',
        "# One single-threaded worker per task; each runs its cases as subprocesses (mpiexec if ranks > 1).",
        'srun --overlap python -m distributed.cli.dask_worker --scheduler-file "$scheduler" \\',
        "    --nthreads 1 --nworkers 1 --no-dashboard &",
        "workers_pid=$!",
        "status=0",
        'python -m fluidsweep.cli sweep "$study" --out "$out" --scheduler "$scheduler" || status=$?',
        'kill "$workers_pid" "$scheduler_pid" 2>/dev/null || true',
        'exit "$status"',
    ]
    return "\n".join(lines) + "\n"


def cluster_options(study: Study, dashboard: bool = False) -> dict:
    """Keyword arguments of dask_jobqueue.SLURMCluster: one process per case, one thread each."""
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
        "job_script_prologue": list(s["setup"]),
        "scheduler_options": {"dashboard_address": "127.0.0.1:0" if dashboard else None},
    }


def slurm_cluster(study: Study, dashboard: bool = False):
    """A dask-jobqueue SLURMCluster scaled to [slurm] jobs worker jobs (import only when asked for)."""
    try:
        from dask_jobqueue import SLURMCluster
    except ImportError:
        raise StudyError(
            "--slurm needs dask-jobqueue: pip install 'fluidsweep[slurm]' (or pip install dask-jobqueue)"
        ) from None
    cluster = SLURMCluster(**cluster_options(study, dashboard))
    cluster.scale(jobs=study.options["slurm"]["jobs"])
    return cluster
