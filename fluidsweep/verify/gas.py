"""What accuracy costs in time, for the gas: `fluidsweep verify gas` (issue 4).

A small bubbling bed (demo-bed-like: `particles` glass spheres of 1 mm, E softened by
numerics.stiffness_scale, in a `width` x `height` x 1 mm box, exactly planar) is poured and settled
once with the gas off; every variant starts from a copy of that settled state (`Simulation(scene,
state)`), so differences between variants come from the knob, not from the pour. The gas starts at
once with superficial velocity `velocity` (about 1.8 u_mf, Wen-Yu u_mf = 0.55 m/s for these
spheres). Four knobs (GROUPS) are varied around BASE:
- grid resolution: `cells_across` square cells across the width (gas.cells = [nx, round(H nx / W)]);
- numerics.gas_substeps: DEM steps per gas step (gas dt = substeps x DEM dt), and "auto"
  (`coupling.gas_phase.choose_substeps`: 41 on this bed, bound by the gas Courant number);
- numerics.gas_tolerance: SIMPLE's stopping residual;
- numerics.gas_algorithm: SIMPLE at the base tolerance, PISO with 2 and 3 pressure corrections
  (numerics.gas_piso_correctors) and PISO 2 at 20 and 50 substeps (issue 12), all against SIMPLE at
  tolerance 1e-8 and the base substeps.
Each knob's reference is its most accurate value (finest grid, fewest substeps, tightest tolerance,
SIMPLE at 1e-8) with the other settings at BASE. `--knobs` runs only some groups.

Measured per variant, after `startup` s of gas (left out): the bed pressure drop Delta P (PHYSICS.md
7) sampled every `sample_interval` s (right after a gas step) over `window` s; its mean and standard
deviation; the CPU and wall time of `Simulation.advance` per simulated second (gas on).

Noise. Delta P of a bubbling bed fluctuates with the bubbles' correlation time, so its mean and std
over a finite window are uncertain. Their standard errors come from batch means
(`analysis.batches.batch_errors`): the window is cut into `batches` equal batches, se(mean) =
sd(batch means) / sqrt(B), and se(std) from the batch variances by the delta method. A difference
from the reference gets its error from the batch-wise differences of the two series (paired):
variants that start from one bed stay correlated for a while, and the paired error is right either
way, where sqrt(se^2 + se_ref^2) would overstate it. The "repeat" group reruns BASE with the settled
bed's velocities perturbed by PERTURBATION m/s: a change that should change nothing, so its
difference should lie within about two of its errors. tau (the integrated autocorrelation time) says
how many correlation times a batch spans.

Pairing needs the samples at the same times in every variant: they are taken every `every` DEM
steps, a multiple of the least common multiple of the substeps of all GROUPS ("auto" as it resolves
on the bed; also when `--knobs` runs only some), so each falls right after a gas step of every
variant (with auto's 41 in the lcm that is every 4100 DEM steps, 8 ms: a third of Delta P's
correlation time, so the coarser sampling costs the errors little); a row may then pair with a
reference at other substeps (PISO at 20 and 50 with SIMPLE at 10), and a partial table samples at the
full table's times.

Outputs in --out: gas.md (the table and what its columns mean), gas.csv (the table),
gas_series.csv (every run's Delta P samples).
"""

from __future__ import annotations

import argparse
import copy
import math
import time

import numpy as np

from fluidsweep.analysis.batches import batch_errors, correlation_time
from fluidsweep.coupling.gas_phase import choose_substeps
from fluidsweep.engine import RunFailed, Simulation
from fluidsweep.io.tables import fmt, markdown
from fluidsweep.numbers import u_mf_wen_yu
from fluidsweep.scene import Scene
from fluidsweep.verify.common import code_version, settle, write_study

