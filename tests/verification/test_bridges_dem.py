"""Liquid bridges in the DEM engine (issue 3, PHYSICS.md 5): the wet pair kernel against the laws at
the simulated state, hysteresis, a full collision against an independent ODE integration, bridge
history through list rebuilds and resume, and the hard cases (glycerol, strong bridges, rupture
cycling, passivity).

Glass spheres of R = 0.5 mm (PHYSICS.md 2 defaults) with E softened by numerics.stiffness_scale =
1e-3 unless a case says otherwise; bridges gamma = 0.07 N/m, Vhat = 1e-3, theta = 0, so h_c = 47.3 um.
Two-sphere cases are planar (box thickness 2R, centres at z = R), without gravity, on the x axis:
sphere 0 left, sphere 1 right, h = x1 - x0 - 2R, u = dh/dt. The normal n points from 1 to 0 (-x), so
the force along n on sphere 0 (positive: repulsive) is -f[0, 0] = f[1, 0], and m* d2h/dt2 = f[1, 0].
The laws are written out again from PHYSICS.md 3 and 5 (class Laws), not taken from fluidsweep.physics.
"""

import json
import math

import h5py
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fluidsweep import Scene, SceneError, run
from fluidsweep.engine import Simulation
from fluidsweep.io.checkpoint import read_checkpoint
from fluidsweep.materials import damping_from_restitution

R = 5.0e-4
MID = 0.005  # centre of the 10 mm box
WATER = {"surface_tension": 0.07}
GLYCEROL = {"surface_tension": 0.07, "viscosity": 1.0}
# The thesis' lubrication at the S_o floor also while the spheres overlap (liquid.contact_lubrication
# "floored"; the default "off" has none in overlap): for the cases whose claims (ring-down times,
# lubrication shares, rupture counts) were measured with it; the laws (class Laws) follow either.
FLOORED = {"contact_lubrication": "floored"}
WATER_FLOORED = {**WATER, **FLOORED}
TOUCHING = -2e-10 * R  # overlap 1e-13 m: touching (the scene refuses overlaps above 1e-9 of a diameter)
FORCE_RTOL = 1e-9  # force against the laws: h is a difference of ~5 mm positions (1e-18 m round-off on
# h >= 1e-7 m, 1e-11 relative); a factor or a term missing would be O(1)


def simulation(positions, velocities, liquid, box=(0.01, 0.01), numerics=None, **particles):
    """Planar spheres of radius R at explicit positions and velocities, no gravity, E softened 1e-3."""
    scene = Scene.from_dict(
        {
            "domain": {"width": box[0], "height": box[1], "thickness": 2 * R, "gravity": 0.0},
            "particles": {
                "radius": R,
                "positions": np.asarray(positions, dtype=float).tolist(),
                "velocities": np.asarray(velocities, dtype=float).tolist(),
                **particles,
            },
            "liquid": liquid,
            "numerics": {"stiffness_scale": 1e-3, **(numerics or {})},
            "run": {"duration": 0.0},
        }
    )
    return Simulation(scene)


def pair(gap, u0, liquid, numerics=None, drift=0.0, centre=MID, box=(0.01, 0.01), **particles):
    """Spheres 0 and 1 on the x axis a surface gap `gap` apart (< 0: overlapping), separating at
    u0 (< 0: approaching), both also moving at `drift` along x."""
    return simulation(
        [[centre - R - gap / 2, MID, R], [centre + R + gap / 2, MID, R]],
        [[drift - u0 / 2, 0.0, 0.0], [drift + u0 / 2, 0.0, 0.0]],
        liquid, box, numerics, **particles,
    )


def separation(sim):
    s = sim.state
    return s.x[1, 0] - s.x[0, 0] - 2 * R


def n_bridges(sim):
    return int(np.count_nonzero(sim.state.hist[:, 3]))


def kernel_velocity(sim):
    """The relative normal velocity u the last force evaluation used: the half-step one,
    v - dt/2 f/m (integrate.py: forces use the half-step velocities)."""
    s = sim.state
    return (s.v[1, 0] - s.v[0, 0]) - 0.5 * sim.dt * (s.f[1, 0] - s.f[0, 0]) / s.mass[0]


