"""The coupled CFD-DEM system (issue 4 "What it must show"; PHYSICS.md 6-8): particles and gas together.

1 mm soda-lime glass (rho_s = 2600) in air (rho_g = 1.23, mu_g = 1.8e-5) unless a test says otherwise;
pseudo-2D boxes one diameter thick (planar runs), square gas cells of 3 mm (3 diameters) unless a test
says otherwise. The scenes are built from explicit positions so that their geometry is known exactly:
- a frozen fixed bed (a square lattice filling the box, every cell holding 3 x 3 spheres) against
  Ergun, and the split of its pressure drop between drag and the pressure-gradient force;
- a fluidised bed: the gas pressure drop against the force the gas puts on the particles (the form
  of the coupling; cheap), and against the bed's buoyant weight averaged over time (slow);
- one particle settling in still gas against the terminal velocity of the drag law;
- hard cases that must stay stable; resume with gas; Newton's third law of the exchange.

Costs (this 2-core machine, after compilation): a gas step of SIMPLE costs 5-10 ms even on a few dozen
cells (about 25 iterations of Python-level work), a DEM step about 1 us per particle, so the tests
step the gas every 10-50 DEM steps and soften E (numerics.stiffness_scale) where contacts matter.
"""

import importlib
import math

import h5py
import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq

import fluidsweep.engine as engine
from fluidsweep import Scene, run
from fluidsweep.coupling import gas_phase
from fluidsweep.coupling.exchange import particle_gas_forces, sample
from fluidsweep.engine import Simulation
from fluidsweep.io.checkpoint import read_checkpoint, read_gas_checkpoint
from fluidsweep.physics.drag import particle_drag_coefficient

RUN_MODULE = importlib.import_module("fluidsweep.engine.run")  # `run` the function hides it

R, D = 5e-4, 1e-3  # particle radius and diameter, m
RHO_S, RHO_G, MU_G, G = 2600.0, 1.23, 1.8e-5, 9.81
V_P = 4.0 / 3.0 * math.pi * R**3
CELL = 3e-3  # gas cell, m: three diameters
SQUARE_EPS = 1.0 - math.pi / 6.0  # void fraction of touching spheres on a square lattice one layer thick


def lattice(cols, rows, pitch=D, y0=None):
    """Centres of a cols x rows square lattice in the mid-plane z = R, the first one at (pitch/2,
    y0 or pitch/2)."""
    y0 = 0.5 * pitch if y0 is None else y0
    return [[(i + 0.5) * pitch, y0 + j * pitch, R] for j in range(rows) for i in range(cols)]


def gas_scene(width, height, positions, cells, **tables):
    """A planar scene with gas from explicit positions; `tables` update the scene's tables."""
    data = {
        "domain": {"width": width, "height": height, "thickness": D},
        "particles": {"positions": positions},
        "gas": {"cells": list(cells)},
        "numerics": {},
        "run": {"duration": 0.01},
    }
    for table, values in tables.items():
        data.setdefault(table, {}).update(values)
    return Scene.from_dict(data)


def ergun(eps, u):
    """Ergun's pressure gradient (Pa/m) at superficial velocity u through a bed of void fraction eps."""
    return (150.0 * MU_G * (1 - eps) ** 2 / (eps**3 * D**2) * u
            + 1.75 * RHO_G * (1 - eps) / (eps**3 * D) * u**2)


def gas_forces(sim, pressure=True):
    """Per particle, the gas force the engine's kernel gives from the current fields (drag K (u - v)
    plus, with pressure=True, -V_p grad p)."""
    s, gas = sim.state, sim.gas
    fields = list(gas.fields)
    if not pressure:
        fields[2], fields[4] = 0.0 * fields[2], 0.0 * fields[4]
    f = np.zeros_like(s.x)
    particle_gas_forces(s.x, s.v, s.radius, *fields, gas.grid.dx, gas.grid.dy, RHO_G, MU_G, gas.law, f)
    return f


def u_mf(eps):
    """Minimum fluidisation velocity of Ergun at void fraction eps: ergun(eps, u) = (1-eps)(rho_s-rho_g) g."""
    return brentq(lambda u: ergun(eps, u) - (1 - eps) * (RHO_S - RHO_G) * G, 1e-6, 10.0)


# ----- 1. fixed bed against Ergun -----------------------------------------------------------------


