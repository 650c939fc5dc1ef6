"""Bilinear (cloud-in-cell) weights between particles and the nodes of a regular 2D grid.

The gas lives on three node sets of the staggered grid (nx x ny cells of dx x dy): cell centres
(p, eps), x faces (u_x, the side walls included) and y faces (u_y, the inlet and outlet included).
A particle at (x, y) gets weights on the four nodes around it, bilinear in its position, so a
quantity deposited or interpolated with them changes continuously as the particle crosses a face
(PHYSICS.md 6: no jumps). Within half a cell of the walls the cell-centre nodes (and the face nodes
across the staggered direction) are clamped to the outermost ones: the four weights always sum to 1
and every deposited quantity is conserved.

The face node sets run to the boundary faces so that each face's weights cover exactly its own
control volume, the half cell at a boundary going to the boundary face: clamped to the first
interior face instead, a particle in that half cell would add its drag to that face's control
volume and sample its pressure gradient, which the extra drag raises by half (a uniform bed's first
and last interior faces would then carry 1.5 cells of particles).

Depositing with the weights that interpolate is what makes the momentum exchange exactly Newton's
third law: sum_i w_if F_i over all faces is sum_i F_i; the gas takes the interior faces' part and the
boundaries, whose velocities are fixed, the rest (the walls, the distributor and the outlet
pressure), as a finite-volume grid without control volumes there must.

A node set is (x0, y0, dx, dy, nx, ny): node (j, i) at (x0 + i dx, y0 + j dy), arrays (ny, nx).
"""

import math

from numba import njit


@njit(cache=True, inline="always")
def node_sets(nx, ny, dx, dy):
    """The (x0, y0, nx, ny) of the centre, x-face and y-face node sets (boundary faces included)."""
    return (0.5 * dx, 0.5 * dy, nx, ny), (0.0, 0.5 * dy, nx + 1, ny), (0.5 * dx, 0.0, nx, ny + 1)


@njit(cache=True, inline="always")
def _axis(p, p0, h, n):
    """Lower node index and the upper node's weight along one axis, clamped to the nodes."""
    s = (p - p0) / h
    if s <= 0.0 or n == 1:
        return 0, 0.0
    if s >= n - 1:
        return n - 2, 1.0
    i = int(math.floor(s))
    return i, s - i


@njit(cache=True, inline="always")
def weights(x, y, x0, y0, dx, dy, nx, ny):
    """(i, j, wx, wy): the particle's nodes are (j, i), (j, i+1), (j+1, i), (j+1, i+1) with weights
    (1-wx)(1-wy), wx(1-wy), (1-wx)wy, wx wy; a node set one node wide along an axis has the
    weight 0 on its second node there."""
    i, wx = _axis(x, x0, dx, nx)
    j, wy = _axis(y, y0, dy, ny)
    return i, j, wx, wy


@njit(cache=True, inline="always")
def gather(field, i, j, wx, wy):
    """The bilinear interpolation of `field` (ny, nx) with weights from `weights`."""
    ny, nx = field.shape
    i1 = min(i + 1, nx - 1)
    j1 = min(j + 1, ny - 1)
    return ((1.0 - wy) * ((1.0 - wx) * field[j, i] + wx * field[j, i1])
            + wy * ((1.0 - wx) * field[j1, i] + wx * field[j1, i1]))


@njit(cache=True, inline="always")
def scatter(field, i, j, wx, wy, value):
    """Add `value` to `field` (ny, nx) with the weights of `weights` (the transpose of `gather`)."""
    ny, nx = field.shape
    i1 = min(i + 1, nx - 1)
    j1 = min(j + 1, ny - 1)
    field[j, i] += (1.0 - wy) * (1.0 - wx) * value
    field[j, i1] += (1.0 - wy) * wx * value
    field[j1, i] += wy * (1.0 - wx) * value
    field[j1, i1] += wy * wx * value
