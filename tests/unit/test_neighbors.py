"""Neighbour search and pair history (fluidsweep.dem.neighbors), alone and inside the engine.

The three searches must return the same set of pairs closer than R_i + R_j + skin (strictly), each
once and oriented ids[a] < ids[b]. Brute force is the reference; it is itself checked against
scipy's cKDTree. Pair history must survive every rebuild of the list.
"""

import csv
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fluidsweep import cli
from fluidsweep.dem.fill import lattice
from fluidsweep.dem.neighbors import SEARCHES, carry_history, search
from fluidsweep.dem.state import DemState
from fluidsweep.engine import Simulation
from fluidsweep.physics.contact import hertz_stiffness, mindlin_stiffness
from fluidsweep.scene import Scene


def id_pairs(pairs, ids):
    """The pairs as a set of global-id tuples; checks orientation, dtype and that none repeats."""
    assert pairs.dtype == np.int32 and pairs.ndim == 2 and pairs.shape[1] == 2
    a, b = ids[pairs[:, 0]], ids[pairs[:, 1]]
    assert np.all(a < b), "every pair is oriented ids[a] < ids[b]"
    found = set(zip(a.tolist(), b.tolist(), strict=True))
    assert len(found) == len(pairs), "no pair is listed twice"
    return found


def kdtree_pairs(x, radius, ids, skin):
    """Independent reference: cKDTree candidates within the largest cutoff, kept if d < R_i+R_j+skin."""
    if len(x) < 2:
        return set()
    cand = cKDTree(x).query_pairs(2.0 * radius.max() + skin, output_type="ndarray")
    i, j = cand[:, 0], cand[:, 1]
    d = x[i] - x[j]
    d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]  # the kernels' expression
    cut = radius[i] + radius[j] + skin
    keep = d2 < cut * cut
    a, b = ids[i[keep]], ids[j[keep]]
    return set(zip(np.minimum(a, b).tolist(), np.maximum(a, b).tolist(), strict=True))


def check_searches(x, radius, ids, skin, lo, hi):
    """All three searches agree with brute force and with cKDTree; returns the pairs found."""
    x = np.ascontiguousarray(x, dtype=float)
    radius = np.ascontiguousarray(np.broadcast_to(radius, (len(x),)), dtype=float)
    ids = np.ascontiguousarray(ids, dtype=np.int64)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    ref = id_pairs(search("brute", x, radius, ids, skin, lo, hi), ids)
    assert ref == kdtree_pairs(x, radius, ids, skin)
    for method in SEARCHES:
        pairs = search(method, x, radius, ids, skin, lo, hi)
        assert id_pairs(pairs, ids) == ref, method
        d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
        assert np.all(d < radius[pairs[:, 0]] + radius[pairs[:, 1]] + skin), method
    return ref


def shuffled_ids(rng, n):
    """Global ids that are neither local order nor contiguous, as on a rank after migration."""
    return rng.choice(10 * n + 1, size=n, replace=False)


@pytest.mark.parametrize("seed", range(4))
def test_random_cloud_3d(seed):
    rng = np.random.default_rng(seed)
    n, r = 400, 0.5
    hi = rng.uniform(4.0, 12.0, 3)  # box sides that are not multiples of the cell width
    x = rng.uniform(0.0, 1.0, (n, 3)) * hi
    found = check_searches(x, r, shuffled_ids(rng, n), 0.1, np.zeros(3), hi)
    assert len(found) > 50  # the cloud is dense enough that many pairs are tested


def test_planar_monolayer_bed():
    """A pseudo-2D bed from the engine's lattice: thickness one diameter, one cell across z."""
    rng = np.random.default_rng(7)
    r, width, height = 5e-4, 0.02, 0.03
    x = lattice(300, r, width, height, 2 * r, seed=3)
    assert np.all(x[:, 2] == r)
    found = check_searches(x, r, shuffled_ids(rng, len(x)), 0.2 * r, np.zeros(3), [width, height, 2 * r])
    # the lattice spacing (3 % of d across, 10 % between rows) with a 0.1 d skin links most
    # horizontal neighbours: at least one pair per particle
    assert len(found) > len(x)


def test_polydisperse_radii():
    rng = np.random.default_rng(11)
    n = 500
    radius = rng.uniform(0.1, 1.0, n)
    hi = np.array([15.0, 9.0, 6.0])
    x = rng.uniform(0.0, 1.0, (n, 3)) * hi
    skin = 0.05
    found = check_searches(x, radius, shuffled_ids(rng, n), skin, np.zeros(3), hi)
    # the polydisperse cutoff matters: some pairs closer than 2 R_max + skin are not pairs
    near = cKDTree(x).query_pairs(2 * radius.max() + skin)
    assert len(found) > 100 and len(near) > len(found)


