"""MPI slabs (issue 5): runs under `mpiexec -n K` (K = 1..4, oversubscribed on two cores) against
the same scene on one rank.

The bound asserted is exact equality (0 ulp) of every physics array: positions, velocities, spins,
forces, torques, wall springs, the pair list and its history. It holds because a rank computes
each pair from bit-identical copies of both particles, and the pair list is sorted by global key,
so every particle's force is summed in the same order on any number of ranks (module docstring of
fluidsweep/parallel/simulation.py). x_build (the positions at the last list build) is left out
where a resume forces one extra build; it never enters a force.
"""

import json
import math

import h5py
import numpy as np
import pandas as pd
import pytest

from fluidsweep import Scene, run
from fluidsweep.parallel.gas_phase import id_order
from fluidsweep.parallel.slabs import (
    ACTIVE_PAIR_WORK,
    PAIR_WORK,
    DecompositionError,
    Slabs,
    bins,
    particle_work,
    place_faces,
    work_histogram,
)

PHYSICS = ("ids", "x", "v", "w", "f", "tq", "color", "wall_hist", "pairs", "hist", "liquid", "liquid_deficit",
           "wall_bridge")
R = 5e-4
T = 2 * R


def state(run_dir) -> dict:
    with h5py.File(run_dir / "checkpoint.h5", "r") as h5:
        return {name: h5["state"][name][...] for name in h5["state"]}


def assert_same_run(a, b, arrays=PHYSICS):
    sa, sb = state(a), state(b)
    for name in arrays:
        np.testing.assert_array_equal(sa[name], sb[name], err_msg=name)
    pd.testing.assert_frame_equal(pd.read_parquet(a / "timeseries.parquet"),
                                  pd.read_parquet(b / "timeseries.parquet"), check_exact=True)


def history(run_dir) -> dict:
    """{(id_a, id_b): spring and flag} of the pairs with non-zero history."""
    s = state(run_dir)
    on = np.abs(s["hist"]).max(axis=1) > 0 if len(s["hist"]) else np.zeros(0, bool)
    pairs, hist = s["pairs"][on], s["hist"][on]
    return {(int(s["ids"][a]), int(s["ids"][b])): tuple(h) for (a, b), h in zip(pairs, hist, strict=True)}


def summary(run_dir) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def write_scene(tmp_path, name, data) -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text(Scene.from_dict({"name": name, **data}).to_toml())
    return str(path)


def gas_of_particles(n=220, width=0.02, height=0.03, speed=0.4, seed=1, centre_box=None):
    """Spheres on a loose planar grid with random velocities: they collide and cross slab faces."""
    rng = np.random.default_rng(seed)
    (x0, x1), (y0, y1) = centre_box or ((2 * R, width - 2 * R), (2 * R, height - 2 * R))
    nx = int((x1 - x0) / (2.6 * R))
    row, col = np.divmod(np.arange(n), nx)
    pos = np.stack([x0 + (col + 0.5) * 2.6 * R, y0 + (row + 0.5) * 2.6 * R, np.full(n, 0.5 * T)], 1)
    assert pos[:, 1].max() < y1 and pos[:, 0].max() < x1
    angle = rng.uniform(0, 2 * math.pi, n)
    vel = np.stack([speed * np.cos(angle), speed * np.sin(angle), np.zeros(n)], 1)
    return pos.tolist(), vel.tolist()


def colliding_scene(wet=False, conserve=False, walls=False, **parallel):
    pos, vel = gas_of_particles()
    data = {
        "domain": {"width": 0.02, "height": 0.03, "thickness": T},
        "particles": {"positions": pos, "velocities": vel},
        "numerics": {"stiffness_scale": 1e-3},
        "run": {"duration": 0.006, "output_interval": 0.002},
    }
    if wet:
        data["liquid"] = {"surface_tension": 0.05, "viscosity": 1e-3}
    if conserve:
        data["liquid"].update(conserve=True, content=0.005)
    if walls:
        data["liquid"]["wall_bridges"] = True
    if parallel:
        data["parallel"] = parallel
    return data


