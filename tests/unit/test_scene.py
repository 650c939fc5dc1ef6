"""The scene spec (DESIGN.md "Scene file"): defaults, validation messages, overrides, round trip and
the built-in scenes."""

import copy
import math
import re
import tomllib

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fluidsweep import scene
from fluidsweep.engine import initial_state
from fluidsweep.scene import Scene, SceneError, builtin_scenes, parse_override
from fluidsweep.schema import NUMBER, check_value, non_negative

R = 5.0e-4  # default radius (PHYSICS.md 2)
BOX = {"width": 0.010, "height": 0.020, "thickness": 0.001}
MINIMAL = {"domain": BOX, "particles": {"count": 10}, "run": {"duration": 0.1}}


def scene_with(**tables):
    """MINIMAL with some tables replaced (a deep copy: the tests never share mutable data)."""
    data = copy.deepcopy(MINIMAL)
    data.update(copy.deepcopy(tables))
    return data


def refused(data, *needles):
    """Assert that `data` is refused with a SceneError whose message contains every needle."""
    with pytest.raises(SceneError) as info:
        Scene.from_dict(data)
    message = str(info.value)
    for needle in needles:
        assert needle in message, f"{needle!r} not in {message!r}"
    return message


# ----- defaults ---------------------------------------------------------------------------------


def test_defaults_come_from_physics_md():
    s = Scene.from_dict(MINIMAL)
    p, n, d, r = s["particles"], s["numerics"], s["domain"], s["run"]
    # PHYSICS.md 2 (Table 4.1, soda-lime glass) and 3 (e = 0.9); exact: defaults are literals.
    assert p["youngs_modulus"] == 66e9
    assert p["poisson_ratio"] == 0.25
    assert p["density"] == 2600.0
    assert p["friction"] == 0.29
    assert p["restitution"] == 0.9
    assert p["radius"] == R
    # PHYSICS.md 8 (safety 0.2), DESIGN.md (skin 0.1 of a diameter, gravity 9.81 along -y).
    assert n["dt"] == "auto"
    assert n["dt_safety"] == 0.2
    assert n["neighbor_skin"] == 0.1
    assert n["stiffness_scale"] == 1.0
    assert d["gravity"] == 9.81
    assert r["settle_time"] == 0.0
    assert r["output_interval"] == pytest.approx(0.1 / 20, rel=1e-15)  # "1/20 of the run"
    assert s["output"]["snapshots"] is True
    assert p["positions"] is None and p["velocities"] is None
    assert s.effects == ("dem",)


def test_gas_only_scene_has_no_dem():
    s = Scene.from_dict(scene_with(particles={"count": 0}))
    assert s.effects == ()


def test_gravity_zero_is_allowed():
    s = Scene.from_dict(scene_with(domain=dict(BOX, gravity=0)))
    assert s["domain"]["gravity"] == 0.0


def test_integers_are_accepted_for_numbers():
    s = Scene.from_dict(scene_with(particles={"count": 1, "restitution": 1}))
    assert s["particles"]["restitution"] == 1.0 and isinstance(s["particles"]["restitution"], float)


@pytest.mark.parametrize("key", ["domain.width", "domain.height", "domain.thickness", "run.duration"])
def test_required_keys(key):
    table, name = key.split(".")
    data = scene_with()
    del data[table][name]
    refused(data, key, "required", f"add `{name} = ...`")


def test_count_or_positions_required():
    refused(scene_with(particles={}), "particles.count", "particles.positions")


# ----- unknown names ----------------------------------------------------------------------------


def test_unknown_table_with_hint():
    refused(scene_with(partcles={"count": 1}), "'partcles'", "did you mean 'particles'")


def test_unknown_key_with_hint():
    refused(scene_with(particles={"count": 1, "radiu": R}), "[particles]", "'radiu'", "did you mean 'radius'")


def test_unknown_key_without_close_match_lists_the_known_ones():
    message = refused(scene_with(run={"duration": 0.1, "zzz": 1}), "'zzz'", "known:")
    assert "did you mean" not in message
    assert "output_interval" in message


