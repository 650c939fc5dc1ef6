"""The stability atlas: `fluidsweep verify stability` (issue 14, studies/stability/).

Each axis walks one knob from its safe end to its hard end, the others at the base (glass spheres
of 1 mm, E softened 1000-fold, dt_safety 0.2, air), and on past the issue's range until something
fails, so that the edge is found rather than assumed. Three scenes (`SCENARIOS`):
- "pour": dry spheres on the perturbed lattice of a planar box thrown at its floor at THROW (the
  landing's impacts are the hardest load on the contacts and the time step);
- "wet pour": the same with liquid bridges from the start (bridges form at each impact);
- "bed": a bed poured and settled once, dry, every case starting from a copy of it at rest with
  its own gas (cells, inlet velocity) and liquid (bridged at the gas start at every pair within
  S_o of contact, liquid.added_at = "gas", the thesis' procedure).

Each case runs in a child process (fork) under a wall-time limit, so a hang is a row of the
table ("hang: killed after N s"), never a stuck atlas. The child drives `Simulation` in chunks
and keeps its books at each chunk's end (every gas step in a scene with gas), from the state
alone, without instrumenting the engine:
- finite: positions, velocities, spins and forces, and the gas's pressure and velocities, finite at
  every sample. The engine raises RunFailed on a non-finite position; a non-finite value that does
  not raise is a "silent NaN", the one outcome the atlas treats as a bug.
- overlap: the engine's running largest overlap (pairs and walls, every step) below OVERLAP_BOUND.
- energy: the mechanical energy E = kinetic (of the mean half-step velocities, `Books.energy`) +
  m g y + Hertz (pairs and walls) + tangential springs + capillary potentials never rises from one
  sample to the next by more than the gas's work on the particles in between, the springs' energies
  and round-off: the contacts, bridges and friction may only dissipate. The dissipated energy
  itself is not recorded by the engine, so the balance is one-sided (studies/stability/README.md).
- momentum: the internal (pair and bridge) forces of the state, recomputed by the engine's pair
  kernel on copies of the history, sum to zero (Newton's third law), which makes the bed's
  momentum change the impulse of gravity, the walls and the gas.
- gas: every gas step converged (the PISO or SIMPLE mass residual; `GasPhase.not_converged`).
A case that breaks none of these is "ok"; otherwise its status is the first one broken, or the
engine's own failure (RunFailed, GasDiverged, a SceneError refusal) with its message.

Beyond the time-step guard: a scene refuses dt_safety > 1 and an explicit dt above the stability
bound (SceneError). The "dt beyond the bound" cases lift that guard inside their child process
only (`_lift_guard`: the engine's choose_time_step returns factor x the bound), to show what the
run-time checks make of a time step that really is too large.
"""

from __future__ import annotations

import argparse
import copy
import math
import multiprocessing
import time
from dataclasses import dataclass

import numpy as np

import fluidsweep.engine.simulation as engine_simulation
from fluidsweep.dem import forces
from fluidsweep.dem.fill import lattice
from fluidsweep.engine import OVERLAP_LIMIT, RunFailed, Simulation, choose_time_step
from fluidsweep.errors import GasDiverged, GasNotConverged, SceneError
from fluidsweep.io.tables import fmt, markdown
from fluidsweep.materials import Liquid, Material, hertz_contact_time
from fluidsweep.numbers import u_mf_ergun
from fluidsweep.physics.bridges import capillary_force
from fluidsweep.scene import Scene
from fluidsweep.verify.common import code_version, settle, thesis_material, write_study
from fluidsweep.verify.wet_collision import capillary_work

STIFFNESS = 1e-3  # the base softening (the thesis studies' choice)
AIR = {"density": 1.23, "viscosity": 1.8e-5}
U_MF_VOIDAGE = 0.4  # Ergun's u_mf of the base material at this voidage is the velocity unit
OVERLAP_BOUND = 0.05  # half the engine's stop (OVERLAP_LIMIT): beyond it Hertz is out of its range
MOMENTUM_BOUND = 1e-10  # |sum of internal forces| / sum of their magnitudes: round-off
ROUND_OFF = 1e-12  # of |E| per sample, in the energy bound
GAS_WORK_SHARE = 0.01  # of the gas's |work| per sample, in the energy bound (its trapezoid error)

