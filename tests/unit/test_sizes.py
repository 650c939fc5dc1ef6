"""particles.radius_distribution (fluidsweep.sizes): the radii are what the distribution says, the
scene refuses bad parameters and the one-layer box, and a polydisperse pour is reproducible."""

import math

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.spatial import cKDTree

from fluidsweep import Scene, SceneError, sizes
from fluidsweep.engine import Simulation, initial_state

UNIFORM = {"kind": "uniform", "min": 3e-4, "max": 5e-4}
LOGNORMAL = {"kind": "lognormal", "median": 4e-4, "geometric_sd": 1.25, "min": 2.5e-4, "max": 6e-4}
N = 20000
SE = 4.0  # tolerance in standard errors: a correct sampler fails at 6e-5 odds per check


def scene(dist=None, **over) -> Scene:
    data = {"domain": {"width": 0.01, "height": 0.02, "thickness": 0.003},
            "particles": {"count": 40, "radius": 4e-4},
            "numerics": {"stiffness_scale": 1e-3}, "run": {"duration": 0.0, "settle_time": 0.004}}
    if dist is not None:
        data["particles"]["radius_distribution"] = dist
    return Scene.from_dict(data, over)


def truncated_pdf(spec):
    """The density of the distribution, written from its definition (not from `sizes`)."""
    lo, hi = spec["min"], spec["max"]
    if spec["kind"] == "uniform":
        return lambda r: 1.0 / (hi - lo), lo, hi
    law = stats.lognorm(s=math.log(spec["geometric_sd"]), scale=spec["median"])
    mass = law.cdf(hi) - law.cdf(lo)
    return lambda r: law.pdf(r) / mass, lo, hi


@pytest.mark.parametrize("spec", [UNIFORM, LOGNORMAL], ids=["uniform", "lognormal"])
def test_the_moments_are_the_distributions(spec):
    """`sizes.moment` (closed forms) against the integral of the density, to quadrature accuracy."""
    pdf, lo, hi = truncated_pdf(spec)
    for k in (1, 2, 3, 4):
        exact = integrate.quad(lambda r, k=k: r**k * pdf(r), lo, hi, epsabs=0, epsrel=1e-12)[0]
        assert sizes.moment(sizes.check(spec), k) == pytest.approx(exact, rel=1e-9)


@pytest.mark.parametrize("spec", [UNIFORM, LOGNORMAL], ids=["uniform", "lognormal"])
def test_the_radii_follow_the_stated_distribution(spec):
    """N = 20000 radii: the sample mean within 4 standard errors sigma / sqrt(N) of the mean, the
    sample variance within 4 of its own, sqrt((mu_4 - sigma^4) / N) (the large-N standard error of
    s^2), all within the bounds, and the Kolmogorov-Smirnov distance to the truncated CDF below its
    0.1 % critical value 1.95 / sqrt(N). Clamping the lognormal onto its bounds instead of
    truncating it puts 5 % of the radii on the bounds: the KS distance would then be 0.03, 3x that."""
    spec = sizes.check(spec)
    r = sizes.sample(spec, N, seed=11)
    m1, m2, m3, m4 = (sizes.moment(spec, k) for k in (1, 2, 3, 4))
    var = m2 - m1**2
    mu4 = m4 - 4 * m3 * m1 + 6 * m2 * m1**2 - 3 * m1**4
    assert abs(r.mean() - m1) < SE * math.sqrt(var / N)
    assert abs(r.var(ddof=1) - var) < SE * math.sqrt((mu4 - var**2) / N)
    assert r.min() >= spec["min"] and r.max() <= spec["max"]
    pdf, lo, hi = truncated_pdf(spec)
    if spec["kind"] == "uniform":
        cdf = stats.uniform(lo, hi - lo).cdf
    else:
        law = stats.lognorm(s=math.log(spec["geometric_sd"]), scale=spec["median"])
        cdf = lambda x: (law.cdf(x) - law.cdf(lo)) / (law.cdf(hi) - law.cdf(lo))  # noqa: E731
        clamped = np.clip(law.rvs(size=N, random_state=np.random.default_rng(1)), lo, hi)
        assert stats.kstest(clamped, cdf).statistic > 1.95 / math.sqrt(N)
    assert stats.kstest(r, cdf).statistic < 1.95 / math.sqrt(N)


def test_the_radii_are_seeded_by_the_scene():
    a, b = initial_state(scene(UNIFORM)), initial_state(scene(UNIFORM))
    assert np.array_equal(a.radius, b.radius) and np.array_equal(a.x, b.x)
    c = initial_state(scene(UNIFORM, **{"run.seed": 1}))
    assert not np.array_equal(a.radius, c.radius)
    # the monodisperse pour's lattice is the one it was: its perturbation has a stream of its own
    assert np.array_equal(initial_state(scene()).x, initial_state(scene(**{"run.seed": 0})).x)


@pytest.mark.parametrize("spec", [UNIFORM, LOGNORMAL], ids=["uniform", "lognormal"])
def test_the_pour_places_unequal_spheres_apart_inside_the_box_off_one_plane(spec):
    sc = scene(spec, **{"particles.count": 400, "domain.height": 0.06})
    s = initial_state(sc)
    box = np.array([0.01, 0.06, 0.003])
    assert (s.x - s.radius[:, None] >= 0).all() and (s.x + s.radius[:, None] <= box).all()
    pairs = cKDTree(s.x).query_pairs(2 * s.radius.max(), output_type="ndarray")
    gap = np.linalg.norm(s.x[pairs[:, 0]] - s.x[pairs[:, 1]], axis=1) - s.radius[pairs].sum(axis=1)
    assert gap.min() > 0
    assert np.ptp(s.x[:, 2]) > 0.1 * 0.003


