"""What the verification studies share: the thesis material, the settled bed that every variant
starts from, the code version, and the writing of a study's tables and report (the batch-means
errors of correlated series are analysis.batches')."""

from __future__ import annotations

import subprocess
from pathlib import Path

from fluidsweep.engine import Simulation
from fluidsweep.io.tables import write_csv
from fluidsweep.scene import Scene

MATERIAL_KEYS = ("radius", "density", "youngs_modulus", "poisson_ratio", "friction", "restitution")


def thesis_material() -> dict:
    """The particle material of the built-in thesis-bed scene (Table 4.1, e = 0.9)."""
    p = Scene.from_toml("thesis-bed")["particles"]
    return {k: p[k] for k in MATERIAL_KEYS}


def settle(scene: Scene):
    """Pour and settle a scene once for its run.settle_time: (the DEM state, dt) that every variant
    of a study starts from, so that differences between variants come from the variant, not the pour."""
    sim = Simulation(scene)
    sim.advance(round(scene["run"]["settle_time"] / sim.dt))
    return sim.state, sim.dt


def code_version() -> str:
    """The git commit of the code that ran, and the files of the package that differ from it."""
    package = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=package, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "."], cwd=package,
                               capture_output=True, text=True, check=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    changed = [line[3:] for line in dirty if line.strip()]
    return f"commit {commit}" + (f", with uncommitted changes in {', '.join(changed)}" if changed else
                                 ", fluidsweep/ unchanged from it")


def write_study(out: str | Path, tables: dict[str, list[dict]], reports: dict[str, str],
                done: str | None = "results in {out}") -> Path:
    """A study's outputs into `out` (made if needed): each table as NAME (CSV), each markdown report
    as NAME; the reports are printed, then `done` (None: nothing)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, rows in tables.items():
        write_csv(out / name, rows)
    for name, text in reports.items():
        (out / name).write_text(text)
        print(text)
    if done:
        print(done.format(out=out))
    return out