class Laws:
    """PHYSICS.md 3 and 5 for two equal spheres of a simulation's scene, written out here.

    Contact (alpha = -h > 0): F = max(k_n alpha^1.5 - c sqrt(m* k_n) alpha^0.25 u, 0), k_n = 4/3 E*
    sqrt(R/2), E* = E / (2 (1 - nu^2)), m* = m / 2, c = c(e) (materials.damping_from_restitution).
    Bridge: capillary pull F_c(h) = pi R gamma (exp(A h+/R + B) + C), h+ = max(h, 0),
    A = -1.1 V^-0.53, B = (-0.34 ln V - 0.96) theta^2 - 0.019 ln V + 0.48, C = 0.0042 ln V + 0.078;
    lubrication c_n(h) = 6 pi mu R^2 / (2 max(h, S_o)), times, under overlap (h < 0), the factor of
    liquid.contact_lubrication: 1 "floored", 0 "off" (the default), stiffness_scale^0.4 "scaled";
    rupture beyond h_c = R (0.62 theta + 0.99) V^0.34.
    Forces are along n on sphere 0 (positive: repulsive). The kernel applies the lubrication to the
    half-step velocity as c_n / (1 + c_n dt / (2 m*)) (semi-implicit for the pair: `damper` with
    the step's dt); dt = 0 is the law itself, which the ODE reference integrates.
    """

    def __init__(self, sim):
        p, q, n = sim.scene["particles"], sim.scene["liquid"], sim.scene["numerics"]
        e, nu = p["youngs_modulus"] * n["stiffness_scale"], p["poisson_ratio"]
        e_star = e / (2 * (1 - nu**2))
        self.m = p["density"] * 4 / 3 * math.pi * R**3
        self.m_star = self.m / 2
        self.k_n = 4 / 3 * e_star * math.sqrt(R / 2)
        self.eta = damping_from_restitution(p["restitution"]) * math.sqrt(self.m_star * self.k_n)
        self.gamma, self.mu, self.s_o = q["surface_tension"], q["viscosity"], q["min_separation"]
        v, theta = q["bridge_volume"], q["contact_angle"]
        ln_v = math.log(v)
        self.a = -1.1 * v**-0.53
        self.b = (-0.34 * ln_v - 0.96) * theta**2 - 0.019 * ln_v + 0.48
        self.c = 0.0042 * ln_v + 0.078
        self.h_c = R * (0.62 * theta + 0.99) * v**0.34
        self.scale = math.pi * R * self.gamma
        self.overlap = {"floored": 1.0, "off": 0.0,
                        "scaled": n["stiffness_scale"] ** 0.4}[q["contact_lubrication"]]

    def capillary(self, h):
        return self.scale * (math.exp(self.a * max(h, 0.0) / R + self.b) + self.c)

    def capillary_slope(self, h):
        """dF_c/dh: zero under overlap (F_c is the contact value there)."""
        return self.scale * self.a / R * math.exp(self.a * h / R + self.b) if h > 0 else 0.0

    def capillary_potential(self, h):
        """U_c(h) = -int_h^h_c F_c dh' (dU_c/dh = F_c, zero at rupture); linear under overlap."""
        hp = max(h, 0.0)
        decay = math.exp(self.a * self.h_c / R + self.b) - math.exp(self.a * hp / R + self.b)
        work = self.scale * (R / self.a * decay + self.c * (self.h_c - hp))
        return -work + self.capillary(0.0) * min(h, 0.0)

    def lubrication(self, h):
        return 6 * math.pi * self.mu * R**2 / (2 * max(h, self.s_o)) * (self.overlap if h < 0 else 1.0)

    def damper(self, h, dt):
        c = self.lubrication(h)
        return c / (1 + 0.5 * c * dt / self.m_star)

    def contact(self, h, u):
        if h >= 0:
            return 0.0
        alpha = -h
        return max(self.k_n * alpha**1.5 - self.eta * alpha**0.25 * u, 0.0)

    def force(self, h, u, bridged, dt=0.0):
        bridge = -self.capillary(h) - self.damper(h, dt) * u if bridged else 0.0
        return self.contact(h, u) + bridge

    def elastic_energy(self, h):
        """(2/5) k_n alpha^(5/2): the work of k_n alpha^(3/2)."""
        return 0.4 * self.k_n * (-h) ** 2.5 if h < 0 else 0.0

    def elastic_slope(self, h):
        """d/dh of the elastic force k_n (-h)^1.5."""
        return -1.5 * self.k_n * math.sqrt(-h) if h < 0 else 0.0


# ----- two spheres: the kernel against the laws -------------------------------------------------


def test_pull_apart_feels_the_bridge_until_rupture_and_nothing_after():
    """A touching pair (the bridge forms at the first force evaluation) pulled apart at 0.5 m/s.

    At every step with the bridge the force on sphere 0 is F_c(h) + c_n(h) u (pulling it toward
    sphere 1; c_n as the kernel applies it, `Laws.damper`) with the h and half-step u of the
    simulated state, to FORCE_RTOL; the first step past
    h_c clears the flag, counts one rupture and has exactly zero force; h there exceeds h_c by less
    than that step's travel u dt (rupture at h_c within one step). Afterwards the spheres fly apart
    with zero force and constant velocity, and the bridge does not come back."""
    sim = pair(TOUCHING, 0.5, WATER)
    laws, s = Laws(sim), sim.state
    assert sim.bridges_formed == 1 and n_bridges(sim) == 1
    h_before, steps = separation(sim), 0
    while True:
        sim.advance(1)
        h, u = separation(sim), kernel_velocity(sim)
        if not n_bridges(sim):
            break
        assert 0 < h <= laws.h_c
        assert s.f[0, 0] == pytest.approx(-laws.force(h, u, True, sim.dt), rel=FORCE_RTOL)
        assert s.f[1, 0] == -s.f[0, 0] and not s.f[:, 1:].any()
        h_before, steps = h, steps + 1
    assert steps >= 40  # h_c / (u dt) = 48 steps sampled the law
    assert sim.bridges_ruptured == 1 and sim.bridges_formed == 1
    assert not s.f.any()
    # one step's travel is dt u; 1e-12 relative: the kernel's h_c = (0.99 Vhat^0.34) R, rounded differently
    assert h_before <= laws.h_c * (1 + 1e-12) and laws.h_c < h <= h_before + sim.dt * u * (1 + 1e-9)
    v_after = s.v.copy()
    sim.advance(20)
    assert not s.f.any() and np.array_equal(s.v, v_after)
    assert sim.bridges_formed == 1 and sim.bridges_ruptured == 1


