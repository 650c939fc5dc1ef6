"""The MPI launcher that matches this interpreter's mpi4py.

An mpiexec of another MPI than the one mpi4py loads starts K independent one-rank copies (or
fails), so the launcher is looked up in this order, and checked against the library:
1. `$FLUIDSWEEP_MPIEXEC` (a command line, split by shlex), the user's explicit choice, unchecked;
2. `mpiexec` beside `sys.executable`, where the `mpich` wheel installs it into a virtual env;
3. `bin/mpiexec` above the libmpi that mpi4py loads (a site MPI, a module system's prefix);
4. `mpiexec` on PATH.
A launcher from 2-4 is used only when its `--version` names the same MPI family as the library
(MPICH and its derivatives, Open MPI, Intel MPI). The library is asked in a subprocess, with
`mpi4py.rc.initialize = False`, so this process never starts MPI.
"""

from __future__ import annotations

import functools
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from fluidsweep.errors import LauncherError

FAMILIES = {  # family -> marks in the library version string or the launcher's --version
    "Open MPI": ("open mpi", "openrte"),
    "Intel MPI": ("intel(r) mpi",),
    "MPICH": ("mpich", "hydra"),
}
INSTALL_HINT = (
    "install an MPI for this Python: `pip install mpich mpi4py` (or `pip install '.[test]'`), "
    "or set FLUIDSWEEP_MPIEXEC to the launcher of the MPI that mpi4py was built with"
)
_PROBE = (
    "import mpi4py; mpi4py.rc.initialize = False\n"
    "from mpi4py import MPI\n"
    "lib = [l.split()[-1] for l in open('/proc/self/maps') if 'libmpi' in l.rsplit('/', 1)[-1]]\n"
    "print(lib[0] if lib else '')\n"
    "print(MPI.Get_library_version())\n"
)


def family(text: str) -> str | None:
    """The MPI family a version text names (Open MPI and Intel are checked before MPICH)."""
    low = text.lower()
    return next((name for name, marks in FAMILIES.items() if any(m in low for m in marks)), None)


@functools.lru_cache(maxsize=4)
def mpi_library(python: str = sys.executable) -> tuple[str, str]:
    """(path of the libmpi that `python`'s mpi4py loads, its version string)."""
    try:
        proc = subprocess.run([python, "-c", _PROBE], capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired as exc:
        raise LauncherError(f"asking mpi4py for its MPI library took over 60 s ({python})") from exc
    if proc.returncode:
        tail = proc.stderr.strip().splitlines()[-1:] or ["(no message)"]
        raise LauncherError(f"mpi4py cannot load an MPI library in {python}: {tail[0]}; {INSTALL_HINT}")
    path, _, version = proc.stdout.partition("\n")
    return path.strip(), version.strip()


@functools.lru_cache(maxsize=16)
def _launcher_family(launcher: str) -> str | None:
    try:
        proc = subprocess.run([launcher, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return family(proc.stdout + proc.stderr)


def _candidates(python: str, library_path: str) -> list[tuple[str, str]]:
    found = [(str(Path(python).parent / "mpiexec"), "beside the Python")]
    if library_path:
        for parent in list(Path(library_path).parents)[:3]:
            found.append((str(parent / "bin" / "mpiexec"), f"above {library_path}"))
    on_path = shutil.which("mpiexec")
    if on_path:
        found.append((on_path, "on PATH"))
    return found


@functools.lru_cache(maxsize=4)
def find_mpiexec(python: str = sys.executable) -> tuple[str, ...]:
    """The launcher command (without `-n K`) for `python`'s mpi4py; LauncherError if none fits."""
    override = os.environ.get("FLUIDSWEEP_MPIEXEC")
    if override:
        return tuple(shlex.split(override))
    library_path, version = mpi_library(python)
    wanted = family(version)
    tried = []
    for launcher, where in _candidates(python, library_path):
        if not os.access(launcher, os.X_OK) or Path(launcher).is_dir():
            continue
        got = _launcher_family(launcher)
        if wanted is None or got == wanted:
            return (launcher,)
        tried.append(f"{launcher} ({where}) is {got or 'of an unknown MPI'}")
    first = version.splitlines()[0] if version else "an unknown MPI"
    detail = "; ".join(tried) if tried else "no mpiexec found"
    raise LauncherError(f"no MPI launcher matches mpi4py's library ({first}): {detail}; {INSTALL_HINT}")


def mpiexec_command(ranks: int, oversubscribe: bool = False, python: str = sys.executable) -> list[str]:
    """`mpiexec -n RANKS` of the matching launcher.

    oversubscribe: allow more ranks than cores (tests, `bench scaling`). MPICH's hydra allows it
    anyway; Open MPI needs `--oversubscribe`, and as root `--allow-run-as-root` (containers, CI).
    """
    launcher = list(find_mpiexec(python))
    if _launcher_family(launcher[0]) == "Open MPI":
        if oversubscribe:
            launcher.append("--oversubscribe")
        if os.geteuid() == 0:
            launcher.append("--allow-run-as-root")
    return [*launcher, "-n", str(ranks)]
