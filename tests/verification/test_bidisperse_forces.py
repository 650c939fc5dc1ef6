"""Unequal spheres (issue 17 item 4, particles.radius_distribution): the pair kernels' forces on a
bidisperse set of pairs against the laws written out here pair by pair (PHYSICS.md 3-5 with
R* = R_a R_b / (R_a + R_b), m* = m_a m_b / (m_a + m_b) in Hertz-Mindlin and Tsuji, and the harmonic
bridge radius R = 2 R_a R_b / (R_a + R_b) in Mikami's fit, the rupture distance and the
lubrication; Willett et al. 2000 for the harmonic mean of unequal spheres), to round-off; and the
same laws on the forces of a `Simulation` primed from a scene of explicit radii; the drag and the
void fraction of each sphere's own size; the lubrication time-step bound of the worst pair.

Round-off: each force is a few dozen floating-point operations on values of one sign and no
cancellation beyond the normal force's elastic minus damping part (both of the same order here),
so the kernel and the formulas below agree to within a few 1e-16 relative; 1e-12 leaves room for
the compiler's reassociation and fused multiply-adds and still catches a wrong radius (a factor of
order 1)."""

import math

import numpy as np
import pytest

from fluidsweep import Scene
from fluidsweep.coupling.exchange import drag_state, void_fraction
from fluidsweep.dem.forces import pair_forces, pair_forces_wet
from fluidsweep.engine import Simulation
from fluidsweep.materials import Liquid, Material
from fluidsweep.physics.bridges import capillary_force

SMALL, BIG = 3e-4, 5e-4
GAMMA, MU, S_O, VHAT = 0.07, 1e-3, 1e-6, 1e-3
DT = 1e-7
REL = 1e-12


def scene(**particles) -> Scene:
    """A soft bidisperse scene without gravity; explicit radii and positions unless overridden."""
    p = {"radius": BIG, "radius_distribution": {"kind": "explicit", "radii": [SMALL, BIG]},
         "positions": [[0.003, 0.005, 0.002], [0.006, 0.005, 0.002]], **particles}
    p = {k: v for k, v in p.items() if v is not None}
    return Scene.from_dict({
        "domain": {"width": 0.02, "height": 0.01, "thickness": 0.004, "gravity": 0.0},
        "particles": p, "numerics": {"stiffness_scale": 1e-3},
        "liquid": {"surface_tension": GAMMA, "viscosity": MU, "min_separation": S_O, "bridge_volume": VHAT,
                   "contact_lubrication": "floored"},
        "run": {"duration": 0.0}})


def mass(r):
    return 2600.0 * 4.0 / 3.0 * math.pi * r**3


def contact_law(m: Material, ra, rb, xa, xb, va, vb, wa, wb, dt=DT):
    """Force on a and the torques on a and b of a fresh contact (spring zero before the step):
    Hertz k_n = 4/3 E* sqrt(R*) with Tsuji damping c_n sqrt(m* k_n) alpha^(1/4), clipped at zero;
    the Mindlin spring k_t = 8 G* sqrt(R* alpha) stretched by v_t dt, damped by
    c_t sqrt(m* 8 G* sqrt(R*)) alpha^(1/4), capped at mu F_n; torque -R n x F_t on each sphere."""
    cp = m.contact_params()
    d = xa - xb
    dist = np.linalg.norm(d)
    n = d / dist
    alpha = ra + rb - dist
    vc = va - vb + np.cross(n, ra * wa + rb * wb)
    vn = vc @ n
    vt = vc - vn * n
    r_star, m_star = ra * rb / (ra + rb), mass(ra) * mass(rb) / (mass(ra) + mass(rb))
    k_n = 4.0 / 3.0 * cp.e_star * math.sqrt(r_star)
    f_n = max(k_n * alpha**1.5 - cp.c_n * math.sqrt(m_star * k_n) * alpha**0.25 * vn, 0.0)
    k_t = 8.0 * cp.g_star * math.sqrt(r_star * alpha)
    eta_t = cp.c_t * math.sqrt(m_star * 8.0 * cp.g_star * math.sqrt(r_star)) * alpha**0.25
    ft = -k_t * vt * dt - eta_t * vt
    if np.linalg.norm(ft) > cp.mu * f_n:
        ft *= cp.mu * f_n / np.linalg.norm(ft)
    c = np.cross(n, ft)
    return f_n * n + ft, -ra * c, -rb * c