FULL = {
    "pour": {"particles": 200, "width": 0.010, "height": 0.040, "window": 0.03},
    "wet pour": {"particles": 100, "width": 0.010, "height": 0.024, "window": 0.01},
    "bed": {"particles": 300, "width": 0.012, "height": 0.060, "settle": 0.15, "window": 0.1},
    "corner window": 0.03,  # s of gas of the combined corners (glycerol is 30 times the steps)
    "samples": 200,  # book samples of a case without gas (with gas: every gas step)
    "timeout": 600.0,  # s of wall time per case before the child stops it
    "grace": 60.0,  # s beyond 1.5 x timeout before the parent kills a child that does not answer
}
QUICK = {
    "pour": {"particles": 30, "width": 0.006, "height": 0.012, "window": 0.005},
    "wet pour": {"particles": 12, "width": 0.004, "height": 0.008, "window": 0.002},
    "bed": {"particles": 40, "width": 0.006, "height": 0.024, "settle": 0.03, "window": 0.005},
    "corner window": 0.001,
    "samples": 40,
    "timeout": 60.0,
    "grace": 30.0,
}
THROW = 0.5  # m/s: the pours start moving down at this speed, so that they land within a few ms
GLYCEROL = {"liquid.surface_tension": 0.07, "liquid.viscosity": 1.0}
FLOORED = {"liquid.contact_lubrication": "floored"}


@dataclass(frozen=True)
class Case:
    """One case of an axis: the swept setting as shown, its scene overrides, whether it lies in the
    issue's range or beyond it, and how its time step is set: None (auto), ("dt", f) an explicit
    numerics.dt of f x the stability bound, ("lift", f) the guard lifted, dt = f x the bound."""

    axis: str
    scenario: str
    setting: float
    overrides: dict
    beyond: bool = False
    dt: tuple | None = None


def _bed_gas(cfg: dict, u_over_umf: float, cell_diameters: float = 3.0) -> dict:
    """The gas overrides of the bed: inlet velocity in u_mf (Ergun at U_MF_VOIDAGE), square cells."""
    bed, r = cfg["bed"], thesis_material()["radius"]
    nx = max(2, round(bed["width"] / (cell_diameters * 2 * r)))
    return {"gas.inlet_velocity": u_over_umf * u_mf(), "gas.startup_time": 0.0,
            "gas.cells": [nx, round(bed["height"] / bed["width"] * nx)]}


def u_mf() -> float:
    m = thesis_material()
    return u_mf_ergun(m["radius"], m["density"], AIR["density"], AIR["viscosity"], U_MF_VOIDAGE)


def _walk(axis, scenario, values, overrides, beyond_from, dt=None):
    """The cases of one axis: values in order, from the safe end; those from index beyond_from on
    lie beyond the issue's range."""
    return [Case(axis, scenario, v, overrides(v), i >= beyond_from, dt(v) if dt else None)
            for i, v in enumerate(values)]


def _safety(f):
    return {"numerics.dt_safety": min(f, 1.0)}


def _dt_mode(f):
    return None if f <= 1 else ("dt", f) if f < 2 else ("lift", f)


def axes(cfg: dict, quick: bool) -> list[list[Case]]:
    """Every axis, each a list of cases from its safe end to its hard end."""
    pick = (lambda full, short: short) if quick else (lambda full, short: full)
    gas2 = _bed_gas(cfg, 2.0)
    dry_dt = pick([0.05, 0.2, 0.5, 1.0, 1.5, 2, 3, 5, 10, 20], [0.2, 1.0, 1.5, 20])
    gammas = pick([0.0, 0.001, 0.01, 0.03, 0.07, 0.2, 0.5, 1.0, 3.0, 10.0], [0.07])
    velocities = pick([0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 30.0], [2.0, 12.0])
    wet_dt = pick([0.2, 0.5, 1.0, 1.5, 2, 3, 5, 10, 20, 50, 100, 200], [1.0, 10])
    return [
        _walk("stiffness_scale", "pour", pick([1.0, 0.1, 0.01, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7], [1e-3, 1e-7]),
              lambda s: {"numerics.stiffness_scale": s}, pick(4, 1)),
        # dt / stability bound: dt_safety up to 1, then an explicit dt above the bound (refused),
        # then the guard lifted
        _walk("dt / bound (dry)", "pour", dry_dt, _safety, pick(4, 2), _dt_mode),
        _walk("dt / bound (glycerol)", "wet pour", wet_dt, lambda f: GLYCEROL | _safety(f), pick(3, 1),
              _dt_mode),
        _walk("dt / bound (glycerol, floored)", "wet pour", wet_dt, lambda f: GLYCEROL | FLOORED | _safety(f),
              pick(3, 1), _dt_mode),
        _walk("liquid viscosity (Pa s)", "wet pour", pick([1e-3, 1e-2, 0.1, 0.3, 1.0], [1e-3, 1.0]),
              lambda mu: {"liquid.surface_tension": 0.07, "liquid.viscosity": mu}, pick(5, 2)),
        _walk("surface tension (N/m), 2 u_mf", "bed", gammas, lambda g: gas2 | {"liquid.surface_tension": g},
              pick(5, 1)),
        _walk("gas velocity (u_mf)", "bed", velocities, lambda u: _bed_gas(cfg, u), pick(5, 1)),
        _walk("gas velocity (u_mf), SIMPLE", "bed", pick([2.0, 5.0, 8.0, 12.0, 20.0, 30.0], [5.0]),
              lambda u: _bed_gas(cfg, u) | {"numerics.gas_algorithm": "simple"}, pick(2, 1)),
        _walk("gas cell (d), 2 u_mf", "bed", pick([4.0, 3.0, 2.0, 1.5, 1.2, 1.0, 0.75, 0.5], [1.5]),
              lambda c: _bed_gas(cfg, 2.0, c), pick(4, 1)),
        [Case("corners (bed, each at once)", "bed", name, dict(gas, **{"run.duration": cfg["corner window"]}))
         for name, gas in corners(cfg, quick)],
    ]


