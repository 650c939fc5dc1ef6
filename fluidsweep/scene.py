"""The scene: a validated, frozen description of one simulation, read from TOML.

Every key has a type, a default (PHYSICS.md) and a check (`SCHEMA`, in the form of fluidsweep.schema).
Unknown tables or keys, wrong types and impossible values raise `SceneError`, whose message names the
key and says how to fix it. The effects a scene calls for (``dem``, ``bridges``, ``gas``) are derived
from it, so that the engine assembles only what they need.

Scene identity. `Scene.hash()` is a scene's identity: a study's case directory is named by it, and a
re-run skips every case whose directory holds a finished run of that hash. It is the hash of the
whole resolved scene, so a new key with a default would change the identity of every scene, and a
long study would run all its finished cases again. An opt-in effect's key is therefore declared
identity-neutral (`NEUTRAL`) at its off value, the value with which the physics is exactly what it
was without the key (rolling friction 0, liquid conservation off, no radius distribution). The hash
leaves a neutral key out while it has its off value: scenes that do not use the effect keep the
hash they had before the key existed, and a scene that turns it on gets a new one. Two rules keep
identities stable: a neutral key's off value may never change, and a key that has been part of
hashes may never be made neutral. tests/unit/test_scene.py pins the hashes of the built-in scenes.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

from fluidsweep import sizes
from fluidsweep.errors import SceneError
from fluidsweep.schema import (
    NUMBER,
    REQUIRED,
    check_table,
    check_top_level,
    check_value,
    choice,
    non_negative,
    open_unit,
    positive,
    unknown,
)


def _fraction(v):
    return None if 0 < v <= 1 else "must lie in (0, 1]: a fraction of the stability bound"


def _cells(v):
    if not (isinstance(v, list) and len(v) == 2
            and all(isinstance(c, int) and not isinstance(c, bool) for c in v)):
        return "must be [nx, ny], two integers"
    return None if min(v) >= 2 else "needs at least 2 cells each way"


def _at_least_one(v):
    return None if v >= 1 else "must be >= 1 (the busiest slab's work over the mean)"


def _restitution(v):
    return None if 0 < v <= 1 else "must lie in (0, 1]; 1 is elastic, glass beads are about 0.9"


def _poisson(v):
    return None if -1 < v < 0.5 else "must lie in (-1, 0.5)"


def _dt(v):
    if v == "auto":
        return None
    if isinstance(v, str):
        return 'must be "auto" or a time step in seconds'
    return None if v > 0 else 'must be > 0 seconds, or "auto"'


def _substeps(v):
    if v == "auto":
        return None
    if isinstance(v, str):
        return 'must be "auto" or a whole number of DEM steps'
    return None if v >= 1 else 'must be at least 1, or "auto"'


def _vectors(v):
    if not isinstance(v, list) or not all(
        isinstance(r, list)
        and len(r) == 3
        and all(isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c) for c in r)
        for r in v
    ):
        return "must be a list of [x, y, z] triples of finite numbers"
    return None


def _bridge_volume(v):
    return None if 0 < v <= 0.1 else "must lie in (0, 0.1]: small pendular bridges (the Mikami fit)"


def _content(v):
    return None if 0 <= v <= 0.1 else ("must lie in [0, 0.1]: the liquid per particle over its volume "
                                       "(pendular: a small fraction of the solid)")


def _contact_angle(v):
    return None if 0 <= v < 0.5 * math.pi else "must lie in [0, pi/2) radians (wetting liquid)"


# table -> key -> (type, default, check, doc) (fluidsweep.schema). REQUIRED: the scene must give it.
SCHEMA: dict[str, dict[str, tuple]] = {
    "domain": {
        "width": (NUMBER, REQUIRED, positive, "box width along x, m"),
        "height": (NUMBER, REQUIRED, positive, "box height along y, m"),
        "thickness": (NUMBER, REQUIRED, positive, "box thickness along z, m"),
        "gravity": (NUMBER, 9.81, non_negative, "gravitational acceleration along -y, m/s^2"),
    },
    "particles": {
        "count": (int, None, non_negative, "number of particles (omit with explicit positions)"),
        "radius": (NUMBER, 5.0e-4, positive, "particle radius, m"),
        "density": (NUMBER, 2600.0, positive, "solid density, kg/m^3"),
        "youngs_modulus": (NUMBER, 66e9, positive, "Young's modulus E, Pa"),
        "poisson_ratio": (NUMBER, 0.25, _poisson, "Poisson ratio"),
        "friction": (NUMBER, 0.29, non_negative, "Coulomb friction coefficient"),
        "rolling_friction": (NUMBER, 0.0, non_negative,
                             "rolling friction coefficient mu_r: a constant torque mu_r R* F_n against "
                             "the contact's rolling (Zhou et al. 1999); 0: none"),
        "restitution": (NUMBER, 0.9, _restitution, "normal coefficient of restitution"),
        "damping": (
            str,
            "restitution",
            choice("restitution", "critical"),
            '"restitution": damping calibrated to give e; "critical": the thesis\' c = 2',
        ),
        "tangential_damping": (bool, True, None, "damp the tangential spring with the same c(e)"),
        "radius_distribution": (dict, None, None,
                                'radii drawn from a distribution (fluidsweep.sizes): {kind = "uniform", min, '
                                'max}, {kind = "lognormal", median, geometric_sd, min, max} or {kind = '
                                '"explicit", radii = [...]}; radius is then the reference radius of the '
                                "derived numbers. Omitted: every sphere has particles.radius"),
        "positions": (list, None, _vectors, "explicit centres [[x, y, z], ...]; skips the pour"),
        "velocities": (list, None, _vectors, "explicit velocities [[vx, vy, vz], ...]"),
    },
    "gas": {
        "density": (NUMBER, 1.23, positive, "gas density rho_g, kg/m^3 (air, Table 4.1)"),
        "viscosity": (NUMBER, 1.8e-5, positive, "gas viscosity mu_g, Pa s (air, Table 4.1)"),
        "inlet_velocity": (NUMBER, 0.0, non_negative, "superficial inlet velocity U, m/s"),
        "cells": (list, None, _cells, "[nx, ny] gas cells (default: square, at least 3 diameters)"),
        "drag": (str, "gidaspow", choice("gidaspow", "blend"),
                 '"gidaspow": Ergun below eps 0.8, Wen-Yu above; "blend": joined smoothly'),
        "void_fraction_floor": (NUMBER, 0.3, open_unit, "lowest void fraction a cell may take"),
        "startup_time": (NUMBER, 0.05, non_negative,
                         "time after the gas starts left out of the pressure-drop statistics, s"),
    },
    "liquid": {
        "surface_tension": (NUMBER, 0.0, non_negative, "liquid surface tension gamma, N/m; 0: dry"),
        "viscosity": (NUMBER, 1e-3, positive, "liquid viscosity mu_l, Pa s (water 1e-3)"),
        "bridge_volume": (NUMBER, 1e-3, _bridge_volume, "bridge volume over R^3 (Vhat)"),
        "contact_angle": (NUMBER, 0.0, _contact_angle, "contact angle theta, rad"),
        "min_separation": (NUMBER, 1e-6, positive, "asperity size S_o flooring h in lubrication, m"),
        "contact_lubrication": (
            str,
            "off",
            choice("floored", "off", "scaled"),
            "the lubrication (eqs 2-18, 2-19) while the particles overlap (h < 0): "
            '"off" (default), none in overlap, the floored value still acting at 0 <= h <= S_o; '
            '"floored", at its S_o floor throughout the contact (the thesis\' laws; a softened '
            "contact lasts E^-0.4 longer and dissipates that much more, PHYSICS.md 5 softening "
            'warning); "scaled", the floored value times numerics.stiffness_scale^0.4, the '
            "full-stiffness loss. At stiffness_scale 1e-3 a water bridge's critical sticking speed "
            "is +17.5 to +17.9 % off with floored, +0.8 to +1.3 % with off, +0.7 to +1.4 % with scaled "
            "(bench wet-collision --softening, studies/accuracy/softening.md); off is the default "
            "because it is the first candidate to bring that error within 5 %",
        ),
        "added_at": (str, "start", choice("start", "gas"),
                     '"start": wet from t = 0; "gas": poured and settled dry, bridged at the gas '
                     "start at every pair within S_o of contact"),
        "conserve": (bool, False, None,
                     "each particle carries its liquid (liquid.content): a bridge forming at contact "
                     "takes the film of the facing caps of both surfaces, up to bridge_volume R^3, "
                     "and gives it back half to each at rupture (README, Conserved liquid); false: "
                     "every bridge has the fixed volume bridge_volume R^3"),
        "content": (NUMBER, 0.0, _content,
                    "with conserve: each particle's liquid at the start over its own volume"),
        "wall_bridges": (bool, False, None,
                         "bridges between a particle and each wall it touches: the sphere-plane "
                         "capillary (the pair law at 2 R) and lubrication (Brenner; Goldman, Cox & "
                         "Brenner) laws (README, Wall bridges); false: never with a wall"),
    },
    "numerics": {
        "dt": ((str, int, float), "auto", _dt, 'time step in s, or "auto" (Rayleigh and Hertz)'),
        "dt_safety": (NUMBER, 0.2, _fraction, "fraction of the stability bound used by auto dt"),
        "stiffness_scale": (NUMBER, 1.0, positive, "factor on E (softening); auto dt follows"),
        "gas_substeps": ((str, int), "auto", _substeps,
                         'DEM steps per gas step, or "auto" (a gas Courant number and the drag relaxation '
                         "time decide: coupling.gas_phase.choose_substeps)"),
        "gas_algorithm": (str, "piso", choice("simple", "piso"),
                          '"piso": one momentum predictor and gas_piso_correctors pressure '
                          'corrections per gas step; "simple": outer iterations to gas_tolerance '
                          "(bench gas: PISO 2 within the repeat's noise at 0.24 of SIMPLE 1e-6's cost)"),
        "gas_piso_correctors": (int, 2, positive, "PISO pressure corrections per gas step"),
        "gas_pressure_solver": (str, "banded", choice("banded", "multigrid"),
                                "the p' solve (eq 3-30): \"banded\" (the system gathered whole, banded "
                                "Cholesky: gas.linear) or \"multigrid\" (CG with a y-coarsening V-cycle, "
                                "split over the gas slabs: gas.multigrid, gas.mg_slabs)"),
        "gas_tolerance": (NUMBER, 1e-6, positive, "SIMPLE stops when its normalised residuals are below"),
        "gas_max_iterations": (int, 200, positive, "SIMPLE iterations per gas step at most"),
        "gas_relaxation_velocity": (NUMBER, 0.7, _fraction, "SIMPLE under-relaxation of the velocities"),
        "gas_relaxation_pressure": (NUMBER, 0.3, _fraction, "SIMPLE under-relaxation of the pressure"),
        "neighbor_skin": (NUMBER, 0.1, positive, "Verlet skin as a fraction of the diameter"),
        "neighbor_search": (
            str,
            "nbs",
            choice("nbs", "sort", "brute"),
            "neighbour search: NBS cells, sort plus binary search, or brute force",
        ),
    },
    "run": {
        "settle_time": (NUMBER, 0.0, non_negative, "time to let the pour settle (gas off), s"),
        "duration": (NUMBER, REQUIRED, non_negative, "simulated time after settling, s"),
        "output_interval": (NUMBER, None, positive, "time between outputs, s (default: 1/20 run)"),
        "seed": (int, 0, non_negative, "seed of the lattice perturbation"),
    },
    "output": {
        "snapshots": (bool, True, None, "write snapshots.h5 and its XDMF sidecar"),
    },
    "parallel": {
        "slab_axis": (str, "auto", choice("auto", "x", "y"),
                      'axis the MPI slabs are cut along; "auto": the one that balances best'),
        "balance": (str, "work", choice("work", "even"),
                    '"work": slab faces placed by particles and contacts; "even": equal widths'),
        "rebalance_threshold": (NUMBER, 1.2, _at_least_one,
                                "move the faces when the busiest slab has this much the mean work"),
        "gas": (str, "replicated", choice("replicated", "slabs"),
                '"replicated": every rank steps the whole gas; "slabs": the cell rows split over the ranks'),
    },
}
TOP_LEVEL = {"name": (str, "scene", None, "the scene's name")}
# Tables that exist only when the scene has them: no [gas] table, no gas (DESIGN.md).
# [parallel] changes how a run is split over MPI ranks, never its result.
OPTIONAL_TABLES = ("gas", "parallel")
# Identity-neutral keys (module docstring, "Scene identity"): "table.key" -> its off value, the value
# with which the physics is what it was before the key existed. Scene.hash leaves such a key out while
# it has that value. An off value may never change, and a key already hashed may never be added here.
NEUTRAL: dict[str, Any] = {"particles.rolling_friction": 0.0, "liquid.conserve": False, "liquid.content": 0.0,
                           "liquid.wall_bridges": False, "particles.radius_distribution": None,
                           "numerics.gas_pressure_solver": "banded", "parallel.gas": "replicated"}


def resolve(data: dict[str, Any]) -> dict[str, Any]:
    """Check a raw scene mapping and return it with every default filled in."""
    check_top_level(data, SCHEMA, TOP_LEVEL)
    typ, default, check, _ = TOP_LEVEL["name"]
    out: dict[str, Any] = {"name": check_value("name", data.get("name", default), typ, check)}
    for table, keys in SCHEMA.items():
        if table in OPTIONAL_TABLES and table not in data:
            continue
        out[table] = check_table(table, data.get(table, {}), keys)
    _check_sizes(out["particles"])
    _check_consistency(out)
    return out


def _check_sizes(p: dict[str, Any]) -> None:
    """A radius distribution, checked (`sizes.check`), and particles.radius, its reference radius
    (the derived numbers' R), within the distribution's range."""
    if p["radius_distribution"] is None:
        return
    p["radius_distribution"] = spec = sizes.check(p["radius_distribution"])
    lo, hi = sizes.bounds(spec)
    if not lo <= p["radius"] <= hi:
        raise SceneError(
            f"particles.radius = {p['radius']}: with particles.radius_distribution it is the reference "
            f"radius of the derived numbers (Bo_g, Ca_g, u_mf) and must lie within the distribution's "
            f"{lo:.6g} to {hi:.6g} m; set it, e.g. to the mean {sizes.mean(spec):.6g} m"
        )


def _check_consistency(s: dict[str, Any]) -> None:
    d, p, r = s["domain"], s["particles"], s["run"]
    radius, spec = p["radius"], p["radius_distribution"]
    r_min, r_max = (radius, radius) if spec is None else sizes.bounds(spec)
    name = "particles.radius" if spec is None else "the largest radius"
    if 2 * r_max > d["thickness"] * (1 + 1e-12):
        raise SceneError(
            f"{name} = {r_max}: the diameter {2 * r_max} exceeds domain.thickness = "
            f"{d['thickness']}; make the box at least one diameter thick"
        )
    if r_min < r_max and d["thickness"] < 2 * (r_min + r_max):
        raise SceneError(
            f"domain.thickness = {d['thickness']} m with particles.radius_distribution (radii "
            f"{r_min:.4g} to {r_max:.4g} m): a box thinner than the smallest plus the largest diameter "
            f"({2 * (r_min + r_max):.4g} m) holds the spheres in one layer, the pseudo-2D planar geometry "
            "(PHYSICS.md 1), which is exact only when every sphere's diameter is the thickness; make the "
            f"box at least {2 * (r_min + r_max):.4g} m thick (a quasi-2D bed), or leave the distribution out"
        )
    if 2 * r_max > d["width"] or 2 * r_max > d["height"]:
        raise SceneError(f"{name}: a particle does not fit in the box; enlarge [domain]")
    pos, vel = p["positions"], p["velocities"]
    if pos is not None:
        if p["count"] is not None and p["count"] != len(pos):
            raise SceneError(
                f"particles.count = {p['count']} but {len(pos)} positions are given; "
                "omit count or make them agree"
            )
        p["count"] = len(pos)
    elif p["count"] is None:
        if spec is None or spec["kind"] != "explicit":
            raise SceneError("particles.count is required unless particles.positions is given")
        p["count"] = len(spec["radii"])
    radii = radius if spec is None else sizes.sample(spec, p["count"], r["seed"])  # checks explicit radii
    if pos is not None:
        _check_positions(pos, radii, d)
    elif p["count"] > 0:
        lattice_geometry(p["count"], r_max, d["width"], d["height"], d["thickness"])
    if vel is not None:
        if pos is None:
            raise SceneError("particles.velocities needs particles.positions (one per particle)")
        if len(vel) != len(pos):
            raise SceneError(
                f"particles.velocities has {len(vel)} rows for {len(pos)} positions; give one each"
            )
    _check_liquid(s["liquid"])
    gas = s.get("gas")
    if gas is not None and gas["cells"] is None:
        nx = max(2, math.floor(d["width"] / (6.0 * r_max)))  # cells at least 3 (largest) diameters wide
        gas["cells"] = [nx, max(2, round(d["height"] / (d["width"] / nx)))]
    if r["output_interval"] is None:
        total = r["settle_time"] + r["duration"]
        r["output_interval"] = total / 20 if total > 0 else 1.0


def _check_liquid(q: dict[str, Any]) -> None:
    """The conserved liquid's keys and the wall bridges need a liquid, and liquid.content needs
    conserve."""
    for key in ("conserve", "wall_bridges"):
        if q[key] and q["surface_tension"] == 0:
            raise SceneError(f"liquid.{key} = true needs a liquid: give the [liquid] table a "
                             "surface_tension > 0 (without one the scene is dry and holds no liquid)")
    if q["content"] > 0 and not q["conserve"]:
        raise SceneError(f"liquid.content = {q['content']!r}: only a conserved liquid is carried by the "
                         "particles; set liquid.conserve = true (or leave content out and give "
                         "liquid.bridge_volume, the fixed bridge volume)")


def _check_positions(pos, radius, d) -> None:
    """Every sphere inside the box and none overlapping another; radius: one, or one per sphere."""
    import numpy as np

    x = np.asarray(pos, dtype=float).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radius, dtype=float), (len(x),))[:, None]
    box = np.array([d["width"], d["height"], d["thickness"]])
    tol = 1e-9 * r
    low = x - r < -tol
    high = x + r > box + tol
    if low.any() or high.any():
        i = int(np.nonzero((low | high).any(axis=1))[0][0])
        raise SceneError(
            f"particles.positions[{i}] = {pos[i]}: the particle crosses a wall (its centre must lie "
            f"at least one radius inside the box 0..{box.tolist()})"
        )
    if len(x) > 1:
        from scipy.spatial import cKDTree

        r = r[:, 0]
        pairs = cKDTree(x).query_pairs(2 * r.max() * (1 - 1e-9), output_type="ndarray")
        gap = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) if len(pairs) else np.zeros(0)
        pairs = pairs[gap < (r[pairs[:, 0]] + r[pairs[:, 1]]) * (1 - 1e-9)] if len(pairs) else pairs
        if len(pairs):
            i, j = (int(v) for v in pairs[0])
            raise SceneError(
                f"particles.positions[{i}] and [{j}] overlap (centres "
                f"{np.linalg.norm(x[i] - x[j]):.6g} m apart, less than the sum of their radii); "
                f"{len(pairs)} overlapping pair(s) in all"
            )


GAP_X = 0.03  # at least 3 % of a diameter between neighbours across, as in the LIGGGHTS decks
GAP_Y = 0.10  # 10 % between rows


def lattice_geometry(count: int, radius: float, width: float, height: float, thickness: float):
    """(columns, layers, pitches ax, ay, az) of the pour's lattice (`fluidsweep.dem.fill`) for
    `count` spheres; SceneError when the box cannot hold them (checked before anything is written)."""
    d = 2.0 * radius
    nx = math.floor(width / ((1 + GAP_X) * d))
    nz = max(1, math.floor(thickness / ((1 + GAP_X) * d)))
    if nx < 1:
        raise SceneError("domain.width is less than one particle diameter plus a gap; widen it")
    ax = width / nx
    az = thickness / nz
    ay = (1 + GAP_Y) * d
    per_row = nx * nz
    rows = -(-count // per_row)
    top = radius + GAP_Y * d + (rows - 1) * ay + radius
    if top > height:
        fit = per_row * int((height - 2 * radius - GAP_Y * d) // ay + 1)
        raise SceneError(
            f"particles.count = {count}: the lattice needs {rows} rows ({top:.4g} m) but "
            f"domain.height is {height:.4g} m; at most {fit} particles fit; raise the height or "
            "lower the count"
        )
    return nx, nz, ax, ay, az


def _plain(value, where: str = ""):
    """A deep copy of TOML data; TOML's dates and times are not scene values. A key set to None
    (as in `Scene.to_dict()` for an absent optional key) is left out, as TOML would."""
    if isinstance(value, dict):
        return {k: _plain(v, f"{where}.{k}" if where else k) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, str | int | float | bool):
        return value
    raise SceneError(f"{where} = {value!r}: not a scene value; write a number, a string or true/false")


def _freeze(value):
    if isinstance(value, dict):
        return MappingProxyType({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value):
    if isinstance(value, Mapping):
        return {k: _thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


def _merge_override(data: dict, dotted: str, value) -> None:
    table, _, key = dotted.partition(".")
    if not key:
        if table in TOP_LEVEL:
            data[table] = value
            return
        raise SceneError(f"override {dotted!r}: write it as table.key=value, e.g. run.duration=0.5")
    if table not in SCHEMA:
        raise unknown("table", table, SCHEMA)
    data.setdefault(table, {})[key] = value


def parse_override(text: str) -> tuple[str, Any]:
    """``"run.duration=0.5"`` -> ("run.duration", 0.5); the value is read as TOML, else a string."""
    key, sep, raw = text.partition("=")
    if not sep:
        raise SceneError(f"--set {text!r}: expected table.key=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.strip(), value


def builtin_scenes() -> list[str]:
    return sorted(
        p.name[:-5]
        for p in resources.files("fluidsweep.scenes").iterdir()
        if p.name.endswith(".toml")
    )


def _load_toml(source: str | Path) -> tuple[dict, str]:
    path = Path(source)
    if not path.exists() and str(source) in builtin_scenes():
        text = resources.files("fluidsweep.scenes").joinpath(f"{source}.toml").read_text()
        where = f"built-in scene {source!r}"
    elif path.is_file():
        text = path.read_text()
        where = str(path)
    else:
        raise SceneError(
            f"scene {str(source)!r}: no such file and no built-in scene of that name; "
            f"built-in scenes: {', '.join(builtin_scenes())}"
        )
    try:
        return tomllib.loads(text), where
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{where}: not valid TOML: {exc}") from None


@dataclass(frozen=True)
class Scene:
    """A resolved scene: every table with every key, defaults filled in. Read-only."""

    data: dict[str, Any] = field(repr=False)

    @classmethod
    def from_dict(cls, data: dict[str, Any], overrides: dict[str, Any] | None = None) -> Scene:
        merged = _plain(data)
        for dotted, value in (overrides or {}).items():
            _merge_override(merged, dotted, value)
        return cls(_freeze(resolve(merged)))

    @classmethod
    def from_toml(cls, source: str | Path, overrides: dict[str, Any] | None = None) -> Scene:
        """Load a scene file, or a built-in scene by name, and apply ``{"table.key": value}``."""
        data, where = _load_toml(source)
        try:
            return cls.from_dict(data, overrides)
        except SceneError as exc:
            raise SceneError(f"{where}: {exc}") from None

    def __getitem__(self, table: str) -> dict[str, Any]:
        return self.data[table]

    def get(self, table: str):
        """A table, or None for an optional table the scene does not have (e.g. no [gas])."""
        return self.data.get(table)

    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def effects(self) -> tuple[str, ...]:
        """The physics this scene calls for; the engine builds exactly these."""
        out = []
        if self.data["particles"]["count"] > 0:
            out.append("dem")
            if self.data["liquid"]["surface_tension"] > 0:
                out.append("bridges")
                if self.data["liquid"]["conserve"]:
                    out.append("conserved_liquid")
                if self.data["liquid"]["wall_bridges"]:
                    out.append("wall_bridges")
        if "gas" in self.data:
            out.append("gas")
        return tuple(out)

    @property
    def warnings(self) -> list[str]:
        """Cautions about a runnable scene, for the user to read (PHYSICS.md 5)."""
        q = self.data["liquid"]
        out = []
        if "bridges" in self.effects and q["contact_angle"] > 0:
            out.append(f"liquid.contact_angle = {q['contact_angle']:g} rad: the theta^2 term of the "
                       "capillary fit's B (Mikami et al. 1998, as printed in the thesis) may be "
                       "mistranscribed; with it the force at contact grows with theta for Vhat below "
                       "about 0.06, above Fisher's limit 2 pi R gamma. Check it before trusting a "
                       "contact angle > 0")
        if "conserved_liquid" in self.effects and q["content"] == 0:
            out.append("liquid.conserve = true with liquid.content = 0: no particle holds liquid, so "
                       "no bridge forms; give liquid.content > 0")
        return out

    def to_dict(self) -> dict[str, Any]:
        return _thaw(self.data)

    def hash(self) -> str:
        """The scene's identity in studies: SHA-256 (16 hex digits) of the canonical JSON of the
        resolved scene, less each identity-neutral key (`NEUTRAL`) that has its off value.

        So a new opt-in key, declared neutral at its default, leaves the hash of every scene that
        does not use it as it was, and a scene that turns it on gets a new hash. A neutral key's off
        value may never change: that would change the identity of every scene that has it.
        """
        data = self.to_dict()
        for dotted, off in NEUTRAL.items():
            table, _, key = dotted.partition(".")
            values = data.get(table, {})
            if key in values and type(values[key]) is type(off) and values[key] == off:
                del values[key]
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def to_toml(self) -> str:
        """The resolved scene as TOML; loading it gives the same scene (and the same hash)."""
        data = self.to_dict()
        lines = [f"name = {_toml_value(data['name'])}"]
        for table in SCHEMA:
            if table not in data:
                continue
            lines.append(f"\n[{table}]")
            for key, value in data[table].items():
                if value is not None:
                    lines.append(f"{key} = {_toml_value(value)}")
        return "\n".join(lines) + "\n"


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {v!r} as TOML")
