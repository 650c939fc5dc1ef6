"""`fluidsweep bench scaling --quick`: the command runs end to end on 1 to 3 ranks, and its byte
counts are the ones the exchange layer must send (bytes are exact; no time is asserted)."""

import shutil

import pandas as pd
import pytest

from fluidsweep.cli import main

pytestmark = pytest.mark.skipif(shutil.which("mpiexec") is None, reason="needs mpiexec")


def test_quick_scaling_bench(tmp_path):
    assert main(["bench", "scaling", "--quick", "--out", str(tmp_path), "--max-ranks", "3",
                 "--rounds", "1"]) == 0
    strong = pd.read_csv(tmp_path / "strong.csv")
    assert strong["ranks"].tolist() == [1, 2] and (strong["ms_per_step"] > 0).all()
    volume = pd.read_csv(tmp_path / "bytes.csv").set_index("ranks")
    kinds = ("ghost refresh", "ghost lists", "migration", "reductions", "gas particles")
    assert all(volume.loc[1, f"{k} B/step (max)"] == 0 for k in kinds)  # one rank sends nothing
    steps, n = 60, 600
    for k in (2, 3):
        row = volume.loc[k]
        assert row["ghost refresh B/step (max)"] > 0
        # two reductions a step: the displacement and failure flag (2 doubles), the worst overlap
        assert row["reductions B/step (max)"] == pytest.approx(24, abs=1)
        # each gas step every rank sends its own particles once: id, x, v, radius = 64 bytes each,
        # plus a few hundred bytes of pickle framing per message
        total = row["gas particles B/step (mean)"] * k * steps
        assert total == pytest.approx(row["gas steps"] * n * 64, rel=0.03)
    assert (tmp_path / "scaling.md").read_text().count("## ") == 3
