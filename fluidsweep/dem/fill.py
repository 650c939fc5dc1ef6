"""Initial particle placement: a randomly perturbed rectangular lattice (thesis 4.2).

The lattice depends only on the scene (seeded), never on the number of ranks that run it. Its
geometry (`lattice_geometry`, the gaps) is the scene's: the scene checks that the pour fits.
"""

from __future__ import annotations

import numpy as np

from fluidsweep.scene import GAP_X, GAP_Y, lattice_geometry

__all__ = ["GAP_X", "GAP_Y", "JITTER", "lattice", "lattice_geometry"]
JITTER = 0.45  # largest perturbation as a fraction of the gap: keeps spheres apart


def lattice(count: int, radius: float, width: float, height: float, thickness: float, seed: int,
            radii: np.ndarray | None = None):
    """Centres of `count` spheres on a perturbed lattice filling the box from the floor up.

    Columns along x, layers along z (one layer when the box is less than two diameters thick),
    rows along y; each centre moves by up to 45 % of the gap in x and y.

    Spheres of unequal radii (`radii`, one per sphere; `radius` is then the largest): the lattice
    is the one of the largest sphere and each sphere moves by up to 45 % of its own gap, pitch
    minus its own diameter, along x, y and z (z also in a single layer, so that the unequal spheres
    do not all start in one plane). Two neighbours i, j then stay at least
    0.1 pitch + 0.9 (R_i + R_j) >= R_i + R_j apart, and off the walls.
    """
    if radii is not None:
        return _mixed_lattice(count, np.asarray(radii, dtype=float), width, height, thickness, seed)
    d = 2.0 * radius
    nx, nz, ax, ay, az = lattice_geometry(count, radius, width, height, thickness)
    per_row = nx * nz
    rng = np.random.default_rng(seed)
    k = np.arange(count)
    row, rest = np.divmod(k, per_row)
    layer, col = np.divmod(rest, nx)
    jx = JITTER * (ax - d)
    jy = JITTER * (ay - d)
    x = np.empty((count, 3))
    x[:, 0] = (col + 0.5) * ax + rng.uniform(-jx, jx, count)
    x[:, 1] = radius + GAP_Y * d + row * ay + rng.uniform(-jy, jy, count)
    x[:, 2] = (layer + 0.5) * az
    if nz > 1:
        jz = JITTER * (az - d)
        x[:, 2] += rng.uniform(-jz, jz, count)
    return x


def _mixed_lattice(count: int, radii: np.ndarray, width: float, height: float, thickness: float, seed: int):
    """`lattice` of spheres of unequal `radii`: the largest sphere's lattice, per-sphere jitter."""
    r_max = float(radii.max())
    nx, nz, ax, ay, az = lattice_geometry(count, r_max, width, height, thickness)
    rng = np.random.default_rng(seed)
    row, rest = np.divmod(np.arange(count), nx * nz)
    layer, col = np.divmod(rest, nx)
    d = 2.0 * radii
    x = np.empty((count, 3))
    x[:, 0] = (col + 0.5) * ax + rng.uniform(-1.0, 1.0, count) * JITTER * (ax - d)
    x[:, 1] = r_max + 2.0 * GAP_Y * r_max + row * ay + rng.uniform(-1.0, 1.0, count) * JITTER * (ay - d)
    x[:, 2] = (layer + 0.5) * az + rng.uniform(-1.0, 1.0, count) * JITTER * (az - d)
    return x