def test_particles_on_cell_faces_and_box_corners():
    """Coordinates exactly on the NBS cell faces (width L / floor(L / h)), at lo, at hi and at all
    eight corners, plus coincident particles."""
    rng = np.random.default_rng(5)
    r, skin = 0.5, 0.1
    hi = np.array([7.7, 5.5, 4.4])
    h = 2 * r + skin
    faces = [np.arange(int(L / h) + 1) * (L / int(L / h)) for L in hi]
    n = 300
    x = rng.uniform(0.0, 1.0, (n, 3)) * hi
    snap = rng.random((n, 3)) < 0.5
    for k in range(3):
        x[snap[:, k], k] = rng.choice(faces[k], snap[:, k].sum())
    corners = np.array([[cx, cy, cz] for cx in (0, hi[0]) for cy in (0, hi[1]) for cz in (0, hi[2])])
    near_corners = np.clip(corners + rng.uniform(-0.6, 0.6, (8, 3)), 0.0, hi)
    x = np.vstack([x, corners, near_corners, x[:5]])  # the last five sit on top of others
    ids = shuffled_ids(rng, len(x))
    found = check_searches(x, r, ids, skin, np.zeros(3), hi)
    assert len(found) > 100

    def key(i, j):
        return (min(ids[i], ids[j]), max(ids[i], ids[j]))

    # each corner pairs with its partner (at most 0.6 sqrt(3) = 1.04 < 1.1 away), each copy with
    # its original (0 apart)
    assert all(key(n + c, n + 8 + c) in found for c in range(8))
    assert all(key(i, n + 16 + i) in found for i in range(5))


def test_cutoff_is_strict():
    """d == R_i + R_j + skin is not a pair, one ulp closer is (dyadic numbers: exact arithmetic)."""
    r, skin = 0.5, 0.25  # cutoff 1.25; the pair straddles the cell face at x = 2.0 (h = 1.25,
    hi = np.array([10.0, 10.0, 10.0])  # 8 cells of width 1.25 across x)
    ids = np.array([0, 1])
    for x1, expect in ((2.25, set()), (np.nextafter(2.25, 0.0), {(0, 1)})):
        x = np.array([[1.0, 1.0, 1.0], [x1, 1.0, 1.0]])
        assert check_searches(x, r, ids, skin, np.zeros(3), hi) == expect


@pytest.mark.parametrize(
    ("x", "expect"),
    [
        (np.zeros((0, 3)), set()),
        (np.array([[1.0, 1.0, 1.0]]), set()),
        (np.array([[1.0, 1.0, 1.0], [1.9, 1.5, 1.0]]), {(3, 8)}),  # 1.03 apart, cutoff 1.1
        (np.array([[1.0, 1.0, 1.0], [2.0, 1.5, 1.0]]), set()),  # 1.118 apart
    ],
)
def test_tiny_n(x, expect):
    ids = np.array([8, 3])[: len(x)]
    for method in SEARCHES:
        pairs = search(method, x, np.full(len(x), 0.5), ids, 0.1, np.zeros(3), np.full(3, 4.0))
        assert pairs.shape == (len(expect), 2)
    assert check_searches(x, 0.5, ids, 0.1, np.zeros(3), np.full(3, 4.0)) == expect


def test_box_of_one_cell():
    """A box narrower than one cutoff in every direction: a single cell holds everything."""
    rng = np.random.default_rng(2)
    hi = np.array([1.05, 0.9, 1.0])  # all below h = 1.1
    x = rng.uniform(0.0, 1.0, (60, 3)) * hi
    found = check_searches(x, 0.5, shuffled_ids(rng, 60), 0.1, np.zeros(3), hi)
    assert 0 < len(found) < 60 * 59 // 2  # some pairs (up to 1.65 apart) are out of range


def _history_case(seed):
    """Old list at x0 with random springs (some zero: out of contact), new list after a move."""
    rng = np.random.default_rng(seed)
    n, r, skin = 300, 0.5, 0.2
    hi = np.full(3, 8.0)
    ids = shuffled_ids(rng, n)
    n_ids = int(ids.max()) + 1
    radius = np.full(n, r)
    x0 = rng.uniform(0.0, 1.0, (n, 3)) * hi
    x1 = np.clip(x0 + rng.normal(0.0, 0.15, (n, 3)), 0.0, hi)
    old = search("nbs", x0, radius, ids, skin, np.zeros(3), hi)
    hist = rng.normal(0.0, 1e-6, (len(old), 3))
    hist[rng.random(len(old)) < 0.2] = 0.0
    return ids, n_ids, radius, x1, skin, hi, old, hist