def frozen_column(u_in):
    """A bed that cannot move: a square lattice of touching spheres filling a 9 x 15 mm box (3 x 5
    cells of 3 mm, each holding 3 x 3 spheres), with g = 0 and the spheres 1e6 times denser than glass.

    The lattice makes the geometry exact: every cell, the wall cells included, has the void fraction
    1 - pi/6 = 0.4764 (the bilinear weights of a lattice commensurate with the cells sum to the same
    share in every cell, to round-off), the bed length is the box height and there is no free
    surface. The density only slows the particles (the drag law and the gas never see it): the drag,
    some 1e-5 N per sphere, moves the 1.4 kg spheres by < 1e-9 m over the run. Gravity off leaves
    the gas head out. The density also stretches the auto time step (Rayleigh time ~ sqrt(rho_s)) to
    0.5 ms, a gas step per DEM step: the gas is steady to its tolerance (1e-10) after a few steps
    (its drag relaxation time rho_g eps / beta is 0.3 ms)."""
    scene = gas_scene(
        3 * CELL, 5 * CELL, lattice(9, 15), (3, 5),
        domain={"gravity": 0.0}, particles={"density": RHO_S * 1e6},
        gas={"inlet_velocity": u_in},
        numerics={"stiffness_scale": 1e-3, "gas_tolerance": 1e-10, "gas_max_iterations": 2000})
    sim = Simulation(scene)
    x0 = sim.state.x.copy()
    sim.advance(10)
    assert np.abs(sim.state.x - x0).max() < 1e-9  # frozen
    assert sim.gas.last_report.converged, sim.gas.last_report.message
    return sim


@pytest.fixture(scope="module", params=[0.1, 0.3, 0.6])
def fixed_bed(request):
    return request.param, frozen_column(request.param)


def test_fixed_bed_void_fraction_is_the_lattice_value(fixed_bed):
    _, sim = fixed_bed
    # the bed's own mean void fraction is the lattice's in every cell: the lattice slides up as a
    # block by < 1e-9 m under the drag (g = 0), which changes the end rows' eps by 20 per metre of it
    assert np.abs(sim.gas.state.eps - SQUARE_EPS).max() < 1e-7


def test_fixed_bed_drag_is_eps_times_ergun(fixed_bed):
    """Below u_mf (0.85 m/s for this lattice) the drag the particles feel, summed, is eps times Ergun's
    pressure drop over the bed: model A gives the gas eps dp/dy = -F_d, so the drag per volume is
    eps |dp/dy| = eps Ergun, and the other (1 - eps) of the pressure drop reaches the particles as
    the pressure-gradient force. This is the drag law at the interpolated eps and slip U/eps through
    the engine's fields. The no-slip side walls slow the wall cells' gas by 5e-4 of U/eps and speed
    up the middle column to carry the same flux: the linear (viscous) part of the drag sums to the
    plug-flow value exactly (the particles sample each row of faces with equal weights per column),
    the quadratic part departs by its share times (5e-4)^2, 1e-7 (measured 1.4e-8 to 4.6e-8):
    tolerance 1e-6."""
    u_in, sim = fixed_bed
    g = sim.gas.grid
    drag = gas_forces(sim, pressure=False)[:, 1].sum()
    expected = SQUARE_EPS * ergun(SQUARE_EPS, u_in) * g.height * g.width * g.depth
    assert drag / expected == pytest.approx(1.0, abs=1e-6)
    assert u_in < u_mf(SQUARE_EPS)  # a glass bed of this void fraction would stay packed


def wall_shear_share(u_in, sim):
    """The side walls' shear as a share of Ergun's gradient, predicted: the gas's momentum balance
    over the width, eps W dp/dy = F_d + 2 eps tau_w (the gas's viscous term carries eps,
    fluidsweep/gas/solver.py), with the stress of plug flow U/eps on a no-slip wall half a cell away,
    tau_w = mu_g (U/eps) / (dx/2), raises the gradient by 4 mu_g U / (eps dx W)."""
    g = sim.gas.grid
    return 4.0 * MU_G * u_in / (SQUARE_EPS * g.dx * g.width) / ergun(SQUARE_EPS, u_in)