def test_approach_from_afar_feels_nothing_until_contact():
    """Hysteresis: a pair approaching at 0.2 m/s from h = 2 h_c has no bridge and exactly zero force
    at every step before it touches, also the >= 100 steps inside 0 < h < h_c; the step it first
    overlaps forms one bridge, with the contact plus bridge force of the laws. On the way out the
    same band 0 < h < h_c is attractive (F_c + c_n u at every step) until the rupture at h_c."""
    laws = Laws(pair(0.0, -0.2, WATER))
    sim = pair(2 * laws.h_c, -0.2, WATER)
    s = sim.state
    inside_dry = 0
    while separation(sim) > 0:
        assert not s.f.any() and n_bridges(sim) == 0 and sim.bridges_formed == 0
        inside_dry += separation(sim) < laws.h_c
        sim.advance(1)
    assert inside_dry >= 100  # h_c / (0.2 m/s dt) = 120 steps
    assert sim.bridges_formed == 1 and n_bridges(sim) == 1
    h, u = separation(sim), kernel_velocity(sim)
    assert -s.f[0, 0] == pytest.approx(laws.force(h, u, True, sim.dt), rel=FORCE_RTOL)
    inside_wet = 0
    while n_bridges(sim):
        h, u = separation(sim), kernel_velocity(sim)
        assert -s.f[0, 0] == pytest.approx(laws.force(h, u, True, sim.dt), rel=FORCE_RTOL)
        if h > 0:
            assert s.f[0, 0] > 0  # pulled toward sphere 1
            inside_wet += 1
        sim.advance(1)
    assert inside_wet >= 100 and sim.bridges_ruptured == 1 and separation(sim) > laws.h_c


# ----- two spheres: a full collision against an independent ODE integration --------------------


def reference_collision(laws, v0, t_end):
    """m* h'' = F(h, h') with the bridge on from first contact (h = 0, h' = -v0) until h passes h_c,
    integrated by solve_ivp (DOP853, rtol 1e-10; 1e-12 changes the result by < 1e-8), with the
    rupture as a terminal event and free flight after it. Returns tau -> (h, u), tau the time since
    contact, and the rupture time (None if the bridge holds)."""

    def rhs(_t, y):
        return [y[1], laws.force(y[0], y[1], True) / laws.m_star]

    def rupture(_t, y):
        return y[0] - laws.h_c

    rupture.terminal, rupture.direction = True, 1
    sol = solve_ivp(rhs, (0.0, t_end), [0.0, -v0], method="DOP853", rtol=1e-10, atol=[1e-15, 1e-12],
                    events=rupture, dense_output=True)
    assert sol.success
    t_rupture = sol.t_events[0][0] if sol.t_events[0].size else None

    def state(tau):
        tau = np.asarray(tau)
        if t_rupture is None:
            return sol.sol(tau)
        h_r, u_r = sol.y_events[0][0]
        inside = sol.sol(np.minimum(tau, t_rupture))
        return np.where(tau > t_rupture, [h_r + u_r * (tau - t_rupture), np.full(tau.shape, u_r)], inside)

    return state, t_rupture


def dem_collision(v0, phase, dt, t_end):
    """The DEM collision at relative speed v0, first contact `phase` of a step after the third
    step. Returns (laws, tau of each step, h and u of each step, bridges formed, ruptured)."""
    gap = (3.0 + phase) * v0 * dt
    sim = pair(gap, -v0, WATER_FLOORED, numerics={"dt": dt})
    n = round(t_end / dt)
    h, u = np.empty(n), np.empty(n)
    for k in range(n):
        sim.advance(1)
        h[k], u[k] = separation(sim), sim.state.v[1, 0] - sim.state.v[0, 0]
    tau = dt * np.arange(1, n + 1) - gap / v0
    return Laws(sim), tau, h, u, sim.bridges_formed, sim.bridges_ruptured


@pytest.mark.parametrize("v0, t_end, separates", [(0.2, 6e-4, True), (0.05, 1.5e-3, False)],
                         ids=["rebounds", "sticks"])
