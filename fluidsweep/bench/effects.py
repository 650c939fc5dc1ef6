"""`fluidsweep bench effects`: what each effect costs per DEM step, measured side by side in one run.

The bed is the `bench dem` collapse scene (N spheres of 1 mm, E = 66 MPa, dt = 3.3985e-6 s, skin
0.1 mm), poured from its lattice and settled dry for `--settle-time` so that every variant starts
from the same packed bed, where most pairs touch. From there each variant runs `--steps` steps:
- dry: no [liquid] table (the dry kernel, three history columns, the contact-only pair list);
- off: a [liquid] table with surface_tension = 0: the bridge code is installed but the scene is
  dry, so it must cost what dry costs (DESIGN.md principle 1);
- wet: water bridges, gamma = 0.07 N/m (the wet kernel, the bridge flag, the list out to R_a + R_b
  + h_c + skin); bridges form at every contact of the settled bed in the first step;
- rolling: dry with particles.rolling_friction = 0.1 (the rolling torque at every contact, pairs
  and walls); dry itself is rolling off (mu_r = 0: the torque's code is skipped at each contact);
- wet+rolling: wet with rolling_friction = 0.1 (the torque at the bridged pairs that touch);
- conserved: wet with a conserved liquid (liquid.conserve, content 0.005: each bridge drawn from
  its particles' liquid, its own volume and constants kept in ten history columns); wet itself
  is the conserved liquid off;
- wall-bridges: wet with liquid.wall_bridges (the settled bed's floor and side-wall contacts
  bridged, the wall list out to their rupture distance); wet itself is them off;
- 3D, 3D wet: the same spheres poured into a box 2.5 mm thick (two layers, the lattice perturbed
  along z too) and settled there: the monodisperse reference of
- polydisperse, polydisperse wet: radii uniform in 0.4 to 0.6 mm (particles.radius_distribution,
  mean 0.5 mm) in that box: the cost of unequal spheres at the same count, which is that of the
  packing they form (pairs and contacts per particle, in the table) plus the kernels' per-pair
  constants that a bed of one size computes once (the rolling cap, the floored lubrication).
The radius distribution has no code in the step: off (every other row), it costs nothing.
Variants are timed in interleaved rounds (dry, off, wet, ...; off, wet, ..., dry; ...), each from
a fresh `Simulation` whose JIT compilation happens before the clock starts; the table gives the
median over the rounds and its ratio to dry, with the rounds' spread (of the wall time) as the
noise. Each step is timed as wall time and as the CPU time of the one thread that runs it, which
leaves out the time other processes held the core: on a shared machine the wall time's spread is
the load's, and the CPU ratio is the one to read.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from fluidsweep.bench.dem import SOFT_DT, SOFT_E, contacts_per_particle, lattice, scene_for, width_for
from fluidsweep.dem.state import DemState
from fluidsweep.engine import Simulation
from fluidsweep.io.tables import markdown, write_csv
from fluidsweep.scene import Scene

RADIUS = 5.0e-4
DENSITY = 2600.0
ROLLING = {"particles.rolling_friction": 0.1}
WET = {"liquid.surface_tension": 0.07}
THICK = {"domain.thickness": 2.5e-3}  # two layers of the largest spheres; at least d_min + d_max
SIZES = {**THICK, "particles.radius_distribution": {"kind": "uniform", "min": 4e-4, "max": 6e-4}}
# variant -> the keys it sets on the dry bench scene (None: the scene as it is)
VARIANTS = {
    "dry": None,
    "off": {"liquid.surface_tension": 0.0},
    "wet": WET,
    "rolling": ROLLING,
    "wet+rolling": {**WET, **ROLLING},
    "conserved": {**WET, "liquid.conserve": True, "liquid.content": 0.005},
    "wall-bridges": {**WET, "liquid.wall_bridges": True},
    "3D": THICK,
    "3D wet": {**THICK, **WET},
    "polydisperse": SIZES,
    "polydisperse wet": {**SIZES, **WET},
}
# the variant each row's "ratio to reference" is taken against (dry where not named)
REFERENCE = {"3D wet": "3D", "polydisperse": "3D", "polydisperse wet": "3D wet"}
# the settled bed each variant starts from: the keys that make its geometry (None: the planar bed)
BEDS = {"planar": None, "3D": THICK, "polydisperse": SIZES}


def bed_of(overrides: dict | None) -> str:
    """The name in BEDS of the bed a variant starts from."""
    keys = set(overrides or ())
    return next((name for name, geo in reversed(BEDS.items()) if geo and set(geo) <= keys), "planar")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n", type=int, default=2000, help="particles")
    p.add_argument("--steps", type=int, default=5000, help="timed steps per variant and round")
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    p.add_argument("--settle-time", type=float, default=0.1, help="dry settling before timing, s")
    p.add_argument("--out", default="bench-results/effects", help="folder for the CSV and MD")


def variant_scene(n: int, overrides: dict | None) -> Scene:
    """The `bench dem` collapse scene, as it is (None) or with these "table.key" values set."""
    base = scene_for(n, width_for(n), SOFT_E, 0.9, SOFT_DT)
    if overrides is None:
        return base
    return Scene.from_dict(base.to_dict(), overrides)


def settled_bed(n: int, settle_time: float, work: Path, geometry: dict | None = None):
    """(positions, radii) of the bed settled for `settle_time`: the planar one from the LIGGGHTS
    lattice (geometry None), the others poured from the scene's own lattice."""
    if geometry is None:
        x0, _ = lattice(n, width_for(n), work)
        sim = Simulation(variant_scene(n, None), DemState.new(x0, np.zeros_like(x0), RADIUS, DENSITY))
    else:
        sim = Simulation(variant_scene(n, geometry))
    sim.advance(round(settle_time / SOFT_DT))
    order = np.argsort(sim.state.ids)
    return sim.state.x[order].copy(), sim.state.radius[order].copy()


