"""`fluidsweep bench scaling`: strong scaling over MPI slabs, of the DEM alone beside LIGGGHTS and of
a fluidised bed, and the bytes each rank sends per step against the slab count.

DEM alone (`dem_main`): the anchor's scenes (bench dem: the 2000-sphere collapse from the lattice
at 66 MPa, and the settled beds of 2000 and 20000 spheres at 66 GPa), each timed in interleaved
rounds as the serial engine, as the K-rank code on one rank (its overhead per step against the
serial loop), on 2 ranks, as two serial runs at once (the machine's ceiling for a 2-rank
efficiency: `TWO_AT_ONCE`), and as LIGGGHTS on 1 and 2 ranks (when it is installed).

The bed: N spheres of 1 mm (E x 1e-3 as in studies/umf-dry, dt ~3.4 us) in a pseudo-2D box W = N /
200 mm wide, poured on a lattice, settled for 0.1 s and fluidised at U = 1.2 m/s (about 1.6 u_mf)
for 0.05 s, on 2 ranks (bit for bit what one rank would give). From that checkpoint each measurement
is `mpiexec -n K python -m fluidsweep.bench.scaling` (the worker below): it continues the run for
--warmup steps (JIT and caches), then times --steps steps between two barriers. The runs take turns
in interleaved rounds (1 rank, 2 ranks with the gas whole on each ([parallel] gas = "replicated",
the default), 2 ranks with the gas on slabs of cell rows, two 1-rank runs at once; reversed every
other round); the table gives the median wall time per step, the speed-up and the parallel
efficiency T_1 / (K T_K), and the same for the particle part alone (the time outside the gas steps);
the two-at-once row's efficiency T_1 / T_two is the ceiling the cores themselves allow.

The bytes are counted in `parallel.comm` by kind, with the gas on slabs (the design that scales past
a few ranks): the per-step ghost refresh (x, v, w of the ghosts), the ghost lists and the migration
at list builds, the reductions, the particles the gas slabs take at each gas step, the gas solve's
gathers and the field rows after it, over --steps steps on K = 1..--max-ranks (oversubscribed: the
bytes do not depend on the cores). The projection to 64 and 512 ranks follows from them (`project`).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from fluidsweep.io.tables import markdown, write_csv
from fluidsweep.parallel.launcher import mpiexec_command

KINDS = ("ghost refresh", "ghost lists", "migration", "reductions", "gas particles", "gas solve",
         "gas fields")
# A cluster network for the projection: 10 GB/s per link and 2 us per message (InfiniBand HDR
# class); stated, not measured here.
BANDWIDTH = 10e9
LATENCY = 2e-6
# CG iterations per p' solve of the multigrid in the projection: 12 to 19 measured on bed-like
# systems from 10 x 64 to 66 x 400 cells, independent of the column height
# (tests/verification/test_multigrid.py)
MG_ITERATIONS = 15


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n", type=int, default=20000, help="particles")
    p.add_argument("--steps", type=int, default=500, help="timed DEM steps per measurement")
    p.add_argument("--warmup", type=int, default=100, help="steps before the clock starts")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds of 1 and 2 ranks")
    p.add_argument("--max-ranks", type=int, default=8, help="largest K for the byte counts")
    p.add_argument("--velocity", type=float, default=1.2, help="gas inlet velocity, m/s")
    p.add_argument("--out", default="bench-results/scaling", help="folder for CSV, MD and the bed")
    p.add_argument("--quick", action="store_true", help="a 600-sphere bed and few steps (tests)")
    p.add_argument("--parts", nargs="+", choices=["dem", "coupled"], default=["dem", "coupled"],
                   help="the DEM-alone rows, the fluidised bed's (default both)")
    p.add_argument("--dem-steps", type=int, default=20000, help="timed steps of the collapse")
    p.add_argument("--dem-settled-steps", type=int, default=2000, help="timed steps of the settled beds")
    p.add_argument("--no-liggghts", action="store_true", help="skip the LIGGGHTS rows")


def bed_scene(n: int, velocity: float, quick: bool) -> dict:
    width = max(0.01, n / 200 * 1e-3)
    rows = n / (width / 1.1e-3)
    return {
        "name": f"scaling-{n}",
        "domain": {"width": width, "height": round(2.5 * rows * 1.1e-3, 3), "thickness": 1e-3},
        "particles": {"count": n},
        "gas": {"inlet_velocity": velocity, "startup_time": 0.0},
        "numerics": {"stiffness_scale": 1e-3, "gas_substeps": 25},
        "run": {"settle_time": 0.01 if quick else 0.1, "duration": 0.005 if quick else 0.05,
                "output_interval": 0.005 if quick else 0.05},
        "output": {"snapshots": False},
    }


def mpiexec(k: int, *runs: list, timeout: float = 3600) -> None:
    """`mpiexec -n k python ARGS` of each of `runs` at the same time (one: the plain call; two:
    the machine's ceiling, `TWO_AT_ONCE`)."""
    cmds = [[*mpiexec_command(k, oversubscribe=True), sys.executable, *map(str, args)] for args in runs]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for cmd in cmds]
    errors = [proc.communicate(timeout=timeout)[1] for proc in procs]  # every run ends before a raise
    for cmd, proc, err in zip(cmds, procs, errors, strict=True):
        if proc.returncode:
            raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{err[-4000:]}")


