"""`fluidsweep bench contact-detection`: time per neighbour search against N (thesis Figure 3.3).

The bed is the engine's initial packing: a pseudo-2D monolayer (thickness one diameter) of 1 mm
spheres on the perturbed lattice of `fluidsweep.dem.fill.lattice`, in a box about as wide as the
bed is tall, sized for N. The skin is 0.1 d, as in the runs. Each search is compiled on a small
bed first; then every (N, method) is timed `--repeats` times with time.perf_counter and the best
(min) and the median are reported. Brute force above `--brute-max` is not run and is marked as not
measured, never extrapolated. All methods must find the same pairs, or the bench fails.
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from fluidsweep.dem.fill import GAP_X, GAP_Y, lattice
from fluidsweep.dem.neighbors import SEARCHES, search

RADIUS = 5e-4
SKIN = 0.1  # fraction of the diameter
DEFAULT_SIZES = [1000, 3000, 10000, 30000, 100000]
FIELDS = [
    "n",
    "method",
    "measured",
    "repeats",
    "time_min_ms",
    "time_median_ms",
    "pairs",
    "speedup_vs_brute",
]


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text}: must be a positive integer")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--sizes",
        nargs="+",
        type=_positive_int,
        default=DEFAULT_SIZES,
        metavar="N",
        help="particle counts (default: %(default)s)",
    )
    parser.add_argument(
        "--repeats", type=_positive_int, default=5, help="timed searches per N and method (default: 5)"
    )
    parser.add_argument(
        "--brute-max",
        type=int,
        default=30000,
        metavar="N",
        help="largest N timed with brute force; above it brute force is not measured (default: 30000)",
    )
    parser.add_argument(
        "--out",
        default="bench-results/contact-detection",
        metavar="DIR",
        help="where to write contact-detection.csv and .png (default: %(default)s)",
    )


def bed(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres of an n-sphere monolayer on the perturbed lattice, and the box corners lo, hi.

    Columns nx ~ sqrt(n a_y / a_x) make the bed about square; the box has one diameter of headroom.
    """
    d = 2 * RADIUS
    ax, ay = (1 + GAP_X) * d, (1 + GAP_Y) * d
    nx = max(1, round(math.sqrt(n * ay / ax)))
    rows = -(-n // nx)
    width = nx * ax * (1 + 1e-12)  # exactly nx columns despite rounding
    height = 2 * RADIUS + GAP_Y * d + (rows - 1) * ay + d
    x = lattice(n, RADIUS, width, height, d, seed=n)
    return x, np.zeros(3), np.array([width, height, d])


def _time(method, x, radius, ids, skin, lo, hi, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        pairs = search(method, x, radius, ids, skin, lo, hi)
        times.append(time.perf_counter() - t0)
    return times, pairs


def measure(sizes, repeats, brute_max):
    """One row per (N, method) in FIELDS order; raises RuntimeError if the methods disagree."""
    skin = SKIN * 2 * RADIUS
    x, lo, hi = bed(100)
    for method in SEARCHES:  # compile (or load from numba's cache) before timing
        search(method, x, np.full(len(x), RADIUS), np.arange(len(x)), skin, lo, hi)
    rows = []
    for n in sizes:
        x, lo, hi = bed(n)
        radius = np.full(n, RADIUS)
        ids = np.arange(n, dtype=np.int64)
        found = {}
        group = []
        for method in SEARCHES:
            row = dict.fromkeys(FIELDS, "")
            row.update(n=n, method=method, measured=method != "brute" or n <= brute_max)
            if row["measured"]:
                times, pairs = _time(method, x, radius, ids, skin, lo, hi, repeats)
                found[method] = np.sort(ids[pairs[:, 0]] * n + ids[pairs[:, 1]])
                row.update(
                    repeats=repeats,
                    time_min_ms=1e3 * min(times),
                    time_median_ms=1e3 * statistics.median(times),
                    pairs=len(pairs),
                )
            group.append(row)
        ref = next(iter(found.values()))
        for method, keys in found.items():
            if not np.array_equal(keys, ref):
                raise RuntimeError(
                    f"N = {n}: {method} found {len(keys)} pairs, {next(iter(found))} {len(ref)}; "
                    "the searches disagree"
                )
        brute = group[-1]
        for row in group:
            if row["measured"] and brute["measured"]:
                row["speedup_vs_brute"] = brute["time_min_ms"] / row["time_min_ms"]
        rows.extend(group)
    return rows


def _table(rows, brute_max) -> str:
    head = f"{'N':>7}  {'method':<6}  {'min ms':>10}  {'median ms':>10}  {'pairs':>7}  {'vs brute':>8}"
    lines = [head, "-" * len(head)]
    for r in rows:
        if not r["measured"]:
            lines.append(
                f"{r['n']:>7}  {r['method']:<6}  not measured (N > --brute-max {brute_max})"
            )
            continue
        speed = f"{r['speedup_vs_brute']:>7.1f}x" if r["speedup_vs_brute"] != "" else f"{'-':>8}"
        lines.append(
            f"{r['n']:>7}  {r['method']:<6}  {r['time_min_ms']:>10.3f}  "
            f"{r['time_median_ms']:>10.3f}  {r['pairs']:>7}  {speed}"
        )
    return "\n".join(lines)


def _plot(rows, path: Path, repeats: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = {"nbs": "NBS (cells)", "sort": "sort + binary search", "brute": "brute force"}
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for method in SEARCHES:
        pts = [(r["n"], r["time_min_ms"]) for r in rows if r["method"] == method and r["measured"]]
        if pts:
            n, t = zip(*pts, strict=True)
            ax.loglog(n, t, "o-", label=labels[method])
    ax.set_xlabel("particles N")
    ax.set_ylabel(f"time per search, ms (best of {repeats})")
    ax.set_title("Contact detection, pseudo-2D bed, skin 0.1 d (thesis Fig. 3.3)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(args) -> int:
    try:
        rows = measure(args.sizes, args.repeats, args.brute_max)
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(_table(rows, args.brute_max))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "contact-detection.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    _plot(rows, out / "contact-detection.png", args.repeats)
    print(f"results in {out}/contact-detection.csv and .png")
    return 0