def corners(cfg: dict, quick: bool) -> list[tuple[str, dict]]:
    """The hard corners of the issue at once, on the bed: strong and viscous bridges, fast gas,
    fine cells and the largest dt_safety."""
    glycerol = GLYCEROL | {"liquid.contact_lubrication": "floored"}
    cases = [
        ("water, 5 u_mf, 1.5 d", _bed_gas(cfg, 5.0, 1.5) | {"liquid.surface_tension": 0.07}),
        ("glycerol, 2 u_mf", _bed_gas(cfg, 2.0) | glycerol),
        ("glycerol, 5 u_mf, 1.5 d, dt_safety 1", _bed_gas(cfg, 5.0, 1.5) | glycerol | _safety(1.0)),
        ("gamma 1 N/m, 5 u_mf, 1.5 d, dt_safety 1",
         _bed_gas(cfg, 5.0, 1.5) | {"liquid.surface_tension": 1.0, "numerics.dt_safety": 1.0}),
    ]
    return cases[2:3] if quick else cases


def base_scene(cfg: dict, scenario: str, overrides: dict) -> Scene:
    """The scenario's scene with the case's overrides ("table.key": value)."""
    c, m = cfg[scenario], thesis_material()
    data = {
        "name": f"stability-{scenario.replace(' ', '-')}",
        "domain": {"width": c["width"], "height": c["height"], "thickness": 0.001},
        "particles": dict(m, count=c["particles"]),
        "numerics": {"stiffness_scale": STIFFNESS},
        "run": {"duration": c["window"], "settle_time": c.get("settle", 0.0) if overrides is None else 0.0},
        "output": {"snapshots": False},
    }
    if scenario != "bed":  # thrown at the floor from the lattice
        x = lattice(c["particles"], m["radius"], c["width"], c["height"], 0.001, 0)
        data["particles"].update(positions=x.tolist(), velocities=[[0.0, -THROW, 0.0]] * len(x))
    if scenario == "wet pour":
        data["liquid"] = {"surface_tension": 0.07}
    if scenario == "bed" and overrides is not None:
        data["gas"] = dict(AIR)
        data["liquid"] = {"added_at": "gas"}
    for key, value in (overrides or {}).items():
        table, name = key.split(".")
        data.setdefault(table, {})[name] = value
    if data.get("liquid", {}).get("surface_tension", 1.0) == 0.0:
        del data["liquid"]
    return Scene.from_dict(data)


def _bound(scene: Scene) -> float:
    """The scene's stability bound on dt (engine.choose_time_step: Rayleigh, Hertz, lubrication)."""
    liquid = Liquid.from_scene(scene) if "bridges" in scene.effects else None
    return choose_time_step(scene, Material.from_scene(scene), liquid)[1]["stability_bound"]


def _lift_guard(factor: float) -> None:
    """In this (child) process only: the engine's time step becomes factor x the stability bound,
    with no refusal."""
    real = engine_simulation.choose_time_step

    def forced(scene, material, liquid=None):
        _, info = real(scene, material, liquid)
        return factor * info["stability_bound"], info

    engine_simulation.choose_time_step = forced


