"""liquid.contact_lubrication (issue 13 item 4): the lubrication of a bridged pair while the spheres
overlap. The wet pair kernel's force on one pair against the laws written out here (PHYSICS.md 5:
c_n = 3 pi mu R^2 / max(h, S_o), c_t = (8/15 ln(R / (2 max(h, S_o))) + 0.9588) 6 pi mu R for equal
spheres), and a collision's energy balance."""

import math

import numpy as np
import pytest

from fluidsweep import Scene, SceneError
from fluidsweep.dem.forces import pair_forces_wet
from fluidsweep.materials import Liquid, Material
from fluidsweep.physics.bridges import contact_lubrication_factor
from fluidsweep.verify import wet_collision as wc

R, MU, S_O, GAMMA = 5e-4, 1e-3, 1e-6, 0.07


def scene(mode=None, scale=1.0, **particles):
    liquid = {"surface_tension": GAMMA, "viscosity": MU}
    if mode is not None:
        liquid["contact_lubrication"] = mode
    return Scene.from_dict({
        "domain": {"width": 0.01, "height": 0.01, "thickness": 2 * R, "gravity": 0.0},
        "particles": {"radius": R, "positions": [[0.004, 0.005, R], [0.006, 0.005, R]], **particles},
        "liquid": liquid, "numerics": {"stiffness_scale": scale}, "run": {"duration": 0.0}})


def kernel_force(sc, h, vn, vt=0.0):
    """Force along x and y on sphere 0 of a bridged pair at separation h, sphere 0 at rest, sphere 1
    moving at (vn, vt) (vn > 0: separating, n from 1 to 0 is -x), no rotation."""
    m, q = Material.from_scene(sc), Liquid.from_scene(sc)
    x = np.array([[0.0, 0.0, 0.0], [2 * R + h, 0.0, 0.0]])
    v = np.array([[0.0, 0.0, 0.0], [vn, vt, 0.0]])
    zeros = np.zeros((2, 3))
    hist = np.zeros((1, 4))
    hist[0, 3] = 1.0  # bridged before this step
    f, tq = zeros.copy(), zeros.copy()
    pair_forces_wet(x, v, zeros.copy(), np.full(2, R), np.full(2, m.mass), np.array([[0, 1]], np.int32), hist,
                    f, tq, m.contact_params(), q.bridge_params(), None, 1e-9, 2)
    return f[0, 0], f[0, 1]


def lubrication(sc, h, vn):
    """The viscous part of the normal force: the force with viscosity minus the same without."""
    dry = Scene.from_dict({**sc.to_dict(), "liquid": {**sc.to_dict()["liquid"], "viscosity": 1e-12}})
    return kernel_force(sc, h, vn)[0] - kernel_force(dry, h, vn)[0]


def test_scene_key_default_and_choices():
    assert scene()["liquid"]["contact_lubrication"] == "off"
    with pytest.raises(SceneError, match="contact_lubrication"):
        scene("none")
    assert contact_lubrication_factor("floored", 1e-3) == 1.0
    assert contact_lubrication_factor("off", 1e-3) == 0.0
    assert contact_lubrication_factor("scaled", 1e-3) == pytest.approx(1e-3**0.4, rel=1e-15)
    factor = Liquid.from_scene(scene("scaled", 1e-3)).bridge_params().contact_lubrication
    assert factor == pytest.approx(10 ** -1.2)


