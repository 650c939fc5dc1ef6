"""Cohesion against the granular Bond number: `fluidsweep verify cohesion` (issue 3, thesis Fig. 4.1).

A planar column of glass spheres (thesis material, d = 1 mm, one diameter thick) is released in a
box under gravity and left until it comes to rest, dry and wet at surface tensions spanning
Bo_g = F_c,max / (m g) = 2 pi R gamma / (m g) (`fluidsweep.numbers.bond_number`) from 0.03 to 30.
Thesis 4.1 (after Nase et al. 2001): essentially no cohesive effect below Bo_g = 1, a sharp
transition above it.

- The column: `columns` spheres wide and `rows` high on a hexagonal lattice with every neighbour
  touching (centre spacing 2R (1 - CONTACT_GAP)), so that the wet kernel forms a bridge at every
  lattice contact on the first step (bridges form only on contact). A lattice is symmetric, so each
  sphere gets a random initial velocity of PERTURBATION sqrt(g d) rms per in-plane component
  (seeded): the seeds give the run-to-run spread.
- The liquid: the default bridge volume (Vhat = 1e-3) and contact angle, viscosity VISCOSITY.
  Bo_g compares static forces only. With water's viscosity the lubrication forces dissipate the
  collapse and the heap ends taller than the dry one even at Bo_g = 0.03; the main series uses a
  100 times less viscous liquid so that Bo_g is the only group that changes, and the full study
  adds the water series beside it to show the difference.
- Softened contacts: E x STIFFNESS_SCALE, so that the auto time step is large; the largest overlap
  of each case is reported (a few % of d at the impacts, well below the engine's 10 % limit).
- At rest: kinetic energy below REST_KE N m g d (rms speed 0.44 mm/s; checked every CHECK_EVERY s)
  once MIN_TIME has passed (several free-fall times sqrt(2 H_0 / g) of the column: 0.05 s for 12
  rows, 0.07 s for 24), or t_max.
- The dry reference: spheres without rolling resistance and with friction 0.29 (just above the
  tan 15 deg = 0.27 that a pyramid of three touching spheres needs to stand) form no heap: the dry
  column spreads over the floor until the side walls stop it (in a wider box it creeps on to a
  single layer and single spheres roll on). The box is therefore columns x rows / COVERAGE
  diameters wide, so that the dry deposit covers the floor COVERAGE times and comes to rest against
  the walls (60 d for 72 spheres). "Like dry" means: spreads as far as the dry column does.
- Measures, final over initial: the height ratio H / H_0 (top of the highest sphere), the
  centre-of-mass height ratio, and the runout sigma_x / sigma_x0 - 1, sigma_x the rms distance of
  the centres from the column's axis: for a uniform layer of half-width L it is L / sqrt(3), so
  this is (L - L_0) / L_0 of a layer, and unlike the outermost sphere it is not set by the few
  spheres that roll away to the walls. The core runout is the same for the median distance (L / 2
  for a layer): set by the half of the spheres nearest the axis, so not by strays in a wide box.
- With rolling resistance (`--rolling-friction MU_R`, issue 17: `particles.rolling_friction`,
  PHYSICS.md / README "Rolling resistance") the dry column forms a heap of its own, so the box is
  WIDE_BOX diameters per row (480 d for 12 rows, 960 for 24): 3 to 4 times the span of the dry
  deposit with mu_r = 0.1 (its outermost sphere ends at most 80 d from the axis for 12 rows, 112 d
  for 24, three seeds each; wet, 91 and 138 d), and `wall gap` (the smallest distance of a sphere
  from a side wall at the end) shows in every case that no sphere reached a wall. The rolling
  series adds, per height and seed, the dry column without rolling resistance in the same box: it
  is still spreading at t_max, a single layer over nearly the whole floor.
- Heap angle: that of the triangular heap with the height h and the cross-section A of the deposit
  above its first layer (the top surface, the upper envelope of the spheres, above y = d):
  tan theta = h^2 / A. It is the slope of a triangular heap, small for a flat deposit two layers
  high, and 0 where nothing stands a quarter diameter above the first layer. Unlike a fit of the
  flanks it needs no band of heights, which a heap three or four spheres high does not have.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from fluidsweep.engine import Simulation
from fluidsweep.io.tables import fmt, markdown
from fluidsweep.numbers import GRAVITY, bond_number
from fluidsweep.scene import Scene
from fluidsweep.verify.common import thesis_material, write_study

CONTACT_GAP = 1e-10  # relative: centres 2R (1 - 1e-10) apart overlap by 1e-13 m, so bridges form
PERTURBATION = 0.01  # rms initial speed per component, in units of sqrt(g d)
STIFFNESS_SCALE = 1e-4  # E = 6.6 MPa
VISCOSITY = 1e-5  # Pa s, main series: viscous forces negligible (see the module docstring)
WATER_VISCOSITY = 1e-3  # Pa s
REST_KE = 1e-5  # at rest: kinetic energy below this times N m g d
CHECK_EVERY = 0.025  # s between rest checks
MIN_TIME = 0.3  # s before a case may count as at rest
COVERAGE = 1.2  # spheres in the column per diameter of box width
ROLLING_FRICTION = 0.1  # mu_r of `--rolling-friction` without a value: the pour of test_rolling.py
WIDE_BOX = 40  # box width per row of the column, in diameters, with rolling resistance

FULL = {
    "columns": 6,
    "rows": (12, 24),
    "seeds": 3,
    "bond": (0.03, 0.1, 0.3, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 7.0, 10.0, 30.0),
    "water": True,  # the water-viscosity series: the first `rows`, seed 0
    "t_max": 1.5,
    "rolling_friction": 0.0,
}
QUICK = {"columns": 6, "rows": (12,), "seeds": 2, "bond": (0.1, 10.0), "water": False, "t_max": 1.5,
         "rolling_friction": 0.0}


def hex_column(columns: int, rows: int, radius: float, x0: float) -> np.ndarray:
    """Centres of a hexagonal column standing on the floor y = 0 in the plane z = R: row j holds
    `columns` spheres from x0 + R, every other row shifted by R; neighbours touch (CONTACT_GAP)."""
    s = 2.0 * radius * (1.0 - CONTACT_GAP)
    j, i = np.divmod(np.arange(columns * rows), columns)
    x = np.empty((columns * rows, 3))
    x[:, 0] = x0 + radius + i * s + 0.5 * s * (j % 2)
    x[:, 1] = radius + j * s * math.sqrt(3.0) / 2.0
    x[:, 2] = radius
    return x


def gamma_for_bond(bond: float, material: dict) -> float:
    """The surface tension that gives Bo_g = bond (Bo_g is proportional to gamma)."""
    return bond / bond_number(material["radius"], material["density"], 1.0, GRAVITY)


def box_width(columns: int, rows: int, rolling: bool = False) -> int:
    """Box width in diameters: the column's spheres cover the floor COVERAGE times; with rolling
    resistance (`rolling`) WIDE_BOX diameters per row, so that the heap stands free of the walls."""
    return WIDE_BOX * rows if rolling else round(columns * rows / COVERAGE)


def column_scene(columns, rows, gamma, viscosity, seed, material=None, box=None) -> Scene:
    """The released column in a box `box` diameters wide (default `box_width`) and two column
    heights tall."""
    material = material or thesis_material()
    r = material["radius"]
    d = 2.0 * r
    width = (box or box_width(columns, rows)) * d
    x = hex_column(columns, rows, r, 0.5 * width - (columns + 0.5) * r)
    v = np.zeros_like(x)
    v[:, :2] = np.random.default_rng(seed).normal(0.0, PERTURBATION * math.sqrt(GRAVITY * d), (len(x), 2))
    data = {
        "name": "cohesion-column",
        "domain": {"width": width, "height": 2.0 * (x[:, 1].max() + r), "thickness": d,
                   "gravity": GRAVITY},
        "particles": dict(material, positions=x.tolist(), velocities=v.tolist()),
        "numerics": {"stiffness_scale": STIFFNESS_SCALE},
        "run": {"duration": 0.0, "seed": seed},
        "output": {"snapshots": False},
    }
    if gamma > 0.0:
        data["liquid"] = {"surface_tension": gamma, "viscosity": viscosity}
    return Scene.from_dict(data)


def heap_angle(x: np.ndarray, r: float) -> float:
    """The deposit's angle in degrees (module docstring): that of the triangular heap with the same
    height h and cross-section A above the first layer (y = 2r), tan theta = h^2 / A, the top surface
    of the spheres sampled every r / 5; 0 where nothing stands a quarter diameter above the first
    layer (a sphere resting on two of it stands 0.87 d higher where they touch, 0.25 d where their
    centres are 1.94 d apart)."""
    xs = np.arange(x[:, 0].min() - r, x[:, 0].max() + r, 0.2 * r)
    top = np.zeros_like(xs)
    for cx, cy in x[:, :2]:
        near = slice(*np.searchsorted(xs, (cx - r, cx + r)))
        top[near] = np.maximum(top[near], cy + np.sqrt(np.maximum(r * r - (xs[near] - cx) ** 2, 0.0)))
    above = np.maximum(top - 2.0 * r, 0.0)
    if above.max() < 0.5 * r:
        return 0.0
    return math.degrees(math.atan(above.max() ** 2 / (above.sum() * 0.2 * r)))


def collapse(columns=6, rows=12, bond=0.0, viscosity=VISCOSITY, seed=0, t_max=1.5, rolling_friction=0.0,
             box=None) -> dict:
    """One column, dry (bond = 0) or wet at Bo_g = bond, with rolling friction mu_r, in a box `box`
    diameters wide (default `box_width`), released and run to rest: one table row."""
    material = thesis_material()
    if rolling_friction > 0.0:
        material["rolling_friction"] = rolling_friction
    r = material["radius"]
    box = box or box_width(columns, rows)
    gamma = gamma_for_bond(bond, material) if bond > 0 else 0.0
    sim = Simulation(column_scene(columns, rows, gamma, viscosity, seed, material, box))
    s = sim.state
    wet = sim.liquid is not None
    h0, cm0 = s.x[:, 1].max() + r, s.x[:, 1].mean()
    centre = 0.5 * sim.hi[0]
    sigma0 = np.sqrt(np.mean((s.x[:, 0] - centre) ** 2))
    median0 = np.median(np.abs(s.x[:, 0] - centre))
    bridges0 = int(np.count_nonzero(s.hist[:, 3])) if wet else 0
    scale = s.n * s.mass.mean() * GRAVITY * 2.0 * r
    chunk = max(1, round(CHECK_EVERY / sim.dt))
    t0 = time.perf_counter()
    ke = sim.kinetic_energy() / scale
    while s.time < t_max:
        sim.advance(chunk)
        ke = sim.kinetic_energy() / scale
        if ke < REST_KE and s.time >= MIN_TIME:
            break
    wall = time.perf_counter() - t0
    return {
        "rows": rows,
        "columns": columns,
        "box": box,
        "rolling_friction": rolling_friction,
        "viscosity": viscosity if wet else math.nan,
        "seed": seed,
        "gamma": gamma,
        "bond": bond,
        "height_ratio": (s.x[:, 1].max() + r) / h0,
        "cm_ratio": s.x[:, 1].mean() / cm0,
        "runout": np.sqrt(np.mean((s.x[:, 0] - centre) ** 2)) / sigma0 - 1.0,
        "core_runout": np.median(np.abs(s.x[:, 0] - centre)) / median0 - 1.0,
        "heap_angle": heap_angle(s.x, r),
        "wall_gap": min(s.x[:, 0].min() - r, sim.hi[0] - s.x[:, 0].max() - r) / (2.0 * r),
        "bridges_initial": bridges0,
        "bridges_final": int(np.count_nonzero(s.hist[:, 3])) if wet else 0,
        "t_end_s": s.time,
        "at_rest": bool(ke < REST_KE),
        "ke_end": ke,
        "max_overlap": sim.max_overlap,
        "dt_s": sim.dt,
        "wall_s": wall,
    }


def study(cfg: dict, log=print) -> list[dict]:
    """Every case of the study: per column height and seed the dry column and each Bo_g at
    VISCOSITY, with rolling friction cfg["rolling_friction"]; with cfg["water"] the first height's
    Bo_g series at WATER_VISCOSITY, seed 0. With rolling friction the box is the wide one and each
    height and seed adds the dry column without rolling friction in it."""
    mu_r = cfg["rolling_friction"]
    cases = [(rows, bond, VISCOSITY, seed, mu_r) for rows in cfg["rows"] for seed in range(cfg["seeds"])
             for bond in (0.0, *cfg["bond"])]
    if mu_r > 0.0:
        cases += [(rows, 0.0, VISCOSITY, seed, 0.0) for rows in cfg["rows"] for seed in range(cfg["seeds"])]
    if cfg["water"]:
        cases += [(cfg["rows"][0], bond, WATER_VISCOSITY, 0, mu_r) for bond in cfg["bond"]]
    out = []
    for rows, bond, mu, seed, rolling in cases:
        box = box_width(cfg["columns"], rows, mu_r > 0.0)
        out.append(collapse(cfg["columns"], rows, bond, mu, seed, cfg["t_max"], rolling, box))
        c = out[-1]
        log(f"{cfg['columns']} x {rows}, mu_r {rolling:g}, Bo_g {bond:g}, mu_l {mu:g}, seed {seed}: H/H0 "
            f"{c['height_ratio']:.3f}, {c['t_end_s']:.2f} s simulated, {c['wall_s']:.1f} s wall")
    return out


MEANS = ("height_ratio", "cm_ratio", "runout", "core_runout", "heap_angle", "bridges_initial",
         "bridges_final", "max_overlap")


def summarise(cases: list[dict]) -> list[dict]:
    """Mean and sample sd over seeds of each (rows, mu_r, viscosity, Bo_g), the smallest wall gap,
    dry first in each height and mu_r."""
    groups: dict[tuple, list[dict]] = {}
    for c in cases:
        groups.setdefault((c["rows"], c["rolling_friction"], c["viscosity"], c["bond"]), []).append(c)
    out = []
    for (rows, mu_r, mu, bond), same in groups.items():
        row = {"rows": rows, "columns": same[0]["columns"], "box": same[0]["box"], "rolling_friction": mu_r,
               "viscosity": mu, "bond": bond, "gamma": same[0]["gamma"], "seeds": len(same),
               "at_rest": all(c["at_rest"] for c in same), "wall_gap": min(c["wall_gap"] for c in same)}
        for key in MEANS:
            vals = np.array([c[key] for c in same], dtype=float)
            row[key] = float(vals.mean())
            row[key + "_sd"] = float(vals.std(ddof=1)) if len(vals) > 1 else math.nan
        out.append(row)
    return sorted(out, key=lambda r: (r["rows"], r["rolling_friction"], not math.isnan(r["viscosity"]),
                                      r["viscosity"], r["bond"]))


def dry_reference(summary: list[dict], rows: int, rolling_friction: float = 0.0) -> dict:
    """The dry row of one column height and rolling friction."""
    return next(r for r in summary
                if r["rows"] == rows and r["bond"] == 0.0 and r["rolling_friction"] == rolling_friction)


def _label(r: dict, rolling: bool = False) -> str:
    """A series' legend: column size, with `rolling` mu_r and the box, and the liquid's viscosity."""
    extra = f", mu_r = {r['rolling_friction']:g}, box {r['box']} d" if rolling else ""
    return (f"{r['columns']} x {r['rows']}{extra}"
            + ("" if math.isnan(r["viscosity"]) else f", mu_l = {r['viscosity']:g} Pa s"))


PLOTTED = {
    "height_ratio": "final / initial height H / H_0",
    "cm_ratio": "final / initial centre-of-mass height",
    "runout": "runout sigma_x / sigma_x0 - 1",
    "core_runout": "core runout (median |x - x_axis|) / median_0 - 1",
}


def plot(summary: list[dict], path: Path, reference: list[dict] | None = None) -> None:
    """Height ratio, centre-of-mass height ratio, runout and core runout against Bo_g (log axis),
    one series per column height, mu_r, box and viscosity with the seeds' sd as error bars, the dry
    values as horizontal lines (dotted: without rolling friction in a rolling study's box; the
    runouts only of a deposit at rest), Bo_g = 1 marked; the rows of `reference` (the study without
    rolling friction, beside a rolling one) faded, with open markers. Writes path (PNG) and the same
    figure as SVG beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rolling = any(r["rolling_friction"] for r in summary)
    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(20, 6.4 if rolling else 4.8))
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colour = {rows: cycle[k % len(cycle)] for k, rows in enumerate(sorted({r["rows"] for r in summary}))}
    for faded, rows_of in ((True, reference or []), (False, summary)):
        alpha = 0.45 if faded else 1.0
        series: dict[tuple, list[dict]] = {}
        for r in rows_of:
            if r["rows"] not in colour:
                continue
            if r["bond"] == 0.0:
                ls = ":" if rolling and not faded and not r["rolling_friction"] else "--"
                for ax, key in zip(axes, PLOTTED, strict=True):
                    if not r["at_rest"] and key.endswith("runout"):
                        continue  # still spreading: its runout is off any scale (the table has it)
                    ax.axhline(r[key], ls=ls, lw=1, color=colour[r["rows"]], alpha=alpha,
                               label=f"dry, {_label(r, rolling)}")
                continue
            series.setdefault((r["rows"], r["rolling_friction"], r["viscosity"]), []).append(r)
        for (rows, _, mu), pts in series.items():
            for ax, key in zip(axes, PLOTTED, strict=True):
                sd = [0.0 if math.isnan(p[key + "_sd"]) else p[key + "_sd"] for p in pts]
                ax.errorbar([p["bond"] for p in pts], [p[key] for p in pts], yerr=sd,
                            fmt="o-" if mu == VISCOSITY else "s:", ms=4, capsize=2, color=colour[rows],
                            alpha=alpha, mfc="none" if faded else colour[rows], label=_label(pts[0], rolling))
    for ax, name in zip(axes, PLOTTED.values(), strict=True):
        ax.set_xscale("log")
        ax.axvline(1.0, color="k", lw=0.8, ls=":", label="Bo_g = 1")
        ax.set_xlabel("granular Bond number Bo_g = 2 pi R gamma / (m g)")
        ax.set_ylabel(name)
        ax.grid(True, which="both", alpha=0.3)
    if rolling:
        fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=4, fontsize=8)
    else:
        axes[0].legend(fontsize=8)
    title = "Planar column of 1 mm glass spheres released under gravity, dry and wet (thesis Fig. 4.1)"
    if rolling:
        title += (f", rolling friction mu_r = {max(r['rolling_friction'] for r in summary):g}"
                  + (" (faded: without it, in today's box)" if reference else ""))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0.0, 0.2 if rolling else 0.0, 1.0, 1.0))
    fig.savefig(path, dpi=120)
    fig.savefig(path.with_suffix(".svg"))
    plt.close(fig)


