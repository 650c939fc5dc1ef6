"""The time loop of one simulation, assembled from the scene's effects, and its run directory.

`run(scene, out_dir)` writes (DESIGN.md): scene.toml, summary.json, timeseries.parquet,
snapshots.h5 (+ .xdmf) and checkpoint.h5; `run(..., resume=True)` continues from the checkpoint and
ends with the same state as the uninterrupted run. summary.json says "running" until the run ends
and "ok" only once everything else is written, all files are replaced atomically.

Effects: a scene with particles has the DEM (`dem`); one with a liquid of non-zero surface tension
has liquid bridges (`bridges`): a wider pair list (out to the rupture distance), a fourth history
column (the bridge flag), the wet pair kernel and the lubrication bound in the time step. A dry
scene builds none of it and runs the dry kernel. The gas (`gas`) plugs in the same way when it lands.
"""

from __future__ import annotations

import json
import math
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from fluidsweep.analysis.bed import packing_fraction
from fluidsweep.analysis.mixing import (
    analytic_random_intensity,
    fit_mixing_rate,
    mixing_progress,
    mixing_time,
    random_intensity,
    segregation_intensity,
)
from fluidsweep.coupling.gas_phase import GasPhase
from fluidsweep.dem import forces, integrate
from fluidsweep.dem.fill import lattice
from fluidsweep.dem.neighbors import SEARCHES, build_pairs
from fluidsweep.dem.state import DemState
from fluidsweep.io.checkpoint import read_checkpoint, read_gas_checkpoint, write_checkpoint
from fluidsweep.io.files import write_json, write_parquet, write_text
from fluidsweep.io.snapshots import SnapshotWriter
from fluidsweep.materials import Liquid, Material, auto_time_step
from fluidsweep.progress import Progress
from fluidsweep.scene import Scene, SceneError

OVERLAP_LIMIT = 0.10  # a run stops when any overlap exceeds 10 % of a diameter
MAX_CHUNK = 20000  # steps per compiled call between progress updates


class RunFailed(RuntimeError):
    """The simulation became unphysical; the message names the step, the particle and the cause."""


@dataclass
class RunResult:
    path: Path
    summary: dict

    @property
    def timeseries(self) -> pd.DataFrame:
        return pd.read_parquet(self.path / "timeseries.parquet")


def choose_time_step(scene: Scene, material: Material, liquid: Liquid | None = None) -> tuple[float, dict]:
    """The DEM time step: auto (materials.auto_time_step) or the scene's, checked against the bound.

    The reference impact speed is the largest of the free-fall speed over the box height, the
    fastest initial velocity and 1 m/s.
    """
    d, p, n = scene["domain"], scene["particles"], scene["numerics"]
    speeds = [math.sqrt(2.0 * d["gravity"] * d["height"]), 1.0]
    if p["velocities"]:
        speeds.append(float(np.linalg.norm(np.asarray(p["velocities"]), axis=1).max()))
    dt_auto, info = auto_time_step(material, n["dt_safety"], max(speeds), liquid)
    if n["dt"] == "auto":
        return dt_auto, info
    dt = float(n["dt"])
    if dt > info["stability_bound"]:
        lub = info.get("lubrication_time_step")
        raise SceneError(
            f"numerics.dt = {dt:.4g} s exceeds the stability bound {info['stability_bound']:.4g} s "
            f"(Rayleigh time {info['rayleigh_time']:.4g} s, Hertz contact time "
            f"{info['hertz_contact_time']:.4g} s / 5 at {info['reference_speed']:.3g} m/s"
            + (f", lubrication 2 m*/(3 c_n(S_o)) = {lub:.4g} s" if lub is not None else "")
            + '); use a smaller dt or dt = "auto"'
        )
    return dt, info


def initial_state(scene: Scene) -> DemState:
    """Explicit positions and velocities from the scene, or the perturbed lattice at rest."""
    d, p = scene["domain"], scene["particles"]
    if p["positions"] is not None:
        x = np.asarray(p["positions"], dtype=float).reshape(-1, 3)
    else:
        x = lattice(
            p["count"], p["radius"], d["width"], d["height"], d["thickness"], scene["run"]["seed"]
        )
    v = np.asarray(p["velocities"], dtype=float).reshape(-1, 3) if p["velocities"] else 0 * x
    return DemState.new(x, v, p["radius"], p["density"])