def time_variant(n: int, overrides: dict | None, bed: tuple, steps: int) -> dict:
    x, radius = bed
    sim = Simulation(variant_scene(n, overrides),
                     DemState.new(x.copy(), np.zeros_like(x), radius, DENSITY))
    t0, c0 = time.perf_counter(), time.thread_time()
    sim.advance(steps)
    elapsed, cpu = time.perf_counter() - t0, time.thread_time() - c0
    s = sim.state
    return {
        "step_time_us": 1e6 * elapsed / steps,
        "cpu_time_us": 1e6 * cpu / steps,
        "pairs_per_particle": 2.0 * len(s.pairs) / s.n,
        "contacts_per_particle": contacts_per_particle(s),
        "bridges_per_particle": 2.0 * np.count_nonzero(s.hist[:, 3]) / s.n if s.hist.shape[1] > 3 else 0.0,
        "effects": "+".join(sim.scene.effects),
    }


COLUMNS = {
    "variant": "variant", "effects": "effects", "step_time_us": "step time (us, median)",
    "spread_percent": "spread over rounds (%)", "ratio_to_dry": "ratio to dry",
    "cpu_time_us": "CPU time (us, median)", "cpu_ratio_to_dry": "CPU ratio to dry",
    "reference": "reference", "cpu_ratio_to_reference": "CPU ratio to reference",
    "pairs_per_particle": "listed pairs/particle", "contacts_per_particle": "contacts/particle",
    "bridges_per_particle": "bridges/particle",
}


def main(args) -> int:
    import tempfile

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fluidsweep-bench-effects-") as tmp:
        beds = {name: settled_bed(args.n, args.settle_time, Path(tmp), geo) for name, geo in BEDS.items()}
    samples: dict[str, list[dict]] = {v: [] for v in VARIANTS}
    names = list(VARIANTS)
    for r in range(args.rounds):
        k = r % len(names)
        for variant in names[k:] + names[:k]:  # each round starts with the next variant
            m = time_variant(args.n, VARIANTS[variant], beds[bed_of(VARIANTS[variant])], args.steps)
            samples[variant].append(m)
            print(f"round {r + 1}/{args.rounds} {variant:11s}: {m['step_time_us']:8.1f} us/step "
                  f"({m['cpu_time_us']:.1f} us CPU)", flush=True)
    rows = []
    for variant, runs in samples.items():
        times = [m["step_time_us"] for m in runs]
        med = statistics.median(times)
        rows.append({"variant": variant, **runs[-1], "step_time_us": med,
                     "cpu_time_us": statistics.median(m["cpu_time_us"] for m in runs),
                     "spread_percent": 100.0 * (max(times) - min(times)) / med})
    dry = rows[0]
    by_name = {row["variant"]: row for row in rows}
    for row in rows:
        row["ratio_to_dry"] = row["step_time_us"] / dry["step_time_us"]
        row["cpu_ratio_to_dry"] = row["cpu_time_us"] / dry["cpu_time_us"]
        row["reference"] = REFERENCE.get(row["variant"], "dry")
        row["cpu_ratio_to_reference"] = row["cpu_time_us"] / by_name[row["reference"]]["cpu_time_us"]
        row["n"], row["steps"], row["rounds"] = args.n, args.steps, args.rounds
    table = markdown(rows, COLUMNS)
    write_csv(out / "effects.csv", rows)
    (out / "effects.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "effects.md").write_text(table + "\n")
    print(f"\n{args.n} particles, {args.steps} steps x {args.rounds} rounds per variant\n{table}\n"
          f"written: {out / 'effects.csv'}, {out / 'effects.md'}")
    return 0