COLUMNS = {
    "rows": "rows",
    "box": "box (d)",
    "rolling_friction": "mu_r",
    "viscosity": "mu_l (Pa s)",
    "gamma": "gamma (N/m)",
    "bond": "Bo_g",
    "seeds": "seeds",
    "height_ratio": "H/H0",
    "height_ratio_sd": "sd",
    "cm_ratio": "y_cm/y_cm0",
    "runout": "runout",
    "core_runout": "core runout",
    "heap_angle": "heap angle (deg)",
    "wall_gap": "wall gap (d)",
    "bridges_initial": "bridges t=0",
    "bridges_final": "bridges end",
    "max_overlap": "max overlap (/d)",
    "at_rest": "at rest",
}


def transition(summary: list[dict], rows: int, viscosity: float = VISCOSITY,
               rolling_friction: float = 0.0) -> tuple[float, float]:
    """(Bo_g up to which every mean height is within half a lattice row of the dry one, Bo_g from
    which every mean height is above 90 % of the initial one) of one column height's series at one
    rolling friction; NaN where there is none."""
    dry = dry_reference(summary, rows, rolling_friction)
    pts = sorted((r for r in summary if r["rows"] == rows and r["viscosity"] == viscosity
                  and r["rolling_friction"] == rolling_friction), key=lambda r: r["bond"])
    row_step = 0.5 * math.sqrt(3.0) / (1.0 + (rows - 1) * 0.5 * math.sqrt(3.0))  # one row in H/H0
    like_dry = standing = math.nan
    for r in pts:
        if abs(r["height_ratio"] - dry["height_ratio"]) >= 0.5 * row_step:
            break
        like_dry = r["bond"]
    for r in reversed(pts):
        if r["height_ratio"] <= 0.9:
            break
        standing = r["bond"]
    return like_dry, standing


