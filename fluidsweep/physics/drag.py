"""Gas-particle drag: Ergun, Wen-Yu and their switch or blend (PHYSICS.md 6, eqs 2-20 to 2-23).

Scalar functions only. `slip` is the magnitude |u - v_p| of the gas velocity u (interstitial, at
the particle) relative to the particle; d = 2R the particle diameter; rho_g, mu_g the gas density
and viscosity. The interphase coefficient beta (kg/m^3/s) gives the drag force on one particle

    F_d = beta V_p / (1 - eps) (u - v_p) = K (u - v_p),   K = V_p beta / (1 - eps)   (eq 2-20).

Both laws carry a factor (1 - eps), so the kernels work with beta / (1 - eps), which is finite at
eps = 1 (a lone particle: Wen-Yu then gives Stokes' 3 pi mu_g d at small Re).

Laws (the `law` codes of the kernels): 0 "gidaspow", Ergun below eps = 0.8 and Wen-Yu above, the
thesis' discontinuous switch; 1 "blend", the two joined smoothly by
phi = 1/2 + arctan(262.5 (eps - 0.8)) / pi (Huilin and Gidaspow 2003), beta = (1 - phi) Ergun +
phi Wen-Yu.
"""

import math

from numba import njit

DRAG_LAWS = ("gidaspow", "blend")  # gas.drag; the index is the kernels' law code
SWITCH_VOID_FRACTION = 0.8


@njit(cache=True)
def ergun_over_solid(eps, slip, d, rho_g, mu_g):
    """beta / (1 - eps) of Ergun (eq 2-21): 150 (1 - eps) / eps mu_g / d^2 + 1.75 rho_g slip / d.

    The printed "mu_g / 2R^2" means mu_g / (2R)^2 = mu_g / d^2 (PHYSICS.md 6).
    """
    return 150.0 * (1.0 - eps) / eps * mu_g / (d * d) + 1.75 * rho_g * slip / d


@njit(cache=True)
def wen_yu_drag_coefficient(re):
    """C_d = 24 / Re (1 + 0.15 Re^0.687) for Re < 1000, else 0.44 (eq 2-23)."""
    if re >= 1000.0:
        return 0.44
    return 24.0 / re * (1.0 + 0.15 * re**0.687)


@njit(cache=True)
def wen_yu_over_solid(eps, slip, d, rho_g, mu_g):
    """beta / (1 - eps) of Wen-Yu (eq 2-22): (3/4) C_d eps rho_g slip eps^-2.65 / d,
    Re = d rho_g eps slip / mu_g. C_d slip stays finite as slip -> 0 (Stokes): evaluated as
    24 mu_g / (d rho_g eps) (1 + 0.15 Re^0.687) there."""
    re = d * rho_g * eps * slip / mu_g
    if re >= 1000.0:
        cd_slip = 0.44 * slip
    else:
        cd_slip = 24.0 * mu_g / (d * rho_g * eps) * (1.0 + 0.15 * re**0.687)
    return 0.75 * cd_slip * eps * rho_g * eps**-2.65 / d


@njit(cache=True)
def beta_over_solid(eps, slip, d, rho_g, mu_g, law):
    """beta / (1 - eps) of drag law `law` (0 gidaspow switch at eps = 0.8, 1 smooth blend)."""
    if law == 0:
        if eps < SWITCH_VOID_FRACTION:
            return ergun_over_solid(eps, slip, d, rho_g, mu_g)
        return wen_yu_over_solid(eps, slip, d, rho_g, mu_g)
    phi = 0.5 + math.atan(262.5 * (eps - SWITCH_VOID_FRACTION)) / math.pi
    return ((1.0 - phi) * ergun_over_solid(eps, slip, d, rho_g, mu_g)
            + phi * wen_yu_over_solid(eps, slip, d, rho_g, mu_g))


@njit(cache=True)
def beta(eps, slip, d, rho_g, mu_g, law):
    """The interphase momentum-exchange coefficient beta (eqs 2-21, 2-22), kg/m^3/s."""
    return (1.0 - eps) * beta_over_solid(eps, slip, d, rho_g, mu_g, law)


@njit(cache=True)
def particle_drag_coefficient(eps, slip, radius, rho_g, mu_g, law):
    """K = V_p beta / (1 - eps), the drag on one particle being F_d = K (u - v_p) (eq 2-20)."""
    volume = 4.0 / 3.0 * math.pi * radius**3
    return volume * beta_over_solid(eps, slip, 2.0 * radius, rho_g, mu_g, law)
