"""Wet head-on collisions (issue 3): the simulated critical approach speed against the work-energy
balance of the bridge laws (fluidsweep.verify.wet_collision)."""

import argparse
import math

import pandas as pd
import pytest

from fluidsweep.materials import Liquid, Material
from fluidsweep.physics.bridges import capillary_force
from fluidsweep.verify import wet_collision as wc

WATER = 1e-3  # Pa s: viscous work 25-41 % of the rebound energy at these critical speeds
THIN = 1e-5  # Pa s: viscous work below 1 %, capillary dominated
GAMMAS = (0.02, 0.07)  # N/m
RTOL = 5e-3  # bisection to hi / lo < 1.005: the geometric midpoint is within 0.25 % of v_crit
# Allowance for the time integration plus the bisection: the midpoint's 0.25 %, the contact
# phase's restitution within 0.2 % of its ODE (test_wet_contact_restitution) and the lubrication
# lag of velocity Verlet, first order in c_n(S_o) dt / m* = 4e-4 for water at the auto dt.
NUMERICS = 5e-3


@pytest.fixture(scope="module")
def rows():
    return {(g, mu): wc.compare(g, mu, RTOL) for mu in (WATER, THIN) for g in GAMMAS}


@pytest.mark.parametrize("gamma", GAMMAS)
def test_critical_speed_matches_energy_balance(rows, gamma):
    r = rows[gamma, WATER]
    # Both parts of the balance matter at water's viscosity (why it was chosen).
    assert 0.2 < r["visc_share"] < 0.5
    # The estimate (v(h) never below the true speed) is an upper bound of the laws' critical speed
    # and the balance with its viscous work put back a lower bound (module docstring); the laws'
    # exact value by ODE lies between them (slack 1e-6: the quadratures and ODE tolerances).
    assert r["v_crit_lower_bound"] * (1 - 1e-6) <= r["v_crit_laws"] <= r["v_crit_estimate"] * (1 + 1e-6)
    # The bracket is narrow for water: the estimate is within 3 % of the laws' value (2.3 % at
    # 0.02 N/m, where the viscous share is largest; 0.9 % at 0.07 N/m).
    assert r["v_crit_estimate"] / r["v_crit_lower_bound"] - 1 < 0.03
    # The engine reproduces the laws up to its numerical error, so it agrees with the estimate
    # within the bracket plus that error.
    assert r["sim_over_laws"] == pytest.approx(1.0, abs=NUMERICS)
    assert r["v_crit_lower_bound"] * (1 - NUMERICS) <= r["v_crit_sim"]
    assert r["v_crit_sim"] <= r["v_crit_estimate"] * (1 + NUMERICS)
    assert r["ratio"] == pytest.approx(1.0, abs=0.03 + NUMERICS)


@pytest.mark.parametrize("gamma", GAMMAS)
def test_wet_contact_restitution(rows, gamma):
    r = rows[gamma, WATER]
    # The default liquid.contact_lubrication "off": no lubrication while the spheres overlap, so
    # e_wet is the dry 0.9 up to the capillary pull's effect on the Tsuji damping (measured
    # -3e-4 and -7e-4); with "floored" lubrication at the floor acts through the contact: e_wet
    # below the dry 0.9 (here by ~1 %).
    assert r["contact_lubrication"] == "off"
    assert r["e_wet_ode"] == pytest.approx(0.9, abs=1e-3) and r["e_wet_ode"] < 0.9
    floored = wc.pair_scene(r["v_crit_sim_lo"], gamma, WATER, contact_lubrication="floored")
    e_floored = wc.contact_restitution(r["v_crit_sim_lo"], Material.from_scene(floored),
                                       Liquid.from_scene(floored))
    assert e_floored < 0.9 - 0.005
    # The kernel's contact phase (about 70 steps per contact) against the ODE of its laws: the
    # dry velocity-Verlet restitution error at dt_safety 0.2 is at most 0.11 % (verify accuracy,
    # a 1 m/s wall bounce), lubrication adds its lag, first order in c_n(S_o) dt / m* = 4e-4,
    # and the exit speed is interpolated to h = 0 between two steps: 0.2 %.
    assert r["e_contact_sim"] == pytest.approx(r["e_wet_ode"], rel=2e-3)


def test_contact_restitution_dry_limit_is_tsuji():
    # With no capillary pull and no lubrication the wet-contact ODE is the Tsuji contact whose
    # damping was calibrated to e = 0.9 (materials.damping_from_restitution, xtol 1e-12): the two
    # integrations agree to their tolerances (1e-6).
    scene = wc.pair_scene(0.1, 1e-12, 1e-12)
    e = wc.contact_restitution(0.1, Material.from_scene(scene), Liquid.from_scene(scene))
    assert e == pytest.approx(0.9, abs=1e-6)


