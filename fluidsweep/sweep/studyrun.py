"""The bookkeeping of a study run, shared by the grid and adaptive modes (fluidsweep.sweep.execute).

`StudyRun.add(case)` submits a case unless it is complete on disk, `completed()` yields each case's
final record (after its retries) as it arrives, and after every record the tables are rewritten, so
a study killed at any moment keeps every finished case.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from fluidsweep.io.files import write_json
from fluidsweep.sweep import cases as cs
from fluidsweep.sweep.study import Case, Study
from fluidsweep.sweep.tables import write_tables

Runner = Callable[[cs.Task], dict]
WAIT_S = 0.2  # between looks for finished cases


class CaseProgress:
    """A bar over cases on a terminal, one line per finished case otherwise; silent without a stream."""

    def __init__(self, label: str, stream=None):
        self.label = label
        self.stream = stream
        self.tty = stream is not None and hasattr(stream, "isatty") and stream.isatty()

    def update(self, done: int, total: int, failed: int, last: str) -> None:
        if self.stream is None:
            return
        text = f"{self.label}: {done}/{total} cases done, {failed} failed; {last}"
        if self.tty:
            width = 24
            full = width * done // max(total, 1)
            self.stream.write(f"\r[{'#' * full}{'.' * (width - full)}] {text}\033[K")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


@dataclass
class StudyReport:
    """What one invocation did: cases run (attempted here), skipped (already complete), failed."""

    out: Path
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    @property
    def results(self) -> pd.DataFrame:
        return pd.read_parquet(self.out / "results.parquet")


class StudyRun:
    """Submit cases of `study` to `client`, track their records and keep DIR's tables current.

    While it waits for cases it calls `client.check()` where the client has one (the --slurm
    client's watch of its worker jobs), which raises ClusterLost to end the study.
    """

    def __init__(
        self,
        study: Study,
        out: str | Path,
        client,
        runner: Runner = cs.run_subprocess,
        retries: int | None = None,
        stream=None,
    ):
        self.study, self.out, self.client, self.runner = study, Path(out), client, runner
        ex = study.options["execution"]
        self.retries = ex["retries"] if retries is None else retries
        self.ranks, self.timeout_s = ex["ranks_per_case"], ex["timeout_s"]
        self.mpiexec = study.commands["mpiexec"]
        self.voidage = study.options["numbers"]["voidage"]
        self.cases: dict[str, Case] = {}
        self.records: dict[str, dict] = {}
        self.series: dict[str, pd.DataFrame | None] = {}
        self.report = StudyReport(self.out)
        self.progress = CaseProgress(study.name, stream)
        self._ready: list[str] = []
        self._done = 0  # final records yielded so far
        self._futures = None  # as_completed, made at the first submit: no case to run, no cluster used
        self._arrived: list = []  # finished futures taken from as_completed, not yet handled
        self._attempts: dict[str, tuple[str, int]] = {}  # future key -> (case id, attempt)
        self.out.mkdir(parents=True, exist_ok=True)
        write_json(
            self.out / "study.json",
            {
                "name": study.name,
                "source": study.source,
                "scene": study.scene,
                "set": study.fixed,
                "sweep": study.sweep,
                "variants": study.variants,
                "options": study.options,
            },
        )

    def add(self, case: Case) -> bool:
        """Register a case; submit it unless it is already complete. True if it was submitted."""
        cid = case.case_id
        if cid in self.cases:
            return False
        self.cases[cid] = case
        directory = cs.case_dir(self.out, cid)
        if cs.is_complete(directory, cid, self.ranks):
            self.records[cid] = self._record(cid, {"status": cs.OK, "error": None}, attempts=0)
            self.report.skipped.append(cid)
            self._ready.append(cid)
            return False
        cs.prepare(self.out, case)
        (directory / "run.log").unlink(missing_ok=True)
        self.records[cid] = {"status": cs.PENDING}
        self.report.ran.append(cid)
        self._submit(cid, attempt=1)
        return True

    def _submit(self, cid: str, attempt: int) -> None:
        task = cs.Task(
            cid, str(cs.case_dir(self.out, cid)), self.ranks, self.mpiexec, self.timeout_s, attempt
        )
        future = self.client.submit(self.runner, task, pure=False)
        if self._futures is None:
            from distributed import as_completed

            self._futures = as_completed()
        self._attempts[future.key] = (cid, attempt)
        self._futures.add(future)

    def completed(self) -> Iterator[tuple[Case, dict]]:
        """Yield (case, final record) as cases finish, retrying failures; the tables follow each one."""
        while self._ready or self._arrived or (self._futures is not None and not self._futures.is_empty()):
            if self._ready:
                cid = self._ready.pop(0)
            else:
                future = self._next_future()
                cid, attempt = self._attempts.pop(future.key)
                try:
                    result = future.result()
                except Exception as exc:  # the runner itself raised: record it, keep the study going
                    result = {"status": cs.FAILED, "error": f"{type(exc).__name__}: {exc}"}
                record = self._record(cid, result, attempt)
                if record["status"] != cs.OK and attempt <= self.retries:
                    self.records[cid] = record | {"status": cs.PENDING}
                    self._submit(cid, attempt + 1)
                    continue
                self.records[cid] = record
                if record["status"] != cs.OK:
                    self.report.failed.append(cid)
            self.write()
            record = self.records[cid]
            status = "already done" if record["attempts"] == 0 else record["status"]
            last = f"{cid} {status}" + (f": {record['error']}" if record["error"] else "")
            self._done += 1
            self.progress.update(self._done, len(self.records), len(self.report.failed), last)
            yield self.cases[cid], record

    def _next_future(self):
        check = getattr(self.client, "check", None)
        while not self._arrived:
            self._arrived = self._futures.next_batch(block=False)
            if not self._arrived:
                if check:
                    check()
                time.sleep(WAIT_S)
        return self._arrived.pop(0)

    def _record(self, cid: str, result: dict, attempts: int) -> dict:
        """The case's record from the runner's outcome and its run directory (which has the last word)."""
        directory = cs.case_dir(self.out, cid)
        summary = cs.read_summary(directory)
        status, error = cs.settle(
            directory, cid, self.ranks, result.get("status", cs.FAILED), result.get("error")
        )
        self.series[cid] = self._timeseries(directory) if status == cs.OK else None
        relative = directory.relative_to(self.out).as_posix()  # the study folder can move
        wall = (summary or {}).get("wall_time_s") if status == cs.OK else result.get("attempt_wall_s")
        return {
            "status": status,
            "error": error,
            "attempts": attempts,
            "wall_time_s": wall,
            "log": f"{relative}/run.log" if (directory / "run.log").exists() else None,
            "case_dir": relative,
            "summary": summary if summary and summary.get("scene_hash") == cid else None,
        }

    @staticmethod
    def _timeseries(directory: Path) -> pd.DataFrame | None:
        path = directory / "timeseries.parquet"
        return pd.read_parquet(path) if path.is_file() else None

    def write(self) -> None:
        write_tables(self.out, self.cases, self.records, self.series, self.study.options)
