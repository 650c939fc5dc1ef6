"""`fluidsweep bench coupled`: what the gas adds to the cost of a run, measured side by side.

Two beds of 1 mm glass spheres (E x 1e-3, as the studies run them):
- bed-600: 600 spheres in 20 x 128 x 1 mm, 10 x 64 gas cells, U = 1.2 m/s, poured and settled
  for 0.15 s with the gas off;
- thesis: the thesis bed (2000 spheres, 30 x 510 x 1 mm), 10 x 170 cells, U = 1.0 m/s, from the
  settled bed of studies/umf-dry (`thesis-bed-settled.toml`, poured and settled 0.3 s gas off).
Variants of each bed: `dem` (no [gas] table: the DEM alone on the settled bed), and the gas with
each algorithm of `--algorithms` (numerics.gas_algorithm; gas_substeps `--substeps`, default
"auto"; the other gas numerics at their defaults), dry and, for each surface tension of `--wet`,
wet (the liquid added at the gas start, `liquid.added_at = "gas"`, so the startup forms the
bridges). `--ranks 1 2` runs every variant also on K ranks: a worker under mpiexec
(`ParallelSimulation`, compiled in its constructor, untimed) times the same window from the same
start, written to a checkpoint. `--liggghts` adds LIGGGHTS 3.8 on the same settled bed, the DEM
alone (it has no gas), on 1 and 2 ranks, at fluidsweep's E and dt (the decks of
FLUIDSWEEP_LIGGGHTS_DECKS, `bench.liggghts`). Every gas variant first runs `--startup` s of
gas from the settled bed, untimed (the plug's lift and collapse; it also compiles every kernel),
and each timed round starts a fresh `Simulation` from that state (from the settled bed for
`dem`), so a round times `--window` s of a bubbling bed. Rounds interleave the variants (each
round starts with the next), and the table gives the median wall time per simulated second, the
ratio to `dem`, the rounds' spread, and the gas steps' own share: wall time in `GasPhase.step`
(deposition, the gas solve and the field refresh) per gas step, per cell and per pressure solve
(SIMPLE: one per iteration; PISO: one per corrector).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from fluidsweep.engine import Simulation
from fluidsweep.io.tables import markdown, write_csv
from fluidsweep.scene import Scene

SETTLED_THESIS = Path(__file__).resolve().parents[2] / "studies" / "umf-dry" / "thesis-bed-settled.toml"
BEDS = {
    "bed-600": {"velocity": 1.2, "cells": [10, 64]},
    "thesis": {"velocity": 1.0, "cells": [10, 170]},
}
QUICK_BEDS = {"bed-600": {"velocity": 1.2, "cells": [10, 64]}}


def bed_600(count: int = 600) -> Scene:
    return Scene.from_dict({
        "name": f"bench-coupled-{count}",
        "domain": {"width": 0.02, "height": 0.128, "thickness": 0.001},
        "particles": {"count": count},
        "numerics": {"stiffness_scale": 1e-3},
        "run": {"settle_time": 0.15, "duration": 0.0},
        "output": {"snapshots": False},
    })


def settled(bed: str, quick: bool):
    """(the bed's gas-off scene as a dict, its settled DEM state)."""
    if bed == "thesis":
        scene = Scene.from_toml(SETTLED_THESIS)
        sim = Simulation(scene)
        return scene.to_dict(), sim.state
    scene = bed_600(120 if quick else 600)
    if quick:
        scene = Scene.from_dict(scene.to_dict(), {"run.settle_time": 0.02})
    sim = Simulation(scene)
    sim.advance(round(scene["run"]["settle_time"] / sim.dt))
    sim.state.step, sim.state.time = 0, 0.0  # the variants' gas (and liquid) start here, at t = 0
    return scene.to_dict(), sim.state


def variant_scene(base: dict, spec: dict | None, algorithm: str, substeps: int, gamma: float = 0.0) -> Scene:
    data = copy.deepcopy(base)
    data["run"] = dict(data["run"], settle_time=0.0)
    data["particles"].pop("positions", None)
    data["particles"].pop("velocities", None)
    if spec is not None:
        data["gas"] = {"inlet_velocity": spec["velocity"], "cells": spec["cells"], "startup_time": 0.0}
        data["numerics"] = dict(data["numerics"], gas_algorithm=algorithm,
                                gas_substeps=substeps if substeps == "auto" else int(substeps))
    if gamma > 0:
        data["liquid"] = dict(data.get("liquid") or {}, surface_tension=gamma, added_at="gas")
    return Scene.from_dict(data)


def variants_of(base: dict, spec: dict, args) -> dict[str, Scene]:
    """The bed's variants by name: dem, then each algorithm dry and wet at each `--wet` gamma."""
    variants = {"dem": variant_scene(base, None, "simple", args.substeps)}
    for algorithm in args.algorithms:
        variants[algorithm] = variant_scene(base, spec, algorithm, args.substeps)
        for gamma in args.wet:
            wet = variant_scene(base, spec, algorithm, args.substeps, gamma)
            variants[f"{algorithm} wet {gamma:g}"] = wet
    return variants


class GasClock:
    """Wall time spent in the gas steps of one simulation (wraps its GasPhase.step, or on K ranks
    its step_spread)."""

    def __init__(self, sim):
        self.seconds, self.steps = 0.0, 0
        if sim.gas is None:
            return
        name = "step_spread" if hasattr(sim.gas, "step_spread") else "step"
        inner = getattr(sim.gas, name)

        def timed(*args):
            t0 = time.perf_counter()
            result = inner(*args)
            self.seconds += time.perf_counter() - t0
            self.steps += 1
            return result

        setattr(sim.gas, name, timed)


def start(scene: Scene, state, startup: float):
    """The state a variant's rounds start from: the settled bed, after `startup` s of gas."""
    sim = Simulation(scene, copy.deepcopy(state))
    if sim.gas is not None:
        sim.advance(max(1, round(startup / sim.dt)))
    return sim.state, (copy.deepcopy(sim.gas.state) if sim.gas is not None else None)


def time_round(scene: Scene, start_state, window: float) -> dict:
    dem, gas_state = start_state
    sim = Simulation(scene, copy.deepcopy(dem), copy.deepcopy(gas_state))
    return timed_advance(sim, window)


def timed_advance(sim, window: float, comm=None) -> dict:
    """Advance `sim` by `window` s and time it (between barriers on K ranks): the row's numbers."""
    clock = GasClock(sim)
    steps = max(1, round(window / sim.dt))
    iterations0 = sim.gas.state.iterations if sim.gas is not None and sim.gas.active else 0
    if comm is not None:
        comm.max_(np.zeros(1))
    t0 = time.perf_counter()
    sim.advance(steps)
    if comm is not None:
        comm.max_(np.zeros(1))
    wall = time.perf_counter() - t0
    row = {"wall_per_sim_s": wall / (steps * sim.dt), "dem_dt_s": sim.dt, "steps": steps}
    if comm is not None:  # K ranks: the gas steps' share only (its state lives on the slabs)
        if sim.gas is not None:
            row |= {"substeps": sim.gas.substeps, "gas_share": clock.seconds / wall}
        return row
    if sim.gas is not None:
        g = sim.gas
        solves = g.state.iterations - iterations0
        cells = g.grid.nx * g.grid.ny
        row |= {"substeps": g.substeps, "gas_share": clock.seconds / wall, "gas_steps": clock.steps,
                "gas_step_ms": 1e3 * clock.seconds / clock.steps,
                "gas_ns_per_cell_step": 1e9 * clock.seconds / clock.steps / cells,
                "p_solves_per_gas_step": solves / clock.steps,
                "gas_us_per_solve": 1e6 * clock.seconds / max(solves, 1)}
    return row


def worker(scene_file: Path, start_file: Path, window: float, result: Path) -> None:
    """Under mpiexec: time `window` s of the scene from the checkpoint `start_file` on K ranks,
    after one untimed gas interval (numba loads or compiles the slab kernels at their first call)."""
    from fluidsweep.io.checkpoint import read_checkpoint, read_gas_checkpoint
    from fluidsweep.parallel.comm import world
    from fluidsweep.parallel.simulation import ParallelSimulation

    comm = world()
    if comm.size == 1:  # the K-rank code on one rank, not the serial engine
        from fluidsweep.parallel.comm import mpi_world

        comm = mpi_world()
    state, _ = read_checkpoint(start_file)
    sim = ParallelSimulation(Scene.from_toml(scene_file), state, read_gas_checkpoint(start_file), comm)
    sim.advance(sim.gas.substeps if sim.gas is not None else 1)  # untimed: the gas kernels' first call
    row = timed_advance(sim, window, comm)
    if comm.root:
        result.write_text(json.dumps(row))


def time_ranks(scene: Scene, start_state, window: float, k: int, work: Path, name: str) -> dict:
    """One round of a variant on k ranks (`worker` under mpiexec), from the variant's start."""
    from fluidsweep.bench.scaling import mpiexec
    from fluidsweep.io.checkpoint import write_checkpoint

    tag = name.replace(" ", "-")
    scene_file, start_file, result = work / f"{tag}.toml", work / f"{tag}-start.h5", work / f"{tag}-{k}.json"
    if not start_file.is_file():
        scene_file.write_text(scene.to_toml())
        write_checkpoint(start_file, start_state[0], {}, start_state[1])
    mpiexec(k, ["-m", "fluidsweep.bench.coupled", scene_file, start_file, window, result])
    return json.loads(result.read_text())


def liggghts_rows(base: dict, state, dt: float, steps: int, rounds: int, work: Path) -> list[dict]:
    """LIGGGHTS on the settled bed (DEM alone; E, dt and skin of fluidsweep's scene) on 1 and 2
    ranks, interleaved rounds: the median wall time per simulated second of each."""
    from fluidsweep.bench import liggghts

    p, d, n = base["particles"], base["domain"], base["numerics"]
    youngs = p["youngs_modulus"] * n["stiffness_scale"]
    data = liggghts.write_data(work / "settled.data", state.x, p["radius"], p["density"],
                               (d["width"], d["height"], d["thickness"]))
    skin = n["neighbor_skin"] * 2 * p["radius"]
    times = {1: [], 2: []}
    for r in range(rounds):
        for k in (1, 2) if r % 2 == 0 else (2, 1):
            m = liggghts.run_liggghts(data, E=youngs, dt=dt, skin=skin, width=d["width"], nrun=steps,
                                      ranks=k, workdir=work / f"liggghts-{k}")
            times[k].append(m["loop_time_s"] / (steps * dt))
            print(f"LIGGGHTS {k} rank(s) round {r + 1}/{rounds}: {times[k][-1]:8.1f} s/s", flush=True)
    return [{"variant": "LIGGGHTS (DEM alone)", "ranks": k, "wall_per_sim_s": statistics.median(t),
             "spread_percent": 100.0 * (max(t) - min(t)) / statistics.median(t), "steps": steps,
             "dem_dt_s": dt} for k, t in times.items()]


COLUMNS = {
    "bed": "bed", "variant": "variant", "ranks": "ranks", "substeps": "gas substeps",
    "wall_per_sim_s": "wall s / simulated s (median)",
    "ratio_to_dem": "ratio to DEM alone", "speedup": "speed-up over 1 rank",
    "spread_percent": "spread (%)", "gas_share": "gas share",
    "gas_step_ms": "ms / gas step", "gas_ns_per_cell_step": "ns / cell / gas step",
    "p_solves_per_gas_step": "p' solves / gas step", "gas_us_per_solve": "gas us / p' solve",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--beds", nargs="+", choices=sorted(BEDS), help="beds (default: both)")
    p.add_argument("--algorithms", nargs="+", default=["simple", "piso"], choices=["simple", "piso"])
    p.add_argument("--wet", nargs="*", type=float, default=[], metavar="GAMMA",
                   help="surface tensions (N/m) of wet gas variants (liquid added at the gas start)")
    p.add_argument("--ranks", nargs="+", type=int, default=[1], metavar="K",
                   help="ranks of every variant (default 1; > 1 under mpiexec), e.g. --ranks 1 2")
    p.add_argument("--liggghts", action="store_true",
                   help="LIGGGHTS rows on the same settled bed (DEM alone, 1 and 2 ranks; needs its decks)")
    p.add_argument("--substeps", default="auto",
                   help='numerics.gas_substeps of the gas variants: "auto" (the default) or a count')
    p.add_argument("--startup", type=float, default=0.1, help="untimed gas before the rounds, s")
    p.add_argument("--window", type=float, default=0.02, help="simulated time per round, s")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    p.add_argument("--quick", action="store_true", help="120 spheres, tiny windows (tests, not numbers)")
    p.add_argument("--out", default="bench-results/coupled", help="folder for the CSV and MD")


def main(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    beds = QUICK_BEDS if args.quick else {k: BEDS[k] for k in (args.beds or BEDS)}
    startup, window = (0.002, 0.001) if args.quick else (args.startup, args.window)
    if any(k < 1 for k in args.ranks):
        raise SystemExit(f"--ranks {args.ranks}: rank counts must be >= 1")
    rows = []
    for bed, spec in beds.items():
        base, state = settled(bed, args.quick)
        variants = variants_of(base, spec, args)
        starts = {name: start(scene, state, startup) for name, scene in variants.items()}
        runs_of = [(name, k) for k in sorted(set(args.ranks)) for name in variants]
        samples: dict[tuple, list[dict]] = {run: [] for run in runs_of}
        work = out / f"work-{bed}"
        work.mkdir(exist_ok=True)
        for r in range(args.rounds):
            for name, k in runs_of[r % len(runs_of):] + runs_of[:r % len(runs_of)]:
                if k == 1:
                    m = time_round(variants[name], starts[name], window)
                else:
                    m = time_ranks(variants[name], starts[name], window, k, work, name)
                samples[(name, k)].append(m)
                print(f"{bed} round {r + 1}/{args.rounds} {name:6s} {k} rank(s): "
                      f"{m['wall_per_sim_s']:8.1f} s/s", flush=True)
        med = {run: statistics.median(m["wall_per_sim_s"] for m in runs) for run, runs in samples.items()}
        for (name, k), runs in samples.items():
            times = [m["wall_per_sim_s"] for m in runs]
            rows.append({"bed": bed, "variant": name, "ranks": k, "n": state.n, **runs[-1],
                         "wall_per_sim_s": med[(name, k)], "ratio_to_dem": med[(name, k)] / med[("dem", k)],
                         "speedup": med[(name, 1)] / med[(name, k)] if (name, 1) in med else math.nan,
                         "spread_percent": 100.0 * (max(times) - min(times)) / med[(name, k)],
                         "window_s": window, "rounds": args.rounds, "substeps": runs[-1].get("substeps")})
        if args.liggghts:
            dt = Simulation(variants["dem"], copy.deepcopy(state)).dt
            steps = max(1, round(window / dt))
            for row in liggghts_rows(base, state, dt, steps, args.rounds, work):
                dem1 = med.get(("dem", row["ranks"]), math.nan)
                rows.append({"bed": bed, "n": state.n, **row, "ratio_to_dem": row["wall_per_sim_s"] / dem1,
                             "window_s": window, "rounds": args.rounds})
    table = markdown(rows, COLUMNS)
    write_csv(out / "coupled.csv", rows)
    (out / "coupled.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "coupled.md").write_text(table + "\n")
    print(f"\n{table}\nwritten: {out / 'coupled.csv'}, {out / 'coupled.md'}")
    return 0


if __name__ == "__main__":
    worker(Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3]), Path(sys.argv[4]))
