"""A case on disk, and the default way to run one: a `fluidsweep run` subprocess on a Dask worker.

Layout: `DIR/cases/<hash>/` with `scene.toml` (the resolved scene), `case.json` (the swept values
that made it), `run.log` (the run's stdout and stderr) and the run directory `fluidsweep run`
writes there. A case is complete only when its `summary.json` says status "ok" for the same scene
hash: a run that was killed says "running", a failed one "failed", and a directory left by a
different scene never counts. An ok summary on another number of ranks than the study asked for is
a failure: the launcher started independent copies instead of one run (`settle`).
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from fluidsweep.io.files import write_json, write_text
from fluidsweep.sweep.study import Case

# statuses of a case record; "ok" is the only complete one
OK, FAILED, TIMEOUT, PENDING = "ok", "failed", "timeout", "pending"
LOG_TAIL_LINES = 5
KILL_GRACE_S = 10.0  # after SIGTERM on timeout, before SIGKILL


def case_dir(out: str | Path, case_id: str) -> Path:
    return Path(out) / "cases" / case_id


def read_summary(directory: Path) -> dict | None:
    try:
        return json.loads((directory / "summary.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def is_complete(directory: Path, case_id: str, ranks: int | None = None) -> bool:
    """True when the run directory holds an "ok" summary of this very scene (on `ranks` ranks if given)."""
    summary = read_summary(directory)
    ok = bool(summary) and summary.get("status") == OK and summary.get("scene_hash") == case_id
    return ok and (ranks is None or summary.get("ranks") == ranks)


def resumable(directory: Path, case_id: str) -> bool:
    """True when an earlier attempt of this very scene (its summary's scene_hash is case_id)
    left directory/checkpoint.h5 and did not finish ("ok"): killed, timed out or its job ended.
    A run started afresh deletes the old checkpoint before it writes its summary, so a checkpoint
    beside a summary of this hash is this scene's."""
    summary = read_summary(directory)
    return (bool(summary) and summary.get("scene_hash") == case_id and summary.get("status") != OK
            and (directory / "checkpoint.h5").is_file())


def prepare(out: str | Path, case: Case) -> Path:
    """Create the case directory with its scene.toml and case.json (the swept values)."""
    directory = case_dir(out, case.case_id)
    directory.mkdir(parents=True, exist_ok=True)
    write_text(directory / "scene.toml", case.scene.to_toml())
    write_json(directory / "case.json", {"case_id": case.case_id, "params": case.params})
    return directory


@dataclass(frozen=True)
class Task:
    """What a worker needs to run one case attempt; plain data, so it travels to any worker."""

    case_id: str
    directory: str
    ranks: int = 1
    mpiexec: str | None = None  # the site's launcher; None: the one matching this worker's mpi4py
    timeout_s: float | None = None
    attempt: int = 1

    @property
    def log(self) -> Path:
        return Path(self.directory) / "run.log"

    def command(self) -> list[str]:
        """`fluidsweep run <case>/scene.toml --out <case> --quiet`, or `fluidsweep run --resume
        <case> --quiet` where an interrupted attempt of this scene left a checkpoint
        (`resumable`); under the MPI launcher if ranks > 1."""
        run = [sys.executable, "-m", "fluidsweep.cli", "run"]
        if resumable(Path(self.directory), self.case_id):
            run += ["--resume", self.directory, "--quiet"]
        else:
            run += [str(Path(self.directory) / "scene.toml"), "--out", self.directory, "--quiet"]
        if self.ranks == 1:
            return run
        if self.mpiexec:
            return shlex.split(self.mpiexec.format(ranks=self.ranks)) + run
        from fluidsweep.parallel.launcher import mpiexec_command

        return mpiexec_command(self.ranks) + run


def run_subprocess(task: Task) -> dict:
    """Run one case attempt as a subprocess; return its outcome (status, error, returncode, wall time).

    stdout and stderr go to the case's run.log (appended, one header per attempt). The child stays
    in the caller's process group, so Ctrl-C or a kill of the study's group stops running cases too.
    On timeout it gets SIGTERM (an MPI launcher passes it on to its ranks), then SIGKILL after
    KILL_GRACE_S.

    A case already complete (`is_complete`) is not run again: Dask runs a task a second time when
    the worker that held its result is lost (a worker killed, or paused past its heartbeat), and a
    rerun would overwrite the finished case's results while it ran.
    """
    start = time.perf_counter()
    if is_complete(Path(task.directory), task.case_id, task.ranks):
        with open(task.log, "a") as log:
            log.write(f"# attempt {task.attempt}: complete already, not run again\n")
        return outcome(task, OK, None, 0, start)
    try:
        command = task.command()
    except RuntimeError as exc:  # no MPI launcher on this worker: the error says what to install
        return outcome(task, FAILED, str(exc), None, start)
    with open(task.log, "a") as log:
        log.write(f"# attempt {task.attempt}: {shlex.join(command)}\n")
        log.flush()
        proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        try:
            code = proc.wait(timeout=task.timeout_s)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout=KILL_GRACE_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            log.write(f"# killed after the timeout of {task.timeout_s:g} s\n")
            return outcome(task, TIMEOUT, f"timed out after {task.timeout_s:g} s", None, start)
    if code == 0:
        return outcome(task, OK, None, code, start)
    return outcome(task, FAILED, f"exit code {code}: {log_tail(task.log)}", code, start)


def outcome(task: Task, status: str, error: str | None, returncode: int | None, start: float) -> dict:
    return {
        "status": status,
        "error": error,
        "returncode": returncode,
        "attempt_wall_s": time.perf_counter() - start,
        "task": asdict(task),
    }


def log_tail(path: Path, lines: int = LOG_TAIL_LINES) -> str:
    """The last non-comment lines of a log, joined: the error a run printed before it stopped."""
    try:
        text = path.read_text(errors="replace").splitlines()
    except FileNotFoundError:
        return "(no log)"
    kept = [line for line in text if line.strip() and not line.startswith("# ")]
    return " | ".join(kept[-lines:]) or "(empty log)"


def settle(
    directory: Path, case_id: str, ranks: int, status: str, error: str | None
) -> tuple[str, str | None]:
    """The case's final status and error from the attempt's outcome and what the run wrote.

    The run directory has the last word: an ok summary of this scene is ok even if the attempt
    timed out while the process exited, and no ok summary is a failure even if it exited 0. An
    ok run on another number of ranks than asked for is failed (the launcher started copies).
    """
    summary = read_summary(directory)
    if is_complete(directory, case_id):
        got = summary.get("ranks")
        if got != ranks:
            return FAILED, (
                f"the run reports ranks = {got}, but ranks_per_case = {ranks}: the MPI launcher started "
                f"separate copies of the run instead of one {ranks}-rank run; use the launcher of the MPI "
                "that mpi4py was built with (with the pip mpich under SLURM: "
                'mpiexec = "srun --mpi=pmi2 -n {ranks}" in the site file)'
            )
        return OK, None
    if status == OK:
        found = "no summary.json" if summary is None else f"status {summary.get('status')!r}"
        return FAILED, f"the run ended without an ok summary of this scene ({found})"
    if status == FAILED and summary and summary.get("error") and summary.get("status") == FAILED:
        return FAILED, summary["error"]  # the run's own account beats the log tail
    return status, error