def test_a_table_that_is_not_a_table():
    refused(scene_with(output=3), "[output] must be a table")


# ----- types ------------------------------------------------------------------------------------


def test_string_for_a_number():
    refused(scene_with(particles={"count": 1, "radius": "1e-3"}), "particles.radius", "expected")


def test_bool_for_a_number():
    refused(scene_with(particles={"count": 1, "density": True}), "particles.density", "true/false")


def test_float_for_a_count():
    refused(scene_with(particles={"count": 10.0}), "particles.count", "an integer")


def test_float_for_a_seed():
    refused(scene_with(run={"duration": 0.1, "seed": 1.5}), "run.seed", "an integer")


def test_number_for_a_bool():
    refused(scene_with(output={"snapshots": 1}), "output.snapshots", "true/false")


def test_dt_must_be_auto_or_seconds():
    refused(scene_with(numerics={"dt": "fast"}), "numerics.dt", '"auto"')
    refused(scene_with(numerics={"dt": 0.0}), "numerics.dt", "> 0")
    assert Scene.from_dict(scene_with(numerics={"dt": 1e-7}))["numerics"]["dt"] == 1e-7


def test_non_finite_number():
    refused(scene_with(particles={"count": 1, "radius": math.inf}), "particles.radius", "finite")


def test_a_toml_date_is_a_scene_error(tmp_path):
    """TOML has date values; a scene that holds one is bad input (exit 2), not a crash."""
    path = tmp_path / "dated.toml"
    path.write_text(
        "name = 1979-05-27\n[domain]\nwidth = 0.01\nheight = 0.02\nthickness = 0.001\n"
        "[particles]\ncount = 1\n[run]\nduration = 0.1\n"
    )
    with pytest.raises(SceneError, match="name"):
        Scene.from_toml(path)