def test_critical_speed_grows_with_surface_tension(rows):
    scale = math.sqrt(GAMMAS[1] / GAMMAS[0])
    water = rows[GAMMAS[1], WATER]["v_crit_sim"] / rows[GAMMAS[0], WATER]["v_crit_sim"]
    # With water's viscous work the speed grows with gamma, but slower than sqrt(gamma).
    assert 1.2 < water < scale * (1 - 0.05)
    # Capillary dominated: 1/2 m* (e v)^2 = W_cap ~ gamma, so v_crit ~ sqrt(gamma). Allowance: the
    # two bisections' 0.25 % each, the viscous shares (0.5 % and 0.3 % of the energy, <= 0.3 % in
    # speed) and e_wet's change with speed (0.03 %): 1 %.
    thin = rows[GAMMAS[1], THIN]["v_crit_sim"] / rows[GAMMAS[0], THIN]["v_crit_sim"]
    assert thin == pytest.approx(scale, rel=0.01)


def test_sticks_below_and_separates_above(rows):
    gamma = GAMMAS[1]
    r = rows[gamma, WATER]
    below = wc.collide(wc.pair_scene(0.97 * r["v_crit_sim_lo"], gamma, WATER), follow=0.02)
    assert below["outcome"] == "stuck"
    # Followed 20 ms after it turned round (it comes to rest in about 10 ms): still bridged,
    # never beyond h_c, at rest.
    assert below["bridged_end"] and below["ruptures"] == 0
    assert below["h_max_follow_over_hc"] < 1.0
    assert below["v_rel_end"] < 1e-6 * below["speed"]
    # At rest the Hertz force balances the capillary pull at contact: overlap (F_c(0) / k_n)^(2/3),
    # k_n = 4/3 E* sqrt(R/2). The residual oscillation after 20 ms is far below 1e-3 of it.
    scene = wc.pair_scene(1.0, gamma, WATER)
    m, q = Material.from_scene(scene), Liquid.from_scene(scene)
    k_n = 4.0 / 3.0 * m.pair_constants()[0] * math.sqrt(0.5 * m.radius)
    f_c0 = capillary_force(0.0, m.radius, gamma, q.bridge_volume, q.contact_angle)
    assert -below["h_end"] == pytest.approx((f_c0 / k_n) ** (2.0 / 3.0), rel=1e-3)
    above = wc.collide(wc.pair_scene(1.03 * r["v_crit_sim_hi"], gamma, WATER))
    assert above["outcome"] == "separated"


def test_viscous_collision_converges_with_time_step():
    # At mu = 0.1 Pa s lubrication at the floor gives c_n(S_o) dt / m* = 0.037 per step at the auto
    # dt: velocity Verlet evaluates the damper with the half-step velocity, an error first order in
    # dt that over-damps (per step 1 - beta instead of exp(-beta)), so v_crit comes out high:
    # measured +3.2 % at dt_safety 0.2 and +0.9 % at 0.05. First order predicts a
    # factor 4 between them; 2.5 leaves room for the higher-order remainder and the bisections'
    # 0.1 % (rtol 2e-3). The limit is the laws' value.
    # contact_lubrication "floored", whose damper in contact this is about: with "off" there is
    # no damper in contact, the errors are smaller and not first order in it (measured +0.44 % at
    # dt_safety 0.2, +0.26 % at 0.05: the jumps at formation and exit dominate).
    gamma, mu, mode = GAMMAS[1], 0.1, "floored"
    laws = wc.critical_speed_estimate(wc.pair_scene(1.0, gamma, mu, contact_lubrication=mode))["laws"]
    err = {d: wc.simulated_critical_speed(gamma, mu, laws, 2e-3, dt_safety=d, contact_lubrication=mode)
           ["speed"] / laws - 1 for d in (0.2, 0.05)}
    assert 0.0 < err[0.05] < err[0.2] / 2.5
    assert err[0.05] < 0.015


def test_study_writes_tables(tmp_path):
    parser = argparse.ArgumentParser()
    wc.add_arguments(parser)
    args = parser.parse_args(
        ["--quick", "--surface-tensions", "0.07", "--rtol", "0.05", "--out", str(tmp_path)])
    assert wc.main(args) == 0
    table = pd.read_csv(tmp_path / "wet_collision.csv")
    assert set(wc.COLUMNS) <= set(table.columns)
    assert list(table["viscosity"]) == [WATER]
    # a 5 % bisection: the midpoint within 2.5 % of v_crit, which lies within 1 % of the estimate
    assert table["ratio"].iloc[0] == pytest.approx(1.0, abs=0.035)
    assert "| gamma (N/m) | mu (Pa s) |" in (tmp_path / "wet_collision.md").read_text()