def is_planar(scene: Scene, state: DemState) -> bool:
    """True when the motion stays exactly in the mid-plane z = T/2: every sphere spans the box's
    thickness, sits in that plane and has no out-of-plane motion. Then the front and back walls
    only ever touch at zero overlap and are left out of the step (exactly, not approximately)."""
    t = scene["domain"]["thickness"]
    return bool(
        np.all(state.radius == 0.5 * t)
        and np.all(state.x[:, 2] == 0.5 * t)
        and np.all(state.v[:, 2] == 0.0)
        and np.all(state.w[:, :2] == 0.0)
    )


class Simulation:
    """One simulation: the state and the compiled step assembled for the scene's effects.

    On one rank. `parallel.ParallelSimulation` runs the same steps on slabs over MPI ranks; both
    hold the whole state in `state` on the root rank after `sync()`.
    """

    root = True  # this rank writes the outputs
    ranks = 1

    def __init__(self, scene: Scene, state: DemState | None = None, gas_state=None):
        self._configure(scene, state if state is not None else initial_state(scene), gas_state)
        s = self.state
        if s.step == 0:
            self._prime()
        else:  # resumed: the wall list is a function of the positions at the last build
            self.wall_list = forces.wall_candidates(s.x_build, s.radius, self.walls, self.lo,
                                                    self.hi, self.skin)
        self.advance(0)  # compiles the step here, so that no timing of steps includes the JIT

    def _configure(self, scene: Scene, state: DemState, gas_state) -> None:
        """Everything but the lists: parameters of the scene's effects, the time step, the gas."""
        self.scene = scene
        d, p, n = scene["domain"], scene["particles"], scene["numerics"]
        self.material = Material.from_scene(scene)
        self.liquid = Liquid.from_scene(scene)
        self.dt, self.dt_info = choose_time_step(scene, self.material, self.liquid)
        self.state = state
        self.lo = np.zeros(3)
        self.hi = np.array([d["width"], d["height"], d["thickness"]])
        self.gravity = np.array([0.0, -d["gravity"], 0.0])
        self.planar = is_planar(scene, self.state)
        self.walls = np.array([True, True, True, True, not self.planar, not self.planar])
        self.cp = self.material.contact_params()
        self.skin = n["neighbor_skin"] * 2.0 * p["radius"]
        wet = self.liquid is not None
        # liquid.added_at = "gas": the bed settles dry (the dry kernel on the wet pair list) and
        # the bridges form at the gas start, the end of settling (`_add_liquid`)
        late = wet and scene["liquid"]["added_at"] == "gas"
        self.wet_start_step = round(scene["run"]["settle_time"] / self.dt) if late else -1
        self.bp = (self.liquid.bridge_params() if wet and self.state.step > self.wet_start_step
                   else np.zeros(0))  # resumed at the wet start: formed again, to the same pairs
        self.hist_width = 4 if wet else 3
        self.reach = self.skin + (self.liquid.rupture_distance(p["radius"]) if wet else 0.0)
        self.search_code = SEARCHES.index(n["neighbor_search"])
        self.n_ids = int(self.state.ids.max()) + 1 if self.state.n else 1
        self.rebuilds = 0
        self.max_overlap = 0.0
        self.contacts = 0
        self.bridges_formed = 0  # by this object's steps
        self.bridges_ruptured = 0
        self.gas = self._make_gas(scene) if scene.get("gas") is not None else None
        self.gas_start_step = round(scene["run"]["settle_time"] / self.dt)  # the gas starts here
        self.gp = self.gas.params if self.gas else np.zeros(0)
        if gas_state is not None:  # resumed after the gas had started
            self.gas.restore(gas_state)
            if state.n and not state.gas_drag.any():  # a checkpoint from before the drag state
                state.gas_drag = self.gas.drag_state(state.x, state.v, state.radius)
        self.inv_mass = 1.0 / self.state.mass
        self.inv_inertia = 1.0 / self.state.inertia

    def _prime(self) -> None:
        """Build the lists and the forces at the initial state."""
        s = self.state
        s.pairs = build_pairs(self.search_code, s.x, s.radius, s.ids, self.n_ids, self.reach, self.lo,
                              self.hi, s.n)
        s.hist = np.zeros((len(s.pairs), self.hist_width))
        s.x_build[:] = s.x
        self.wall_list = forces.wall_candidates(s.x, s.radius, self.walls, self.lo, self.hi,
                                                self.skin)
        worst, _, self.contacts, formed, _ = integrate.compute_forces(
            s.x, s.v, s.w, s.f, s.tq, s.radius, s.mass, s.wall_hist.reshape(-1, 3), s.pairs,
            s.hist, self.wall_list, self.lo, self.hi, self.gravity, self.cp, self.bp,
            GasPhase.NO_DRAG, np.zeros(0), self.dt, s.n)
        self.bridges_formed += formed
        self.max_overlap = max(self.max_overlap, worst)

    def advance(self, nsteps: int) -> None:
        """Advance by nsteps DEM steps, with a gas step every gas_substeps of them from the gas
        start on (the end of settling); raise RunFailed if the state becomes unphysical."""
        s, gas = self.state, self.gas
        target = s.step + nsteps
        while True:
            if self.liquid is not None and not self.bp.size and s.step >= self.wet_start_step:
                self._add_liquid()
            if gas is not None and not gas.active and s.step >= self.gas_start_step:
                self._gas_start()
            if s.step >= target:
                return
            n = target - s.step
            if not self.bp.size and self.liquid is not None:
                n = min(n, self.wet_start_step - s.step)
            if gas is not None:
                if gas.active:
                    n = min(n, gas.substeps - (s.step - self.gas_start_step) % gas.substeps)
                else:
                    n = min(n, self.gas_start_step - s.step)
            self._dem_steps(n)
            if gas is not None and gas.active and (s.step - self.gas_start_step) % gas.substeps == 0:
                self._gas_step()

    def _add_liquid(self) -> None:
        """liquid.added_at = "gas": switch to the wet kernel and bridge every listed pair whose
        surface separation is at most S_o (liquid.min_separation), the asperity size below which
        the model takes surfaces as touching (`forces.form_bridges`)."""
        self.bp = self.liquid.bridge_params()
        self._form_bridges(self.liquid.min_separation)

    def _form_bridges(self, tolerance: float) -> None:
        s = self.state
        self.bridges_formed += forces.form_bridges(s.x, s.radius, s.pairs, s.hist, tolerance, s.n)

    def _make_gas(self, scene: Scene) -> GasPhase:
        return GasPhase(scene, self.dt)

    def _gas_start(self) -> None:
        s = self.state
        s.gas_drag = self.gas.start(s.x, s.v, s.radius)

    def _gas_step(self) -> None:
        s = self.state
        s.gas_drag = self.gas.step(s.x, s.v, s.radius, s.gas_drag[:, 0])

    def sync(self) -> None:
        """Make `state` and the counters whole on the root rank (here they always are)."""

    def decomposition(self) -> dict:
        """How the run is split over MPI ranks (nothing on one rank)."""
        return {}

    def colour_by_side(self) -> None:
        """End of settling: colour the bed by side for the mixing measurement (thesis 4.2)."""
        s = self.state
        s.color[:] = (s.x[:, 0] >= 0.5 * self.hi[0]).astype(np.int8)

    def _dem_steps(self, nsteps: int) -> None:
        s = self.state
        if s.n == 0:
            s.step += nsteps
            s.time = s.step * self.dt
            return
        active = self.gas is not None and self.gas.active
        drag = s.gas_drag if active else GasPhase.NO_DRAG
        gp = self.gp if active else np.zeros(0)
        (pairs, hist, wall_list, done, rebuilds, worst, contacts, formed, ruptured, status,
         bad) = integrate.advance(
            s.x, s.v, s.w, s.f, s.tq, s.radius, s.mass, self.inv_mass, self.inv_inertia, s.ids,
            self.n_ids, s.wall_hist.reshape(-1, 3), s.pairs, s.hist, self.wall_list, s.x_build,
            self.walls, self.lo, self.hi, self.gravity, self.cp, self.bp, drag, gp, self.dt,
            self.skin, self.reach, self.search_code, nsteps, OVERLAP_LIMIT)
        s.pairs, s.hist, self.wall_list = pairs, hist, wall_list
        s.step += done
        s.time = s.step * self.dt
        self.rebuilds += rebuilds
        self.bridges_formed += formed
        self.bridges_ruptured += ruptured
        if done:
            self.contacts = contacts
        self.max_overlap = max(self.max_overlap, worst)
        if status != integrate.OK:
            raise RunFailed(self._failure(status, int(s.ids[bad]) if bad >= 0 else -1,
                                          s.x[bad].tolist() if bad >= 0 else None, worst))

    def _failure(self, status: int, pid: int, position, worst: float) -> str:
        s = self.state
        where = f"at step {s.step} (t = {s.time:.6g} s), particle {pid}"
        bound = self.dt_info["stability_bound"]
        dt_hint = (
            f"the time step may be too large (dt = {self.dt:.3g} s, stability bound "
            f"{bound:.3g} s): lower numerics.dt_safety or numerics.dt"
        )
        if status == integrate.NOT_FINITE:
            return f"non-finite position {where}; {dt_hint}"
        if status == integrate.LEFT_BOX:
            return (
                f"particle left the box {where}, position {position}; {dt_hint}, "
                "or the particles are too fast for the walls' stiffness"
            )
        return (
            f"overlap of {100 * worst:.1f} % of a diameter (limit {100 * OVERLAP_LIMIT:.0f} %) "
            f"{where}; the contacts are too soft for the load (raise "
            f"numerics.stiffness_scale) or {dt_hint}"
        )

    def bridge_counts(self) -> np.ndarray:
        """Each particle's number of liquid bridges (local order); zeros in a dry scene."""
        s = self.state
        if self.liquid is None:
            return np.zeros(s.n, dtype=np.int32)
        on = s.pairs[s.hist[:, 3] != 0.0]
        return np.bincount(on.ravel(), minlength=s.n).astype(np.int32)

    def kinetic_energy(self) -> float:
        s = self.state
        return float(integrate.kinetic_energy(s.v, s.w, s.mass, s.inertia)) if s.n else 0.0


