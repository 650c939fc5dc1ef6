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
