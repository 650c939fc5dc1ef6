"""Softening's bias on a wet contact (issue 13 item 4, PHYSICS.md 5 softening warning): the
simulated critical speed and wet restitution at E x 1e-3 against full stiffness, water at 0.07 N/m
(fluidsweep.verify.wet_collision.softening), with the thesis' lubrication in contact
(liquid.contact_lubrication "floored") and with the default "off"."""

import math

import pytest

from fluidsweep.materials import Liquid, Material
from fluidsweep.physics.bridges import capillary_force, lubrication_normal_coefficient
from fluidsweep.verify import wet_collision as wc

WATER = 1e-3
GAMMA = 0.07


@pytest.fixture(scope="module")
def table():
    rows = wc.softening([GAMMA], [1.0, 1e-3], WATER, rtol=5e-3, modes=("floored", "off"))
    return {(r["contact_lubrication"], r["stiffness_scale"]): r for r in rows}


def ode_restitution(r):
    scene = wc.pair_scene(r["v_crit_sim_lo"], GAMMA, WATER, r["stiffness_scale"],
                          contact_lubrication=r["contact_lubrication"])
    return wc.contact_restitution(r["v_crit_sim_lo"], Material.from_scene(scene), Liquid.from_scene(scene))


@pytest.mark.parametrize("scale", [1.0, 1e-3])
def test_floored_simulated_restitution_follows_the_laws_at_each_stiffness(table, scale):
    # the engine against the ODE of the same laws at the same stiffness and at the speed of the
    # run it comes from (the highest stuck one, v_crit_sim_lo; e_wet depends on the speed): 2e-3,
    # as in tests/verification/test_wet_collision.py (dry Verlet error, lubrication lag, exit interpolation)
    r = table["floored", scale]
    assert r["e_contact_sim"] == pytest.approx(ode_restitution(r), rel=2e-3)
    assert table["floored", 1.0]["v_crit_error"] == 0.0 and table["floored", 1.0]["e_wet_error"] == 0.0


def test_floored_softening_bias_is_the_laws_not_the_integration(table):
    full, soft = table["floored", 1.0], table["floored", 1e-3]
    # the simulated restitution error is the ODE's (the floored lubrication acting over a contact
    # E^-0.4 longer), within the two 2e-3 allowances above
    assert soft["e_wet_error"] == pytest.approx(soft["e_wet_ode"] / full["e_wet_ode"] - 1, abs=4e-3)
    # and it is large: 15 % lower e_wet, 17 % higher critical speed (0.131 against 0.112 m/s);
    # the bound is the 5 % at which a fix is needed
    assert soft["e_wet_error"] < -0.05 and soft["v_crit_error"] > 0.05
    assert soft["dt_s"] > 10 * full["dt_s"]  # what softening buys


def test_off_simulated_restitution_follows_the_laws_at_each_stiffness(table):
    # "off" has two jumps that the step samples once: the bridge's switch-on at formation (F_c(0))
    # and the damper's at exit (c_n(S_o) v_1); each shifts the exit speed by at most half a step
    # of it, dt F / (2 m*), on top of the 2e-3 of the floored case. Measured: -0.2 % at E x 1,
    # -0.28 % at E x 1e-3 against a bound of 0.77 % there.
    for scale in (1.0, 1e-3):
        r = table["off", scale]
        scene = wc.pair_scene(r["v_crit_sim_lo"], GAMMA, WATER, scale)
        m, q = Material.from_scene(scene), Liquid.from_scene(scene)
        m_star, v = 0.5 * m.mass, r["v_crit_sim_lo"]
        f_c0 = capillary_force(0.0, m.radius, GAMMA, q.bridge_volume, q.contact_angle)
        c_n = lubrication_normal_coefficient(0.0, m.radius, WATER, q.min_separation)
        jumps = 0.5 * r["dt_s"] / m_star * (f_c0 / v + c_n * r["e_contact_sim"])
        assert r["e_contact_sim"] == pytest.approx(ode_restitution(r), rel=2e-3 + jumps), scale


def test_off_brings_the_critical_speed_within_five_percent(table):
    # the rule for making a fix the default: the critical speed within 5 % at E x 1e-3
    # (measured +1.3 %; floored +17.5 %), against full stiffness of "off" and of "floored" (today's
    # laws unsoftened: -0.9 % apart at full stiffness, the contact lubrication's share there)
    soft, full, floored = table["off", 1e-3], table["off", 1.0], table["floored", 1.0]
    assert abs(soft["v_crit_error"]) < 0.05 and abs(soft["v_crit_error_floored"]) < 0.05
    assert abs(full["v_crit_sim"] / floored["v_crit_sim"] - 1) < 0.02
    assert abs(soft["e_wet_error"]) < 0.05
    assert math.isclose(soft["cost_per_simulated_s"], table["floored", 1e-3]["cost_per_simulated_s"])