def test_fixed_bed_pressure_drop_is_ergun(fixed_bed):
    """The engine's bed pressure drop is Ergun's (1952) gradient at the lattice's void fraction over
    the bed length, raised by the side walls' shear, to 5e-5.

    Geometry exact (frozen_column): no free surface, no wall-packing effect, every cell at the
    lattice's eps, no gas head (g = 0). Against Ergun alone the drop is 7.1e-4, 5.6e-4 and 4.3e-4
    high at U = 0.1, 0.3, 0.6 m/s; `wall_shear_share` predicts 7.10e-4, 5.61e-4, 4.27e-4, and
    what remains (1.2e-7 to 2.3e-7 measured) is second order: the wall cells' velocity deficit (5e-4
    of U/eps) times the wall share, plus the gas tolerance (1e-10). Tolerance 5e-5: 100 times that,
    a tenth of the wall term, so a wall shear missing, doubled or without its eps (2.1 times) fails,
    as does any change of Ergun's constants above 1e-4 (1.8 instead of 1.75 moves the drop at
    0.6 m/s by 1.4 %).
    The earlier 3 % (issue 4's) was the tolerance of a settled bed, whose measured void fraction is
    not what its gas sees (studies/umf-dry: 1.7-2.0 % below Ergun at the interior eps, 0.441; the
    gas's cells by the side walls hold eps 0.47-0.48 and carry 1.15-1.25 U, and Ergun over the gas's
    own void fraction field, columns in parallel, is within 0.8 % of that study's drop).

    The particles feel the whole drop but the walls' share: the pressure-gradient force carries
    (1 - eps) of the wall-raised gradient, the drag (by its law, at the slip U/eps) none of it, so
    drag plus pressure-gradient force is A dP (1 - eps w), w the wall share, to 5e-5 (measured 1.2e-7
    to 3.4e-7)."""
    u_in, sim = fixed_bed
    g = sim.gas.grid
    wall = wall_shear_share(u_in, sim)
    dp = sim.gas.pressure_drop()
    assert dp / (ergun(SQUARE_EPS, u_in) * g.height * (1.0 + wall)) == pytest.approx(1.0, abs=5e-5)
    total = gas_forces(sim)[:, 1].sum()
    assert total / (dp * g.width * g.depth * (1.0 - SQUARE_EPS * wall)) == pytest.approx(1.0, abs=5e-5)


# ----- 2. fluidised bed: pressure drop against weight ---------------------------------------------

SUSPENSION_EPS = 0.6
PITCH = D * math.sqrt(math.pi / (6.0 * (1.0 - SUSPENSION_EPS)))  # square lattice pitch giving eps = 0.6


def floating_velocity(eps, with_pressure_force=True):
    """Superficial velocity that holds a uniform suspension at void fraction eps still.

    Model A: the gas's pressure gradient is -dp/dy = (1-eps) rho_s g + eps rho_g g, so with the
    pressure-gradient force a particle needs the drag K (U/eps) U/eps = V_p eps (rho_s - rho_g) g;
    without it the drag must carry the whole weight, K U/eps = m g."""
    need = V_P * (eps * (RHO_S - RHO_G) if with_pressure_force else RHO_S) * G
    return brentq(lambda u: particle_drag_coefficient(eps, u / eps, R, RHO_G, MU_G, 0) * u / eps - need,
                  1e-6, 10.0)


def suspension(with_pressure_force=True, monkeypatch=None):
    """A homogeneously fluidised bed frozen in time: 9 x 15 spheres on a square lattice of pitch
    1.144 d (eps = 0.6 in every cell: 3 x 3 spheres per cell of 3.43 mm, 3 x 5 cells, no contacts)
    filling the box, at the gas velocity that floats them. 20 DEM steps of 2 us and two gas steps
    after the start: the particles move by < 1e-8 m, the plug flow the gas starts from is already its
    steady state but for the side walls. Without the pressure-gradient force (monkeypatched out of
    the fields the particles sample; the gas is untouched) the floating velocity is that of the
    drag alone."""
    if not with_pressure_force:
        real = gas_phase.particle_fields

        def no_pressure_gradient(*args):
            ux, gpx, uy, gpy = real(*args)
            return ux, 0.0 * gpx, uy, 0.0 * gpy

        monkeypatch.setattr(gas_phase, "particle_fields", no_pressure_gradient)
    u_in = floating_velocity(SUSPENSION_EPS, with_pressure_force)
    scene = gas_scene(9 * PITCH, 15 * PITCH, lattice(9, 15, PITCH), (3, 5),
                      gas={"inlet_velocity": u_in}, numerics={"stiffness_scale": 1e-3, "gas_substeps": 10})
    sim = Simulation(scene)
    sim.advance(20)
    assert np.abs(sim.gas.state.eps - SUSPENSION_EPS).max() < 1e-6  # 20 per metre moved: still uniform
    return sim


def buoyant_weight_per_area(sim):
    """(N m g (1 - rho_g/rho_s) / (W T), the gas's head rho_g g H), Pa."""
    g = sim.gas.grid
    return sim.state.n * V_P * (RHO_S - RHO_G) * G / (g.width * g.depth), RHO_G * G * g.height


