"""The conserved liquid (liquid.conserve, issue 17 item 2; README "Conserved liquid").

A wet pour: 220 spheres of 1 mm thrown about a small planar box at 0.8 m/s under gravity, each
carrying 0.5 % of its volume in liquid, form and rupture some 1700 bridges each way in 0.03 s
(with liquid.wall_bridges also 150 with the walls). The liquid in the particles plus the bridges
stays what it was; per particle it moves with the bridges; the run resumes bit for bit; a liquid
that no particle carries forms no bridge and gives the dry run's bits. (K ranks against one:
tests/mpi/test_parallel.py.) Where the bridges formed at once on one sphere claim more than all of
its liquid (a small sphere pinched between large ones, conftest `Pinched`) its liquid is floored at
0 and the excess counted as the run's deficit; the equal spheres of the pour and a polydisperse bed
of radii 0.4 to 0.6 mm wetted at once have none.
"""

import math

import h5py
import numpy as np
import pandas as pd
import pytest

from fluidsweep import Scene, run
from fluidsweep.dem.state import DemState
from fluidsweep.engine import Simulation
from fluidsweep.io.checkpoint import read_checkpoint

R = 5e-4
T = 2 * R
CONTENT = 0.005


def pour_scene(content=CONTENT, liquid=True, duration=0.03, n=220, speed=0.8, walls=False) -> Scene:
    """n spheres on a loose planar grid with random velocities in a 20 x 30 mm box."""
    rng = np.random.default_rng(1)
    nx = int((0.02 - 4 * R) / (2.6 * R))
    row, col = np.divmod(np.arange(n), nx)
    pos = np.stack([2 * R + (col + 0.5) * 2.6 * R, 2 * R + (row + 0.5) * 2.6 * R, np.full(n, 0.5 * T)], 1)
    angle = rng.uniform(0, 2 * math.pi, n)
    vel = np.stack([speed * np.cos(angle), speed * np.sin(angle), np.zeros(n)], 1)
    data = {
        "name": "wet-pour",
        "domain": {"width": 0.02, "height": 0.03, "thickness": T},
        "particles": {"positions": pos.tolist(), "velocities": vel.tolist()},
        "numerics": {"stiffness_scale": 1e-3},
        "run": {"duration": duration, "output_interval": duration / 10},
    }
    if liquid:
        data["liquid"] = {"surface_tension": 0.02, "conserve": True, "content": content,
                          "wall_bridges": walls}
    return Scene.from_dict(data)


@pytest.fixture(scope="module", params=[False, True], ids=["pairs", "walls"])
def pour(tmp_path_factory, request):
    scene = pour_scene(walls=request.param)
    result = run(scene, tmp_path_factory.mktemp("pour") / "run", quiet=True)
    assert result.summary["status"] == "ok"
    return scene, result


def test_the_liquid_is_conserved_over_thousands_of_bridges(pour):
    """The total at every output and at the end is the initial N c (4/3) pi R^3 to 1e-12 of it.
    The bound: each step adds each particle's draws and returns in one sum, a round-off of a few
    ulp of the liquid it moves; over some 3000 events and 15000 steps that stays below 1e-14
    (measured 1e-15), so 1e-12 leaves a margin and still fails at any lost or doubled bridge
    (one bridge holds about 1e-2 of the total). The liquid moves: the particles end with different
    amounts, none negative, and every bridge holds at most liquid.bridge_volume R^3."""
    scene, result = pour
    s = result.summary
    assert s["bridges_formed"] > 1500 and s["bridges_ruptured"] > 1500
    walls = scene["liquid"]["wall_bridges"]
    assert (s.get("wall_bridges_formed", 0) > 100 and s["wall_bridges_ruptured"] > 100) == walls
    n = scene["particles"]["count"]
    initial = n * CONTENT * 4.0 / 3.0 * math.pi * R**3
    totals = result.timeseries["liquid_volume_total"].to_numpy()
    assert len(totals) >= 11
    np.testing.assert_allclose(totals, initial, rtol=1e-12, atol=0)
    assert s["liquid_volume_total"] == pytest.approx(initial, rel=1e-12, abs=0)
    assert s["liquid_deficit_m3"] == 0.0 and (result.timeseries["liquid_deficit_m3"] == 0.0).all()
    assert "warnings" not in s
    state, _ = read_checkpoint(result.path / "checkpoint.h5")
    bridged = state.hist[:, 3] != 0.0
    assert s["n_bridges_final"] == bridged.sum() > 20
    in_walls = state.wall_bridge[:, :, 1].ravel() if walls else []
    held = math.fsum(state.liquid) + math.fsum(state.hist[:, 4]) + math.fsum(in_walls)
    assert held == s["liquid_volume_total"]
    if walls:  # a wall bridge holds at most bridge_volume (2 R)^3
        assert s["n_wall_bridges_final"] == np.count_nonzero(state.wall_bridge[:, :, 0]) > 5
        assert 0 < max(in_walls) <= 1e-3 * (2 * R) ** 3 * (1 + 1e-12)
    assert (state.liquid >= 0).all() and np.ptp(state.liquid) > 0.1 * initial / n
    volumes = state.hist[bridged, 4]
    assert (volumes > 0).all() and volumes.max() <= 1e-3 * R**3 * (1 + 1e-12)
    assert (state.hist[~bridged, 4:] == 0).all()
    with h5py.File(result.path / "snapshots.h5", "r") as h5:
        liquid = h5["particles/liquid"][...]
        assert liquid.shape[0] >= 11 and liquid.shape[1] == n
        np.testing.assert_array_equal(liquid[-1], state.liquid)  # the state is in id order
        np.testing.assert_allclose(liquid[0], CONTENT * 4.0 / 3.0 * math.pi * R**3, rtol=1e-15)


