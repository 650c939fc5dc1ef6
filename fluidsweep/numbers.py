"""Characterisation numbers of a wet gas-fluidised bed (thesis 4.1, PHYSICS.md section 9).

Small pure functions of scalars, SI units, and `characterise`, which gathers them for one case
(the `fluidsweep numbers` command, and one row of a sweep's results). The groups are the thesis'
definitions as printed; where this project had to choose a reading (the collision number), the
docstring says so.
"""

from __future__ import annotations

import math

from fluidsweep.scene import SceneError

GRAVITY = 9.81
GAS_DENSITY = 1.23  # air, Table 4.1
GAS_VISCOSITY = 1.80e-5  # air, Table 4.1
DEFAULT_VOIDAGE = 0.4  # PHYSICS.md 9: eps when no dry-bed eps_mf has been measured


def particle_mass(radius, density):
    """Mass of a sphere, 4/3 pi R^3 rho_s."""
    return 4.0 / 3.0 * math.pi * radius**3 * density


def max_capillary_force(radius, surface_tension):
    """Largest force of a liquid bridge between two spheres, F_c,max = 2 pi R gamma (eq 4-3)."""
    return 2.0 * math.pi * radius * surface_tension


def bond_number(radius, density, surface_tension, gravity=GRAVITY):
    """Granular Bond number Bo_g = F_c,max / (m g) (Nase et al. 2001; thesis 4.1)."""
    return max_capillary_force(radius, surface_tension) / (particle_mass(radius, density) * gravity)


def collision_number(bond, radius, bed_height, slip, gravity=GRAVITY):
    """Collision number Co = Bo_g phi_1^2 / phi_4, phi_1 = delta/R, phi_4 = Vhat^2/(g R) (eq 4-1).

    The thesis names Co (Nase et al. 2001) only as the combination of Bo_g with phi_1 and phi_4;
    this squared-phi_1-over-phi_4 form is this project's reading (PHYSICS.md 9), with delta the bed
    height and Vhat the slip velocity.
    """
    phi_1 = bed_height / radius
    phi_4 = slip**2 / (gravity * radius)
    return bond * phi_1**2 / phi_4


def capillary_low_re(eps, surface_tension, gas_viscosity, slip):
    """Granular capillary number for Re < 10, Ca_g = eps^3 gamma / (30 (1-eps)^2 mu_g Vhat) (eq 4-4).

    As printed (a definition). Note that the low-Re limit of eq 4-8 has 25 where this has 30.
    """
    return eps**3 * surface_tension / (30.0 * (1.0 - eps) ** 2 * gas_viscosity * slip)


def capillary_high_re(eps, surface_tension, gas_density, slip, radius):
    """Granular capillary number for Re > 2000, Ca_g = 12 eps^3 gamma / (7 (1-eps) rho_g Vhat^2 R)
    (eq 4-6), as printed."""
    return 12.0 * eps**3 * surface_tension / (7.0 * (1.0 - eps) * gas_density * slip**2 * radius)


def capillary_number(eps, surface_tension, gas_viscosity, gas_density, slip, radius):
    """General granular capillary number from Ergun's drag (eq 4-8), as printed; the default Ca_g:

    Ca_g = 12 eps^3 gamma / ((1-eps) Vhat) / (300 (1-eps) mu_g + 7 rho_g Vhat R).
    """
    drag = 300.0 * (1.0 - eps) * gas_viscosity + 7.0 * gas_density * slip * radius
    return 12.0 * eps**3 * surface_tension / ((1.0 - eps) * slip) / drag


def reynolds_number(radius, gas_density, gas_viscosity, slip):
    """Particle Reynolds number Re_p = d rho_g Vhat / mu_g, d = 2R (which of eqs 4-4 / 4-6 applies)."""
    return 2.0 * radius * gas_density * slip / gas_viscosity


def archimedes_number(radius, density, gas_density, gas_viscosity, gravity=GRAVITY):
    """Archimedes number Ar = d^3 rho_g (rho_s - rho_g) g / mu_g^2, d = 2R."""
    d = 2.0 * radius
    return d**3 * gas_density * (density - gas_density) * gravity / gas_viscosity**2