def _versions() -> dict:
    import numba

    from fluidsweep import __version__

    return {
        "fluidsweep": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
    }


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
    from fluidsweep.parallel.comm import world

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
        "versions": _versions(),
    }
    if not resume and comm.root:
        write_text(out / "scene.toml", scene.to_toml())
        for stale in ("checkpoint.h5", "snapshots.h5", "snapshots.xdmf", "timeseries.parquet"):
            (out / stale).unlink(missing_ok=True)
    rd.write_summary(summary)
    wall0 = time.perf_counter()
    sim = None
    try:
        if comm.size > 1:
            from fluidsweep.parallel.simulation import ParallelSimulation

            sim = ParallelSimulation(scene, state, gas_state, comm)
        else:
            sim = Simulation(scene, state, gas_state)
        summary["scene_warnings"] = scene.warnings
        for warning in scene.warnings + (sim.gas.warnings if sim.gas is not None else []):
            if not quiet:
                print(f"warning: {warning}", file=sys.stderr)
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
            summary.update(_describe(sim))
            seen = [sim.max_overlap, carried.get("max_overlap_ratio", 0.0)]
            summary.setdefault("max_overlap_ratio", max(seen + [r["max_overlap_ratio"] for r in rows]))
        if rows:
            rd.write_timeseries(rows)
        rd.write_summary(summary)
    return RunResult(out, summary)


