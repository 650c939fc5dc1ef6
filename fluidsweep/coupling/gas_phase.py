"""The gas as a stage of one simulation: its grid and state, the fields particles sample, the step.

A gas step, every `numerics.gas_substeps` DEM steps, maps the particles to eps and to the
semi-implicit drag coefficients at their positions and velocities of that moment (with the K each
particle felt since the last gas step, so the exchange is Newton's third law), advances the gas by
gas_substeps x dt_DEM, refreshes the fields and takes each particle's drag state: K at its
interpolated eps and slip, and the gas velocity and pressure gradient at its position
(`exchange.drag_state`). Until the next gas step every DEM step applies K (u - v) - V_p grad p at
the particle's current velocity v (PHYSICS.md 7; `exchange.frozen_gas_forces`). A scene without
[gas] builds none of this.
"""

from __future__ import annotations

import math

import numpy as np

from fluidsweep import sizes
from fluidsweep.coupling.exchange import drag_state, gas_coefficients, particle_fields, void_fraction
from fluidsweep.dem.records import GasCoupling
from fluidsweep.gas import GasProperties, GasState, Grid, SimpleControls, pressure_drop, step
from fluidsweep.physics.drag import DRAG_LAWS, particle_drag_coefficient

# Cells narrower than this many particle diameters are allowed with a warning: the void fraction of
# a cell then swings with single particles (the usual rule is cells of at least 3 diameters).
MIN_CELL_DIAMETERS = 3.0
# numerics.gas_substeps = "auto": the gas step is the largest multiple of the DEM step that keeps
# the gas Courant number, with the interstitial velocity of a packed bed U / EPS_PACKED, at most
# AUTO_COURANT, and stays below AUTO_RELAXATION of a particle's drag relaxation time m / K in that
# bed. `bench gas` measured substeps 5 to 50 (Courant 0.012 to 0.12 by this rule) and tolerance
# to 1e-3 within the repeat's noise on the bed pressure drop.
AUTO_COURANT = 0.1
AUTO_RELAXATION = 0.1
EPS_PACKED = 0.4


def choose_substeps(scene, dem_dt: float) -> tuple[int, str]:
    """(DEM steps per gas step, the rule that set it) for numerics.gas_substeps."""
    setting = scene["numerics"]["gas_substeps"]
    if setting != "auto":
        return int(setting), "set in the scene"
    g, d, p = scene["gas"], scene["domain"], scene["particles"]
    nx, ny = g["cells"]
    cell = min(d["width"] / nx, d["height"] / ny)
    u = abs(g["inlet_velocity"]) / EPS_PACKED
    bounds = {f"gas Courant number {AUTO_COURANT:g} at U / {EPS_PACKED:g}":
              AUTO_COURANT * cell / u if u > 0 else math.inf}
    if p["count"]:
        r = sizes.radius_range(scene)[0]  # the smallest sphere relaxes fastest (m / K ~ d^2)
        law = DRAG_LAWS.index(g["drag"])
        k = particle_drag_coefficient(EPS_PACKED, u, r, g["density"], g["viscosity"], law)
        bounds[f"{AUTO_RELAXATION:g} of the drag relaxation time"] = (
            AUTO_RELAXATION * p["density"] * 4.0 / 3.0 * math.pi * r**3 / k)
    rule = min(bounds, key=bounds.get)
    if math.isinf(bounds[rule]):
        return 1, "no gas flow and no particles: one DEM step"
    return max(1, math.floor(bounds[rule] / dem_dt)), rule


