"""Characterisation numbers (PHYSICS.md section 9) against an independent derivation from the
published packed-bed laws, against the textbook limits of Wen & Yu, and the `fluidsweep numbers`
command.

The thesis prints no numeric value of Ca_g, Bo_g, Co or u_mf for its bed (its figures only plot
them), so the granular capillary numbers are derived here from what they mean: the largest
capillary force over the drag on one particle, the drag being the particle's volume times the bed's
pressure gradient from the published correlation that each of eqs 4-4, 4-6 and 4-8 names. The
thesis' drag forces (eqs 4-2, 4-5, 4-7) are exactly that product with pi dropped in print (and
(1 - eps)^2 printed as (1 - eps^2)); eqs 4-4, 4-6 and 4-8 follow from it with pi restored.
"""

import json
import math

import pytest

from fluidsweep import numbers
from fluidsweep.cli import main
from fluidsweep.scene import SceneError

G = 9.81
PI = math.pi

# (R, rho_s, gamma, U, eps, rho_g, mu_g, delta): the thesis bed, a dry case, a fine powder with
# water, a coarse bed in dense gas, a loose bed of light particles
CASES = [
    (5.0e-4, 2600.0, 0.072, 1.0, 0.4, 1.23, 1.8e-5, 0.058),
    (5.0e-4, 2600.0, 0.0, 0.6, 0.45, 1.23, 1.8e-5, 0.1),
    (5.0e-5, 1500.0, 0.072, 0.01, 0.5, 1.2, 1.8e-5, 0.02),
    (2.0e-3, 7800.0, 0.02, 3.0, 0.38, 20.0, 2.0e-5, 0.3),
    (1.0e-4, 900.0, 0.003, 0.2, 0.7, 1.23, 1.8e-5, 0.05),
]


# Published packed-bed pressure gradients (Pa/m) at superficial velocity U, void fraction eps,
# particle diameter d:
def carman_kozeny(eps, U, d, mu):
    # Carman (1937), Trans. Inst. Chem. Eng. 15, 150: Kozeny's constant 5 on the specific surface 6/d,
    # 5 * 36 = 180
    return 180.0 * mu * U * (1 - eps) ** 2 / (eps**3 * d**2)


def burke_plummer(eps, U, d, rho):
    # Burke & Plummer (1928), Ind. Eng. Chem. 20, 1196, with Ergun's (1952) constant 1.75
    return 1.75 * rho * U**2 * (1 - eps) / (eps**3 * d)


def ergun_gradient(eps, U, d, mu, rho):
    # Ergun (1952), Chem. Eng. Prog. 48, 89: 150 viscous, 1.75 inertial
    return 150.0 * mu * U * (1 - eps) ** 2 / (eps**3 * d**2) + burke_plummer(eps, U, d, rho)


@pytest.mark.parametrize("R, rho, gamma, U, eps, rho_g, mu_g, delta", CASES)
def test_numbers_match_the_printed_equations(R, rho, gamma, U, eps, rho_g, mu_g, delta):
    got = numbers.characterise(R, rho, gamma, U, eps, rho_g, mu_g, delta)
    d = 2 * R
    volume = PI * d**3 / 6
    f_c = 2 * PI * R * gamma  # Fisher's (1926) force of a bridge between touching spheres, V -> 0
    # (test_bridges checks it against the exact meniscus); the thesis' F_c,max, eq 4-3
    want = {
        # the largest capillary force over the particle's weight (Nase et al. 2001)
        "bond": f_c / (rho * volume * G),
        # cohesive over collisional force, Co = F_c / (m U^2 R / delta^2): the project's reading of
        # Bo_g phi_1^2 / phi_4 (PHYSICS.md 9), a definition, checked here for form only
        "collision": f_c / (rho * volume * U**2 * R / delta**2),
        # F_c over the drag V_p |dp/dz| of the correlation each equation is built on
        "capillary": f_c / (volume * ergun_gradient(eps, U, d, mu_g, rho_g)),  # eq 4-8
        "capillary_low_re": f_c / (volume * carman_kozeny(eps, U, d, mu_g)),  # eq 4-4
        "capillary_high_re": f_c / (volume * burke_plummer(eps, U, d, rho_g)),  # eq 4-6
        "reynolds": d * rho_g * U / mu_g,
    }
    # two routes to the same closed forms: agreement to round-off
    assert {k: got[k] for k in want} == pytest.approx(want, rel=1e-12, abs=0)
    assert (got["eps"], got["velocity"], got["bed_height"]) == (eps, U, delta)