def test_invalid_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[domain\nwidth = 1\n")
    with pytest.raises(SceneError, match="not valid TOML"):
        Scene.from_toml(path)


def test_unknown_scene_names_the_builtins():
    with pytest.raises(SceneError) as info:
        Scene.from_toml("no-such-bed")
    assert "no-such-bed" in str(info.value)
    for name in builtin_scenes():
        assert name in str(info.value)


# ----- impossible values ------------------------------------------------------------------------


def test_negative_radius():
    refused(scene_with(particles={"count": 1, "radius": -1e-3}), "particles.radius", "> 0")


def test_negative_count():
    refused(scene_with(particles={"count": -1}), "particles.count", ">= 0")


@pytest.mark.parametrize("e", [0.0, 1.2, -0.5])
def test_restitution_outside_0_1(e):
    refused(scene_with(particles={"count": 1, "restitution": e}), "particles.restitution", "(0, 1]")


def test_poisson_ratio_range():
    refused(scene_with(particles={"count": 1, "poisson_ratio": 0.5}), "particles.poisson_ratio")


def test_negative_gravity():
    refused(scene_with(domain=dict(BOX, gravity=-9.81)), "domain.gravity", ">= 0")


def test_diameter_larger_than_thickness():
    refused(
        scene_with(particles={"count": 1, "radius": 0.6e-3}),
        "particles.radius",
        "domain.thickness",
        "at least one diameter thick",
    )


def test_diameter_equal_to_thickness_is_fine():
    assert Scene.from_dict(scene_with(particles={"count": 1, "radius": 0.5e-3}))


def test_particle_wider_than_the_box():
    box = {"width": 0.010, "height": 0.020, "thickness": 0.020}
    refused(
        scene_with(domain=box, particles={"count": 1, "radius": 0.006}),
        "particles.radius",
        "enlarge [domain]",
    )


def lattice_capacity(width, height, radius):
    """Spheres that fit the pour's lattice in a one-layer box: columns of (1 + GAP_X) d, rows of
    (1 + GAP_Y) d starting GAP_Y d above the floor, the top row at least R below the ceiling."""
    d = 2 * radius
    columns = math.floor(width / ((1 + scene.GAP_X) * d))
    rows = math.floor((height - 2 * radius - scene.GAP_Y * d) / ((1 + scene.GAP_Y) * d)) + 1
    return columns * rows


def test_count_too_large_for_the_lattice():
    fit = lattice_capacity(BOX["width"], BOX["height"], R)
    assert fit == 9 * 18  # 9 columns of 1.03 mm in 10 mm; 18 rows of 1.1 mm in 20 mm
    x = initial_state(Scene.from_dict(scene_with(particles={"count": fit}))).x
    assert len(x) == fit and x[:, 1].max() + R <= BOX["height"]
    with pytest.raises(SceneError) as info:  # refused when the scene is read, before any run
        Scene.from_dict(scene_with(particles={"count": fit + 1}))
    message = str(info.value)
    assert "particles.count" in message and "domain.height" in message
    assert f"at most {fit} particles fit" in message


# ----- explicit positions and velocities --------------------------------------------------------


def positions_scene(positions, **particles):
    return scene_with(particles=dict(positions=positions, **particles))


def test_explicit_positions_set_the_count():
    s = Scene.from_dict(positions_scene([[0.002, 0.002, 0.0005], [0.004, 0.002, 0.0005]]))
    assert s["particles"]["count"] == 2


def test_touching_positions_are_fine():
    """Centres exactly one diameter apart touch with zero overlap: allowed."""
    s = Scene.from_dict(positions_scene([[0.002, 0.002, 0.0005], [0.003, 0.002, 0.0005]]))
    assert s["particles"]["count"] == 2


def test_overlapping_positions():
    pos = [[0.002, 0.002, 0.0005], [0.005, 0.005, 0.0005], [0.0029, 0.002, 0.0005]]
    refused(positions_scene(pos), "particles.positions[0] and [2] overlap", "1 overlapping pair")


def test_position_crossing_a_wall():
    pos = [[0.002, 0.002, 0.0005], [0.005, 0.0004, 0.0005]]  # centre 0.4 mm above the floor
    refused(positions_scene(pos), "particles.positions[1]", "crosses a wall", "one radius inside")


def test_position_crossing_the_far_wall():
    pos = [[BOX["width"] - 0.9 * R, 0.002, 0.0005]]
    refused(positions_scene(pos), "particles.positions[0]", "crosses a wall")


def test_position_touching_a_wall_is_fine():
    assert Scene.from_dict(positions_scene([[R, R, R]]))


def test_positions_must_be_triples():
    refused(positions_scene([[0.002, 0.002]]), "particles.positions", "[x, y, z] triples")
    refused(positions_scene([0.002, 0.002, 0.0005]), "particles.positions", "[x, y, z] triples")


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_positions_and_velocities(bad):
    """A NaN or infinite coordinate is bad input (DESIGN.md principle 6), caught at load time."""
    refused(positions_scene([[bad, 0.002, 0.0005]]), "particles.positions")
    refused(positions_scene([[0.002, 0.002, 0.0005]], velocities=[[0.0, bad, 0.0]]), "particles.velocities")


def test_count_positions_mismatch():
    refused(
        positions_scene([[0.002, 0.002, 0.0005]], count=2), "particles.count = 2", "1 positions", "omit count"
    )


def test_velocities_without_positions():
    refused(
        scene_with(particles={"count": 1, "velocities": [[0, 0, 0]]}),
        "particles.velocities needs particles.positions",
    )


def test_velocities_one_per_position():
    refused(
        positions_scene([[0.002, 0.002, 0.0005]], velocities=[[0, 0, 0], [0, 0, 0]]),
        "particles.velocities has 2 rows for 1 positions",
    )


# ----- overrides --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, key, value",
    [
        ("run.duration=0.5", "run.duration", 0.5),
        ("particles.count=10", "particles.count", 10),
        (" run.duration = 0.5 ", "run.duration", 0.5),
        ("output.snapshots=false", "output.snapshots", False),
        ("numerics.dt=auto", "numerics.dt", "auto"),
        ('name="my bed"', "name", "my bed"),
        ("name=my bed", "name", "my bed"),
        ("particles.positions=[[0.005, 0.005, 0.0005]]", "particles.positions", [[0.005, 0.005, 0.0005]]),
    ],
)
def test_parse_override(text, key, value):
    k, v = parse_override(text)
    assert k == key and v == value and type(v) is type(value)