def test_collision_matches_an_ode_integration(v0, t_end, separates):
    """Head-on collision, approach v0, Hertz + Tsuji (e = 0.9) + capillary + normal lubrication.

    At 0.2 m/s the pair rebounds and the bridge breaks (rebound 0.109 m/s; without lubrication it
    would be 0.156: a 43 % effect); at 0.05 m/s it sticks (no rupture: it rings down to the
    overlap where k_n alpha^1.5 = F_c(0)). DEM at the auto dt (25 steps in a 1 m/s Hertz contact,
    35 to 46 here) and at dt/4, four contact phases each, against the ODE from first contact.

    Tolerance: the bridge force jumps from 0 to F_c(0) + c_n(S_o) v0 at contact (and F_c(h_c) to 0
    at rupture). The DEM switches it on at the first step with h <= 0, so it acts up to one step
    early or late; the velocity error this leaves is at most du = dt (F_c(0) + c_n(S_o) v0 +
    F_c(h_c)) / m* (1 % of v0 at 0.2 m/s), first order in dt; Verlet's own O(dt^2) error is smaller
    (the dry restitution is within 1 %, tests/verification/test_verification.py). So the final relative
    velocity must agree within du and h(t) within du (t - t_contact). Measured: at most 0.22 du and
    0.30 of the h bound. The worst velocity error over the phases must also fall at least twice
    from dt to dt/4 (first order: four times; measured 4.8 and 4.3).

    With contact_lubrication "floored", for which the bound is derived: with "off" the damper also
    jumps by c_n(S_o) u at every exit and re-entry, and the sticking pair, no longer damped in
    contact, still rings at t_end, so its end velocity error (1.1e-3 m/s against du = 0.97e-3 at
    the auto dt) is a phase error of the ringing, not covered by du."""
    probe = pair(0.0, -v0, WATER_FLOORED)
    auto = probe.dt
    reference, t_rupture = reference_collision(Laws(probe), v0, t_end)
    assert (t_rupture is not None) == separates
    worst = []
    for dt in (auto, auto / 4):
        errors = []
        for phase in (0.0, 0.25, 0.5, 0.75):
            laws, tau, h, u, formed, ruptured = dem_collision(v0, phase, dt, t_end)
            assert formed == 1 and ruptured == int(separates)
            jump = laws.capillary(0.0) + laws.lubrication(0.0) * v0 + laws.capillary(laws.h_c)
            du = dt * jump / laws.m_star
            h_ref, u_ref = reference(tau)
            after = tau > 0
            assert np.all(np.abs(h - h_ref)[after] <= du * tau[after])
            assert abs(u[-1] - u_ref[-1]) <= du
            errors.append(abs(u[-1] - u_ref[-1]))
        worst.append(max(errors))
    assert worst[1] <= worst[0] / 2


# ----- bridge history: list rebuilds and resume --------------------------------------------------


def test_bridge_survives_neighbour_list_rebuilds():
    """A bridged pair ringing inside its bridge (touching, separating at 0.05 m/s: it reaches
    h = 0.08 h_c and is pulled back) while translating at 2 m/s along x forces a list rebuild every
    ~15 steps (skin / 2 = 50 um; 333 in all). The flag survives every rebuild, also the 21 while the
    spheres are apart (h > 0, where a lost flag would remove the force), the counts stay one formed
    and none ruptured, and h(t) is the one of the same pair at rest to round-off: positions up to
    20 mm carry 3.5e-18 m per rounding, so 5000 steps of a few roundings each stay below 1e-13 m
    (measured 3e-17 m; one step without the bridge would make a difference of ~1e-9 m)."""
    moving = pair(TOUCHING, 0.05, WATER, drift=2.0, centre=2.5e-3, box=(0.025, 0.01))
    dt, h_c = moving.dt, Laws(moving).h_c
    runs = []
    for drift in (0.0, 2.0):
        sim = pair(TOUCHING, 0.05, WATER, numerics={"dt": dt}, drift=drift, centre=2.5e-3, box=(0.025, 0.01))
        h, apart_rebuilds = np.empty(5000), 0
        for k in range(5000):
            before = sim.rebuilds
            sim.advance(1)
            h[k] = separation(sim)
            apart_rebuilds += sim.rebuilds > before and h[k] > 0
            assert n_bridges(sim) == 1
        assert sim.bridges_formed == 1 and sim.bridges_ruptured == 0
        assert np.array_equal(sim.bridge_counts(), [1, 1])
        runs.append((h, sim.rebuilds, apart_rebuilds))
    (h_rest, rebuilds_rest, _), (h_moving, rebuilds_moving, apart) = runs
    assert rebuilds_rest <= 1 and rebuilds_moving >= 250 and apart >= 10
    assert h_moving.max() > 0.05 * h_c
    assert np.abs(h_moving - h_rest).max() < 1e-13