class Books:
    """The energy and momentum books of a simulation, kept from its state at each sample."""

    def __init__(self, sim: Simulation):
        self.sim = sim
        s = sim.state
        self.scale = float(s.mass.sum() * sim.scene["domain"]["gravity"] * 2 * s.radius.max()) or 1.0
        self.e0, self.tol0 = self.energy()
        self.previous = (self.e0, self.tol0)
        self.gas_work = 0.0
        self.excess = -math.inf  # largest (rise - allowed) per sample, J
        self.created = -math.inf  # largest (rise - gas work) per sample, J
        self.momentum = 0.0
        self.speed = self.speed_now = float(np.linalg.norm(s.v, axis=1).max()) if s.n else 0.0
        self.events = self.bridge_events()
        q = sim.liquid
        self.f_c0 = (float(capillary_force(0.0, float(s.radius.max()), q.surface_tension, q.bridge_volume,
                                           q.contact_angle)) if q is not None else 0.0)

    def energy(self) -> tuple[float, float]:
        """(E, the spring energies in it). E is the mechanical energy with the kinetic energy of
        the mean of the two half-step velocities around the sample, v -+ dt/2 F/m, which velocity
        Verlet conserves to second order: the full-step kinetic energy plus dt^2 |F|^2 / (8 m)
        (with the full-step one, that boundary term would have to be allowed, and with the large
        lubrication forces of a wet bed at a large dt it hides an instability). The springs'
        energies are in E and in the tolerance: the incremental spring has no exact potential."""
        sim, s = self.sim, self.sim.state
        e_star, g_star = sim.contact.e_star, sim.contact.g_star
        energy = sim.kinetic_energy() + sim.scene["domain"]["gravity"] * float((s.mass * s.x[:, 1]).sum())
        springs = 0.0
        if len(s.pairs):
            a, b = s.pairs[:, 0], s.pairs[:, 1]
            ra, rb = s.radius[a], s.radius[b]
            h = np.linalg.norm(s.x[a] - s.x[b], axis=1) - ra - rb
            r_star = ra * rb / (ra + rb)
            alpha = np.clip(-h, 0.0, None)
            energy += float((0.4 * 4 / 3 * e_star * np.sqrt(r_star) * alpha**2.5).sum())
            springs += float((4 * g_star * np.sqrt(r_star * alpha) * (s.hist[:, :3] ** 2).sum(1)).sum())
            if sim.liquid is not None and s.hist.shape[1] > 3:
                on = s.hist[:, 3] != 0
                energy += self.capillary(h[on], 2 * ra[on] * rb[on] / (ra[on] + rb[on]))
        walls = s.wall_hist.reshape(s.n, 6, 3)
        for k in np.flatnonzero(sim.walls):
            axis = k // 2
            gap = s.x[:, axis] - sim.lo[axis] if k % 2 == 0 else sim.hi[axis] - s.x[:, axis]
            alpha = np.clip(s.radius - gap, 0.0, None)
            energy += float((0.4 * 4 / 3 * e_star * np.sqrt(s.radius) * alpha**2.5).sum())
            springs += float((4 * g_star * np.sqrt(s.radius * alpha) * (walls[:, k] ** 2).sum(1)).sum())
        verlet = float((sim.dt**2 * (s.f**2).sum(1) / (8 * s.mass)).sum())
        return energy + springs + verlet, springs

    def capillary(self, h: np.ndarray, radius: np.ndarray) -> float:
        """Sum of the bridges' capillary potentials U(h) = -int_h^h_c F_c (0 at rupture)."""
        q = self.sim.liquid
        if not h.size:
            return 0.0
        h_c = np.array([q.rupture_distance(r) for r in radius])

        def work(x):
            return np.array([capillary_work(xi, ri, q.surface_tension, q.bridge_volume, q.contact_angle)
                             for xi, ri in zip(x, radius, strict=True)], dtype=float)

        f0 = np.array([capillary_force(0.0, r, q.surface_tension, q.bridge_volume, q.contact_angle)
                       for r in radius])
        return float((work(np.clip(h, 0.0, None)) + f0 * np.minimum(h, 0.0) - work(h_c)).sum())

    def gas_power(self, drag: np.ndarray, v: np.ndarray) -> float:
        """sum F_gas . v with the frozen drag state of a gas interval (`exchange.frozen_gas_forces`)."""
        s = self.sim.state
        vol = 4.0 / 3.0 * math.pi * s.radius**3
        fx = drag[:, 0] * (drag[:, 1] - v[:, 0]) - vol * drag[:, 2]
        fy = drag[:, 0] * (drag[:, 3] - v[:, 1]) - vol * drag[:, 4]
        return float((fx * v[:, 0] + fy * v[:, 1] - drag[:, 0] * v[:, 2] ** 2).sum())

    def internal_force_residual(self) -> float:
        """|sum of the pair (and bridge) forces| / sum of their magnitudes, from the pair kernel on
        copies of the state's history (the state is not touched)."""
        sim, s = self.sim, self.sim.state
        if not len(s.pairs):
            return 0.0
        f, tq, hist = np.zeros_like(s.f), np.zeros_like(s.tq), s.hist.copy()
        args = (s.x, s.v, s.w, s.radius, s.mass, s.pairs, hist, f, tq, sim.contact)
        if sim.bridge is not None:
            film = sim.setup.film(sim.bridge, s.liquid.copy(), np.zeros(s.n), np.zeros(s.n))
            forces.pair_forces_wet(*args, sim.bridge, film, sim.dt, s.n)
        else:
            forces.pair_forces(*args, sim.dt, s.n)
        total = float(np.abs(f).sum())
        return float(np.abs(f.sum(0)).max()) / total if total > 0 else 0.0

    def bridge_events(self) -> int:
        return self.sim.bridges_formed + self.sim.bridges_ruptured

    def sample(self, gas_work: float = 0.0) -> None:
        """Book the interval since the last sample, in which the gas did `gas_work` on the particles.

        Each bridge formed or ruptured in it may add up to F_c(0) |dh| / 2: Verlet's half step of
        capillary work at the jump of the bridge's potential (T_form and T_rupt of
        tests/verification/test_bridges_dem.py's ledger), with |dh| <= 2 v dt and v at most twice
        the largest speed at either sample."""
        e, tol = self.energy()
        e_prev, tol_prev = self.previous
        rise = e - e_prev - gas_work
        speed = float(np.linalg.norm(self.sim.state.v, axis=1).max())
        events, self.events = self.bridge_events() - self.events, self.bridge_events()
        jumps = events * self.f_c0 * 2.0 * max(speed, self.speed_now) * self.sim.dt
        self.speed_now = speed
        allowed = tol + tol_prev + ROUND_OFF * abs(e) + GAS_WORK_SHARE * abs(gas_work) + jumps
        self.excess, self.created = max(self.excess, rise - allowed), max(self.created, rise)
        self.gas_work += gas_work
        self.previous = (e, tol)
        self.momentum = max(self.momentum, self.internal_force_residual())
        self.speed = max(self.speed, speed)

    def summary(self) -> dict:
        e_end = self.previous[0]
        return {
            "energy_excess": self.excess / self.scale,
            "energy_created": self.created / self.scale,
            "energy_dissipated": (self.e0 + self.gas_work - e_end) / self.scale,
            "gas_work": self.gas_work / self.scale,
            "momentum_residual": self.momentum,
            "v_max": self.speed,
        }


