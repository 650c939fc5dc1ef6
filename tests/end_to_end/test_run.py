"""The run directory (DESIGN.md "Run directory"), resume, atomicity and failure detection."""

import json
import math
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pandas as pd
import pytest

import fluidsweep
import fluidsweep.engine as engine
from fluidsweep import RunFailed, Scene, SceneError, run
from fluidsweep.engine import Simulation, choose_time_step, initial_state
from fluidsweep.io.checkpoint import read_checkpoint
from fluidsweep.io.snapshots import SnapshotWriter
from fluidsweep.materials import Material

# test-bed (60 spheres, soft): 4 ms of pour and 4 ms of run, an output every 2 ms: five outputs.
TINY = {"run.settle_time": 0.004, "run.duration": 0.004, "run.output_interval": 0.002}
FILES = (
    "scene.toml",
    "summary.json",
    "timeseries.parquet",
    "snapshots.h5",
    "snapshots.xdmf",
    "checkpoint.h5",
)
SUMMARY_KEYS = (
    "status",
    "error",
    "scene_hash",
    "effects",
    "n_particles",
    "ranks",
    "dem_dt",
    "steps",
    "simulated_time_s",
    "wall_time_s",
    "particle_steps_per_s",
    "max_overlap_ratio",
    "versions",
)
SERIES = ("position", "velocity", "angular_velocity")