def _transition_line(summary: list[dict], columns: int, rows: int, mu_r: float) -> str:
    like_dry, standing = transition(summary, rows, rolling_friction=mu_r)
    return (f"{columns} x {rows}, mu_r = {mu_r:g}, mu_l = {VISCOSITY:g} Pa s: the mean height is the dry "
            f"one (within half a lattice row) up to Bo_g = {fmt(like_dry)}; the column keeps more than 90 % "
            f"of its height from Bo_g = {fmt(standing)} on.")


BESIDE = {
    "rows": "rows",
    "bond": "Bo_g",
    "height_ratio_0": "H/H0, no rolling",
    "height_ratio": "H/H0, rolling",
    "runout_0": "runout, no rolling",
    "runout": "runout, rolling",
    "core_runout_0": "core runout, no rolling",
    "core_runout": "core runout, rolling",
    "bridges_final_0": "bridges end, no rolling",
    "bridges_final": "bridges end, rolling",
}


def beside(summary: list[dict], reference: list[dict]) -> list[dict]:
    """The main series (dry and mu_l = VISCOSITY) with rolling friction, row by row beside the same
    (rows, Bo_g) of `reference` (the study without, in its box): the keys of BESIDE, those of the
    reference with the suffix _0."""
    mu_r = max(r["rolling_friction"] for r in summary)
    old = {(r["rows"], r["bond"]): r for r in reference
           if r["rolling_friction"] == 0.0 and (r["bond"] == 0.0 or r["viscosity"] == VISCOSITY)}
    out = []
    for r in summary:
        if r["rolling_friction"] == mu_r and (r["bond"] == 0.0 or r["viscosity"] == VISCOSITY):
            ref = old.get((r["rows"], r["bond"]), {})
            out.append({**{k: r[k] for k in BESIDE if not k.endswith("_0")},
                        **{k: ref.get(k[:-2], math.nan) for k in BESIDE if k.endswith("_0")}})
    return out