@pytest.fixture(scope="module")
def dry(tmp_path_factory):
    """The colliding scene (over 2000 steps, particles crossing every face) and its serial run."""
    tmp = tmp_path_factory.mktemp("dry")
    scene = write_scene(tmp, "dry", colliding_scene())
    result = run(scene, tmp / "serial", quiet=True)
    assert result.summary["status"] == "ok" and result.summary["steps"] >= 2000
    return tmp, scene


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_k_ranks_repeat_the_serial_run_bit_for_bit(dry, k, mpirun):
    tmp, scene = dry
    out = tmp / f"ranks{k}"
    mpirun(k, "run", scene, "--out", out, "--quiet")
    assert_same_run(tmp / "serial", out)
    s = summary(out)
    assert s["ranks"] == k and s["status"] == "ok"
    if k > 1:
        assert len(s["slab_bounds_m"]) == k + 1


def test_migration_keeps_every_particle_and_the_momentum(tmp_path, mpirun):
    """No gravity, a cloud that reaches no wall: the total momentum stays what it was (to
    round-off: 1e-12 of sum m|v| over the frames), no particle is lost or doubled, and many
    particles cross a face."""
    pos, vel = gas_of_particles(n=100, speed=0.5, centre_box=((0.008, 0.022), (0.008, 0.022)))
    data = {
        "domain": {"width": 0.03, "height": 0.03, "thickness": T, "gravity": 0.0},
        "particles": {"positions": pos, "velocities": vel},
        "numerics": {"stiffness_scale": 1e-3},
        "run": {"duration": 0.008, "output_interval": 0.001},
    }
    out = tmp_path / "mpi"
    mpirun(3, "run", write_scene(tmp_path, "cloud", data), "--out", out, "--quiet")
    bounds = np.array(summary(out)["slab_bounds_m"])
    axis = "xy".index(summary(out)["slab_axis"])
    with h5py.File(out / "snapshots.h5", "r") as h5:
        ids = h5["particles/id"][...]
        v = h5["particles/velocity"][...]
        x = h5["particles/position"][...]
    mass = 2600 * 4 / 3 * math.pi * R**3
    scale = (mass * np.linalg.norm(v[0], axis=1)).sum()
    p = mass * v.sum(axis=1)
    assert np.abs(p - p[0]).max() < 1e-12 * scale
    assert ids.tolist() == sorted(set(ids.tolist()))
    assert v.shape[1] == len(ids)
    owner = np.searchsorted(bounds[1:-1], x[:, :, axis], side="right")
    moved = int((np.diff(owner, axis=0) != 0).any(axis=0).sum())
    assert moved >= 10, f"only {moved} particles changed slab"


def test_wet_run_on_three_ranks_repeats_the_serial_run(tmp_path, mpirun):
    scene = write_scene(tmp_path, "wet", colliding_scene(wet=True))
    serial = run(scene, tmp_path / "serial", quiet=True)
    assert serial.summary["bridges_formed"] > 20
    mpirun(3, "run", scene, "--out", tmp_path / "mpi", "--quiet")
    assert_same_run(tmp_path / "serial", tmp_path / "mpi")
    for key in ("bridges_formed", "bridges_ruptured", "n_bridges_final", "n_contacts_final"):
        assert summary(tmp_path / "mpi")[key] == serial.summary[key]


@pytest.mark.parametrize("k", [pytest.param(2, marks=pytest.mark.slow), 3,
                               pytest.param(4, marks=pytest.mark.slow)])