@pytest.mark.parametrize("with_pressure_force", [True, False])
def test_floating_suspension_pressure_drop_is_its_buoyant_weight(with_pressure_force, monkeypatch):
    """A uniform suspension at its floating velocity (1.37 m/s; 1.83 m/s without the pressure-gradient
    force): every particle is held still by the gas (net force < 1 % of its weight: the same eps and
    slip everywhere, the wall cells' slower gas a 0.2 % effect) and the bed pressure drop is the
    buoyant weight per area plus the gas head, to 1 % (the wall shear, 0.2 %, is the only departure
    a uniform bed has). Without the pressure-gradient force it is the weight over eps instead."""
    sim = suspension(with_pressure_force, monkeypatch)
    s = sim.state
    assert np.abs(s.f[:, 1]).max() < 0.01 * s.mass[0] * G
    weight, head = buoyant_weight_per_area(sim)
    expected = 1.0 if with_pressure_force else 1.0 / SUSPENSION_EPS
    assert (sim.gas.pressure_drop() - head) / weight == pytest.approx(expected, rel=0.01)


def test_without_the_pressure_gradient_force_the_weight_check_fails_by_one_over_eps(monkeypatch):
    """Without -V_p grad p a bed floats only once the drag alone carries its weight, and then the gas
    (eps dp/dy = -F_d) needs the pressure drop W / eps: 1/0.6 = 1.67 times the buoyant weight, far
    outside the 3 % of the weight check, which is what makes that check a test of the coupling's
    form. Both floating states are checked to hold the particles (net force < 1 % of the weight)."""
    sim = suspension(False, monkeypatch)
    s = sim.state
    assert np.abs(s.f[:, 1]).max() < 0.01 * s.mass[0] * G
    weight, head = buoyant_weight_per_area(sim)
    ratio = (sim.gas.pressure_drop() - head) / weight
    assert ratio > 1.0 / SUSPENSION_EPS - 0.1  # at least 1.57: the 3 % weight check fails by ~1/eps


@pytest.fixture(scope="module")
def bubbling_bed():
    """240 glass spheres (12 x 20 square lattice at the start) in a 12 x 120 mm box (4 x 40 cells),
    air at U = 1.8 m/s (3 u_mf of a bed at eps 0.40, 2.1 of the starting lattice): a bubbling and
    slugging bed that never reaches the top. E softened 1e4-fold (dt = 4.95 us, impacts overlap by
    5 %), a gas step per 50 DEM steps (PISO, the default). After 0.4 s of start-up (the lattice
    first rises as one plug, to the top of the box at 0.19 s, and collapses by 0.38 s), every gas
    step over 1.5 s is a sample (6601 samples): the bed pressure drop less the gas head,
    and the vertical gas force on the particles (drag and pressure-gradient force, from the engine's
    kernel and fields); with the bed's vertical momentum at both ends of the window. About 15 s."""
    nx, ny, u_in, subs = 4, 40, 1.8, 50
    scene = gas_scene(nx * CELL, ny * CELL, lattice(12, 20), (nx, ny), gas={"inlet_velocity": u_in},
                      numerics={"stiffness_scale": 1e-4, "gas_substeps": subs})
    sim = Simulation(scene)
    s, g = sim.state, sim.gas.grid
    area = g.width * g.depth
    weight, head = buoyant_weight_per_area(sim)
    sim.advance(round(0.4 / (sim.dt * subs)) * subs)
    p0, t0 = (s.mass * s.v[:, 1]).sum() / area, s.time
    dp, force, top = [], [], 0.0
    while s.time < t0 + 1.5:
        sim.advance(subs)
        dp.append(sim.gas.pressure_drop() - head)
        force.append(gas_forces(sim)[:, 1].sum() / area)
        top = max(top, s.x[:, 1].max())
    momentum_rate = ((s.mass * s.v[:, 1]).sum() / area - p0) / (s.time - t0)
    assert top < g.height - 2 * D and sim.gas.not_converged == 0
    return np.array(dp) / weight, np.array(force) / weight, momentum_rate / weight


@pytest.mark.slow
def test_bubbling_bed_is_carried_by_the_gas(bubbling_bed):
    """Time-averaged Newton's law of the bed: <gas force> = W + dP/dt - <wall force>, dP/dt the change
    of the bed's momentum over the window over its length, a window's sampling error of the mean
    (the pressure drop swings with a standard deviation of about 27 % of W: an average within 3 % of
    W alone would need several seconds). With the momentum term the gas force must be W to 3 %: the
    distributor and the walls carry less than that of a bed that is fluidised (measured 1.8 % over
    1.5 s: the narrow column's slugs lean on the walls; over the first 0.5 s alone 2.6 % with PISO
    and 1.3 % with SIMPLE, a realisation's scatter, which is why the window is 1.5 s)."""
    _, force, momentum_rate = bubbling_bed
    assert force.mean() == pytest.approx(1.0 + momentum_rate, abs=0.03)