def u_mf_wen_yu(radius, density, gas_density, gas_viscosity, gravity=GRAVITY):
    """Minimum fluidisation velocity by Wen & Yu (1966): Re_mf = sqrt(33.7^2 + 0.0408 Ar) - 33.7,
    u_mf = Re_mf mu_g / (d rho_g). Written as 0.0408 Ar / (sqrt(...) + 33.7) to keep small Ar exact."""
    ar = archimedes_number(radius, density, gas_density, gas_viscosity, gravity)
    re_mf = 0.0408 * ar / (math.sqrt(33.7**2 + 0.0408 * ar) + 33.7)
    return re_mf * gas_viscosity / (2.0 * radius * gas_density)


def u_mf_ergun(radius, density, gas_density, gas_viscosity, eps, gravity=GRAVITY):
    """Minimum fluidisation velocity at voidage eps: the positive root U of the Ergun balance

    (1-eps)(rho_s-rho_g) g = 150 (1-eps)^2 mu_g U / (eps^3 d^2) + 1.75 (1-eps) rho_g U^2 / (eps^3 d),

    d = 2R (bed weight per unit height against Ergun's pressure gradient, as in PHYSICS.md 6).
    """
    d = 2.0 * radius
    a = 150.0 * (1.0 - eps) ** 2 * gas_viscosity / (eps**3 * d**2)
    b = 1.75 * (1.0 - eps) * gas_density / (eps**3 * d)
    c = (1.0 - eps) * (density - gas_density) * gravity
    return 2.0 * c / (a + math.sqrt(a * a + 4.0 * b * c))  # the root of b U^2 + a U - c, no cancellation


def settled_height(count, radius, width, thickness, eps):
    """Height of a bed of `count` spheres at voidage eps in a box width x thickness:
    h = N V_p / ((1-eps) W T)."""
    return count * 4.0 / 3.0 * math.pi * radius**3 / ((1.0 - eps) * width * thickness)


# The thesis bed (4.2): 2000 spheres of R = 0.5 mm in 30 mm x 1 mm, at eps = 0.4: 0.0582 m.
THESIS_BED_HEIGHT = settled_height(2000, 5.0e-4, 0.030, 0.001, DEFAULT_VOIDAGE)


def verdict(groups):
    """Cohesive only when every group exceeds 1; the smallest decides (thesis 4.1).

    `groups` maps names to values, None for a group that could not be computed. Returns
    (cohesive, deciding name): cohesive is False as soon as a known group is <= 1, None when the
    known ones all exceed 1 but one is missing; the deciding name is the smallest known group,
    None when undetermined.
    """
    known = {k: v for k, v in groups.items() if v is not None}
    smallest = min(known, key=known.get) if known else None
    if smallest is not None and known[smallest] <= 1.0:
        return False, smallest
    if len(known) < len(groups):
        return None, None
    return True, smallest


def _check(name, value, low=0.0, high=None, low_ok=False):
    if isinstance(value, bool) or not (isinstance(value, int | float) and math.isfinite(value)):
        raise SceneError(f"{name} = {value!r}: must be a finite number")
    if value < low or (value == low and not low_ok) or (high is not None and value >= high):
        bound = f"in ({low:g}, {high:g})" if high is not None else (">= 0" if low_ok else "> 0")
        raise SceneError(f"{name} = {value!r}: must be {bound}")


