"""The gas cases of tests/mpi/test_parallel_gas.py, stepped on slabs: `mpiexec -n K python
tests/mpi/mpi_gas_case.py OUTFILE [LABELS]` writes (on rank 0) OUTFILE.npz with, per case, the
gathered p, u_x, u_y, the SIMPLE iterations and residual histories of every step, the row bounds used, and the
number of halo entries that differ from the gathered whole grid (0 when every halo is current).
Every case runs with each of the CONTROLS: SIMPLE, and PISO with 2 and 3 correctors (3 takes the
neighbour part twice, so the halos of du are exchanged between two neighbour parts too), with the
banded p' solve of the gathered system, and SIMPLE and PISO 3 with the split multigrid one
(`gas.mg_slabs`); LABELS (comma-separated names of CONTROLS) runs only those.

The cases (also imported by the test for the serial reference):
- channel: eps = 1, no drag, 8 x 40 cells, 2 steps from rest with inlet 0.1 m/s (Re = 68);
- bed: 10 x 48 cells, eps a smooth field in [0.41, 0.99] moving between steps (eps_old != eps),
  drag K = 2e4 (1 - eps_f) + 500 N s/m^4 on the faces with a smooth solids velocity, inlet 1 m/s,
  gravity, 5 steps; eps_old is given in the first step and left to the default afterwards.
"""

import sys

import numpy as np

from fluidsweep.gas.grid import GasState, Grid, x_face_average, y_face_average
from fluidsweep.gas.solver import GasProperties, SimpleControls, step


def channel():
    grid = Grid(8, 40, 0.01, 0.05, 0.001)
    props = GasProperties(1.23, 1.8e-5, 0.1, gravity=0.0)
    steps = [{"eps": np.ones((grid.ny, grid.nx))} for _ in range(2)]
    return {"grid": grid, "props": props, "dt": 5e-3, "state": GasState.new(grid, 1.0, 0.0), "steps": steps}


def bed():
    grid = Grid(10, 48, 0.03, 0.144, 0.002)
    props = GasProperties(1.23, 1.8e-5, 1.0)
    x, y = np.meshgrid(grid.x_centres / grid.width, grid.y_centres / grid.height)

    def eps(n):
        return 0.7 + 0.29 * np.sin(2 * np.pi * x + 0.7 * n) * np.cos(3 * np.pi * y - 0.4 * n)

    steps = []
    for n in range(1, 6):
        e = eps(n)
        kx = 2e4 * (1 - x_face_average(e)) + 500.0
        ky = 2e4 * (1 - y_face_average(e)) + 500.0
        xf, yc = np.meshgrid(grid.x_faces / grid.width, grid.y_centres / grid.height)
        xc, yf = np.meshgrid(grid.x_centres / grid.width, grid.y_faces / grid.height)
        steps.append({"eps": e, "eps_old": eps(0) if n == 1 else None, "K_x": kx, "K_y": ky,
                      "Kvs_x": kx * 0.02 * np.sin(np.pi * yc + n) * np.sin(np.pi * xf),
                      "Kvs_y": ky * 0.05 * np.cos(2 * np.pi * xc + 0.3 * n) * (1 + yf)})
    state = GasState.new(grid, eps(0), 1.0)
    return {"grid": grid, "props": props, "dt": 1e-3, "state": state, "steps": steps}


CASES = {"channel": channel, "bed": bed}

# The coupled case (`parallel.gas_phase.SlabGasPhase` against `coupling.gas_phase.GasPhase`): 400
# spheres of R = 1 mm in the lower half of a 6 x 60 cell column and 12 in the freeboard, split over
# the ranks by height (the DEM's slabs, not the gas's rows), moved by up to 0.3 cells between the
# gas steps (so some leave their slab, as between list builds). The root's whole state is gathered
# at every step until `sync` is first called (after step SYNC_AFTER), then only at `sync`.
COUPLED_STEPS, SYNC_AFTER, DEM_DT = 4, 2, 1e-5


def coupled():
    from fluidsweep.scene import Scene

    scene = Scene.from_dict({
        "name": "coupled", "domain": {"width": 0.036, "height": 0.3, "thickness": 0.002},
        "particles": {"count": 412, "radius": 1e-3}, "gas": {"inlet_velocity": 1.0, "cells": [6, 60]},
        "numerics": {"gas_substeps": 20}, "run": {"duration": 0.01}})
    rng = np.random.default_rng(7)
    n, r = 412, 1e-3
    x = np.column_stack([rng.uniform(r, 0.036 - r, n), np.concatenate([rng.uniform(r, 0.14, 400),
                         rng.uniform(0.15, 0.29, 12)]), np.full(n, 1e-3)])
    moves = [(rng.uniform(-1.5e-3, 1.5e-3, (n, 3)) * [1, 1, 0], rng.normal(0, 0.1, (n, 3)))
             for _ in range(COUPLED_STEPS + 1)]
    return {"scene": scene, "x": x, "radius": np.full(n, r), "ids": np.arange(n), "moves": moves}


def coupled_positions(case: dict):
    """(x, v) at the gas start and at each gas step after it."""
    x = case["x"].copy()
    out = []
    for dx, v in case["moves"]:
        x = np.clip(x + dx, 1e-3, [0.035, 0.299, 1e-3])
        out.append((x.copy(), v))
    return out


def run_coupled_serial(case: dict) -> dict:
    from fluidsweep.coupling.gas_phase import GasPhase

    gas = GasPhase(case["scene"], DEM_DT)
    (x, v), *later = coupled_positions(case)
    drag = [gas.start(x, v, case["radius"])]
    for x, v in later:
        drag.append(gas.step(x, v, case["radius"], drag[-1][:, 0]))
    s = gas.state
    return {"drag": np.array(drag), "p": s.p, "ux": s.ux, "uy": s.uy, "eps": s.eps, "eps_old": s.eps_old}


