"""What the verification studies share: the thesis material, the settled bed that every variant
starts from, batch-means errors of correlated series (paired between variants), the code version,
and the writing of a study's tables and report."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np

from fluidsweep.engine import Simulation
from fluidsweep.io.tables import write_csv
from fluidsweep.scene import Scene

MATERIAL_KEYS = ("radius", "density", "youngs_modulus", "poisson_ratio", "friction", "restitution")


def thesis_material() -> dict:
    """The particle material of the built-in thesis-bed scene (Table 4.1, e = 0.9)."""
    p = Scene.from_toml("thesis-bed")["particles"]
    return {k: p[k] for k in MATERIAL_KEYS}


def settle(scene: Scene):
    """Pour and settle a scene once for its run.settle_time: (the DEM state, dt) that every variant
    of a study starts from, so that differences between variants come from the variant, not the pour."""
    sim = Simulation(scene)
    sim.advance(round(scene["run"]["settle_time"] / sim.dt))
    return sim.state, sim.dt


def batch_values(x: np.ndarray, batches: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-batch means and linearised standard deviations of a series cut into `batches` equal
    consecutive batches (the oldest remainder dropped): with v_b the mean squared deviation of batch b
    from the overall mean and s = sqrt(mean v_b), the std's first-order term v_b / (2 s)."""
    m = x.size // batches
    if m < 2:
        raise ValueError(f"{x.size} samples cannot form {batches} batches of 2 or more")
    y = x[x.size - m * batches :].reshape(batches, m)
    v = ((y - y.mean()) ** 2).mean(axis=1)
    return y.mean(axis=1), (v / (2.0 * math.sqrt(v.mean())) if v.mean() > 0 else 0.0 * v)


def _se(values: np.ndarray) -> float:
    return float(values.std(ddof=1) / math.sqrt(values.size))


def batch_errors(x: np.ndarray, batches: int, ref: np.ndarray | None = None) -> tuple[float, float]:
    """Batch-means standard errors of the mean and of the standard deviation of a correlated series:
    se(mean) = sd(batch means) / sqrt(B) and se(std) = sd(v_b / (2 s)) / sqrt(B) (delta method, with
    `batch_values`). With `ref`, a series at the same times, the errors of mean(x) - mean(ref) and
    std(x) - std(ref) from the batch-wise differences (paired: right whether or not the two runs are
    correlated, and exactly 0 when they are the same run)."""
    mean, lin = batch_values(x, batches)
    if ref is not None:
        mean_ref, lin_ref = batch_values(ref, batches)
        mean, lin = mean - mean_ref, lin - lin_ref
    return _se(mean), _se(lin)


def correlation_time(x: np.ndarray, interval: float) -> float:
    """Integrated autocorrelation time interval (1/2 + sum_k rho_k) of a series sampled every
    `interval`, the sum stopped at the first rho_k <= 0; batch means are trustworthy when a batch is
    much longer than it (the variance of the mean is 2 tau sigma^2 / T for a window T)."""
    y = x - x.mean()
    f = np.fft.rfft(y, 2 * y.size)
    acov = np.fft.irfft(f * f.conj())[: y.size]
    if acov[0] <= 0.0:
        return 0.0
    rho = acov[1:] / acov[0]
    stop = np.flatnonzero(rho <= 0.0)
    return float(interval * (0.5 + rho[: stop[0] if stop.size else rho.size].sum()))


def code_version() -> str:
    """The git commit of the code that ran, and the files of the package that differ from it."""
    package = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=package, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "."], cwd=package,
                               capture_output=True, text=True, check=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    changed = [line[3:] for line in dirty if line.strip()]
    return f"commit {commit}" + (f", with uncommitted changes in {', '.join(changed)}" if changed else
                                 ", fluidsweep/ unchanged from it")


def write_study(out: str | Path, tables: dict[str, list[dict]], reports: dict[str, str],
                done: str | None = "results in {out}") -> Path:
    """A study's outputs into `out` (made if needed): each table as NAME (CSV), each markdown report
    as NAME; the reports are printed, then `done` (None: nothing)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, rows in tables.items():
        write_csv(out / name, rows)
    for name, text in reports.items():
        (out / name).write_text(text)
        print(text)
    if done:
        print(done.format(out=out))
    return out
