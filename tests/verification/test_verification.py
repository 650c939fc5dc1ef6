"""DEM verification against theory (MFiX DEM-01 to DEM-06 style), each with a stated tolerance.

Glass spheres of the PHYSICS.md defaults (R = 0.5 mm, E = 66 GPa, nu = 0.25, rho = 2600,
mu = 0.29) unless a case says otherwise. Planar cases use a box of thickness 2R with the centres at
z = R, so the z walls are skipped exactly. Every case builds its scene from explicit positions and
velocities and reads `Simulation.state`.
"""

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial import cKDTree

from fluidsweep.engine import Simulation
from fluidsweep.materials import hertz_contact_time
from fluidsweep.scene import Scene

R = 5.0e-4
EPS = np.finfo(float).eps


def simulation(positions, velocities, box=(5e-3, 1e-2, 2 * R), gravity=0.0, numerics=None, **particles):
    """A Simulation of explicit spheres of radius R in a box (width, height, thickness)."""
    scene = Scene.from_dict(
        {
            "domain": {"width": box[0], "height": box[1], "thickness": box[2], "gravity": gravity},
            "particles": {
                "radius": R,
                "positions": np.asarray(positions, dtype=float).tolist(),
                "velocities": np.asarray(velocities, dtype=float).tolist(),
                **particles,
            },
            "numerics": numerics or {},
            "run": {"duration": 0.0},
        }
    )
    return Simulation(scene)


def advance_until(sim, done, max_steps=200_000):
    """Advance one step at a time until done() holds; returns the steps taken."""
    for n in range(1, max_steps + 1):
        sim.advance(1)
        if done():
            return n
    raise AssertionError(f"condition not reached in {max_steps} steps")


def stiffnesses(sim):
    """Hertz k_n = (4/3) E* sqrt(R*) of a particle pair (R* = R/2) and of a wall contact (R* = R)."""
    e_star, _ = sim.material.pair_constants()
    return 4.0 / 3.0 * e_star * math.sqrt(R / 2), 4.0 / 3.0 * e_star * math.sqrt(R)


def touching_pairs(x):
    """The pairs i < j that overlap, as an (m, 2) array, and their overlaps 2R - |x_i - x_j|."""
    pairs = cKDTree(x).query_pairs(2 * R, output_type="ndarray")
    return pairs, 2 * R - np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)


def wall_overlaps(x, hi):
    """Overlap of every particle with each of the six walls of the box [0, hi]."""
    return np.clip(np.concatenate([R - x, R - (hi - x)]), 0.0, None)


def cloud(box, seed, rms_speed):
    """64 spheres on a 4 x 4 x 4 lattice filling a cube of side `box`, jittered so that none touch
    each other or the cube's faces, with Gaussian velocities of the given rms speed."""
    rng = np.random.default_rng(seed)
    h = box / 4
    g = (np.arange(4) + 0.5) * h
    x = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    x += rng.uniform(-1.0, 1.0, x.shape) * 0.99 * (h / 2 - R)
    return x, rng.normal(0.0, rms_speed / math.sqrt(3), x.shape)


# 1. Free fall (DEM-01) -------------------------------------------------------------------------


def test_free_fall_is_exact():
    """Velocity Verlet integrates a constant acceleration exactly: x = x0 + v0 t - g t^2/2 and
    v = v0 - g t with t = n dt. Tolerance: round-off only, at most a few ulp per step accumulated
    coherently over n steps (4 n eps times the largest |x| or |v|)."""
    g, n = 9.81, 20000
    x0, v0 = np.array([2.5e-3, 5e-3, R]), np.array([0.02, 0.1, 0.0])
    sim = simulation([x0], [v0], gravity=g)
    sim.advance(n)
    s = sim.state
    t = n * sim.dt
    a = np.array([0.0, -g, 0.0])
    v_exact = v0 + a * t
    x_exact = x0 + v0 * t + 0.5 * a * t * t
    assert np.abs(s.v[0] - v_exact).max() <= 4 * n * EPS * np.abs(v_exact).max()
    assert np.abs(s.x[0] - x_exact).max() <= 4 * n * EPS * np.abs(x_exact).max()
    assert np.all(s.w == 0.0)