def test_wet_resume_equals_the_uninterrupted_run(tmp_path, monkeypatch, interrupt_after):
    """test-bed with weak bridges (gamma = 3 mN/m, so some break when spheres bounce), 6 ms of pour
    and 8 ms of run, outputs every 2 ms: interrupted some 600 steps after the output at 12 ms (the
    work since that checkpoint is lost) and resumed, it ends bitwise in the state of the
    uninterrupted run (pair list, springs and bridge flags included) with the same bridges_formed,
    bridges_ruptured and n_bridges_final, time series and snapshot bridge counts. The checkpoint it
    resumed from holds 51 bridges, and bridges form and break after it, so the flags and the counts
    really travel through the checkpoint. contact_lubrication "floored": with "off" no bridge
    breaks after the checkpoint in this run (4 ruptures before it, 4 in all), so the counts would
    not be tested."""
    scene = Scene.from_toml("test-bed", {"liquid.surface_tension": 0.003,
                                         "liquid.contact_lubrication": "floored",
                                         "run.settle_time": 0.006,
                                         "run.duration": 0.008, "run.output_interval": 0.002})
    full = run(scene, tmp_path / "full", quiet=True)
    dt = full.summary["dem_dt"]
    checkpoint_step = round(0.002 / dt) * 6  # the output at 12 ms
    out = tmp_path / "interrupted"
    with monkeypatch.context() as m:
        interrupt_after(m, checkpoint_step + 400)
        with pytest.raises(KeyboardInterrupt):
            run(scene, out, quiet=True)
    state, extra = read_checkpoint(out / "checkpoint.h5")
    carried = json.loads(extra["carried"])
    assert state.step == checkpoint_step and np.count_nonzero(state.hist[:, 3]) > 0
    assert carried["bridges_formed"] < full.summary["bridges_formed"]
    assert carried["bridges_ruptured"] < full.summary["bridges_ruptured"]

    resumed = run(None, out, resume=True, quiet=True)
    assert resumed.summary["status"] == "ok"
    a, _ = read_checkpoint(full.path / "checkpoint.h5")
    b, _ = read_checkpoint(out / "checkpoint.h5")
    for name, array in a.arrays().items():
        assert np.array_equal(array, b.arrays()[name]), name  # bitwise
    assert (a.step, a.time) == (b.step, b.time)
    for key in ("bridges_formed", "bridges_ruptured", "n_bridges_final"):
        assert resumed.summary[key] == full.summary[key], key
    counts = full.summary
    assert counts["n_bridges_final"] == counts["bridges_formed"] - counts["bridges_ruptured"]
    assert counts["n_bridges_final"] == np.count_nonzero(a.hist[:, 3])
    assert np.array_equal(resumed.timeseries["n_bridges"], full.timeseries["n_bridges"])
    with h5py.File(full.path / "snapshots.h5", "r") as f, h5py.File(out / "snapshots.h5", "r") as g:
        assert np.array_equal(f["particles/bridges"][...], g["particles/bridges"][...])


# ----- hard cases --------------------------------------------------------------------------------


def test_glycerol_time_step_includes_the_lubrication_bound():
    """mu_l = 1 Pa s: the lubrication bound of a close-packed bed, a third of one pair's explicit
    limit 2 m* / c_n(S_o) = m S_o / (3 pi mu R^2) = 0.578 us, is below the Rayleigh time (17 us) and
    t_c / 5 (9.9 us), so the auto dt is 0.2 of it; an explicit dt 1 % above it is refused with a
    message naming it, 1 % below it is accepted."""
    sim = pair(1e-4, 0.0, GLYCEROL)
    m = sim.scene["particles"]["density"] * 4 / 3 * math.pi * R**3
    bound = m * 1e-6 / (3 * math.pi * 1.0 * R**2) / 3
    assert sim.dt_info["lubrication_time_step"] == pytest.approx(bound, rel=1e-12)
    assert sim.dt_info["stability_bound"] == sim.dt_info["lubrication_time_step"]
    assert sim.dt == pytest.approx(0.2 * bound, rel=1e-14)
    assert pair(1e-4, 0.0, GLYCEROL, numerics={"dt": 0.99 * bound}).dt == 0.99 * bound
    with pytest.raises(SceneError, match=r"numerics.dt = .* exceeds the stability bound .*lubrication "
                                         r"2 m\*/\(3 c_n\(S_o\)\) = 1\.926e-07 s"):
        pair(1e-4, 0.0, GLYCEROL, numerics={"dt": 1.01 * bound})