def strict_json(path):
    """Parse as RFC 8259 JSON: NaN and Infinity are not JSON, and other readers reject them."""

    def refuse(name):
        raise ValueError(f"{path.name}: {name} is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    scene = Scene.from_toml("test-bed", TINY)
    result = run(scene, tmp_path_factory.mktemp("runs") / "full", quiet=True)
    return scene, result


def output_steps(summary, scene):
    """Steps with an output: every output interval (in whole steps), the end of settling and the
    end of the run. Returns (the sorted steps, the settling end)."""
    dt, r = summary["dem_dt"], scene["run"]
    every = round(r["output_interval"] / dt)
    settle = round(r["settle_time"] / dt)
    steps = set(range(0, summary["steps"] + 1, every)) | {settle, summary["steps"]}
    return sorted(steps), settle


# ----- the files --------------------------------------------------------------------------------


def test_run_writes_every_file_and_no_temporaries(done):
    _, result = done
    for name in FILES:
        assert (result.path / name).is_file(), name
    assert not list(result.path.glob(".*.tmp"))  # atomic writes leave no temporary behind


def test_summary(done):
    scene, result = done
    summary = strict_json(result.path / "summary.json")
    for key in SUMMARY_KEYS:
        assert key in summary, key
    assert summary["status"] == "ok" and summary["error"] is None
    assert summary["scene_hash"] == scene.hash()
    assert summary["effects"] == ["dem"]
    assert summary["n_particles"] == 60 and summary["ranks"] == 1
    dt = summary["dem_dt"]
    assert dt == choose_time_step(scene, Material.from_scene(scene))[0]
    # dt_safety default 0.2 times the bound; rel 1e-14: one multiplication of round-off
    assert dt == pytest.approx(0.2 * summary["time_step_bounds"]["stability_bound"], rel=1e-14)
    r = scene["run"]
    assert summary["steps"] == round(r["settle_time"] / dt) + round(r["duration"] / dt)
    assert summary["simulated_time_s"] == pytest.approx(summary["steps"] * dt, rel=1e-12)
    assert summary["wall_time_s"] > 0 and summary["particle_steps_per_s"] > 0
    assert summary["versions"]["fluidsweep"] == fluidsweep.__version__
    assert {"python", "numpy", "numba"} <= set(summary["versions"])
    ts = result.timeseries
    assert summary["max_overlap_ratio"] == ts["max_overlap_ratio"].max()
    assert 0 < summary["max_overlap_ratio"] < engine.OVERLAP_LIMIT
    assert result.summary["scene_hash"] == summary["scene_hash"]


def test_timeseries(done):
    scene, result = done
    summary = result.summary
    ts = pd.read_parquet(result.path / "timeseries.parquet")
    assert {"t", "kinetic_energy_j", "n_contacts", "max_overlap_ratio"} <= set(ts.columns)
    steps, _ = output_steps(summary, scene)
    assert len(steps) >= 5 and steps[-1] == summary["steps"]
    assert len(ts) == len(steps)  # one row per output time
    # t is step * dt: rel 1e-12 allows for round-off in how the time is accumulated
    assert ts["t"].to_numpy() == pytest.approx(np.array(steps) * summary["dem_dt"], rel=1e-12, abs=0)
    assert ts["kinetic_energy_j"].iloc[0] == 0.0  # the lattice starts at rest
    # At t1 = 2 ms the spheres have fallen g t1^2 / 2 = 0.02 mm, less than the lattice's 0.1 mm
    # gaps: free fall, no contact. Velocity Verlet is exact for constant acceleration, so
    # E_k = N m (g t1)^2 / 2 to round-off (rel 1e-9 is far above the ~1e-13 of 1000 additions).
    t1 = ts["t"].iloc[1]
    assert ts["n_contacts"].iloc[1] == 0 and ts["max_overlap_ratio"].iloc[1] == 0.0
    mass = scene["particles"]["density"] * 4 / 3 * math.pi * scene["particles"]["radius"] ** 3
    expected = 60 * 0.5 * mass * (scene["domain"]["gravity"] * t1) ** 2
    assert ts["kinetic_energy_j"].iloc[1] == pytest.approx(expected, rel=1e-9)
    assert ts["n_contacts"].iloc[-1] > 0  # by 8 ms the bed has landed


def test_snapshots_layout(done):
    scene, result = done
    ts = result.timeseries
    state, _ = read_checkpoint(result.path / "checkpoint.h5")
    n, s = 60, len(ts)
    with h5py.File(result.path / "snapshots.h5", "r") as h5:
        assert h5["time"].shape == (s,)
        assert np.array_equal(h5["time"][...], ts["t"].to_numpy())
        g = h5["particles"]
        for name in ("id", "radius", "color"):
            assert g[name].shape == (n,), name
        for name in SERIES:
            assert g[name].shape == (s, n, 3), name
        assert np.array_equal(g["id"][...], np.arange(n))
        assert np.all(g["radius"][...] == scene["particles"]["radius"])
        # the first frame is the lattice, the last the checkpointed state, ordered by id
        assert np.array_equal(g["position"][0], initial_state(scene).x)
        order = np.argsort(state.ids)
        for name, array in zip(SERIES, (state.x, state.v, state.w), strict=True):
            assert np.array_equal(g[name][-1], array[order]), name
        # thesis 4.2: colour 1 for the spheres right of W/2 when settling ends
        steps, settle = output_steps(result.summary, scene)
        settle_frame = steps.index(settle)
        right = g["position"][settle_frame][:, 0] >= 0.5 * scene["domain"]["width"]
        assert np.array_equal(g["color"][...], right.astype(np.int8))
        assert 0 < right.sum() < n


def test_snapshots_are_ordered_by_id(tmp_path):
    """Whatever the order of the arrays (after migration between ranks), rows follow the ids."""
    ids = np.array([2, 0, 1])
    x = np.arange(9.0).reshape(3, 3)
    writer = SnapshotWriter(tmp_path / "s.h5", ids, np.array([3.0, 1.0, 2.0]), np.array([1, 0, 0]))
    writer.append(0.5, ids, np.array([1, 0, 0]), x, 2 * x, 3 * x)
    with h5py.File(tmp_path / "s.h5", "r") as h5:
        assert h5["particles/id"][...].tolist() == [0, 1, 2]
        assert h5["particles/radius"][...].tolist() == [1.0, 2.0, 3.0]
        assert h5["particles/color"][...].tolist() == [0, 0, 1]
        assert np.array_equal(h5["particles/position"][0], x[[1, 2, 0]])
        assert np.array_equal(h5["particles/angular_velocity"][0], 3 * x[[1, 2, 0]])


def test_xdmf_references_the_datasets(done):
    """Every HDF DataItem names an existing dataset of snapshots.h5 with its shape and type, and
    each frame's hyperslab selects that frame; ParaView needs exactly this to open the file."""
    _, result = done
    root = ET.parse(result.path / "snapshots.xdmf").getroot()
    assert root.tag == "Xdmf"
    frames = root.findall("./Domain/Grid/Grid")
    assert root.find("./Domain/Grid").get("CollectionType") == "Temporal"
    with h5py.File(result.path / "snapshots.h5", "r") as h5:
        times = h5["time"][...]
        n = h5["particles/id"].shape[0]
        assert len(frames) == len(times)
        checked = 0
        for k, frame in enumerate(frames):
            assert float(frame.find("Time").get("Value")) == times[k]
            assert frame.find("Topology").get("NumberOfElements") == str(n)
            for item in frame.iter("DataItem"):
                if item.get("Format") == "HDF":
                    file, _, path = item.text.strip().partition(":")
                    assert (result.path / file).is_file()
                    data = h5[path]
                    assert tuple(int(v) for v in item.get("Dimensions").split()) == data.shape
                    assert int(item.get("Precision")) == data.dtype.itemsize
                    kind = {"Float": "f", "Int": "i"}[item.get("NumberType")]
                    assert data.dtype.kind == kind
                    checked += 1
            for slab in frame.iter("DataItem"):
                if slab.get("ItemType") == "HyperSlab":
                    assert slab.get("Dimensions") == f"{n} 3"
                    start, stride, count = np.array(slab[0].text.split(), dtype=int).reshape(3, 3)
                    assert start.tolist() == [k, 0, 0] and stride.tolist() == [1, 1, 1]
                    assert count.tolist() == [1, n, 3]
        assert checked == len(frames) * 6  # position, velocity, angular velocity, id, radius, color


def test_scene_toml_reproduces_the_scene(done):
    scene, result = done
    again = Scene.from_toml(result.path / "scene.toml")
    assert again.hash() == scene.hash()
    assert again.to_dict() == scene.to_dict()


def test_checkpoint_is_the_final_state(done):
    _, result = done
    state, _ = read_checkpoint(result.path / "checkpoint.h5")
    assert state.step == result.summary["steps"]
    assert state.time == result.summary["simulated_time_s"]


def test_rerun_without_snapshots_removes_stale_files(tmp_path):
    out = tmp_path / "again"
    short = {"run.settle_time": 0.0, "run.duration": 0.001}
    run(Scene.from_toml("test-bed", short), out, quiet=True)
    assert (out / "snapshots.h5").is_file()
    result = run(Scene.from_toml("test-bed", dict(short, **{"output.snapshots": False})), out, quiet=True)
    assert result.summary["status"] == "ok"
    assert not (out / "snapshots.h5").exists() and not (out / "snapshots.xdmf").exists()
    assert (out / "checkpoint.h5").is_file()


def test_summary_is_strict_json_for_a_shallow_bed(tmp_path):
    """Two spheres on the floor: no bed interior, so no packing fraction; the summary must still be
    JSON that any reader parses (null, not NaN)."""
    scene = Scene.from_dict(
        {
            "domain": {"width": 0.01, "height": 0.02, "thickness": 0.001},
            "particles": {"positions": [[0.003, 0.0005, 0.0005], [0.007, 0.0005, 0.0005]]},
            "run": {"duration": 0.0005},
        }
    )
    result = run(scene, tmp_path / "two", quiet=True)
    assert result.summary["status"] == "ok"
    strict_json(result.path / "summary.json")


# ----- resume -----------------------------------------------------------------------------------


def test_resume_equals_the_uninterrupted_run(done, tmp_path, monkeypatch, interrupt_after):
    scene, full = done
    steps, settle = output_steps(full.summary, scene)
    k = steps.index(settle)
    out = tmp_path / "interrupted"
    seen = {}
    with monkeypatch.context() as m:
        def look(sim):  # the summary on disk at the moment of the interruption
            seen["status"] = json.loads((out / "summary.json").read_text())["status"]
            seen["step"] = sim.state.step

        interrupt_after(m, (settle + steps[k + 1]) // 2, before=look)  # between outputs, after settling
        with pytest.raises(KeyboardInterrupt):
            run(scene, out, quiet=True)
    assert seen["status"] == "running"  # while it runs, the summary does not claim success
    summary = strict_json(out / "summary.json")
    assert summary["status"] == "failed" and "KeyboardInterrupt" in summary["error"]
    state, _ = read_checkpoint(out / "checkpoint.h5")
    assert state.step == settle < seen["step"] <= steps[k + 1]  # work past the checkpoint is lost

    resumed = fluidsweep.run(None, out, resume=True, quiet=True)
    assert resumed.summary["status"] == "ok"
    assert resumed.summary["steps"] == full.summary["steps"]
    a, _ = read_checkpoint(full.path / "checkpoint.h5")
    b, _ = read_checkpoint(out / "checkpoint.h5")
    for name, array in a.arrays().items():
        assert np.array_equal(array, b.arrays()[name]), name  # bitwise
    assert (a.step, a.time) == (b.step, b.time)
    pd.testing.assert_frame_equal(resumed.timeseries, full.timeseries, check_exact=True)
    with h5py.File(full.path / "snapshots.h5", "r") as f, h5py.File(out / "snapshots.h5", "r") as g:
        for name in ("time", "particles/id", "particles/color", *(f"particles/{s}" for s in SERIES)):
            assert np.array_equal(f[name][...], g[name][...]), name


def test_resume_a_finished_run_changes_nothing(done, tmp_path):
    _, full = done
    out = tmp_path / "copy"
    shutil.copytree(full.path, out)
    resumed = run(None, out, resume=True, quiet=True)
    assert resumed.summary["status"] == "ok" and resumed.summary["steps"] == full.summary["steps"]
    pd.testing.assert_frame_equal(resumed.timeseries, full.timeseries, check_exact=True)


def test_resume_needs_a_checkpoint(tmp_path):
    with pytest.raises(SceneError, match="no checkpoint.h5"):
        run(None, tmp_path, resume=True)


# ----- failures ---------------------------------------------------------------------------------


def test_dt_above_the_stability_bound_is_refused(tmp_path):
    base = Scene.from_toml("test-bed", TINY)
    bound = choose_time_step(base, Material.from_scene(base))[1]["stability_bound"]
    # Rayleigh time T_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766) (PHYSICS.md 8) bounds it.
    p = base["particles"]
    g = p["youngs_modulus"] * base["numerics"]["stiffness_scale"] / (2 * (1 + p["poisson_ratio"]))
    rayleigh = math.pi * p["radius"] * math.sqrt(p["density"] / g) / (0.1631 * p["poisson_ratio"] + 0.8766)
    assert bound <= rayleigh * (1 + 1e-12)
    ok = Scene.from_toml("test-bed", dict(TINY, **{"numerics.dt": 0.99 * bound}))
    assert choose_time_step(ok, Material.from_scene(ok))[0] == 0.99 * bound
    too_big = Scene.from_toml("test-bed", dict(TINY, **{"numerics.dt": 1.01 * bound}))
    with pytest.raises(SceneError, match=r"numerics.dt = .* exceeds the stability bound"):
        run(too_big, tmp_path / "big", quiet=True)
    assert strict_json(tmp_path / "big" / "summary.json")["status"] == "failed"


def test_soft_contact_overlap_fails_the_run(tmp_path):
    """Sphere 1 flies at v0 = 1 m/s into the floor with E softened to 66 kPa: Hertz's peak overlap
    (5 m v0^2 / (4 k_n))^(2/5) is 30 % of a diameter, so the 10 % limit stops the run. Sphere 0
    floats untouched (no gravity), so the particle the message names is a real check."""
    y1, v0 = 0.002, 1.0
    scene = Scene.from_dict(
        {
            "name": "soft",
            "domain": {"width": 0.01, "height": 0.02, "thickness": 0.001, "gravity": 0.0},
            "particles": {
                "positions": [[0.005, 0.010, 0.0005], [0.005, y1, 0.0005]],
                "velocities": [[0.0, 0.0, 0.0], [0.0, -v0, 0.0]],
            },
            "numerics": {"stiffness_scale": 1e-6},
            "run": {"duration": 0.01},
        }
    )
    out = tmp_path / "soft"
    with pytest.raises(RunFailed) as info:
        run(scene, out, quiet=True)
    message = str(info.value)
    summary = strict_json(out / "summary.json")
    assert summary["status"] == "failed" and summary["error"] == message
    assert "overlap of" in message and "limit 10 %" in message and "particle 1;" in message
    assert "stiffness_scale" in message  # the fix
    step = int(re.search(r"at step (\d+)", message).group(1))
    assert step == summary["steps"]
    # The sphere cannot have travelled faster than v0: contact at t0 = (y1 - R) / v0, and 10 % of a
    # diameter of overlap no sooner than 0.1 mm / v0 later.
    r = 5e-4
    assert step * summary["dem_dt"] >= (y1 - r) / v0 + 0.2 * r / v0


def stepped(scene_overrides=None):
    sim = Simulation(Scene.from_toml("test-bed", scene_overrides or {}))
    sim.advance(10)
    return sim


def test_nan_fails_with_non_finite():
    sim = stepped()
    sim.state.v[7, 0] = np.nan
    with pytest.raises(RunFailed) as info:
        sim.advance(100)
    message = str(info.value)
    assert "non-finite" in message and "particle 7" in message and "at step 11" in message
    assert sim.state.step == 11  # it stops at the first bad step


def test_leaving_the_box_fails():
    """At 1e5 m/s a sphere crosses the 20 mm box in one step of 2 us: the check sees it leave."""
    sim = stepped()
    sim.state.v[7] = [0.0, 1e5, 0.0]
    with pytest.raises(RunFailed) as info:
        sim.advance(100)
    message = str(info.value)
    assert "left the box" in message and "particle 7" in message and "at step 11" in message


# ----- the step time excludes the JIT -----------------------------------------------------------

COLD_RUN = """
import json, sys, time
from numba.core import event
from fluidsweep import Scene, run
from fluidsweep.engine import Simulation

compiles, timed = [], []

class Compiles(event.Listener):
    def on_start(self, ev):
        compiles.append(time.perf_counter())

    def on_end(self, ev):
        pass

plain_init, plain_advance, made = Simulation.__init__, Simulation.advance, []

def init(self, *args):
    made.append(self)  # the run's stepper first, then the warm-up's scratch
    plain_init(self, *args)

def advance(self, nsteps):
    t0 = time.perf_counter()
    try:
        plain_advance(self, nsteps)
    finally:
        if self is made[0]:
            timed.append((t0, time.perf_counter()))

Simulation.__init__, Simulation.advance = init, advance
scene = Scene.from_toml("test-bed", json.loads(sys.argv[2]))
with event.install_listener("numba:compile", Compiles()):
    summary = run(scene, sys.argv[1], quiet=True).summary
inside = [t for t in compiles if any(a <= t <= b for a, b in timed)]
from fluidsweep.dem.integrate import compute_forces  # noqa: E402
kernels = [(str(sig[4]), str(sig[5]), "pair_forces_wet" in compute_forces.inspect_llvm(sig),
            "frozen_gas_forces" in compute_forces.inspect_llvm(sig)) for sig in compute_forces.signatures]
print(json.dumps({"compiles": len(compiles), "inside": len(inside), "kernels": kernels, "summary": summary}))
"""


def test_step_time_excludes_compilation_with_a_cold_cache(tmp_path):
    """With an empty numba cache (a fresh NUMBA_CACHE_DIR, in a new process) a run that settles dry,
    then starts the gas and adds the liquid, compiles every kernel before the timed steps: none of
    numba's compilations starts inside a timed `advance`, so step_time_s and particle_steps_per_s
    are the steps' alone. Without the warm-up the first advance compiles the step and the gas
    start compiles the gas. The compiled force kernels (inspectable here, not loaded from a cache)
    are one for each phase, each with only its own effects' code."""
    overrides = {**TINY, "gas.inlet_velocity": 0.3, "gas.cells": [4, 8], "liquid.surface_tension": 0.01,
                 "liquid.added_at": "gas"}
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    proc = subprocess.run([sys.executable, "-c", COLD_RUN, str(tmp_path / "run"), json.dumps(overrides)],
                          capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    s = out["summary"]
    assert s["status"] == "ok" and s["effects"] == ["dem", "bridges", "gas"]
    assert out["compiles"] > 10  # the cache was cold
    assert out["inside"] == 0
    # the step of each phase has only its effects' code (DESIGN.md principle 1): the settling's is
    # dry and without gas, the run's wet with the gas's drag
    assert sorted(out["kernels"]) == [
        ["BridgeParams(float64 x 8)", "array(float64, 2d, C)", True, True], ["none", "none", False, False]]
    assert s["particle_steps_per_s"] == s["n_particles"] * s["steps"] / s["step_time_s"]
    assert s["warm_up_time_s"] > 0


def test_the_ends_of_settling_and_of_the_run_have_one_snapshot_each(tmp_path):
    """settle_time 4.01 ms, outputs every 2 ms: the regular outputs at 2 x 1015 and 4 x 1015 steps
    fall 5 steps before the end of settling (step 2035) and of the run (4065). They are rows of the
    time series, but only the ends (the coloured bed at the gas start, the final state) are snapshot
    frames: no two frames less than half an output interval apart (ParaView would show both)."""
    scene = Scene.from_toml("test-bed", {**TINY, "run.settle_time": 0.00401})
    result = run(scene, tmp_path / "run", quiet=True)
    steps, settle = output_steps(result.summary, scene)
    every = round(scene["run"]["output_interval"] / result.summary["dem_dt"])
    end = steps[-1]
    near = [k for k in steps if k not in (settle, end) and min(abs(k - settle), end - k) < every / 2]
    assert len(near) == 2 and result.timeseries["step"].tolist() == steps
    with h5py.File(result.path / "snapshots.h5", "r") as h5:
        times = h5["time"][...]
    expected = [k for k in steps if k not in near]
    np.testing.assert_array_equal(times, result.timeseries.set_index("step").loc[expected, "t"].to_numpy())
    assert np.diff(times).min() >= 0.5 * scene["run"]["output_interval"] - 1e-12