# 2. Normal restitution (DEM-02) --------------------------------------------------------------
#
# The Tsuji damping makes e independent of the impact speed; c(e) is calibrated on the continuous
# contact ODE, so the measured e differs from the scene's only by the time discretisation. That
# error is first order in dt and depends on where the contact begins within a step (the Tsuji
# force rises as alpha^(1/4)), so each speed is run at four phases of the step grid. Measured
# worst cases over the phases, speeds 0.05 to 3 m/s (wall / particle pair):
#   e = 0.9: dt_safety 0.2 (default): 0.16 % / 0.25 %
#   e = 0.5: dt_safety 0.2: 1.3 % / 1.6 % (over the 1 % target); 0.1: 0.60 % / 0.77 %
# so e = 0.5 runs at dt_safety = 0.1 (half the default), e = 0.9 at the default.

RESTITUTION_CASES = [(0.9, 0.2), (0.5, 0.1)]
IMPACT_SPEEDS = (0.05, 0.2, 1.0, 3.0)
PHASES = (0.0, 0.25, 0.5, 0.75)


def on_floor(v_normal, v_tangential, gap, numerics, **particles):
    """A sphere (no spin) at height R + gap moving at (v_tangential, -v_normal) toward the floor."""
    return simulation(
        [[2.5e-3, R + gap, R]], [[v_tangential, -v_normal, 0.0]], numerics=numerics, **particles
    )


def head_on(v0, gap, numerics, **particles):
    """Two spheres a gap apart along x, approaching each other at v0/2 each."""
    c = 2.5e-3
    return simulation(
        [[c - R - gap / 2, 5e-3, R], [c + R + gap / 2, 5e-3, R]],
        [[v0 / 2, 0.0, 0.0], [-v0 / 2, 0.0, 0.0]],
        numerics=numerics,
        **particles,
    )


def wall_impact(v_normal, v_tangential=0.0, phase=0.5, dt_safety=0.2, **particles):
    """Floor impact, no gravity, the contact starting `phase` of a step after the third step.
    Returns the state once the sphere has left the floor."""
    numerics = {"dt_safety": dt_safety}
    dt = on_floor(v_normal, v_tangential, 1e-6, numerics, **particles).dt
    sim = on_floor(v_normal, v_tangential, (3.0 + phase) * v_normal * dt, numerics, **particles)
    s = sim.state
    advance_until(sim, lambda: s.x[0, 1] >= R and s.v[0, 1] > 0.0)
    return s


def pair_impact(v0, phase, dt_safety, **particles):
    """Head-on collision at relative speed v0; returns the state once the spheres are apart."""
    numerics = {"dt_safety": dt_safety}
    sim = head_on(v0, (3.0 + phase) * v0 * head_on(v0, 1e-6, numerics, **particles).dt, numerics, **particles)
    s = sim.state
    advance_until(sim, lambda: s.x[1, 0] - s.x[0, 0] >= 2 * R and s.v[0, 0] < 0.0)
    return s


@pytest.mark.parametrize("e, dt_safety", RESTITUTION_CASES)
def test_restitution_wall(e, dt_safety):
    """Rebound speed / impact speed on the floor equals e within 1 % for 0.05 to 3 m/s."""
    errors = [
        wall_impact(v0, phase=phase, dt_safety=dt_safety, restitution=e).v[0, 1] / v0 / e - 1
        for v0 in IMPACT_SPEEDS
        for phase in PHASES
    ]
    assert max(map(abs, errors)) < 0.01, errors


@pytest.mark.parametrize("e, dt_safety", RESTITUTION_CASES)
def test_restitution_pair(e, dt_safety):
    """Head-on collision of two equal spheres: separation speed / approach speed equals e within
    1 %, and the total momentum stays zero (to round-off, 1e-12 of one particle's momentum)."""
    errors = []
    for v0 in IMPACT_SPEEDS:
        for phase in PHASES:
            s = pair_impact(v0, phase, dt_safety, restitution=e)
            errors.append((s.v[1, 0] - s.v[0, 0]) / v0 / e - 1)
            assert abs(s.v[0, 0] + s.v[1, 0]) <= 1e-12 * v0
    assert max(map(abs, errors)) < 0.01, errors