def test_parse_override_needs_an_equals_sign():
    with pytest.raises(SceneError, match="table.key=value"):
        parse_override("run.duration")


def test_overrides_apply_and_leave_the_builtin_alone():
    base = Scene.from_toml("test-bed")
    s = Scene.from_toml(
        "test-bed", dict([parse_override("run.duration=0.5"), parse_override("particles.count=10")])
    )
    assert s["run"]["duration"] == 0.5 and s["particles"]["count"] == 10
    assert s.hash() != base.hash()
    assert Scene.from_toml("test-bed").hash() == base.hash()


def test_override_an_unknown_key():
    with pytest.raises(SceneError) as info:
        Scene.from_toml("test-bed", {"particles.radiu": 1e-3})
    assert "test-bed" in str(info.value) and "did you mean 'radius'" in str(info.value)


def test_override_an_unknown_table():
    with pytest.raises(SceneError, match="did you mean 'run'"):
        Scene.from_toml("test-bed", {"runn.duration": 1.0})


def test_override_without_a_table():
    with pytest.raises(SceneError, match="table.key=value"):
        Scene.from_toml("test-bed", {"duration": 1.0})


def test_gas_table_is_optional_and_an_override_adds_it(tmp_path):
    dry = Scene.from_toml("test-bed")
    assert dry.get("gas") is None and "[gas]" not in dry.to_toml()
    gas = Scene.from_toml("test-bed", {"gas.inlet_velocity": 1.0})
    assert gas.effects == ("dem", "gas")
    assert gas["gas"]["density"] == 1.23 and gas["gas"]["drag"] == "gidaspow"
    # default cells about 3 diameters wide and square: 10 mm / 3 mm -> 3 across, 20 mm / 3.33 mm -> 6 up
    assert gas["gas"]["cells"] == (3, 6)
    (tmp_path / "gas.toml").write_text(gas.to_toml())
    assert Scene.from_toml(tmp_path / "gas.toml").hash() == gas.hash()
    assert Scene.from_dict(gas.to_dict()).hash() == gas.hash()
    gas_only = Scene.from_toml("test-bed", {"gas.inlet_velocity": 0.1, "particles.count": 0})
    assert gas_only.effects == ("gas",)


@pytest.mark.parametrize(
    "key, value, needle",
    [("cells", [1, 10], "at least 2"), ("cells", [3], "[nx, ny]"), ("drag", "stokes", "'gidaspow'"),
     ("void_fraction_floor", 1.2, "(0, 1)"), ("inlet_velocity", -1.0, ">= 0")],
)
def test_bad_gas_values_are_refused(key, value, needle):
    with pytest.raises(SceneError) as err:
        Scene.from_toml("test-bed", {f"gas.{key}": value})
    assert f"gas.{key}" in str(err.value) and needle in str(err.value)


def test_override_with_a_wrong_type():
    with pytest.raises(SceneError, match="particles.count"):
        Scene.from_toml("test-bed", dict([parse_override("particles.count=10.5")]))


# ----- identity, round trip, immutability -------------------------------------------------------


def test_hash_ignores_key_order():
    reordered = {"run": MINIMAL["run"], "particles": MINIMAL["particles"], "domain": MINIMAL["domain"]}
    assert Scene.from_dict(reordered).hash() == Scene.from_dict(MINIMAL).hash()


def test_hash_sees_every_value():
    assert (
        Scene.from_dict(MINIMAL).hash()
        != Scene.from_dict(scene_with(particles={"count": 10, "restitution": 0.8})).hash()
    )


