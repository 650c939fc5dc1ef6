"""The stepper of one simulation, assembled from the scene's effects.

`Setup` reads the scene once, `Scene.effects` included: a scene with particles has the DEM (`dem`);
one with particles and a liquid of non-zero surface tension has liquid bridges (`bridges`): a wider
pair list (out to the rupture distance), a fourth history column (the bridge flag), the wet pair
kernel and the lubrication bound in the time step; with liquid.conserve (`conserved_liquid`) also
each particle's liquid (`DemState.liquid`, `records.Film`) and each bridge's own volume, rupture
distance and fit coefficients (history columns 4-9); with liquid.wall_bridges (`wall_bridges`)
each particle's bridge with each wall (`DemState.wall_bridge`, `records.WallBridges`) and a wall
list out to their rupture distance; one with a [gas] table has the gas (`gas`). An
effect the scene lacks is passed to the kernels as its record's OFF value, so its branch is not
compiled into the step (`dem.records`).

`Simulation` steps on one rank; `parallel.simulation.ParallelSimulation` steps on slabs over MPI
ranks with this module's `Setup` and `schedule`. Both are `Stepper`s, the protocol the run loop
(`engine.run`) drives.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np

from fluidsweep import sizes
from fluidsweep.coupling.gas_phase import GasPhase
from fluidsweep.dem import forces, integrate
from fluidsweep.dem.fill import lattice
from fluidsweep.dem.neighbors import SEARCHES, build_pairs
from fluidsweep.dem.records import (
    Box,
    BridgeParams,
    ContactParams,
    Film,
    Lists,
    Particles,
    Stepping,
    WallBridges,
)
from fluidsweep.dem.state import DemState
from fluidsweep.errors import RunFailed, SceneError
from fluidsweep.materials import Liquid, Material, auto_time_step
from fluidsweep.physics.bridges import wall_rupture_distance
from fluidsweep.scene import Scene

OVERLAP_LIMIT = 0.10  # a run stops when any overlap exceeds 10 % of a diameter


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
    """Explicit positions and velocities from the scene, or the perturbed lattice at rest; the
    radii of particles.radius_distribution where the scene has one (`sizes.radii`)."""
    d, p = scene["domain"], scene["particles"]
    radius = sizes.radii(scene)
    if p["positions"] is not None:
        x = np.asarray(p["positions"], dtype=float).reshape(-1, 3)
    else:
        mixed = isinstance(radius, np.ndarray)
        x = lattice(p["count"], sizes.radius_range(scene)[1], d["width"], d["height"], d["thickness"],
                    scene["run"]["seed"], radius if mixed else None)
    v = np.asarray(p["velocities"], dtype=float).reshape(-1, 3) if p["velocities"] else 0 * x
    return DemState.new(x, v, radius, p["density"])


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


class Setup:
    """What the scene fixes for the whole run: its effects, the material and liquid, the time
    step, the kernels' records and the steps at which the liquid and the gas come in."""

    def __init__(self, scene: Scene, state: DemState):
        d, p, n, r = scene["domain"], scene["particles"], scene["numerics"], scene["run"]
        self.scene = scene
        self.effects = scene.effects
        wet = "bridges" in self.effects
        self.material = Material.from_scene(scene)
        self.liquid = Liquid.from_scene(scene) if wet else None
        self.dt, self.dt_info = choose_time_step(scene, self.material, self.liquid)
        self.planar = is_planar(scene, state)
        self.box = Box(np.zeros(3), np.array([d["width"], d["height"], d["thickness"]]),
                       np.array([0.0, -d["gravity"], 0.0]),
                       np.array([True, True, True, True, not self.planar, not self.planar]))
        self.contact = self.material.contact_params() if "dem" in self.effects else ContactParams.OFF
        self.bridge = self.liquid.bridge_params() if wet else BridgeParams.OFF
        self.conserve = "conserved_liquid" in self.effects
        wet_width = forces.HIST_CONSERVED if self.conserve else forces.HIST_WET
        self.hist_width = wet_width if wet else forces.HIST_DRY
        skin = n["neighbor_skin"] * 2.0 * p["radius"]
        # the largest bridge (harmonic mean) radius, and the largest wall bridge, are the largest sphere's
        r_max = float(state.radius.max()) if state.n else p["radius"]
        reach = skin + (self.liquid.rupture_distance(r_max) if wet else 0.0)
        n_ids = int(state.ids.max()) + 1 if state.n else 1
        self.wall_bridges = "wall_bridges" in self.effects
        q = scene["liquid"]
        wall_reach = skin + (float(wall_rupture_distance(r_max, q["bridge_volume"], q["contact_angle"]))
                             if self.wall_bridges else 0.0)
        self.stepping = Stepping(self.dt, skin, reach, SEARCHES.index(n["neighbor_search"]), n_ids,
                                 OVERLAP_LIMIT, wall_reach)
        self.settle_steps = round(r["settle_time"] / self.dt)  # the gas starts here
        # liquid.added_at = "gas": the bed settles dry (the dry kernel on the wet pair list) and
        # the bridges form at the gas start, the end of settling (`Simulation.add_liquid`)
        late = wet and scene["liquid"]["added_at"] == "gas"
        self.wet_start_step = self.settle_steps if late else -1

    def film(self, bridge: BridgeParams | None, liquid: np.ndarray, change: np.ndarray,
             deficit: np.ndarray) -> Film | None:
        """The conserved liquid's record over these arrays while the bridges are on (`bridge`),
        else OFF: a scene without liquid.conserve never has one."""
        if not self.conserve or bridge is BridgeParams.OFF:
            return Film.OFF
        q = self.scene["liquid"]
        return Film(liquid, change, deficit, float(q["contact_angle"]), float(q["bridge_volume"]))

    def walls(self, bridge: BridgeParams | None, state: np.ndarray, counts: np.ndarray) -> WallBridges | None:
        """The wall bridges' record over an (n, 6, 7) state (a view of it) and a counter pair while
        the bridges are on, else OFF: a scene without liquid.wall_bridges never has one."""
        if not self.wall_bridges or bridge is BridgeParams.OFF:
            return WallBridges.OFF
        q = self.scene["liquid"]
        return WallBridges(state.reshape(-1, forces.WALL_BRIDGE_WIDTH), counts, float(q["bridge_volume"]),
                           float(q["contact_angle"]))

    def bridge_at(self, step: int) -> BridgeParams | None:
        """The bridge record of a state at `step`: OFF until the wet start. A state resumed at the
        wet start itself forms its bridges again, to the same pairs."""
        return self.bridge if step > self.wet_start_step else BridgeParams.OFF

    def starts(self, step: int) -> list[int]:
        """The steps from `step` on at which the step's kernels change: `step` and the ends of
        settling where the liquid or the gas comes in later."""
        later = {self.wet_start_step} if self.liquid is not None else set()
        if "gas" in self.effects:
            later.add(self.settle_steps)
        return [step] + sorted(s for s in later if s > step)

    def variants(self, step: int, drag: np.ndarray) -> list[tuple[BridgeParams | None, np.ndarray | None]]:
        """The (bridge record, drag state) the step kernels take in each phase from `step` on
        (`starts`): the bridges OFF before the wet start, the drag OFF before the gas starts."""
        wet, gas = self.liquid is not None, "gas" in self.effects
        return [(self.bridge if wet and p >= self.wet_start_step else BridgeParams.OFF,
                 drag if gas and p >= self.settle_steps else None) for p in self.starts(step)]