def _describe(sim: Simulation) -> dict:
    s, m = sim.state, sim.material
    return {
        "n_particles": s.n,
        "dem_dt": sim.dt,
        "steps": s.step,
        "simulated_time_s": s.time,
        "planar": sim.planar,
        "time_step_bounds": sim.dt_info,
        "restitution": m.restitution,
        "damping_c": m.damping_c,
        "youngs_modulus_used": m.youngs_modulus,
        **({"rupture_distance_m": sim.liquid.rupture_distance(m.radius)} if sim.liquid else {}),
        **sim.decomposition(),
        **({"gas_dt": sim.gas.dt, "gas_substeps": sim.gas.substeps,
            "gas_substeps_rule": sim.gas.substeps_rule, "gas_cells": [sim.gas.grid.nx, sim.gas.grid.ny],
            "warnings": sim.gas.warnings} if sim.gas else {}),
    }


def _row(sim: Simulation, phase: str, max_overlap: float, coloured: bool) -> dict:
    """One time-series row; segregation_intensity is NaN until the bed is coloured at gas start."""
    s = sim.state
    row = {
        "t": s.time,
        "step": s.step,
        "phase": phase,
        "kinetic_energy_j": sim.kinetic_energy(),
        "n_contacts": sim.contacts,
        "max_overlap_ratio": max_overlap,
        "segregation_intensity": segregation_intensity(s.x, s.color) if coloured else math.nan,
        # I_r of the bed as it is now (arrays in id order on any number of ranks)
        "segregation_intensity_random": random_intensity(s.x, s.color) if coloured else math.nan,
    }
    if sim.liquid is not None:
        row["n_bridges"] = int(np.count_nonzero(s.hist[:, 3]))
    if sim.gas is not None:
        row["pressure_drop_pa"] = sim.gas.pressure_drop()
        row["gas_iterations"] = sim.gas.state.last_iterations if sim.gas.active else 0
    return row


