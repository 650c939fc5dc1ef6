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

    with dask.config.set({} if dashboard else {"distributed.scheduler.http.routes": []}):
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