FULL = {
    "particles": 300,
    "width": 0.020,
    "height": 0.060,
    "velocity": 1.0,
    "settle_time": 0.25,
    "startup": 0.1,
    "window": 0.5,
    "sample_interval": 1e-3,
    "batches": 8,
}
QUICK = {
    "particles": 60,
    "width": 0.010,
    "height": 0.020,
    "velocity": 1.0,
    "settle_time": 0.02,
    "startup": 0.002,
    "window": 0.006,
    "sample_interval": 2.5e-4,
    "batches": 4,
}
BASE = {"cells_across": 10, "gas_substeps": 10, "gas_tolerance": 1e-6, "gas_algorithm": "simple",
        "gas_piso_correctors": 2}
QUICK_BASE = dict(BASE, cells_across=5)


def one_knob(key: str, values: tuple, reference) -> tuple[list, object]:
    """A group that varies `key` alone: its rows (value, {key: value}) and its reference value."""
    return [(v, {key: v}) for v in values], reference


PISO = {"gas_algorithm": "piso"}
# A group: its rows (value shown, the setting's changes from the base) and the value of its reference.
ALGORITHMS = ([("simple 1e-8", {"gas_tolerance": 1e-8}),
               ("simple (base)", {}),
               ("piso 2", PISO),
               ("piso 3", dict(PISO, gas_piso_correctors=3)),
               ("piso 2, substeps 20", dict(PISO, gas_substeps=20)),
               ("piso 2, substeps 50", dict(PISO, gas_substeps=50))], "simple 1e-8")
GROUPS = {
    "cells_across": one_knob("cells_across", (5, 10, 20), 20),
    "gas_substeps": one_knob("gas_substeps", (5, 10, 20, 50, "auto"), 5),
    "gas_tolerance": one_knob("gas_tolerance", (1e-8, 1e-6, 1e-4, 1e-3), 1e-8),
    "gas_algorithm": ALGORITHMS,
}
QUICK_GROUPS = {
    "cells_across": one_knob("cells_across", (5, 10), 10),
    "gas_substeps": one_knob("gas_substeps", (10, 20), 10),
    "gas_tolerance": one_knob("gas_tolerance", (1e-6, 1e-4), 1e-6),
    "gas_algorithm": ALGORITHMS,
}
GROUP_NAMES = (*GROUPS, "repeat")  # "repeat": the base again from a perturbed start
STIFFNESS_SCALE = 1e-3
PERTURBATION = 1e-6  # m/s, the repeat's velocity perturbation


def bed_scene(cfg: dict, setting: dict | None) -> Scene:
    """The bench bed; with a setting (the keys of BASE), its [gas] table and gas numerics (the gas
    starts at settle_time), without one the dry pour."""
    w, h = cfg["width"], cfg["height"]
    data = {
        "name": "bench-gas",
        "domain": {"width": w, "height": h, "thickness": 0.001},
        "particles": {"count": cfg["particles"]},
        "numerics": {"stiffness_scale": STIFFNESS_SCALE},
        "run": {"settle_time": cfg["settle_time"], "duration": 0.0},
        "output": {"snapshots": False},
    }
    if setting is not None:
        nx = setting["cells_across"]
        data["gas"] = {"inlet_velocity": cfg["velocity"], "cells": [nx, max(2, round(h * nx / w))]}
        data["numerics"] |= {k: v for k, v in setting.items() if k != "cells_across"}
    return Scene.from_dict(data)


def bed_weight(sim: Simulation) -> float:
    """Delta P the bed must carry when fluidised: its buoyant weight per area (rho_s - rho_g) N V_p g
    / (W T) plus the gas's own head rho_g g H, which the measured Delta P includes (PHYSICS.md 7)."""
    s, g, d = sim.state, sim.scene["gas"], sim.scene["domain"]
    volume = float(np.sum(4.0 / 3.0 * math.pi * s.radius**3))
    rho_s = sim.scene["particles"]["density"]
    return ((rho_s - g["density"]) * volume * d["gravity"] / (d["width"] * d["thickness"])
            + g["density"] * d["gravity"] * d["height"])