def _expected_history(old, hist, new, ids_old, ids_new):
    by_key = {(ids_old[a], ids_old[b]): h for (a, b), h in zip(old, hist, strict=True)}
    out = np.zeros((len(new), 3))
    for p, (a, b) in enumerate(new):
        if (ids_new[a], ids_new[b]) in by_key:
            out[p] = by_key[(ids_new[a], ids_new[b])]
    return out


@pytest.mark.parametrize("method", SEARCHES)
def test_carry_history_keeps_persisting_pairs_exactly(method):
    ids, n_ids, radius, x1, skin, hi, old, hist = _history_case(3)
    new = search(method, x1, radius, ids, skin, np.zeros(3), hi)
    got = carry_history(old, hist, new, ids, n_ids)
    assert np.array_equal(got, _expected_history(old, hist, new, ids, ids))  # bit for bit
    old_keys, new_keys = id_pairs(old, ids), id_pairs(new, ids)
    kept = len(old_keys & new_keys)
    # the move leaves persisting, new and vanished pairs, and loaded springs among the persisting
    assert kept > 100 and len(new_keys - old_keys) > 20 and len(old_keys - new_keys) > 20
    assert np.count_nonzero(np.any(got != 0.0, axis=1)) > 50


def test_carry_history_after_permuting_particles():
    """Particles reordered between builds (as by migration): the history follows the global ids.

    carry_history reads one ids array for both lists, so the old list is first expressed in the
    new local order (its rows are unchanged)."""
    ids, n_ids, radius, x1, skin, hi, old, hist = _history_case(4)
    rng = np.random.default_rng(9)
    perm = rng.permutation(len(ids))
    where = np.argsort(perm)  # old local index -> new local index
    ids_p = ids[perm]
    old_p = where[old].astype(np.int32)
    new_p = search("sort", x1[perm], radius[perm], ids_p, skin, np.zeros(3), hi)
    got = carry_history(old_p, hist, new_p, ids_p, n_ids)
    assert np.array_equal(got, _expected_history(old, hist, new_p, ids, ids_p))
    # and the same springs as without the permutation, pair by pair
    new = search("nbs", x1, radius, ids, skin, np.zeros(3), hi)
    plain = carry_history(old, hist, new, ids, n_ids)
    by_key = {(ids[a], ids[b]): h for (a, b), h in zip(new, plain, strict=True)}
    for (a, b), h in zip(new_p, got, strict=True):
        assert np.array_equal(h, by_key[(ids_p[a], ids_p[b])])


def test_carry_history_empty_lists():
    ids = np.arange(3)
    none = np.zeros((0, 2), dtype=np.int32)
    some = np.array([[0, 1], [1, 2]], dtype=np.int32)
    assert carry_history(none, np.zeros((0, 3)), some, ids, 3).tolist() == [[0.0] * 3] * 2
    assert carry_history(some, np.ones((2, 3)), none, ids, 3).shape == (0, 3)


def _clone(s: DemState) -> DemState:
    return DemState(**{k: v.copy() for k, v in s.arrays().items()}, step=s.step, time=s.time)


def test_engine_same_trajectory_with_every_search():
    """test-bed collapsing onto the floor: 15000 steps with NBS, then 600 more from that state with
    each search, each forced to rebuild its list at the first step (its history carried over
    from the NBS list, so orientation is shared by all three).

    Tolerance 1e-12 m (1e-9 d): the runs differ only in the order the pairs are summed into f,
    a relative change of ~1e-16 of each force, giving differences in x far below one ulp of x
    (1e-18 m) over 600 steps (measured: 0); a missed or spurious pair would change its particles'
    positions by at least g dt^2 = 4e-11 m in one step, and by far more at impact.
    """
    sim = Simulation(Scene.from_toml("test-bed"))
    sim.advance(15000)
    base = sim.state
    assert sim.contacts >= 20  # a bed in contact, not free fall
    final = {}
    for method in SEARCHES:
        run = Simulation(
            Scene.from_toml("test-bed", {"numerics.neighbor_search": method}), _clone(base)
        )
        run.state.x_build[:] = np.inf  # rebuild at the first step
        run.advance(600)
        assert run.rebuilds >= 2 and run.contacts >= 40
        final[method] = run.state
    ref = final["brute"]
    for method in ("nbs", "sort"):
        s = final[method]
        assert np.abs(s.x - ref.x).max() <= 1e-12
        assert id_pairs(s.pairs, s.ids) == id_pairs(ref.pairs, ref.ids)


R_PYR = 5e-4