# 3. Elastic contact duration -----------------------------------------------------------------


def test_hertz_contact_time_formula():
    """materials.hertz_contact_time against t_c = 2 (a_max / v) int_0^1 (1 - x^(5/2))^(-1/2) dx with
    a_max = (5 m* v^2 / (4 k_n))^(2/5), k_n = 4/3 E* sqrt(R*) (Johnson 1985, 11.2), the integral
    done here numerically. Tolerance 1e-4: the module rounds the integral to 1.4716."""
    integral = quad(lambda u: (1.0 - u**2.5) ** -0.5, 0.0, 1.0)[0]
    m, r, e_star, v = 1.36e-6, 2.5e-4, 35.2e9, 0.7
    a_max = (5 * m * v**2 / (4 * (4 / 3 * e_star * math.sqrt(r)))) ** 0.4
    assert integral == pytest.approx(1.4716, abs=1e-4)
    assert hertz_contact_time(m, r, e_star, v) == pytest.approx(2 * integral * a_max / v, rel=1e-4)


@pytest.mark.parametrize("wall", [True, False], ids=["wall", "pair"])
@pytest.mark.parametrize("v0", [0.05, 0.5, 3.0])
def test_elastic_contact_duration(wall, v0):
    """e = 1: the steps in contact times dt equal the Hertz contact time within 2 % (the issue's
    bound); with dt = t_c / 400 the step count can be off by at most one step at either end, so
    the assertion is the sharper 2 dt (0.5 %). The largest sampled overlap equals a_max within
    1e-4 (the peak is sampled to (pi dt / t_c)^2 / 2 = 3e-5)."""
    probe = on_floor(v0, 0.0, 1e-6, {}, restitution=1.0)
    mass = probe.material.mass
    m_star, r_star = (mass, R) if wall else (mass / 2, R / 2)
    e_star, _ = probe.material.pair_constants()
    t_c = hertz_contact_time(m_star, r_star, e_star, v0)
    a_max = (5 * m_star * v0**2 / (4 * (4 / 3 * e_star * math.sqrt(r_star)))) ** 0.4
    dt = t_c / 400
    gap = 2.5 * v0 * dt
    if wall:
        sim = on_floor(v0, 0.0, gap, {"dt": dt}, restitution=1.0)
    else:
        sim = head_on(v0, gap, {"dt": dt}, restitution=1.0)
    s = sim.state

    def overlap():
        return R - s.x[0, 1] if wall else 2 * R - (s.x[1, 0] - s.x[0, 0])

    inside, peak = 0, 0.0
    while inside == 0 or overlap() > 0:
        sim.advance(1)
        if overlap() > 0:
            inside += 1
            peak = max(peak, overlap())
        assert s.step < 2000
    assert abs(inside * dt - t_c) <= 2 * dt
    assert peak == pytest.approx(a_max, rel=1e-4)


# 4. Static column (DEM-03 style) -------------------------------------------------------------