class Counts(NamedTuple):
    """A stepper's counters: contacts now, the worst overlap ratio since the last output, list
    rebuilds, bridges formed and ruptured (by this stepper)."""

    contacts: int
    max_overlap: float
    rebuilds: int
    bridges_formed: int
    bridges_ruptured: int
    wall_bridges_formed: int = 0
    wall_bridges_ruptured: int = 0


class Stepper(Protocol):
    """What the run loop drives. After `sync()` the root rank holds the whole `state` in id order
    and every rank the summed counters; the attributes below are the scene's (`Setup`)."""

    scene: Scene
    setup: Setup
    material: Material
    liquid: Liquid | None
    gas: GasPhase | None
    dt: float
    dt_info: dict
    hi: np.ndarray
    planar: bool
    state: DemState
    root: bool
    ranks: int
    max_overlap: float  # the run loop resets it at each output

    def advance(self, nsteps: int) -> None: ...

    def sync(self) -> None: ...

    def decomposition(self) -> dict: ...

    def counts(self) -> Counts: ...

    def colour_by_side(self) -> None: ...


class Stage(Protocol):
    """The parts of a stepper that `schedule` calls."""

    setup: Setup
    state: DemState
    gas: GasPhase | None
    bridge: BridgeParams | None

    def dem_steps(self, nsteps: int) -> None: ...

    def add_liquid(self) -> None: ...

    def gas_start(self) -> None: ...

    def gas_step(self) -> None: ...


