"""numerics.gas_substeps = "auto" (coupling.gas_phase.choose_substeps): the gas step is the largest
multiple of the DEM step within the stated criteria, a gas Courant number of 0.1 at the packed
bed's interstitial velocity U / 0.4 and a tenth of a particle's drag relaxation time m / K there.
Each check is the criterion itself: the chosen step meets the bound that decided it and one more
DEM step would break it."""

import math

import pytest

from fluidsweep import Scene, run
from fluidsweep.coupling.gas_phase import AUTO_COURANT, AUTO_RELAXATION, EPS_PACKED, choose_substeps
from fluidsweep.engine import Simulation
from fluidsweep.physics.drag import particle_drag_coefficient
from fluidsweep.scene import SceneError


def scene(**numerics):
    return Scene.from_dict({
        "name": "substeps",
        "domain": {"width": 0.02, "height": 0.06, "thickness": 0.001},
        "particles": {"count": 60},
        "gas": {"inlet_velocity": 1.2, "cells": [10, 30]},
        "numerics": {"stiffness_scale": 1e-3, **numerics},
        "run": {"settle_time": 0.002, "duration": 0.002, "output_interval": 0.001},
        "output": {"snapshots": False},
    })


def test_auto_is_the_default_and_the_courant_number_decides_for_mm_spheres():
    sc = scene()
    assert sc["numerics"]["gas_substeps"] == "auto"
    dt = Simulation(sc).dt
    k, rule = choose_substeps(sc, dt)
    courant = 1.2 / EPS_PACKED / 2e-3  # per second of gas step: u / dx, square 2 mm cells
    assert "Courant" in rule
    assert k * dt * courant <= AUTO_COURANT < (k + 1) * dt * courant
    assert k > 10  # 1 mm glass in air: the coupling interval spans many DEM steps


def test_the_drag_relaxation_time_decides_for_fine_particles():
    """50 um spheres at 5 cm/s: m / K of a packed bed is about 0.3 ms, so a tenth of it is shorter
    than the Courant bound (about 16 ms in these cells)."""
    sc = Scene.from_dict(scene().to_dict(), {"particles.radius": 2.5e-5, "particles.count": 200,
                                             "gas.inlet_velocity": 0.05})
    dt = Simulation(sc).dt
    k, rule = choose_substeps(sc, dt)
    r, u = 2.5e-5, 0.05 / EPS_PACKED
    mass = 2600.0 * 4.0 / 3.0 * math.pi * r**3
    tau = mass / particle_drag_coefficient(EPS_PACKED, u, r, 1.2, 1.8e-5, 0)
    assert "relaxation" in rule
    assert k * dt <= AUTO_RELAXATION * tau < (k + 1) * dt


def test_an_explicit_count_is_kept_and_bad_values_are_refused():
    sc = scene(gas_substeps=7)
    assert choose_substeps(sc, 1e-6) == (7, "set in the scene")
    for bad, text in (("fast", '"auto" or a whole number'), (0, "at least 1")):
        with pytest.raises(SceneError, match=text):
            scene(gas_substeps=bad)


def test_the_summary_records_the_choice(tmp_path):
    result = run(scene(), tmp_path / "run", quiet=True)
    s = result.summary
    assert s["gas_substeps"] > 10 and "Courant" in s["gas_substeps_rule"]
    assert s["gas_dt"] == pytest.approx(s["gas_substeps"] * s["dem_dt"], rel=1e-12)