class GasPhase:
    """The gas of a scene's [gas] table, coupled to the particles from `start()` on."""

    def __init__(self, scene, dem_dt: float):
        g, d, n = scene["gas"], scene["domain"], scene["numerics"]
        nx, ny = g["cells"]
        self.grid = Grid(nx, ny, d["width"], d["height"], d["thickness"])
        self.props = GasProperties(g["density"], g["viscosity"], g["inlet_velocity"], d["gravity"])
        self.controls = SimpleControls(
            alpha_u=n["gas_relaxation_velocity"], alpha_p=n["gas_relaxation_pressure"],
            tol=n["gas_tolerance"], max_iter=n["gas_max_iterations"], algorithm=n["gas_algorithm"],
            correctors=n["gas_piso_correctors"], pressure_solver=n["gas_pressure_solver"])
        self.substeps, self.substeps_rule = choose_substeps(scene, dem_dt)
        self.dt = self.substeps * dem_dt
        self.law = DRAG_LAWS.index(g["drag"])
        self.floor = g["void_fraction_floor"]
        self.coupling = GasCoupling(self.grid.dx, self.grid.dy, g["density"], g["viscosity"], self.law)
        self.state: GasState | None = None  # None until the gas starts
        self.floor_hits = 0  # cells clipped at the floor, summed over gas steps
        self.not_converged = 0  # gas steps whose SIMPLE stopped at its iteration cap
        self.last_report = None
        self.fields = None  # eps, u_x, dp/dx, u_y, dp/dy on their node sets, once the gas is on
        cell = min(self.grid.dx, self.grid.dy)
        diameter = 2.0 * sizes.radius_range(scene)[1]  # the largest sphere's
        self.warnings = []
        if scene["particles"]["count"] and cell < MIN_CELL_DIAMETERS * diameter:
            self.warnings.append(
                f"gas cells are {cell / diameter:.2g} particle diameters wide, below the usual "
                f"{MIN_CELL_DIAMETERS:g}: the void fraction swings with single particles; "
                "use fewer gas.cells for a smoother coupling")

    @property
    def active(self) -> bool:
        return self.state is not None

    def start(self, x, v, radius) -> np.ndarray:
        """Switch the gas on: plug flow through the bed as it is, then one gas step; returns the
        particles' drag state (`exchange.drag_state`) for the DEM steps that follow."""
        eps, _ = void_fraction(x, radius, self.grid.nx, self.grid.ny, self.grid.dx, self.grid.dy,
                               self.grid.depth, self.floor)
        self.state = GasState.new(self.grid, eps, self.props.inlet_velocity)
        self._refresh()
        return self.step(x, v, radius, self.drag_state(x, v, radius)[:, 0])

    def restore(self, state: GasState) -> None:
        """Continue from a checkpointed gas state."""
        self.state = state
        self._refresh()

    def step(self, x, v, radius, k) -> np.ndarray:
        """One gas step of gas_substeps DEM steps with the particles as they are now and the drag
        coefficients k they felt since the last one (the gas takes their reaction); returns the
        particles' new drag state."""
        self.advance(x, v, radius, k)
        return self.drag_state(x, v, radius)

    def advance(self, x, v, radius, k) -> None:
        """`step` without the drag state."""
        g, s = self.grid, self.state
        eps, hits = void_fraction(x, radius, g.nx, g.ny, g.dx, g.dy, g.depth, self.floor)
        self.floor_hits += hits
        kx, kvx, ky, kvy = gas_coefficients(x, v, np.ascontiguousarray(k), g.nx, g.ny, g.dx, g.dy, g.depth)
        self.last_report = step(g, s, self.dt, self.props, eps, s.eps, kx, ky, kvx, kvy, self.controls)
        self.not_converged += not self.last_report.converged
        self._refresh()

    def drag_state(self, x, v, radius) -> np.ndarray:
        """(K, u_x, dp/dx, u_y, dp/dy) of each particle from the current fields."""
        return drag_state(x, v, radius, *self.fields, *self.coupling)

    def _refresh(self) -> None:
        s = self.state
        ux_in, gpx, uy_in, gpy = particle_fields(s.p, s.ux, s.uy, self.grid.dx, self.grid.dy)
        self.fields = (np.ascontiguousarray(s.eps), ux_in, gpx, uy_in, gpy)

    def pressure_drop(self) -> float:
        return pressure_drop(self.grid, self.state) if self.active else float("nan")