def run_coupled_slabs(case: dict, comm, mode: str = "slabs") -> dict | None:
    """The coupled case on the ranks of comm ([parallel] gas = mode): the drag states in id order,
    the root's state, the bytes of gas fields each rank received at each step and the cell rows
    its particles spanned."""
    from fluidsweep.parallel.gas_phase import spread_gas_phase

    gas = spread_gas_phase(case["scene"], DEM_DT, comm, mode)
    positions = coupled_positions(case)
    y0 = positions[0][0][:, 1]
    faces = np.quantile(y0, np.linspace(0, 1, comm.size + 1)[1:-1])
    mine = np.searchsorted(faces, y0, side="right") == comm.rank
    ids, radius = case["ids"][mine], case["radius"][mine]
    comm.counting = True
    drag, received, fresh = [], [], []
    for n, (x, v) in enumerate(positions):
        comm.received.clear()
        if n == 0:
            d = gas.start_spread(ids, x[mine], v[mine], radius)
        else:
            d = gas.step_spread(ids, x[mine], v[mine], radius, d[:, 0])
        received.append(comm.received["gas fields"] if n else 0)
        fresh.append(gas.state.p is not None)
        if n == SYNC_AFTER:
            gas.sync()
        drag.append(d)
    comm.counting = False
    gas.sync()
    rows = np.floor(np.array([x[mine, 1] for x, _ in positions[1:]]) / gas.grid.dy)
    span = int(rows.max() - rows.min() + 1) if mine.any() else 0
    parts = comm.gather((ids, np.array(drag), received, span, fresh))
    if not comm.root:
        return None
    order = np.argsort(np.concatenate([p[0] for p in parts]))
    s = gas.state
    return {"drag": np.concatenate([p[1] for p in parts], axis=1)[:, order], "p": s.p, "ux": s.ux, "uy": s.uy,
            "eps": s.eps, "eps_old": s.eps_old, "received": np.array([p[2] for p in parts]),
            "span": np.array([p[3] for p in parts]), "fresh": np.array([p[4] for p in parts])}
CONTROLS = {"simple": SimpleControls(), "piso": SimpleControls(algorithm="piso"),
            "piso3": SimpleControls(algorithm="piso", correctors=3),
            "simple-mg": SimpleControls(pressure_solver="multigrid"),
            "piso3-mg": SimpleControls(algorithm="piso", correctors=3, pressure_solver="multigrid")}


def row_bounds(case: str, ny: int, k: int) -> list:
    """Uneven slabs with odd first rows (the red-black colours start shifted); the channel's 4 ranks
    get 2-row slabs at both ends."""
    if case == "channel" and k == 4:
        return [0, 2, 21, ny - 2, ny]
    return [0] + [round(r * ny / k) + r % 2 for r in range(1, k)] + [ny]


def run_serial(case: dict, controls: SimpleControls) -> dict:
    state = GasState(**{k: getattr(case["state"], k).copy() for k in ("p", "ux", "uy", "eps", "eps_old")})
    reports = [step(case["grid"], state, case["dt"], case["props"], controls=controls, **inputs)
               for inputs in case["steps"]]
    return {"p": state.p, "ux": state.ux, "uy": state.uy, "iterations": [r.iterations for r in reports],
            "history": np.concatenate([r.history for r in reports])}


def run_slabs(case: dict, comm, bounds, controls: SimpleControls) -> dict | None:
    from fluidsweep.parallel.gas_slabs import GasSlab

    slab = GasSlab.from_state(case["grid"], case["state"], comm, bounds)
    L = slab.layout
    reports = []
    for inputs in case["steps"]:
        own = {}
        for name, field in inputs.items():
            if field is not None:
                own[name] = L.own_y_faces(field) if name in ("K_y", "Kvs_y") else L.own_cells(field)
        reports.append(slab.step(case["dt"], case["props"], controls=controls, **own))
    whole = comm.bcast(slab.gather())
    halo = sum(int(np.sum(getattr(slab, name) != L.local_cells(getattr(whole, name))))
               for name in ("p", "ux", "eps", "eps_old"))
    halo += int(np.sum(slab.uy != L.local_y_faces(whole.uy)))
    halo = int(comm.sum_(np.array([halo]))[0])
    if not comm.root:
        return None
    return {"p": whole.p, "ux": whole.ux, "uy": whole.uy, "iterations": [r.iterations for r in reports],
            "history": np.concatenate([r.history for r in reports]), "halo_mismatches": halo,
            "bounds": np.array(bounds)}


def main(outfile: str, labels: list[str]) -> None:
    from fluidsweep.parallel.comm import fail_all, world

    comm = world()
    try:
        results = {}
        for label in labels:
            controls = CONTROLS[label]
            for name, make in CASES.items():
                case = make()
                res = run_slabs(case, comm, row_bounds(name, case["grid"].ny, comm.size), controls)
                if res is not None:
                    results.update({f"{label}/{name}/{key}": value for key, value in res.items()})
        for mode in ("slabs", "replicated"):
            res = run_coupled_slabs(coupled(), comm, mode)
            if res is not None:
                results.update({f"coupled-{mode}/{key}": value for key, value in res.items()})
        if comm.root:
            np.savez(outfile, ranks=comm.size, **results)
    except Exception as exc:  # noqa: BLE001 - every rank must stop, not wait in a collective
        fail_all(comm, exc)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2].split(",") if len(sys.argv) > 2 else list(CONTROLS))