def report(summary: list[dict], cfg: dict, total: float, reference: list[dict] | None = None) -> str:
    """The markdown report: the table, the transitions read off it, beside those of `reference`
    (the study without rolling friction) where given, and what each column means."""
    mu_r = cfg["rolling_friction"]
    box = (f"a box `box` = {WIDE_BOX} diameters per row wide (the deposit stays clear of its side walls: "
           "`wall gap`)" if mu_r else
           f"a box `box` diameters wide (the dry deposit covers its floor {COVERAGE:g} times)")
    lines = [
        "# Cohesion against the granular Bond number"
        + (f", with rolling friction mu_r = {mu_r:g}" if mu_r else ""),
        "",
        f"A planar hexagonal column of glass spheres (d = 1 mm, rho = 2600 kg/m^3, e = 0.9, mu = 0.29, "
        f"E = 66 GPa x {STIFFNESS_SCALE:g}"
        + (f", rolling friction mu_r = {mu_r:g} (particles.rolling_friction)" if mu_r else "")
        + f"), {cfg['columns']} spheres wide, released at rest (perturbed, "
        f"{PERTURBATION:g} sqrt(g d) rms) in {box}, run until its kinetic "
        f"energy is below {REST_KE:g} N m g d (at most {cfg['t_max']:g} s). Liquid: Vhat = 1e-3, "
        "theta = 0; Bo_g = 2 pi R gamma / (m g) (fluidsweep.numbers.bond_number). Values are means "
        "over the seeds, sd their sample standard deviation."
        + (" The dry column without rolling friction (mu_r = 0) is run in the same box." if mu_r else ""),
        "",
        markdown(summary, COLUMNS),
        "",
    ]
    lines += [_transition_line(summary, cfg["columns"], rows, mu_r) for rows in cfg["rows"]]
    if reference:
        lines += [
            "",
            "## Beside the study without rolling friction",
            "",
            f"The main series (mu_l = {VISCOSITY:g} Pa s) with mu_r = {mu_r:g} in the wide box, beside the "
            f"same case without rolling friction in its box of N / {COVERAGE:g} diameters (cohesion.md).",
            "",
            markdown(beside(summary, reference), BESIDE),
            "",
        ]
        lines += [_transition_line(reference, cfg["columns"], rows, 0.0) for rows in cfg["rows"]
                  if any(r["rows"] == rows for r in reference)]
    lines += [
        "",
        "## Columns",
        "- H/H0: top of the highest sphere at rest over its initial height; y_cm/y_cm0: the same for the "
        "centre of mass.",
        "- runout: sigma_x / sigma_x0 - 1, sigma_x the rms distance of the centres from the column's axis "
        "((L - L_0) / L_0 for a uniform layer of half-width L); without rolling friction the dry column's is "
        "set by the walls. core runout: the same for the median distance from the axis, which the few "
        "spheres that roll far away do not set.",
        "- heap angle: that of the triangle with the deposit's height h and cross-section A above its first "
        "layer, tan theta = h^2 / A (0: nothing above the first layer).",
        "- wall gap: the smallest distance of a sphere from a side wall at the end, over the seeds "
        "(0: a sphere touches a wall).",
        "- bridges: liquid bridges at the start (every lattice contact) and at rest.",
        "- max overlap: the largest overlap in the run over the diameter.",
        "",
        f"Total wall time: {total:.0f} s.",
        "",
    ]
    return "\n".join(lines)