def prepare(out: Path, n: int, velocity: float, quick: bool) -> Path:
    """The fluidised bed's run directory (kept: a second bench run reuses it)."""
    from fluidsweep.scene import Scene

    bed = out / f"bed-{n}-{velocity:g}"
    if (bed / "summary.json").is_file() and json.loads((bed / "summary.json").read_text())["status"] == "ok":
        return bed
    scene = out / f"bed-{n}.toml"
    out.mkdir(parents=True, exist_ok=True)
    scene.write_text(Scene.from_dict(bed_scene(n, velocity, quick)).to_toml())
    print(f"preparing the bed: {n} spheres, settled and fluidised on 2 ranks ...", flush=True)
    mpiexec(2, ["-m", "fluidsweep.cli", "run", scene, "--out", bed, "--quiet"])
    return bed


def bed_slabs(bed: Path) -> int:
    """Slabs of at least the ghost range that fit across the bed's height (its densest 99 %)."""
    from fluidsweep.engine import Setup
    from fluidsweep.io.checkpoint import read_checkpoint
    from fluidsweep.scene import Scene

    scene = Scene.from_toml(bed / "scene.toml")
    state, _ = read_checkpoint(bed / "checkpoint.h5")
    ghost_range = 2.0 * float(state.radius.max()) + Setup(scene, state).stepping.reach
    return max(1, int(np.quantile(state.x[:, 1], 0.99) // ghost_range))


def measure(bed: Path, k: int, steps: int, warmup: int, result: Path, solver: str = "",
            gas: str = "replicated") -> dict:
    return measure_at_once(bed, k, steps, warmup, [result], solver, gas)[0]


def measure_at_once(bed: Path, k: int, steps: int, warmup: int, results: list[Path], solver: str = "",
                    gas: str = "replicated") -> list[dict]:
    """One `worker` run on k ranks per result file, all at the same time (two: `TWO_AT_ONCE`)."""
    mpiexec(k, *[["-m", "fluidsweep.bench.scaling", bed, steps, warmup, r, solver, gas] for r in results])
    return [json.loads(r.read_text()) for r in results]


def worker(bed: Path, steps: int, warmup: int, result: Path, solver: str = "",
           gas: str = "replicated") -> None:
    """Under mpiexec: continue the bed's run (with numerics.gas_pressure_solver = `solver` where
    given, and [parallel] gas = `gas`), time `steps` steps, count the bytes sent."""
    from fluidsweep.engine import Simulation
    from fluidsweep.io.checkpoint import read_checkpoint, read_gas_checkpoint
    from fluidsweep.parallel.comm import world
    from fluidsweep.scene import Scene

    comm = world()
    overrides = {"parallel.gas": gas} | ({"numerics.gas_pressure_solver": solver} if solver else {})
    scene = Scene.from_toml(bed / "scene.toml", overrides)
    state, _ = read_checkpoint(bed / "checkpoint.h5")
    gas = read_gas_checkpoint(bed / "checkpoint.h5")
    if comm.size > 1:
        from fluidsweep.parallel.simulation import ParallelSimulation

        sim = ParallelSimulation(scene, state, gas, comm)
    else:
        sim = Simulation(scene, state, gas)
    gas_seconds = [0.0, 0.0]  # in gas steps; in their p' solves (inside the compiled step: its clock)
    if sim.gas is not None:
        plain_step = sim.gas_step

        def timed_step():
            t = time.perf_counter()
            plain_step()
            gas_seconds[0] += time.perf_counter() - t
            report = sim.gas.last_report
            gas_seconds[1] += report.solve_seconds if report is not None else 0.0

        sim.gas_step = timed_step
    sim.advance(warmup)
    gas_seconds[:] = [0.0, 0.0]
    comm.received.clear()
    rebuilds, reductions = sim.rebuilds, getattr(sim, "step_reductions", 0)
    gas_steps = sim.gas.state.steps if sim.gas is not None and sim.gas.active else 0
    comm.max_(np.zeros(1))  # barrier
    comm.counting = True
    t0 = time.perf_counter()
    sim.advance(steps)
    comm.counting = False
    comm.max_(np.zeros(1))
    seconds = time.perf_counter() - t0
    sent = comm.gather({kind: comm.received.get(kind, 0) for kind in KINDS}
                       | {"n_own": sim.slab.n_own if comm.size > 1 else state.n})
    if comm.root:
        result.write_text(json.dumps({"ranks": comm.size, "steps": steps, "seconds": seconds,
                                      "gas_seconds": gas_seconds[0], "solve_seconds": gas_seconds[1],
                                      "gas_iterations": sim.gas.state.iterations if sim.gas else 0,
                                      "rebuilds": sim.rebuilds - rebuilds, "n": state.n,
                                      "step_reductions": getattr(sim, "step_reductions", 0) - reductions,
                                      "gas_steps": (sim.gas.state.steps if sim.gas is not None else 0)
                                      - gas_steps,
                                      "per_rank": sent, **sim.decomposition()}))


DEM_CASES = (("collapse", 2000), ("settled", 2000), ("settled", 20000))
# The serial engine; ParallelSimulation on 1 and 2 ranks; and two serial runs at once. This VM's two
# cores do not give twice one core's rate: two copies of a serial run at once each run up to 15 %
# slower than one alone (memory and cache shared, or the host's scheduling), so T_serial /
# T_two-at-once is the most a 2-rank efficiency can reach here before any MPI cost.
TWO_AT_ONCE = "serial, two at once"
DEM_MODES = ("serial", "K-rank code", "2 ranks", TWO_AT_ONCE)


def dem_bed(case: str, n: int, out: Path):
    """(positions file, Young's modulus, dt, LIGGGHTS data file) of a DEM-alone scene (bench dem's)."""
    from fluidsweep.bench import dem, liggghts
    from fluidsweep.materials import rayleigh_time, shear_modulus

    width = dem.width_for(n)
    out.mkdir(parents=True, exist_ok=True)
    data = out / f"lattice_N{n}.data"
    try:
        if not data.is_file():
            liggghts.write_lattice(n, width, data)
        x = liggghts.lattice_positions_csv(f"{data}.csv")
    except FileNotFoundError:  # no decks: fluidsweep's own lattice, and no LIGGGHTS rows
        from fluidsweep.dem.fill import lattice

        x, data = lattice(n, dem.RADIUS, width, dem.HEIGHT, dem.THICKNESS, 12345), None
    if case == "collapse":
        youngs, dt = dem.SOFT_E, dem.SOFT_DT
    else:
        youngs = dem.STIFF_E
        dt = 0.2 * rayleigh_time(dem.RADIUS, dem.DENSITY, shear_modulus(youngs, 0.25), 0.25)
        x = dem.settle(x, n, width, 0.15, out / f"settled_N{n}_0.15.npy")
        if data is not None:
            data = liggghts.write_data(out / f"settled_N{n}.data", x, dem.RADIUS, dem.DENSITY,
                                       (width, dem.HEIGHT, dem.THICKNESS))
    positions = out / f"{case}_N{n}.npy"
    np.save(positions, x)
    return positions, youngs, dt, data


def dem_worker(positions: Path, youngs: float, dt: float, steps: int, mode: str, result: Path) -> None:
    """Under mpiexec: time `steps` DEM steps of the bed at `positions` (bench dem's scene) in `mode`."""
    from fluidsweep.bench import dem
    from fluidsweep.dem.state import DemState
    from fluidsweep.engine import Simulation
    from fluidsweep.parallel.comm import mpi_world, world
    from fluidsweep.parallel.simulation import ParallelSimulation

    x = np.load(positions)
    n = len(x)
    scene = dem.scene_for(n, dem.width_for(n), youngs, 0.9, dt)
    state = DemState.new(x.copy(), np.zeros_like(x), dem.RADIUS, dem.DENSITY)
    comm = world()
    if mode == "serial":
        sim = Simulation(scene, state)
    else:
        if comm.size == 1:
            comm = mpi_world()
        sim = ParallelSimulation(scene, state, None, comm)  # compiled in the constructor
    comm.max_(np.zeros(1))
    t0 = time.perf_counter()
    sim.advance(steps)
    comm.max_(np.zeros(1))
    seconds = time.perf_counter() - t0
    if comm.root:
        result.write_text(json.dumps({"ranks": comm.size, "mode": mode, "n": n, "steps": steps,
                                      "seconds": seconds, "rebuilds": sim.rebuilds}))


def dem_main(args, out: Path) -> list[dict]:
    """The DEM-alone rows: every scene in every mode and LIGGGHTS on 1 and 2 ranks, in interleaved
    rounds (the order reversed every other round); the median time per step of each."""
    from fluidsweep.bench import dem, liggghts

    cases = (("collapse", 300),) if args.quick else DEM_CASES
    rounds = 1 if args.quick else args.rounds
    lig = None if args.no_liggghts else liggghts.find_liggghts()
    if lig is None and not args.no_liggghts:
        print("LIGGGHTS not found (Debian: apt-get install liggghts): its rows are left out", flush=True)
    work = out / "dem"
    rows = []
    for case, n in cases:
        positions, youngs, dt, data = dem_bed(case, n, work)
        with_lig = lig is not None and data is not None
        runs = [(mode, None) for mode in DEM_MODES] + ([("LIGGGHTS", 1), ("LIGGGHTS", 2)] if with_lig else [])
        steps = 200 if args.quick else (args.dem_steps if case == "collapse" else args.dem_settled_steps)
        times = {run: [] for run in runs}
        for r in range(rounds):
            for run in runs if r % 2 == 0 else runs[::-1]:
                mode, ranks = run
                if mode == "LIGGGHTS":
                    m = liggghts.run_liggghts(data, E=youngs, dt=dt, skin=dem.SKIN, width=dem.width_for(n),
                                              nrun=steps, ranks=ranks,
                                              workdir=work / f"lig-{case}-{n}-{ranks}")
                    times[run].append(m["loop_time_s"] / steps)
                else:
                    k = 2 if mode == "2 ranks" else 1
                    copies = 2 if mode == TWO_AT_ONCE else 1
                    results = [work / f"{case}-{n}-{mode.replace(' ', '-').replace(',', '')}-{c}.json"
                               for c in range(copies)]
                    worker_mode = "serial" if mode == TWO_AT_ONCE else mode
                    mpiexec(k, *[["-m", "fluidsweep.bench.scaling", "dem", positions, youngs, dt, steps,
                                  worker_mode, result] for result in results])
                    times[run].append(statistics.mean(json.loads(r.read_text())["seconds"]
                                                      for r in results) / steps)
                print(f"{case} N={n}, {mode}{f' {ranks} rank(s)' if ranks else ''}: "
                      f"{1e6 * times[run][-1]:.1f} us/step", flush=True)
        serial = statistics.median(times[("serial", None)])
        lig1 = statistics.median(times[("LIGGGHTS", 1)]) if with_lig else math.nan
        for (mode, ranks), t in times.items():
            t = statistics.median(t)
            k = ranks or (2 if mode in ("2 ranks", TWO_AT_ONCE) else 1)
            base = lig1 if mode == "LIGGGHTS" else serial
            work_k = 1 if mode == TWO_AT_ONCE else k  # each of the two copies does the whole work
            rows.append({"case": case, "n": n, "code": "LIGGGHTS" if mode == "LIGGGHTS" else "fluidsweep",
                         "mode": f"{ranks} rank(s)" if ranks else mode, "ranks": k,
                         "us_per_step": 1e6 * t, "M_particle_steps_per_s": k / work_k * n / t / 1e6,
                         "efficiency": base / (work_k * t),
                         "overhead_us_per_step": 1e6 * (t - serial) if mode == "K-rank code" else math.nan})
    return rows


def multigrid_solve(m: dict, ranks: int, grid: float) -> tuple[float, float, float]:
    """The split multigrid's p' solves (`gas.mg_slabs`) per DEM step on one rank of `ranks`, for the
    bed's grid `grid` times taller: (seconds of work, messages, bytes received; none on one rank).
    From the 1-rank time of its solves (`m["solve_mg_s"]`), MG_ITERATIONS CG iterations per solve
    and the levels the slabs split (each rank at least 2 rows of a split level; the rest gathered):
    - work: the split levels divide over the gas slabs (two cell rows each at least); every rank
      repeats the gathered bottom, about n_D / ny of the serial work (n_D its top rows);
    - messages per CG iteration: 5 halo refreshes per split level (after each of the four smoothing
      colours and of the residual; two messages each) and 5 gathers (the bottom's rhs, the per-row
      sums of (d, A d), |r|^2, the mean of z and (r, z)), each gather log2 K messages deep;
    - bytes per CG iteration: a halo row of nx each side per refresh, n_D x nx of the bottom, and
      ny per-row partial sums per global sum (the bit-for-bit contract: the row-ordered sum of
      the serial solve, not one Allreduce'd double), plus the SIMPLE gather without the p' system
      (5 of its 3 nx + 6 values per row, of the banded run's "gas solve" bytes)."""
    nx, ny = m["nx"], m["ny"] * grid
    k = min(ranks, ny / 2)
    rows, split = ny / k, 0
    while rows >= 2 and ny / 2**split > 2:  # mg_slabs.MIN_ROWS; coarse levels down to 2 rows
        rows, split = rows / 2, split + 1
    bottom = ny / 2**split
    work = m["solve_mg_s"] * grid * (1 / k + bottom / ny)
    if ranks == 1:
        return work, 0.0, 0.0
    solves = m["iterations"] / m["substeps"]
    depth = math.log2(ranks)
    messages = solves * MG_ITERATIONS * (10 * split + 5 * depth)
    received = solves * MG_ITERATIONS * 8 * (10 * split * nx + bottom * nx + 4 * ny)
    received += m["gas solve"] * grid * 5 / (3 * nx + 6)
    return work, messages, received


def project(m: dict, ranks: int, n_per_rank: int, max_slabs: int, rows_max: int) -> list[dict]:
    """Time per step on `ranks` ranks, strong (this bed) and weak (n_per_rank per rank, the bed K
    times taller and its grid with it), from the 1-rank times of the particle part, the gas's slab
    work and its p' solves (banded and multigrid), and the bytes an interior rank received per
    step at the largest K measured (`m`), on the stated network (BANDWIDTH, LATENCY), one row per
    p' solver:

    - particle part: divides over the slabs, at most `max_slabs` (a slab is at least the ghost
      range wide); ghost, list and migration bytes per rank do not depend on K;
    - gas slab work: divides over at most `rows_max` slabs (two cell rows each); the particles a
      gas slab receives scale with the particles per rank;
    - the banded p' solve: every rank solves the whole system (its cost grows with the grid's
      height), and every rank receives the whole system each SIMPLE iteration and the whole fields
      each gas step (bytes that grow with the grid);
    - the multigrid p' solve: `multigrid_solve`;
    - messages per step: 2 ghost shifts (a message each way) and the step loop's one reduction
      (tree depth log2 K) every step, and per gas step K (particles) plus per SIMPLE iteration 17
      halo exchanges and one gather, and the multigrid's own."""
    rows = []
    n, k_meas = m["n"], m["ranks_measured"]
    for mode, total_n in (("strong", n), ("weak", n_per_rank * ranks)):
        grid = total_n / n  # the grid's size against this bed's
        per_rank = total_n / ranks
        if mode == "weak":
            particle = m["particle_s"] * per_rank / n
        else:
            particle = m["particle_s"] / min(ranks, max_slabs)
        slab_work = m["gas_slab_s"] * grid / min(ranks, rows_max * grid)
        dem_bytes = m["ghost refresh"] + m["ghost lists"] + m["migration"]
        gas_bytes = m["gas particles"] * per_rank / (n / k_meas) + m["gas fields"] * grid
        per_gas_step = ranks + m["iterations"] * (17 + math.log2(ranks))
        messages = 4 + math.log2(ranks) + per_gas_step / m["substeps"]
        dem_comm = LATENCY * (4 + math.log2(ranks)) + dem_bytes / BANDWIDTH
        mg_work, mg_messages, mg_bytes = multigrid_solve(m, ranks, grid)
        for solver, solve, more_messages, solve_bytes, serial in (
                ("banded", m["solve_s"] * grid, 0.0, m["gas solve"] * grid, m["solve_s"]),
                ("multigrid", mg_work, mg_messages, mg_bytes, m["solve_mg_s"])):
            comm = LATENCY * (messages + more_messages) + (dem_bytes + gas_bytes + solve_bytes) / BANDWIDTH
            ideal = (m["particle_s"] + m["gas_slab_s"] + serial) * grid / ranks
            rows.append({"ranks": ranks, "mode": mode, "p' solver": solver, "particles": int(total_n),
                         "particle ms": 1e3 * particle, "gas slab ms": 1e3 * slab_work,
                         "p' solve ms": 1e3 * solve, "comm ms": 1e3 * comm,
                         "efficiency": ideal / (particle + slab_work + solve + comm),
                         "DEM-only efficiency": m["particle_s"] * grid / ranks / (particle + dem_comm)})
    return rows


DEM_COLUMNS = {"case": "case", "n": "N", "code": "code", "mode": "run", "ranks": "ranks",
               "us_per_step": "us/step", "M_particle_steps_per_s": "M particle-steps/s",
               "efficiency": "efficiency", "overhead_us_per_step": "overhead, us/step"}


def main(args) -> int:
    out = Path(args.out)
    if "dem" in args.parts:
        rows = dem_main(args, out)
        write_csv(out / "dem.csv", rows)
        (out / "scaling-dem.md").write_text("## DEM alone (no gas)\n\n" + markdown(rows, DEM_COLUMNS))
    if "coupled" in args.parts:
        (out / "scaling-coupled.md").write_text("\n\n".join(coupled_main(args, out)))
    # scaling.md: both parts, the one not run this time as its last run left it
    parts = [out / f"scaling-{part}.md" for part in ("dem", "coupled")]
    text = "\n\n".join(p.read_text() for p in parts if p.is_file()) + "\n"
    (out / "scaling.md").write_text(text)
    print(text)
    return 0


def coupled_main(args, out: Path) -> list[str]:
    """The fluidised bed's strong scaling, bytes per step against K and the projection."""
    n = 600 if args.quick else args.n
    steps = 60 if args.quick else args.steps
    warmup = 20 if args.quick else args.warmup
    bed = prepare(out, n, args.velocity, args.quick)
    work = out / "measurements"
    work.mkdir(parents=True, exist_ok=True)
    # strong scaling, interleaved rounds: (label, ranks, [parallel] gas, work per process)
    runs = [("1 rank", 1, "replicated", 1), ("2 ranks", 2, "replicated", 2),
            ("2 ranks, gas on slabs", 2, "slabs", 2), (TWO_AT_ONCE, 2, "replicated", 1)]
    times, gas, solve = ({run[0]: [] for run in runs} for _ in range(3))
    for r in range(args.rounds):
        for i, (label, k, mode, _) in enumerate(runs if r % 2 == 0 else runs[::-1]):
            stem = work / f"time-{r}-{i}"
            if label == TWO_AT_ONCE:
                ms = measure_at_once(bed, 1, steps, warmup, [work / f"{stem.name}-{c}.json" for c in (0, 1)])
            else:
                ms = [measure(bed, k, steps, warmup, stem.with_suffix(".json"), gas=mode)]
            times[label].append(statistics.mean(m["seconds"] / m["steps"] for m in ms))
            gas[label].append(statistics.mean(m["gas_seconds"] / m["steps"] for m in ms))
            solve[label].append(statistics.mean(m["solve_seconds"] / m["steps"] for m in ms))
            print(f"round {r + 1}: {label} {1e3 * times[label][-1]:.2f} ms/step "
                  f"({1e3 * gas[label][-1]:.2f} of it in gas steps)", flush=True)
    t1 = statistics.median(times["1 rank"])
    d1 = statistics.median(t - g for t, g in zip(times["1 rank"], gas["1 rank"], strict=True))
    strong = []
    for label, k, mode, per_process in runs:  # the two-at-once row's efficiency: the cores' ceiling
        t = statistics.median(times[label])
        d = statistics.median(a - g for a, g in zip(times[label], gas[label], strict=True))
        strong.append({"run": label, "ranks": k, "gas": mode, "ms_per_step": 1e3 * t,
                       "spread_ms": 1e3 * (max(times[label]) - min(times[label])),
                       "gas_ms_per_step": 1e3 * statistics.median(gas[label]),
                       "p'_solve_ms_per_step": 1e3 * statistics.median(solve[label]),
                       "speedup": t1 * k / (per_process * t), "efficiency": t1 / (per_process * t),
                       "particle_part_ms": 1e3 * d, "particle_part_efficiency": d1 / (per_process * d)})
    # bytes against the slab count
    volume_rows = []
    for k in range(1, args.max_ranks + 1):
        m = measure(bed, k, steps, warmup, work / f"bytes-{k}.json", gas="slabs")
        per = m["per_rank"]
        row = {"ranks": k, "rebuilds": m["rebuilds"], "gas steps": m["gas_steps"],
               "step reductions": m["step_reductions"]}
        for kind in KINDS:
            each = [p[kind] / steps for p in per]
            row[f"{kind} B/step (mean)"] = float(np.mean(each))
            row[f"{kind} B/step (max)"] = float(np.max(each))
        row["owned (min-max)"] = f"{min(p['n_own'] for p in per)}-{max(p['n_own'] for p in per)}"
        volume_rows.append(row)
        print(f"{k} ranks: " + ", ".join(f"{kind} {row[f'{kind} B/step (max)']:.0f}" for kind in KINDS),
              flush=True)
    last = volume_rows[-1]
    from fluidsweep.scene import Scene

    scene = Scene.from_toml(bed / "scene.toml")
    # The compiled gas step times its p' solves (StepReport.solve_seconds); with the banded solve
    # every rank of two solves the whole gathered system, the serial solve. The multigrid's: one
    # more 1-rank run with numerics.gas_pressure_solver = "multigrid".
    s1 = statistics.median(solve["1 rank"])
    m = measure(bed, 1, steps, warmup, work / "solve-multigrid.json", "multigrid")
    nx, ny = scene["gas"]["cells"]
    model = {kind: last[f"{kind} B/step (max)"] for kind in KINDS} | {
        "n": n, "ranks_measured": last["ranks"], "particle_s": d1, "gas_slab_s": t1 - d1 - s1,
        "solve_s": s1, "solve_mg_s": m["solve_seconds"] / m["steps"], "nx": nx, "ny": ny,
        "substeps": scene["numerics"]["gas_substeps"],
        "iterations": json.loads((bed / "summary.json").read_text())["gas_iterations_per_step"] or 0}
    projection = [row for k in (64, 512)
                  for row in project(model, k, n // 2, bed_slabs(bed), ny // 2)]
    write_csv(out / "strong.csv", strong)
    write_csv(out / "bytes.csv", volume_rows)
    write_csv(out / "projection.csv", projection)
    return ["## Strong scaling of the fluidised bed", markdown(strong, {k: k for k in strong[0]}),
            "## Bytes received per rank per step", markdown(volume_rows, {k: k for k in volume_rows[0]}),
            "## Projection", markdown(projection, {k: k for k in projection[0]})]


if __name__ == "__main__":
    if sys.argv[1] == "dem":
        dem_worker(Path(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5]), sys.argv[6],
                   Path(sys.argv[7]))
    else:
        worker(Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), Path(sys.argv[4]), *sys.argv[5:])