ROUND_TRIP = {
    "name": 'a "quoted" bed',
    "domain": dict(BOX, gravity=0),
    "particles": {
        "positions": [[0.002, 0.002, 0.0005], [0.004, 0.0021, 0.0005]],
        "velocities": [[0.1, -1e-5, 0.0], [0, 0, 0]],
        "damping": "critical",
        "tangential_damping": False,
    },
    "numerics": {"dt": 1.25e-7, "neighbor_search": "sort"},
    "run": {"duration": 1, "seed": 7},
    "output": {"snapshots": False},
}


EVERY_TABLE = scene_with(name="wet", gas={"inlet_velocity": 0.5}, liquid={"surface_tension": 0.01},
                         parallel={"balance": "even"})
# Scene.hash() as it was before issue 16: a case directory is named by it, so a change would make
# every study run its finished cases again. Never update these; see "Scene identity" in scene.py.
PINNED = {
    "thesis-bed": "d680f614b4465bd4",
    "demo-bed": "9ff738742afd2c26",
    "test-bed": "50825bc3b495e67f",
    "explicit": "57b74218f6eb1324",  # ROUND_TRIP: positions, velocities, every kind of value
    "every table": "655fcaf8f740cc6a",  # EVERY_TABLE: [gas], a wet [liquid], [parallel]
}


def pinned_scene(name: str, overrides=None) -> Scene:
    data = {"explicit": ROUND_TRIP, "every table": EVERY_TABLE}.get(name)
    return Scene.from_toml(name, overrides) if data is None else Scene.from_dict(data, overrides)


@pytest.mark.parametrize("name", PINNED)
def test_hashes_never_change(name):
    assert pinned_scene(name).hash() == PINNED[name]


def test_rolling_friction_is_neutral_at_zero():
    """particles.rolling_friction came after the pins: at 0 the hashes stay, at 0.1 they change."""
    assert pinned_scene("thesis-bed", {"particles.rolling_friction": 0.0}).hash() == PINNED["thesis-bed"]
    assert pinned_scene("thesis-bed", {"particles.rolling_friction": 0.1}).hash() != PINNED["thesis-bed"]


def test_conserved_liquid_keys_are_neutral_at_their_off_values():
    """liquid.conserve, liquid.content and liquid.wall_bridges came after the pins (issue 17): given
    at false and 0 the hashes stay, a conserved liquid or wall bridges change them."""
    off = {"liquid.conserve": False, "liquid.content": 0.0, "liquid.wall_bridges": False}
    for name in PINNED:
        assert pinned_scene(name, off).hash() == PINNED[name], name
    on = pinned_scene("every table", {"liquid.conserve": True, "liquid.content": 0.01})
    assert on.hash() != PINNED["every table"]
    assert Scene.from_dict(on.to_dict()).hash() == on.hash()
    assert on.effects == ("dem", "bridges", "conserved_liquid", "gas")
    walls = pinned_scene("every table", {"liquid.wall_bridges": True})
    assert walls.hash() not in (PINNED["every table"], on.hash())
    assert walls.effects == ("dem", "bridges", "wall_bridges", "gas")


@pytest.mark.parametrize("overrides, message", [
    ({"liquid.content": -0.01}, "liquid.content = -0.01: must lie in [0, 0.1]"),
    ({"liquid.content": 0.2, "liquid.conserve": True}, "liquid.content = 0.2: must lie in [0, 0.1]"),
    ({"liquid.conserve": True}, "liquid.conserve = true needs a liquid"),
    ({"liquid.conserve": True, "liquid.surface_tension": 0.0}, "liquid.conserve = true needs a liquid"),
    ({"liquid.content": 0.01, "liquid.surface_tension": 0.07}, "set liquid.conserve = true"),
    ({"liquid.conserve": 1, "liquid.surface_tension": 0.07}, "liquid.conserve = 1: expected true/false"),
])
def test_conserved_liquid_refuses_bad_values(overrides, message):
    with pytest.raises(SceneError, match=re.escape(message)):
        Scene.from_toml("test-bed", overrides)