def measure(cfg: dict, setting: dict, settled, dt: float, substep_lcm: int, perturb: float = 0.0):
    """One variant from the settled state: its row (Delta P statistics with their batch-means errors,
    cost) and its Delta P series (None if the run failed)."""
    sim = Simulation(bed_scene(cfg, setting), copy.deepcopy(settled))
    if not math.isclose(sim.dt, dt, rel_tol=1e-12):
        raise RuntimeError(f"variant {setting} has dt {sim.dt:.6g} s, the settled bed {dt:.6g} s")
    if perturb:
        v = sim.state.v
        v[:, :2] += perturb * np.random.default_rng(1).standard_normal((len(v), 2))
    every = substep_lcm * max(1, round(cfg["sample_interval"] / (dt * substep_lcm)))
    skip = math.ceil(cfg["startup"] / (every * dt))
    samples = math.ceil(cfg["window"] / (every * dt))
    cells = sim.gas.grid
    row = dict(setting, cells=f"{cells.nx} x {cells.ny}", gas_dt_s=sim.gas.dt, weight_pa=bed_weight(sim),
               substeps_used=sim.gas.substeps, substeps_rule=sim.gas.substeps_rule,
               cell_diameters=cells.dx / (2 * sim.state.radius.max()))
    dp = np.empty(samples)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        sim.advance(skip * every)
        for k in range(samples):
            sim.advance(every)
            dp[k] = sim.gas.pressure_drop()
    except RunFailed as exc:
        return dict(row, status=f"failed: {exc}"), None
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    simulated = (skip + samples) * every * dt
    se_mean, se_std = batch_errors(dp, cfg["batches"])
    gas = sim.gas
    tau = correlation_time(dp, every * dt)
    return dict(
        row,
        status="ok",
        samples=samples,
        mean_pa=float(dp.mean()),
        se_mean_pa=se_mean,
        std_pa=float(dp.std(ddof=1)),
        se_std_pa=se_std,
        mean_over_weight=float(dp.mean()) / row["weight_pa"],
        tau_s=tau,
        batch_over_tau=samples * every * dt / cfg["batches"] / tau if tau > 0 else math.inf,
        iterations_per_step=gas.state.iterations / gas.state.steps,
        not_converged=gas.not_converged,
        floor_hits=gas.floor_hits,
        cpu_per_sim_s=cpu / simulated,
        t_first_s=(skip + 1) * every * dt,
        sample_interval_s=every * dt,
        wall_per_sim_s=wall / simulated,
    ), dp


def compare(rows: list[dict], series: list, ref: int, batches: int) -> list[dict]:
    """The rows with their differences from rows[ref] and the differences' paired batch-means errors
    (`batch_errors` with ref; 0 for the reference itself)."""
    base, out = rows[ref], []
    for i, r in enumerate(rows):
        r = dict(r, reference=i == ref)
        if r["status"] == "ok" and base["status"] == "ok":
            if any(r[k] != base[k] for k in ("t_first_s", "sample_interval_s", "samples")):
                raise ValueError(f"{r['knob']} {r['value']}: samples at other times than its reference's")
            err = batch_errors(series[i], batches, series[ref])
            for key, e in zip(("mean", "std"), err, strict=True):
                r[f"d_{key}_pa"] = r[f"{key}_pa"] - base[f"{key}_pa"]
                r[f"d_{key}_err_pa"] = e
            r["cpu_vs_ref"] = r["cpu_per_sim_s"] / base["cpu_per_sim_s"]
        out.append(r)
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="bench-results/gas", help="folder for the CSV and markdown")
    parser.add_argument(
        "--quick", action="store_true", help="a tiny bed, two values a knob (for tests, not for numbers)"
    )
    for key, text in (("window", "measured simulated time per variant, s"),
                      ("startup", "gas time left out before the window, s"),
                      ("velocity", "superficial gas velocity, m/s")):
        parser.add_argument(f"--{key}", type=float, help=f"{text} (default {FULL[key]})")
    parser.add_argument("--batches", type=int, help=f"batch means per error (default {FULL['batches']})")
    parser.add_argument("--knobs", nargs="+", choices=GROUP_NAMES, metavar="GROUP",
                        help=f"only these groups, of {', '.join(GROUP_NAMES)} (default all)")