def finite(sim: Simulation) -> bool:
    s = sim.state
    ok = all(np.isfinite(a).all() for a in (s.x, s.v, s.w, s.f))
    if sim.gas is not None and sim.gas.active:
        g = sim.gas.state
        ok = ok and all(np.isfinite(a).all() for a in (g.p, g.ux, g.uy))
        ok = ok and math.isfinite(sim.gas.pressure_drop())
    return ok


def _start(case: Case, cfg: dict, settled) -> tuple[Simulation, dict]:
    """The case's simulation and the first columns of its row (raises SceneError if refused)."""
    scene = base_scene(cfg, case.scenario, case.overrides)
    bound = _bound(scene)
    row = {"stability_bound_s": bound}
    if case.dt is not None and case.dt[0] == "dt":
        scene = base_scene(cfg, case.scenario, dict(case.overrides, **{"numerics.dt": case.dt[1] * bound}))
    elif case.dt is not None:
        _lift_guard(case.dt[1])
    state = None
    if settled is not None:
        state = copy.deepcopy(settled)
        state.step, state.time = 0, 0.0
    sim = Simulation(scene, state)
    return sim, row


DT_MODES = {None: "auto", "dt": "explicit dt", "lift": "guard lifted"}


def _head(case: Case) -> dict:
    return {"axis": case.axis, "scenario": case.scenario, "setting": case.setting,
            "range": "beyond" if case.beyond else "issue"}


