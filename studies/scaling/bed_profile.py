"""Where a bed's K-rank step goes, rank by rank (issues 12 and 20): a run directory's checkpoint
(the fluidised 20000-sphere bed of `bench scaling`, `bench-results/scaling/bed-20000-1.2`; or a
`bench coupled` start such as the thesis bed's) continued for --steps steps after --warmup, with
wall-clock wrappers around the stepper's stages: the DEM steps (their list builds apart), and in
each gas step the wait at its start (a barrier: the ranks' skew), the deposition (its messages
apart), the slab step, the field refresh and the drag state. --phases swaps in the step loop with
cycle counters (`kstep_profile.profile_loop`): kick and drift, the ghost refresh, the forces,
kick and look-ahead, and the reduction (the wait for the slower rank). Per rank it prints ms per
DEM step, its particles, list pairs, contacts (touching now) and slab faces.

    python studies/scaling/bed_profile.py BED [--serial] [--no-gas] [--phases]  # 1 rank
    mpiexec -n 2 python studies/scaling/bed_profile.py BED --phases              # the K-rank code

Without --serial, one rank runs the K-rank code (ParallelSimulation on a one-rank communicator).
The slab work model of `parallel.slabs` (PAIR_WORK, ACTIVE_PAIR_WORK) was fitted to the --phases
forces and kick rows of the 20000-sphere bed with --no-gas, in the decompositions of the old and
the new model. A timing is one run: compare runs made one after the other with nothing else busy.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from kstep_profile import PHASES, counter_hz, profile_loop, timed  # noqa: E402

from fluidsweep.io.checkpoint import read_checkpoint, read_gas_checkpoint
from fluidsweep.parallel.comm import mpi_world, world
from fluidsweep.scene import Scene

T = defaultdict(float)


def make(args, comm):
    scene = Scene.from_toml(args.bed / "scene.toml")
    state, _ = read_checkpoint(args.bed / "checkpoint.h5")
    gas = read_gas_checkpoint(args.bed / "checkpoint.h5")
    data = scene.to_dict()
    if args.no_gas:
        data.pop("gas", None)
        data["run"] = dict(data["run"], settle_time=0.0)
        gas = None
    overrides = {"parallel.gas": args.gas} | (
        {"numerics.gas_pressure_solver": args.solver} if args.solver else {}) | (
        {"parallel.rebalance_threshold": args.threshold} if args.threshold else {})
    scene = Scene.from_dict(data, overrides)
    if args.serial:
        from fluidsweep.engine import Simulation

        return Simulation(scene, state, gas)
    from fluidsweep.parallel.simulation import ParallelSimulation

    return ParallelSimulation(scene, state, gas, comm)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("bed", type=Path, help="a run directory: scene.toml and checkpoint.h5")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--warmup", type=int, default=100)
    p.add_argument("--serial", action="store_true", help="the serial engine (one rank)")
    p.add_argument("--no-gas", action="store_true", help="the DEM alone from the same state")
    p.add_argument("--phases", action="store_true", help="cycle counters in the step loop")
    p.add_argument("--solver", default="", help="numerics.gas_pressure_solver")
    p.add_argument("--threshold", type=float, default=0.0, help="parallel.rebalance_threshold")
    p.add_argument("--gas", default="replicated", choices=["replicated", "slabs"], help="parallel.gas")
    args = p.parse_args()
    comm = world()
    if not args.serial and comm.size == 1:
        comm = mpi_world()
    sim = make(args, comm)
    timed(sim, "dem_steps", T, "DEM steps")
    plain_gas = sim.gas_step

    def gas_step():
        t0 = time.perf_counter()
        comm.max_(np.zeros(1))
        T["skew (barrier)"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        plain_gas()
        T["gas step"] += time.perf_counter() - t0

    sim.gas_step = gas_step
    g = sim.gas
    if g is not None and args.serial:
        import fluidsweep.coupling.gas_phase as gp

        for name in ("step", "void_fraction", "gas_coefficients"):
            timed(gp, name, T)
        timed(g, "drag_state", T, "drag state")
    elif g is not None and args.gas == "replicated":
        timed(comm, "allgatherv", T, "particles gathered")
        timed(g, "advance", T, "whole gas step")
        timed(g, "drag_state", T, "drag state")
    elif g is not None:
        timed(comm, "exchange", T, "point-to-point messages")
        timed(g, "_deposit", T, "deposition")
        timed(g.slab, "step", T, "slab step")
        timed(g, "_sample_fields", T, "field refresh")
        timed(g, "drag_state", T, "drag state")
    if not args.serial:
        timed(sim.slab, "build", T, "list builds")
    t_phase = np.zeros(6)
    names, hz = ((), 1.0)
    if args.phases:
        profile_loop(sim, t_phase)
        names, hz = PHASES, counter_hz()
    sim.advance(args.warmup)
    T.clear()
    t_phase[:] = 0.0
    comm.max_(np.zeros(1))
    t0 = time.perf_counter()
    sim.advance(args.steps)
    comm.max_(np.zeros(1))
    T["total"] = time.perf_counter() - t0
    row = {k: round(1e3 * v / args.steps, 4) for k, v in T.items()}
    row |= {f"[{k}]": round(1e3 * v / hz / args.steps, 4) for k, v in zip(names, t_phase, strict=False)}
    if not args.serial:
        sl = sim.slab
        row |= {"particles": sl.n_own, "list pairs": len(sl.pairs), "contacts": int(sim._local_counts[0]),
                "faces": sl.slabs.bounds.round(4).tolist(), "rebalances": sl.rebalances}
    rows = comm.gather(row | {"rebuilds": sim.rebuilds})
    if comm.root:
        print(f"ms per DEM step over {args.steps} steps ([...]: the step loop's phases)")
        for r, each in enumerate(rows):
            print(f"rank {r}: " + ", ".join(f"{k} {v}" for k, v in each.items()), flush=True)


if __name__ == "__main__":
    main()