def setting_key(base: dict, changes: dict) -> tuple:
    return tuple(dict(base, **changes).items())


def tabulate(runs: dict, series: dict, repeat: dict | None, repeat_series, base: dict, groups: dict,
             batches: int) -> list[dict]:
    """The table: each group's rows against its reference, then the repeat (if run) against BASE."""
    rows = []
    for name, (entries, reference) in groups.items():
        keys = [setting_key(base, changes) for _, changes in entries]
        values = [value for value, _ in entries]
        group = [dict(runs[k], knob=name, value=v) for k, v in zip(keys, values, strict=True)]
        rows += compare(group, [series[k] for k in keys], values.index(reference), batches)
    if repeat is None:
        return rows
    key = tuple(base.items())
    pair = [dict(runs[key], knob="repeat", value="base"),
            dict(repeat, knob="repeat", value=f"base, v + {PERTURBATION:g} m/s noise")]
    return rows + compare(pair, [series[key], repeat_series], 0, batches)


def series_rows(runs: dict, series: dict, repeat: dict | None, repeat_series) -> list[dict]:
    """Every run's Delta P samples, long format (time since the gas start)."""
    out = []
    done = [(runs[k], series[k], False) for k in runs] + ([(repeat, repeat_series, True)] if repeat else [])
    for run, dp, perturbed in done:
        if dp is None:
            continue
        t = run["t_first_s"] + run["sample_interval_s"] * np.arange(dp.size)
        setting = {k: run[k] for k in BASE}
        out += [dict(setting, perturbed=perturbed, t_gas_s=a, pressure_drop_pa=b)
                for a, b in zip(t, dp, strict=True)]
    return out


def main(args: argparse.Namespace) -> int:
    wall0 = time.perf_counter()
    cfg = dict(QUICK if args.quick else FULL)
    for key in ("window", "startup", "velocity", "batches"):
        if getattr(args, key) is not None:
            cfg[key] = getattr(args, key)
    base, every_group = (QUICK_BASE, QUICK_GROUPS) if args.quick else (BASE, GROUPS)
    names = list(args.knobs or GROUP_NAMES)
    groups = {name: every_group[name] for name in every_group if name in names}
    settings = {tuple(base.items()): dict(base)} if "repeat" in names else {}
    for entries, _ in groups.values():
        for _, changes in entries:
            settings.setdefault(setting_key(base, changes), dict(base, **changes))
    version = code_version()
    settled, dt = settle(bed_scene(cfg, None))
    # Sample times from the substeps of every group, so that a partial table samples as the full one.
    every_setting = [base] + [dict(base, **changes)
                              for entries, _ in every_group.values() for _, changes in entries]
    lcm = math.lcm(*(choose_substeps(bed_scene(cfg, s), dt)[0] for s in every_setting))
    runs, series = {}, {}
    for key, s in settings.items():
        runs[key], series[key] = measure(cfg, s, settled, dt, lcm)
        print(f"gas: {s}: {runs[key]['status']}", flush=True)
    repeat, repeat_series = None, None
    if "repeat" in names:
        repeat, repeat_series = measure(cfg, base, settled, dt, lcm, PERTURBATION)
        print(f"gas: {base}, perturbed start: {repeat['status']}", flush=True)
    rows = tabulate(runs, series, repeat, repeat_series, base, groups, cfg["batches"])

    text = report(rows, cfg, base, dt, time.perf_counter() - wall0, version)
    write_study(args.out, {"gas.csv": rows,
                           "gas_series.csv": series_rows(runs, series, repeat, repeat_series)},
                {"gas.md": text})
    return 0