def test_a_polydisperse_pour_runs_and_repeats_bit_for_bit():
    """20 ms of a lognormal pour (20000 steps): the bed falls onto the floor (its top drops by more
    than the lattice's 10 % row gaps can account for at rest), overlaps stay below 1 % of a
    diameter, and a second run repeats it bit for bit."""
    runs = []
    for _ in range(2):
        sim = Simulation(scene(LOGNORMAL))
        top0 = float((sim.state.x[:, 1] + sim.state.radius).max())
        sim.advance(round(0.02 / sim.dt))
        runs.append((sim.state, sim.counts()))
    (a, counts), (b, _) = runs
    assert np.array_equal(a.x, b.x) and np.array_equal(a.w, b.w) and np.array_equal(a.radius, b.radius)
    assert float((a.x[:, 1] + a.radius).max()) < top0 - 2e-4
    assert (a.x[:, 1] - a.radius).min() > -1e-5 and counts.max_overlap < 0.01


def test_the_time_step_is_the_smallest_spheres():
    """Rayleigh time of the smallest radius; the Hertz time of its pairs (the equal pair of smallest
    spheres is the shortest: t_c ~ (m* / sqrt(R*))^(2/5), least at R_b = R_a)."""
    poly = Simulation(scene(UNIFORM)).dt_info
    small = Simulation(scene(**{"particles.radius": 3e-4})).dt_info
    assert poly["rayleigh_time"] == pytest.approx(small["rayleigh_time"], rel=1e-14)
    assert poly["hertz_contact_time"] == pytest.approx(small["hertz_contact_time"], rel=1e-12)


BAD = [
    ({"kind": "normal", "min": 1e-4, "max": 2e-4}, "kind"),
    ({"kind": "uniform", "min": 3e-4}, "missing: max"),
    ({"kind": "uniform", "min": 3e-4, "max": 5e-4, "sd": 1}, "unknown: sd"),
    ({"kind": "uniform", "min": 5e-4, "max": 3e-4}, "must be below max"),
    ({"kind": "uniform", "min": -1e-4, "max": 3e-4}, r"min = -0.0001: must be > 0"),
    ({**LOGNORMAL, "geometric_sd": 0.5}, "geometric_sd = 0.5: must be a number > 1"),
    ({**LOGNORMAL, "median": 7e-4}, "median 0.0007 must lie strictly between"),
    ({"kind": "explicit", "radii": [4e-4] * 39}, "39 radii for 40 particles"),
    ({"kind": "explicit", "radii": [4e-4] * 39 + [0.0]}, r"radii\[39\] = 0.0: must be > 0"),
    ("big", "expected a table"),
]


@pytest.mark.parametrize("spec, message", BAD)
def test_bad_distributions_are_refused_by_name(spec, message):
    with pytest.raises(SceneError, match="particles.radius_distribution") as err:
        scene(spec)
    assert err.match(message)


def test_the_reference_radius_lies_within_the_distribution():
    with pytest.raises(SceneError, match=r"particles.radius = 0.0002: .*reference radius.*mean 0.0004"):
        scene(UNIFORM, **{"particles.radius": 2e-4})


def test_the_one_layer_planar_box_is_refused_for_unequal_spheres():
    """A box one largest diameter thick (the thesis' pseudo-2D bed) or any box thinner than the
    smallest plus the largest diameter holds the spheres in one layer: the planar shortcut is exact
    only for equal spheres spanning the box, so unequal spheres there are refused."""
    for thickness in (1e-3, 1.59e-3):
        with pytest.raises(SceneError, match=r"domain.thickness = .*pseudo-2D planar.*at least 0.0016 m"):
            scene(UNIFORM, **{"domain.thickness": thickness})
    assert scene(UNIFORM, **{"domain.thickness": 1.6e-3})["domain"]["thickness"] == 1.6e-3
    # equal explicit radii are the monodisperse bed, which may be planar
    planar = scene({"kind": "explicit", "radii": [5e-4] * 40}, **{"domain.thickness": 1e-3,
                                                                "particles.radius": 5e-4})
    sim = Simulation(planar)
    assert sim.planar


def test_explicit_positions_are_checked_with_each_spheres_radius():
    base = {"kind": "explicit", "radii": [3e-4, 5e-4]}
    apart = [[0.003, 0.005, 0.0015], [0.003 + 8.5e-4, 0.005, 0.0015]]  # 0.85 mm > 0.3 + 0.5 mm
    sc = scene(base, **{"particles.positions": apart, "particles.count": 2})
    assert initial_state(sc).radius.tolist() == [3e-4, 5e-4]
    with pytest.raises(SceneError, match=r"positions\[0\] and \[1\] overlap"):
        scene(base, **{"particles.positions": [[0.003, 0.005, 0.0015], [0.00375, 0.005, 0.0015]],
                       "particles.count": 2})
    with pytest.raises(SceneError, match=r"positions\[1\] .* crosses a wall"):
        scene(base, **{"particles.positions": [[0.003, 0.005, 0.0015], [0.0096, 0.005, 0.0015]],
                       "particles.count": 2})