def test_static_column_overlaps_are_hertz():
    """Five spheres stacked on the floor settle to the Hertz overlaps of the weight above each
    contact: alpha = (F / k_n)^(2/3), F = (spheres above) m g, k_n of R* = R/2 between spheres and
    R* = R at the floor (E* is the same: the wall is of the particles' material).

    The equilibrium of velocity Verlet is the exact static equilibrium (F = 0 at rest), so the only
    error is what is left of the settling oscillation: its amplitude is at most |v| / omega_1, with
    omega_1 = 5.3e4 rad/s the slowest mode of the linearised column. The run asserts
    |v| < 1e-10 m/s, so the amplitude is below 2e-15 m, 3e-6 of the smallest overlap (0.69 nm);
    positions of a few mm carry a round-off of 1e-18 m. Tolerance 1e-5 relative on every overlap
    (measured 1.3e-8)."""
    k, g = 5, 9.81
    positions = [[1.5e-3, R + 2 * R * i, R] for i in range(k)]  # just touching
    sim = simulation(positions, [[0, 0, 0]] * k, box=(3e-3, 12e-3, 2 * R), gravity=g, restitution=0.3)
    sim.advance(40000)
    s = sim.state
    assert np.abs(s.v).max() < 1e-10
    k_pair, k_wall = stiffnesses(sim)
    weight = sim.material.mass * g
    expected = [(k * weight / k_wall) ** (2 / 3)]
    expected += [((k - 1 - i) * weight / k_pair) ** (2 / 3) for i in range(k - 1)]
    y = s.x[:, 1]
    measured = np.r_[R - y[0], 2 * R - np.diff(y)]
    np.testing.assert_allclose(measured, expected, rtol=1e-5)
    assert np.all(s.x[:, 0] == 1.5e-3)  # the normals stay exactly vertical


# 5. Slide to roll (DEM-04) -------------------------------------------------------------------


def test_slide_to_roll():
    """A sphere resting on the floor is given v0 with no spin. Coulomb sliding decelerates the
    contact-point slip u = v_x + R w_z at -(7/2) mu g (m dv = F_t dt, I dw = R F_t dt), so it
    rolls from t* = 2 v0 / (7 mu g) on, at v = 5/7 v0 exactly (the impulse balance J (1/m + R^2/I)
    = -v0 uses the same lever arm R in torque and slip), and then v = -R w_z.

    The sphere settles first (restitution 0.3) so that the elastic normal force, which sets the
    Coulomb limit, is m g; then v0 is set. Tolerances: slope 1e-6 (exact but for the residual
    normal oscillation: |v_y| < 1e-10 m/s, omega = 2.2e5 rad/s, so F_el is m g within 5e-7);
    t* 1e-4 (found by interpolating the exactly linear slip between samples 10 steps apart:
    dt / t* = 2e-5); final speed 1e-6 (what is left of the stuck tangential spring's oscillation,
    damped); rolling v = -R w_z to 1e-5, the ambiguity alpha / R = 3e-6 of the lever arm.
    Measured: slope 4e-9, t* 1.7e-5, speed 4e-12, rolling 2e-16."""
    g, v0 = 9.81, 0.05
    sim = simulation([[2e-3, R, R]], [[0, 0, 0]], box=(20e-3, 3e-3, 2 * R), gravity=g, restitution=0.3)
    mu = sim.material.friction
    sim.advance(20000)
    s = sim.state
    assert abs(s.v[0, 1]) < 1e-10
    s.v[0, 0] = v0
    t0, t_star = s.time, 2 * v0 / (7 * mu * g)
    times, slip = [], []
    while s.time - t0 < 1.5 * t_star:
        sim.advance(10)
        times.append(s.time - t0)
        slip.append(s.v[0, 0] + R * s.w[0, 2])
    times, slip = np.array(times), np.array(slip)

    sliding = times < 0.9 * t_star
    slope = np.polyfit(times[sliding], slip[sliding], 1)[0]
    assert slope == pytest.approx(-3.5 * mu * g, rel=1e-6)
    k = int(np.argmax(slip <= 0.0))
    t_cross = times[k - 1] + (times[k] - times[k - 1]) * slip[k - 1] / (slip[k - 1] - slip[k])
    assert t_cross == pytest.approx(t_star, rel=1e-4)

    sim.advance(20000)
    assert s.v[0, 0] == pytest.approx(5 / 7 * v0, rel=1e-6)
    assert -R * s.w[0, 2] == pytest.approx(s.v[0, 0], rel=1e-5)