def _mixing_summary(rows: list, settle_steps: int, colour_fraction: float) -> dict:
    """The mixing measurements over the rows from the gas start on (PHYSICS.md 10): the first and
    last measured intensity; I_r, the rms over those rows of each row's shuffled-colour intensity,
    beside the analytic sqrt(p (1 - p) / 20); the fit with I_r fixed (and the free-asymptote fit as
    a diagnostic); the mixing time to 90 % of the way to I_r and the mixing progress."""
    main = [r for r in rows if r["step"] >= settle_steps]
    t = np.array([r["t"] for r in main])
    y = np.array([r.get("segregation_intensity", math.nan) for r in main])
    measured = y[np.isfinite(y)]
    shuffled = np.array([r.get("segregation_intensity_random", math.nan) for r in main])
    shuffled = shuffled[np.isfinite(shuffled)]
    i_r = float(np.sqrt(np.mean(shuffled**2))) if shuffled.size else math.nan
    fit = fit_mixing_rate(t, y, i_r)
    return {
        "mixing_rate_per_s": fit["mixing_rate_per_s"],
        "mixing_rate_stderr": fit["mixing_rate_stderr"],
        "segregation_intensity_first": float(measured[0]) if measured.size else math.nan,
        "segregation_intensity_last": float(measured[-1]) if measured.size else math.nan,
        "segregation_intensity_fit_initial": fit["intensity_fit_initial"],
        "segregation_intensity_fit_asymptote": fit["intensity_fit_asymptote"],
        "segregation_intensity_random": i_r,
        "segregation_intensity_random_analytic": analytic_random_intensity(colour_fraction),
        "mixing_time_s": mixing_time(t, y, i_r),
        "mixing_free_fit_rate_per_s": fit["free_fit_rate_per_s"],
        "mixing_free_fit_asymptote": fit["free_fit_asymptote"],
        "mixing_fit_status": fit["status"],
        "mixing_fit_reason": fit["reason"],
        "mixing_progress": mixing_progress(y, i_r) if math.isfinite(i_r) else None,
    }


