"""`fluidsweep bench dem`: particle-steps per second of dry Hertz-Mindlin beds, beside LIGGGHTS.

The scene is the anchor's (shared/bench/liggghts): N spheres of 1 mm on the decks' perturbed
lattice in a W x 1 mm box 0.2 m tall (W = 30 mm for 2000 spheres, ten times wider for 20000, so
both beds have the same depth), the six walls, skin 0.1 mm.
- collapse: E = 66 MPa, dt = 3.3985e-6 s (0.2 of the Rayleigh time), `--steps` steps from the lattice.
- settled: the collapsed bed settled at 66 MPa, stiffened to 66 GPa in decade steps with
  overdamped contacts (e = 0.01), each long enough to come back to rest (`settle`; the prepared
  bed is cached in the output folder), then `--settled-steps` steps at E = 66 GPa, e = 0.9 and
  dt = 0.2 T_R.
  LIGGGHTS starts from the same settled positions.
Both codes run in this one process's session, one after the other on the same machine; the JIT is
compiled when the Simulation is built, before fluidsweep's clock starts. Times are wall-clock.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from fluidsweep.bench import liggghts
from fluidsweep.dem.state import DemState
from fluidsweep.engine import Simulation
from fluidsweep.io.tables import markdown, write_csv
from fluidsweep.materials import Material, rayleigh_time, shear_modulus
from fluidsweep.scene import Scene

RADIUS = 5.0e-4
DENSITY = 2600.0
HEIGHT = 0.2
THICKNESS = 1.0e-3
SOFT_E = 66e6
STIFF_E = 66e9
SOFT_DT = 3.3985e-6
SKIN = 1.0e-4


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sizes", type=int, nargs="+", default=[2000, 20000], help="particle counts")
    p.add_argument("--steps", type=int, default=20000, help="timed steps of the collapse")
    p.add_argument("--settled-steps", type=int, default=5000, help="timed steps on the settled bed")
    p.add_argument("--settle-time", type=float, default=0.15, help="settling time at 66 MPa, s")
    p.add_argument("--cases", nargs="+", default=["collapse", "settled"],
                   choices=["collapse", "settled"])
    p.add_argument("--no-liggghts", action="store_true", help="skip the LIGGGHTS runs")
    p.add_argument("--out", default="bench-results/dem", help="folder for the CSV and JSON")


def width_for(n: int) -> float:
    """30 mm per 2000 spheres: equal bed depth for every size."""
    return 0.03 * max(1.0, n / 2000)


def scene_for(n: int, width: float, youngs: float, restitution: float, dt: float) -> Scene:
    return Scene.from_dict({
        "name": f"bench-{n}",
        "domain": {"width": width, "height": HEIGHT, "thickness": THICKNESS},
        "particles": {"count": n, "radius": RADIUS, "density": DENSITY, "youngs_modulus": youngs,
                      "restitution": restitution},
        "numerics": {"dt": dt, "neighbor_skin": SKIN / (2 * RADIUS)},
        "run": {"duration": 0.0},
        "output": {"snapshots": False},
    })


def contacts_per_particle(state: DemState) -> float:
    """Particle-particle contacts per particle (each contact counted at both), as LIGGGHTS' cn."""
    a, b = state.pairs[:, 0], state.pairs[:, 1]
    d = np.linalg.norm(state.x[a] - state.x[b], axis=1)
    return 2.0 * np.count_nonzero(d < state.radius[a] + state.radius[b]) / state.n


def time_fluidsweep(sim: Simulation, steps: int) -> dict:
    rebuilds0 = sim.rebuilds
    t0 = time.perf_counter()
    sim.advance(steps)
    elapsed = time.perf_counter() - t0
    n = sim.state.n
    return {"particle_steps_per_s": n * steps / elapsed, "time_s": elapsed, "steps": steps,
            "rebuilds": sim.rebuilds - rebuilds0,
            "contacts_per_particle": contacts_per_particle(sim.state)}


def lattice(n: int, width: float, work: Path) -> np.ndarray:
    data = work / f"lattice_N{n}.data"
    liggghts.write_lattice(n, width, data)
    return liggghts.lattice_positions_csv(f"{data}.csv"), data


# Stiffening stages of the settled bed: (E, simulated time). Each decade releases the elastic energy
# of the softer contacts; with overdamped contacts (e = 0.01) the bed lifts by well under a tenth of
# a millimetre instead of being thrown up (as it is at e = 0.1), and is back at rest within the stage.
STAGES = ((SOFT_E * 10, 0.003), (SOFT_E * 100, 0.003), (STIFF_E, 0.006))
PREP_RESTITUTION = 0.01