def run_case(case: Case, cfg: dict, settled, budget: float) -> dict:
    """One case, with its books: the row of the atlas."""
    wall0 = time.perf_counter()
    row = dict(_head(case), dt_mode=DT_MODES[case.dt[0] if case.dt else None])
    sim, books = None, None
    try:
        sim, first = _start(case, cfg, settled)
        row.update(first, dt_s=sim.dt, dt_over_bound=sim.dt / first["stability_bound_s"],
                   v_ref=sim.dt_info["reference_speed"])
        total = round(sim.scene["run"]["duration"] / sim.dt)
        chunk = sim.gas.substeps if sim.gas is not None else max(1, math.ceil(total / cfg["samples"]))
        status, message = "ok", ""
        while sim.state.step < total:
            drag, v0 = sim.state.gas_drag.copy(), sim.state.v.copy()
            sim.advance(min(chunk, total - sim.state.step))
            if not finite(sim):
                status, message = "silent NaN", f"non-finite state at step {sim.state.step}, no RunFailed"
                break
            if books is None:  # from the first sample on: the forces of the state at the start (and so
                books = Books(sim)  # its half-step velocities) predate the liquid and the gas at step 0
                continue
            work = 0.0
            if sim.gas is not None:  # trapezoid in time of sum F.v with the interval's frozen drag
                work = 0.5 * sim.gas.dt * (books.gas_power(drag, v0) + books.gas_power(drag, sim.state.v))
            books.sample(work)
            if time.perf_counter() - wall0 > budget:
                status, message = "timeout", f"stopped after {budget:.0f} s at t = {sim.state.time:.4g} s"
                break
    except SceneError as exc:
        status, message = "refused", f"SceneError: {exc}"
    except RunFailed as exc:
        status, message = "failed", f"RunFailed: {exc}"
    except (GasDiverged, GasNotConverged) as exc:
        status, message = "failed", f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # not a clear failure: the atlas says so
        status, message = "crashed", f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - wall0
    if sim is not None:
        s = sim.state
        row.update(steps=s.step, simulated_s=s.time, max_overlap=sim.max_overlap, finite=finite(sim))
        if books is not None:
            row.update(books.summary())
            row["v_max_over_v_ref"] = row["v_max"] / row["v_ref"]
            m = sim.material
            t_c = hertz_contact_time(m.mass / 2, m.radius / 2, m.pair_constants()[0], max(row["v_max"], 1e-3))
            row["steps_per_contact_at_v_max"] = t_c / sim.dt
        if sim.liquid is not None:
            row["bridges"] = int(np.count_nonzero(s.hist[:, 3])) if s.hist.shape[1] > 3 else 0
        if sim.gas is not None:
            gas = sim.gas
            row.update(gas_steps=gas.state.steps if gas.active else 0, gas_not_converged=gas.not_converged,
                       floor_hits=gas.floor_hits, gas_cells=f"{gas.grid.nx} x {gas.grid.ny}",
                       cell_diameters=gas.grid.dx / (2 * s.radius.max()),
                       pressure_drop_pa=gas.pressure_drop())
    if status == "ok":
        status, message = verdict(row)
    row.update(status=status, message=message)
    return row


def verdict(row: dict) -> tuple[str, str]:
    """The first criterion a finished run breaks, in the order of the module docstring."""
    if not row.get("finite", False):
        return "silent NaN", "non-finite state at the end without a RunFailed"
    if row["max_overlap"] >= OVERLAP_BOUND:
        return "overlap", (f"largest overlap {100 * row['max_overlap']:.2f} % of a diameter "
                           f">= {100 * OVERLAP_BOUND:g} %")
    if row.get("energy_excess", 0.0) > 0:
        return "energy", (f"mechanical energy rose {row['energy_created']:.3g} N m g d in one sample "
                          "beyond the gas's work on the particles: energy created")
    if row.get("momentum_residual", 0.0) > MOMENTUM_BOUND:
        return "momentum", f"internal forces sum to {row['momentum_residual']:.3g} of their magnitudes"
    if row.get("gas_not_converged", 0):
        return "gas not converged", (f"{row['gas_not_converged']} of {row['gas_steps']} gas steps did not "
                                     "converge")
    return "ok", ""


def _child(conn, case, cfg, settled, budget):
    try:
        conn.send(run_case(case, cfg, settled, budget))
    finally:
        conn.close()


