"""Softening's bias on a wet contact (issue 13 item 4, PHYSICS.md 5 softening warning): the
simulated critical speed and wet restitution at E x 1e-3 against full stiffness, water at 0.07 N/m
(fluidsweep.bench.wet_collision.softening)."""

import pytest

from fluidsweep.bench import wet_collision as wc
from fluidsweep.materials import Liquid, Material

WATER = 1e-3


@pytest.fixture(scope="module")
def rows():
    return wc.softening([0.07], [1.0, 1e-3], WATER, rtol=5e-3)


def test_simulated_restitution_follows_the_laws_at_each_stiffness(rows):
    # the engine against the ODE of the same laws at the same stiffness and at the speed of the
    # run it comes from (the highest stuck one, v_crit_sim_lo; e_wet depends on the speed): 2e-3,
    # as in tests/test_wet_collision.py (dry Verlet error, lubrication lag, exit interpolation)
    for r in rows:
        scene = wc.pair_scene(r["v_crit_sim_lo"], 0.07, WATER, r["stiffness_scale"])
        ode = wc.contact_restitution(r["v_crit_sim_lo"], Material.from_scene(scene), Liquid.from_scene(scene))
        assert r["e_contact_sim"] == pytest.approx(ode, rel=2e-3), r["stiffness_scale"]
    full, soft = rows
    assert full["v_crit_error"] == 0.0 and full["e_wet_error"] == 0.0


def test_softening_bias_is_the_laws_not_the_integration(rows):
    full, soft = rows
    # the simulated restitution error is the ODE's (the floored lubrication acting over a contact
    # E^-0.4 longer), within the two 2e-3 allowances above
    assert soft["e_wet_error"] == pytest.approx(soft["e_wet_ode"] / full["e_wet_ode"] - 1, abs=4e-3)
    # and it is large: 15 % lower e_wet, 17 % higher critical speed (0.131 against 0.112 m/s);
    # the bound is the 5 % at which a fix is needed
    assert soft["e_wet_error"] < -0.05 and soft["v_crit_error"] > 0.05
    assert soft["dt_s"] > 10 * full["dt_s"]  # what softening buys
