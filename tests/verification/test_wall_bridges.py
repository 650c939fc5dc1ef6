"""Wall bridges (liquid.wall_bridges, issue 17 item 3; README "Wall bridges").

A wet sphere of 1 mm leaves the floor at an angle, with no gravity: its bridge with the floor
forms at contact, pulls it back with the sphere-plane capillary law, resists with the sphere-plane
lubrication (normal and tangential, with the torque), and ruptures at its rupture distance. Every
step's force and torque on the sphere are the laws' at the kernel's inputs (its position after the
drift and its half-step velocity), to 1e-12. (The laws against the sphere-plane references:
tests/unit/test_bridges.py; with a conserved liquid and on K ranks: test_conserved_liquid.py and
tests/mpi/test_parallel.py.)
"""

import math

import numpy as np
import pytest

from fluidsweep.engine import Simulation
from fluidsweep.physics.bridges import (
    wall_capillary_force,
    wall_lubrication_normal_coefficient,
    wall_lubrication_tangential_coefficient,
    wall_rupture_distance,
)
from fluidsweep.scene import Scene, SceneError

R = 5e-4
T = 2 * R
GAMMA, MU, VHAT, S_O = 0.07, 5e-3, 1e-3, 1e-6


def leaving_sphere(vx, vy, **liquid) -> Simulation:
    """One sphere touching the floor (h = 0) mid-way across a wide planar box, moving off it."""
    scene = Scene.from_dict({
        "name": "wall-bridge",
        "domain": {"width": 0.01, "height": 0.01, "thickness": T, "gravity": 0.0},
        "particles": {"positions": [[0.005, R, 0.5 * T]], "velocities": [[vx, vy, 0.0]]},
        "liquid": {"surface_tension": GAMMA, "viscosity": MU, "bridge_volume": VHAT, "wall_bridges": True,
                   **liquid},
        "numerics": {"stiffness_scale": 1e-3},
        "run": {"duration": 0.01},
    })
    return Simulation(scene)


def expected_force(x, v, w, m, dt):
    """(force, torque) on the sphere from the floor's bridge (n = +y) at centre x, half-step v, w."""
    h = x[1] - R
    n = np.array([0.0, 1.0, 0.0])
    vc = v + np.cross(n, R * w)
    vn = vc @ n
    c_n = wall_lubrication_normal_coefficient(h, R, MU, S_O)
    c_t = wall_lubrication_tangential_coefficient(h, R, MU, S_O)
    lub_t = -c_t * (vc - vn * n)
    f_n = -wall_capillary_force(h, R, GAMMA, VHAT, 0.0) - c_n / (1.0 + 0.5 * c_n * dt / m) * vn
    return f_n * n + lub_t, -R * np.cross(n, lub_t)


def test_a_sphere_leaving_the_floor_feels_the_sphere_plane_laws_until_rupture():
    sim = leaving_sphere(0.05, 0.3)
    s, dt = sim.state, sim.dt
    m = s.mass[0]
    h_c = wall_rupture_distance(R, VHAT, 0.0)
    assert sim.setup.stepping.wall_reach == pytest.approx(sim.setup.stepping.skin + h_c, rel=1e-15)
    assert s.wall_bridge[0, 2, 0] == 1.0  # formed at contact, in the first force computation
    assert s.wall_bridge[0, 2, 1] == pytest.approx(VHAT * (2 * R) ** 3, rel=1e-15)
    bridged_steps = 0
    while s.x[0, 1] - R <= h_c:
        v_half = s.v[0] + (0.5 * dt / m) * s.f[0]
        w_half = s.w[0] + (0.5 * dt / (0.4 * m * R * R)) * s.tq[0]
        sim.advance(1)
        if s.x[0, 1] - R > h_c:
            break
        force, torque = expected_force(s.x[0], v_half, w_half, m, dt)
        np.testing.assert_allclose(s.f[0], force, rtol=0, atol=1e-12 * np.linalg.norm(force))
        np.testing.assert_allclose(s.tq[0], torque, rtol=0, atol=1e-12 * np.linalg.norm(torque) + 1e-30)
        bridged_steps += 1
        assert s.wall_bridge[0, 2, 0] == 1.0
    assert bridged_steps > 50
    assert abs(s.tq[0, 2]) == 0.0 and not s.f[0].any()  # ruptured: no force at all
    assert not s.wall_bridge.any()
    c = sim.counts()
    assert (c.wall_bridges_formed, c.wall_bridges_ruptured) == (1, 1)
    assert c.bridges_formed == 0  # no pair
    assert s.v[0, 1] > 0 and s.v[0, 1] < 0.3  # slowed by the pull and the lubrication


def test_a_slow_sphere_is_held_by_its_wall_bridge():
    """At 1 cm/s (6.8e-11 J of kinetic energy) the bridge's pull, 4 pi R gamma = 4.4e-4 N at
    contact, decaying over h_c = 94 um, brings the sphere back: it never ruptures."""
    sim = leaving_sphere(0.0, 0.01)
    sim.advance(3000)
    assert sim.state.wall_bridge[0, 2, 0] == 1.0
    assert sim.state.x[0, 1] - R < wall_rupture_distance(R, VHAT, 0.0)
    assert sim.counts().wall_bridges_ruptured == 0


def test_without_the_key_the_walls_hold_no_bridge():
    sim = leaving_sphere(0.0, 0.01, wall_bridges=False)
    sim.advance(3000)
    assert sim.state.wall_bridge.shape == (1, 6, 0)
    assert sim.state.x[0, 1] - R > 2.9e-5  # it flies off at its speed (3000 steps of dt)
    assert "wall_bridges" not in sim.scene.effects


def test_wall_bridges_need_a_liquid():
    with pytest.raises(SceneError, match=r"liquid.wall_bridges = true needs a liquid"):
        Scene.from_toml("test-bed", {"liquid.wall_bridges": True})
    assert "wall_bridges" in Scene.from_toml("test-bed", {"liquid.wall_bridges": True,
                                                          "liquid.surface_tension": 0.07}).effects


def test_a_conserved_wall_bridge_takes_half_the_particles_liquid_and_gives_it_back():
    """With a conserved liquid the floor's bridge is the film on the hemisphere facing it: half
    the sphere's liquid (below the cap bridge_volume (2 R)^3 here); at rupture it all comes back."""
    content = 1e-3  # 4.2e-3 R^3 of liquid: half of it is below the cap 8e-3 R^3
    sim = leaving_sphere(0.05, 0.3, conserve=True, content=content)
    s = sim.state
    liquid0 = content * 4.0 / 3.0 * math.pi * R**3
    assert s.wall_bridge[0, 2, 1] == 0.5 * liquid0 and s.liquid[0] == 0.5 * liquid0
    while s.wall_bridge[0, 2, 0]:
        sim.advance(1)
    assert s.liquid[0] == liquid0  # 0.5 l + 0.5 l, exactly