def energy_ledger(sim, laws, nsteps):
    """Step a two-sphere head-on simulation (until the bridge breaks, at most nsteps) and keep its
    energy books.

    E = kinetic + (2/5) k_n alpha^2.5 + U_c(h) (while the bridge exists). Velocity Verlet obeys
    exactly KE_N - KE_0 = sum_k (F_k + F_k+1)/2 (h_k+1 - h_k) + dt^2 (F_N^2 - F_0^2) / (8 m*) for the
    relative motion (F the force along n), so E_N - E_0 = -R_form - D_lub + T_form + T_rupt + B + Q:
    R_form = -U_c(h) released when the bridge forms; D_lub the trapezoid work of the lubrication
    force (as the kernel applies it) against the motion, the discrete integral of the lubrication
    power c_n u^2; T_form =
    F_c |dh| / 2 the half step of capillary work Verlet applies before the potential is counted;
    |T_rupt| <= F_c dh / 2 the same at rupture; B the boundary term; Q the trapezoid error of the
    conservative forces, |Q| <= sum dh^2 / 8 |variation of dF/dh over the step|.
    Returns dict of the per-step E, the passivity tolerance per step and the totals."""
    s, dt, m_star = sim.state, sim.dt, laws.m_star

    def energy():
        h = separation(sim)
        capillary = laws.capillary_potential(h) if n_bridges(sim) else 0.0
        return sim.kinetic_energy() + laws.elastic_energy(h) + capillary

    def slope(h, bridged):
        return laws.elastic_slope(h) - (laws.capillary_slope(h) if bridged else 0.0)

    h, bridged, force0 = separation(sim), n_bridges(sim) > 0, s.f[1, 0]
    lub = -laws.damper(h, dt) * (s.v[1, 0] - s.v[0, 0]) if bridged else 0.0  # the prime uses v_0
    e0, books = energy(), dict(R_form=0.0, D_lub=0.0, T_form=0.0, T_rupt=0.0, Q=0.0)
    energies, tolerances = [], []
    for _ in range(nsteps):
        sim.advance(1)
        h_new, now = separation(sim), n_bridges(sim) > 0
        dh = h_new - h
        lub_new = -laws.damper(h_new, dt) * kernel_velocity(sim) if now else 0.0
        books["D_lub"] -= 0.5 * (lub + lub_new) * dh
        if now and not bridged:
            books["R_form"] = -laws.capillary_potential(h_new)
            books["T_form"] += 0.5 * laws.capillary(h_new) * abs(dh)
        if bridged and not now:
            books["T_rupt"] += 0.5 * laws.capillary(h) * abs(dh)
        ends = [slope(h, bridged and now), slope(h_new, bridged and now)]
        if h * h_new < 0 and bridged and now:  # through h = 0: the kink of F_c and of the contact
            ends[1:1] = [slope(-1e-300, True), slope(1e-300, True)]
        books["Q"] += dh**2 / 8 * np.abs(np.diff(ends)).sum()
        force = s.f[1, 0]
        energies.append(energy())
        tolerances.append(dt**2 * (force**2 + force0**2) / (8 * m_star) + books["Q"] + books["T_form"]
                          + books["T_rupt"] + 1e-12 * abs(e0))
        h, bridged, lub = h_new, now, lub_new
        if sim.bridges_ruptured:
            break
    books["B"] = dt**2 * (s.f[1, 0] ** 2 - force0**2) / (8 * m_star)
    return dict(books, E0=e0, E=np.array(energies), tol=np.array(tolerances))


@pytest.mark.parametrize(
    "gap, u0, liquid, nsteps",
    [(TOUCHING, 0.5, WATER, 200), (None, -0.5, WATER_FLOORED, 200), (None, -1.0, GLYCEROL, 4000)],
    ids=["pull-apart", "water-collision", "glycerol-collision-1m/s"],
)
def test_bridges_are_passive(gap, u0, liquid, nsteps):
    """Elastic spheres (e = 1: no contact damping), so only the bridges can change the energy.

    Passivity: E never exceeds E_0 by more than Verlet's terms of `energy_ledger` (B with both ends
    counted, Q, T_form, T_rupt) plus 1e-12 E_0 round-off: the bridges create no energy. Dissipation:
    E_0 - E_N - R_form = D_lub (the integral of the lubrication power) up to the ledger's terms:
    |E_0 - E_N - R_form - D_lub + T_form + B| <= T_rupt + |Q| bound. Measured residuals 2.6e-5,
    3.6e-4 and 1.3e-6 of E_0 for pull-apart, water and glycerol against bounds of 1.0e-4, 7.4e-3
    (the water collision's 1 % Hertz overlap makes the largest Q) and 1.7e-6; D_lub is 7 %, 26 %
    and 100 % of E_0, so the check resolves the lubrication loss to 1e-3 of itself or better.

    The glycerol collision is the hard case of the issue: 1 m/s into mu_l = 1 Pa s bridges
    (dt = 0.2 of the lubrication bound); it stops within a few steps of contact and sticks.
    The water collision runs with contact_lubrication "floored", whose 26 % D_lub the resolution
    check was set for; with "off" D_lub is 6.6 % of E_0, below 10 (T_rupt + Q) (the 1 % Hertz
    overlap's Q), so the check would not resolve it (tests/verification/test_contact_lubrication.py balances
    the "off" collision's energy)."""
    probe = pair(0.0, u0, liquid, restitution=1.0)
    if gap is None:  # first contact half a step after the third step
        gap = 3.5 * abs(u0) * probe.dt
    sim = pair(gap, u0, liquid, restitution=1.0)
    laws = Laws(sim)
    books = energy_ledger(sim, laws, nsteps)
    assert np.all(books["E"] - books["E0"] <= books["tol"])
    residual = books["E0"] - books["E"][-1] - books["R_form"] - books["D_lub"] + books["T_form"] + books["B"]
    assert abs(residual) <= books["T_rupt"] + books["Q"] + 1e-12 * books["E0"]
    assert books["D_lub"] > 0.05 * books["E0"] and books["D_lub"] > 10 * (books["T_rupt"] + books["Q"])
    s = sim.state
    assert np.isfinite(s.x).all() and np.isfinite(s.v).all() and sim.max_overlap < 0.05
    if liquid is GLYCEROL:
        assert sim.bridges_ruptured == 0 and n_bridges(sim) == 1 and abs(s.v[1, 0] - s.v[0, 0]) < 1e-3
    else:
        assert sim.bridges_ruptured == 1


