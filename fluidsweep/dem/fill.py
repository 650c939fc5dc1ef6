"""Initial particle placement: a randomly perturbed rectangular lattice (thesis 4.2).

The lattice depends only on the scene (seeded), never on the number of ranks that run it.
"""

from __future__ import annotations

import numpy as np

from fluidsweep.scene import SceneError

GAP_X = 0.03  # at least 3 % of a diameter between neighbours across, as in the LIGGGHTS decks
GAP_Y = 0.10  # 10 % between rows
JITTER = 0.45  # largest perturbation as a fraction of the gap: keeps spheres apart


def lattice_geometry(count: int, radius: float, width: float, height: float, thickness: float):
    """(columns, layers, pitches ax, ay, az) of the lattice for `count` spheres; SceneError when the
    box cannot hold them (the scene checks this before anything is written)."""
    d = 2.0 * radius
    nx = int(np.floor(width / ((1 + GAP_X) * d)))
    nz = max(1, int(np.floor(thickness / ((1 + GAP_X) * d))))
    if nx < 1:
        raise SceneError("domain.width is less than one particle diameter plus a gap; widen it")
    ax = width / nx
    az = thickness / nz
    ay = (1 + GAP_Y) * d
    per_row = nx * nz
    rows = -(-count // per_row)
    top = radius + GAP_Y * d + (rows - 1) * ay + radius
    if top > height:
        fit = per_row * int((height - 2 * radius - GAP_Y * d) // ay + 1)
        raise SceneError(
            f"particles.count = {count}: the lattice needs {rows} rows ({top:.4g} m) but "
            f"domain.height is {height:.4g} m; at most {fit} particles fit; raise the height or "
            "lower the count"
        )
    return nx, nz, ax, ay, az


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
