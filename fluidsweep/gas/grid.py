"""The staggered grid of the gas (thesis 3.1.1, Fig 3.1; PHYSICS.md 7) and the gas state on it.

nx x ny cells of dx = W/nx by dy = H/ny and depth T (a cell holds dx dy T of space). Cell (j, i)
spans x in [i dx, (i+1) dx], y in [j dy, (j+1) dy]. Pressure p and void fraction eps live at the
cell centres, shape (ny, nx); u_x on the x faces x = i dx, shape (ny, nx+1), i = 0 and nx being the
side walls; u_y on the y faces y = j dy, shape (ny+1, nx), j = 0 the inlet (distributor) and j = ny
the outlet. Arrays are indexed [row j (y), column i (x)].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Grid:
    nx: int  # cells across (x)
    ny: int  # cells up (y)
    width: float  # W, m
    height: float  # H, m
    depth: float  # T, m

    def __post_init__(self):
        if self.nx < 2 or self.ny < 2:
            raise ValueError(f"the gas grid needs at least 2 x 2 cells, got {self.nx} x {self.ny}")
        if min(self.width, self.height, self.depth) <= 0:
            raise ValueError("grid width, height and depth must be positive")

    @property
    def dx(self) -> float:
        return self.width / self.nx

    @property
    def dy(self) -> float:
        return self.height / self.ny

    @property
    def cell_volume(self) -> float:
        return self.dx * self.dy * self.depth

    @property
    def x_centres(self) -> np.ndarray:
        return (np.arange(self.nx) + 0.5) * self.dx

    @property
    def y_centres(self) -> np.ndarray:
        return (np.arange(self.ny) + 0.5) * self.dy

    @property
    def x_faces(self) -> np.ndarray:
        return np.arange(self.nx + 1) * self.dx

    @property
    def y_faces(self) -> np.ndarray:
        return np.arange(self.ny + 1) * self.dy


@njit(cache=True)
def x_face_average(c: np.ndarray) -> np.ndarray:
    """A cell-centred field (ny, nx) on the x faces (ny, nx+1): the mean of the two neighbours, the
    adjacent cell's value on the side walls."""
    f = np.empty((c.shape[0], c.shape[1] + 1))
    f[:, 1:-1] = 0.5 * (c[:, :-1] + c[:, 1:])
    f[:, 0] = c[:, 0]
    f[:, -1] = c[:, -1]
    return f


@njit(cache=True)
def y_face_average(c: np.ndarray) -> np.ndarray:
    """A cell-centred field (ny, nx) on the y faces (ny+1, nx): the mean of the two neighbours, the
    adjacent cell's value on the inlet and outlet."""
    f = np.empty((c.shape[0] + 1, c.shape[1]))
    f[1:-1] = 0.5 * (c[:-1] + c[1:])
    f[0] = c[0]
    f[-1] = c[-1]
    return f


@dataclass
class GasState:
    """Everything a gas step starts from, so a checkpoint is this object written out.

    Backward Euler needs only the previous time level (u_x, u_y, eps); p is the first SIMPLE guess,
    which makes a restarted step take exactly the iterations the uninterrupted one would.
    """

    p: np.ndarray  # (ny, nx) pressure, Pa (reference: mean of the top row = 0)
    ux: np.ndarray  # (ny, nx+1) interstitial gas velocity on x faces, m/s
    uy: np.ndarray  # (ny+1, nx) interstitial gas velocity on y faces, m/s
    eps: np.ndarray  # (ny, nx) void fraction of the last step (its new level)
    eps_old: np.ndarray  # (ny, nx) void fraction at the start of the last step
    time: float = 0.0
    steps: int = 0
    iterations: int = 0  # SIMPLE iterations summed over all steps
    last_iterations: int = 0  # SIMPLE iterations of the last step

    @classmethod
    def new(cls, grid: Grid, eps=1.0, inlet_velocity: float = 0.0) -> GasState:
        """Gas at rest in the side direction and plug flow eps u_y = U up the column, p = 0."""
        eps = np.ascontiguousarray(np.broadcast_to(eps, (grid.ny, grid.nx)), dtype=float)
        uy = inlet_velocity / y_face_average(eps)
        return cls(
            p=np.zeros((grid.ny, grid.nx)),
            ux=np.zeros((grid.ny, grid.nx + 1)),
            uy=np.ascontiguousarray(uy),
            eps=eps.copy(),
            eps_old=eps.copy(),
        )