def test_a_conserved_liquid_without_content_is_warned_about():
    s = Scene.from_toml("test-bed", {"liquid.conserve": True, "liquid.surface_tension": 0.07})
    assert any("no bridge forms" in w for w in s.warnings)
    assert not Scene.from_toml("test-bed", {"liquid.conserve": True, "liquid.content": 0.01,
                                            "liquid.surface_tension": 0.07}).warnings


def test_radius_distribution_is_neutral_when_absent():
    """particles.radius_distribution came after the pins: absent, the hashes stay; given, they change,
    and the resolved scene round-trips through TOML (an inline table) with its hash."""
    assert "radius_distribution" not in pinned_scene("thesis-bed").to_toml()
    thick = {"domain.thickness": 0.003}
    on = pinned_scene("thesis-bed", {**thick, "particles.radius_distribution": {
        "kind": "uniform", "min": 4e-4, "max": 6e-4}})
    assert on.hash() != pinned_scene("thesis-bed", thick).hash()
    assert Scene.from_dict(tomllib.loads(on.to_toml())).hash() == on.hash()


# The shape of an opt-in key to come (every key foreseen here has come, each with its test above): (table,
# key, schema entry, off value, a value that turns it on)
OPT_IN = [
    ("particles", "example_opt_in", (NUMBER, 0.0, non_negative, "an opt-in key to come"), 0.0, 0.5),
]


@pytest.mark.parametrize("table, key, spec, off, on", OPT_IN, ids=[k for _, k, *_ in OPT_IN])
@pytest.mark.parametrize("name", ["thesis-bed", "every table"])
def test_a_neutral_key_keeps_the_hash_until_it_is_turned_on(monkeypatch, name, table, key, spec, off, on):
    monkeypatch.setitem(scene.SCHEMA[table], key, spec)
    assert pinned_scene(name)[table][key] == off
    assert pinned_scene(name).hash() != PINNED[name]  # a new key changes every hash...
    monkeypatch.setitem(scene.NEUTRAL, f"{table}.{key}", off)
    assert pinned_scene(name).hash() == PINNED[name]  # ...unless it is neutral at its off value
    if off is not None:  # (TOML has no null to write the off value with)
        assert pinned_scene(name, {f"{table}.{key}": off}).hash() == PINNED[name]
    turned_on = pinned_scene(name, {f"{table}.{key}": on})
    assert turned_on.hash() != PINNED[name]
    assert Scene.from_dict(turned_on.to_dict()).hash() == turned_on.hash()


def test_neutral_keys_are_schema_keys_at_a_value_the_scene_resolves_to():
    """An off value that resolution would not give back as it is (0 for a number, which reads as
    0.0) would never match, and the key would change every hash."""
    for dotted, off in scene.NEUTRAL.items():
        table, _, key = dotted.partition(".")
        typ, default, check, _ = scene.SCHEMA[table][key]
        if off is None:
            assert default is None, dotted
        else:
            value = check_value(dotted, off, typ, check)
            assert type(value) is type(off) and value == off, dotted


@pytest.mark.parametrize("source", [*builtin_scenes(), "explicit"])
def test_round_trip(tmp_path, source):
    s = Scene.from_dict(ROUND_TRIP) if source == "explicit" else Scene.from_toml(source)
    path = tmp_path / "scene.toml"
    path.write_text(s.to_toml())
    again = Scene.from_toml(path)
    assert again.hash() == s.hash()
    assert again.to_dict() == s.to_dict()
    assert Scene.from_dict(s.to_dict()).hash() == s.hash()  # the dict round-trips too


def test_liquid_table_makes_the_scene_wet():
    dry = Scene.from_toml("test-bed")
    assert dry["liquid"]["surface_tension"] == 0.0
    assert Scene.from_toml("test-bed", {"liquid.viscosity": 1.0}).effects == ("dem",)
    wet = Scene.from_toml("test-bed", {"liquid.surface_tension": 0.07})
    assert wet.effects == ("dem", "bridges")
    assert wet.hash() != dry.hash()
    assert Scene.from_toml("test-bed", {"liquid.surface_tension": 0.07, "particles.count": 0}).effects == ()


