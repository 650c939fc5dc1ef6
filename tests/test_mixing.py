"""The intensity of segregation and the mixing-rate fit (PHYSICS.md 10) against exact answers."""

import json
import math

import h5py
import numpy as np
import pytest
import scipy.sparse as sp
from scipy import stats

from fluidsweep import Scene, run
from fluidsweep.analysis.mixing import MIN_POINTS, fit_mixing_rate, segregation_intensity

K = 20


def cylinder_lattice(half_columns: int, rows: int, a: float = 1.0):
    """A square lattice (spacing a) rolled into a cylinder around the x axis: no top or bottom edge.

    Columns c = -half_columns .. half_columns - 1 at x = (c + 1/2) a; colour 1 for c >= 0. Chord
    distances around the ring are shorter than on the flat lattice by at most a fraction
    (pi dy / rows)^2 / 6, too little (0.6 % at dy = 2, rows = 40) to reorder the gap between the
    20th neighbour (|d|^2 <= 5 a^2) and the 21st (|d|^2 = 8 a^2).
    """
    radius = rows * a / (2 * math.pi)
    c, j = np.meshgrid(np.arange(-half_columns, half_columns), np.arange(rows), indexing="ij")
    phi = 2 * math.pi * j.ravel() / rows
    x = np.column_stack([(c.ravel() + 0.5) * a, radius * np.cos(phi), radius * np.sin(phi)])
    return x, (c.ravel() >= 0).astype(np.int8)


def test_segregated_lattice_gives_half_less_the_exact_interface_effect():
    # On the square lattice the 20 nearest neighbours are exactly the offsets 0 < dx^2 + dy^2 <= 5
    # (4 at dy-only, 5 in each column dx = +-1, 3 in each column dx = +-2). Away from the interface
    # the concentration is 0 or 1; in the columns c = -2, -1, 0, 1 it is 3/20, 8/20, 12/20, 17/20.
    # Over 2n columns the mean is 1/2 and the variance 1/4 - (4 * 0.25 - 2 * 0.35^2 - 2 * 0.1^2)
    # / (2n) = 1/4 - 0.3675 / n. Far-edge columns (|c| >= 5) have ties among neighbours, but all
    # of one colour, so n = 8 keeps the result exact. Tolerance 1e-12: round-off of a mean of 640.
    n = 8
    x, color = cylinder_lattice(n, 40)
    expected = math.sqrt(0.25 - 0.3675 / n)  # 0.45173
    assert segregation_intensity(x, color) == pytest.approx(expected, abs=1e-12)
    assert segregation_intensity(x, 1 - color) == pytest.approx(expected, abs=1e-12)


def brute_neighbours(x, k=K):
    """The k nearest neighbours of every point, the point itself excluded, by all-pairs distances."""
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=-1)
    np.fill_diagonal(d2, np.inf)
    return np.argsort(d2, axis=1)[:, :k]


def test_kd_tree_equals_the_all_pairs_definition():
    rng = np.random.default_rng(1)
    x = np.column_stack([rng.random((400, 2)), np.full(400, 0.5)])  # a planar bed: z constant
    color = (rng.random(400) < 0.4).astype(np.int8)
    local = (color[brute_neighbours(x)] == 1).mean(axis=1)
    # the same 20 neighbours (random positions: no ties); 1e-14 is round-off of one std
    assert segregation_intensity(x, color) == pytest.approx(local.std(), abs=1e-14)
    assert math.isnan(segregation_intensity(x[:K], color[:K]))  # nobody has 20 others


