"""Readers of the files a run and a study write (DESIGN.md, "Run directory"), as plain Python and
pandas objects: what a later process reads without the code that wrote them."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd


def read_summary(run_dir: str | Path) -> dict:
    """summary.json of a run directory."""
    return json.loads((Path(run_dir) / "summary.json").read_text())


def read_scene(run_dir: str | Path) -> dict:
    """scene.toml of a run directory: the resolved scene as the TOML's tables (FileNotFoundError;
    tomllib.TOMLDecodeError, a ValueError, for a file that is not TOML)."""
    return tomllib.loads((Path(run_dir) / "scene.toml").read_text())


def read_timeseries(run_dir: str | Path) -> pd.DataFrame:
    """timeseries.parquet of a run directory."""
    return pd.read_parquet(Path(run_dir) / "timeseries.parquet")


def read_table(path: str | Path) -> pd.DataFrame | None:
    """A parquet table (results, timeseries, umf, mixing of a study), or None where there is none."""
    path = Path(path)
    return pd.read_parquet(path) if path.is_file() else None


def read_snapshots(path: str | Path, series=("position",)) -> dict[str, np.ndarray]:
    """A snapshots.h5: /time (S), the particles' radius and color (N), and the per-snapshot particle
    `series` (S, N, 3), e.g. position, velocity, angular_velocity."""
    import h5py

    with h5py.File(path, "r") as h5:
        out = {"time": h5["time"][...]}
        for name in ("radius", "color", *series):
            out[name] = h5[f"particles/{name}"][...]
    return out