def test_rolling_friction_decelerates_a_rolling_sphere_at_five_sevenths_mu_r_g():
    """Rolling resistance (particles.rolling_friction, the constant directional torque
    M = mu_r R F_n of Zhou et al. 1999): a sphere rolling on the floor without slip loses speed at
    a = mu_r g m R^2 / (I + m R^2) = 5/7 mu_r g (m dv = F_t dt, I dw = (R F_t + M) dt, v = -R w),
    whatever the friction, since the static friction it needs, 2/7 mu_r m g, is below mu m g; it
    stops at t = v0 / a and stays at rest (the torque is capped at what stops the rolling in one
    step, so it never reverses it).

    Tolerances: the deceleration 1e-6 (issue 17 asks 1 %; the torque uses R* = R while the lever
    arm of the contact force is R - alpha, alpha / R = 3e-6, but the torque balance uses R on both
    sides as the slide-to-roll test above does, and the normal force is m g within the settled
    sphere's residual oscillation, 5e-7); at rest after 1.2 v0 / a to 1e-4 v0. Measured: the
    deceleration within 8e-12 at mu_r 0.1 and 0.02; at rest to 1e-164."""
    g, v0, mu_r = 9.81, 0.05, 0.1
    sim = simulation([[2e-3, R, R]], [[0, 0, 0]], box=(20e-3, 3e-3, 2 * R), gravity=g, restitution=0.3,
                     rolling_friction=mu_r)
    sim.advance(20000)
    s = sim.state
    s.v[0, 0], s.w[0, 2] = v0, -v0 / R  # rolling, no slip
    a, t0 = 5.0 / 7.0 * mu_r * g, s.time
    t_stop = v0 / a
    times, speed = [], []
    while s.time - t0 < 0.8 * t_stop:
        sim.advance(200)
        times.append(s.time - t0)
        speed.append(s.v[0, 0])
    times, speed = np.array(times), np.array(speed)
    rolling = times > 0.05 * t_stop
    slope = np.polyfit(times[rolling], speed[rolling], 1)[0]
    assert slope == pytest.approx(-a, rel=1e-6)
    while s.time - t0 < 1.2 * t_stop:
        sim.advance(200)
    assert abs(s.v[0, 0]) < 1e-4 * v0
    assert abs(s.w[0, 2]) * R < 1e-4 * v0


# 6. Oblique impact (DEM-06, Thornton / Maw et al.) -------------------------------------------


@pytest.mark.parametrize("e", [1.0, 0.9, 0.5])
@pytest.mark.parametrize("ratio", [14.0, 20.0])
def test_oblique_impact_gross_sliding(e, ratio):
    """Gross sliding (v_t / v_n > (7/2) mu (1 + e), here ratio = v_t / (mu v_n) of at least twice
    that): Coulomb friction acts at every step of the contact, so the tangential impulse is exactly
    mu times the normal one: Delta v_t = mu (1 + e') v_n with e' the measured restitution, and the
    spin is w_z R = -(5/2) Delta v_t (torque R F_t, I = (2/5) m R^2): w = 5 mu (1 + e) v_n / (2 R).
    Both hold step by step, so to round-off: tolerance 1e-9 relative, at four phases.

    This fails for e < 1 when the Coulomb limit is taken on the elastic part of the normal force
    (PHYSICS.md 4 as written) instead of the total normal force that produces the normal impulse."""
    v_n, mu = 1.0, 0.29
    v_t = ratio * mu * v_n
    for phase in PHASES:
        s = wall_impact(v_n, v_t, phase=phase, restitution=e, friction=mu)
        coulomb = mu * (1 + s.v[0, 1] / v_n) * v_n
        assert v_t - s.v[0, 0] == pytest.approx(coulomb, rel=1e-9)
        assert -s.w[0, 2] * R == pytest.approx(2.5 * coulomb, rel=1e-9)
        assert s.v[0, 1] / v_n == pytest.approx(e, rel=0.01)  # the restitution is that of section 2