def test_a_conserved_liquid_on_k_ranks_repeats_the_serial_run(tmp_path, k, mpirun):
    """liquid.conserve and liquid.wall_bridges (issue 17 items 2 and 3): the liquid and the wall
    bridges travel with a migrating particle, a ghost's liquid is refreshed with its position each
    step, and every bridge draws on the liquid of the step's start, so the bridges that form across
    a face (from a ghost's liquid), the wall bridges and the liquid of every particle are the serial
    run's, bit for bit. Three ranks: an interior slab with two faces."""
    data = colliding_scene(wet=True, conserve=True, walls=True)
    data["run"]["duration"] = 0.004  # 2000 steps, some 350 bridges formed and 300 ruptured
    scene = write_scene(tmp_path, "conserved", data)
    serial = run(scene, tmp_path / "serial", quiet=True)
    assert serial.summary["bridges_formed"] > 200 and serial.summary["bridges_ruptured"] > 200
    mpirun(k, "run", scene, "--out", tmp_path / "mpi", "--quiet")
    assert_same_run(tmp_path / "serial", tmp_path / "mpi")
    assert state(tmp_path / "mpi")["hist"].shape[1] == 10
    assert serial.summary["wall_bridges_formed"] > 5
    for key in ("bridges_formed", "bridges_ruptured", "n_bridges_final", "liquid_volume_total",
                "wall_bridges_formed", "wall_bridges_ruptured", "n_wall_bridges_final"):
        assert summary(tmp_path / "mpi")[key] == serial.summary[key], key


def test_a_polydisperse_wet_run_on_three_ranks_repeats_the_serial_run(tmp_path, mpirun):
    """Spheres of radii uniform in 0.3..0.6 mm (particles.radius_distribution) in a box of 2 mm,
    with out-of-plane velocities, a conserved liquid and wall bridges: ghosts and migrants carry
    their own radii and liquid, the ghost range is the largest sphere's (2 R_max + skin +
    h_c(R_max)), the wall list reaches the largest sphere's wall rupture distance."""
    pos, vel = gas_of_particles(n=100)
    rng = np.random.default_rng(2)
    for p, v in zip(pos, vel, strict=True):
        p[2] = 1e-3
        v[2] = rng.uniform(-0.1, 0.1)
    data = colliding_scene(wet=True, conserve=True, walls=True)
    data["domain"]["thickness"] = 2e-3
    data["particles"] = {"positions": pos, "velocities": vel, "radius": 4.5e-4,
                         "radius_distribution": {"kind": "uniform", "min": 3e-4, "max": 6e-4}}
    data["run"] = {"duration": 0.003, "output_interval": 0.0015}
    scene = write_scene(tmp_path, "poly", data)
    serial = run(scene, tmp_path / "serial", quiet=True)
    assert serial.summary["bridges_formed"] > 10 and serial.summary["wall_bridges_formed"] > 0
    mpirun(3, "run", scene, "--out", tmp_path / "mpi", "--quiet")
    assert_same_run(tmp_path / "serial", tmp_path / "mpi")
    for key in ("bridges_formed", "bridges_ruptured", "liquid_volume_total", "liquid_deficit_m3",
                "wall_bridges_formed"):
        assert summary(tmp_path / "mpi")[key] == serial.summary[key], key
    assert serial.summary["liquid_deficit_m3"] == 0.0  # a radius ratio of 2 overdraws none here
    radii = state(tmp_path / "mpi")["radius"]
    assert radii.min() < 3.5e-4 and radii.max() > 5.5e-4


@pytest.mark.slow  # 13-16 s on the busy 2-core VM, nearly all of it the two ranks' start-up
def test_an_overdrawn_sphere_on_a_face_on_two_ranks_repeats_the_serial_run(pinched, tmp_path, mpirun):
    """The pinched sphere (conftest `Pinched`; its liquid floored at 0 in the first step, the
    excess its deficit) 0.03 mm left of the face of two even slabs, one of its big neighbours on
    the other rank, which holds it as a ghost and sees one of its eight bridges: its owner alone
    settles it, so the liquid, the deficit of every particle, the time series and the summary's
    liquid_deficit_m3 and warning are the serial run's, bit for bit."""
    scene = write_scene(tmp_path, "pinched", pinched.scene_data())
    serial = run(scene, tmp_path / "serial", quiet=True)
    assert serial.summary["liquid_deficit_m3"] > 0
    mpirun(2, "run", scene, "--out", tmp_path / "mpi", "--quiet")
    assert_same_run(tmp_path / "serial", tmp_path / "mpi")
    s = summary(tmp_path / "mpi")
    assert s["slab_bounds_m"] == [0.0, 0.01, 0.02]
    x = state(tmp_path / "mpi")["x"]
    assert x[0, 0] < 0.01 < x[2, 0]  # the pinched sphere and its big neighbour on +x, initially too
    for key in ("liquid_deficit_m3", "liquid_volume_total", "bridges_formed", "warnings"):
        assert s[key] == serial.summary[key], key