def settle(x0: np.ndarray, n: int, width: float, settle_time: float, cache: Path) -> np.ndarray:
    """The lattice collapsed and settled at 66 MPa, then stiffened to 66 GPa in decades with
    overdamped contacts (e = 0.01), each stage long enough to come back to rest. Cached in `cache` (.npy): the
    preparation costs several times the timed run."""
    if cache.is_file():
        return np.load(cache)
    state = DemState.new(x0.copy(), np.zeros_like(x0), RADIUS, DENSITY)
    sim = Simulation(scene_for(n, width, SOFT_E, PREP_RESTITUTION, SOFT_DT), state)
    sim.advance(round(settle_time / SOFT_DT))
    x = sim.state.x
    for youngs, duration in STAGES:
        dt = 0.2 * rayleigh_time(RADIUS, DENSITY, shear_modulus(youngs, 0.25), 0.25)
        state = DemState.new(x, np.zeros_like(x), RADIUS, DENSITY)
        sim = Simulation(scene_for(n, width, youngs, PREP_RESTITUTION, dt), state)
        sim.advance(round(duration / dt))
        x = sim.state.x
    np.save(cache, x)
    return x


def run_case(case: str, n: int, args, work: Path) -> dict:
    width = width_for(n)
    x0, data = lattice(n, width, work)
    row = {"case": case, "n": n, "width_m": width}
    if case == "collapse":
        youngs, dt, steps, x = SOFT_E, SOFT_DT, args.steps, x0
    else:
        youngs = STIFF_E
        dt = 0.2 * rayleigh_time(RADIUS, DENSITY, shear_modulus(youngs, 0.25), 0.25)
        steps = args.settled_steps
        x = settle(x0, n, width, args.settle_time,
                   Path(args.out) / f"settled_N{n}_{args.settle_time:g}.npy")
        data = work / f"settled_N{n}.data"
        liggghts.write_data(data, x, RADIUS, DENSITY, (width, HEIGHT, THICKNESS))
    scene = scene_for(n, width, youngs, 0.9, dt)
    assert math.isclose(Material.from_scene(scene).youngs_modulus, youngs)
    sim = Simulation(scene, DemState.new(x.copy(), np.zeros_like(x), RADIUS, DENSITY))
    row.update({"youngs_modulus": youngs, "dt": dt, "steps": steps})
    fs = time_fluidsweep(sim, steps)
    row.update({f"fluidsweep_{k}": v for k, v in fs.items() if k != "steps"})
    if not args.no_liggghts and liggghts.find_liggghts():
        lg = liggghts.run_liggghts(data, E=youngs, dt=dt, skin=SKIN, width=width, nrun=steps,
                                   workdir=work / f"lig-{case}-{n}")
        row["liggghts_particle_steps_per_s"] = lg["particle_steps_per_s"]
        row["ratio_fluidsweep_to_liggghts"] = (fs["particle_steps_per_s"]
                                               / lg["particle_steps_per_s"])
    return row


COLUMNS = {
    "case": "case", "n": "N", "youngs_modulus": "E (Pa)", "dt": "dt (s)", "steps": "steps",
    "fluidsweep_particle_steps_per_s": "fluidsweep particle-steps/s",
    "fluidsweep_contacts_per_particle": "contacts/particle", "fluidsweep_rebuilds": "list rebuilds",
    "liggghts_particle_steps_per_s": "LIGGGHTS particle-steps/s",
    "ratio_fluidsweep_to_liggghts": "fluidsweep / LIGGGHTS",
}


def main(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.no_liggghts and not liggghts.find_liggghts():
        print("LIGGGHTS not found (Debian: apt-get install liggghts): measuring fluidsweep alone")
    rows = []
    with tempfile.TemporaryDirectory(prefix="fluidsweep-bench-dem-") as tmp:
        for case in args.cases:
            for n in args.sizes:
                row = run_case(case, n, args, Path(tmp))
                rows.append(row)
                print(_line(row), flush=True)
    table = markdown(rows, COLUMNS)
    write_csv(out / "dem.csv", rows)
    (out / "dem.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "dem.md").write_text(table + "\n")
    print(f"\n{table}\nwritten: {out / 'dem.csv'}, {out / 'dem.md'}")
    return 0


def _line(row: dict) -> str:
    text = (f"{row['case']:9s} N={row['n']:6d}: fluidsweep "
            f"{row['fluidsweep_particle_steps_per_s'] / 1e6:6.2f} M particle-steps/s, "
            f"{row['fluidsweep_contacts_per_particle']:.2f} contacts/particle, "
            f"{row['fluidsweep_rebuilds']} rebuilds")
    if "liggghts_particle_steps_per_s" in row:
        text += (f"; LIGGGHTS {row['liggghts_particle_steps_per_s'] / 1e6:6.2f} M; ratio "
                 f"{row['ratio_fluidsweep_to_liggghts']:.2f}")
    return text
