"""Particle state: stacked arrays (positions x[n, 3], ...) plus the Verlet pair list and its history.

Everything a run needs to continue exactly lives here, so a checkpoint is this object written out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np


@dataclass
class DemState:
    ids: np.ndarray  # int64 (n,), global particle ids 0..n_ids-1
    x: np.ndarray  # (n, 3) positions, m
    v: np.ndarray  # (n, 3) velocities, m/s
    w: np.ndarray  # (n, 3) angular velocities, rad/s
    radius: np.ndarray  # (n,)
    mass: np.ndarray  # (n,)
    color: np.ndarray  # int8 (n,): 0 left of x = W/2, 1 right, set when the gas starts
    wall_hist: np.ndarray  # (n, 6, 3) tangential springs against the six walls
    pairs: np.ndarray  # int32 (p, 2) Verlet list, ids[a] < ids[b]
    hist: np.ndarray  # (p, 3) tangential spring of each pair (wet: 4 or 10 columns, dem.forces)
    x_build: np.ndarray  # (n, 3) positions at the last list build
    f: np.ndarray  # (n, 3) force at the current positions
    tq: np.ndarray  # (n, 3) torque
    # (n, 5) the gas's grip on each particle since the last gas step: K, u_x, dp/dx, u_y, dp/dy
    # (coupling.exchange.drag_state); zeros before the gas starts
    gas_drag: np.ndarray | None = None
    # (n,) each particle's free liquid, m^3, with liquid.conserve (records.Film); zeros otherwise
    liquid: np.ndarray | None = None
    # (n,) the liquid created to keep each particle's at 0 when its bridges of one step claimed
    # more than it held, m^3, summed over the run (forces.settle_film); zeros otherwise
    liquid_deficit: np.ndarray | None = None
    # (n, 6, 7) each particle's bridge with each wall, with liquid.wall_bridges (records.WallBridges);
    # (n, 6, 0) otherwise
    wall_bridge: np.ndarray | None = None
    step: int = 0
    time: float = 0.0

    def __post_init__(self):
        if self.gas_drag is None:
            self.gas_drag = np.zeros((len(self.ids), 5))
        if self.liquid is None:
            self.liquid = np.zeros(len(self.ids))
        if self.liquid_deficit is None:
            self.liquid_deficit = np.zeros(len(self.ids))
        if self.wall_bridge is None:
            self.wall_bridge = np.zeros((len(self.ids), 6, 0))

    @classmethod
    def new(cls, x, v, radius, density) -> DemState:
        n = len(x)
        radius = np.ascontiguousarray(np.broadcast_to(radius, (n,)), dtype=float)
        return cls(
            ids=np.arange(n, dtype=np.int64),
            x=np.ascontiguousarray(x, dtype=float),
            v=np.ascontiguousarray(v, dtype=float),
            w=np.zeros((n, 3)),
            radius=radius,
            mass=density * 4.0 / 3.0 * math.pi * radius**3,
            color=np.zeros(n, dtype=np.int8),
            wall_hist=np.zeros((n, 6, 3)),
            pairs=np.zeros((0, 2), dtype=np.int32),
            hist=np.zeros((0, 3)),
            x_build=np.full((n, 3), np.inf),  # forces a build on the first step
            f=np.zeros((n, 3)),
            tq=np.zeros((n, 3)),
        )

    @property
    def n(self) -> int:
        return len(self.ids)

    @property
    def inertia(self) -> np.ndarray:
        """Solid sphere: I = (2/5) m R^2."""
        return 0.4 * self.mass * self.radius**2

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("step", "time")
        }
