"""Run the LIGGGHTS 3.8 reference decks (the DEM performance anchor) and read their timings.

The decks (``in.bench``, ``in.common``, ``in.pair_*``, ``gen_lattice.py``) live in the
shared folder ``shared/bench/liggghts``; see its README for the scene. LIGGGHTS comes from
Debian's ``liggghts`` package, which is built against Debian's OpenMPI.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

DECK_ENV = "FLUIDSWEEP_LIGGGHTS_DECKS"

_LOOP_RE = re.compile(
    r"^Loop time of\s+(\S+)\s+on\s+(\d+)\s+procs\s+for\s+(\d+)\s+steps\s+with\s+(\d+)\s+atoms",
    re.MULTILINE,
)


def find_liggghts() -> str | None:
    """Return the path of the LIGGGHTS executable, or None if none is on PATH."""
    for name in ("liggghts", "lmp_auto", "lmp"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _find_mpirun() -> list[str]:
    """The MPI launcher matching Debian's liggghts (OpenMPI), as a command prefix.

    A plain ``mpirun`` on PATH may be another MPI (e.g. MPICH from pip), which would start
    independent 1-rank copies of an OpenMPI binary, so OpenMPI's own names come first.
    """
    for name in ("mpirun.openmpi", "orterun", "mpirun", "mpiexec"):
        path = shutil.which(name)
        if path:
            openmpi = "openmpi" in os.path.realpath(path) or Path(path).name in ("mpirun.openmpi", "orterun")
            root = hasattr(os, "geteuid") and os.geteuid() == 0
            return [path, "--allow-run-as-root"] if (openmpi and root) else [path]
    raise RuntimeError("no MPI launcher (mpirun.openmpi/orterun/mpirun) found for ranks > 1")


def deck_dir() -> Path:
    """Return the folder holding the LIGGGHTS decks.

    Looks in $FLUIDSWEEP_LIGGGHTS_DECKS, then ``../shared/bench/liggghts`` relative to the
    current directory, then the same path relative to the repository root.
    """
    candidates = []
    if os.environ.get(DECK_ENV):
        candidates.append(Path(os.environ[DECK_ENV]))
    rel = Path("..") / "shared" / "bench" / "liggghts"
    candidates.append(Path.cwd() / rel)
    candidates.append(Path(__file__).resolve().parents[2] / rel)
    for cand in candidates:
        if (cand / "in.bench").is_file():
            return cand.resolve()
    raise FileNotFoundError(
        f"LIGGGHTS decks (in.bench etc.) not found; set {DECK_ENV} to their folder "
        f"(looked in: {', '.join(str(c) for c in candidates)})"
    )


def write_lattice(n: int, width: float, path: str | os.PathLike, seed: int = 12345) -> Path:
    """Write a data file (and ``<path>.csv``) for ``n`` spheres with the decks' gen_lattice.py."""
    path = Path(path)
    cmd = [
        sys.executable,
        str(deck_dir() / "gen_lattice.py"),
        str(int(n)),
        repr(float(width)),
        str(path),
        str(int(seed)),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"gen_lattice.py failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return path


def _tail(path: Path, n: int = 40) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return "(no log written)"


def run_liggghts(
    data_file,
    *,
    E: float,
    dt: float,
    skin: float,
    width: float,
    coh: str = "none",
    nwarm: int = 0,
    nrun: int = 20000,
    ranks: int = 1,
    workdir,
    timeout: float | None = None,
) -> dict:
    """Run in.bench on ``data_file`` and return the timing of the ``nrun`` timed steps.

    The deck files are copied into ``workdir`` (in.bench includes in.common and
    in.pair_${coh} by relative path) and LIGGGHTS runs there. The log holds one
    "Loop time" line per run: ``run nwarm`` (even when nwarm is 0) then ``run nrun``;
    the last one is the timed one.
    """
    exe = find_liggghts()
    if exe is None:
        raise RuntimeError("LIGGGHTS not found on PATH (Debian: apt-get install -y liggghts)")
    decks = deck_dir()
    workdir = Path(workdir).resolve()  # LIGGGHTS runs in it: a relative -log path would miss
    workdir.mkdir(parents=True, exist_ok=True)
    for f in decks.glob("in.*"):
        shutil.copyfile(f, workdir / f.name)
    log = workdir / "log.bench"
    args = {
        "data": Path(data_file).resolve(),
        "E": E,
        "dt": dt,
        "skin": skin,
        "W": width,
        "coh": coh,
        "nwarm": int(nwarm),
        "nrun": int(nrun),
    }
    # Screen output goes to a line-buffered stdout rather than "-screen none": on an error
    # LIGGGHTS calls MPI_Abort, which loses whatever the (buffered) log had not written.
    stdbuf = shutil.which("stdbuf")
    cmd = ([stdbuf, "-oL"] if stdbuf else []) + [exe, "-in", "in.bench", "-log", str(log)]
    for k, v in args.items():
        cmd += ["-var", k, str(v)]
    if ranks > 1:
        cmd = _find_mpirun() + ["-np", str(int(ranks))] + cmd
    try:
        proc = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"LIGGGHTS timed out after {timeout} s:\n{_tail(log)}") from exc
    text = log.read_text(errors="replace") if log.is_file() else ""
    loops = _LOOP_RE.findall(text)
    if proc.returncode != 0 or not loops:
        raise RuntimeError(
            f"LIGGGHTS failed (rc={proc.returncode}): {' '.join(cmd)}\n"
            f"--- log tail ---\n{_tail(log)}\n"
            f"--- stdout tail ---\n{proc.stdout[-3000:]}\n"
            f"--- stderr ---\n{proc.stderr[-1000:]}"
        )
    t, procs, steps, atoms = loops[-1]
    t, procs, steps, atoms = float(t), int(procs), int(steps), int(atoms)
    if steps != int(nrun) or procs != int(ranks):
        raise RuntimeError(
            f"last Loop time line is {steps} steps on {procs} procs, expected "
            f"{nrun} on {ranks}:\n{_tail(log)}"
        )
    return {
        "loop_time_s": t,
        "steps": steps,
        "atoms": atoms,
        "particle_steps_per_s": atoms * steps / t,
        "ranks": ranks,
        "command": cmd,
    }