def run_isolated(case: Case, cfg: dict, settled) -> dict:
    """run_case in a forked child; killed at 1.5 x the budget plus cfg["grace"] (a hang in compiled
    code, which the child's own clock cannot stop)."""
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    budget = cfg["timeout"]
    child = ctx.Process(target=_child, args=(send, case, cfg, settled, budget))
    wall0 = time.perf_counter()
    child.start()
    send.close()
    limit = 1.5 * budget + cfg["grace"]
    row = recv.recv() if recv.poll(limit) else None
    child.join(5.0)
    if child.is_alive():
        child.kill()
        child.join()
    if row is None:
        row = dict(_head(case), status="hang", wall_s=time.perf_counter() - wall0,
                   message=f"no result after {limit:.0f} s (exit code {child.exitcode}); killed")
    return row


def _warm(cfg: dict) -> None:
    """Compile (or load from the cache) every step variant in this process before the children
    fork, so that no child spends its clock on the JIT."""
    wet_gas = _bed_gas(cfg, 2.0) | {"liquid.surface_tension": 0.07}
    for scenario, overrides in (("pour", {}), ("wet pour", {}), ("bed", _bed_gas(cfg, 2.0)), ("bed", wet_gas),
                                ("bed", wet_gas | {"numerics.gas_algorithm": "simple"})):
        sim = Simulation(base_scene(cfg, scenario, overrides))
        sim.advance(2)
        Books(sim).sample()


def edges(rows: list[dict]) -> list[dict]:
    """Per axis: the first setting refused before it runs (SceneError), the first that runs and is
    not ok (with its status and message) and the last ok setting before it."""
    out = []
    for axis in dict.fromkeys(r["axis"] for r in rows):
        mine = [r for r in rows if r["axis"] == axis]
        refused = next((r for r in mine if r["status"] == "refused"), None)
        ran = [r for r in mine if r["status"] != "refused"]
        bad = next((i for i, r in enumerate(ran) if r["status"] != "ok"), len(ran))
        first = ran[bad] if bad < len(ran) else None
        out.append({"axis": axis, "last_ok": ran[bad - 1]["setting"] if bad else None,
                    "refused_from": refused["setting"] if refused else None,
                    "first_failing": first["setting"] if first else None,
                    "in_range": first["range"] if first else "-",
                    "status": first["status"] if first else "ok throughout",
                    "message": first["message"] if first else ""})
    return out


COLUMNS = {
    "setting": "setting",
    "range": "range",
    "dt_mode": "dt",
    "dt_over_bound": "dt/bound",
    "status": "status",
    "max_overlap": "overlap max (/d)",
    "energy_created": "E rise max (/Nmgd)",
    "energy_dissipated": "E lost (/Nmgd)",
    "momentum_residual": "internal F sum",
    "v_max_over_v_ref": "v_max/v_ref",
    "gas_not_converged": "gas not conv.",
    "floor_hits": "eps floor hits",
    "bridges": "bridges",
    "steps": "steps",
    "simulated_s": "simulated (s)",
    "wall_s": "wall (s)",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="studies/stability",
                        help="folder for atlas.csv, edges.csv, atlas.md, atlas.png")
    parser.add_argument("--quick", action="store_true", help="a few tiny cases (under a minute; for tests)")
    parser.add_argument("--timeout", type=float, help="wall seconds per case before it is stopped "
                        f"(default {FULL['timeout']:g}; --quick {QUICK['timeout']:g})")
    parser.add_argument("--no-figure", action="store_true", help="skip atlas.png")


def main(args: argparse.Namespace) -> int:
    wall0 = time.perf_counter()
    cfg = copy.deepcopy(QUICK if args.quick else FULL)
    if args.timeout:
        cfg["timeout"] = args.timeout
    _warm(cfg)
    settled, _ = settle(base_scene(cfg, "bed", None))
    settled.v[:] = 0.0
    settled.w[:] = 0.0
    rows = []
    for walk in axes(cfg, args.quick):
        for case in walk:
            rows.append(run_isolated(case, cfg, settled if case.scenario == "bed" else None))
            r = rows[-1]
            print(f"{case.axis} = {fmt(case.setting)}: {r['status']} ({r['wall_s']:.1f} s) "
                  f"{r['message'][:160]}", flush=True)
    found = edges(rows)
    text = report(rows, found, cfg, time.perf_counter() - wall0)
    out = write_study(args.out, {"atlas.csv": rows, "edges.csv": found}, {"atlas.md": text})
    if not args.no_figure:
        figure(rows, out / "atlas.png")
    return 0