@pytest.mark.slow
def test_bubbling_bed_time_averaged_pressure_drop_is_its_buoyant_weight(bubbling_bed):
    """The time-averaged bed pressure drop (less the gas head rho_g g H, included in it) equals the
    bed's buoyant weight per area, once the window's sampling error (the bed's momentum change,
    test_bubbling_bed_is_carried_by_the_gas) is accounted for: within 3 %. Model A's mixture balance
    makes the pressure drop the gas force on the particles; the gas's own momentum flux,
    rho_g U^2 (1/eps_in - 1) = 1.5 % of W, and its wall shear (0.1 %) are what the balance leaves
    out. Measured (PISO, 1.5 s): 2.5 % below, 0.7 % below the gas force (SIMPLE over 1 s: 2.0 %
    and 0.4 %; over only the first 0.5 s PISO's realisation reads 3.7 %). Without the
    pressure-gradient force the drop is W/eps instead
    (test_without_the_pressure_gradient_force_the_weight_check_fails_by_one_over_eps)."""
    dp, force, momentum_rate = bubbling_bed
    assert dp.mean() == pytest.approx(1.0 + momentum_rate, abs=0.03)
    assert dp.mean() / force.mean() == pytest.approx(1.0, abs=0.03)


# ----- 3. a single particle settling in still gas -------------------------------------------------


def test_single_particle_reaches_the_terminal_velocity_of_the_drag_law():
    """A 1 mm bead of rho_s = 20 kg/m^3 (expanded polystyrene) released from rest in still air.

    Terminal velocity of the law at eps = 1: m g (1 - rho_g/rho_s) = K(v_t) v_t, v_t = 0.269 m/s,
    Re = 18 (Wen-Yu's C_d = 24/Re (1 + 0.15 Re^0.687), 2.1 times Stokes), with buoyancy 6 %: the
    gas's hydrostatic gradient reaches the particle through -V_p grad p. The light bead relaxes at
    about 60 /s, so after 0.15 s (35 mm of fall) it is within 0.2 % of v_t (glass would need metres).
    The particle's own effect (two-way coupling) is kept small by big cells, 10 x 10 x 10 mm (the
    box is 10 mm thick, not planar): its void fraction is 1 - V_p/V_cell = 0.9995 at worst (a 0.1 %
    change of K) and the gas it drags along, F/(rho_g v_t^2 dx T) ~ 1 % by the momentum it deposits,
    is measured at 0.25 % of v_t. Tolerance 2 % (the issue's) on v, 0.5 % on the gas velocity at the
    particle. E is softened 1e9-fold (no contacts happen) so that dt = 68 us; a gas step per 10 DEM
    steps (0.7 ms, in which the bead moves 0.2 mm of a 10 mm cell)."""
    rho_s, cell, nx, ny = 20.0, 0.01, 3, 8
    mass = rho_s * V_P
    v_t = brentq(lambda v: particle_drag_coefficient(1.0, v, R, RHO_G, MU_G, 0) * v
                 - mass * G * (1.0 - RHO_G / rho_s), 1e-6, 50.0)
    scene = Scene.from_dict({
        "domain": {"width": nx * cell, "height": ny * cell, "thickness": cell},
        "particles": {"positions": [[1.6 * cell, 7.4 * cell, 0.5 * cell]], "density": rho_s},
        "gas": {"cells": [nx, ny]},
        "numerics": {"stiffness_scale": 1e-9, "gas_substeps": 10},
        "run": {"duration": 1.0}})
    sim = Simulation(scene)
    s, gas = sim.state, sim.gas
    sim.advance(round(0.15 / (sim.dt * 10)) * 10)
    eps, _, _, u_gas, _ = sample(s.x[0, 0], s.x[0, 1], *gas.fields, gas.grid.dx, gas.grid.dy)
    assert s.x[0, 1] > 2 * cell  # still falling freely, far from the bottom
    assert -s.v[0, 1] / v_t == pytest.approx(1.0, abs=0.02)
    assert abs(u_gas) < 0.005 * v_t and eps > 0.999


# ----- 4. hard cases ------------------------------------------------------------------------------


def hex_lattice(cols, rows):
    """Touching spheres in hexagonal rows (planar close packing, eps = 1 - pi/(3 sqrt 3) = 0.395):
    rows of `cols` and `cols - 1` spheres in turn, the odd rows shifted by R into the grooves."""
    pitch = math.sqrt(3.0) * R
    return [[(i + 0.5 + 0.5 * (j % 2)) * D, R + j * pitch, R]
            for j in range(rows) for i in range(cols - j % 2)]


