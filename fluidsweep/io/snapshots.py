"""Snapshots in HDF5, ordered by particle id, with an XDMF sidecar that ParaView opens.

Layout (DESIGN.md): /time (S), /particles/{id, radius, color} (N), and
/particles/{position, velocity, angular_velocity} (S, N, 3); in a wet scene also
/particles/bridges (S, N), each particle's number of liquid bridges; with a conserved liquid
/particles/liquid (S, N), each particle's free liquid volume (m^3, its bridges' not included); with gas
/gas/{pressure, void_fraction, ux, uy} (S, ny, nx) at the cell centres (velocities averaged from the
faces; NaN before the gas starts) and the grid's spacing in /gas attributes.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from fluidsweep.io.files import write_text

SERIES = ("position", "velocity", "angular_velocity")
GAS_SERIES = ("pressure", "void_fraction", "ux", "uy")


def _gas_fields(gas, grid):
    """pressure, void fraction and the face velocities averaged to the centres; NaN without gas."""
    if gas is None:
        nan = np.full((grid.ny, grid.nx), np.nan)
        return nan, nan, nan, nan
    return gas.p, gas.eps, 0.5 * (gas.ux[:, :-1] + gas.ux[:, 1:]), 0.5 * (gas.uy[:-1] + gas.uy[1:])


class SnapshotWriter:
    """Appends one frame per output time; `truncate(k)` drops frames past k (used on resume).

    With `bridges=True` every frame also has each particle's bridge count, with `liquid=True` its
    liquid."""

    def __init__(self, path: str | Path, ids, radius, color, bridges: bool = False, gas_grid=None,
                 liquid: bool = False):
        self.path = Path(path)
        self.bridges = bridges
        self.liquid = liquid
        self.gas_grid = gas_grid
        order = np.argsort(ids)
        with h5py.File(self.path, "a") as h5:
            if "time" not in h5:
                n = len(ids)
                h5.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8")
                g = h5.create_group("particles")
                g["id"] = np.asarray(ids)[order]
                g["radius"] = np.asarray(radius)[order]
                g.create_dataset("color", data=np.asarray(color)[order])
                for name in SERIES:
                    g.create_dataset(
                        name, shape=(0, n, 3), maxshape=(None, n, 3), dtype="f8", chunks=(1, n, 3)
                    )
                if bridges:
                    g.create_dataset("bridges", shape=(0, n), maxshape=(None, n), dtype="i4",
                                     chunks=(1, n))
                if liquid:
                    g.create_dataset("liquid", shape=(0, n), maxshape=(None, n), dtype="f8",
                                     chunks=(1, n))
                if gas_grid is not None:
                    gg = h5.create_group("gas")
                    gg.attrs.update({"dx": gas_grid.dx, "dy": gas_grid.dy, "nx": gas_grid.nx,
                                     "ny": gas_grid.ny})
                    shape = (gas_grid.ny, gas_grid.nx)
                    for name in GAS_SERIES:
                        gg.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape), dtype="f8",
                                          chunks=(1, *shape))

    @property
    def frames(self) -> int:
        with h5py.File(self.path, "r") as h5:
            return h5["time"].shape[0]

    def truncate(self, frames: int) -> None:
        with h5py.File(self.path, "a") as h5:
            h5["time"].resize((frames,))
            for name in self._series():
                h5["particles"][name].resize(frames, axis=0)
            if self.gas_grid is not None:
                for name in GAS_SERIES:
                    h5["gas"][name].resize(frames, axis=0)

    def _series(self) -> tuple[str, ...]:
        return SERIES + ("bridges",) * self.bridges + ("liquid",) * self.liquid

    def append(self, t: float, ids, color, position, velocity, angular_velocity, bridges=None,
               gas=None, liquid=None) -> None:
        """One frame; `gas` is the GasState (None before the gas starts: NaN fields)."""
        order = np.argsort(ids)
        with h5py.File(self.path, "a") as h5:
            k = h5["time"].shape[0]
            h5["time"].resize((k + 1,))
            h5["time"][k] = t
            g = h5["particles"]
            g["color"][...] = np.asarray(color)[order]
            for name, data in zip(SERIES, (position, velocity, angular_velocity), strict=True):
                g[name].resize(k + 1, axis=0)
                g[name][k] = np.asarray(data)[order]
            if self.bridges:
                g["bridges"].resize(k + 1, axis=0)
                g["bridges"][k] = np.asarray(bridges)[order]
            if self.liquid:
                g["liquid"].resize(k + 1, axis=0)
                g["liquid"][k] = np.asarray(liquid)[order]
            if self.gas_grid is not None:
                for name, field in zip(GAS_SERIES, _gas_fields(gas, self.gas_grid), strict=True):
                    h5["gas"][name].resize(k + 1, axis=0)
                    h5["gas"][name][k] = field
        self.write_xdmf()

    def write_xdmf(self) -> None:
        """An XDMF 3 temporal collection of point clouds referencing the HDF5 datasets, and one of the
        gas grid (a 2D rectilinear mesh with cell data) where there is gas."""
        with h5py.File(self.path, "r") as h5:
            times = h5["time"][...]
            n = h5["particles/id"].shape[0]
        h5name = self.path.name
        steps = []
        for k, t in enumerate(times):

            def hyper(name, k=k):
                return (
                    f'<DataItem ItemType="HyperSlab" Dimensions="{n} 3" Type="HyperSlab">'
                    f'<DataItem Dimensions="3 3" Format="XML">{k} 0 0 1 1 1 1 {n} 3</DataItem>'
                    f'<DataItem Dimensions="{len(times)} {n} 3" NumberType="Float" Precision="8" '
                    f'Format="HDF">{h5name}:/particles/{name}</DataItem></DataItem>'
                )

            scalars = "".join(
                f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
                f'<DataItem Dimensions="{n}" NumberType="{typ}" Precision="{prec}" Format="HDF">'
                f"{h5name}:/particles/{name}</DataItem></Attribute>"
                for name, typ, prec in (
                    ("id", "Int", 8),
                    ("radius", "Float", 8),
                    ("color", "Int", 1),
                )
            )
            for name, typ, on in (("bridges", 'NumberType="Int" Precision="4"', self.bridges),
                                  ("liquid", 'NumberType="Float" Precision="8"', self.liquid)):
                if on:
                    scalars += (
                        f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
                        f'<DataItem ItemType="HyperSlab" Dimensions="{n}" Type="HyperSlab">'
                        f'<DataItem Dimensions="3 2" Format="XML">{k} 0 1 1 1 {n}</DataItem>'
                        f'<DataItem Dimensions="{len(times)} {n}" {typ} '
                        f'Format="HDF">{h5name}:/particles/{name}</DataItem></DataItem></Attribute>'
                    )
            vectors = "".join(
                f'<Attribute Name="{name}" AttributeType="Vector" Center="Node">{hyper(name)}'
                "</Attribute>"
                for name in ("velocity", "angular_velocity")
            )
            steps.append(
                f'<Grid Name="particles" GridType="Uniform"><Time Value="{float(t)!r}"/>'
                f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>'
                f'<Geometry GeometryType="XYZ">{hyper("position")}</Geometry>'
                f"{scalars}{vectors}</Grid>"
            )
        gas = self._gas_xdmf(times, h5name) if self.gas_grid is not None else ""
        text = (
            '<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
            '<Grid Name="snapshots" GridType="Collection" CollectionType="Temporal">\n'
            + "\n".join(steps)
            + "\n</Grid>" + gas + "</Domain></Xdmf>\n"
        )
        write_text(self.path.with_suffix(".xdmf"), text)

    def _gas_xdmf(self, times, h5name) -> str:
        g = self.gas_grid
        s = len(times)
        frames = []
        for k, t in enumerate(times):
            fields = "".join(
                f'<Attribute Name="{name}" AttributeType="Scalar" Center="Cell">'
                f'<DataItem ItemType="HyperSlab" Dimensions="{g.ny} {g.nx}" Type="HyperSlab">'
                f'<DataItem Dimensions="3 3" Format="XML">{k} 0 0 1 1 1 1 {g.ny} {g.nx}</DataItem>'
                f'<DataItem Dimensions="{s} {g.ny} {g.nx}" NumberType="Float" Precision="8" '
                f'Format="HDF">{h5name}:/gas/{name}</DataItem></DataItem></Attribute>'
                for name in GAS_SERIES
            )
            frames.append(
                f'<Grid Name="gas" GridType="Uniform"><Time Value="{float(t)!r}"/>'
                f'<Topology TopologyType="2DCoRectMesh" Dimensions="{g.ny + 1} {g.nx + 1}"/>'
                '<Geometry GeometryType="ORIGIN_DXDY">'
                '<DataItem Dimensions="2" NumberType="Float" Format="XML">0 0</DataItem>'
                f'<DataItem Dimensions="2" NumberType="Float" Format="XML">{g.dy!r} {g.dx!r}</DataItem>'
                f"</Geometry>{fields}</Grid>"
            )
        return ('\n<Grid Name="gas" GridType="Collection" CollectionType="Temporal">\n'
                + "\n".join(frames) + "\n</Grid>")
