"""Batch-means standard errors of correlated series (a run's pressure drop, sampled at its outputs):
of the mean and of the standard deviation, alone or paired between two runs sampled at the same times,
and the integrated autocorrelation time that says whether the batches are long enough."""

from __future__ import annotations

import math

import numpy as np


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
