"""What accuracy costs in time, for the DEM: `fluidsweep verify accuracy` (issue 2).

Two sweeps of the numerics, each case measured three ways on the thesis bed's material (glass,
E = 66 GPa times numerics.stiffness_scale, e = 0.9):
- dt_safety in DT_SAFETY at the softest stiffness, and stiffness_scale in STIFFNESS at dt_safety
  0.2 (the auto time step follows both: materials.auto_time_step).
- Restitution: one sphere dropped onto the floor at IMPACT_SPEED with gravity off; the measured
  e = v_out / v_in against the scene's e. The contact's onset falls at a random point of a step
  in a bed, so each case is repeated with the onset at `phases` evenly spaced fractions of a step
  and reports the mean and the worst error. Tsuji damping makes e independent of E in theory
  (PHYSICS.md 3), so any difference between stiffnesses is time resolution (steps per contact).
- A settled bed: `particles` spheres poured from the perturbed lattice into a box `width` wide,
  twice as high and one diameter thick (exactly planar), left for `settle_time` s. Its packing
  fraction (analysis.bed.packing_fraction) and its largest overlap at rest, from the final state,
  are compared with the stiffest, smallest-dt case run (the reference). Under the bed's own
  weight a Hertz overlap is (F / k_n)^(2/3) with k_n proportional to E, so the overlap at rest
  should scale as stiffness_scale^(-2/3) from the reference's. A pour is chaotic: the same case
  with other lattice seeds gives the noise floor of these differences.
- Cost: wall time of `Simulation.advance` per simulated second of the bed (the JIT compiles when
  the Simulation is built; setup and measurement excluded).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from fluidsweep.analysis.bed import packing_fraction
from fluidsweep.engine import RunFailed, Simulation
from fluidsweep.io.tables import fmt, markdown
from fluidsweep.materials import hertz_contact_time
from fluidsweep.scene import Scene
from fluidsweep.verify.common import thesis_material, write_study

DT_SAFETY = (0.05, 0.1, 0.2, 0.5)  # swept at the softest stiffness
STIFFNESS = (1.0, 1e-1, 1e-2, 1e-3)  # swept at STIFFNESS_DT_SAFETY
STIFFNESS_DT_SAFETY = 0.2
BOUNCE_EXTRA_DT_SAFETY = (1.0,)  # restitution only, beyond the grid: where 1 % accuracy is lost
# m/s: the speed the auto dt is sized for in both scenes (engine.choose_time_step: the bed's free
# fall over its 2 x 20 mm height is slower), so the bounce and the bed step alike
IMPACT_SPEED = 1.0

FULL = {"particles": 200, "width": 0.020, "settle_time": 0.1, "seeds": 6, "phases": 8}
QUICK = {"particles": 40, "width": 0.006, "settle_time": 0.03, "seeds": 2, "phases": 2}
QUICK_GRID = {"dt_safety": (0.2, 0.5), "stiffness": (1e-2, 1e-3)}


def _bounce_scene(material: dict, stiffness: float, dt_safety: float, height: float) -> Scene:
    r = material["radius"]
    return Scene.from_dict(
        {
            "name": "accuracy-bounce",
            "domain": {"width": 4 * r, "height": 8 * r, "thickness": 2 * r, "gravity": 0.0},
            "particles": dict(
                material,
                positions=[[2 * r, height, r]],
                velocities=[[0.0, -IMPACT_SPEED, 0.0]],
            ),
            "numerics": {"stiffness_scale": stiffness, "dt_safety": dt_safety},
            "run": {"duration": 0.0},
            "output": {"snapshots": False},
        }
    )


def bounce(material: dict, stiffness: float, dt_safety: float, phases: int) -> dict:
    """Normal impact on the floor at IMPACT_SPEED, gravity off: e = v_out / v_in.

    The sphere starts (1 + (k + 1/2) / phases) steps of flight above the floor, k = 0..phases-1, so
    that the contact begins at evenly spaced fractions of a step. It is stepped through the flight
    and two elastic Hertz contact times of a sphere on a wall (m* = m, R* = R), after which it
    flies freely and v_y is the rebound speed.
    """
    r, v0 = material["radius"], IMPACT_SPEED
    probe = Simulation(_bounce_scene(material, stiffness, dt_safety, 2 * r))
    dt, m, b = probe.dt, probe.material, probe.dt_info
    t_c = hertz_contact_time(m.mass, r, m.pair_constants()[0], v0)
    e = []
    for k in range(phases):
        y0 = r + v0 * dt * (1.0 + (k + 0.5) / phases)
        sim = Simulation(_bounce_scene(material, stiffness, dt_safety, y0))
        sim.advance(math.ceil((y0 - r) / (v0 * dt) + 2.0 * t_c / dt))
        y, vy = sim.state.x[0, 1], sim.state.v[0, 1]
        if not (y > r and vy > 0):
            raise RuntimeError(f"bounce at stiffness {stiffness}, dt_safety {dt_safety}: still in contact")
        e.append(vy / v0)
    err = 100.0 * (np.array(e) / m.restitution - 1.0)
    return {
        "stiffness_scale": stiffness,
        "dt_safety": dt_safety,
        "dt_s": dt,
        "dt_bound": "Rayleigh" if b["rayleigh_time"] <= b["stability_bound"] else "Hertz",
        "steps_per_contact": t_c / dt,
        "e_scene": m.restitution,
        "e_measured": float(np.mean(e)),
        "e_err_mean_pct": float(err.mean()),
        "e_err_worst_pct": float(np.abs(err).max()),
    }


def bed_scene(material, stiffness, dt_safety, particles, width, settle_time, seed) -> Scene:
    r = material["radius"]
    return Scene.from_dict(
        {
            "name": "accuracy-bed",
            "domain": {"width": width, "height": 2 * width, "thickness": 2 * r},
            "particles": dict(material, count=particles),
            "numerics": {"stiffness_scale": stiffness, "dt_safety": dt_safety},
            "run": {"duration": settle_time, "seed": seed},
            "output": {"snapshots": False},
        }
    )


def overlap_now(sim: Simulation) -> float:
    """The largest overlap in the current state, as a fraction of the (smaller) diameter, over the
    Verlet pairs and the active walls (the engine's measure, without its running maximum)."""
    s = sim.state
    worst = 0.0
    if len(s.pairs):
        a, b = s.pairs[:, 0], s.pairs[:, 1]
        dist = np.linalg.norm(s.x[a] - s.x[b], axis=1)
        ratio = (s.radius[a] + s.radius[b] - dist) / (2 * np.minimum(s.radius[a], s.radius[b]))
        worst = max(worst, float(ratio.max()))
    for k in range(6):
        if sim.walls[k]:
            axis = k // 2
            gap = s.x[:, axis] - sim.lo[axis] if k % 2 == 0 else sim.hi[axis] - s.x[:, axis]
            worst = max(worst, float(((s.radius - gap) / (2 * s.radius)).max()))
    return worst


def settle_bed(material, stiffness, dt_safety, particles, width, settle_time, seed=0) -> dict:
    """Pour and settle one bed; its packing fraction, overlaps and the stepping's wall time."""
    sim = Simulation(bed_scene(material, stiffness, dt_safety, particles, width, settle_time, seed))
    steps = round(settle_time / sim.dt)
    row = {"stiffness_scale": stiffness, "dt_safety": dt_safety, "seed": seed, "dt_s": sim.dt}
    t0 = time.perf_counter()
    try:
        sim.advance(steps)
    except RunFailed as exc:
        return dict(row, status=f"failed: {exc}")
    wall = time.perf_counter() - t0
    s = sim.state
    weight_scale = s.n * s.mass.mean() * sim.scene["domain"]["gravity"] * 2 * s.radius.max()
    return dict(
        row,
        status="ok",
        packing_fraction=packing_fraction(s.x, s.radius, sim.hi),
        overlap_rest=overlap_now(sim),
        overlap_run_max=sim.max_overlap,
        ke_end=sim.kinetic_energy() / weight_scale,
        simulated_s=s.time,
        wall_s=wall,
        wall_per_sim_s=wall / s.time,
        particle_steps_per_s=s.n * steps / wall,
    )


MAIN_COLUMNS = {
    "stiffness_scale": "stiffness_scale",
    "dt_safety": "dt_safety",
    "dt_s": "dt (s)",
    "dt_bound": "dt set by",
    "steps_per_contact": "steps/contact",
    "e_err_mean_pct": "e err mean (%)",
    "e_err_worst_pct": "e err worst (%)",
    "packing_fraction": "phi",
    "phi_diff": "phi - phi_ref",
    "overlap_rest": "overlap at rest (/d)",
    "overlap_expected": "expected ref*s^(-2/3)",
    "overlap_run_max": "overlap max in run (/d)",
    "ke_end": "KE end/(N m g d)",
    "wall_per_sim_s": "wall s / sim s",
    "cost_vs_ref": "cost vs ref",
    "status": "status",
}
BOUNCE_KEYS = ("dt_bound", "steps_per_contact", "e_err_mean_pct", "e_err_worst_pct")  # into bed rows
BOUNCE_COLUMNS = {
    "stiffness_scale": "stiffness_scale",
    "dt_safety": "dt_safety",
    "dt_s": "dt (s)",
    "dt_bound": "dt set by",
    "steps_per_contact": "steps/contact",
    "e_measured": "e measured (mean)",
    "e_err_mean_pct": "e err mean (%)",
    "e_err_worst_pct": "e err worst (%)",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="bench-results/accuracy", help="folder for the CSV and markdown")
    parser.add_argument(
        "--quick", action="store_true", help="a tiny bed and grid (seconds; for tests, not for numbers)"
    )
    parser.add_argument("--particles", type=int, help=f"bed size (default {FULL['particles']})")
    parser.add_argument(
        "--settle-time", type=float, help=f"simulated pour, s (default {FULL['settle_time']})"
    )
    parser.add_argument(
        "--seeds", type=int, help=f"lattice seeds of the noise-floor case (default {FULL['seeds']})"
    )


def _compare(beds: list[dict], bounces: dict) -> tuple[list[dict], dict]:
    """The table rows: each bed with its bounce, and its differences from the reference bed."""
    ok = [b for b in beds if b["status"] == "ok"]
    if not ok:
        raise RuntimeError("every bed failed: " + "; ".join(b["status"] for b in beds))
    ref = min(ok, key=lambda b: (-b["stiffness_scale"], b["dt_safety"]))
    rows = []
    for b in beds:
        s = b["stiffness_scale"]
        hit = bounces[s, b["dt_safety"]]
        if not math.isclose(hit["dt_s"], b["dt_s"], rel_tol=1e-12):
            raise RuntimeError(f"bed and bounce time steps differ at {s:g}, {b['dt_safety']:g}")
        row = dict(b, **{k: hit[k] for k in BOUNCE_KEYS})
        if b["status"] == "ok":
            row["phi_diff"] = b["packing_fraction"] - ref["packing_fraction"]
            row["overlap_expected"] = ref["overlap_rest"] * (s / ref["stiffness_scale"]) ** (-2.0 / 3.0)
            row["cost_vs_ref"] = b["wall_per_sim_s"] / ref["wall_per_sim_s"]
        rows.append(row)
    return rows, ref


def overlap_exponent(beds: list[dict], dt_safety: float, key: str) -> float:
    """Least-squares slope of log(beds[key]) against log(stiffness_scale) at one dt_safety."""
    sweep = [b for b in beds if b["status"] == "ok" and b["dt_safety"] == dt_safety]
    if len({b["stiffness_scale"] for b in sweep}) < 2:
        return math.nan
    s = np.log([b["stiffness_scale"] for b in sweep])
    return float(np.polyfit(s, np.log([b[key] for b in sweep]), 1)[0])


def spread(same: list[dict]) -> tuple[float, float]:
    """Sample sd of phi, and of the overlap at rest relative to its mean, over seeds of one case."""
    same = [b for b in same if b["status"] == "ok"]
    if len(same) < 2:
        return math.nan, math.nan
    ov = np.array([b["overlap_rest"] for b in same])
    return float(np.std([b["packing_fraction"] for b in same], ddof=1)), float(ov.std(ddof=1) / ov.mean())


def main(args: argparse.Namespace) -> int:
    wall0 = time.perf_counter()
    cfg = dict(QUICK if args.quick else FULL)
    for key in ("particles", "settle_time", "seeds"):
        if getattr(args, key) is not None:
            cfg[key] = getattr(args, key)
    dts_grid = QUICK_GRID["dt_safety"] if args.quick else DT_SAFETY
    stiff_grid = QUICK_GRID["stiffness"] if args.quick else STIFFNESS
    soft, dts_ref = min(stiff_grid), STIFFNESS_DT_SAFETY
    cases = {(soft, d) for d in dts_grid} | {(s, dts_ref) for s in stiff_grid}
    cases = sorted(cases, key=lambda c: (-c[0], c[1]))
    material = thesis_material()

    bounces = {
        (s, d): bounce(material, s, d, cfg["phases"])
        for s in stiff_grid
        for d in (*dts_grid, *BOUNCE_EXTRA_DT_SAFETY)
    }
    bed = (cfg["particles"], cfg["width"], cfg["settle_time"])
    beds = []
    for s, d in cases:
        beds.append(settle_bed(material, s, d, *bed))
        print(f"bed: stiffness_scale {s:g}, dt_safety {d:g}: {beds[-1]['status']}", flush=True)
    same = [b for b in beds if (b["stiffness_scale"], b["dt_safety"]) == (soft, dts_ref)]
    same += [settle_bed(material, soft, dts_ref, *bed, seed=k) for k in range(1, cfg["seeds"])]
    rows, ref = _compare(beds, bounces)
    noise = {
        "case": (soft, dts_ref),
        "seeds": len(same),
        "sd": spread(same),
        "exponent_rest": overlap_exponent(beds, dts_ref, "overlap_rest"),
        "exponent_run": overlap_exponent(beds, dts_ref, "overlap_run_max"),
        "dt_safety": dts_ref,
    }
    text = report(rows, list(bounces.values()), ref, cfg, noise, time.perf_counter() - wall0)
    write_study(args.out, {"accuracy.csv": rows, "restitution.csv": list(bounces.values()),
                           "seeds.csv": same}, {"accuracy.md": text})
    return 0


def restitution_verdict(bounces: list[dict], limit_pct: float = 1.0) -> str:
    """The largest dt_safety whose worst restitution error stays below limit_pct, per stiffness."""
    parts = []
    for s in sorted({b["stiffness_scale"] for b in bounces}, reverse=True):
        mine = sorted((b for b in bounces if b["stiffness_scale"] == s), key=lambda b: b["dt_safety"])
        fine = None
        for b in mine:
            if b["e_err_worst_pct"] >= limit_pct:
                break
            fine = b
        parts.append(
            f"stiffness_scale {s:g}: dt_safety <= {fine['dt_safety']:g} "
            f"({fine['steps_per_contact']:.3g} steps/contact)"
            if fine
            else f"stiffness_scale {s:g}: none tested"
        )
    return (
        f"Worst restitution error below {limit_pct:g} % for every dt_safety tested up to: "
        + "; ".join(parts)
        + "."
    )


def softening_verdict(bounces: list[dict]) -> str:
    """How much softening moves the measured e at equal dt_safety: stiffest against softest."""
    by = {(b["stiffness_scale"], b["dt_safety"]): b for b in bounces}
    hi, lo = max(k[0] for k in by), min(k[0] for k in by)
    parts = [
        f"{d:g}: {100 * (by[hi, d]['e_measured'] - by[lo, d]['e_measured']) / by[lo, d]['e_scene']:+.3g} %"
        for d in sorted({k[1] for k in by})
    ]
    return (
        f"Softening, e(stiffness_scale {hi:g}) - e({lo:g}) in % of e, by dt_safety: "
        + "; ".join(parts)
        + ". Tsuji e does not depend on E; what differs is the steps per contact where the Rayleigh "
        "bound sets dt, and where the Hertz bound sets it the bounce is the same problem rescaled."
    )


def report(rows: list[dict], bounces: list[dict], ref: dict, cfg: dict, noise: dict, total: float) -> str:
    """The markdown report: the bed table, the restitution table, and what each column measures."""
    n, w, t = cfg["particles"], cfg["width"], cfg["settle_time"]
    (soft, dts), (phi_sd, ov_sd) = noise["case"], noise["sd"]
    bounces = sorted(bounces, key=lambda b: (-b["stiffness_scale"], b["dt_safety"]))
    return "\n".join(
        [
            "# DEM accuracy against cost",
            "",
            f"Bed: {n} glass spheres (d = 1 mm, E = 66 GPa x stiffness_scale, e = 0.9, mu = 0.29) "
            f"poured from the perturbed lattice into a {1e3 * w:g} x {2e3 * w:g} x 1 mm box "
            f"(planar), {t:g} s simulated. Reference (phi_ref, overlap ref, cost ref): "
            f"stiffness_scale {ref['stiffness_scale']:g}, dt_safety {ref['dt_safety']:g}.",
            "",
            markdown(rows, MAIN_COLUMNS),
            "",
            f"Noise floor of a pour ({noise['seeds']} lattice seeds at stiffness_scale {soft:g}, "
            f"dt_safety {dts:g}): sd(phi) = {fmt(phi_sd)}, sd(overlap at rest) / mean = "
            f"{fmt(ov_sd)}. Differences from the reference below about twice these are noise.",
            f"Overlap against stiffness_scale at dt_safety {noise['dt_safety']:g}, fitted power: "
            f"at rest {fmt(noise['exponent_rest'])} (Hertz under a fixed load: -2/3 = -0.667); "
            f"largest in the run {fmt(noise['exponent_run'])} (Hertz impact at a fixed speed, "
            "a_max ~ (m v^2 / k_n)^(2/5): -0.4).",
            "",
            f"## Restitution: one sphere onto the floor at {IMPACT_SPEED:g} m/s, gravity off, "
            f"{cfg['phases']} contact-onset phases per case",
            "",
            markdown(bounces, BOUNCE_COLUMNS),
            "",
            restitution_verdict(bounces),
            softening_verdict(bounces),
            "",
            "## Columns",
            "- dt: the auto time step, dt_safety x min(Rayleigh time, Hertz contact time at 1 m/s / 5).",
            "- steps/contact: the elastic Hertz duration of a sphere-floor impact at 1 m/s over dt.",
            "- e err: 100 (e_measured / e_scene - 1) of the single bounce; the mean and the worst over "
            "the contact-onset phases (a bed samples all of them).",
            "- phi: packing fraction of the bed's interior at the end (analysis.bed.packing_fraction).",
            "- overlap at rest: the largest overlap / diameter in the final state (pairs and walls); "
            "expected: the reference's times (stiffness_scale / the reference's)^(-2/3); "
            "overlap max in run: the largest at any step, the pour's transients included.",
            "- KE end/(N m g d): kinetic energy at the end over the bed's weight times a diameter "
            "(at rest: << 1).",
            "- wall s / sim s: wall time of the stepping alone per simulated second of this bed, on "
            "this machine (shared cores inflate it); cost vs ref: its ratio to the reference's.",
            "",
            f"Total wall time of the benchmark: {total:.0f} s.",
            "",
        ]
    )