@pytest.fixture
def simple_reports(monkeypatch):
    """Every SIMPLE report of the gas steps taken while the test runs, less those of the warm-up
    (`engine.simulation.warm_up`: a scratch copy compiles the gas before the timed steps)."""
    reports, warming = [], []
    real, real_warm_up = gas_phase.step, RUN_MODULE.warm_up

    def step(*args, **kwargs):
        report = real(*args, **kwargs)
        if not warming:
            reports.append(report)
        return report

    def warm_up(*args):
        warming.append(True)
        try:
            real_warm_up(*args)
        finally:
            warming.clear()

    monkeypatch.setattr(gas_phase, "step", step)
    monkeypatch.setattr(RUN_MODULE, "warm_up", warm_up)
    return reports


def finished(result, reports):
    """The run ended ok with finite pressure drops after the gas start and overlaps below 10 %, and
    its summary counts every gas step and every one whose SIMPLE stopped at its cap."""
    s = result.summary
    assert s["status"] == "ok", s["error"]
    dp = result.timeseries["pressure_drop_pa"].to_numpy()
    assert np.isfinite(dp).all() and np.isfinite(s["pressure_drop_mean_pa"])
    assert s["max_overlap_ratio"] < engine.OVERLAP_LIMIT
    assert s["gas_steps"] == len(reports) > 0
    assert s["gas_steps_not_converged"] == sum(not r.converged for r in reports)
    return s


def test_five_times_u_mf_blows_a_small_bed_apart_without_failing(tmp_path, simple_reports):
    """U = 3 m/s, over 5 u_mf (Ergun's u_mf of glass at eps = 0.40 is 0.57 m/s), on 54 spheres in a
    9 x 30 mm box for 40 ms: the bed is lifted as a plug and pressed against the top wall, where the
    gas holds it (mean pressure drop 246 Pa, three times the bed's weight per area). The run must end
    ok, with finite pressure drops, overlaps below the 10 % limit (measured 0.04 %, E softened
    1000-fold) and every SIMPLE step that missed its tolerance counted (none did: 31 iterations a
    step)."""
    scene = gas_scene(3 * CELL, 10 * CELL, lattice(9, 6), (3, 10),
                      gas={"inlet_velocity": 3.0, "startup_time": 0.0},
                      numerics={"stiffness_scale": 1e-3, "gas_substeps": 50},
                      run={"duration": 0.04, "output_interval": 0.002})
    assert 3.0 > 5 * u_mf(0.40)
    finished(run(scene, tmp_path / "run", quiet=True), simple_reports)


def test_packed_cells_are_clipped_to_the_void_fraction_floor_counted_and_run_on(tmp_path, simple_reports):
    """A close-packed bed (eps = 0.395 inside) under a floor of 0.45: the packed cells are clipped to
    the floor at every gas step (a planar bed cannot pack below 0.395, so the floor is raised to reach
    it), the hits are counted and the run ends ok with the clipped field in the snapshots."""
    floor = 0.45
    scene = gas_scene(3 * CELL, 8 * CELL, hex_lattice(9, 12), (3, 8),
                      gas={"inlet_velocity": 0.3, "void_fraction_floor": floor, "startup_time": 0.0},
                      numerics={"stiffness_scale": 1e-3, "gas_substeps": 20},
                      run={"duration": 0.01, "output_interval": 0.005})
    result = run(scene, tmp_path / "run", quiet=True)
    s = finished(result, simple_reports)
    assert s["void_fraction_floor_hits"] >= s["gas_steps"]  # at least one clipped cell per gas step
    with h5py.File(result.path / "snapshots.h5", "r") as f:
        eps = f["gas/void_fraction"][-1]
    assert eps.min() == floor