def test_a_bridged_sticking_pair_keeps_its_history_across_the_face(tmp_path, mpirun):
    """Two touching wet spheres drift along x through the face at W/2 (x slabs, even widths) with
    a small shear, so the bridge holds and the tangential spring is loaded all the way."""
    x0 = 0.005
    gap = 2 * R * (1 + 1e-3)  # they touch after 0.1 ms, at 0.01 m/s: well below the sticking speed
    data = {
        "domain": {"width": 0.02, "height": 0.01, "thickness": T, "gravity": 0.0},
        "particles": {"positions": [[x0, 0.005, 0.5 * T], [x0 + gap, 0.005, 0.5 * T]],
                      "velocities": [[0.21, 0.002, 0.0], [0.2, -0.002, 0.0]]},
        "liquid": {"surface_tension": 0.07},
        "numerics": {"stiffness_scale": 1e-3},
        "run": {"duration": 0.03, "output_interval": 0.003},
        "parallel": {"slab_axis": "x", "balance": "even"},
    }
    scene = write_scene(tmp_path, "pair", data)
    run(scene, tmp_path / "serial", quiet=True)
    mpirun(2, "run", scene, "--out", tmp_path / "mpi", "--quiet")
    assert_same_run(tmp_path / "serial", tmp_path / "mpi")
    s, end = summary(tmp_path / "mpi"), state(tmp_path / "mpi")
    assert s["slab_bounds_m"][1] == pytest.approx(0.01)
    assert (end["x"][:, 0] > 0.0105).all()  # both crossed the face
    assert s["bridges_ruptured"] == 0 and s["n_bridges_final"] == 1
    bridges = pd.read_parquet(tmp_path / "mpi" / "timeseries.parquet")["n_bridges"]
    assert bridges.iloc[0] == 0 and (bridges.iloc[1:] == 1).all()  # formed at touch, then held
    assert end["hist"].shape == (1, 4) and np.abs(end["hist"][0, :3]).max() > 0  # spring loaded


def test_a_rank_without_particles_works(tmp_path, mpirun):
    """A pour in the bottom third of a tall box on 3 even y slabs: the top rank owns nothing."""
    data = {
        "domain": {"width": 0.01, "height": 0.06, "thickness": T},
        "particles": {"count": 60},
        "numerics": {"stiffness_scale": 1e-3},
        "run": {"duration": 0.01, "output_interval": 0.005},
        "parallel": {"slab_axis": "y", "balance": "even"},
    }
    scene = write_scene(tmp_path, "empty", data)
    run(scene, tmp_path / "serial", quiet=True)
    mpirun(3, "run", scene, "--out", tmp_path / "mpi", "--quiet")
    assert_same_run(tmp_path / "serial", tmp_path / "mpi")
    assert state(tmp_path / "mpi")["x"][:, 1].max() < 0.04  # nothing in the top slab


def test_work_balanced_faces_follow_a_settling_pour(tmp_path, mpirun):
    """A lattice filling a tall box settles: the faces move with the work (rebalances), and the
    result is still the serial one."""
    data = {
        "domain": {"width": 0.01, "height": 0.05, "thickness": T},
        "particles": {"count": 300},
        "numerics": {"stiffness_scale": 1e-3},
        "run": {"duration": 0.03, "output_interval": 0.01},
        "parallel": {"slab_axis": "y", "rebalance_threshold": 1.1},
    }
    scene = write_scene(tmp_path, "settle", data)
    run(scene, tmp_path / "serial", quiet=True)
    mpirun(2, "run", scene, "--out", tmp_path / "mpi", "--quiet")
    assert_same_run(tmp_path / "serial", tmp_path / "mpi")
    assert summary(tmp_path / "mpi")["slab_rebalances"] >= 1


