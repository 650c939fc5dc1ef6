"""Drag laws against their closed forms: Stokes, Ergun's pressure drop, the switch and the blend."""

import math

import pytest

from fluidsweep.physics import drag

D = 1e-3  # particle diameter, m
RHO, MU = 1.2, 1.8e-5  # air


def test_wen_yu_of_a_lone_particle_at_low_re_is_stokes():
    # eps = 1, Re = 1e-4: Stokes' F = 3 pi mu d slip; the Schiller-Naumann correction 0.15 Re^0.687
    # is 2.6e-4 there, so 1e-3 is the tolerance that law allows.
    slip = 1e-4 * MU / (RHO * D)
    k = drag.particle_drag_coefficient(1.0, slip, D / 2, RHO, MU, 0)
    assert k == pytest.approx(3 * math.pi * MU * D, rel=1e-3)


def test_wen_yu_has_no_singularity_at_zero_slip():
    # C_d slip -> 24 mu / (d rho eps) as slip -> 0: the coefficient tends to the Stokes value
    k0 = drag.particle_drag_coefficient(1.0, 0.0, D / 2, RHO, MU, 0)
    assert k0 == pytest.approx(3 * math.pi * MU * D, rel=1e-12)


@pytest.mark.parametrize("eps", [0.4, 0.45, 0.6])
@pytest.mark.parametrize("superficial", [0.05, 0.5, 2.0])
def test_ergun_in_model_a_gives_ergun_pressure_drop(eps, superficial):
    # model A: eps dp/dy = -beta (u - v) with interstitial u = U / eps, so dp/dy = beta U / eps^2,
    # which must be Ergun's 150 mu (1-eps)^2 U / (eps^3 d^2) + 1.75 rho (1-eps) U^2 / (eps^3 d)
    b = drag.beta(eps, superficial / eps, D, RHO, MU, 0)
    ergun = (150 * MU * (1 - eps) ** 2 * superficial / (eps**3 * D**2)
             + 1.75 * RHO * (1 - eps) * superficial**2 / (eps**3 * D))
    assert b * superficial / eps**2 == pytest.approx(ergun, rel=1e-12)


def test_wen_yu_drag_coefficient_at_and_above_re_1000():
    assert drag.wen_yu_drag_coefficient(999.999) == pytest.approx(24 / 999.999 * (1 + 0.15 * 999.999**0.687))
    assert drag.wen_yu_drag_coefficient(1000.0) == 0.44
    assert drag.wen_yu_drag_coefficient(5e4) == 0.44


def test_gidaspow_switches_at_0_8_and_the_blend_is_continuous():
    slip = 1.0
    below = drag.beta(0.8 - 1e-9, slip, D, RHO, MU, 0)
    above = drag.beta(0.8, slip, D, RHO, MU, 0)
    assert above == pytest.approx((1 - 0.8) * drag.wen_yu_over_solid(0.8, slip, D, RHO, MU), rel=1e-12)
    assert below == pytest.approx((1 - 0.8) * drag.ergun_over_solid(0.8, slip, D, RHO, MU), rel=1e-6)
    assert abs(above / below - 1) > 0.1  # the known jump of the thesis' switch
    step = 1e-7  # the blend changes by O(step) across the switch
    lo, hi = (drag.beta(0.8 + s, slip, D, RHO, MU, 1) for s in (-step, step))
    assert abs(hi / lo - 1) < 1e-3
    mid = drag.beta(0.8, slip, D, RHO, MU, 1)
    assert mid == pytest.approx(0.5 * (above + below), rel=1e-6)
    # far from the switch the blend is the law of that side to 1 % (arctan's tail 1/(pi 262.5 0.2))
    for eps in (0.4, 0.99):
        blend, switch = (drag.beta(eps, slip, D, RHO, MU, law) for law in (1, 0))
        assert blend == pytest.approx(switch, rel=1e-2)


def test_particle_coefficient_is_volume_times_beta_over_solid_fraction():
    eps, slip = 0.55, 0.3
    k = drag.particle_drag_coefficient(eps, slip, D / 2, RHO, MU, 0)
    assert k == pytest.approx(math.pi * D**3 / 6 * drag.beta(eps, slip, D, RHO, MU, 0) / (1 - eps), rel=1e-12)