def bridge_law(q: Liquid, ra, rb, xa, xb, va, vb, wa, wb, dt=DT):
    """Force on a and torques on a and b of a bridge (PHYSICS.md 5) of radius R = 2 Ra Rb / (Ra + Rb)
    (None beyond the rupture distance h_c = R (0.62 theta + 0.99) Vhat^0.34): the Mikami pull
    `physics.bridges.capillary_force` at h (its contact value when overlapping), the normal
    lubrication c_n = 3 pi mu R^2 / max(h, S_o) on the pair's end-of-step velocity
    (c_n / (1 + c_n dt / (2 m*)), the kernel's Crank-Nicolson damper) and the tangential
    c_t = (8/15 ln(R / (2 max(h, S_o))) + 0.9588) 6 pi mu R; floored, both, while overlapping."""
    d = xa - xb
    dist = np.linalg.norm(d)
    n = d / dist
    h = dist - ra - rb
    r = 2.0 * ra * rb / (ra + rb)
    if h > r * (0.62 * q.contact_angle + 0.99) * q.bridge_volume**0.34:
        return None
    vc = va - vb + np.cross(n, ra * wa + rb * wb)
    vn = vc @ n
    m_star = mass(ra) * mass(rb) / (mass(ra) + mass(rb))
    h_eff = max(h, S_O)
    c_n = 3.0 * math.pi * MU * r * r / h_eff
    c_t = (8.0 / 15.0 * math.log(r / (2.0 * h_eff)) + 0.9588) * 6.0 * math.pi * MU * r
    lub = -c_t * (vc - vn * n)
    f = -(capillary_force(h, r, GAMMA, VHAT, 0.0) + c_n / (1.0 + 0.5 * c_n * dt / m_star) * vn) * n + lub
    c = np.cross(n, lub)
    return f, -ra * c, -rb * c


# (radius a, radius b, separation h: a float, or a fraction of the pair's rupture distance "0.95hc")
PAIRS = [(SMALL, BIG, -2e-6), (BIG, SMALL, -1e-6), (SMALL, SMALL, -1e-6), (BIG, BIG, -3e-6),
         (SMALL, BIG, 0.5 * S_O), (BIG, BIG, 0.5 * S_O), (SMALL, BIG, "0.5hc"), (SMALL, SMALL, "0.5hc"),
         # beyond h_c(R_small), within the small-big pair's: a kernel of the smaller radius ruptures it
         (SMALL, BIG, "0.95hc"),
         # beyond the pair's h_c, within h_c(R_big): a kernel of the larger radius keeps it
         (BIG, SMALL, "1.05hc"), (BIG, BIG, "0.95hc"), (SMALL, SMALL, "1.05hc")]


def pair_set(seed=3):
    """Isolated pairs of unequal spheres 5 mm apart, at random orientations, velocities and spins."""
    rng = np.random.default_rng(seed)
    rows = []
    for k, (ra, rb, h) in enumerate(PAIRS):
        if isinstance(h, str):
            h = float(h[:-2]) * 2 * ra * rb / (ra + rb) * 0.99 * VHAT**0.34
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        xb = np.array([0.005 * k, 0.0, 0.0])
        rows.append((ra, rb, xb + (ra + rb + h) * n, xb))
    radius = np.array([r for ra, rb, *_ in rows for r in (ra, rb)])
    x = np.array([p for *_, xa, xb in rows for p in (xa, xb)])
    v = rng.normal(scale=0.05, size=x.shape)
    w = rng.normal(scale=50.0, size=x.shape)
    return radius, x, v, w, np.arange(2 * len(rows), dtype=np.int32).reshape(-1, 2)


def close(kernel, law):
    scale = np.linalg.norm(law)
    assert np.linalg.norm(kernel - law) <= REL * scale + 1e-300, (kernel, law)


