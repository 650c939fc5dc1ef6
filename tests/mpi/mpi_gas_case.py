"""The gas cases of tests/mpi/test_parallel_gas.py, stepped on slabs: `mpiexec -n K python
tests/mpi/mpi_gas_case.py OUTFILE` writes (on rank 0) OUTFILE.npz with, per case, the gathered p, u_x,
u_y, the SIMPLE iterations and residual histories of every step, the row bounds used, and the
number of halo entries that differ from the gathered whole grid (0 when every halo is current).
Every case runs with each of the CONTROLS: SIMPLE, and PISO with 2 and 3 correctors (3 takes the
neighbour part twice, so the halos of du are exchanged between two neighbour parts too).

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
CONTROLS = {"simple": SimpleControls(), "piso": SimpleControls(algorithm="piso"),
            "piso3": SimpleControls(algorithm="piso", correctors=3)}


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


def main(outfile: str) -> None:
    from fluidsweep.parallel.comm import fail_all, world

    comm = world()
    try:
        results = {}
        for label, controls in CONTROLS.items():
            for name, make in CASES.items():
                case = make()
                res = run_slabs(case, comm, row_bounds(name, case["grid"].ny, comm.size), controls)
                if res is not None:
                    results.update({f"{label}/{name}/{key}": value for key, value in res.items()})
        if comm.root:
            np.savez(outfile, ranks=comm.size, **results)
    except Exception as exc:  # noqa: BLE001 - every rank must stop, not wait in a collective
        fail_all(comm, exc)


if __name__ == "__main__":
    main(sys.argv[1])