def test_checkpoint_on_two_ranks_resumes_on_three(dry, mpirun):
    tmp, scene = dry
    out = tmp / "two-then-three"
    proc = mpirun(2, "run", scene, "--out", out, "--quiet", "--until", 0.003)
    assert "stopped" in proc.stdout and summary(out)["status"] == "stopped"
    mpirun(3, "run", "--resume", out, "--quiet")
    assert summary(out)["status"] == "ok" and summary(out)["ranks"] == 3
    # the resume builds the lists afresh, so the list holds other pairs out of contact; the pairs
    # with history (springs) and every particle array are the same
    assert_same_run(tmp / "serial", out, arrays=("ids", "x", "v", "w", "f", "tq", "color", "wall_hist"))
    assert history(tmp / "serial") == history(out)


@pytest.mark.parametrize("algorithm, gas", [("simple", "slabs"), ("piso", "slabs"), ("piso", "replicated")])
def test_gas_run_on_three_ranks_repeats_the_serial_run(tmp_path, mpirun, algorithm, gas):
    """A fluidised bed with the gas's 13 cell rows on 3 slabs, or whole on each rank
    (fluidsweep/parallel/gas_phase.py): the deposition and the SIMPLE or PISO step give the serial
    numbers, so the pressure drop and the mixing are the serial run's exactly."""
    data = {
        "domain": {"width": 0.012, "height": 0.04, "thickness": T},
        "particles": {"count": 120},
        "gas": {"inlet_velocity": 1.5, "startup_time": 0.005},
        "numerics": {"stiffness_scale": 1e-3, "gas_substeps": 10, "gas_algorithm": algorithm},
        "run": {"settle_time": 0.01, "duration": 0.03, "output_interval": 0.002},
        "parallel": {"slab_axis": "y", "gas": gas},
    }
    scene = write_scene(tmp_path, "gas", data)
    serial = run(scene, tmp_path / "serial", quiet=True)
    # 3 ranks on 2 cores took 250 s of the default 300 with a study running beside them
    mpirun(3, "run", scene, "--out", tmp_path / "mpi", "--quiet", timeout=600)
    assert_same_run(tmp_path / "serial", tmp_path / "mpi")
    s = summary(tmp_path / "mpi")
    assert s["gas_cells"] == [4, 13]
    for key in ("void_fraction_floor_hits", "gas_iterations_per_step", "pressure_drop_mean_pa",
                "pressure_drop_std_pa", "mixing_progress", "gas_steps"):
        assert s[key] == serial.summary[key]


def test_a_failure_on_one_rank_stops_all_with_its_message(tmp_path, mpirun):
    pos, vel = gas_of_particles(n=60)
    vel[-1] = [0.0, 1e4, 0.0]  # through the top wall in one step, in the top slab
    data = colliding_scene()
    data["particles"] = {"positions": pos, "velocities": vel}
    scene = write_scene(tmp_path, "fail", data)
    proc = mpirun(3, "run", scene, "--out", tmp_path / "mpi", "--quiet", expect=1)
    assert "particle left the box at step" in proc.stderr and "particle 59," in proc.stderr
    assert summary(tmp_path / "mpi")["status"] == "failed"


def test_an_error_only_one_rank_sees_aborts_every_rank(tmp_path, mpirun):
    script = tmp_path / "one_rank_fails.py"
    script.write_text(
        "from fluidsweep.parallel.comm import fail_all, world\n"
        "comm = world()\n"
        "if comm.rank == 1:\n"
        "    try:\n"
        "        raise RuntimeError('disk full on rank 1')\n"
        "    except RuntimeError as exc:\n"
        "        fail_all(comm, exc)\n"
        "comm.bcast(None)  # rank 0 waits here and must not hang\n")
    proc = mpirun.python(2, script, timeout=120, expect=None)
    assert proc.returncode != 0
    assert "rank 1 of 2 failed: RuntimeError: disk full on rank 1" in proc.stderr


# ----- the decomposition itself (no MPI) ----------------------------------------------------------