def test_a_resumed_run_repeats_the_uninterrupted_one_bit_for_bit(pour, tmp_path):
    """Stopped at half time (its checkpoint: the liquid and each bridge's volume and constants)
    and resumed: the same state, bridges and time series, bit for bit."""
    scene, full = pour
    out = tmp_path / "resumed"
    stopped = run(scene, out, quiet=True, until=0.015)
    assert stopped.summary["status"] == "stopped"
    resumed = run(None, out, resume=True, quiet=True)
    assert resumed.summary["status"] == "ok"
    a, _ = read_checkpoint(full.path / "checkpoint.h5")
    b, _ = read_checkpoint(out / "checkpoint.h5")
    for name, array in a.arrays().items():
        if name != "x_build":  # the resume's extra list build; it never enters a force
            np.testing.assert_array_equal(array, b.arrays()[name], err_msg=name)
    pd.testing.assert_frame_equal(resumed.timeseries, full.timeseries, check_exact=True)
    for key in ("bridges_formed", "bridges_ruptured", "liquid_volume_total", "liquid_deficit_m3",
                "wall_bridges_formed", "wall_bridges_ruptured"):
        assert resumed.summary.get(key) == full.summary.get(key), key


def test_particles_without_liquid_form_no_bridge(tmp_path):
    """liquid.content = 0: no bridge ever forms (a warning says so), and the particles move as in
    the dry scene, bit for bit (every contact the dry contact)."""
    dry = run(pour_scene(liquid=False, duration=0.01), tmp_path / "dry", quiet=True)
    none = run(pour_scene(content=0.0, duration=0.01), tmp_path / "none", quiet=True)
    s = none.summary
    assert s["bridges_formed"] == 0 and s["n_bridges_final"] == 0 and s["liquid_volume_total"] == 0.0
    assert any("no bridge forms" in w for w in s["scene_warnings"])
    assert s["dem_dt"] == dry.summary["dem_dt"]
    assert s["n_contacts_final"] == dry.summary["n_contacts_final"] > 0
    a, _ = read_checkpoint(dry.path / "checkpoint.h5")
    b, _ = read_checkpoint(none.path / "checkpoint.h5")
    for name in ("x", "v", "w", "f", "tq", "wall_hist"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_liquid_added_at_the_gas_start_is_drawn_then(tmp_path):
    """liquid.added_at = "gas" with a conserved liquid and wall bridges: the pour falls dry (no
    bridge, every particle's liquid untouched) for 20 ms, then the pairs within S_o of contact and the
    particles on the floor draw their bridges from it at the gas start; the total is kept."""
    scene = Scene.from_toml("test-bed", {
        "liquid.surface_tension": 0.02, "liquid.added_at": "gas", "liquid.conserve": True,
        "liquid.content": CONTENT, "liquid.wall_bridges": True, "run.settle_time": 0.02,
        "run.duration": 0.002, "run.output_interval": 0.002})
    result = run(scene, tmp_path / "run", quiet=True)
    ts, s = result.timeseries, result.summary
    settle = ts["step"] < round(0.02 / s["dem_dt"])  # the gas start's output has its bridges
    assert (ts.loc[settle, "n_bridges"] == 0).all() and (ts.loc[settle, "n_wall_bridges"] == 0).all()
    assert ts["n_bridges"].iloc[-1] > 20 and s["n_wall_bridges_final"] > 3
    initial = scene["particles"]["count"] * CONTENT * 4.0 / 3.0 * math.pi * R**3
    np.testing.assert_allclose(ts["liquid_volume_total"], initial, rtol=1e-12, atol=0)
    assert (ts["liquid_deficit_m3"] == 0.0).all()
    state, _ = read_checkpoint(result.path / "checkpoint.h5")
    assert state.liquid.min() < 0.9 * initial / scene["particles"]["count"]  # drawn from


def test_a_new_state_from_elsewhere_gets_the_scenes_liquid_and_wall_columns():
    """A state made without the scene (`DemState.new`, as the benches make theirs) is given each
    particle's liquid.content and the wall bridges' columns when a stepper takes it at step 0."""
    scene = pour_scene(walls=True, duration=0.001)
    x = np.asarray(scene["particles"]["positions"])
    sim = Simulation(scene, DemState.new(x, np.zeros_like(x), R, 2600.0))
    assert sim.state.wall_bridge.shape == (len(x), 6, 7)
    np.testing.assert_allclose(sim.state.liquid, CONTENT * 4.0 / 3.0 * math.pi * R**3, rtol=1e-15)
    dry = Simulation(pour_scene(liquid=False, duration=0.001), sim.state)  # and back
    assert dry.state.wall_bridge.shape == (len(x), 6, 0)


def test_an_overdrawn_sphere_is_floored_at_zero_and_the_run_reports_the_deficit(pinched, tmp_path):
    """The pinched sphere (r = 0.05 mm) bridged to its eight neighbours in the first step: they
    claim pinched.claim = 1.097 of its liquid L = c (4/3) pi r^3, so it keeps 0 and the run's
    liquid_deficit_m3 is L (claim - 1) (1e-12: the draws' round-off, 1e-16 of L, over 0.097 L)
    from the first row on, in the summary and every row; a warning says so once, naming the one
    particle and the fix; the liquid in the particles plus the bridges is the initial plus the
    deficit (1e-12, as for the pour) and no particle's is negative."""
    content = 0.005
    scene = Scene.from_dict({"name": "pinched", **pinched.scene_data(content=content)})
    result = run(scene, tmp_path / "run", quiet=True)
    s, ts = result.summary, result.timeseries
    r = 5e-5
    liquid = content * 4.0 / 3.0 * math.pi * r**3
    deficit = liquid * (pinched.claim - 1.0)
    assert s["status"] == "ok" and s["bridges_formed"] == 14 and len(ts) >= 3
    assert s["liquid_deficit_m3"] == pytest.approx(deficit, rel=1e-12)
    assert (ts["liquid_deficit_m3"] == s["liquid_deficit_m3"]).all()
    initial = liquid * (7 + 2 * pinched.big**3)  # the seven small spheres and the two big
    np.testing.assert_allclose(ts["liquid_volume_total"], initial + deficit, rtol=1e-12, atol=0)
    assert len(s["warnings"]) == 1
    assert "1 particle(s)" in s["warnings"][0] and "smaller radius ratio" in s["warnings"][0]
    state, _ = read_checkpoint(result.path / "checkpoint.h5")
    assert state.liquid[0] == 0.0 and (state.liquid >= 0).all()
    assert state.liquid_deficit[0] == s["liquid_deficit_m3"] and not state.liquid_deficit[1:].any()


def test_a_polydisperse_bed_wetted_at_once_has_no_deficit(tmp_path):
    """Radii uniform in 0.4 to 0.6 mm (the bench's range) in a 3 mm box: 60 spheres settle dry for
    40 ms, then (liquid.added_at = "gas") every pair within S_o of contact and every sphere on a
    wall bridges in one step, the worst case for the overdraw. The claims on each sphere, its
    bridges' film-cap shares summed from the positions of that step (the snapshot), stay below 1
    (measured: at most 0.45; 0.52 to 0.58 in settled beds of 300 and 1000 spheres), so the run's
    deficit is exactly 0 and the liquid is conserved (1e-12, as for the pour)."""
    from fluidsweep.physics.bridges import film_share

    settle = 0.04
    scene = Scene.from_dict({
        "name": "poly-bed",
        "domain": {"width": 0.01, "height": 0.012, "thickness": 0.003},
        "particles": {"count": 60, "radius": 5e-4, "restitution": 0.1,
                      "radius_distribution": {"kind": "uniform", "min": 4e-4, "max": 6e-4}},
        "numerics": {"stiffness_scale": 1e-3},
        "liquid": {"surface_tension": 0.07, "conserve": True, "content": CONTENT, "added_at": "gas",
                   "wall_bridges": True},
        "run": {"settle_time": settle, "duration": 0.001, "output_interval": 0.01},
    })
    result = run(scene, tmp_path / "run", quiet=True)
    s, ts = result.summary, result.timeseries
    with h5py.File(result.path / "snapshots.h5", "r") as h5:
        frame = int(np.argmin(np.abs(h5["time"][...] - settle)))
        x, radius = h5["particles/position"][frame], h5["particles/radius"][...]
    a, b = np.triu_indices(len(x), 1)
    touching = np.linalg.norm(x[a] - x[b], axis=1) - radius[a] - radius[b] <= 1e-6
    a, b = a[touching], b[touching]
    claim = np.zeros(len(x))
    np.add.at(claim, a, [film_share(radius[i], radius[j]) for i, j in zip(a, b, strict=True)])
    np.add.at(claim, b, [film_share(radius[j], radius[i]) for i, j in zip(a, b, strict=True)])
    assert len(a) > 40 and 0.3 < claim.max() < 1.0
    assert s["bridges_formed"] >= len(a) and s["wall_bridges_formed"] > 5
    assert s["liquid_deficit_m3"] == 0.0 and (ts["liquid_deficit_m3"] == 0.0).all()
    initial = math.fsum(CONTENT * 4.0 / 3.0 * math.pi * radius**3)
    np.testing.assert_allclose(ts["liquid_volume_total"], initial, rtol=1e-12, atol=0)
