"""What a run records: its time-series rows and the summaries derived from them (DESIGN.md, run
directory), from a `Stepper` synced on the root rank."""

from __future__ import annotations

import math
import platform
import sys

import numpy as np

from fluidsweep.analysis.mixing import (
    analytic_random_intensity,
    fit_mixing_rate,
    mixing_progress,
    mixing_time,
    random_intensity,
    segregation_intensity,
)
from fluidsweep.engine.simulation import (
    Stepper,
    kinetic_energy,
    liquid_deficit,
    liquid_volume_total,
    wall_bridge_count,
)


def versions() -> dict:
    import numba

    return {
        "fluidsweep": sys.modules["fluidsweep"].__version__,  # the package, set before it imports us
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
    }


def describe(sim: Stepper) -> dict:
    """The summary's account of the simulation: sizes, time step and its bounds, material, gas."""
    s, m = sim.state, sim.material
    return {
        "n_particles": s.n,
        "dem_dt": sim.dt,
        "steps": s.step,
        "simulated_time_s": s.time,
        "planar": sim.planar,
        "time_step_bounds": sim.dt_info,
        "restitution": m.restitution,
        "damping_c": m.damping_c,
        "youngs_modulus_used": m.youngs_modulus,
        **({"rupture_distance_m": sim.liquid.rupture_distance(m.radius)} if sim.liquid else {}),
        **({"wall_rupture_distance_m": sim.setup.stepping.wall_reach - sim.setup.stepping.skin}
           if sim.setup.wall_bridges else {}),
        **({"radius_range_m": list(m.radius_range)} if m.radius_range else {}),
        **sim.decomposition(),
        **({"gas_dt": sim.gas.dt, "gas_substeps": sim.gas.substeps,
            "gas_substeps_rule": sim.gas.substeps_rule, "gas_cells": [sim.gas.grid.nx, sim.gas.grid.ny],
            "warnings": sim.gas.warnings} if sim.gas else {}),
    }


def row(sim: Stepper, phase: str, max_overlap: float, coloured: bool) -> dict:
    """One time-series row; segregation_intensity is NaN until the bed is coloured at gas start."""
    s = sim.state
    out = {
        "t": s.time,
        "step": s.step,
        "phase": phase,
        "kinetic_energy_j": kinetic_energy(s),
        "n_contacts": sim.counts().contacts,
        "max_overlap_ratio": max_overlap,
        "segregation_intensity": segregation_intensity(s.x, s.color) if coloured else math.nan,
        # I_r of the bed as it is now (arrays in id order on any number of ranks)
        "segregation_intensity_random": random_intensity(s.x, s.color) if coloured else math.nan,
    }
    if sim.liquid is not None:
        out["n_bridges"] = int(np.count_nonzero(s.hist[:, 3]))
    if sim.setup.wall_bridges:
        out["n_wall_bridges"] = wall_bridge_count(s)
    if sim.setup.conserve:
        out["liquid_volume_total"] = liquid_volume_total(s)
        out["liquid_deficit_m3"] = liquid_deficit(s)
    if sim.gas is not None:
        out["pressure_drop_pa"] = sim.gas.pressure_drop()
        out["gas_iterations"] = sim.gas.state.last_iterations if sim.gas.active else 0
    return out


def mixing_summary(rows: list, settle_steps: int, colour_fraction: float) -> dict:
    """The mixing measurements over the rows from the gas start on (PHYSICS.md 10): the first and
    last measured intensity; I_r, the rms over those rows of each row's shuffled-colour intensity,
    beside the analytic sqrt(p (1 - p) / 20); the fit with I_r fixed (and the free-asymptote fit as
    a diagnostic); the mixing time to 90 % of the way to I_r and the mixing progress."""
    main = [r for r in rows if r["step"] >= settle_steps]
    t = np.array([r["t"] for r in main])
    y = np.array([r.get("segregation_intensity", math.nan) for r in main])
    measured = y[np.isfinite(y)]
    shuffled = np.array([r.get("segregation_intensity_random", math.nan) for r in main])
    shuffled = shuffled[np.isfinite(shuffled)]
    i_r = float(np.sqrt(np.mean(shuffled**2))) if shuffled.size else math.nan
    fit = fit_mixing_rate(t, y, i_r)
    return {
        "mixing_rate_per_s": fit["mixing_rate_per_s"],
        "mixing_rate_stderr": fit["mixing_rate_stderr"],
        "segregation_intensity_first": float(measured[0]) if measured.size else math.nan,
        "segregation_intensity_last": float(measured[-1]) if measured.size else math.nan,
        "segregation_intensity_fit_initial": fit["intensity_fit_initial"],
        "segregation_intensity_fit_asymptote": fit["intensity_fit_asymptote"],
        "segregation_intensity_random": i_r,
        "segregation_intensity_random_analytic": analytic_random_intensity(colour_fraction),
        "mixing_time_s": mixing_time(t, y, i_r),
        "mixing_free_fit_rate_per_s": fit["free_fit_rate_per_s"],
        "mixing_free_fit_asymptote": fit["free_fit_asymptote"],
        "mixing_fit_status": fit["status"],
        "mixing_fit_reason": fit["reason"],
        "mixing_progress": mixing_progress(y, i_r) if math.isfinite(i_r) else None,
    }


def gas_counters(sim: Stepper, carried: dict) -> dict:
    """Gas bookkeeping that a resumed run carries on: steps, SIMPLE work, floor hits, failures."""
    gas = sim.gas
    if gas is None:
        return {}
    steps = gas.state.steps if gas.active else 0
    return {
        "gas_steps": steps,
        "gas_iterations_per_step": gas.state.iterations / steps if steps else None,
        "gas_steps_not_converged": carried.get("gas_steps_not_converged", 0) + gas.not_converged,
        "void_fraction_floor_hits": carried.get("void_fraction_floor_hits", 0) + gas.floor_hits,
    }


def pressure_summary(rows: list, t_from: float) -> dict:
    """Mean and standard deviation of the bed pressure drop over the rows from t_from on."""
    dp = np.array([r["pressure_drop_pa"] for r in rows if r["t"] >= t_from - 1e-12])
    dp = dp[np.isfinite(dp)]
    enough = dp.size >= 2
    return {"pressure_drop_mean_pa": float(dp.mean()) if enough else None,
            "pressure_drop_std_pa": float(dp.std(ddof=1)) if enough else None,
            "pressure_drop_samples": int(dp.size), "pressure_drop_window_start_s": t_from}
