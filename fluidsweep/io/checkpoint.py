"""Checkpoints: the whole `DemState` (and the `GasState` where there is gas), written atomically,
enough to continue a run bit for bit."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from fluidsweep.dem.state import DemState
from fluidsweep.gas.grid import GasState
from fluidsweep.io.files import atomic_path

FORMAT = 2
GAS_ARRAYS = ("p", "ux", "uy", "eps", "eps_old")
GAS_SCALARS = ("time", "steps", "iterations", "last_iterations")


def write_checkpoint(path: str | Path, state: DemState, extra: dict, gas: GasState | None = None) -> None:
    """Write `state`, the gas state if any, and scalar bookkeeping `extra` (JSON-able) to `path`,
    atomically."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as h5:
        h5.attrs["format"] = FORMAT
        h5.attrs["step"] = state.step
        h5.attrs["time"] = state.time
        for key, value in extra.items():
            h5.attrs[key] = value
        g = h5.create_group("state")
        for name, array in state.arrays().items():
            g.create_dataset(name, data=array)
        if gas is not None:
            gg = h5.create_group("gas")
            for name in GAS_ARRAYS:
                gg.create_dataset(name, data=getattr(gas, name))
            for name in GAS_SCALARS:
                gg.attrs[name] = getattr(gas, name)


def read_checkpoint(path: str | Path) -> tuple[DemState, dict]:
    with h5py.File(path, "r") as h5:
        if h5.attrs.get("format") != FORMAT:
            raise ValueError(f"{path}: checkpoint format {h5.attrs.get('format')} is not {FORMAT}")
        arrays = {name: np.ascontiguousarray(d[...]) for name, d in h5["state"].items()}
        extra = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in h5.attrs.items()}

    state = DemState(**arrays, step=int(extra.pop("step")), time=float(extra.pop("time")))
    extra.pop("format")
    return state, extra


def read_gas_checkpoint(path: str | Path) -> GasState | None:
    """The gas state of a checkpoint, or None if the run had no gas running when it was written."""
    with h5py.File(path, "r") as h5:
        if "gas" not in h5:
            return None
        g = h5["gas"]
        return GasState(**{name: np.ascontiguousarray(g[name][...]) for name in GAS_ARRAYS},
                        time=float(g.attrs["time"]), steps=int(g.attrs["steps"]),
                        iterations=int(g.attrs["iterations"]),
                        last_iterations=int(g.attrs["last_iterations"]))
