"""The rows of `results.parquet` (one per case) and the long `timeseries.parquet`; written, with the
aggregate tables, by `fluidsweep.sweep.tables.write_tables`.

Column naming: the swept parameters keep their dotted scene names ("particles.friction"), and a
study with [variants] has a `variant` column; nothing else has a dot in its name, so
`analysis.derived.swept_columns(frame)` finds them again in any results table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import pandas as pd

from fluidsweep import numbers
from fluidsweep.scene import Scene

# summary.json metrics that every row carries (NaN where a run does not report them; DESIGN.md)
METRICS = (
    "n_particles",
    "ranks",
    "dem_dt",
    "steps",
    "simulated_time_s",
    "step_time_s",
    "warm_up_time_s",
    "particle_steps_per_s",
    "gas_substeps",
    "pressure_drop_mean_pa",
    "pressure_drop_std_pa",
    "mixing_rate_per_s",
    "mixing_rate_stderr",
    "segregation_intensity_first",
    "segregation_intensity_last",
    "segregation_intensity_fit_initial",
    "segregation_intensity_fit_asymptote",
    "segregation_intensity_random",
    "mixing_time_s",
    "mixing_fit_status",
    "mixing_progress",
    "bed_void_fraction",
    "bridges_formed",
    "bridges_ruptured",
    "max_overlap_ratio",
)
# summaries written before issue 13 named the fitted intensities so; read them as a fallback
OLD_NAMES = {
    "segregation_intensity_fit_initial": "segregation_intensity_initial",
    "segregation_intensity_fit_asymptote": "segregation_intensity_final",
}
RECORD_COLUMNS = ("status", "error", "attempts", "wall_time_s", "log", "case_dir")


def case_numbers(data: Mapping, voidage: float = numbers.DEFAULT_VOIDAGE) -> dict:
    """Bo_g, Co and Ca_g of one case (a resolved scene's dict) with the inputs they used (PHYSICS.md 9).

    Surface tension: [liquid] surface_tension, 0 for a scene without [liquid] (dry, DESIGN.md).
    Velocity: the superficial inlet velocity [gas] inlet_velocity taken as the slip u - v_p; without
    [gas] there is none and Co, Ca_g are NaN. eps: `voidage` (the dry bed's eps_mf when measured,
    else 0.4). Ca_g_interstitial is eq 4-8 at the interstitial slip U / eps. The bed height of Co
    is the settled height of the bed at eps
    (`numbers.settled_height`). Ca_g is eq 4-8. The cohesive verdict is `numbers.verdict`'s, None
    while a group is unknown.
    """
    d, p = data["domain"], data["particles"]
    gas = data.get("gas") or {}
    gamma = float((data.get("liquid") or {}).get("surface_tension", 0.0))
    velocity = float(gas.get("inlet_velocity", math.nan))
    rho_g = gas.get("density", numbers.GAS_DENSITY)
    mu_g = gas.get("viscosity", numbers.GAS_VISCOSITY)
    radius, density, g = p["radius"], p["density"], d["gravity"]
    bond = numbers.bond_number(radius, density, gamma, g) if g > 0 else math.nan
    if velocity > 0 and g > 0:
        height = numbers.settled_height(p["count"], radius, d["width"], d["thickness"], voidage)
        collision = numbers.collision_number(bond, radius, height, velocity, g)
        capillary = numbers.capillary_number(voidage, gamma, mu_g, rho_g, velocity, radius)
        interstitial = numbers.capillary_number(voidage, gamma, mu_g, rho_g, velocity / voidage, radius)
    else:
        collision = capillary = interstitial = math.nan
    groups = {
        k: (None if math.isnan(v) else v) for k, v in (("Bo_g", bond), ("Co", collision), ("Ca_g", capillary))
    }
    return {
        "surface_tension": gamma,
        "velocity": velocity,
        "eps": voidage,
        "Bo_g": bond,
        "Co": collision,
        "Ca_g": capillary,
        "Ca_g_interstitial": interstitial,
        "radius": radius,
        "gas_density": rho_g if gas else math.nan,
        "gas_viscosity": mu_g if gas else math.nan,
        "u_mf_wen_yu": numbers.u_mf_wen_yu(radius, density, rho_g, mu_g, g) if g > 0 else math.nan,
        "cohesive_predicted": numbers.verdict(groups)[0],
    }


def case_row(
    case_id: str, params: dict, scene: Scene, record: dict, summary: dict | None, voidage: float
) -> dict:
    """One row of results.parquet: id, swept values, derived numbers, summary metrics, record."""
    summary = summary or {}
    row = {"case_id": case_id, **params, **case_numbers(scene.to_dict(), voidage)}
    row["gas_start_s"] = scene["run"]["settle_time"]
    row["startup_s"] = (scene.to_dict().get("gas") or {}).get("startup_time", math.nan)
    for key in METRICS:
        value = summary.get(key, summary.get(OLD_NAMES.get(key)))
        row[key] = (None if key == "mixing_fit_status" else math.nan) if value is None else value
    for key in RECORD_COLUMNS:
        row[key] = record.get(key)
    return row


def results_frame(rows: list[dict]) -> pd.DataFrame:
    """The rows as results.parquet's frame; cohesive_predicted as a nullable boolean, not objects."""
    results = pd.DataFrame(rows)
    if "cohesive_predicted" in results:
        results["cohesive_predicted"] = results["cohesive_predicted"].astype("boolean")
    return results


def long_series(series: dict[str, pd.DataFrame | None]) -> pd.DataFrame:
    """Every case's time series stacked, case_id first (timeseries.parquet)."""
    frames = [f.assign(case_id=cid) for cid, f in series.items() if f is not None and len(f)]
    long = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame({"case_id": [], "t": []})
    return long[["case_id"] + [c for c in long.columns if c != "case_id"]]
