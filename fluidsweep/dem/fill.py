"""Initial particle placement: a randomly perturbed rectangular lattice (thesis 4.2).

The lattice depends only on the scene (seeded), never on the number of ranks that run it. Its
geometry (`lattice_geometry`, the gaps) is the scene's: the scene checks that the pour fits.
"""

from __future__ import annotations

import numpy as np

from fluidsweep.scene import GAP_X, GAP_Y, lattice_geometry

__all__ = ["GAP_X", "GAP_Y", "JITTER", "lattice", "lattice_geometry"]
JITTER = 0.45  # largest perturbation as a fraction of the gap: keeps spheres apart


def lattice(count: int, radius: float, width: float, height: float, thickness: float, seed: int):
    """Centres of `count` spheres on a perturbed lattice filling the box from the floor up.

    Columns along x, layers along z (one layer when the box is less than two diameters thick),
    rows along y; each centre moves by up to 45 % of the gap in x and y.
    """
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