def test_thesis_bed_values():
    # the thesis bed by hand: Bo_g = 3 gamma / (2 R^2 rho_s g) = 0.216 / 0.012753 = 16.937;
    # eq 4-8: 0.09216 / (3.24e-3 + 4.305e-3) = 12.2147 (5 figures written down: rel 1e-4)
    got = numbers.characterise(5.0e-4, 2600.0, 0.072, 1.0, 0.4)
    assert got["bond"] == pytest.approx(16.937, rel=1e-4)
    assert got["capillary"] == pytest.approx(12.2147, rel=1e-4)
    assert got["collision"] is None and got["cohesive"] is None and got["notes"]


def test_ca_g_tends_to_its_low_and_high_re_forms():
    # eq 4-8 is eq 4-6 exactly when viscosity vanishes; as U -> 0 it tends to eps^3 gamma /
    # (25 (1-eps)^2 mu_g U), i.e. 30/25 times eq 4-4 as printed (the thesis' 4-4 has 30)
    args = dict(eps=0.4, surface_tension=0.072, gas_density=1.23, radius=5e-4)
    assert numbers.capillary_number(gas_viscosity=1e-30, slip=1.0, **args) == pytest.approx(
        numbers.capillary_high_re(slip=1.0, **args), rel=1e-12
    )
    slow = 1e-9  # 7 rho_g U R / (300 (1-eps) mu_g) ~ 1e-9: relative deviation ~ 1e-9
    ratio = numbers.capillary_number(gas_viscosity=1.8e-5, slip=slow, **args) / numbers.capillary_low_re(
        0.4, 0.072, 1.8e-5, slow
    )
    assert ratio == pytest.approx(30 / 25, rel=1e-8)


def _wen_yu(d, rho_s, rho_g, mu_g):
    ar = d**3 * rho_g * (rho_s - rho_g) * G / mu_g**2
    return (math.sqrt(33.7**2 + 0.0408 * ar) - 33.7) * mu_g / (d * rho_g)


def test_wen_yu_for_1mm_glass_in_air():
    u = numbers.u_mf_wen_yu(5e-4, 2600.0, 1.23, 1.8e-5)
    # independent evaluation; the subtraction in the printed form loses ~3 digits of 16: rel 1e-10
    assert u == pytest.approx(_wen_yu(1e-3, 2600.0, 1.23, 1.8e-5), rel=1e-10)
    # Ar = 9.678e4, Re_mf = sqrt(1135.69 + 3948.7) - 33.7 = 37.61, u_mf = 0.5503 m/s (by hand, 4 figures)
    assert u == pytest.approx(0.5503, abs=1e-4)
    assert 0.5 < u < 0.6  # the range usually quoted for 1 mm glass beads in air


@pytest.mark.parametrize(
    "R, limit, accuracy",
    [
        # Kunii & Levenspiel (1991) ch. 3, the small-particle limit: u_mf = d^2 (rho_s - rho_g) g / (1650 mu);
        # Wen-Yu gives 0.0408 / (2 * 33.7) = 1/1652 times Ar, first correction 0.0408 Ar / (4 * 33.7^2):
        # Ar = 0.097 for R = 5 um, so 1e-6 plus the 1650/1652 rounding (1.2e-3): rel 2e-3
        (5e-6, lambda d: d**2 * (2600 - 1.23) * G / (1650 * 1.8e-5), 2e-3),
        # and the large-particle limit: u_mf^2 = d (rho_s - rho_g) g / (24.5 rho_g); 0.0408 = 1/24.51;
        # at R = 5 cm, Ar = 9.7e10, the -33.7 is 33.7 / sqrt(0.0408 Ar) = 5e-4 of Re_mf: rel 2e-3
        (5e-2, lambda d: math.sqrt(d * (2600 - 1.23) * G / (24.5 * 1.23)), 2e-3),
    ],
)
def test_wen_yu_limits(R, limit, accuracy):
    assert numbers.u_mf_wen_yu(R, 2600.0, 1.23, 1.8e-5) == pytest.approx(limit(2 * R), rel=accuracy)