def schedule(stage: Stage, nsteps: int) -> None:
    """Advance by nsteps DEM steps: the liquid added at the wet start, the gas started at the end
    of settling and stepped every gas_substeps DEM steps from then on."""
    s, gas, setup = stage.state, stage.gas, stage.setup
    target = s.step + nsteps
    while True:
        dry = stage.bridge is BridgeParams.OFF
        if setup.liquid is not None and dry and s.step >= setup.wet_start_step:
            stage.add_liquid()
        if gas is not None and not gas.active and s.step >= setup.settle_steps:
            stage.gas_start()
        if s.step >= target:
            return
        n = target - s.step
        if stage.bridge is BridgeParams.OFF and setup.liquid is not None:
            n = min(n, setup.wet_start_step - s.step)
        if gas is not None:
            if gas.active:
                n = min(n, gas.substeps - (s.step - setup.settle_steps) % gas.substeps)
            else:
                n = min(n, setup.settle_steps - s.step)
        stage.dem_steps(n)
        if gas is not None and gas.active and (s.step - setup.settle_steps) % gas.substeps == 0:
            stage.gas_step()


def warm_up(make: Callable[[DemState], Stepper], state: DemState) -> None:
    """Compile every kernel a run from `state` will use: a scratch stepper made from `state` (a
    copy: it is stepped) takes one step at each of `Setup.starts` (a gas start included), so
    that no timed step compiles."""
    scratch = make(state)
    for step in scratch.setup.starts(state.step):
        scratch.state.step = step
        scratch.state.time = step * scratch.dt
        try:
            scratch.advance(1)
        except RuntimeError:  # RunFailed, or the gas's on a bed not yet settled: the run will say
            return