@pytest.mark.parametrize("law", ["gidaspow", "blend"])
def test_particles_exactly_on_the_drag_switch_stay_stable(law, simple_reports):
    """Every sphere exactly at eps = 0.8, the Ergun/Wen-Yu switch: 4 spheres on a 2 x 2 lattice of
    pitch 1.618 d in each cell of 3.236 d, so that 1 - 4 V_p / V_cell = 0.8 in every cell, filling a
    3 x 6 cell box, at the superficial velocity at which Wen-Yu floats a suspension at 0.8 (3.65 m/s;
    at its slip of 4.6 m/s Ergun's drag is 2.3 times Wen-Yu's). Round-off puts 12 of the 72 on the
    Ergun side. 30 ms (15000 DEM steps, gas every 20) with either law: no failure (RunFailed would
    be raised on NaN or overlap > 10 %), finite fields, and SIMPLE converged or counted in every
    step."""
    cell = D * math.sqrt(20.0 * math.pi / 6.0)  # 4 V_p = 0.2 cell^2 D
    u_in = floating_velocity(0.8)
    scene = gas_scene(3 * cell, 6 * cell, lattice(6, 12, 0.5 * cell), (3, 6),
                      gas={"inlet_velocity": u_in, "drag": law},
                      numerics={"stiffness_scale": 1e-3, "gas_substeps": 20})
    sim = Simulation(scene)
    s, gas = sim.state, sim.gas
    at_particles = np.array([sample(x, y, *gas.fields, gas.grid.dx, gas.grid.dy)[0] for x, y, _ in s.x])
    assert np.abs(at_particles - 0.8).max() < 1e-12
    sim.advance(15000)
    assert np.isfinite(s.x).all() and np.isfinite(gas.state.p).all()
    assert np.isfinite(gas.pressure_drop())
    assert gas.not_converged == sum(not r.converged for r in simple_reports)


def test_cells_one_and_a_half_diameters_wide_warn_and_run(tmp_path, simple_reports):
    """Cells of 1.5 mm (1.5 d) on a small bed fluidised at 1 m/s: the summary warns that the cells are
    below the usual 3 diameters, and the run ends ok (one particle is 0.23 of such a cell's volume)."""
    scene = gas_scene(6e-3, 24e-3, lattice(6, 6), (4, 16), gas={"inlet_velocity": 1.0, "startup_time": 0.0},
                      numerics={"stiffness_scale": 1e-3, "gas_substeps": 20},
                      run={"duration": 0.02, "output_interval": 0.005})
    s = finished(run(scene, tmp_path / "run", quiet=True), simple_reports)
    assert len(s["warnings"]) == 1 and "1.5 particle diameters" in s["warnings"][0]


# ----- 5. resume with gas -------------------------------------------------------------------------


GAS_SUMMARY = ("gas_steps", "gas_iterations_per_step", "gas_steps_not_converged", "void_fraction_floor_hits",
               "pressure_drop_mean_pa", "pressure_drop_std_pa", "pressure_drop_samples")


