"""A study's cases on Dask: submit what is missing, retry failures, write the tables as results arrive.

`run_study` runs the grid mode itself and hands the adaptive mode to `fluidsweep.sweep.adaptive`;
both drive a `StudyRun` (fluidsweep.sweep.studyrun), which keeps every finished case on disk.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from pathlib import Path

from fluidsweep.sweep import cases as cs
from fluidsweep.sweep.adaptive import run_adaptive
from fluidsweep.sweep.study import Study
from fluidsweep.sweep.studyrun import Runner, StudyReport, StudyRun


def run_study(
    study: Study, out: str | Path, client, runner: Runner = cs.run_subprocess, retries=None, stream=None
) -> StudyReport:
    """Run every case of the study that is not complete in `out`; see the module docstring."""
    if study.options["sweep"]["mode"] == "adaptive":
        return run_adaptive(study, out, client, runner=runner, retries=retries, stream=stream)
    run = StudyRun(study, out, client, runner, retries, stream)
    for case in study.cases():
        run.add(case)
    run.write()  # the table lists every case from the start, pending ones included
    for _ in run.completed():
        pass
    run.progress.close()
    return run.report


# Dask's housekeeping, slowed for workers that each wait on one long case at a time. With
# distributed's defaults (a 20 ms event-loop tick check, a 10 ms statistical profiler, memory checks
# every 100 ms, the system monitor every 500 ms) an idle local cluster of one worker took 5.9 % of a
# core (the scheduler and client 3.2 %, the worker 2.7 %); with these 0.7 %. That time is taken
# from the cases, and its wake-ups jitter an MPI case's lockstep steps.
QUIET_DASK = {
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "2s",
    "distributed.worker.profile.enabled": False,
}


def quiet_dask_exports() -> list[str]:
    """QUIET_DASK as the shell exports by which Dask's own CLIs (a SLURM job's) read it."""
    return [f"export DASK_{key.upper().replace('.', '__').replace('-', '_')}={value}"
            for key, value in QUIET_DASK.items()]


def default_workers(ranks_per_case: int) -> int:
    """Cores divided by ranks per case, at least one."""
    return max(1, (os.cpu_count() or 1) // ranks_per_case)


@contextmanager
def local_client(workers: int, dashboard: str | None = None):
    """A LocalCluster of `workers` processes with one thread each, bound to 127.0.0.1.

    dashboard: the dashboard's address, e.g. "127.0.0.1:0"; None (the default): no dashboard, and
    the scheduler's HTTP server (which distributed always starts) on 127.0.0.1 with no routes.
    """
    import logging

    import dask
    from distributed import Client, LocalCluster

    with dask.config.set(QUIET_DASK | ({} if dashboard else {"distributed.scheduler.http.routes": []})):
        cluster = LocalCluster(
            silence_logs=logging.ERROR,  # not the shutdown chatter of busy machines
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=dashboard,
        )
    try:
        with Client(cluster) as client:
            if dashboard:
                print(f"dashboard: {client.dashboard_link}", file=sys.stderr)
            yield client
    finally:
        cluster.close()