def hexagon(liquid, numerics, velocities=((0.0, 0.0, 0.0),) * 7, **particles):
    """Seven touching spheres: one and its six neighbours (all twelve neighbour pairs touching)."""
    d = 2 * R * (1 - 1e-10)
    x = [[MID, MID, R]] + [[MID + d * math.cos(k * math.pi / 3), MID + d * math.sin(k * math.pi / 3), R]
                          for k in range(6)]
    return simulation(x, velocities, liquid, numerics=numerics, **particles)


def test_strong_bridges_press_a_cluster_to_the_hertz_overlap():
    """gamma = 0.2 N/m on spheres softened to E = 660 kPa (stiffness_scale 1e-5): twelve bridges pull
    the hexagon together until every contact carries k_n alpha^1.5 = F_c(0) (Hertz with R* = R/2
    against the capillary pull at contact), alpha = 1.86 % of a diameter; the transient overshoots
    below 5 %. At rest Verlet's fixed point is the exact static balance (lubrication and damping
    vanish), so the only error is the remaining ring-down: |v| < 1e-10 m/s over the slowest mode
    (omega ~ 1e3 rad/s at least) is < 1e-13 m, 1e-8 of alpha; tolerance 1e-6 relative (measured 3e-13).
    contact_lubrication "floored": the ring-down within 1500 steps needs the lubrication in contact;
    with "off" only the Tsuji damping (e = 0.9) acts and |v| is still 8e-4 m/s at 1500 steps."""
    sim = hexagon({"surface_tension": 0.2, **FLOORED}, {"stiffness_scale": 1e-5})
    laws = Laws(sim)
    assert sim.bridges_formed == 12
    sim.advance(1500)
    s = sim.state
    assert np.abs(s.v).max() < 1e-10
    bonded = s.pairs[s.hist[:, 3] != 0]
    alpha = 2 * R - np.linalg.norm(s.x[bonded[:, 0]] - s.x[bonded[:, 1]], axis=1)
    expected = (laws.capillary(0.0) / laws.k_n) ** (2 / 3)
    assert len(bonded) == 12 and sim.bridges_ruptured == 0
    np.testing.assert_allclose(alpha, expected, rtol=1e-6)
    assert 0.015 < expected / (2 * R) < 0.05 and sim.max_overlap < 0.05


def test_rupture_and_reformation_every_cycle():
    """Two spheres between the side walls of a box 4R + 1.2 h_c wide, flying at each other at 1 m/s,
    elastic (e = 1) with weak lubrication (mu_l = 1e-5 Pa s): each collision forms a bridge, each
    flight back to the walls stretches it past h_c (the walls stop them at h = 1.2 h_c), the walls
    send them back, and so on until the capillary work has drained the motion. Every contact begun
    without a bridge forms exactly one; every rupture happens at the first step past h_c (within one
    step's travel); formed - ruptured is the current flag; the kinetic energy at successive
    ruptures (where no force acts: the assertion checks it, so E is exactly kinetic) strictly
    falls: no cycle creates energy. No NaN, overlaps below 5 %."""
    h_c = Laws(pair(0.0, 0.0, WATER)).h_c
    width = 4 * R + 1.2 * h_c
    sim = simulation([[R, MID, R], [width - R, MID, R]], [[0.5, 0, 0], [-0.5, 0, 0]],
                     {"surface_tension": 0.07, "viscosity": 1e-5}, box=(width, 0.01), restitution=1.0)
    s = sim.state
    h, bridged, starts, ruptures, rupture_energy = separation(sim), False, 0, 0, []
    for _ in range(12000):
        sim.advance(1)
        h_new, now = separation(sim), n_bridges(sim) > 0
        if h_new <= 0 < h and not bridged:
            starts += 1
            assert now
        if bridged and not now:
            ruptures += 1
            assert h <= h_c * (1 + 1e-12) and h_c < h_new <= h + sim.dt * kernel_velocity(sim) * (1 + 1e-9)
            assert not s.f.any()
            rupture_energy.append(sim.kinetic_energy())
        assert sim.bridges_formed - sim.bridges_ruptured == int(now)
        h, bridged = h_new, now
    assert starts == sim.bridges_formed and ruptures == sim.bridges_ruptured >= 50  # 85
    assert np.all(np.diff(rupture_energy) < 0)
    assert np.isfinite(s.x).all() and sim.max_overlap < 0.05


