"""`run`: one simulation into its run directory, the time loop that drives a `Stepper`.

`run(scene, out_dir)` writes (DESIGN.md): scene.toml, summary.json, timeseries.parquet,
snapshots.h5 (+ .xdmf) and checkpoint.h5; `run(..., resume=True)` continues from the checkpoint and
ends with the same state as the uninterrupted run. summary.json says "running" until the run ends
and "ok" only once everything else is written, all files are replaced atomically.

Before the timed loop every kernel the run will use is compiled (`simulation.warm_up`), so that
step_time_s and particle_steps_per_s measure steps, not the JIT; warm_up_time_s is that time.
"""

from __future__ import annotations

import copy
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from fluidsweep.analysis.bed import packing_fraction
from fluidsweep.engine.record import describe, gas_counters, mixing_summary, pressure_summary, row, versions
from fluidsweep.engine.simulation import (
    RunFailed,
    Simulation,
    Stepper,
    bridge_counts,
    deficit_warning,
    initial_state,
    liquid_deficit,
    liquid_volume_total,
    wall_bridge_count,
    warm_up,
)
from fluidsweep.io.checkpoint import read_checkpoint, read_gas_checkpoint, write_checkpoint
from fluidsweep.io.files import write_json, write_parquet, write_text
from fluidsweep.io.snapshots import SnapshotWriter
from fluidsweep.parallel.comm import world
from fluidsweep.parallel.simulation import ParallelSimulation
from fluidsweep.progress import Progress
from fluidsweep.scene import Scene, SceneError

MAX_CHUNK = 20000  # steps per compiled call between progress updates


@dataclass
class RunResult:
    path: Path
    summary: dict

    @property
    def timeseries(self) -> pd.DataFrame:
        return pd.read_parquet(self.path / "timeseries.parquet")


def stepper(scene: Scene, state, gas_state, comm) -> Stepper:
    """The stepper for `comm`: `Simulation` on one rank, `ParallelSimulation` on more (the one
    place the engine reaches parallel/'s stepper)."""
    if comm.size > 1:
        return ParallelSimulation(scene, state, gas_state, comm)
    return Simulation(scene, state, gas_state)


class _RunDir:
    """The summary and time-series files of one run directory (written by the root rank only)."""

    def __init__(self, path: Path, active: bool = True):
        self.path = path
        self.active = active

    def write_summary(self, summary: dict) -> None:
        if self.active:
            write_json(self.path / "summary.json", summary)

    def write_timeseries(self, rows: list[dict]) -> None:
        if self.active:
            write_parquet(self.path / "timeseries.parquet", pd.DataFrame(rows))


