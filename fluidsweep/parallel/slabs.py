"""Slab decomposition: where the faces between the ranks' slabs go.

Rank r owns the particles whose coordinate along the slab axis (x or y) lies in
[bounds[r], bounds[r + 1]). Every slab is at least `min_width` wide (the ghost range), so that
ghosts only ever come from the two neighbouring slabs. Faces are placed on a global histogram of a
work estimate per particle (`particle_work`: the particle's own, and half of each of its pairs'),
so that the particles and the contacts are spread evenly: a bed in the bottom tenth of a tall box
still gives every rank a share.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from fluidsweep.errors import DecompositionError

AXES = {"x": 0, "y": 1}
MAX_BINS = 4096
# A step's cost per pair of the neighbour list, in units of a particle's own (kick, drift, walls,
# look-ahead: 23 ns), fitted to the per-rank phase cycles of the step loop on the fluidised
# 20000-sphere bed of `bench scaling` in two decompositions (studies/scaling/bed_profile.py
# --no-gas --phases): a pair apart costs about 0.1 (its distance), a pair in contact or bridged (non-zero
# history) 4 (the Hertz-Mindlin law: 95 ns). Counting every list pair alike (the estimate before)
# had left the half of that bed with 60 % more contacts 37 % slower, its partner waiting.
PAIR_WORK = 0.1
ACTIVE_PAIR_WORK = 4.0


@dataclass(frozen=True)
class Slabs:
    axis: int  # 0: x, 1: y
    bounds: np.ndarray  # (K + 1,), bounds[0] = 0 and bounds[K] = the box's extent

    @property
    def count(self) -> int:
        return len(self.bounds) - 1

    def owner(self, coord: np.ndarray) -> np.ndarray:
        """The rank owning each coordinate (a face belongs to the slab above it)."""
        return np.searchsorted(self.bounds[1:-1], coord, side="right").astype(np.int64)

    def imbalance(self, work_per_slab: np.ndarray) -> float:
        """Busiest slab's work over the mean (1 is perfect)."""
        mean = work_per_slab.mean()
        return float(work_per_slab.max() / mean) if mean > 0 else 1.0


def bins(extent: float, min_width: float) -> np.ndarray:
    """Histogram edges for placing faces: a quarter of the ghost range, at most MAX_BINS."""
    n = int(min(MAX_BINS, max(1, np.ceil(4.0 * extent / min_width))))
    return np.linspace(0.0, extent, n + 1)


@njit(cache=True)
def particle_work(n, pairs, hist):
    """Estimated step cost of particles 0..n-1 (`PAIR_WORK`): 1 each, plus half of each pair (i, j)
    of `pairs` that holds it, ACTIVE_PAIR_WORK where its `hist` row is not all zero (touching or
    bridged) else PAIR_WORK. Indices >= n (ghosts) are dropped."""
    work = np.ones(n)
    for m in range(pairs.shape[0]):
        active = False
        for c in range(hist.shape[1]):
            if hist[m, c] != 0.0:
                active = True
                break
        half = 0.5 * ACTIVE_PAIR_WORK if active else 0.5 * PAIR_WORK
        for end in range(2):
            if pairs[m, end] < n:
                work[pairs[m, end]] += half
    return work


def work_histogram(coord: np.ndarray, work: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """This rank's work per bin (sum over ranks for the global histogram)."""
    hist, _ = np.histogram(np.clip(coord, edges[0], edges[-1]), bins=edges, weights=work)
    return hist


def place_faces(hist: np.ndarray, edges: np.ndarray, count: int, min_width: float,
                balance: str = "work") -> np.ndarray:
    """Slab bounds that split the histogram's work into `count` near-equal shares on bin edges,
    each slab at least min_width wide; "even" gives equal widths."""
    extent = edges[-1]
    if count * min_width > extent * (1 + 1e-12):
        raise DecompositionError(
            f"{count} slabs of at least {min_width:.4g} m (the interaction range: two radii, the "
            f"neighbour skin and the bridge rupture distance) do not fit in {extent:.4g} m; use at "
            f"most {int(extent // min_width)} ranks, or [parallel] slab_axis along the longer side")
    if balance == "even" or hist.sum() <= 0:
        return np.linspace(0.0, extent, count + 1)
    cum = np.concatenate(([0.0], np.cumsum(hist)))
    total = cum[-1]
    bounds = np.empty(count + 1)
    bounds[0], bounds[-1] = 0.0, extent
    for k in range(1, count):
        target = k * total / count
        j = int(np.searchsorted(cum, target))  # cum[j - 1] < target <= cum[j]
        j = min(max(j, 1), len(cum) - 1)
        bounds[k] = edges[j] if cum[j] - target < target - cum[j - 1] else edges[j - 1]
    for k in range(1, count):  # room for the slabs below, then for those above
        bounds[k] = max(bounds[k], bounds[k - 1] + min_width)
    for k in range(count - 1, 0, -1):
        bounds[k] = min(bounds[k], bounds[k + 1] - min_width)
    return bounds


def slab_work(coord: np.ndarray, work: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Work in each slab."""
    who = np.searchsorted(bounds[1:-1], coord, side="right")
    return np.bincount(who, weights=work, minlength=len(bounds) - 1)


def decompose(x: np.ndarray, work: np.ndarray, box: np.ndarray, count: int, min_width: float,
              axis: str = "auto", balance: str = "work") -> Slabs:
    """Slabs for particles at x (all of them, as every rank holds at the start) with per-particle
    work. "auto" tries x and y and keeps the better balanced; on a tie (within 2 %) the one whose
    faces are shorter (fewer ghosts)."""
    choices = [AXES[axis]] if axis != "auto" else [0, 1]
    best, best_key, first_error = None, None, None
    for a in choices:
        edges = bins(box[a], min_width)
        try:
            bounds = place_faces(work_histogram(x[:, a], work, edges), edges, count, min_width, balance)
        except DecompositionError as exc:
            first_error = first_error or exc
            continue
        slabs = Slabs(a, bounds)
        imbalance = slabs.imbalance(slab_work(x[:, a], work, bounds)) if len(x) else 1.0
        key = (round(imbalance / 0.02), box[1 - a])
        if best_key is None or key < best_key:
            best, best_key = slabs, key
    if best is None:
        raise first_error
    return best