@pytest.mark.parametrize(
    "key, value, needle",
    [
        ("surface_tension", -0.1, ">= 0"),
        ("viscosity", 0.0, "> 0"),
        ("bridge_volume", 0.5, "(0, 0.1]"),
        ("contact_angle", 1.6, "pi/2"),
        ("min_separation", -1e-6, "> 0"),
        ("volume", 1e-3, "did you mean 'bridge_volume'"),
    ],
)
def test_bad_liquid_values_are_refused(key, value, needle):
    with pytest.raises(SceneError) as err:
        Scene.from_toml("test-bed", {f"liquid.{key}": value})
    assert f"liquid.{key}" in str(err.value) or "[liquid]" in str(err.value)
    assert needle in str(err.value)


def test_scene_is_read_only():
    s = Scene.from_toml("test-bed")
    with pytest.raises(TypeError):
        s["particles"]["radius"] = 1.0
    assert s["particles"]["radius"] == R


# ----- built-in scenes --------------------------------------------------------------------------


@pytest.mark.parametrize("name", builtin_scenes())
def test_builtin_scenes_load(name):
    s = Scene.from_toml(name)
    assert s.name == name
    assert s.effects == ("dem",)


def test_builtins_include_the_thesis_and_test_beds():
    assert {"thesis-bed", "test-bed"} <= set(builtin_scenes())


def test_thesis_bed_matches_table_4_1():
    s = Scene.from_toml("thesis-bed")
    d, p = s["domain"], s["particles"]
    assert (d["width"], d["height"], d["thickness"]) == (0.030, 0.510, 0.001)  # thesis 4.2
    assert p["count"] == 2000
    # Table 4.1 (PHYSICS.md 2): soda-lime glass; e = 0.9 is PHYSICS.md's stated default.
    assert p["radius"] == 5.0e-4
    assert p["density"] == 2600.0
    assert p["youngs_modulus"] == 66e9
    assert p["poisson_ratio"] == 0.25
    assert p["friction"] == 0.29
    assert p["restitution"] == 0.9
    assert s["numerics"]["stiffness_scale"] == 1.0 and d["gravity"] == 9.81


def test_thesis_bed_lattice_fits_the_box():
    """2000 spheres fit the 30 mm x 510 mm x 1 mm box as one layer, apart, in the mid-plane."""
    s = Scene.from_toml("thesis-bed")
    x = initial_state(s).x
    assert x.shape == (2000, 3)
    assert np.all(x[:, 2] == 0.5e-3)  # exactly planar: every centre at z = T/2
    assert np.all(x[:, :2] >= R) and np.all(x[:, 0] <= 0.030 - R) and np.all(x[:, 1] <= 0.510 - R)
    nearest = cKDTree(x).query(x, k=2)[0][:, 1]
    assert nearest.min() > 2 * R  # the lattice perturbation keeps every pair apart


def test_added_at_is_start_or_gas():
    assert Scene.from_toml("test-bed")["liquid"]["added_at"] == "start"
    assert Scene.from_toml("test-bed", {"liquid.added_at": "gas"})["liquid"]["added_at"] == "gas"
    with pytest.raises(SceneError, match="liquid.added_at = 'pour'"):
        Scene.from_toml("test-bed", {"liquid.added_at": "pour"})


def test_a_wet_scene_with_a_contact_angle_warns_of_the_printed_b():
    # PHYSICS.md 5: the theta^2 term of B may be mistranscribed; only wet scenes with theta > 0
    wet = {"liquid.surface_tension": 0.02}
    assert Scene.from_toml("test-bed", wet).warnings == []
    assert Scene.from_toml("test-bed", {"liquid.contact_angle": 0.5}).warnings == []  # dry
    (warning,) = Scene.from_toml("test-bed", {**wet, "liquid.contact_angle": 0.5}).warnings
    assert "contact_angle = 0.5" in warning and "mistranscribed" in warning