@pytest.mark.parametrize("ratio", [0.25, 0.5, 0.75])
def test_oblique_impact_sticking(ratio):
    """Full sticking, e = 1, nu = 1/4: the no-slip Mindlin spring F_t = -k_t(alpha) xi returns the
    contact point's tangential velocity unchanged (beta = u_out / u_in = +1, no spin left).

    Derivation (this model, not Maw's microslip theory): with alpha'' = -(k_n / m) alpha^(3/2), the
    function y = alpha alpha' obeys y'' = -(9/2)(k_n / m) alpha^(1/2) y, which is the slip
    equation m_t xi'' = -k_t xi (m_t = 2 m / 7, k_t = 8 G* sqrt(R alpha)) exactly when
    28 G* = 6 E*, i.e. G*/E* = (1 - nu) / (2 (2 - nu)) = 3/14 at nu = 1/4. So xi = (v_t / v_n^2)
    alpha alpha', and xi' = v_t (alpha'^2 - (k_n/m) alpha^(5/2)) / v_n^2 = v_t again at separation.
    |F_t| / F_n = (9/7) (v_t / v_n) |alpha'| / v_n <= mu, so the contact never slides while
    v_t / (mu v_n) <= 7/9. Maw et al. (1976) find a reduced or reversed beta at small incidence
    because Mindlin-Deresiewicz microslip dissipates; the no-slip spring leaves that out. A wrong
    rotation coupling, torque sign or G* moves beta far from 1 (e.g. the printed eq 2-10's G*
    gives beta ~ -0.3, slip without rotation beta ~ -0.9).

    Tolerance: the spring is stretched by v_t dt in the step the contact begins, whatever part of
    the step it lasted; an initial spring error of up to v_t dt changes the rebound slip by up to
    omega_t dt relative, omega_t = sqrt(k_t(a_max) / m_t) at the peak overlap. At dt_safety 0.05
    this is 5.3 %, which is the tolerance (measured at most 1.2 %, first order in dt)."""
    v_n, mu = 1.0, 0.29
    v_t = ratio * mu * v_n
    betas = []
    for phase in PHASES:
        s = wall_impact(v_n, v_t, phase=phase, dt_safety=0.05, restitution=1.0, friction=mu)
        betas.append((s.v[0, 0] + R * s.w[0, 2]) / v_t)
    probe = on_floor(v_n, v_t, 1e-6, {"dt_safety": 0.05}, restitution=1.0, friction=mu)
    m = probe.material
    assert m.poisson_ratio == 0.25
    e_star, g_star = m.pair_constants()
    assert g_star / e_star == pytest.approx(3 / 14, rel=1e-12)
    a_max = (5 * m.mass * v_n**2 / (4 * stiffnesses(probe)[1])) ** 0.4
    omega_t = math.sqrt(8 * g_star * math.sqrt(R * a_max) / (2 * m.mass / 7))
    tolerance = omega_t * probe.dt
    assert tolerance < 0.06
    assert max(abs(b - 1) for b in betas) < tolerance, betas


# 7. Energy conservation ----------------------------------------------------------------------
#
# Velocity Verlet does not conserve the energy exactly: during a contact the energy error is
# (omega dt)^2 of the pair's energy (shadow Hamiltonian), and the onset of the Hertz force
# (F ~ alpha^(3/2), not smooth at alpha = 0) leaves a permanent error of order (dt / t_c)^(5/2)
# per collision. Single elastic collision at 1 m/s, worst over phases, against steps per contact:
#   25: during 2.6e-3, after 4.8e-4;  50: 6.4e-4, 8.1e-5;  100: 1.6e-4, 1.4e-5;
#   200: 3.8e-5, 2.4e-6;  400: 9.5e-6, 4.2e-7
# In the cloud below (64 spheres, solid fraction 0.27, rms 1 m/s, E softened 1e-3 so that several
# pair and wall contacts are active at any time) the largest relative error over 1e4 steps, and
# the pair contacts begun, are: dt_safety 0.2 (default) 2.5e-4, 2407; 0.05: 1.7e-5, 573;
# 0.02: 2.4e-6, 201; 0.01: 6.1e-7, 88. With the full E = 66 GPa: 1.9e-4 at 0.2, 5.5e-7 at 0.02
# (but a single pair contact in 1e4 steps). The instantaneous (omega dt)^2 term dominates (0.02 to
# 0.01 divides the error by 3.9): 1e-6 over 1e4 steps of a dense cloud needs dt_safety <= 0.01.