def test_random_mixture_gives_the_binomial_value_within_its_sampling_error():
    # Colours b_j independent, 0 or 1 with probability 1/2: each local concentration is
    # Binomial(20, 1/2) / 20, sd sqrt(0.25 / 20) = 0.1118. Neighbourhoods overlap, so the sample
    # variance of N of them is a quadratic form in e = 2b - 1 (+-1, independent):
    #   c - 1/2 = A e / 40 (A: N x N, A_ij = 1 if j is one of i's 20 neighbours),
    #   I^2 = e^T Q e,  Q = A^T (1 - 11^T / N) A / (1600 N),
    #   E[I^2] = tr Q = 0.0125 - sum_j d_j^2 / (1600 N^2) (d_j: how many count j as neighbour),
    #   Var[I^2] = 2 sum_{j != l} Q_jl^2   (exact for independent +-1 variables).
    n = 2000
    rng = np.random.default_rng(7)
    x = np.column_stack([rng.random((n, 2)), np.zeros(n)])
    nb = brute_neighbours(x)
    a = sp.csr_matrix((np.ones(n * K), nb.ravel(), np.arange(0, n * K + 1, K)), shape=(n, n))
    d = np.asarray(a.sum(axis=0)).ravel()
    ata = (a.T @ a).toarray()
    q = (ata - np.outer(d, d) / n) / (1600 * n)
    mean_i2 = np.trace(q)
    sd_i2 = math.sqrt(2 * ((q**2).sum() - (np.diag(q) ** 2).sum()))
    assert mean_i2 == pytest.approx(0.0125 - (d**2).sum() / (1600 * n**2), rel=1e-12)
    # The shortfall 0.0125 - E[I^2] is the variance of the mean concentration, sum d^2 / (1600 N^2)
    # = (1 + var(d) / 400) / (4 N) as the d_j average 20: at least 1 / (4 N) (Cauchy-Schwarz), and
    # below 1.1 / (4 N) while var(d) < 40, twice a Poisson count's (here 14.4). I = 0.1112 at N = 2000.
    assert 1 / (4 * n) <= 0.0125 - mean_i2 < 1.1 / (4 * n)
    seeds = 40
    i2 = np.array([segregation_intensity(x, np.random.default_rng(s).integers(0, 2, n)) ** 2
                   for s in range(seeds)])
    # 40 independent colourings: their mean within 3 standard errors of E[I^2], and their spread
    # agrees with sd_i2 to within 3 times the 11 % (1 / sqrt(2 (seeds - 1))) error of a sample sd
    assert abs(i2.mean() - mean_i2) < 3 * sd_i2 / math.sqrt(seeds)
    assert i2.std(ddof=1) == pytest.approx(sd_i2, rel=3 / math.sqrt(2 * (seeds - 1)))
    # and each one within 3.5 sd of the expected value (one false alarm in ~2000 colourings)
    assert np.all(np.abs(i2 - mean_i2) < 3.5 * sd_i2)


# ----- the fit ----------------------------------------------------------------------------------

I_INF, I_0, RATE, NOISE = 0.11, 0.45, 5.0, 0.01
T = np.linspace(0.0, 1.0, 41)  # five decay times, 41 outputs


def synthetic(seed, t=T, rate=RATE, noise=NOISE):
    rng = np.random.default_rng(seed)
    return I_INF + (I_0 - I_INF) * np.exp(-rate * t) + noise * rng.standard_normal(len(t))


def test_fit_returns_the_rate_within_its_stated_error():
    fit = fit_mixing_rate(T + 3.0, synthetic(0))  # the gas starts at t = 3 s: times are shifted
    assert fit["status"] == "ok" and fit["reason"] is None and fit["n_points"] == len(T)
    for key, true in (("mixing_rate_per_s", RATE), ("intensity_initial", I_0), ("intensity_final", I_INF)):
        assert abs(fit[key] - true) < 0.1 * true, key  # 10 %: many standard errors for this noise
    assert abs(fit["mixing_rate_per_s"] - RATE) < 3 * fit["mixing_rate_stderr"]
    # a fast decay still resolved by the outputs (k dt = 1.5: 1/k = 17 ms, outputs every 25 ms)
    fast = fit_mixing_rate(T, synthetic(0, rate=60.0))
    assert fast["status"] == "ok" and abs(fast["mixing_rate_per_s"] - 60.0) < 3 * fast["mixing_rate_stderr"]


def test_stated_error_is_calibrated():
    # The residual-scaled covariance gives errors whose standardised values follow Student's t
    # with 41 - 3 = 38 degrees of freedom for a linearisable fit: P(|z| < 1) = 0.677,
    # P(|z| < 2) = 0.947. Over 300 seeds the fractions have binomial sds 0.027 and 0.013: 3 of them.
    seeds = 300
    z, rates = [], []
    for s in range(seeds):
        fit = fit_mixing_rate(T, synthetic(100 + s))
        assert fit["status"] == "ok"
        z.append((fit["mixing_rate_per_s"] - RATE) / fit["mixing_rate_stderr"])
        rates.append(fit["mixing_rate_per_s"])
    z = np.abs(np.array(z))
    dof = len(T) - 3
    for m in (1, 2):
        p = 2 * stats.t.cdf(m, dof) - 1
        assert np.mean(z < m) == pytest.approx(p, abs=3 * math.sqrt(p * (1 - p) / seeds)), m
    # unbiased: the mean rate within 3 of its standard errors of the true rate
    assert abs(np.mean(rates) - RATE) < 3 * np.std(rates, ddof=1) / math.sqrt(seeds)


def test_too_short_series_is_not_enough_data():
    fit = fit_mixing_rate(T[: MIN_POINTS - 1], synthetic(0)[: MIN_POINTS - 1])
    assert fit["status"] == "not_enough_data" and fit["n_points"] == MIN_POINTS - 1
    assert math.isnan(fit["mixing_rate_per_s"]) and math.isnan(fit["mixing_rate_stderr"])
    assert fit["intensity_initial"] == synthetic(0)[0]  # the measured start, not a fit
    # NaNs (rows before the gas start) do not count as points
    y = np.full(len(T), np.nan)
    y[:3] = 0.45
    assert fit_mixing_rate(T, y)["status"] == "not_enough_data"
    assert fit_mixing_rate([], [])["status"] == "not_enough_data"