def report(rows: list[dict], found: list[dict], cfg: dict, total: float) -> str:
    pour, wet, bed = cfg["pour"], cfg["wet pour"], cfg["bed"]
    lines = [
        "# Stability atlas",
        "",
        "Each axis walks one knob from its safe end to its hard end, the others at the base "
        f"(glass, d = 1 mm, stiffness_scale {STIFFNESS:g}, dt_safety 0.2, air); 'beyond' marks settings past "
        "the issue's range, walked to find the edge. Criteria and bounds: README.md. "
        f"u_mf = {u_mf():.3g} m/s (Ergun at eps {U_MF_VOIDAGE:g}).",
        "",
        f"- pour: {pour['particles']} dry spheres on the lattice in {1e3 * pour['width']:g} x "
        f"{1e3 * pour['height']:g} x 1 mm thrown at the floor at {THROW:g} m/s, {1e3 * pour['window']:g} ms "
        "(the landing);",
        f"- wet pour: {wet['particles']} spheres thrown likewise, with bridges from the start "
        "(gamma 0.07 N/m unless swept) in "
        f"{1e3 * wet['width']:g} x {1e3 * wet['height']:g} x 1 mm, {1e3 * wet['window']:g} ms;",
        f"- bed: {bed['particles']} spheres settled dry for {bed['settle']:g} s in {1e3 * bed['width']:g} x "
        f"{1e3 * bed['height']:g} x 1 mm, then {1e3 * bed['window']:g} ms of gas (cells 3 d, 2 u_mf unless "
        "swept), bridged at the gas start.",
        "",
        "## Edges",
        "",
        markdown(found, {"axis": "axis", "refused_from": "refused from", "last_ok": "last ok run",
                         "first_failing": "first failing run", "in_range": "range", "status": "status",
                         "message": "error"}),
        "",
    ]
    for axis in dict.fromkeys(r["axis"] for r in rows):
        mine = [r for r in rows if r["axis"] == axis]
        lines += [f"## {axis} ({mine[0]['scenario']})", "", markdown(mine, COLUMNS), ""]
        lines += [f"- {fmt(r['setting'])}: {r['message']}" for r in mine if r["message"]]
        lines.append("")
    lines += [f"Code: {code_version()}. Total wall time {total:.0f} s (each case in its own process; "
              "the machine's other work slows it).", ""]
    return "\n".join(lines)


STATUS_COLOURS = {"ok": "tab:green", "overlap": "tab:orange", "energy": "tab:purple", "momentum": "tab:pink",
                  "gas not converged": "tab:olive", "refused": "tab:gray", "failed": "tab:red",
                  "timeout": "tab:brown", "hang": "black", "silent NaN": "black", "crashed": "black"}


def figure(rows: list[dict], path) -> None:
    """One panel per axis: the largest overlap of each case against its setting, coloured by status."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["axis"] for r in rows))
    cols = 2
    nrows = math.ceil(len(names) / cols)
    fig, axs = plt.subplots(nrows, cols, figsize=(11, 2.8 * nrows), squeeze=False)
    for ax, name in zip(axs.flat, names, strict=False):
        mine = [r for r in rows if r["axis"] == name]
        x = np.arange(len(mine))
        y = [max(r.get("max_overlap", math.nan) or math.nan, 1e-6) for r in mine]
        ax.bar(x, y, color=[STATUS_COLOURS.get(r["status"], "black") for r in mine])
        for xi, r in zip(x, mine, strict=True):
            ax.text(xi, 1.3e-6, r["status"], rotation=90, fontsize=7, va="bottom", ha="center")
        first_beyond = next((i for i, r in enumerate(mine) if r["range"] == "beyond"), None)
        if first_beyond is not None:
            ax.axvline(first_beyond - 0.5, color="k", ls=":", lw=1)
        ax.axhline(OVERLAP_BOUND, color="tab:orange", lw=0.8)
        ax.axhline(OVERLAP_LIMIT, color="tab:red", lw=0.8)
        ax.set_yscale("log")
        ax.set_ylim(1e-6, 1.0)
        ax.set_xticks(x, [fmt(r["setting"]).replace(", ", "\n") for r in mine], fontsize=7)
        ax.set_title(f"{name} ({mine[0]['scenario']})", fontsize=9)
        ax.set_ylabel("overlap max / d", fontsize=8)
    for ax in list(axs.flat)[len(names):]:
        ax.axis("off")
    fig.suptitle("Stability atlas: largest overlap per case, coloured by status "
                 "(dotted: beyond the issue's range; lines: 5 % bound, 10 % engine stop)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