@pytest.mark.parametrize("substeps, every", [
    (10, 500),
    (50, 30),
])
def test_gas_resume_equals_the_uninterrupted_run(tmp_path, monkeypatch, interrupt_after, substeps, every):
    """54 spheres fluidised at 1 m/s; 2 ms of settling (gas off), then gas; outputs every `every` DEM
    steps. Interrupted half an output interval after an output at least one gas step past the gas
    start (the work since that checkpoint is lost) and resumed, the run ends bitwise in the state of
    the uninterrupted one: particles, the gas state (p, u, eps, eps_old, time, step and iteration
    counts), the time series (pressure drop, SIMPLE iterations), the gas snapshots and the gas
    summary. The second case outputs more often than the gas steps (every 30 DEM steps, a gas step
    per 50), so an output can fall before the first gas step after the resume."""
    dt_probe = Simulation(gas_scene(3 * CELL, 10 * CELL, lattice(9, 6), (3, 10),
                                    numerics={"stiffness_scale": 1e-3})).dt
    scene = gas_scene(3 * CELL, 10 * CELL, lattice(9, 6), (3, 10),
                      gas={"inlet_velocity": 1.0, "startup_time": 0.0},
                      numerics={"stiffness_scale": 1e-3, "gas_substeps": substeps},
                      run={"settle_time": 1000 * dt_probe, "duration": 10 * every * dt_probe,
                           "output_interval": every * dt_probe})
    full = run(scene, tmp_path / "full", quiet=True)
    dt = full.summary["dem_dt"]
    assert dt == dt_probe
    settle = round(scene["run"]["settle_time"] / dt)
    # the first output at least one gas step after the start, and where there is one, the first
    # whose next output comes before the next gas step
    outputs = [k for k in range(every, full.summary["steps"], every) if k >= settle + substeps]
    checkpoint_step = next((k for k in outputs if substeps - (k - settle) % substeps > every), outputs[0])
    out = tmp_path / "interrupted"
    with monkeypatch.context() as m:
        interrupt_after(m, checkpoint_step + every // 2, chunk=100)
        with pytest.raises(KeyboardInterrupt):
            run(scene, out, quiet=True)
    state, _ = read_checkpoint(out / "checkpoint.h5")
    assert state.step == checkpoint_step and read_gas_checkpoint(out / "checkpoint.h5").steps > 1

    resumed = run(None, out, resume=True, quiet=True)
    assert resumed.summary["status"] == "ok"
    a, _ = read_checkpoint(full.path / "checkpoint.h5")
    b, _ = read_checkpoint(out / "checkpoint.h5")
    for name, array in a.arrays().items():
        assert np.array_equal(array, b.arrays()[name]), name  # bitwise
    ga, gb = read_gas_checkpoint(full.path / "checkpoint.h5"), read_gas_checkpoint(out / "checkpoint.h5")
    for name in ("p", "ux", "uy", "eps", "eps_old", "time", "steps", "iterations"):
        assert np.array_equal(getattr(ga, name), getattr(gb, name)), name
    pd.testing.assert_frame_equal(resumed.timeseries, full.timeseries, check_exact=True)
    with h5py.File(full.path / "snapshots.h5", "r") as f, h5py.File(out / "snapshots.h5", "r") as g:
        for name in ("pressure", "void_fraction", "ux", "uy"):
            assert np.array_equal(f[f"gas/{name}"][...], g[f"gas/{name}"][...], equal_nan=True), name
    for key in GAS_SUMMARY:
        assert resumed.summary[key] == full.summary[key], key


# ----- 6. Newton's third law of the exchange ------------------------------------------------------


def test_drag_on_the_particles_is_minus_the_gas_momentum_source(monkeypatch):
    """One gas step with gas_substeps = 1 in a steady state: 40 frozen spheres (g = 0, 1e12 times
    denser than glass, so that a DEM step of 20 ms is allowed and the gas, whose viscous time across
    a cell is 0.6 s, settles in 30 steps) scattered at eps 0.6-1 through the middle of a 5 x 8 cell
    box, at least a cell from every boundary face, in air at 0.5 m/s. The drag the engine puts on
    the particles in the DEM step (their force less the pressure-gradient force -V_p grad p sampled
    from the same fields; no contacts, no gravity) equals minus the momentum source of the gas in the
    gas step that follows, -sum_f (K_f u_f - K_f vbar_f) V_cell, built from the coefficients that gas
    step received and the velocities it produced. Out of steady state the two differ by the lag
    between them (the gas step takes K from the fields of the step before and ends at new
    velocities): 0.3 % per step while this gas develops at a DEM step of 31 us. Steady, they agree
    to round-off (measured 2e-13 relative): tolerance 1e-10."""
    rng = np.random.default_rng(4)
    centres = []
    while len(centres) < 40:
        c = rng.uniform([CELL + R, 2 * CELL + R], [4 * CELL - R, 6 * CELL - R])
        if all(np.hypot(*(c - q)) > 2.05 * R for q in centres):
            centres.append(c)
    scene = gas_scene(5 * CELL, 8 * CELL, [[x, y, R] for x, y in centres], (5, 8),
                      domain={"gravity": 0.0}, particles={"density": RHO_S * 1e12},
                      gas={"inlet_velocity": 0.5},
                      numerics={"dt": 0.02, "gas_tolerance": 1e-11, "gas_max_iterations": 3000})
    sim = Simulation(scene)
    x0 = sim.state.x.copy()
    sim.advance(30)
    s, gas = sim.state, sim.gas
    assert gas.last_report.converged and np.min(gas.state.eps) < 0.8 and s.n == 40
    captured = {}
    real = gas_phase.step

    def step(grid, state, dt, props, eps, eps_old, K_x, K_y, Kvs_x, Kvs_y, controls):
        captured.update(K_x=K_x, K_y=K_y, Kvs_x=Kvs_x, Kvs_y=Kvs_y)
        return real(grid, state, dt, props, eps, eps_old, K_x, K_y, Kvs_x, Kvs_y, controls)

    monkeypatch.setattr(gas_phase, "step", step)
    fields = gas.fields  # what the particles feel in the coming DEM step
    sim.advance(1)
    g = gas.grid
    pressure = np.array([sample(x, y, *fields, g.dx, g.dy)[2::2] for x, y, _ in s.x]) * -V_P
    drag = s.f[:, :2].sum(axis=0) - pressure.sum(axis=0)
    source = -g.cell_volume * np.array([
        (captured["K_x"] * gas.state.ux - captured["Kvs_x"]).sum(),
        (captured["K_y"] * gas.state.uy - captured["Kvs_y"]).sum()])
    assert np.abs(s.x - x0).max() < 1e-9  # frozen
    assert np.abs(drag + source).max() < 1e-10 * np.abs(drag).max()
    assert np.abs(drag[1]) > 0.1 * np.abs(s.f[:, 1]).sum()  # the drag is not a small part of the force
