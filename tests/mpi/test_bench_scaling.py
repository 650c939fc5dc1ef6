"""`fluidsweep bench scaling --quick`: the command runs end to end on 1 to 3 ranks, and its byte
counts are the ones the exchange layer must send (bytes are exact; no time is asserted)."""

import pandas as pd
import pytest

from fluidsweep.cli import main
from fluidsweep.scene import Scene


def test_quick_scaling_bench(tmp_path, mpirun):
    assert main(["bench", "scaling", "--quick", "--out", str(tmp_path), "--max-ranks", "3",
                 "--rounds", "1", "--no-liggghts"]) == 0
    dem = pd.read_csv(tmp_path / "dem.csv")
    assert dem["mode"].tolist() == ["serial", "K-rank code", "2 ranks", "serial, two at once"]
    assert (dem["us_per_step"] > 0).all()
    strong = pd.read_csv(tmp_path / "strong.csv")
    assert strong["run"].tolist() == ["1 rank", "2 ranks", "2 ranks, gas on slabs", "serial, two at once"]
    assert strong["ranks"].tolist() == [1, 2, 2, 2] and (strong["ms_per_step"] > 0).all()
    volume = pd.read_csv(tmp_path / "bytes.csv").set_index("ranks")
    kinds = ("ghost refresh", "ghost lists", "migration", "reductions", "gas particles", "gas solve",
             "gas fields")
    assert all(volume.loc[1, f"{k} B/step (max)"] == 0 for k in kinds)  # one rank sends nothing
    steps = 60
    nx, ny = Scene.from_toml(next(tmp_path.glob("bed-600-*/scene.toml")))["gas"]["cells"]
    whole = 3 * nx * ny + ny * (nx + 1) + (ny + 1) * nx  # p, eps, eps_old; u_x; u_y
    for k in (2, 3):
        row = volume.loc[k]
        # the bed's 600 spheres split over the slabs, none of them owning all
        lo, hi = (int(n) for n in row["owned (min-max)"].split("-"))
        assert 0 < lo <= hi < 600 and lo * k <= 600 <= hi * k
        assert row["ghost refresh B/step (max)"] > 0 and row["gas particles B/step (max)"] > 0
        # reductions received: the step loop's (3 doubles: the worst overlap, the next drift's
        # displacement and box check), one a step and one each time it is entered (after a gas
        # step: at most gas steps + 1 entries); every gas step every rank's floor hits (k; the gas
        # step's own checks travel in its compiled gathers, "gas solve"); every list build every
        # rank's work (k, the rebalance check)
        loop = row["step reductions"]
        assert steps <= loop <= steps + row["gas steps"] + 1
        expected = 24 * loop + 8 * k * row["gas steps"] + 8 * k * row["rebuilds"]
        assert row["reductions B/step (max)"] * steps == pytest.approx(expected, rel=1e-12)
        # after each gas step a rank receives only the rows its particles sample, not the whole
        # grid's five fields (the exact rows: tests/mpi/test_parallel_gas.py)
        assert 0 < row["gas fields B/step (mean)"] * steps < 0.5 * row["gas steps"] * 8 * whole
    projection = pd.read_csv(tmp_path / "projection.csv")
    assert sorted(set(projection["p' solver"])) == ["banded", "multigrid"]
    assert (projection["p' solve ms"] > 0).all()
    assert (tmp_path / "scaling.md").read_text().count("## ") == 4