def test_glycerol_pour_is_stable_and_loses_energy():
    """The test-bed pour (60 spheres falling onto the floor) with glycerol-like bridges (mu_l = 1,
    gamma = 0.07): the first 14 ms of its 20 ms settling (the landing), in which 54 bridges form
    (dt = 0.2 of the lubrication bound: 360000 steps). No NaN, overlaps
    below 5 %, formed - ruptured = bridges now, and the mechanical energy (kinetic + m g y + Hertz of
    pairs and walls + capillary potentials + (1/2) k_t xi^2 of the springs) never rises from one
    sample (every 6000 steps) to the next by more than Verlet's dt^2 |F|^2 / (8 m) at both samples,
    the spring energies (the incremental spring has no exact potential) and 1e-12 of E round-off."""
    sim = Simulation(Scene.from_toml("test-bed", {"liquid.surface_tension": 0.07, "liquid.viscosity": 1.0}))
    s = sim.state
    laws = Laws(sim)
    g, g_star = sim.scene["domain"]["gravity"], sim.material.pair_constants()[1]
    k_wall = laws.k_n * math.sqrt(2)  # R* = R against a wall

    def books():
        h = np.linalg.norm(s.x[s.pairs[:, 0]] - s.x[s.pairs[:, 1]], axis=1) - 2 * R
        alpha = np.clip(-h, 0, None)
        walls = np.clip(np.concatenate([R - s.x[:, :2], R - (sim.hi[:2] - s.x[:, :2])], axis=1), 0, None)
        springs = (0.5 * 8 * g_star * np.sqrt(R / 2 * alpha) * (s.hist[:, :3] ** 2).sum(1)).sum()
        wall_hist = s.wall_hist[:, [0, 2, 1, 3]]  # x0, y0, x1, y1 in the order of `walls`
        springs += (0.5 * 8 * g_star * np.sqrt(R * walls) * (wall_hist**2).sum(2)).sum()
        capillary = sum(laws.capillary_potential(gap) for gap in h[s.hist[:, 3] != 0])
        energy = (sim.kinetic_energy() + g * (s.mass * s.x[:, 1]).sum() + (0.4 * laws.k_n * alpha**2.5).sum()
                  + (0.4 * k_wall * walls**2.5).sum() + capillary + springs)
        verlet = (sim.dt**2 * (s.f**2).sum(1) / (8 * s.mass)).sum()
        return energy, verlet + springs

    previous = books()
    chunk = round(0.014 / sim.dt / 60)  # 60 samples over the landing's 14 ms
    for _ in range(60):
        sim.advance(chunk)
        now = books()
        assert now[0] - previous[0] <= now[1] + previous[1] + 1e-12 * abs(now[0])
        assert sim.bridges_formed - sim.bridges_ruptured == n_bridges(sim)
        previous = now
    assert sim.dt == pytest.approx(0.2 * sim.dt_info["lubrication_time_step"], rel=1e-14)
    assert n_bridges(sim) >= 40 and np.isfinite(s.x).all() and np.isfinite(s.v).all()
    assert sim.max_overlap < 0.05


@pytest.mark.parametrize("fraction", [
    pytest.param(0.2, id="auto-dt"),
    pytest.param(0.9, id="explicit-0.9-bound"),
    pytest.param(3.0, id="explicit-3-bound-refused"),
])
def test_glycerol_cluster_stays_passive_at_any_accepted_dt(fraction):
    """The issue: an explicit dt that would be unstable gets a stable method or a refusal, never a
    silent blow-up. The hexagon of glycerol bridges (frictionless, so that E = kinetic + Hertz +
    capillary is its whole mechanical energy), jostled at 1 mm/s, at dt = `fraction` of the
    lubrication bound 2 m*/(3 c_n(S_o)) (where b = c_n(S_o) dt / m* = 2/3): 0.2 is the auto dt, 0.9
    an explicit dt the scene accepts, 3 (one isolated pair's explicit limit) one it refuses. The
    kernel's pair-implicit damper c / (1 + b/2), b = c dt / m*,
    makes one isolated bridge stable at any b, but the half-step velocities still advance as
    explicit Euler with it: a mode on which each sphere feels kappa bridges (kappa up to ~3 for
    the centre of this hexagon and a 2D packing, 4 for a close-packed 3D bed, where M^-1 C has
    largest eigenvalue 8 c / m) decays only while kappa b / (1 + b/2) < 2, i.e. b < 2 / (kappa - 1).
    Measured before the bound took kappa into account (fractions of 2 m*/c_n(S_o)): passive at 0.2
    and 0.5, E rises 6 % of |E_0| above E_0 at 0.9 (a 13-sphere 3D cluster: passive at 0.4, 190 %
    at 0.6); the bound is now a third of that. Either the scene is refused, or over 1000 steps E never
    exceeds E_0 by more than Verlet's dt^2 |F|^2 / (8 m) and 1e-3 |E_0|."""
    liquid, numerics = GLYCEROL, {"stiffness_scale": 1e-3}
    bound = hexagon(liquid, numerics).dt_info["lubrication_time_step"]
    v = np.random.default_rng(1).normal(size=(7, 3)) * 1e-3 * [1, 1, 0]
    try:
        sim = hexagon(liquid, dict(numerics, dt=fraction * bound), v - v.mean(0), friction=0.0,
                      tangential_damping=False)
    except SceneError:
        return
    laws, s = Laws(sim), sim.state

    def energy():
        h = np.linalg.norm(s.x[s.pairs[:, 0]] - s.x[s.pairs[:, 1]], axis=1) - 2 * R
        capillary = sum(laws.capillary_potential(gap) for gap in h[s.hist[:, 3] != 0])
        return sim.kinetic_energy() + (0.4 * laws.k_n * np.clip(-h, 0, None) ** 2.5).sum() + capillary

    e0 = energy()
    for _ in range(1000):
        sim.advance(1)
        verlet = (sim.dt**2 * (s.f**2).sum(1) / (8 * s.mass)).sum()
        assert energy() - e0 <= verlet + 1e-3 * abs(e0)