def failure_message(setup: Setup, state: DemState, status: int, pid: int, position, worst: float) -> str:
    """The RunFailed message of a kernel's status code at particle `pid`."""
    where = f"at step {state.step} (t = {state.time:.6g} s), particle {pid}"
    bound = setup.dt_info["stability_bound"]
    dt_hint = (
        f"the time step may be too large (dt = {setup.dt:.3g} s, stability bound "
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


def kinetic_energy(state: DemState) -> float:
    """Translational plus rotational kinetic energy of the particles, J."""
    s = state
    return float(integrate.kinetic_energy(s.v, s.w, s.mass, s.inertia)) if s.n else 0.0


def liquid_volume_total(state: DemState) -> float:
    """The liquid in the particles plus the bridges' and the wall bridges' (m^3, summed exactly:
    `math.fsum`), of a state with a conserved liquid."""
    walls = state.wall_bridge[:, :, 1].ravel() if state.wall_bridge.shape[2] else []
    return math.fsum(state.liquid) + math.fsum(state.hist[:, 4]) + math.fsum(walls)


def liquid_deficit(state: DemState) -> float:
    """The liquid created to keep overdrawn particles' at 0 (m^3, `math.fsum` of each particle's:
    the serial value on any number of ranks), of a state with a conserved liquid: the liquid in the
    particles plus the bridges is the initial plus this (`forces.settle_film`)."""
    return math.fsum(state.liquid_deficit)


def deficit_warning(state: DemState) -> str:
    """The run's warning once its liquid deficit is above 0: how much, on how many particles, and
    what to change."""
    created = liquid_deficit(state)
    share = created / (liquid_volume_total(state) - created)
    return (f"liquid.conserve: by t = {state.time:.4g} s the bridges formed at once on "
            f"{np.count_nonzero(state.liquid_deficit)} particle(s) claimed more than all their liquid "
            f"(the film caps of their neighbours overlap), and {created:.3g} m^3 ({share:.2g} of the "
            "liquid) was created to keep theirs at 0 (liquid_deficit_m3); use a smaller radius ratio "
            "(particles.radius_distribution) or less overlap (a larger numerics.stiffness_scale)")


def wall_bridge_count(state: DemState) -> int:
    """The bridges between the particles and the walls now (liquid.wall_bridges)."""
    return int(np.count_nonzero(state.wall_bridge[:, :, 0])) if state.wall_bridge.shape[2] else 0


def bridge_counts(state: DemState, wet: bool) -> np.ndarray:
    """Each particle's number of liquid bridges (the state's order); zeros in a dry scene."""
    if not wet:
        return np.zeros(state.n, dtype=np.int32)
    on = state.pairs[state.hist[:, 3] != 0.0]
    return np.bincount(on.ravel(), minlength=state.n).astype(np.int32)


def _history_columns(hist: np.ndarray, width: int) -> np.ndarray:
    """The pair history with `width` columns: the tangential spring (columns 0-2) kept, the bridge
    column (3) added empty (dry -> wet: no bridge until the pair touches) or dropped (wet -> dry)."""
    out = np.zeros((len(hist), width))
    k = min(width, hist.shape[1])
    out[:, :k] = hist[:, :k]
    return out


def attach_setup(stepper, scene: Scene, state: DemState | None, gas_state, gas_phase) -> Setup:
    """What every stepper holds: its Setup and the constants a run reads from it, the state (the
    pour's when None), the liquid of its phase, the gas (`gas_phase(scene, dt)`, restored from
    `gas_state` when resumed after the gas start) and zeroed counters of its own steps."""
    state = state if state is not None else initial_state(scene)
    stepper.setup = setup = Setup(scene, state)
    stepper.scene, stepper.material, stepper.liquid = scene, setup.material, setup.liquid
    stepper.dt, stepper.dt_info, stepper.planar = setup.dt, setup.dt_info, setup.planar
    if state.hist.shape[1] != setup.hist_width:  # a state of a dry scene going on wet, or back
        state.hist = _history_columns(state.hist, setup.hist_width)
    walls = forces.WALL_BRIDGE_WIDTH if setup.wall_bridges else 0
    if state.wall_bridge.shape[2] != walls:  # a state of a scene without wall bridges, or back
        state.wall_bridge = np.zeros((state.n, 6, walls))
    if setup.conserve and state.step == 0 and not state.liquid.any():  # a new state: liquid.content
        state.liquid = scene["liquid"]["content"] * (4.0 / 3.0 * math.pi * state.radius**3)
    stepper.state = state
    stepper.bridge = setup.bridge_at(state.step)
    stepper.gas = gas_phase(scene, setup.dt) if "gas" in setup.effects else None
    if gas_state is not None:  # resumed after the gas had started
        stepper.gas.restore(gas_state)
        if state.n and not state.gas_drag.any():  # a checkpoint from before the drag state
            state.gas_drag = stepper.gas.drag_state(state.x, state.v, state.radius)
    stepper.rebuilds = 0
    stepper.max_overlap = 0.0
    stepper.contacts = 0
    stepper.bridges_formed = 0  # by this stepper's steps (on K ranks: summed over them at `sync`)
    stepper.bridges_ruptured = 0
    stepper.wall_counts = np.zeros(2)  # wall bridges formed, ruptured (records.WallBridges)
    return setup


class Simulation:
    """One simulation on one rank: the state and the compiled step assembled for the scene's
    effects (a `Stepper`)."""

    root = True  # this rank writes the outputs
    ranks = 1

    def __init__(self, scene: Scene, state: DemState | None = None, gas_state=None):
        setup = attach_setup(self, scene, state, gas_state, GasPhase)
        state = self.state
        self.lo, self.hi, self.walls = setup.box.lo, setup.box.hi, setup.box.walls
        self.reach = setup.stepping.reach
        self.contact = setup.contact
        self.inv_mass = 1.0 / state.mass
        self.inv_inertia = 1.0 / state.inertia
        self._change = np.zeros(state.n)  # the Film's scratch
        if state.step == 0:
            self._prime()
        else:  # resumed: the wall list is a function of the positions at the last build
            self.wall_list = forces.wall_candidates(state.x_build, state.radius, self.walls, self.lo,
                                                    self.hi, setup.stepping.wall_reach)
        if state.n:  # compile the step of each phase (`warm_up` compiles the rest of a run)
            lists = Lists(state.pairs, state.hist, self.wall_list)
            for bridge, drag in setup.variants(state.step, state.gas_drag):
                integrate.entry_point(integrate.advance, self._particles(), lists, setup.box, setup.stepping,
                                      self.contact, bridge, drag, self._film(bridge), self._walls(bridge), 0)
        schedule(self, 0)  # what is due now: the gas and the liquid of a run without settling

    def _particles(self) -> Particles:
        s = self.state
        return Particles(s.x, s.v, s.w, s.f, s.tq, s.radius, s.mass, s.ids, self.inv_mass, self.inv_inertia,
                         s.wall_hist.reshape(-1, 3), s.x_build)

    def _film(self, bridge) -> Film | None:
        s = self.state
        return self.setup.film(bridge, s.liquid, self._change, s.liquid_deficit)

    def _walls(self, bridge) -> WallBridges | None:
        s = self.state
        return self.setup.walls(bridge, s.wall_bridge, self.wall_counts)

    def _prime(self) -> None:
        """Build the lists and the forces at the initial state."""
        s, st = self.state, self.setup.stepping
        s.pairs = build_pairs(st.search, s.x, s.radius, s.ids, st.n_ids, st.reach, self.lo, self.hi, s.n)
        s.hist = np.zeros((len(s.pairs), self.setup.hist_width))
        s.x_build[:] = s.x
        self.wall_list = forces.wall_candidates(s.x, s.radius, self.walls, self.lo, self.hi, st.wall_reach)
        worst, _, self.contacts, formed, _ = integrate.compute_forces(
            self._particles(), Lists(s.pairs, s.hist, self.wall_list), self.setup.box, self.contact,
            self.bridge, None, self._film(self.bridge), self._walls(self.bridge), self.dt, s.n)
        self.bridges_formed += formed
        self.max_overlap = max(self.max_overlap, worst)

    def advance(self, nsteps: int) -> None:
        """Advance by nsteps DEM steps (`schedule`); raise RunFailed if the state becomes unphysical."""
        schedule(self, nsteps)

    def add_liquid(self) -> None:
        """liquid.added_at = "gas": switch to the wet kernel and bridge every listed pair whose
        surface separation is at most S_o (liquid.min_separation), the asperity size below which
        the model takes surfaces as touching (`forces.form_bridges`)."""
        s = self.state
        self.bridge = self.setup.bridge
        self.bridges_formed += forces.form_bridges(s.x, s.radius, s.pairs, s.hist, self.liquid.min_separation,
                                                   s.n, self._film(self.bridge))

    def gas_start(self) -> None:
        s = self.state
        s.gas_drag = self.gas.start(s.x, s.v, s.radius)

    def gas_step(self) -> None:
        s = self.state
        s.gas_drag = self.gas.step(s.x, s.v, s.radius, s.gas_drag[:, 0])

    def sync(self) -> None:
        """Make `state` and the counters whole on the root rank (here they always are)."""

    def decomposition(self) -> dict:
        """How the run is split over MPI ranks (nothing on one rank)."""
        return {}

    def counts(self) -> Counts:
        return Counts(self.contacts, self.max_overlap, self.rebuilds, self.bridges_formed,
                      self.bridges_ruptured, *self.wall_counts.astype(int).tolist())

    def colour_by_side(self) -> None:
        """End of settling: colour the bed by side for the mixing measurement (thesis 4.2)."""
        s = self.state
        s.color[:] = (s.x[:, 0] >= 0.5 * self.hi[0]).astype(np.int8)

    def dem_steps(self, nsteps: int) -> None:
        s = self.state
        if s.n == 0:
            s.step += nsteps
            s.time = s.step * self.dt
            return
        drag = s.gas_drag if self.gas is not None and self.gas.active else None
        lists, done, rebuilds, worst, contacts, formed, ruptured, status, bad = integrate.advance(
            self._particles(), Lists(s.pairs, s.hist, self.wall_list), self.setup.box, self.setup.stepping,
            self.contact, self.bridge, drag, self._film(self.bridge), self._walls(self.bridge), nsteps)
        s.pairs, s.hist, self.wall_list = lists
        s.step += done
        s.time = s.step * self.dt
        self.rebuilds += rebuilds
        self.bridges_formed += formed
        self.bridges_ruptured += ruptured
        if done:
            self.contacts = contacts
        self.max_overlap = max(self.max_overlap, worst)
        if status != integrate.OK:
            raise RunFailed(failure_message(self.setup, s, status, int(s.ids[bad]) if bad >= 0 else -1,
                                            s.x[bad].tolist() if bad >= 0 else None, worst))

    def bridge_counts(self) -> np.ndarray:
        """Each particle's number of liquid bridges (local order); zeros in a dry scene."""
        return bridge_counts(self.state, self.liquid is not None)

    def kinetic_energy(self) -> float:
        return kinetic_energy(self.state)