def characterise(
    radius,
    density,
    surface_tension,
    velocity,
    voidage=DEFAULT_VOIDAGE,
    gas_density=GAS_DENSITY,
    gas_viscosity=GAS_VISCOSITY,
    bed_height=None,
    gravity=GRAVITY,
):
    """All the numbers of one case, as a JSON-ready dict (PHYSICS.md 9).

    The slip velocity u - v_p is the superficial inlet velocity `velocity` and eps is `voidage`;
    both are recorded in the result (`velocity`, `eps`). Without `bed_height` the collision number
    is None and a note says so. Raises SceneError for impossible inputs.
    """
    _check("radius", radius)
    _check("density", density)
    _check("surface_tension", surface_tension, low_ok=True)
    _check("velocity", velocity)
    _check("voidage", voidage, high=1.0)
    _check("gas_density", gas_density)
    _check("gas_viscosity", gas_viscosity)
    _check("gravity", gravity)
    if bed_height is not None:
        _check("bed_height", bed_height)
    if density <= gas_density:
        raise SceneError(f"density = {density!r}: must exceed gas_density = {gas_density!r}")

    bond = bond_number(radius, density, surface_tension, gravity)
    collision = (
        None if bed_height is None else collision_number(bond, radius, bed_height, velocity, gravity)
    )
    capillary = capillary_number(voidage, surface_tension, gas_viscosity, gas_density, velocity, radius)
    cohesive, decided_by = verdict({"bond": bond, "collision": collision, "capillary": capillary})
    notes = []
    if bed_height is None:
        notes.append("no bed height given: collision number not computed")
    return {
        "radius": radius,
        "density": density,
        "surface_tension": surface_tension,
        "velocity": velocity,
        "eps": voidage,
        "gas_density": gas_density,
        "gas_viscosity": gas_viscosity,
        "bed_height": bed_height,
        "gravity": gravity,
        "bond": bond,
        "collision": collision,
        "capillary": capillary,
        "capillary_low_re": capillary_low_re(voidage, surface_tension, gas_viscosity, velocity),
        "capillary_high_re": capillary_high_re(voidage, surface_tension, gas_density, velocity, radius),
        "reynolds": reynolds_number(radius, gas_density, gas_viscosity, velocity),
        "archimedes": archimedes_number(radius, density, gas_density, gas_viscosity, gravity),
        "u_mf_wen_yu": u_mf_wen_yu(radius, density, gas_density, gas_viscosity, gravity),
        "u_mf_ergun": u_mf_ergun(radius, density, gas_density, gas_viscosity, voidage, gravity),
        "cohesive": cohesive,
        "decided_by": decided_by,
        "notes": notes,
    }


# name in characterise's result: (label, symbol, equation), in the order the table prints them
TABLE = {
    "bond": ("granular Bond number", "Bo_g", "2 pi R gamma / (m g)"),
    "collision": ("collision number", "Co", "Bo_g (delta/R)^2 / (U^2/(g R))"),
    "capillary": ("granular capillary number", "Ca_g", "eq 4-8 (default)"),
    "capillary_low_re": ("  low Re", "Ca_g", "eq 4-4"),
    "capillary_high_re": ("  high Re", "Ca_g", "eq 4-6"),
    "reynolds": ("particle Reynolds number", "Re_p", "2R rho_g U / mu_g"),
    "archimedes": ("Archimedes number", "Ar", "d^3 rho_g (rho_s-rho_g) g / mu_g^2"),
    "u_mf_wen_yu": ("min. fluidisation velocity [m/s]", "u_mf", "Wen & Yu 1966"),
    "u_mf_ergun": ("min. fluidisation velocity [m/s]", "u_mf", "Ergun at eps"),
}


def format_table(result):
    """The numbers of `characterise` as a readable table: name, symbol, value, equation."""
    delta = "none" if result["bed_height"] is None else f"{result['bed_height']:g} m"
    lines = [
        f"inputs: R = {result['radius']:g} m, rho_s = {result['density']:g} kg/m3, "
        f"gamma = {result['surface_tension']:g} N/m, U = {result['velocity']:g} m/s, "
        f"eps = {result['eps']:g}, rho_g = {result['gas_density']:g} kg/m3, "
        f"mu_g = {result['gas_viscosity']:g} Pa s, delta = {delta}, "
        f"g = {result['gravity']:g} m/s2",
        f"{'name':34s} {'symbol':6s} {'value':>11s}  equation",
    ]
    for key, (label, symbol, equation) in TABLE.items():
        value = result[key]
        shown = "n/a" if value is None else f"{value:.4g}"
        lines.append(f"{label:34s} {symbol:6s} {shown:>11s}  {equation}")
    cohesive = {True: "cohesive", False: "not cohesive", None: "undetermined"}[result["cohesive"]]
    rule = "cohesive only when Bo_g, Co and Ca_g all exceed 1; the smallest decides"
    decided = f" (decided by {result['decided_by']})" if result["decided_by"] else ""
    lines.append(f"verdict: {cohesive}{decided}; {rule}")
    lines.extend(f"note: {n}" for n in result["notes"])
    return "\n".join(lines)