COLUMNS = {
    "knob": "knob",
    "value": "value",
    "reference": "ref",
    "cells": "cells",
    "cell_diameters": "cell/d",
    "substeps_used": "substeps",
    "gas_tolerance": "tolerance",
    "gas_algorithm": "algorithm",
    "gas_piso_correctors": "correctors",
    "iterations_per_step": "SIMPLE it/step",
    "mean_pa": "mean dP (Pa)",
    "mean_over_weight": "mean/weight",
    "d_mean_pa": "d mean (Pa)",
    "d_mean_err_pa": "+/- (Pa)",
    "std_pa": "std dP (Pa)",
    "d_std_pa": "d std (Pa)",
    "d_std_err_pa": "+/- (Pa) ",
    "tau_s": "tau (s)",
    "batch_over_tau": "batch/tau",
    "cpu_per_sim_s": "CPU s / sim s",
    "cpu_vs_ref": "cost vs ref",
    "wall_per_sim_s": "wall s / sim s",
    "not_converged": "not conv.",
    "floor_hits": "floor hits",
    "status": "status",
}


def report(rows: list[dict], cfg: dict, base: dict, dt: float, total: float, version: str) -> str:
    """The markdown report: the table and what its columns measure."""
    radius, density = 5.0e-4, 2600.0
    umf = u_mf_wen_yu(radius, density, 1.23, 1.8e-5)
    ok = [r for r in rows if r["status"] == "ok"]
    return "\n".join(
        [
            "# Gas accuracy against cost",
            "",
            f"Bed: {cfg['particles']} glass spheres (d = 1 mm, E = 66 GPa x {STIFFNESS_SCALE:g}, e = 0.9) "
            f"in a {1e3 * cfg['width']:g} x {1e3 * cfg['height']:g} x 1 mm box (planar), poured and "
            f"settled once for {cfg['settle_time']:g} s; U = {cfg['velocity']:g} m/s = "
            f"{cfg['velocity'] / umf:.2f} u_mf (Wen-Yu {umf:.3g} m/s); DEM dt {dt:.3g} s. Each variant: "
            f"{cfg['startup']:g} s of gas left out, then Delta P every {cfg['sample_interval']:g} s for "
            f"{cfg['window']:g} s; errors from {cfg['batches']} batch means. Base: "
            + ", ".join(f"{k} {fmt(v)}" for k, v in base.items())
            + "; each knob's reference (ref) is its most accurate value. Every run samples at the same "
            f"times (every {fmt(ok[0]['sample_interval_s']) if ok else '-'} s, right after a gas step of "
            "each), so any two pair.",
            "",
            f"Code: {version}.",
            "",
            markdown(rows, COLUMNS),
            "",
            "- d mean, d std: this row minus its group's reference; +/-: one standard error of the "
            "difference, from the batch means of the two series' differences (paired: the runs share "
            "their start and stay correlated for a while). |d| below about 2 of them is not a measured "
            "change. tau: integrated autocorrelation time of Delta P; batch/tau: correlation times a "
            "batch spans (the errors need several). The repeat group is the same setting from a start "
            f"perturbed by {PERTURBATION:g} m/s, a change that should change nothing: a check of the errors.",
            "- mean/weight: mean Delta P over the bed's buoyant weight per area plus the gas head rho_g g H "
            f"({fmt(ok[0]['weight_pa']) if ok else '-'} Pa); 1 when fluidised.",
            "- cell/d: cell width in particle diameters (below 3 the gas core warns); SIMPLE it/step: mean "
            "iterations per gas step (PISO: its pressure corrections, `correctors`; SIMPLE ignores that "
            "column, PISO the tolerance); not conv.: gas steps stopped at gas_max_iterations; floor hits: "
            "cells clipped at the void-fraction floor, summed over gas steps.",
            "- CPU s / sim s: process CPU time of the stepping per simulated second with the gas on "
            "(single-threaded kernels, so it is the cost free of other load); wall s / sim s on this "
            "machine, shared cores inflate it; cost vs ref: CPU ratio to the group's reference.",
            "",
            f"Total wall time of the benchmark: {total:.0f} s.",
            "",
        ]
    )
