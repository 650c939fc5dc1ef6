"""Neighbour search and Verlet pair lists with pair history that survives every rebuild.

Three searches return the same set of pairs closer than their cutoff (R_i + R_j + skin):
- `search_nbs`: the cell decomposition of thesis 3.2 (Munjiza and Andrews 1998): particles are
  binned into cells at least one cutoff wide by a counting sort, and only occupied cells are
  visited, each against its own particles and 13 forward neighbour cells. Cells are one cutoff wide
  (a diameter plus the skin) rather than one diameter, so a single ring of cells suffices.
- `search_sort`: sort along the longest axis, then a binary search for each particle's window.
- `search_brute`: all pairs, for reference.
Pairs are returned as local indices (a, b) ordered so that ids[a] < ids[b], which gives each pair one
orientation whatever the search or the rank: its history is keyed by the two global ids.
"""

import numpy as np
from numba import njit

SEARCHES = ("nbs", "sort", "brute")  # numerics.neighbor_search; the index is its code


@njit(cache=True)
def _put(buf, count, ids, i, j):
    """Store pair (i, j) as row `count`, oriented ids[a] < ids[b], if buf has room; count + 1.

    The searches never reassign buf inside their loops (a loop-carried array costs numba a
    reference-count update per iteration, 10x the distance test): a pass that overflows returns
    the full count and its search runs once more into a buffer of that size.
    """
    if count < buf.shape[0]:
        if ids[i] < ids[j]:
            buf[count, 0] = i
            buf[count, 1] = j
        else:
            buf[count, 0] = j
            buf[count, 1] = i
    return count + 1


@njit(cache=True)
def _close(x, radius, skin, i, j):
    cut = radius[i] + radius[j] + skin
    dx = x[i, 0] - x[j, 0]
    dy = x[i, 1] - x[j, 1]
    dz = x[i, 2] - x[j, 2]
    return dx * dx + dy * dy + dz * dz < cut * cut


@njit(cache=True)
def _brute_pass(x, radius, ids, skin, buf):
    n = x.shape[0]
    count = 0
    for i in range(n):
        for j in range(i + 1, n):
            if _close(x, radius, skin, i, j):
                count = _put(buf, count, ids, i, j)
    return count


@njit(cache=True)
def search_brute(x, radius, ids, skin):
    """All pairs i < j closer than R_i + R_j + skin: O(N^2), the reference."""
    buf = np.empty((8 * x.shape[0] + 16, 2), dtype=np.int32)
    count = _brute_pass(x, radius, ids, skin, buf)
    if count > buf.shape[0]:
        buf = np.empty((count, 2), dtype=np.int32)
        _brute_pass(x, radius, ids, skin, buf)
    return buf[:count].copy()


@njit(cache=True)
def _sort_pass(x, radius, ids, skin, order, sorted_key, reach, buf):
    n = x.shape[0]
    count = 0
    for s in range(n):
        i = order[s]
        end = np.searchsorted(sorted_key, sorted_key[s] + reach, side="right")
        for t in range(s + 1, end):
            j = order[t]
            if _close(x, radius, skin, i, j):
                count = _put(buf, count, ids, i, j)
    return count


@njit(cache=True)
def search_sort(x, radius, ids, skin):
    """Sort along the longest extent, then binary-search each particle's window: O(N log N + N w)."""
    n = x.shape[0]
    buf = np.empty((8 * n + 16, 2), dtype=np.int32)
    if n == 0:
        return buf[:0].copy()
    axis = 0
    best = -1.0
    for k in range(3):
        extent = x[:, k].max() - x[:, k].min()
        if extent > best:
            best = extent
            axis = k
    key = x[:, axis].copy()
    order = np.argsort(key)
    sorted_key = key[order]
    reach = 2.0 * radius.max() + skin
    count = _sort_pass(x, radius, ids, skin, order, sorted_key, reach, buf)
    if count > buf.shape[0]:
        buf = np.empty((count, 2), dtype=np.int32)
        _sort_pass(x, radius, ids, skin, order, sorted_key, reach, buf)
    return buf[:count].copy()


@njit(cache=True)
def _nbs_pass(x, radius, ids, skin, nc, cell, cxyz, start, order, stencil, buf):
    n = x.shape[0]
    count = 0
    s = 0
    while s < n:  # one occupied cell per pass
        c = cell[order[s]]
        e = start[c + 1]
        i0 = order[s]
        cx, cy, cz = cxyz[i0, 0], cxyz[i0, 1], cxyz[i0, 2]
        for p in range(s, e):
            i = order[p]
            for q in range(p + 1, e):
                j = order[q]
                if _close(x, radius, skin, i, j):
                    count = _put(buf, count, ids, i, j)
        for m in range(stencil.shape[0]):
            ox = cx + stencil[m, 0]
            oy = cy + stencil[m, 1]
            oz = cz + stencil[m, 2]
            if ox < 0 or oy < 0 or oz < 0 or ox >= nc[0] or oy >= nc[1] or oz >= nc[2]:
                continue
            d = (oz * nc[1] + oy) * nc[0] + ox
            for p in range(s, e):
                i = order[p]
                for q in range(start[d], start[d + 1]):
                    j = order[q]
                    if _close(x, radius, skin, i, j):
                        count = _put(buf, count, ids, i, j)
        s = e
    return count