def run(
    scene: Scene | str | Path,
    out_dir: str | Path,
    *,
    resume: bool = False,
    quiet: bool = False,
    progress_stream=None,
    comm=None,
    until: float | None = None,
) -> RunResult:
    """Run one simulation into `out_dir` (created); with resume=True continue the run there.

    Under `mpiexec -n K` (K > 1) every rank calls this: the particles are split into slabs
    (`fluidsweep.parallel`) and rank 0 writes the same files a serial run writes.
    `until` (simulated seconds) stops the run at the first output from then on, with status
    "stopped" and its checkpoint kept; `resume=True` goes on from there (on any number of ranks).
    """
    comm = comm if comm is not None else world()
    quiet = quiet or not comm.root
    out = Path(out_dir)
    if resume:
        if not (out / "checkpoint.h5").is_file():
            raise SceneError(
                f"--resume {out}: no checkpoint.h5 there; start the run without --resume"
            )
        scene = Scene.from_toml(out / "scene.toml")
        state, extra = read_checkpoint(out / "checkpoint.h5")
        gas_state = read_gas_checkpoint(out / "checkpoint.h5")
        rows = json.loads(extra["timeseries"])
        carried = json.loads(extra["carried"])
        carried["resumed_from_s"] = carried.get("resumed_from_s", []) + [state.time]
    else:
        if not isinstance(scene, Scene):
            scene = Scene.from_toml(scene)
        state, gas_state, rows, carried = None, None, [], {}
    if comm.root:
        out.mkdir(parents=True, exist_ok=True)
    rd = _RunDir(out, active=comm.root)
    summary = {
        "status": "running",
        "error": None,
        "scene_name": scene.name,
        "scene_hash": scene.hash(),
        "effects": list(scene.effects),
        "ranks": comm.size,
        "resumed_from_s": carried.get("resumed_from_s", []),  # simulated times of each resume
        "versions": versions(),
    }
    if not resume and comm.root:
        write_text(out / "scene.toml", scene.to_toml())
        for stale in ("checkpoint.h5", "snapshots.h5", "snapshots.xdmf", "timeseries.parquet"):
            (out / stale).unlink(missing_ok=True)
    rd.write_summary(summary)
    wall0 = time.perf_counter()
    sim = None
    try:
        state = state if state is not None else initial_state(scene)
        scratch = copy.deepcopy(state)
        sim = stepper(scene, state, gas_state, comm)
        summary["scene_warnings"] = scene.warnings
        for warning in scene.warnings + (sim.gas.warnings if sim.gas is not None else []):
            if not quiet:
                print(f"warning: {warning}", file=sys.stderr)
        t0 = time.perf_counter()
        warm_up(lambda s: stepper(scene, s, None, comm), scratch)
        carried["warm_up_time_s"] = carried.get("warm_up_time_s", 0.0) + time.perf_counter() - t0
        result = _run_loop(sim, rd, rows, carried, quiet, progress_stream, until)
        summary.update(result)
        summary["status"] = "stopped" if result.pop("stopped", False) else "ok"
    except (RunFailed, KeyboardInterrupt) as exc:
        summary["status"] = "failed"
        summary["error"] = str(exc) or type(exc).__name__
        raise
    except Exception as exc:
        summary["status"] = "failed"
        summary["error"] = f"{type(exc).__name__}: {exc}"
        raise
    finally:
        summary["wall_time_s"] = carried.get("wall_time_s", 0.0) + time.perf_counter() - wall0
        if sim is not None:
            summary.update(describe(sim))
            if carried.get("warnings"):  # the run's own, after the gas's
                summary["warnings"] = summary.get("warnings", []) + carried["warnings"]
            seen = [sim.max_overlap, carried.get("max_overlap_ratio", 0.0)]
            summary.setdefault("max_overlap_ratio", max(seen + [r["max_overlap_ratio"] for r in rows]))
        if rows:
            rd.write_timeseries(rows)
        rd.write_summary(summary)
    return RunResult(out, summary)


def _frame_steps(every: int, settle_steps: int, total: int):
    """Whether the output at a step writes a snapshot frame: every output does, except a regular
    one (a multiple of the output interval) within half an interval of the end of settling or of
    the run, whose frame would sit a few steps from that end's."""
    def frame(step: int) -> bool:
        return step in (settle_steps, total) or (abs(step - settle_steps) >= 0.5 * every
                                                 and total - step >= 0.5 * every)

    return frame


