"""`fluidsweep bench coupled`: what the gas adds to the cost of a run, measured side by side.

Two beds of 1 mm glass spheres (E x 1e-3, as the studies run them):
- bed-600: 600 spheres in 20 x 128 x 1 mm, 10 x 64 gas cells, U = 1.2 m/s, poured and settled
  for 0.15 s with the gas off;
- thesis: the thesis bed (2000 spheres, 30 x 510 x 1 mm), 10 x 170 cells, U = 1.0 m/s, from the
  settled bed of studies/umf-dry (`thesis-bed-settled.toml`, poured and settled 0.3 s gas off).
Variants of each bed: `dem` (no [gas] table: the DEM alone on the settled bed), and the gas with
each algorithm of `--algorithms` (numerics.gas_algorithm; gas_substeps `--substeps`, default
"auto"; the other gas numerics at their defaults). Every gas variant first runs `--startup` s of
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
import statistics
import time
from pathlib import Path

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
    return scene.to_dict(), sim.state


def variant_scene(base: dict, spec: dict | None, algorithm: str, substeps: int) -> Scene:
    data = copy.deepcopy(base)
    data["run"] = dict(data["run"], settle_time=0.0)
    data["particles"].pop("positions", None)
    data["particles"].pop("velocities", None)
    if spec is not None:
        data["gas"] = {"inlet_velocity": spec["velocity"], "cells": spec["cells"], "startup_time": 0.0}
        data["numerics"] = dict(data["numerics"], gas_algorithm=algorithm,
                                gas_substeps=substeps if substeps == "auto" else int(substeps))
    return Scene.from_dict(data)


class GasClock:
    """Wall time spent in the gas steps of one simulation (wraps its GasPhase.step)."""

    def __init__(self, sim: Simulation):
        self.seconds, self.steps = 0.0, 0
        if sim.gas is None:
            return
        inner = sim.gas.step

        def timed(*args):
            t0 = time.perf_counter()
            result = inner(*args)
            self.seconds += time.perf_counter() - t0
            self.steps += 1
            return result

        sim.gas.step = timed


def start(scene: Scene, state, startup: float):
    """The state a variant's rounds start from: the settled bed, after `startup` s of gas."""
    sim = Simulation(scene, copy.deepcopy(state))
    if sim.gas is not None:
        sim.advance(max(1, round(startup / sim.dt)))
    return sim.state, (copy.deepcopy(sim.gas.state) if sim.gas is not None else None)


def time_round(scene: Scene, start_state, window: float) -> dict:
    dem, gas_state = start_state
    sim = Simulation(scene, copy.deepcopy(dem), copy.deepcopy(gas_state))
    clock = GasClock(sim)
    steps = max(1, round(window / sim.dt))
    iterations0 = sim.gas.state.iterations if sim.gas is not None and sim.gas.active else 0
    t0 = time.perf_counter()
    sim.advance(steps)
    wall = time.perf_counter() - t0
    row = {"wall_per_sim_s": wall / (steps * sim.dt), "dem_dt_s": sim.dt, "steps": steps}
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


COLUMNS = {
    "bed": "bed", "variant": "variant", "substeps": "gas substeps",
    "wall_per_sim_s": "wall s / simulated s (median)",
    "ratio_to_dem": "ratio to DEM alone", "spread_percent": "spread (%)", "gas_share": "gas share",
    "gas_step_ms": "ms / gas step", "gas_ns_per_cell_step": "ns / cell / gas step",
    "p_solves_per_gas_step": "p' solves / gas step", "gas_us_per_solve": "gas us / p' solve",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--beds", nargs="+", choices=sorted(BEDS), help="beds (default: both)")
    p.add_argument("--algorithms", nargs="+", default=["simple", "piso"], choices=["simple", "piso"])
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
    rows = []
    for bed, spec in beds.items():
        base, state = settled(bed, args.quick)
        variants = {"dem": variant_scene(base, None, "simple", args.substeps)}
        for algorithm in args.algorithms:
            variants[algorithm] = variant_scene(base, spec, algorithm, args.substeps)
        starts = {name: start(scene, state, startup) for name, scene in variants.items()}
        samples: dict[str, list[dict]] = {name: [] for name in variants}
        names = list(variants)
        for r in range(args.rounds):
            for name in names[r % len(names):] + names[:r % len(names)]:
                m = time_round(variants[name], starts[name], window)
                samples[name].append(m)
                print(f"{bed} round {r + 1}/{args.rounds} {name:6s}: {m['wall_per_sim_s']:8.1f} s/s",
                      flush=True)
        dem = statistics.median(m["wall_per_sim_s"] for m in samples["dem"])
        for name, runs in samples.items():
            times = [m["wall_per_sim_s"] for m in runs]
            med = statistics.median(times)
            rows.append({"bed": bed, "variant": name, "n": state.n, **runs[-1], "wall_per_sim_s": med,
                         "ratio_to_dem": med / dem, "spread_percent": 100.0 * (max(times) - min(times)) / med,
                         "window_s": window, "rounds": args.rounds,
                         "substeps": runs[-1].get("substeps")})
    table = markdown(rows, COLUMNS)
    write_csv(out / "coupled.csv", rows)
    (out / "coupled.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "coupled.md").write_text(table + "\n")
    print(f"\n{table}\nwritten: {out / 'coupled.csv'}, {out / 'coupled.md'}")
    return 0
