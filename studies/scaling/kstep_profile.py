"""Where the K-rank step's time goes (issue 20): the 2000-sphere collapse of `bench scaling`
(66 MPa, dt 3.4 us, from the lattice) timed as the serial engine, as the K-rank code on one rank
and on two, in interleaved rounds, JIT warm-up excluded (--warmup steps run first in the same
process), with a per-step breakdown.

    .venv/bin/python studies/scaling/kstep_profile.py [--steps 6000 --warmup 1500 --rounds 3]

Each measurement is a fresh process (`mpiexec -n K` for the K-rank code). It times the real
stepper (`advance`) over --steps steps between two barriers, with the list builds timed by
wrappers around their Python calls (K-rank) or inside a copy of the serial loop; then, from the
same start, a copy of the step loop with cycle counters (rdtsc) around its phases: kick and drift,
the ghost refresh's packing and its MPI_Sendrecv, the forces, kick and look-ahead, and the
reduction (which includes the wait for the slower rank: the skew). Last, a bare MPI_Sendrecv pair
and MPI_Allreduce in lockstep, 5000 times (the messages of the run's last ghost lists): the latency floor.

The table gives medians over the rounds in us per step; the ratios are within one run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from fluidsweep.dem.integrate import LEFT_BOX, OK, OVERLAP, compute_forces, kick_drift
from fluidsweep.parallel.native import allreduce_max
from fluidsweep.parallel.slab_step import MPI_FAILED, _pack, _unpack, exchange, look_ahead

MODES = (("serial", 1), ("K-rank", 1), ("K-rank", 2))
PHASES = ("kick+drift", "refresh pack", "sendrecv", "forces", "kick+look-ahead", "allreduce")


@intrinsic
def cycles(typingctx):
    """The CPU's time-stamp counter (llvm.readcyclecounter)."""
    def codegen(context, builder, signature, args):
        counter = ir.FunctionType(ir.IntType(64), [])
        return builder.call(builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=counter), [])
    return types.uint64(), codegen


@njit
def now():
    return cycles()


@njit(cache=True)
def profiled_steps(p, lists, box, stepping, contact, bridge, drag, film, walls, halo, nsteps, after_build, t):
    """slab_step.slab_steps with the cycles of each phase added into t[0:6]."""
    x, v, w, f, tq = p.x, p.v, p.w, p.f, p.tq
    no = halo.n_own
    xo, vo, wo, fo, tqo = x[:no], v[:no], w[:no], f[:no], tq[:no]
    inv_mass, inv_inertia, x_build = p.inv_mass, p.inv_inertia, p.x_build
    lo, hi, dt = box.lo, box.hi, stepping.dt
    half = 0.5 * dt
    trigger = (0.5 * stepping.skin) ** 2
    checks, agreed = halo.checks, halo.agreed
    worst_run = 0.0
    contacts = formed = ruptured = refreshes = reductions = 0
    steps = 0
    pending = after_build
    if not pending:
        if nsteps == 0:
            return 0, OK, -1, worst_run, contacts, formed, ruptured, refreshes, reductions
        checks[0] = 0.0
        checks[1], checks[2] = look_ahead(vo, wo, fo, tqo, inv_mass, inv_inertia, half, dt, xo, x_build,
                                          lo, hi, False)
        allreduce_max(halo.mpi, checks, agreed)
        reductions += 1
    while True:
        if not pending:
            if steps == nsteps:
                return steps, OK, -1, worst_run, contacts, formed, ruptured, refreshes, reductions
            c0 = cycles()
            bad, _ = kick_drift(xo, vo, wo, fo, tqo, inv_mass, inv_inertia, half, dt, lo, hi, x_build)
            c1 = cycles()
            t[0] += c1 - c0
            steps += 1
            if agreed[2] > 0.0:
                return steps, LEFT_BOX, bad, worst_run, contacts, formed, ruptured, refreshes, reductions
            if agreed[1] > trigger:
                return steps, 4, -1, worst_run, contacts, formed, ruptured, refreshes, reductions
            c0 = cycles()
            _pack(x, v, w, film, halo.send_left, halo.to_left)
            _pack(x, v, w, film, halo.send_right, halo.to_right)
            c1 = cycles()
            err = exchange(halo)
            c2 = cycles()
            _unpack(halo.from_left, halo.n_own, x, v, w, film)
            _unpack(halo.from_right, halo.n_own + halo.n_from_left, x, v, w, film)
            c3 = cycles()
            t[1] += (c1 - c0) + (c3 - c2)
            t[2] += c2 - c1
            if err != 0:
                return steps, MPI_FAILED, -1, worst_run, contacts, formed, ruptured, refreshes, reductions
            refreshes += 1
        pending = False
        c0 = cycles()
        worst, who, contacts, new, broken = compute_forces(p, lists, box, contact, bridge, drag, film, walls,
                                                           dt, no)
        c1 = cycles()
        formed += new
        ruptured += broken
        checks[0] = worst
        checks[1], checks[2] = look_ahead(vo, wo, fo, tqo, inv_mass, inv_inertia, half, dt, xo, x_build,
                                          lo, hi, True)
        c2 = cycles()
        allreduce_max(halo.mpi, checks, agreed)
        c3 = cycles()
        t[3] += c1 - c0
        t[4] += c2 - c1
        t[5] += c3 - c2
        reductions += 1
        if worst > worst_run:
            worst_run = worst
        if agreed[0] > stepping.overlap_limit:
            return steps, OVERLAP, who, worst_run, contacts, formed, ruptured, refreshes, reductions