@njit(cache=True)
def search_nbs(x, radius, ids, skin, lo, hi):
    """Cell decomposition (thesis 3.2): only occupied cells are visited. lo, hi: the box corners."""
    n = x.shape[0]
    buf = np.empty((8 * n + 16, 2), dtype=np.int32)
    if n == 0:
        return buf[:0].copy()
    h = 2.0 * radius.max() + skin
    nc = np.empty(3, dtype=np.int64)
    width = np.empty(3)
    for k in range(3):
        nc[k] = max(1, int((hi[k] - lo[k]) / h))
        width[k] = (hi[k] - lo[k]) / nc[k]
    cell = np.empty(n, dtype=np.int64)
    cxyz = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for k in range(3):
            c = int((x[i, k] - lo[k]) / width[k])
            cxyz[i, k] = min(max(c, 0), nc[k] - 1)
        cell[i] = (cxyz[i, 2] * nc[1] + cxyz[i, 1]) * nc[0] + cxyz[i, 0]
    ncell = nc[0] * nc[1] * nc[2]
    start = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[fill[cell[i]]] = i
        fill[cell[i]] += 1
    # forward half of the 26 neighbours: each pair of cells is visited once
    stencil = np.empty((13, 3), dtype=np.int64)
    m = 0
    for dz in range(2):
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                if dz == 1 or dy == 1 or (dy == 0 and dx == 1):
                    stencil[m, 0] = dx
                    stencil[m, 1] = dy
                    stencil[m, 2] = dz
                    m += 1
    count = _nbs_pass(x, radius, ids, skin, nc, cell, cxyz, start, order, stencil, buf)
    if count > buf.shape[0]:
        buf = np.empty((count, 2), dtype=np.int32)
        _nbs_pass(x, radius, ids, skin, nc, cell, cxyz, start, order, stencil, buf)
    return buf[:count].copy()


@njit(cache=True)
def pair_keys(pairs, ids, n_ids):
    """Each pair's global key ids[a] * n_ids + ids[b]: the same on every rank and after any reorder."""
    keys = np.empty(pairs.shape[0], dtype=np.int64)
    for p in range(pairs.shape[0]):
        keys[p] = ids[pairs[p, 0]] * n_ids + ids[pairs[p, 1]]
    return keys


@njit(cache=True)
def history_table(pairs, hist, ids, n_ids):
    """The pairs with non-zero history as (sorted global keys, their history rows)."""
    width = hist.shape[1]
    keep = np.zeros(pairs.shape[0], dtype=np.bool_)
    for p in range(pairs.shape[0]):
        for k in range(width):
            if hist[p, k] != 0.0:
                keep[p] = True
                break
    rows = np.nonzero(keep)[0]
    keys = pair_keys(pairs[rows], ids, n_ids)
    order = np.argsort(keys, kind="mergesort")
    return keys[order], hist[rows[order]]


@njit(cache=True)
def carry_table(keys, table, new_pairs, ids, n_ids):
    """History of a new list from a table of (sorted keys, rows); pairs not in it start at 0."""
    new_hist = np.zeros((new_pairs.shape[0], table.shape[1]))
    if keys.shape[0] == 0:
        return new_hist
    for p in range(new_pairs.shape[0]):
        key = ids[new_pairs[p, 0]] * n_ids + ids[new_pairs[p, 1]]
        at = np.searchsorted(keys, key)
        if at < keys.shape[0] and keys[at] == key:
            for k in range(table.shape[1]):
                new_hist[p, k] = table[at, k]
    return new_hist


@njit(cache=True)
def carry_history(old_pairs, old_hist, new_pairs, ids, n_ids):
    """History of the new list: each pair that existed before keeps its state, new pairs start at 0.

    Pairs are matched by their global key (`pair_keys`), so this also works after particles are
    reordered or have moved between ranks. Only pairs with non-zero history count.
    """
    keys, table = history_table(old_pairs, old_hist, ids, n_ids)
    return carry_table(keys, table, new_pairs, ids, n_ids)


@njit(cache=True)
def build_pairs(code, x, radius, ids, n_ids, reach, lo, hi, n_own):
    """The Verlet list: the search SEARCHES[code] at cutoff R_a + R_b + reach, less the pairs of
    two ghosts (local index >= n_own), sorted by global key.

    The order by key makes every particle's force a sum in the same order on any number of ranks
    (and for any search), so a parallel run repeats a serial one bit for bit.
    """
    pairs = search_by_code(code, x, radius, ids, reach, lo, hi)
    if n_own < x.shape[0]:
        keep = np.empty(pairs.shape[0], dtype=np.bool_)
        for p in range(pairs.shape[0]):
            keep[p] = pairs[p, 0] < n_own or pairs[p, 1] < n_own
        pairs = pairs[keep]
    order = np.argsort(pair_keys(pairs, ids, n_ids), kind="mergesort")
    return pairs[order].copy()


@njit(cache=True)
def search_by_code(code, x, radius, ids, skin, lo, hi):
    """The search SEARCHES[code], for compiled callers."""
    if code == 0:
        return search_nbs(x, radius, ids, skin, lo, hi)
    if code == 1:
        return search_sort(x, radius, ids, skin)
    return search_brute(x, radius, ids, skin)


def search(method, x, radius, ids, skin, lo, hi):
    """The search named `method`, one of SEARCHES."""
    if method not in SEARCHES:
        raise ValueError(f"unknown neighbour search {method!r}; choose one of {SEARCHES}")
    return search_by_code(SEARCHES.index(method), x, radius, ids, skin, lo, hi)