def test_unmeasurable_series_have_no_rate():
    rng = np.random.default_rng(3)
    flat = 0.45 + NOISE * rng.standard_normal(len(T))  # a dry bed that does not mix
    fit = fit_mixing_rate(T, flat)
    assert fit["status"] == "no_mixing" and fit["mixing_rate_per_s"] == 0.0
    # flat series: a false "ok" needs the amplitude and the rate both 2 standard errors above zero
    # by chance (at most the one-sided 2.3 % of either alone; 0 of 300 seeds in development)
    false_ok = sum(fit_mixing_rate(T, 0.45 + NOISE * np.random.default_rng(1000 + s).standard_normal(
        len(T)))["status"] == "ok" for s in range(100))
    assert false_ok <= 2
    rising = I_INF + 0.3 * (1 - np.exp(-5 * T)) + NOISE * rng.standard_normal(len(T))
    assert fit_mixing_rate(T, rising)["status"] == "no_mixing"
    # a real but tiny decay (5 % of the way to a random mixture) in little noise: well determined,
    # but a bed that did not mix; its rate is 0, not the fast wobble the fit finds
    wobble = 0.456 - 0.05 * (0.456 - 0.1118) * (1 - np.exp(-60 * T)) + 1e-5 * rng.standard_normal(len(T))
    still = fit_mixing_rate(T, wobble)
    assert still["status"] == "no_mixing" and still["mixing_rate_per_s"] == 0.0
    assert "did not mix" in still["reason"]
    # a decay much slower than the run: I_inf and k cannot be told apart
    slow = fit_mixing_rate(T, synthetic(4, rate=0.05))
    assert (slow["status"] == "unresolved" and math.isnan(slow["mixing_rate_per_s"])) or (
        slow["status"] == "no_mixing" and slow["mixing_rate_per_s"] == 0.0)
    # a decay over before the second output (1/k = 2 ms, outputs every 25 ms): without the
    # resolution check about a third of these fits came out "ok" at ~130 +- 30 /s; none may now
    for s in range(20):
        fast = fit_mixing_rate(T, synthetic(s, rate=500.0))
        assert fast["status"] == "unresolved" and math.isnan(fast["mixing_rate_per_s"]), s


# ----- the engine -------------------------------------------------------------------------------

TINY = {"run.settle_time": 0.004, "run.duration": 0.004, "run.output_interval": 0.002}


def test_run_records_the_intensity_and_the_fit(tmp_path):
    scene = Scene.from_toml("test-bed", TINY)
    result = run(scene, tmp_path / "run", quiet=True)
    ts, summary = result.timeseries, result.summary
    settle = round(scene["run"]["settle_time"] / summary["dem_dt"])
    before = ts["step"] < settle
    assert "segregation_intensity" in ts.columns and before.any()
    assert ts.loc[before, "segregation_intensity"].isna().all()  # no colours before the gas
    main = ts.loc[~before]
    assert len(main) == 3 and main["segregation_intensity"].notna().all()
    # each value is the intensity of that output's snapshot (positions and colours by id)
    with h5py.File(result.path / "snapshots.h5", "r") as h5:
        pos, col = h5["particles/position"][...], h5["particles/color"][...]
    assert np.array_equal(col, (pos[main.index[0], :, 0] >= 0.5 * scene["domain"]["width"]))
    for frame in main.index:
        assert main.loc[frame, "segregation_intensity"] == pytest.approx(
            segregation_intensity(pos[frame], col), rel=1e-12)
    # three points after the gas start: too few to fit
    assert summary["mixing_fit_status"] == "not_enough_data"
    assert summary["segregation_intensity_initial"] == main["segregation_intensity"].iloc[0]
    on_disk = json.loads((result.path / "summary.json").read_text())
    for key in ("mixing_rate_per_s", "mixing_rate_stderr", "segregation_intensity_initial",
                "segregation_intensity_final", "mixing_fit_status", "mixing_fit_reason"):
        assert key in on_disk, key
    assert on_disk["mixing_rate_per_s"] is None  # NaN is written as null


def test_mixing_progress_is_the_fraction_of_the_way_to_random():
    from fluidsweep.analysis.mixing import RANDOM_INTENSITY, mixing_progress

    # from 0.45 to half-way to a random mixture (0.1118): progress 0.5 exactly; NaNs (settling) skipped
    half = 0.5 * (0.45 + RANDOM_INTENSITY)
    assert mixing_progress([math.nan, 0.45, 0.4, half]) == pytest.approx(0.5, rel=1e-12)
    assert mixing_progress([0.45, 0.46]) < 0  # segregating further
    assert mixing_progress([0.45]) is None and mixing_progress([0.1, 0.1]) is None
