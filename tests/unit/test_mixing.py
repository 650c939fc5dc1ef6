"""The intensity of segregation and the mixing-rate fit (PHYSICS.md 10) against exact answers."""

import json
import math

import h5py
import numpy as np
import pytest
import scipy.sparse as sp

from fluidsweep import Scene, run
from fluidsweep.analysis.mixing import (
    MIN_POINTS,
    analytic_random_intensity,
    fit_mixing_rate,
    mixing_time,
    random_intensity,
    segregation_intensity,
)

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


# ----- I_r, the mixing time ---------------------------------------------------------------------


def test_random_intensity_equals_the_exact_shuffle_expectation():
    # A shuffle is a uniform permutation of N colours, N1 of them 1: E[b_j] = p = N1 / N and
    # E[b_j b_m] = q = p (N1 - 1) / (N - 1) for j != m. With c_i = (1/k) sum_{j in nb(i)} b_j and
    # d_j the number of lists that hold j:
    #   E[I^2] = (p + (k - 1) q) / k - (p sum d_j^2 + q ((sum d_j)^2 - sum d_j^2)) / (N k)^2,
    # below the analytic p (1 - p) / k. The lists come from all-pairs distances (not the KD-tree),
    # on a jittered square lattice (jitter 1e-3 a: no ties, the 20 neighbours of the lattice).
    rng = np.random.default_rng(2)
    side = 24
    g = np.arange(side, dtype=float)
    x = np.column_stack([np.repeat(g, side), np.tile(g, side), np.zeros(side * side)])
    x[:, :2] += 1e-3 * rng.standard_normal((side * side, 2))
    n = len(x)
    color = np.zeros(n, dtype=np.int8)
    color[: n * 2 // 5] = 1  # p = 0.4, by rows
    p = color.mean()
    q = p * (color.sum() - 1) / (n - 1)
    d = np.bincount(brute_neighbours(x).ravel(), minlength=n).astype(float)
    exact = (p + (K - 1) * q) / K - (p * (d**2).sum() + q * (d.sum() ** 2 - (d**2).sum())) / (n * K) ** 2
    shuffles = 400
    i_r = random_intensity(x, color, shuffles=shuffles, seed=5)
    # the rms over 400 shuffles: its square within 4 standard errors of the mean of I^2, whose
    # sd over shuffles is measured (from 400 other shuffles)
    others = np.array([segregation_intensity(x, np.random.default_rng(10 + s).permutation(color)) ** 2
                       for s in range(shuffles)])
    assert i_r**2 == pytest.approx(exact, abs=4 * others.std(ddof=1) / math.sqrt(shuffles))
    # the analytic value is above: by the finite-population factor and the lists' overlap
    assert analytic_random_intensity(p) == pytest.approx(math.sqrt(p * (1 - p) / K), rel=1e-15)
    assert exact < analytic_random_intensity(p) ** 2
    assert math.isnan(random_intensity(x[:K], color[:K]))


def test_mixing_time_is_the_interpolated_crossing_of_ninety_percent():
    # from 0.45 towards I_r = 0.10: the level is 0.45 - 0.9 * 0.35 = 0.135, crossed between
    # t = 3 (0.20) and t = 4 (0.10) at 3 + 0.065 / 0.10 = 3.65, 2.65 s after the first point
    t = [1.0, 2.0, 3.0, 4.0, 5.0]
    y = [0.45, 0.35, 0.20, 0.10, 0.12]
    assert mixing_time(t, y, 0.10) == pytest.approx(2.65, rel=1e-12)
    assert math.isnan(mixing_time(t[:3], y[:3], 0.10))  # never 90 % of the way
    assert math.isnan(mixing_time(t, [0.05] * 5, 0.10))  # starts below I_r


# ----- the fit ----------------------------------------------------------------------------------

I_INF, I_0, RATE, NOISE = 0.11, 0.45, 5.0, 0.01
T = np.linspace(0.0, 1.0, 41)  # five decay times, 41 outputs


def synthetic(seed, t=T, rate=RATE, noise=NOISE):
    rng = np.random.default_rng(seed)
    return I_INF + (I_0 - I_INF) * np.exp(-rate * t) + noise * rng.standard_normal(len(t))


def ar1(rng, n, phi, sd):
    """An AR(1) series of marginal sd `sd`, lag-one correlation phi, started stationary."""
    w = rng.standard_normal(n)
    e = np.empty(n)
    e[0] = w[0]
    for i in range(1, n):
        e[i] = phi * e[i - 1] + math.sqrt(1 - phi**2) * w[i]
    return sd * e


def test_fit_returns_the_rate_within_its_stated_error():
    fit = fit_mixing_rate(T + 3.0, synthetic(0), I_INF)  # the gas starts at t = 3 s: times shifted
    assert fit["status"] == "ok" and fit["reason"] is None and fit["n_points"] == len(T)
    assert fit["intensity_fit_asymptote"] == I_INF  # fixed, not fitted
    for key, true in (("mixing_rate_per_s", RATE), ("intensity_fit_initial", I_0)):
        assert abs(fit[key] - true) < 0.1 * true, key  # 10 %: many standard errors for this noise
    assert abs(fit["mixing_rate_per_s"] - RATE) < 3 * fit["mixing_rate_stderr"]
    # the free-asymptote diagnostic finds the same decay where the run spans five decay times
    assert fit["free_fit_rate_per_s"] == pytest.approx(RATE, rel=0.1)
    assert fit["free_fit_asymptote"] == pytest.approx(I_INF, abs=0.01)
    # a fast decay still resolved by the outputs (k dt = 1.5: 1/k = 17 ms, outputs every 25 ms)
    fast = fit_mixing_rate(T, synthetic(0, rate=60.0), I_INF)
    assert fast["status"] == "ok" and abs(fast["mixing_rate_per_s"] - 60.0) < 3 * fast["mixing_rate_stderr"]


def test_fixed_asymptote_measures_a_decay_longer_than_the_run():
    # k x run = 0.5 (the case: with I_inf free, 5 of 20 fits succeeded, mean k 0.95 for 0.5).
    # With I_r fixed all 20 succeed and their mean is within 3 standard errors of the true k.
    rates = []
    for s in range(20):
        fit = fit_mixing_rate(T, synthetic(200 + s, rate=0.5), I_INF)
        assert fit["status"] == "ok", fit["reason"]
        rates.append(fit["mixing_rate_per_s"])
    assert abs(np.mean(rates) - 0.5) < 3 * np.std(rates, ddof=1) / math.sqrt(len(rates))


# The coverage test: a quick-study-like series (41 outputs every 20 ms, k = 2.5 /s: two decay times)
# with AR(1) noise of sd 0.01 and correlation times tau = 0, 1 and 2 output intervals
# (phi = exp(-1 / tau)). 300 series per tau: a calibrated error covers the true k in 68.3 % of them,
# with a binomial sd of 2.7 %, so the required 60-76 % is +-3 sd (a calibrated method fails it with
# probability 0.3 % per tau) and catches an error off by 20 % either way (coverage 55 % or 79 %)
# with probability above 80 %. Measured over 1000 seeds (development): 0.71, 0.69, 0.65; the batch
# means hold while tau is under about n / 20 outputs (at n = 41, tau = 4: 0.59; at n = 101,
# tau = 8: 0.64). 900 fits, about 4 s.
COVERAGE_T = 0.02 * np.arange(41)
COVERAGE_RATE = 2.5


@pytest.mark.parametrize("tau", [0, 1, 2])
def test_batch_means_error_covers_the_rate_of_autocorrelated_series(tau):
    phi = math.exp(-1.0 / tau) if tau else 0.0
    series = 300
    covered, naive = 0, 0
    for s in range(series):
        clean = I_INF + (I_0 - I_INF) * np.exp(-COVERAGE_RATE * COVERAGE_T)
        y = clean + ar1(np.random.default_rng(1000 * tau + s), len(COVERAGE_T), phi, NOISE)
        fit = fit_mixing_rate(COVERAGE_T, y, I_INF)
        assert fit["status"] == "ok", fit["reason"]
        covered += abs(fit["mixing_rate_per_s"] - COVERAGE_RATE) < fit["mixing_rate_stderr"]
        # the white-noise error (residual-scaled covariance), for contrast
        amp, rate = fit["intensity_fit_initial"] - I_INF, fit["mixing_rate_per_s"]
        e = np.exp(-rate * COVERAGE_T)
        jac = np.column_stack([e, -amp * COVERAGE_T * e])
        res = amp * e - (y - I_INF)
        white = math.sqrt(np.linalg.inv(jac.T @ jac)[1, 1] * (res @ res) / (len(y) - 2))
        naive += abs(rate - COVERAGE_RATE) < white
    assert 0.60 <= covered / series <= 0.76
    if tau == 2:  # the test can fail: the white-noise error covers far less at tau = 2
        assert naive / series < 0.55


def test_too_short_series_is_not_enough_data():
    fit = fit_mixing_rate(T[: MIN_POINTS - 1], synthetic(0)[: MIN_POINTS - 1], I_INF)
    assert fit["status"] == "not_enough_data" and fit["n_points"] == MIN_POINTS - 1
    assert math.isnan(fit["mixing_rate_per_s"]) and math.isnan(fit["mixing_rate_stderr"])
    # NaNs (rows before the gas start) do not count as points
    y = np.full(len(T), np.nan)
    y[:3] = 0.45
    assert fit_mixing_rate(T, y)["status"] == "not_enough_data"
    assert fit_mixing_rate([], [])["status"] == "not_enough_data"


def test_unmeasurable_series_have_no_rate():
    rng = np.random.default_rng(3)
    flat = 0.45 + NOISE * rng.standard_normal(len(T))  # a dry bed that does not mix
    fit = fit_mixing_rate(T, flat, I_INF)
    assert fit["status"] == "no_mixing" and fit["mixing_rate_per_s"] == 0.0
    false_ok = sum(fit_mixing_rate(T, 0.45 + NOISE * np.random.default_rng(1000 + s).standard_normal(
        len(T)), I_INF)["status"] == "ok" for s in range(100))
    assert false_ok == 0  # a 10 % fall in 41 points of noise 0.01 is 0.034: 3.4 noise sds in all
    rising = I_INF + 0.3 * (1 - np.exp(-5 * T)) + NOISE * rng.standard_normal(len(T))
    assert fit_mixing_rate(T, rising, I_INF)["status"] == "no_mixing"
    # a real but tiny decay (5 % of the way to I_r) in little noise: a bed that did not mix
    wobble = 0.456 - 0.05 * (0.456 - I_INF) * (1 - np.exp(-60 * T)) + 1e-5 * rng.standard_normal(len(T))
    still = fit_mixing_rate(T, wobble, I_INF)
    assert still["status"] == "no_mixing" and still["mixing_rate_per_s"] == 0.0
    assert "did not mix" in still["reason"]
    # a decay over before the second output (1/k = 2 ms, outputs every 25 ms): never "ok"
    for s in range(20):
        fast = fit_mixing_rate(T, synthetic(s, rate=500.0), I_INF)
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
        assert main.loc[frame, "segregation_intensity_random"] == pytest.approx(
            random_intensity(pos[frame], col), rel=1e-12)  # the same shuffles (seed 0)
    # three points after the gas start: too few to fit; the measured values are the series'
    assert summary["mixing_fit_status"] == "not_enough_data"
    assert summary["segregation_intensity_first"] == main["segregation_intensity"].iloc[0]
    assert summary["segregation_intensity_last"] == main["segregation_intensity"].iloc[-1]
    # I_r: the rms of the rows' shuffled intensities; the analytic value at the colour fraction
    assert summary["segregation_intensity_random"] == pytest.approx(
        math.sqrt((main["segregation_intensity_random"] ** 2).mean()), rel=1e-12)
    p = col.mean()
    analytic = math.sqrt(p * (1 - p) / K)
    assert summary["segregation_intensity_random_analytic"] == pytest.approx(analytic, rel=1e-12)
    on_disk = json.loads((result.path / "summary.json").read_text())
    for key in ("mixing_rate_per_s", "mixing_rate_stderr", "segregation_intensity_first",
                "segregation_intensity_last", "segregation_intensity_fit_initial",
                "segregation_intensity_fit_asymptote", "segregation_intensity_random", "mixing_time_s",
                "mixing_fit_status", "mixing_fit_reason"):
        assert key in on_disk, key
    for old in ("segregation_intensity_initial", "segregation_intensity_final"):
        assert old not in on_disk
    assert on_disk["mixing_rate_per_s"] is None  # NaN is written as null


def test_mixing_progress_is_the_fraction_of_the_way_to_random():
    from fluidsweep.analysis.mixing import RANDOM_INTENSITY, mixing_progress

    # from 0.45 to half-way to a random mixture (0.1118): progress 0.5 exactly; NaNs (settling) skipped
    half = 0.5 * (0.45 + RANDOM_INTENSITY)
    assert mixing_progress([math.nan, 0.45, 0.4, half]) == pytest.approx(0.5, rel=1e-12)
    assert mixing_progress([0.45, 0.4, 0.275], 0.1) == pytest.approx(0.5, rel=1e-12)  # to a given I_r
    assert mixing_progress([0.45, 0.46]) < 0  # segregating further
    assert mixing_progress([0.45]) is None and mixing_progress([0.1, 0.1]) is None
