"""The gas phase alone (issue 4 "Gas alone"): fluidsweep.gas against analytic solutions.

Plane Poiseuille flow between the side walls (eps = 1, K = 0, uniform inlet U, gravity 0, Re = 0.68)
in a channel three widths long, solved as one steady step (dt = inf); mass conservation, steady and
with a void fraction that changes in time; a fixed porous bed against Ergun (model A: eps grad p +
K (u - v_s), with gravity). Air-like gas: rho = 1.23 kg/m^3, mu = 1.8e-5 Pa s.
"""

import copy

import numpy as np
import pytest

from fluidsweep.gas import (
    GasNotConverged,
    GasProperties,
    GasState,
    Grid,
    SimpleControls,
    pressure_drop,
    row_fluxes,
    step,
)
from fluidsweep.gas.grid import x_face_average, y_face_average

RHO, MU = 1.23, 1.8e-5
W, DEPTH = 0.01, 1e-3  # channel width and cell depth, m
U = 1e-3  # superficial inlet velocity of the channel, m/s (Re = rho U W / mu = 0.68)
STEADY = SimpleControls(tol=1e-10, max_iter=3000)


def channel(nx, lengths=3):
    """Steady Poiseuille channel nx cells across and `lengths` widths long (square cells)."""
    grid = Grid(nx, lengths * nx, W, lengths * W, DEPTH)
    state = GasState.new(grid, 1.0, U)
    report = step(grid, state, np.inf, GasProperties(RHO, MU, U, 0.0), np.ones((grid.ny, grid.nx)),
                  controls=STEADY)
    assert report.converged, report.message
    return grid, state


@pytest.fixture(scope="module")
def channels():
    return {nx: channel(nx) for nx in (10, 20, 40)}


