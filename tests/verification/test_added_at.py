"""liquid.added_at (issue 13 item 3): "start" wets the pour; "gas" pours and settles dry and bridges
every pair within S_o (liquid.min_separation) of contact at the gas start, the end of settling.

test-bed (60 soft spheres of 1 mm) with water at 0.02 N/m, 40 ms of pour (the bed comes to rest:
its kinetic energy falls 200-fold from its peak), 4 ms after, outputs every 2 ms. The time step
is the dry one (water's lubrication bound is far above it), so the "gas" pour is the dry pour
bit for bit: pairs out of contact never enter a force sum.
"""

import json

import h5py
import numpy as np
import pytest
from scipy.spatial import cKDTree

from fluidsweep import Scene, run
from fluidsweep.io.checkpoint import read_checkpoint

R = 5e-4
SETTLE = 0.040
WET = {"liquid.surface_tension": 0.02, "run.settle_time": SETTLE, "run.duration": 0.004,
       "run.output_interval": 0.002}


def scene(**extra):
    return Scene.from_toml("test-bed", {**WET, **extra})


def bridged_within(x, tolerance):
    """The pairs whose surface separation is at most `tolerance`, by all pairs of a KD-tree."""
    return cKDTree(x).query_pairs(2 * R + tolerance, output_type="ndarray")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("added_at")
    return {name: run(scene(**extra), base / name, quiet=True)
            for name, extra in (("start", {}), ("gas", {"liquid.added_at": "gas"}),
                                ("dry", {"liquid.surface_tension": 0.0}))}


def test_start_wets_the_pour_and_gas_keeps_it_dry(runs):
    settle_step = round(SETTLE / runs["gas"].summary["dem_dt"])
    for name in ("start", "gas"):
        assert runs[name].summary["dem_dt"] == runs["dry"].summary["dem_dt"]
    ts = {name: runs[name].timeseries for name in ("start", "gas")}
    pour = ts["gas"]["step"] < settle_step
    assert (ts["gas"].loc[pour, "n_bridges"] == 0).all()  # none before the gas start
    assert ts["start"].loc[pour, "n_bridges"].iloc[-1] > 0  # the wet pour has bridges by then
    # the dry-poured bed is the dry scene's bed at the gas start, bit for bit
    with h5py.File(runs["gas"].path / "snapshots.h5") as g, h5py.File(runs["dry"].path / "snapshots.h5") as d:
        frame = int(np.nonzero(ts["gas"]["step"].to_numpy() == settle_step)[0][0])
        x_gas, x_dry = g["particles/position"][frame], d["particles/position"][frame]
    assert np.array_equal(x_gas, x_dry)


def test_gas_start_bridges_every_pair_within_s_o_of_contact(runs):
    ts, summary = runs["gas"].timeseries, runs["gas"].summary
    settle_step = round(SETTLE / summary["dem_dt"])
    row = ts.index[ts["step"] == settle_step][0]
    with h5py.File(runs["gas"].path / "snapshots.h5") as h5:
        x = h5["particles/position"][row]
        per_particle = h5["particles/bridges"][row]
    expected = bridged_within(x, 1e-6)  # S_o, the default min_separation
    assert len(expected) > 60  # a settled bed of 60 spheres (87 pairs in development)
    assert ts.loc[row, "n_bridges"] == len(expected)
    assert np.array_equal(per_particle, np.bincount(expected.ravel(), minlength=len(x)))
    # more than the touching pairs alone (79 of them): the tolerance matters
    assert len(bridged_within(x, 0.0)) < len(expected)
    assert ts.loc[ts["step"] > settle_step, "n_bridges"].gt(0).all()  # they persist after
    assert summary["bridges_formed"] >= len(expected)


@pytest.mark.parametrize("stop", [0.02, SETTLE])  # during the dry pour; at the gas start itself
def test_resume_across_the_gas_start_equals_the_uninterrupted_run(runs, tmp_path, stop):
    out = tmp_path / "resumed"
    stopped = run(scene(**{"liquid.added_at": "gas"}), out, quiet=True, until=stop)
    assert stopped.summary["status"] == "stopped"
    resumed = run(None, out, resume=True, quiet=True)
    assert resumed.summary["status"] == "ok"
    assert resumed.summary["resumed_from_s"] == [stopped.summary["simulated_time_s"]]
    assert stopped.summary["simulated_time_s"] == pytest.approx(stop, abs=0.002)  # the next output
    a, _ = read_checkpoint(runs["gas"].path / "checkpoint.h5")
    b, _ = read_checkpoint(out / "checkpoint.h5")
    for name, array in a.arrays().items():
        if name != "x_build":  # a resume rebuilds the lists once; x_build never enters a force
            assert np.array_equal(array, b.arrays()[name]), name
    for key in ("bridges_formed", "bridges_ruptured", "n_bridges_final"):
        assert resumed.summary[key] == runs["gas"].summary[key], key
    assert np.array_equal(resumed.timeseries["n_bridges"], runs["gas"].timeseries["n_bridges"])


def test_two_ranks_repeat_the_serial_gas_start(runs, tmp_path, mpirun):
    path = tmp_path / "scene.toml"
    path.write_text(scene(**{"liquid.added_at": "gas"}).to_toml())
    mpirun(2, "run", path, "--out", tmp_path / "mpi", "--quiet")
    a, _ = read_checkpoint(runs["gas"].path / "checkpoint.h5")
    b, _ = read_checkpoint(tmp_path / "mpi" / "checkpoint.h5")
    for name in ("ids", "x", "v", "w", "f", "tq", "pairs", "hist"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    mpi = json.loads((tmp_path / "mpi" / "summary.json").read_text())
    assert mpi["bridges_formed"] == runs["gas"].summary["bridges_formed"]


def test_a_dry_state_goes_on_wet_with_no_bridge_until_contact(runs):
    """A resumed dry state (3 history columns) in a wet scene gets an empty bridge column: the run is
    the one from the same state with that column written out by hand, bit for bit (before, the wet
    kernel read a fourth column that was not there)."""
    from fluidsweep.engine import Simulation

    state, _ = read_checkpoint(runs["dry"].path / "checkpoint.h5")
    assert state.step > 0 and state.hist.shape[1] == 3
    by_hand, _ = read_checkpoint(runs["dry"].path / "checkpoint.h5")
    by_hand.hist = np.hstack([by_hand.hist, np.zeros((len(by_hand.hist), 1))])
    wet = scene(**{"run.settle_time": 0.0})
    a, b = Simulation(wet, state), Simulation(wet, by_hand)
    assert a.state.hist.shape[1] == 4
    a.advance(400)
    b.advance(400)
    assert np.array_equal(a.state.x, b.state.x) and np.array_equal(a.state.hist, b.state.hist)
    assert a.bridges_formed > 0  # the touching pairs bridge as they come into contact
