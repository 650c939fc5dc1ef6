"""`fluidsweep bench coupled --quick`: the command runs end to end and its counters are the ones the
gas steps must show (no time is asserted: speed is measured by the bench itself, not by tests)."""

import pandas as pd

from fluidsweep.cli import main
from fluidsweep.coupling.gas_phase import choose_substeps
from fluidsweep.engine import Simulation


def test_quick_coupled_bench(tmp_path):
    assert main(["bench", "coupled", "--quick", "--rounds", "2", "--out", str(tmp_path)]) == 0
    rows = pd.read_csv(tmp_path / "coupled.csv").set_index("variant")
    assert list(rows.index) == ["dem", "simple", "piso"]
    assert (rows["wall_per_sim_s"] > 0).all() and rows.loc["dem", "ratio_to_dem"] == 1.0
    assert rows.loc["piso", "p_solves_per_gas_step"] == 2  # one predictor, two corrections
    assert rows.loc["simple", "p_solves_per_gas_step"] > 2  # outer iterations to 1e-6
    from fluidsweep.bench.coupled import settled, variant_scene

    base, _ = settled("bed-600", quick=True)
    scene = variant_scene(base, {"velocity": 1.2, "cells": [10, 64]}, "piso", "auto")
    assert rows.loc["piso", "substeps"] == choose_substeps(scene, Simulation(scene).dt)[0]


def test_quick_coupled_bench_wet_and_on_two_ranks(tmp_path, mpirun):
    """--wet adds a wet variant of each algorithm (its bridges form at the gas start, in the untimed
    startup), --ranks 1 2 times every variant also on 2 ranks under mpiexec from the same start."""
    argv = ["bench", "coupled", "--quick", "--algorithms", "piso", "--wet", "0.01", "--ranks", "1", "2",
            "--rounds", "1", "--out", str(tmp_path)]
    assert main(argv) == 0
    rows = pd.read_csv(tmp_path / "coupled.csv")
    assert list(zip(rows["variant"], rows["ranks"], strict=True)) == [
        (v, k) for k in (1, 2) for v in ("dem", "piso", "piso wet 0.01")
    ]
    assert (rows["wall_per_sim_s"] > 0).all()
    assert (rows.loc[rows["variant"] == "dem", "ratio_to_dem"] == 1.0).all()
    assert (rows.loc[rows["ranks"] == 1, "speedup"] == 1.0).all()
    from fluidsweep.scene import Scene

    wet = Scene.from_toml(tmp_path / "work-bed-600" / "piso-wet-0.01.toml")
    assert wet["liquid"]["surface_tension"] == 0.01 and wet["liquid"]["added_at"] == "gas"