def test_bidisperse_contacts_and_bridges_match_the_laws_pair_by_pair():
    sc = scene()
    m, q = Material.from_scene(sc), Liquid.from_scene(sc)
    radius, x, v, w, pairs = pair_set()
    masses = mass(radius)
    f, tq = np.zeros_like(x), np.zeros_like(x)
    hist = np.zeros((len(pairs), 4))
    hist[:, 3] = 1.0  # every pair bridged before this step
    _, _, contacts, formed, ruptured = pair_forces_wet(
        x, v, w, radius, masses, pairs, hist, f, tq, m.contact_params(), q.bridge_params(), None, DT, len(x))
    expected_ruptures = 0
    for p, (a, b) in enumerate(pairs):
        args = (radius[a], radius[b], x[a], x[b], v[a], v[b], w[a], w[b])
        bridge = bridge_law(q, *args)
        if bridge is None:
            expected_ruptures += 1
            assert hist[p, 3] == 0.0 and not f[a].any() and not tq[b].any(), PAIRS[p]
            continue
        fa, ta, tb = bridge
        if radius[a] + radius[b] > np.linalg.norm(x[a] - x[b]):
            fc, tca, tcb = contact_law(m, *args)
            fa, ta, tb = fa + fc, ta + tca, tb + tcb
        close(f[a], fa)
        close(f[b], -fa)
        close(tq[a], ta)
        close(tq[b], tb)
    assert (contacts, formed, ruptured) == (4, 0, expected_ruptures) and expected_ruptures == 2


def test_bidisperse_dry_contacts_match_the_laws_pair_by_pair():
    sc = scene()
    m = Material.from_scene(sc)
    radius, x, v, w, pairs = pair_set(seed=5)
    touching = [p for p, (ra, rb, h) in enumerate(PAIRS) if not isinstance(h, str) and h < 0]
    pairs = pairs[touching]
    f, tq = np.zeros_like(x), np.zeros_like(x)
    pair_forces(x, v, w, radius, mass(radius), pairs, np.zeros((len(pairs), 3)), f, tq, m.contact_params(),
                DT, len(x))
    for a, b in pairs:
        fa, ta, tb = contact_law(m, radius[a], radius[b], x[a], x[b], v[a], v[b], w[a], w[b])
        close(f[a], fa)
        close(f[b], -fa)
        close(tq[a], ta)
        close(tq[b], tb)


def test_a_scene_of_explicit_radii_primes_the_forces_of_its_own_radii():
    """The chain scene -> state -> kernel: a Simulation of a bidisperse chain touching end to end
    (small, big, small, big, overlapping by a few 1e-10 of R_a + R_b, with velocities) holds, at its
    first force evaluation, each sphere's sum of the contact and bridge laws of its own pairs
    (the bridge forms at the touch). The overlap's own round-off (1 ulp of the distance in 1e-13 m)
    reaches only the minute Hertz part, 1e-7 of it; the capillary pull dominates the total."""
    radii = [SMALL, BIG, SMALL, BIG]
    overlaps = [2e-10, 4e-10, 3e-10]  # of R_a + R_b: within what the scene accepts as touching (1e-9)
    along = np.array([0.96, 0.28, 0.0])  # a unit vector
    xs = [np.array([0.004, 0.004, 0.002])]
    for k, o in enumerate(overlaps):
        xs.append(xs[-1] + (radii[k] + radii[k + 1]) * (1.0 - o) * along)
    pos = [c.tolist() for c in xs]
    vel = [[0.01, 0.0, 0.0], [-0.02, 0.01, 0.0], [0.0, -0.01, 0.003], [0.02, 0.0, 0.0]]
    sc = scene(radius_distribution={"kind": "explicit", "radii": radii}, positions=pos, velocities=vel)
    sim = Simulation(sc, None)
    s = sim.state
    assert s.radius.tolist() == radii
    m, q = sim.material, sim.liquid
    expected = np.zeros((4, 3))
    zero = np.zeros(3)
    x, v = np.asarray(pos), np.asarray(vel)
    for a in range(3):
        b = a + 1
        args = (radii[a], radii[b], x[a], x[b], v[a], v[b], zero, zero)
        pair = contact_law(m, *args, dt=sim.dt)[0] + bridge_law(q, *args, dt=sim.dt)[0]
        expected[a] += pair
        expected[b] -= pair
    order = np.argsort(s.ids)
    for i in range(4):
        close(s.f[order][i], expected[i])
    assert sim.bridges_formed == 3