@njit(cache=True)
def lockstep(halo, n):
    """n bare rounds of the step loop's exchanges: the ghost refresh's messages and one MPI_Allreduce."""
    for _ in range(n):
        exchange(halo)
        allreduce_max(halo.mpi, halo.checks, halo.agreed)


def counter_hz() -> float:
    """The cycle counter's rate, against perf_counter over 0.2 s (`now` compiled first)."""
    now()
    t0, c0 = time.perf_counter(), now()
    while time.perf_counter() < t0 + 0.2:
        pass
    return float(now() - c0) / (time.perf_counter() - t0)


def profile_loop(sim, t) -> None:
    """Make the K-rank stepper `sim` run `profiled_steps` instead of `slab_steps`, adding each
    phase's cycles into t[0:6]."""
    from fluidsweep.dem.integrate import entry_point

    def compiled(bridge, drag):
        sl, setup = sim.slab, sim.setup
        args = (sl.particles, sl.lists, setup.box, setup.stepping, setup.contact, bridge, drag,
                sim._film(bridge), sim._walls(bridge), sl.halo, 0, False, t)
        code = entry_point(profiled_steps, *args)
        return lambda *a: code(*a, t)

    sim._loops.clear()  # the constructor compiled the plain loop
    sim._compiled = compiled


def timed(owner, name, totals, key=None):
    """Wrap owner.name so that its wall time is added into totals[key or name]."""
    plain = getattr(owner, name)
    key = key or name

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        out = plain(*args, **kwargs)
        totals[key] = totals.get(key, 0.0) + time.perf_counter() - t0
        return out
    setattr(owner, name, wrapper)


def make_sim(mode, positions, youngs, dt, comm):
    from fluidsweep.bench import dem
    from fluidsweep.dem.state import DemState
    from fluidsweep.engine import Simulation
    from fluidsweep.parallel.simulation import ParallelSimulation

    x = np.load(positions)
    scene = dem.scene_for(len(x), dem.width_for(len(x)), youngs, 0.9, dt)
    state = DemState.new(x.copy(), np.zeros_like(x), dem.RADIUS, dem.DENSITY)
    return Simulation(scene, state) if mode == "serial" else ParallelSimulation(scene, state, None, comm)


def clocked(comm, sim, steps):
    """Seconds of sim.advance(steps) between two barriers."""
    comm.max_(np.zeros(1))
    t0 = time.perf_counter()
    sim.advance(steps)
    comm.max_(np.zeros(1))
    return time.perf_counter() - t0