def test_energy_error_is_second_order_in_a_collision():
    """The largest energy error during an elastic head-on collision falls as dt^2: halving dt
    divides it by 4 within 10 % (the next term, of relative size (dt / t_c)^(1/2), is a few %)."""
    v0, elastic = 1.0, {"restitution": 1.0, "friction": 0.0}
    probe = head_on(v0, 1e-6, {}, **elastic)
    e_star, _ = probe.material.pair_constants()
    t_c = hertz_contact_time(probe.material.mass / 2, R / 2, e_star, v0)
    k_pair, _ = stiffnesses(probe)
    worst = []
    for steps in (50, 100, 200):
        dt = t_c / steps
        errors = []
        for phase in PHASES:
            sim = head_on(v0, (3 + phase) * v0 * dt, {"dt": dt}, **elastic)
            s, e0, err = sim.state, sim.kinetic_energy(), 0.0
            while s.v[0, 0] > 0 or s.x[1, 0] - s.x[0, 0] < 2 * R:
                sim.advance(1)
                alpha = max(0.0, 2 * R - (s.x[1, 0] - s.x[0, 0]))
                err = max(err, abs((sim.kinetic_energy() + 0.4 * k_pair * alpha**2.5) / e0 - 1))
            errors.append(err)
        worst.append(max(errors))
    ratios = np.array(worst[:-1]) / np.array(worst[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.1)


def test_energy_conserved_elastic_frictionless_cloud():
    """e = 1, mu = 0, no tangential damping, no gravity, 64 spheres in a 5 mm cube: kinetic plus
    Hertz energy sum (2/5) k_n alpha^(5/2) over pairs and walls, computed here from the positions,
    stays within 1e-6 of its initial value over 1e4 steps, at dt_safety = 0.01 (see above: the
    default 0.2 gives 2.5e-4; measured 6.1e-7). At least 50 pair contacts start during the run."""
    box = 5e-3
    x, v = cloud(box, seed=1, rms_speed=1.0)
    sim = simulation(
        x,
        v,
        box=(box, box, box),
        numerics={"dt_safety": 0.01, "stiffness_scale": 1e-3},
        restitution=1.0,
        friction=0.0,
        tangential_damping=False,
    )
    k_pair, k_wall = stiffnesses(sim)
    s = sim.state

    def energy(alpha):
        pe = 0.4 * k_pair * np.sum(alpha**2.5)
        pe += 0.4 * k_wall * np.sum(wall_overlaps(s.x, sim.hi) ** 2.5)
        return sim.kinetic_energy() + pe

    pairs, alpha = touching_pairs(s.x)
    e0 = energy(alpha)
    worst, started, before = 0.0, 0, np.zeros(0, dtype=np.int64)
    for _ in range(10000):
        sim.advance(1)
        pairs, alpha = touching_pairs(s.x)
        worst = max(worst, abs(energy(alpha) / e0 - 1))
        now = pairs[:, 0] * len(x) + pairs[:, 1]
        started += np.setdiff1d(now, before).size
        before = now
    assert started >= 50
    assert worst < 1e-6


# 8. Momentum conservation --------------------------------------------------------------------
#
# Linear momentum: every pair force is added to one body and subtracted from the other, so it is
# conserved to round-off whatever the contact law (friction, damping). Angular momentum about a
# fixed point, L = sum m r x v + I w: velocity Verlet conserves it exactly for forces along the
# line of centres (r_a x F + r_b x (-F) = 0 at the positions where the forces act). A tangential
# force F_t with torques -R_a n x F_t and -R_b n x F_t (the full radii, PHYSICS.md 4) leaves per
# contact (|x_a - x_b| - R_a - R_b) n x F_t = -alpha n x F_t: angular momentum is then conserved
# only to O(alpha / R). Levers R - alpha/2 (the contact point; also in the slip velocity) would
# make it exact: measured 1.4e-13 relative with them, against 5e-6 with the full radii.

MOMENTUM_STEPS = 10000


def centred_cloud(**particles):
    """The 5 mm cloud in the middle of a 20 mm cube: 1e4 steps take 1.1 ms, too short to reach a
    wall at the cloud's speeds (asserted)."""
    box = 20e-3
    x, v = cloud(5e-3, seed=4, rms_speed=1.0)
    return simulation(x + (box - 5e-3) / 2, v, box=(box, box, box), **particles)


def clear_of_walls(sim):
    return bool(np.all(wall_overlaps(sim.state.x, sim.hi) == 0.0))


def angular_momentum(sim):
    s = sim.state
    r = s.x - 0.5 * sim.hi
    return np.cross(r, s.mass[:, None] * s.v).sum(axis=0) + (s.inertia[:, None] * s.w).sum(axis=0)


def test_linear_momentum_conserved_with_friction_and_damping():
    """e = 0.5, mu = 0.29, tangential damping: the total momentum changes by less than 1e-12 of
    sum m |v| over 1e4 steps and many collisions (round-off is about sqrt(steps * n) eps of it)."""
    sim = centred_cloud(restitution=0.5, friction=0.29)
    s = sim.state
    scale = np.sum(s.mass * np.linalg.norm(s.v, axis=1))
    p0 = (s.mass[:, None] * s.v).sum(axis=0)
    contact_steps = 0
    for _ in range(MOMENTUM_STEPS // 10):
        sim.advance(10)
        contact_steps += sim.contacts > 0
        drift = np.abs((s.mass[:, None] * s.v).sum(axis=0) - p0).max()
        assert drift < 1e-12 * scale
    assert contact_steps > 50
    assert clear_of_walls(sim)
    assert np.abs(s.w).max() > 0  # friction acted


def test_angular_momentum_conserved_without_friction():
    """mu = 0 (central forces), e = 0.5: L about the box centre changes by less than 1e-11 of
    sum m |r x v| over 1e4 steps: round-off."""
    sim = centred_cloud(restitution=0.5, friction=0.0)
    s = sim.state
    scale = np.sum(s.mass * np.linalg.norm(np.cross(s.x - 0.5 * sim.hi, s.v), axis=1))
    l0 = angular_momentum(sim)
    sim.advance(MOMENTUM_STEPS)
    assert np.abs(angular_momentum(sim) - l0).max() < 1e-11 * scale
    assert sim.state.step == MOMENTUM_STEPS and clear_of_walls(sim)


def test_angular_momentum_defect_with_friction_is_bounded_by_overlap():
    """mu = 0.29, e = 1: the torque defect of each contact is at most alpha |F_t| <= mu k_n
    alpha^(5/2) (Coulomb, F_n = F_el at e = 1), i.e. (5/2) mu times its Hertz energy. So
    |L(t) - L(0)| <= (5/2) mu int PE_pairs dt (trapezoid over the steps, exact for the discrete
    scheme: each step changes L by dt/2 times the defects at its two ends). One contact sliding
    throughout reaches the bound (measured: up to 0.87 of it); a torque with a wrong sign or lever
    arm exceeds it by a factor R / alpha ~ 1e3."""
    mu = 0.29
    sim = centred_cloud(restitution=1.0, friction=mu)
    k_pair, _ = stiffnesses(sim)
    s = sim.state
    l0 = angular_momentum(sim)

    def pe():
        return 0.4 * k_pair * np.sum(touching_pairs(s.x)[1] ** 2.5)

    scale = np.sum(s.mass * np.linalg.norm(np.cross(s.x - 0.5 * sim.hi, s.v), axis=1))
    bound, previous = 1e-11 * scale, pe()  # round-off, as without friction
    for _ in range(MOMENTUM_STEPS):
        sim.advance(1)
        current = pe()
        bound += 2.5 * mu * 0.5 * sim.dt * (previous + current)
        previous = current
        assert np.abs(angular_momentum(sim) - l0).max() <= bound
    assert bound > 1e-11 * scale and np.abs(s.w).max() > 0
    assert clear_of_walls(sim)