@pytest.mark.parametrize("mode, factor", [("off", 0.0), ("floored", 1.0), ("scaled", 1e-3**0.4)])
def test_overlap_gets_the_factor_and_the_gap_the_floored_law(mode, factor):
    sc = scene(mode, 1e-3)
    vn = -0.05  # approaching; the kernel damps the end-of-step velocity: c / (1 + c dt / (2 m*))
    m_star = 0.5 * Material.from_scene(sc).mass
    c_floor = 3 * math.pi * MU * R**2 / S_O  # eq 2-18 at h_eff = S_o, equal spheres (R the radius)

    def damper(c):
        return c / (1 + 0.5 * c * 1e-9 / m_star)

    # n points from 1 to 0, i.e. -x; the force along n on 0 is -f_x; the damper gives -c vn along n
    for h in (-1e-7, -1e-9):  # overlapping: the factor times the floored law
        assert -lubrication(sc, h, vn) == pytest.approx(-damper(factor * c_floor) * vn, rel=1e-6, abs=1e-15)
    for h in (0.0, 0.5 * S_O, S_O):  # touching or in the gap below S_o: the floored law, any mode
        assert -lubrication(sc, h, vn) == pytest.approx(-damper(c_floor) * vn, rel=1e-6)
    h = 4 * S_O
    assert -lubrication(sc, h, vn) == pytest.approx(-damper(c_floor / 4) * vn, rel=1e-6)
    # tangential: sphere 1 sliding at vt along y, sphere 0 feels c_t vt along +y (it is dragged)
    c_t = (8 / 15 * math.log(R / (2 * S_O)) + 0.9588) * 6 * math.pi * MU * R
    dry = Scene.from_dict({**sc.to_dict(), "liquid": {**sc.to_dict()["liquid"], "viscosity": 1e-12}})
    for h, expected in ((0.5 * S_O, c_t), (-1e-10, factor * c_t)):
        # in overlap the Mindlin spring and its damping act too: the liquid's part is the difference
        ft = kernel_force(sc, h, 0.0, 0.01)[1] - kernel_force(dry, h, 0.0, 0.01)[1]
        assert ft == pytest.approx(expected * 0.01, rel=1e-6, abs=1e-15)


def elastic_collision(mode, scale, speed=0.2):
    sc = wc.pair_scene(speed, GAMMA, MU, scale, contact_lubrication=mode)
    sc = Scene.from_dict({**sc.to_dict(), "particles": {**sc.to_dict()["particles"], "restitution": 1.0}})
    return sc, wc.collide(sc)


@pytest.mark.parametrize("scale", [1.0, 1e-3])
def test_elastic_contact_conserves_energy_without_contact_lubrication(scale):
    """Elastic spheres (e = 1: no contact damping) at 0.2 m/s, bridged from contact. With "off" the
    contact phase (formation to exit at h = 0) has only Hertz and the constant pull F_c(0), both
    conservative over a path from h = 0 back to h = 0: the exit speed equals the approach speed up to
    the two jumps the step samples once (F_c(0) at formation, c_n(S_o) v at exit: each at most half a
    step of itself, dt F / (2 m*)), and the ODE of the laws gives e = 1 (measured 1 - e = 2.4e-4 at
    E x 1, 1.7e-3 at E x 1e-3). With "floored" the contact loses what the ODE says: 1 - e = 0.8 % at
    E x 1, 12.9 % at E x 1e-3 (the floored damper acting over a contact E^-0.4 longer), within the
    same step allowance plus 2e-3."""
    sc, off = elastic_collision("off", scale)
    m, q = Material.from_scene(sc), Liquid.from_scene(sc)
    assert q.contact_lubrication == 0.0
    assert wc.contact_restitution(0.2, m, q) == pytest.approx(1.0, abs=1e-8)
    m_star, dt = 0.5 * m.mass, off["dt_s"]
    f_c0 = math.pi * R * GAMMA * (math.exp(-0.019 * math.log(1e-3) + 0.48) + 0.0042 * math.log(1e-3) + 0.078)
    c_floor = 3 * math.pi * MU * R**2 / S_O
    jumps = 0.5 * dt / m_star * (f_c0 / 0.2 + c_floor)
    assert off["e_contact"] == pytest.approx(1.0, abs=jumps)
    sc_f, floored = elastic_collision("floored", scale)
    e_laws = wc.contact_restitution(0.2, Material.from_scene(sc_f), Liquid.from_scene(sc_f))
    assert e_laws < 1.0 - (5e-3 if scale == 1.0 else 0.1)
    assert floored["e_contact"] == pytest.approx(e_laws, abs=2e-3 + jumps)