def worker(mode, positions, youngs, dt, warmup, steps, result):
    from fluidsweep.dem import neighbors
    from fluidsweep.parallel import ghosts
    from fluidsweep.parallel.comm import mpi_world

    comm = mpi_world()
    hz = counter_hz()
    out = {"mode": mode, "ranks": comm.size, "steps": steps}
    builds = {}
    if mode != "serial":
        S = ghosts.SlabParticles
        timed(S, "build", builds, "build")
        for name in ("sync_owned", "_migrate", "_rebalance_if_needed"):
            timed(S, name, builds)
        timed(type(comm), "neighbour_blocks", builds, "ghost exchange")
        timed(type(comm), "alltoall_counts", builds, "migration counts")
        timed(type(comm), "exchange", builds, "migration exchange")
        for name in ("build_pairs", "carry_table", "history_table", "pack", "unpack"):
            timed(ghosts, name, builds)
        timed(ghosts.forces, "wall_candidates", builds)
    sim = make_sim(mode, positions, youngs, dt, comm)
    sim.advance(warmup)
    builds.clear()
    rebuilds = sim.rebuilds
    seconds = clocked(comm, sim, steps)
    out.update(seconds=seconds, rebuilds=sim.rebuilds - rebuilds, builds=dict(builds),
               hz=hz, n_own=getattr(getattr(sim, "slab", None), "n_own", None))
    if mode != "serial":  # the profiled loop, from the same start
        t = np.zeros(6)
        sim2 = make_sim(mode, positions, youngs, dt, comm)
        profile_loop(sim2, t)
        sim2.advance(warmup)
        t[:] = 0.0
        seconds2 = clocked(comm, sim2, steps)
        out.update(profiled_seconds=seconds2, phases=dict(zip(PHASES, (t / out["hz"]).tolist(), strict=True)))
        halo = sim2.slab.halo
        lockstep(halo, 100)
        comm.max_(np.zeros(1))
        t0 = time.perf_counter()
        lockstep(halo, 5000)
        out["lockstep_us"] = (time.perf_counter() - t0) / 5000 * 1e6
    else:  # the serial loop's list builds: the same calls timed inside advance are not reachable
        sim2 = make_sim(mode, positions, youngs, dt, comm)
        sim2.advance(warmup)
        s = sim2.state
        t0 = time.perf_counter()
        for _ in range(20):
            neighbors.build_pairs(sim2.setup.stepping.search, s.x, s.radius, s.ids, sim2.setup.stepping.n_ids,
                                  sim2.setup.stepping.reach, sim2.lo, sim2.hi, s.n)
        out["build_pairs_s"] = (time.perf_counter() - t0) / 20
    everyone = comm.gather(out)
    if comm.root:
        Path(result).write_text(json.dumps(everyone))


def main() -> None:
    from fluidsweep.bench.scaling import dem_bed
    from fluidsweep.parallel.launcher import mpiexec_command

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=2000)
    p.add_argument("--steps", type=int, default=6000)
    p.add_argument("--warmup", type=int, default=1500)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--out", default="/tmp/kstep-profile")
    args = p.parse_args()
    out = Path(args.out)
    positions, youngs, dt, _ = dem_bed("collapse", args.n, out)
    runs = {m: [] for m in MODES}
    for r in range(args.rounds):
        for mode, k in MODES if r % 2 == 0 else MODES[::-1]:
            result = out / f"{mode}-{k}.json"
            cmd = [*mpiexec_command(k, oversubscribe=True), sys.executable, __file__, "worker", mode,
                   str(positions), str(youngs), str(dt), str(args.warmup), str(args.steps), str(result)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode:
                raise SystemExit(proc.stderr[-3000:])
            runs[(mode, k)].append(json.loads(result.read_text()))
            per_step = 1e6 * runs[(mode, k)][-1][0]["seconds"] / args.steps
            print(f"round {r + 1} {mode} x{k}: {per_step:.1f} us/step", flush=True)
    report(runs, args.steps)


def median(values):
    return statistics.median(values) if values else float("nan")


def report(runs, steps):
    us = 1e6 / steps
    rows = {}
    for (mode, k), measured in runs.items():
        name = f"{mode} x{k}"
        row = {"total": median([m[0]["seconds"] * us for m in measured]),
               "rebuilds": median([m[0]["rebuilds"] for m in measured])}
        if mode == "serial":
            row["build_pairs (1 call, us)"] = median([1e6 * m[0]["build_pairs_s"] for m in measured])
        else:
            for rank in range(k):
                keys = sorted({key for m in measured for key in m[rank]["builds"]})  # none without a build
                for key in keys:
                    times = [m[rank]["builds"].get(key, 0.0) * us for m in measured]
                    row[f"r{rank} build: {key}"] = median(times)
                row[f"r{rank} loop"] = row["total"] - row.get(f"r{rank} build: build", 0.0)
                row[f"r{rank} profiled total"] = median([m[rank]["profiled_seconds"] * us for m in measured])
                for phase in PHASES:
                    row[f"r{rank} {phase}"] = median([m[rank]["phases"][phase] * us for m in measured])
            row["lockstep refresh + allreduce (us)"] = median([m[0]["lockstep_us"] for m in measured])
        rows[name] = row
    serial = rows["serial x1"]["total"]
    for name, row in rows.items():
        print(f"\n## {name}: {row['total']:.1f} us/step, {row['total'] / serial:.3f} x serial")
        for key, value in row.items():
            print(f"  {key:45s} {value:9.2f}")
    two = rows.get("K-rank x2")
    if two:
        print(f"\n2-rank efficiency: {serial / (2 * two['total']):.3f}")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "worker":
        worker(sys.argv[2], Path(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]), int(sys.argv[6]),
               int(sys.argv[7]), sys.argv[8])
    else:
        main()