def _run_loop(sim: Simulation, rd: _RunDir, rows: list, carried: dict, quiet, stream,
              until: float | None = None) -> dict:
    wall0 = time.perf_counter()
    scene, s = sim.scene, sim.state
    r = scene["run"]
    settle_steps = round(r["settle_time"] / sim.dt)
    total = settle_steps + round(r["duration"] / sim.dt)
    every = max(1, round(r["output_interval"] / sim.dt))
    snaps = None
    sim.sync()
    if sim.root and scene["output"]["snapshots"] and (s.n or sim.gas is not None):
        snaps = SnapshotWriter(rd.path / "snapshots.h5", s.ids, s.radius, s.color,
                               bridges=sim.liquid is not None,
                               gas_grid=sim.gas.grid if sim.gas is not None else None)
        snaps.truncate(carried.get("frames", 0))
    step_time = carried.get("step_time_s", 0.0)
    rebuilds = carried.get("neighbor_rebuilds", 0)
    worst_run = carried.get("max_overlap_ratio", 0.0)
    formed0 = carried.get("bridges_formed", 0)
    ruptured0 = carried.get("bridges_ruptured", 0)

    def output(phase):
        nonlocal worst_run
        sim.sync()
        worst_run = max(worst_run, sim.max_overlap)
        if not sim.root:
            sim.max_overlap = 0.0
            return
        rows.append(_row(sim, phase, sim.max_overlap, s.step >= settle_steps))
        sim.max_overlap = 0.0
        if snaps is not None:
            snaps.append(s.time, s.ids, s.color, s.x, s.v, s.w, sim.bridge_counts(),
                         sim.gas.state if sim.gas is not None else None)
        now = {
            "frames": snaps.frames if snaps else 0,
            "step_time_s": step_time,
            "neighbor_rebuilds": rebuilds + sim.rebuilds,
            "max_overlap_ratio": worst_run,
            "bridges_formed": formed0 + sim.bridges_formed,
            "bridges_ruptured": ruptured0 + sim.bridges_ruptured,
            "resumed_from_s": carried.get("resumed_from_s", []),
            **_gas_counters(sim, carried),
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
            progress.update(s.time, f"{sim.contacts} contacts")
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
    result = {
        "neighbor_rebuilds": rebuilds + sim.rebuilds,
        "max_overlap_ratio": worst_run,
        "step_time_s": step_time,
        "particle_steps_per_s": s.n * s.step / step_time if step_time > 0 else None,
        "n_contacts_final": sim.contacts,
    }
    if sim.liquid is not None:
        result["bridges_formed"] = formed0 + sim.bridges_formed
        result["bridges_ruptured"] = ruptured0 + sim.bridges_ruptured
        result["n_bridges_final"] = int(np.count_nonzero(s.hist[:, 3]))
    if s.n:
        result["packing_fraction"] = packing_fraction(s.x, s.radius, sim.hi)
        result["bed_void_fraction"] = 1.0 - result["packing_fraction"]
    result.update(_mixing_summary(rows, settle_steps, float(s.color.mean()) if s.n else 0.0))
    if sim.gas is not None:
        result.update(_gas_counters(sim, carried))
        result.update(_pressure_summary(rows, settle_steps * sim.dt + scene["gas"]["startup_time"]))
    return result


def _gas_counters(sim: Simulation, carried: dict) -> dict:
    """Gas bookkeeping that a resumed run carries on: steps, SIMPLE work, floor hits, failures."""
    gas = sim.gas
    if gas is None:
        return {}
    steps = gas.state.steps if gas.active else 0
    return {
        "gas_steps": steps,
        "gas_iterations_per_step": gas.state.iterations / steps if steps else None,
        "gas_steps_not_converged": carried.get("gas_steps_not_converged", 0) + gas.not_converged,
        "void_fraction_floor_hits": carried.get("void_fraction_floor_hits", 0) + gas.floor_hits,
    }


def _pressure_summary(rows: list, t_from: float) -> dict:
    """Mean and standard deviation of the bed pressure drop over the rows from t_from on."""
    dp = np.array([r["pressure_drop_pa"] for r in rows if r["t"] >= t_from - 1e-12])
    dp = dp[np.isfinite(dp)]
    enough = dp.size >= 2
    return {"pressure_drop_mean_pa": float(dp.mean()) if enough else None,
            "pressure_drop_std_pa": float(dp.std(ddof=1)) if enough else None,
            "pressure_drop_samples": int(dp.size), "pressure_drop_window_start_s": t_from}