def test_each_particle_feels_the_drag_of_its_own_diameter_and_fills_its_own_volume():
    """The coupling of unequal spheres (PHYSICS.md 6): in uniform fields (eps 0.5, then 0.9, gas at
    rest, no pressure gradient) each sphere's K = V_p beta / (1 - eps) is Ergun's (eps < 0.8) or
    Wen-Yu's (above) with its own d = 2R, written out here; and the void fraction's solid volume,
    summed over the cells, is the spheres' own 4/3 pi R_i^3 (no cell at the floor), to round-off."""
    rng = np.random.default_rng(4)
    n = 40
    radius = np.where(rng.random(n) < 0.5, SMALL, BIG)
    x = np.column_stack([rng.uniform(0.001, 0.019, n), rng.uniform(0.001, 0.009, n), np.full(n, 0.002)])
    v = rng.normal(scale=0.3, size=(n, 3))
    nx, ny, dx, dy, depth, rho_g, mu_g = 5, 3, 0.004, 0.01 / 3, 0.004, 1.23, 1.8e-5
    eps, hits = void_fraction(x, radius, nx, ny, dx, dy, depth, 0.01)
    assert hits == 0
    solid = ((1.0 - eps) * dx * dy * depth).sum()
    assert solid == pytest.approx((4.0 / 3.0 * math.pi * radius**3).sum(), rel=1e-12)
    for e in (0.5, 0.9):
        fields = (np.full((ny, nx), e), np.zeros((ny, nx + 1)), np.zeros((ny, nx + 1)),
                  np.zeros((ny + 1, nx)), np.zeros((ny + 1, nx)))
        k = drag_state(x, v, radius, *fields, dx, dy, rho_g, mu_g, 0)[:, 0]
        for i in range(n):
            d, slip, vol = 2 * radius[i], np.linalg.norm(v[i]), 4.0 / 3.0 * math.pi * radius[i] ** 3
            if e < 0.8:
                over = 150 * (1 - e) / e * mu_g / d**2 + 1.75 * rho_g * slip / d
            else:
                re = d * rho_g * e * slip / mu_g
                over = 0.75 * 24 / re * (1 + 0.15 * re**0.687) * e * rho_g * slip * e**-2.65 / d
            assert k[i] == pytest.approx(vol * over, rel=1e-12)


def test_the_lubrication_bound_of_unequal_spheres_is_their_worst_pair():
    """dt_lub = 2 m* / (3 c_n(S_o)), c_n(S_o) = 3 pi mu R^2 / S_o at the harmonic bridge radius: over
    the mass of the smaller sphere it is prop. to g(t) = t (1 + t) / (1 - t + t^2) with t = R_b / R_a
    (m* ~ R_a^3 t^3 / (1 + t^3), R ~ 2 R_a t / (1 + t)), which peaks at t = (1 + sqrt 3) / 2 and
    falls to 1 as t -> infinity: for radii 1:3 the small-big pair binds, g(3) / g(1) = 6/7 of the
    equal small pair's bound; for 3:5 the equal small pair binds (g(5/3) > g(1))."""
    def bound(lo, hi):
        sc = scene(radius=lo, radius_distribution={"kind": "uniform", "min": lo, "max": hi}, positions=None,
                   count=20)
        return Liquid.from_scene(sc).lubrication_time_step(Material.from_scene(sc))

    def equal(r):
        sc = scene(radius=r, radius_distribution=None, positions=None, count=20)
        return Liquid.from_scene(sc).lubrication_time_step(Material.from_scene(sc))

    assert bound(1e-4, 3e-4) == pytest.approx(6 / 7 * equal(1e-4), rel=1e-12)
    assert bound(SMALL, BIG) == pytest.approx(equal(SMALL), rel=1e-12)