def lattice_positions_csv(path) -> np.ndarray:
    """Read gen_lattice's ``id,x,y,z`` csv as (N, 3) positions in fluidsweep's frame, by id.

    LIGGGHTS has z up and y thin; fluidsweep has y up (gravity along -y) and z thin, so
    fluidsweep (x, y, z) = LIGGGHTS (x, z, y).
    """
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    a = a[np.argsort(a[:, 0], kind="stable")]
    return np.ascontiguousarray(a[:, [1, 3, 2]])


def write_data(path, positions, radius: float, density: float, box) -> Path:
    """Write fluidsweep positions (N, 3) as a LIGGGHTS granular data file, the inverse of
    `lattice_positions_csv`: LIGGGHTS (x, y, z) = fluidsweep (x, z, y); box = fluidsweep (W, H, T)."""
    path = Path(path)
    x = np.asarray(positions, dtype=float)
    width, height, thickness = box
    lines = [
        f"LIGGGHTS data: {len(x)} spheres R={radius} rho={density}, written by fluidsweep",
        "",
        f"{len(x)} atoms",
        "1 atom types",
        "",
        f"0.0 {width:.10g} xlo xhi",
        f"0.0 {thickness:.10g} ylo yhi",
        f"0.0 {height:.10g} zlo zhi",
        "",
        "Atoms",
        "",
    ]
    d = 2.0 * radius
    lines += [f"{i} 1 {d:.10g} {density:.10g} {p[0]:.17g} {p[2]:.17g} {p[1]:.17g}"
              for i, p in enumerate(x, 1)]
    path.write_text("\n".join(lines) + "\n")
    return path