@pytest.mark.parametrize(
    "R, rho, eps, rho_g, mu_g",
    [(5e-4, 2600, 0.4, 1.23, 1.8e-5), (5e-5, 1500, 0.5, 1.2, 1.8e-5), (2e-3, 7800, 0.38, 20.0, 2e-5)],
)
def test_ergun_root_satisfies_the_balance(R, rho, eps, rho_g, mu_g):
    u = numbers.u_mf_ergun(R, rho, rho_g, mu_g, eps)
    d = 2 * R
    weight = (1 - eps) * (rho - rho_g) * G
    drag = 150 * (1 - eps) ** 2 * mu_g * u / (eps**3 * d**2) + 1.75 * (1 - eps) * rho_g * u**2 / (eps**3 * d)
    assert u > 0
    assert drag == pytest.approx(weight, rel=1e-12)  # a root to round-off


def test_settled_height_of_the_thesis_bed():
    # 2000 * 4/3 pi (5e-4)^3 / (0.6 * 0.03 * 0.001) = 1.0472e-6 / 1.8e-5 = 0.058178 m
    assert numbers.THESIS_BED_HEIGHT == pytest.approx(0.058178, rel=1e-5)


@pytest.mark.parametrize(
    "groups, cohesive, decides",
    [
        ({"bond": 16.9, "collision": 1125.0, "capillary": 12.2}, True, "capillary"),
        ({"bond": 3.0, "collision": 2.0, "capillary": 50.0}, True, "collision"),
        ({"bond": 16.9, "collision": 1125.0, "capillary": 0.5}, False, "capillary"),
        ({"bond": 0.2, "collision": 0.9, "capillary": 5.0}, False, "bond"),
        ({"bond": 1.0, "collision": 5.0, "capillary": 5.0}, False, "bond"),  # must exceed 1
        ({"bond": 0.0, "collision": 0.0, "capillary": 0.0}, False, "bond"),  # dry
        ({"bond": 5.0, "collision": None, "capillary": 5.0}, None, None),  # Co unknown: undetermined
        ({"bond": 5.0, "collision": None, "capillary": 0.5}, False, "capillary"),  # known group <= 1
    ],
)
def test_verdict(groups, cohesive, decides):
    assert numbers.verdict(groups) == (cohesive, decides)


def test_characterise_verdict_follows_surface_tension():
    wet = numbers.characterise(5e-4, 2600.0, 0.072, 1.0, 0.4, bed_height=0.058)
    assert (wet["cohesive"], wet["decided_by"]) == (True, "capillary")
    weak = numbers.characterise(5e-4, 2600.0, 0.003, 1.0, 0.4, bed_height=0.058)  # Ca_g = 0.51
    assert (weak["cohesive"], weak["decided_by"]) == (False, "capillary")


THESIS = ["numbers", "--radius", "5e-4", "--density", "2600", "--surface-tension", "0.072",
          "--velocity", "1.0", "--voidage", "0.4"]


def test_cli_json(capsys):
    assert main([*THESIS, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ["bond", "collision", "capillary", "capillary_low_re", "capillary_high_re", "cohesive",
                "u_mf_wen_yu", "u_mf_ergun", "eps", "velocity", "decided_by", "bed_height"]:
        assert key in out
    assert out == numbers.characterise(5e-4, 2600.0, 0.072, 1.0, 0.4, bed_height=numbers.THESIS_BED_HEIGHT)
    assert (out["cohesive"], out["decided_by"]) == (True, "capillary")


def test_cli_table(capsys):
    assert main(THESIS) == 0
    out = capsys.readouterr().out
    assert "Bo_g" in out and "16.94" in out and "eq 4-8" in out and "verdict: cohesive" in out


@pytest.mark.parametrize(
    "change, word",
    [
        (["--radius=-1e-3"], "radius"),  # argparse takes "-1e-3" alone for an option
        (["--voidage", "1.0"], "voidage"),
        (["--voidage", "0"], "voidage"),
        (["--velocity", "0"], "velocity"),
        (["--surface-tension", "-0.01"], "surface_tension"),
        (["--bed-height", "-1"], "bed_height"),
        (["--density", "1.0"], "density"),
        (["--radius", "nan"], "radius"),
    ],
)
def test_cli_bad_input_exits_2(capsys, change, word):
    assert main([*THESIS, *change]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and word in err and "Traceback" not in err


def test_bad_input_raises_scene_error():
    with pytest.raises(SceneError, match="voidage"):
        numbers.characterise(5e-4, 2600.0, 0.072, 1.0, -0.1)