def _pyramid_scene(skin: float) -> Scene:
    """Two spheres on the floor 0.2 R apart with a third resting on both; far away a fourth rolls
    along the floor, moving more than half the skin every few steps when the skin is small."""
    r = R_PYR
    half = r + 0.1 * r
    top = r + 2 * r * math.cos(math.asin(half / (2 * r)))
    pos = [[5e-3 - half, r, r], [5e-3 + half, r, r], [5e-3, top, r], [15e-3, r, r]]
    vel = [[0.0, 0.0, 0.0]] * 3 + [[0.02, 0.0, 0.0]]
    return Scene.from_dict(
        {
            "name": "pyramid",
            "domain": {"width": 0.02, "height": 0.006, "thickness": 2 * r},
            "particles": {
                "radius": r,
                "positions": pos,
                "velocities": vel,
                "friction": 0.6,
                "restitution": 0.5,
            },
            "numerics": {"stiffness_scale": 1e-3, "neighbor_skin": skin},
            "run": {"duration": 0.01},
        }
    )


def _pyramid(skin: float, forget_at: int | None = None) -> Simulation:
    sim = Simulation(_pyramid_scene(skin))
    if forget_at is not None:
        sim.advance(forget_at)
        sim.state.hist[:] = 0.0  # what a rebuild that lost the history would do
    sim.advance(6000 - (forget_at or 0))
    return sim


def test_tangential_springs_survive_rebuilds():
    """A three-sphere pyramid stands only by friction: its pair springs are loaded (statics of
    the symmetric pyramid: N = W/2 and F_t = (W/2) tan(theta/2) at each upper contact, theta the
    contact angle from vertical). With a skin of 2e-4 d the list is rebuilt every few steps, and
    the pyramid ends exactly where it ends without rebuilds; forgetting the springs once moves it.
    """
    still = _pyramid(1.5)  # skin 1.5 d: the roller never moves half of it, no rebuild
    busy = _pyramid(2e-4)
    assert still.rebuilds == 0 and busy.rebuilds > 1000
    s = still.state
    weight = s.mass[2] * 9.81
    d = s.x[2] - s.x[1]
    theta = math.atan2(abs(d[0]), d[1])
    alpha = 2 * R_PYR - np.linalg.norm(d)
    k_t = mindlin_stiffness(still.contact.g_star, R_PYR / 2, alpha)
    row = [i for i, (a, b) in enumerate(s.pairs.tolist()) if {a, b} == {1, 2}][0]
    f_t = k_t * np.linalg.norm(s.hist[row])
    # at rest after 6000 steps (about 35 periods of the loaded contact, damped by e = 0.5), the statics hold
    # to round-off of the residual motion (measured 5e-11 relative; allowed 1e-6); the spring
    # sticks: F_t / (mu N) = tan(theta / 2) / mu = 0.50 < 1
    normal = hertz_stiffness(still.contact.e_star, R_PYR / 2) * alpha**1.5
    assert normal == pytest.approx(0.5 * weight, rel=1e-6)
    assert f_t == pytest.approx(0.5 * weight * math.tan(theta / 2), rel=1e-6)
    assert f_t < 0.6 * 0.5 * weight
    # with and without rebuilds: the same contacts summed in the same order, so the same bits;
    # allowed 1e-12 m, round-off if the order changed, 1e-3 of the shift caused by losing history
    assert np.abs(busy.state.x - s.x).max() <= 1e-12
    forgot = _pyramid(1.5, forget_at=4000)
    assert np.abs(forgot.state.x[:3, 0] - s.x[:3, 0]).max() > 1e-9  # measured 4.6e-9 m


def test_bench_contact_detection(tmp_path):
    """`fluidsweep bench contact-detection` on small beds: one CSV row per size and method, brute
    force above --brute-max marked as not measured, the same pairs from every method, a plot."""
    argv = ["--sizes", "200", "500", "--repeats", "2", "--brute-max", "300", "--out", str(tmp_path)]
    assert cli.main(["bench", "contact-detection", *argv]) == 0
    with open(tmp_path / "contact-detection.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(int(r["n"]), r["method"]) for r in rows] == [
        (n, m) for n in (200, 500) for m in ("nbs", "sort", "brute")
    ]
    brute_500 = rows[-1]
    assert brute_500["measured"] == "False" and brute_500["time_min_ms"] == ""
    for n in (200, 500):
        measured = [r for r in rows if int(r["n"]) == n and r["measured"] == "True"]
        assert len({r["pairs"] for r in measured}) == 1 and int(measured[0]["pairs"]) > n
    assert (tmp_path / "contact-detection.png").stat().st_size > 1000