def profile_error(grid, state):
    """Largest |u_y - parabola| over the face row at 3/4 of the length, relative to u_max = 1.5 U.

    u_y sits at the cell-centre abscissae x_i = (i + 1/2) dx, where the parabola is evaluated. At
    2.25 widths from the inlet the entrance disturbance (decay rate about 8.4/W at low Re) is below
    1e-7 of u_max."""
    x = grid.x_centres
    parabola = 6.0 * U * x / W * (1.0 - x / W)
    return float(np.max(np.abs(state.uy[3 * grid.ny // 4] - parabola)) / (1.5 * U))


def test_poiseuille_profile_within_one_percent_at_twenty_cells(channels):
    # The scheme's error of the developed profile is about h^2 of u_max (h = dx/W): 0.25 %.
    assert profile_error(*channels[20]) < 0.01


def test_poiseuille_profile_converges_at_second_order(channels):
    errors = [profile_error(*channels[nx]) for nx in (10, 20, 40)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # Central diffusion with the wall half a cell away is second order: the discrete developed
    # profile is the parabola scaled by 1/(1 + 2 h^2) plus a uniform A dx^2/4, an error of h^2 of
    # u_max that gives observed orders within a few hundredths of 2 (measured 1.96 and 1.99).
    assert np.all((orders > 1.9) & (orders < 2.1)), orders


def test_poiseuille_mass_conserved_through_every_row(channels):
    grid, state = channels[20]
    flux = row_fluxes(grid, state)
    inflow = U * W * DEPTH
    # The outlet takes inflow minus d(gas volume)/dt by construction; every interior row carries the
    # inflow only if each cell's continuity holds, which the direct p' solve gives to round-off.
    assert np.max(np.abs(flux / inflow - 1.0)) < 1e-8
    assert abs(flux[-1] / inflow - 1.0) < 1e-8


def test_poiseuille_pressure_gradient_matches_twelve_mu_u_over_w_squared(channels):
    grid, state = channels[20]
    longer = channel(20, lengths=6)
    # Both channels share the same entrance region (plug inlet, whose extra wall shear adds a
    # resolution-dependent excess pressure drop at the inlet corners), so the difference of their
    # bed pressure drops is that of 3 W of developed flow: 12 mu U (3 W) / W^2. The discrete developed
    # gradient is 12 mu U / W^2 / (1 + 2 h^2), 0.5 % low at 20 cells: tolerance 1 %.
    extra = pressure_drop(*longer) - pressure_drop(grid, state)
    assert extra / (12 * MU * U * 3 * W / W**2) == pytest.approx(1.0, abs=0.01)


def ergun_column(u_in, dt, steps, controls):
    """(gradient over Ergun's plus the gas head, the last step's report) of a column of 1 mm spheres
    at eps = 0.45 with no particles, K = beta of eq 2-21 at the interstitial slip U/eps, after
    `steps` gas steps of dt from plug flow."""
    d, e, g = 1e-3, 0.45, 9.81
    grid = Grid(10, 34, 0.03, 0.1, DEPTH)
    beta = 150 * (1 - e) ** 2 / e * MU / d**2 + 1.75 * (1 - e) * RHO * (u_in / e) / d
    state = GasState.new(grid, e, u_in)
    for _ in range(steps):
        report = step(grid, state, dt, GasProperties(RHO, MU, u_in, g), np.full((34, 10), e),
                      K_x=np.full((34, 11), beta), K_y=np.full((35, 10), beta), controls=controls)
    ergun = 150 * MU * (1 - e) ** 2 / (e**3 * d**2) * u_in + 1.75 * RHO * (1 - e) / (e**3 * d) * u_in**2
    return pressure_drop(grid, state) / grid.height / (ergun + RHO * g), report


@pytest.mark.parametrize("u_in", [0.1, 0.3, 0.6])
def test_fixed_bed_pressure_gradient_is_ergun(u_in):
    # A column of 1 mm spheres at eps = 0.45 (a bed below u_mf), no particles: K = beta of eq 2-21
    # at the interstitial slip U/eps. Model A in steady uniform flow gives
    # dp/dy = -K U / eps^2 - rho g = -(Ergun) - rho g. The side walls slow only the wall cells (shear
    # 2 mu eps / (K dx^2) = 0.4 % of the drag there), far inside 1 %.
    ratio, report = ergun_column(u_in, np.inf, 1, STEADY)
    assert report.converged, report.message
    assert ratio == pytest.approx(1.0, rel=0.01)


def test_drag_acts_on_the_slip_from_the_solids_velocity():
    # Solids moving at v_s = (2 cm/s, U / (2 eps)) through gas at eps = 0.45 with a constant K: the
    # K v_s sources enter both components. Across the column the walls stop any net sideways gas
    # flow, so the pressure takes the whole sideways drag: eps dp/dx = K v_sx, exact for the
    # discrete equations (round-off). Upwards dp/dy = -K (U/eps - v_sy)/eps - rho g, the walls'
    # shear a fraction 2 mu eps / (K dx^2) = 1e-3 of the drag in the wall cells: tolerance 1 %.
    e, k, u_in, g = 0.45, 2000.0, 0.1, 9.81
    vsx, vsy = 0.02, 0.5 * u_in / e
    grid = Grid(10, 34, 0.03, 0.1, DEPTH)
    state = GasState.new(grid, e, u_in)
    report = step(grid, state, np.inf, GasProperties(RHO, MU, u_in, g), np.full((34, 10), e),
                  K_x=np.full((34, 11), k), K_y=np.full((35, 10), k), Kvs_x=np.full((34, 11), k * vsx),
                  Kvs_y=np.full((35, 10), k * vsy), controls=STEADY)
    assert report.converged, report.message
    dp_dx = np.mean(state.p[:, -1] - state.p[:, 0]) / (grid.width - grid.dx)
    assert dp_dx == pytest.approx(k * vsx / e, rel=1e-8)
    dp_dy = -pressure_drop(grid, state) / grid.height
    assert dp_dy == pytest.approx(-k * (u_in / e - vsy) / e - RHO * g, rel=0.01)


def test_start_up_decays_at_the_backward_euler_rate():
    # Plug flow released in a channel at Re = 0.007 (linear): far from the inlet the deviation from
    # the parabola is the slowest symmetric constant-flux mode, cos(lam xi) - cos(lam), tan(lam) = lam
    # (lam = 4.4934), decaying at sigma = nu (2 lam / W)^2; backward Euler turns one step into the
    # factor 1 / (1 + sigma dt). The stencil's own eigenvalue of this mode is 2.0 % below the
    # analytic at 20 cells (79.15 against 4 lam^2 = 80.76, in units of 1/W^2, from the 1D operator
    # with the wall half a cell away); 3 % leaves 1 % for the faster modes still present at 0.3 s.
    nx, dt, u_in, lam = 20, 1e-2, 1e-5, 4.493409457909064
    grid = Grid(nx, 3 * nx, W, 3 * W, DEPTH)
    props = GasProperties(RHO, MU, u_in, 0.0)
    state = GasState.new(grid, 1.0, u_in)
    centre = []
    for _ in range(40):
        report = step(grid, state, dt, props, np.ones((grid.ny, nx)), controls=STEADY)
        assert report.converged, report.message
        centre.append(state.uy[2 * grid.ny // 3, nx // 2 - 1: nx // 2 + 1].mean())
    u1, u2, u3 = centre[29], centre[34], centre[39]  # t = 0.3, 0.35, 0.4 s; u = u_inf + a q^n
    rate = -np.log((u3 - u2) / (u2 - u1)) / (5 * dt)
    sigma = MU / RHO * (2 * lam / W) ** 2
    assert rate == pytest.approx(np.log(1 + sigma * dt) / dt, rel=0.03)


def cell_imbalance(grid, state, dt):
    """(eps - eps_old) V/dt + net outward volume flux of every cell, from the state's fields."""
    fx = x_face_average(state.eps) * state.ux * grid.dy * grid.depth
    fy = y_face_average(state.eps) * state.uy * grid.dx * grid.depth
    return ((state.eps - state.eps_old) * grid.cell_volume / dt
            + fx[:, 1:] - fx[:, :-1] + fy[1:] - fy[:-1])


def test_outflow_is_inflow_minus_rate_of_change_of_gas_volume():
    grid = Grid(10, 30, W, 3 * W, DEPTH)
    u_in, dt = 0.05, 1e-2
    props = GasProperties(RHO, MU, u_in, 9.81)
    state = GasState.new(grid, 1.0, u_in)
    inflow = u_in * W * DEPTH
    rng = np.random.default_rng(1)
    # A uniform decrease, a uniform increase (gas volume growing at 30 % of the inflow), then a
    # random field: each step's outflow must be inflow - d(gas volume)/dt and each cell balanced.
    for eps in (0.97, 0.99, rng.uniform(0.9, 1.0, (30, 10))):
        eps = np.broadcast_to(eps, (30, 10))
        report = step(grid, state, dt, props, eps, controls=STEADY)
        assert report.converged, report.message
        d_volume = np.sum(state.eps - state.eps_old) * grid.cell_volume / dt
        flux = row_fluxes(grid, state)
        assert flux[-1] == pytest.approx(inflow - d_volume, rel=1e-8)
        # Continuity per cell, to the precision of the converged SIMPLE (1e-8 of the inflow).
        assert np.max(np.abs(cell_imbalance(grid, state, dt))) < 1e-8 * inflow
        if np.ptp(eps) == 0:
            # Uniform d(eps)/dt: the flux through the row of faces at height y is U W T - W T y deps/dt.
            rate = (state.eps[0, 0] - state.eps_old[0, 0]) / dt
            assert np.allclose(flux, inflow - W * DEPTH * grid.y_faces * rate, rtol=0, atol=1e-8 * inflow)


def test_cap_reached_is_reported_and_can_raise():
    grid = Grid(10, 30, W, 3 * W, DEPTH)
    props = GasProperties(RHO, MU, U, 0.0)
    report = step(grid, GasState.new(grid, 1.0, U), np.inf, props, np.ones((30, 10)),
                  controls=SimpleControls(max_iter=3))
    assert not report.converged and report.iterations == 3
    assert "did NOT converge in 3 iterations" in report.message
    with pytest.raises(GasNotConverged, match="did NOT converge"):
        step(grid, GasState.new(grid, 1.0, U), np.inf, props, np.ones((30, 10)),
             controls=SimpleControls(max_iter=3, raise_on_failure=True))


def test_restarted_step_is_identical():
    # The state is all a step needs: a copy continued gives the same fields bit for bit.
    grid = Grid(10, 30, W, 3 * W, DEPTH)
    props = GasProperties(RHO, MU, 0.05, 9.81)
    state = GasState.new(grid, 1.0, 0.05)
    step(grid, state, 1e-3, props, np.full((30, 10), 0.98))
    twin = copy.deepcopy(state)
    for s in (state, twin):
        step(grid, s, 1e-3, props, np.full((30, 10), 0.96))
    for name in ("p", "ux", "uy", "eps", "eps_old"):
        assert np.array_equal(getattr(state, name), getattr(twin, name)), name


def test_pressure_solver_reuses_its_factor_and_keeps_the_direct_answer():
    """The p' solves of a gas step (linear.pressure_solve): the first is the banded Cholesky solve;
    for a matrix 1 % away the CG preconditioned with that factor meets |r| <= 1e-10 |b| in a few
    iterations, so its answer is the direct one to about cond(A) 1e-10 (the check allows 1e-7 of
    max |p'|); a matrix 10x away takes more than MAX_CG iterations and is factorised afresh."""
    from fluidsweep.gas.linear import (
        MAX_CG,
        band_cholesky,
        band_multiply,
        band_solve,
        pressure_matrix,
        pressure_solve,
    )

    rng = np.random.default_rng(3)
    ny, nx = 30, 8

    def system(scale):
        c_x = scale * rng.uniform(0.5, 1.5, (ny, nx + 1))
        c_y = scale * rng.uniform(0.5, 1.5, (ny + 1, nx))
        c_x[:, 0] = c_x[:, -1] = 0.0  # boundary faces carry no correction
        c_y[0] = c_y[-1] = 0.0
        return c_x, c_y

    rhs = rng.normal(size=(ny, nx))
    rhs -= rhs.mean()  # compatible with the all-Neumann problem
    c_x, c_y = system(1.0)
    first, factor, its, factorised = pressure_solve(c_x, c_y, rhs, np.zeros((0, nx + 1)))
    lb = pressure_matrix(c_x, c_y)
    b = rhs.ravel()[:-1]
    np.testing.assert_allclose(band_multiply(lb, first.ravel()[:-1]), b, atol=1e-9 * np.abs(b).max())
    assert factorised and its == 0 and first[-1, -1] == 0.0
    near = tuple(c * (1 + 0.01 * rng.uniform(-1, 1, c.shape)) for c in (c_x, c_y))
    got, factor, its, factorised = pressure_solve(*near, rhs, factor)
    direct = band_solve(band_cholesky(pressure_matrix(*near)), b)
    assert not factorised and 0 < its <= MAX_CG
    assert np.abs(got.ravel()[:-1] - direct).max() < 1e-7 * np.abs(direct).max()
    far = system(10.0)
    far = (far[0] * rng.uniform(0.1, 10, far[0].shape), far[1] * rng.uniform(0.1, 10, far[1].shape))
    assert pressure_solve(*far, rhs, factor)[3]


PISO = SimpleControls(algorithm="piso", correctors=2)


def test_piso_marches_to_the_steady_poiseuille_solution(channels):
    """PISO (one predictor, two corrections a step) has the discrete steady equations as its fixed
    point: marched from plug flow in steps of 2 s (the viscous time rho W^2 / mu is 6.8 s), it ends
    on the SIMPLE steady profile to 1e-6 of u_max (the march's remaining transient after 400 s,
    decaying at about pi^2 mu / (rho W^2) = 1.4 /s, is far below that) and within the same 1 % of
    the parabola; every step's mass residual after its last correction is round-off."""
    grid = Grid(20, 60, W, 3 * W, DEPTH)
    state = GasState.new(grid, 1.0, U)
    props = GasProperties(RHO, MU, U, 0.0)
    worst = 0.0
    for _ in range(200):
        report = step(grid, state, 2.0, props, np.ones((grid.ny, grid.nx)), controls=PISO)
        worst = max(worst, report.mass_residual)
    assert report.converged and worst < 1e-9
    _, steady = channels[20]
    assert np.abs(state.uy - steady.uy).max() < 1e-6 * 1.5 * U
    assert profile_error(grid, state) < 0.01


@pytest.mark.parametrize("u_in", [0.1, 0.6])
def test_piso_fixed_bed_pressure_gradient_is_ergun(u_in):
    """As the SIMPLE test above, marched in steps of 1 ms: the drag relaxes the gas in rho eps / K
    (below 0.1 ms), so after 50 steps the column is steady to round-off and its gradient is Ergun's
    plus the gas head, to 1 %."""
    ratio, report = ergun_column(u_in, 1e-3, 50, PISO)
    assert report.converged, report.message
    assert ratio == pytest.approx(1.0, rel=0.01)


def test_piso_approaches_backward_euler_as_the_step_shrinks():
    """The channel's start-up from plug flow over 0.2 s, by PISO and by SIMPLE converged to 1e-10
    (backward Euler exactly): PISO's splitting error is at least first order in dt, so a step 5
    times shorter cuts the largest u_y difference at least 4 times (measured 10.6: 0.86 % and
    0.081 % of u_max at dt = 10 ms and 2 ms, Courant numbers 0.02 and 0.004, largest just below the
    outlet)."""
    grid = Grid(20, 60, W, 3 * W, DEPTH)
    props = GasProperties(RHO, MU, U, 0.0)
    errors = []
    for dt in (1e-2, 2e-3):
        states = {}
        for name, controls in (("simple", SimpleControls(tol=1e-10, max_iter=500)), ("piso", PISO)):
            s = GasState.new(grid, 1.0, U)
            for _ in range(round(0.2 / dt)):
                step(grid, s, dt, props, np.ones((grid.ny, grid.nx)), controls=controls)
            states[name] = s
        errors.append(np.abs(states["piso"].uy - states["simple"].uy).max() / (1.5 * U))
    assert errors[0] < 0.02 and errors[1] < errors[0] / 4, errors