def _rolling_friction(text: str) -> float:
    mu_r = float(text)
    if not mu_r >= 0.0:
        raise argparse.ArgumentTypeError(f"mu_r must be 0 (none) or positive, got {text}")
    return mu_r


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="bench-results/cohesion",
                        help="folder for the CSV, markdown and plot")
    parser.add_argument("--quick", action="store_true",
                        help="one 6 x 12 column, dry and Bo_g 0.1 and 10, two seeds (for tests)")
    parser.add_argument("--seeds", type=int, help=f"seeds per case (default {FULL['seeds']})")
    parser.add_argument("--rolling-friction", type=_rolling_friction, nargs="?", const=ROLLING_FRICTION,
                        default=0.0,
                        metavar="MU_R",
                        help=f"the series with rolling friction MU_R (without a value {ROLLING_FRICTION:g}) "
                             f"in a box {WIDE_BOX} d per row wide, plus the dry column without it in the "
                             "same box; writes rolling.md, rolling.csv, rolling_cases.csv and rolling.png, "
                             "beside cohesion.csv of --out where there is one (default 0: the study "
                             "without, cohesion.*)")


def main(args: argparse.Namespace) -> int:
    wall0 = time.perf_counter()
    cfg = dict(QUICK if args.quick else FULL)
    if args.seeds is not None:
        cfg["seeds"] = args.seeds
    cfg["rolling_friction"] = args.rolling_friction
    cases = study(cfg)
    summary = summarise(cases)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    reference = None
    if args.rolling_friction and (out / "cohesion.csv").exists():
        import pandas as pd

        rows = pd.read_csv(out / "cohesion.csv").to_dict("records")
        reference = [{"rolling_friction": 0.0, **r} for r in rows]  # the column came with rolling
    stem, cases_csv = ("rolling", "rolling_cases.csv") if args.rolling_friction else ("cohesion", "cases.csv")
    plot(summary, out / f"{stem}.png", reference)
    text = report(summary, cfg, time.perf_counter() - wall0, reference)
    write_study(out, {cases_csv: cases, f"{stem}.csv": summary}, {f"{stem}.md": text})
    return 0