def test_faces_spread_a_bed_in_the_bottom_tenth_over_all_slabs():
    rng = np.random.default_rng(0)
    y = rng.uniform(0, 0.03, 5000)  # bed in the bottom tenth of a 0.3 m box
    edges = bins(0.3, 0.0012)
    bounds = place_faces(work_histogram(y, np.ones_like(y), edges), edges, 4, 0.0012)
    share = np.bincount(Slabs(1, bounds).owner(y), minlength=4) / len(y)
    assert np.abs(share - 0.25).max() < 0.02  # bins are 0.3 mm: a few tens of particles each
    assert np.all(np.diff(bounds) >= 0.0012 - 1e-15)


def test_slabs_keep_the_ghost_range_and_refuse_too_many():
    edges = bins(0.01, 0.003)
    h = np.zeros(len(edges) - 1)
    h[0] = 100.0  # all work at the floor
    bounds = place_faces(h, edges, 3, 0.003)
    assert np.diff(bounds).min() >= 0.003 - 1e-15
    with pytest.raises(DecompositionError, match="use at most 3 ranks"):
        place_faces(h, edges, 4, 0.003)


def test_work_estimate_weighs_touching_pairs_by_their_measured_cost():
    """particle_work: a particle's own 1, half of each of its pairs (PAIR_WORK apart,
    ACTIVE_PAIR_WORK touching or bridged: a non-zero history); pair ends beyond the owned particles
    (ghosts) drop."""
    pairs = np.array([[0, 1], [1, 2], [2, 3]])  # particle 3 a ghost of this rank
    hist = np.array([[1e-9, 0.0], [0.0, 0.0], [0.0, -2.0]])  # pairs 0 and 2 touching or bridged
    work = particle_work(3, pairs, hist)
    half_apart, half_touch = 0.5 * PAIR_WORK, 0.5 * ACTIVE_PAIR_WORK
    np.testing.assert_allclose(work, [1 + half_touch, 1 + half_touch + half_apart,
                                      1 + half_apart + half_touch], rtol=1e-15)
    assert ACTIVE_PAIR_WORK > 10 * PAIR_WORK  # the measured ratio is 40: a contact, not a neighbour


def test_gas_deposition_sorts_forwarded_particles_by_id():
    """id_order: the comparison sort's order, by a scatter over the id range."""
    ids = np.random.default_rng(1).permutation(5000)[:1200].astype(float)
    np.testing.assert_array_equal(id_order(ids), np.argsort(ids, kind="stable"))
    assert id_order(np.empty(0)).size == 0


def test_a_study_runs_its_cases_on_two_ranks_each(tmp_path, mpirun):
    """[execution] ranks_per_case = 2: each case runs under mpiexec and gives the serial result."""
    from fluidsweep.sweep import Study, local_client, run_study

    path = tmp_path / "s.toml"
    path.write_text('scene = "test-bed"\n[set]\n"run.settle_time" = 0.005\n"run.duration" = 0.005\n'
                    '[sweep]\n"particles.friction" = [0.2]\n[execution]\nranks_per_case = 2\n')
    study = Study.from_toml(path)
    with local_client(1) as client:
        run_study(study, tmp_path / "out", client)
    (case,) = study.cases()
    case_dir = tmp_path / "out" / "cases" / case.case_id
    assert summary(case_dir)["status"] == "ok" and summary(case_dir)["ranks"] == 2
    run(case.scene, tmp_path / "serial", quiet=True)
    assert_same_run(tmp_path / "serial", case_dir)


def test_too_many_ranks_for_the_gas_rows_is_bad_input(tmp_path, mpirun):
    """[parallel] gas = "slabs": each gas slab needs 2 cell rows, so 5 rows on 3 ranks is refused,
    exit status 2, one message."""
    data = {
        "domain": {"width": 0.01, "height": 0.05, "thickness": T},
        "particles": {"count": 20},
        "gas": {"inlet_velocity": 0.5, "cells": [2, 5]},
        "run": {"duration": 0.001},
        "parallel": {"gas": "slabs"},
    }
    proc = mpirun(3, "run", write_scene(tmp_path, "rows", data), "--out", tmp_path / "mpi", "--quiet",
                  expect=2)
    assert proc.stderr.count("too few for 3 ranks") == 1 and "use at most 2 ranks" in proc.stderr