def _run_loop(sim: Stepper, rd: _RunDir, rows: list, carried: dict, quiet, stream,
              until: float | None = None) -> dict:
    wall0 = time.perf_counter()
    scene, s = sim.scene, sim.state
    r = scene["run"]
    settle_steps = round(r["settle_time"] / sim.dt)
    total = settle_steps + round(r["duration"] / sim.dt)
    every = max(1, round(r["output_interval"] / sim.dt))
    frame = _frame_steps(every, settle_steps, total)
    snaps = None
    sim.sync()
    if sim.root and scene["output"]["snapshots"] and (s.n or sim.gas is not None):
        snaps = SnapshotWriter(rd.path / "snapshots.h5", s.ids, s.radius, s.color,
                               bridges=sim.liquid is not None, liquid=sim.setup.conserve,
                               gas_grid=sim.gas.grid if sim.gas is not None else None)
        snaps.truncate(carried.get("frames", 0))
    step_time = carried.get("step_time_s", 0.0)
    rebuilds = carried.get("neighbor_rebuilds", 0)
    formed0 = carried.get("bridges_formed", 0)
    ruptured0 = carried.get("bridges_ruptured", 0)
    walls0 = carried.get("wall_bridges_formed", 0), carried.get("wall_bridges_ruptured", 0)
    worst_run = carried.get("max_overlap_ratio", 0.0)
    warned = carried.setdefault("warnings", [])  # the run's warnings, each once

    def output(phase):
        nonlocal worst_run
        sim.sync()
        worst_run = max(worst_run, sim.max_overlap)
        if not sim.root:
            sim.max_overlap = 0.0
            return
        rows.append(row(sim, phase, sim.max_overlap, s.step >= settle_steps))
        sim.max_overlap = 0.0
        if rows[-1].get("liquid_deficit_m3", 0.0) > 0.0 and not warned:
            warned.append(deficit_warning(s))
            if not quiet:
                print(f"warning: {warned[-1]}", file=sys.stderr)
        if snaps is not None and frame(s.step):
            snaps.append(s.time, s.ids, s.color, s.x, s.v, s.w, bridge_counts(s, sim.liquid is not None),
                         sim.gas.state if sim.gas is not None else None, s.liquid)
        c = sim.counts()
        now = {
            "frames": snaps.frames if snaps else 0,
            "step_time_s": step_time,
            "warm_up_time_s": carried["warm_up_time_s"],
            "neighbor_rebuilds": rebuilds + c.rebuilds,
            "max_overlap_ratio": worst_run,
            "bridges_formed": formed0 + c.bridges_formed,
            "bridges_ruptured": ruptured0 + c.bridges_ruptured,
            **({"wall_bridges_formed": walls0[0] + c.wall_bridges_formed,
                "wall_bridges_ruptured": walls0[1] + c.wall_bridges_ruptured}
               if sim.setup.wall_bridges else {}),
            "resumed_from_s": carried.get("resumed_from_s", []),
            "warnings": warned,
            **gas_counters(sim, carried),
            "wall_time_s": carried.get("wall_time_s", 0.0) + time.perf_counter() - wall0,
        }
        write_checkpoint(
            rd.path / "checkpoint.h5",
            s,
            {"carried": json.dumps(now), "timeseries": json.dumps(rows)},
            sim.gas.state if sim.gas is not None else None,
        )
        rd.write_timeseries(rows)

    if s.step == 0:
        if settle_steps == 0:
            sim.colour_by_side()
        output("settle" if settle_steps else "run")
    progress = Progress(total * sim.dt, quiet=quiet, stream=stream, label=scene.name)
    while s.step < total:
        target = min(total, (s.step // every + 1) * every)
        if s.step < settle_steps:
            target = min(target, settle_steps)
        while s.step < target:
            chunk = min(target - s.step, MAX_CHUNK)
            t0 = time.perf_counter()
            try:
                sim.advance(chunk)
            finally:
                step_time += time.perf_counter() - t0
            progress.update(s.time, f"{sim.counts().contacts} contacts")
        if s.step == settle_steps and settle_steps:
            sim.colour_by_side()
        if s.step % every == 0 or s.step == total or s.step == settle_steps:
            output("settle" if s.step <= settle_steps and settle_steps else "run")
            if until is not None and s.time >= until - 0.5 * sim.dt and s.step < total:
                progress.close()
                return {"stopped": True, "step_time_s": step_time} if sim.root else {"stopped": True}
    progress.close()
    if not sim.root:
        return {}
    worst_run = max(worst_run, sim.max_overlap)
    c = sim.counts()
    result = {
        "neighbor_rebuilds": rebuilds + c.rebuilds,
        "max_overlap_ratio": worst_run,
        "step_time_s": step_time,
        "warm_up_time_s": carried["warm_up_time_s"],
        "particle_steps_per_s": s.n * s.step / step_time if step_time > 0 else None,
        "n_contacts_final": c.contacts,
    }
    if sim.liquid is not None:
        result["bridges_formed"] = formed0 + c.bridges_formed
        result["bridges_ruptured"] = ruptured0 + c.bridges_ruptured
        result["n_bridges_final"] = int(np.count_nonzero(s.hist[:, 3]))
    if sim.setup.wall_bridges:
        result["wall_bridges_formed"] = walls0[0] + c.wall_bridges_formed
        result["wall_bridges_ruptured"] = walls0[1] + c.wall_bridges_ruptured
        result["n_wall_bridges_final"] = wall_bridge_count(s)
    if sim.setup.conserve:
        result["liquid_volume_total"] = liquid_volume_total(s)
        result["liquid_deficit_m3"] = liquid_deficit(s)
    if s.n:
        result["packing_fraction"] = packing_fraction(s.x, s.radius, sim.hi)
        result["bed_void_fraction"] = 1.0 - result["packing_fraction"]
    result.update(mixing_summary(rows, settle_steps, float(s.color.mean()) if s.n else 0.0))
    if sim.gas is not None:
        result.update(gas_counters(sim, carried))
        result.update(pressure_summary(rows, settle_steps * sim.dt + scene["gas"]["startup_time"]))
    return result
