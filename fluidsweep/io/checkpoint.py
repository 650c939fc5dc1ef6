"""Checkpoints: the whole `DemState`, written atomically, enough to continue a run bit for bit."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from fluidsweep.dem.state import DemState
from fluidsweep.io.files import atomic_path

FORMAT = 1


def write_checkpoint(path: str | Path, state: DemState, extra: dict) -> None:
    """Write `state` and scalar bookkeeping `extra` (JSON-able numbers) to `path`, atomically."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as h5:
        h5.attrs["format"] = FORMAT
        h5.attrs["step"] = state.step
        h5.attrs["time"] = state.time
        for key, value in extra.items():
            h5.attrs[key] = value
        g = h5.create_group("state")
        for name, array in state.arrays().items():
            g.create_dataset(name, data=array)


def read_checkpoint(path: str | Path) -> tuple[DemState, dict]:
    with h5py.File(path, "r") as h5:
        if h5.attrs.get("format") != FORMAT:
            raise ValueError(f"{path}: checkpoint format {h5.attrs.get('format')} is not {FORMAT}")
        arrays = {name: np.ascontiguousarray(d[...]) for name, d in h5["state"].items()}
        extra = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in h5.attrs.items()}
    state = DemState(**arrays, step=int(extra.pop("step")), time=float(extra.pop("time")))
    extra.pop("format")
    return state, extra
