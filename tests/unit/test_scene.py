"""Tests of the scene-file loader: schema validation, overrides, defaults, messages, TOML output."""

from __future__ import annotations

import types
from pathlib import Path

import pytest

from gpmtree.scene import (
    CORE_SCHEMA,
    REQUIRED,
    Key,
    PerDim,
    Scene,
    SceneError,
    describe,
    load_scene,
    load_text,
    parse_override,
)

PATH = "runs/x.toml"

FULL = """\
[meta]
problem = "sod"
description = "Sod shock tube in 2-d"
reference = "Sod (1978)"

[domain]
dim = 2
box = [2.0, 0.5]
periodic = [false, true]
origin = [-1.0, 0.0]

[particles]
arrangement = "pseudorandom"
n = [128, 32]
jitter = 0.2
seed = 7

[scheme]
name = "gpm"
order = 2

[smoothing]
mode = "neighbours"
h = 0.03
neighbours = 32
tolerance = 0.1
skin = 0.2

[physics]
gamma = 1.4
mhd = false
gravity = "none"
alpha = 0.1
beta = 0.2
epsilon = 0.05

[time]
integrator = "rk2"
cfl = 0.3
cfl_mode = "strict"
t_end = 0.2
max_steps = 1000
dt_fixed = 0.0
rebuild_every = 8

[output]
times = [0.0, 0.1, 0.2]
prefix = "sod"
plots = false

[checkpoint]
every_steps = 100
every_time = 0.05
every_minutes = 30.0
keep = 3

[problem]
rho_left = 1.0
rho_right = 0.125
"""

MINIMAL = """\
[meta]
problem = "sod"
description = "minimal"
reference = "none"

[domain]
dim = 2
box = [1, 1]

[particles]
n = [16, 16]

[smoothing]
h = 0.1

[time]
t_end = 1
"""

SOD_SCHEMA = {
    "rho_left": Key(float, 1.0, "density on the left"),
    "rho_right": Key(float, 0.125, "density on the right", lo=0.0, lo_open=True),
    "x_split": Key(float, REQUIRED, "position of the discontinuity"),
    "b0": Key(("list", float), PerDim(0.0), "initial magnetic field", length="dim"),
}


def sod_only(name: str) -> dict[str, Key]:
    """A problem registry that knows only 'sod'."""
    if name != "sod":
        raise KeyError(name)
    return SOD_SCHEMA


def edit(text: str, old: str, new: str) -> str:
    """``text`` with the single line ``old`` replaced by ``new``."""
    assert text.count(old) == 1, old
    return text.replace(old, new)


def error_of(text: str, overrides=(), problem_schema=None) -> str:
    """The SceneError message of loading ``text`` as runs/x.toml."""
    with pytest.raises(SceneError) as info:
        load_text(text, PATH, overrides, problem_schema)
    message = str(info.value)
    assert "\n" not in message
    return message


# --------------------------------------------------------------------------------------------
# Loading, defaults, round trip
# --------------------------------------------------------------------------------------------


def test_full_scene_values_and_round_trip():
    scene = load_text(FULL, PATH)
    assert scene.path == PATH and scene.text == FULL and scene.overrides == ()
    assert scene["domain"]["box"] == (2.0, 0.5)
    assert scene.get("domain.periodic") == (False, True)
    assert scene.get("particles.n") == (128, 32)
    assert scene.get("physics.mhd") is False
    assert scene.get("problem.rho_right") == 0.125
    again = load_text(scene.to_toml(), "<round trip>")
    assert again.data == scene.data
    assert again.to_toml().splitlines()[1:] == scene.to_toml().splitlines()[1:]


def test_defaults_filled_and_derived_from_dim():
    scene = load_text(MINIMAL, PATH)
    assert scene.get("domain.periodic") == (True, True)
    assert scene.get("domain.origin") == (0.0, 0.0)
    assert scene.get("particles.arrangement") == "lattice"
    assert scene.get("particles.jitter") == 0.25
    assert scene.get("scheme.name") == "gpm" and scene.get("scheme.order") == 1
    assert scene.get("smoothing.neighbours") is None
    assert scene.get("physics.gamma") == pytest.approx(5 / 3)
    assert scene.get("time.integrator") == "kdk" and scene.get("time.max_steps") == 0
    assert scene.get("output.times") == () and scene.get("output.plots") is True
    assert dict(scene["problem"]) == {}
    assert set(scene.data) == {*CORE_SCHEMA, "problem"}
    three = load_text(edit(edit(edit(MINIMAL, "dim = 2", "dim = 3"), "box = [1, 1]",
                                "box = [1, 1, 2]"), "n = [16, 16]", "n = [4, 4, 8]"), PATH)
    assert three.get("domain.periodic") == (True, True, True)


def test_int_is_converted_to_float():
    scene = load_text(MINIMAL, PATH)
    assert scene.get("time.t_end") == 1.0 and isinstance(scene.get("time.t_end"), float)
    assert all(isinstance(x, float) for x in scene.get("domain.box"))


def test_minimal_round_trip_with_none_values():
    scene = load_text(MINIMAL, PATH)
    text = scene.to_toml()
    assert "neighbours =" not in text
    assert load_text(text).data == scene.data


def test_scene_is_read_only():
    scene = load_text(MINIMAL, PATH)
    assert isinstance(scene.data, types.MappingProxyType)
    with pytest.raises(TypeError):
        scene["time"]["cfl"] = 0.5  # type: ignore[index]
    with pytest.raises(AttributeError):
        scene.path = "other"  # type: ignore[misc]
    with pytest.raises(KeyError, match="did you mean 'time'"):
        scene["tme"]
    with pytest.raises(KeyError):
        scene.get("time.nope")
    assert scene.to_dict()["domain"]["box"] == [1.0, 1.0]


def test_load_scene_from_file(tmp_path: Path):
    path = tmp_path / "x.toml"
    path.write_text(FULL, encoding="utf-8")
    scene = load_scene(path, ["time.cfl=0.5"])
    assert isinstance(scene, Scene)
    assert scene.path == str(path) and scene.text == FULL
    assert scene.get("time.cfl") == 0.5 and scene.overrides == ("time.cfl=0.5",)


def test_missing_file_and_bad_toml(tmp_path: Path):
    missing = tmp_path / "none.toml"
    with pytest.raises(SceneError, match=r"none\.toml: no such file"):
        load_scene(missing)
    bad = tmp_path / "bad.toml"
    bad.write_text("[time\ncfl = 1\n", encoding="utf-8")
    with pytest.raises(SceneError) as info:
        load_scene(bad)
    assert str(info.value).startswith(f"{bad}: cannot parse TOML: ")
    assert "\n" not in str(info.value)


# --------------------------------------------------------------------------------------------
# Error messages
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("old", "new", "expected"), [
    pytest.param("cfl = 0.3", "cfll = 0.3",
                 "runs/x.toml: unknown key 'time.cfll' (did you mean 'time.cfl'?)", id="typo-key"),
    pytest.param("[time]", "[tme]",
                 "runs/x.toml: unknown section 'tme' (did you mean 'time'?)", id="typo-section"),
    pytest.param("gamma = 1.4", "gama = 1.4",
                 "runs/x.toml: unknown key 'physics.gama' (did you mean 'physics.gamma'?)",
                 id="typo-key-2"),
    pytest.param("max_steps = 1000", "gamma = 1.4",
                 "runs/x.toml: unknown key 'time.gamma' (did you mean 'physics.gamma'?)",
                 id="key-in-wrong-section"),
    pytest.param("cfl = 0.3", "cfl = -1.0",
                 "runs/x.toml: time.cfl = -1.0 is out of range (must be > 0 and <= 1)",
                 id="range"),
    pytest.param("jitter = 0.2", "jitter = 0.7",
                 "runs/x.toml: particles.jitter = 0.7 is out of range (must be >= 0 and <= 0.5)",
                 id="range-closed"),
    pytest.param('name = "gpm"', 'name = "spx"',
                 "runs/x.toml: scheme.name = 'spx' is not one of 'gpm', 'sph'", id="choices"),
    pytest.param("dim = 2", "dim = 4",
                 "runs/x.toml: domain.dim = 4 is not one of 1, 2, 3", id="int-choices"),
    pytest.param("box = [2.0, 0.5]", "box = [1.0]",
                 "runs/x.toml: domain.box must be a list of 2 floats (domain.dim = 2), got [1.0]",
                 id="list-length"),
    pytest.param("box = [2.0, 0.5]", "box = 2.0",
                 "runs/x.toml: domain.box must be a list of 2 floats (domain.dim = 2), got 2.0",
                 id="list-scalar"),
    pytest.param("box = [2.0, 0.5]", "box = [2.0, -0.5]",
                 "runs/x.toml: domain.box[1] = -0.5 is out of range (must be > 0)",
                 id="list-entry-range"),
    pytest.param("n = [128, 32]", "n = [128, 32.0]",
                 "runs/x.toml: particles.n must be a list of 2 integers (domain.dim = 2), "
                 "got [128, 32.0]", id="list-entry-type"),
    pytest.param("cfl = 0.3", 'cfl = "0.3"',
                 "runs/x.toml: time.cfl must be a float, got '0.3'", id="string-for-float"),
    pytest.param("cfl = 0.3", "cfl = true",
                 "runs/x.toml: time.cfl must be a float, got true", id="bool-for-float"),
    pytest.param("seed = 7", "seed = true",
                 "runs/x.toml: particles.seed must be an integer, got true", id="bool-for-int"),
    pytest.param("seed = 7", "seed = 7.0",
                 "runs/x.toml: particles.seed must be an integer, got 7.0", id="float-for-int"),
    pytest.param("mhd = false", "mhd = 1",
                 "runs/x.toml: physics.mhd must be a boolean (true or false), got 1",
                 id="int-for-bool"),
    pytest.param("cfl = 0.3", "cfl = nan",
                 "runs/x.toml: time.cfl = nan is not a finite number", id="nan"),
    pytest.param("t_end = 0.2\n", "\n",
                 "runs/x.toml: missing required key 'time.t_end'", id="missing-required"),
    pytest.param("[meta]", "cfl = 1\n[meta]",
                 "runs/x.toml: top-level key 'cfl' = 1 must be inside a [section] table "
                 "(did you mean 'time.cfl'?)", id="top-level-key"),
])
def test_error_messages(old: str, new: str, expected: str):
    message = error_of(edit(FULL, old, new))
    assert message.startswith(expected)


def test_missing_section_reports_its_required_key():
    text = FULL.split("[time]")[0] + "[output]\n"
    assert error_of(text).startswith("runs/x.toml: missing required key 'time.t_end'")


def test_suggestion_for_misspelt_choice():
    message = error_of(edit(FULL, 'integrator = "rk2"', 'integrator = "kdkk"'))
    assert "time.integrator = 'kdkk'" in message and "did you mean 'kdk'" in message


# --------------------------------------------------------------------------------------------
# Cross-field checks
# --------------------------------------------------------------------------------------------


def test_list_length_follows_dim():
    text = edit(edit(FULL, "dim = 2", "dim = 3"), "box = [2.0, 0.5]", "box = [2.0, 0.5, 1.0]")
    message = error_of(text)
    assert message.startswith("runs/x.toml: domain.periodic must be a list of 3 booleans "
                              "(domain.dim = 3), got [false, true]")


def test_output_times_sorted_and_within_t_end():
    unsorted = error_of(edit(FULL, "times = [0.0, 0.1, 0.2]", "times = [0.1, 0.0]"))
    assert unsorted.startswith("runs/x.toml: output.times = [0.1, 0.0] must be strictly increasing")
    late = error_of(edit(FULL, "times = [0.0, 0.1, 0.2]", "times = [0.1, 0.3]"))
    assert late.startswith("runs/x.toml: output.times = [0.1, 0.3] has 0.3 after time.t_end = 0.2")
    negative = error_of(edit(FULL, "times = [0.0, 0.1, 0.2]", "times = [-0.1, 0.1]"))
    assert negative.startswith("runs/x.toml: output.times[0] = -0.1 is out of range (must be >= 0)")


def test_smoothing_mode_needs_its_parameter():
    fixed = error_of(edit(edit(FULL, 'mode = "neighbours"', 'mode = "fixed"'), "h = 0.03\n", ""))
    assert fixed.startswith("runs/x.toml: smoothing.mode = 'fixed' requires smoothing.h")
    neighbours = error_of(edit(FULL, "neighbours = 32\n", ""))
    assert neighbours.startswith("runs/x.toml: smoothing.mode = 'neighbours' requires "
                                 "smoothing.neighbours")


def test_scheme_order_only_for_gpm():
    message = error_of(edit(FULL, 'name = "gpm"', 'name = "sph"'))
    assert message.startswith("runs/x.toml: scheme.order = 2 is only meaningful with "
                              "scheme.name = 'gpm'")
    sph = load_text(edit(edit(FULL, 'name = "gpm"', 'name = "sph"'), "order = 2\n", ""), PATH)
    assert sph.get("scheme.order") == 1


@pytest.mark.parametrize(("key", "value", "wrong"), [("form", "conservative", "adjoint"),
                                                     ("weight", "gaussian_c0", "cubic")])
def test_scheme_form_and_weight_only_for_gpm(key, value, wrong):
    sph = edit(edit(FULL, 'name = "gpm"', 'name = "sph"'), "order = 2\n", "")
    message = error_of(edit(sph, 'name = "sph"', f'name = "sph"\n{key} = "{value}"'))
    assert message.startswith(f"runs/x.toml: scheme.{key} = '{value}' is only meaningful with "
                              "scheme.name = 'gpm'")
    assert load_text(FULL, PATH, [f"scheme.{key}={value}"]).get(f"scheme.{key}") == value
    bad = error_of(edit(FULL, 'name = "gpm"', f'name = "gpm"\n{key} = "{wrong}"'))
    assert bad.startswith(f"runs/x.toml: scheme.{key} = '{wrong}'") and f"'{value}'" in bad


def test_viscosity_switch_each_for_its_form():
    assert load_text(FULL, PATH, ["physics.viscosity_switch=balsara"]).get("physics.viscosity_switch") == "balsara"
    ok = load_text(FULL, PATH, ["physics.viscosity_switch=reconstruct", "scheme.form=conservative"])
    assert ok.get("physics.viscosity_switch") == "reconstruct"
    message = error_of(FULL, ["physics.viscosity_switch=reconstruct"])
    assert message.endswith("physics.viscosity_switch = 'reconstruct' is only implemented for the GPM "
                            "conservative form")
    message = error_of(FULL, ["physics.viscosity_switch=balsara", "scheme.form=conservative"])
    assert message.endswith("physics.viscosity_switch = 'balsara' is only implemented for the GPM gradient form")


def test_fit_damping_only_for_the_gradient_form_and_a_stable_step():
    assert load_text(FULL, PATH, ["scheme.fit_damping=2"]).get("scheme.fit_damping") == 2.0
    message = error_of(FULL, ["scheme.fit_damping=2", "scheme.form=conservative"])
    assert message.endswith("scheme.fit_damping = 2.0 is only implemented for the GPM gradient form")
    # explicit damping: g dt <= fit_damping * cfl must stay <= 1
    message = error_of(FULL, ["scheme.fit_damping=20", "time.cfl=0.1"])
    assert "scheme.fit_damping * time.cfl = 2.0 must be <= 1" in message
    assert error_of(FULL, ["scheme.fit_damping=-1"]).startswith("--set scheme.fit_damping=-1")


# --------------------------------------------------------------------------------------------
# Overrides
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("item", "expected"), [
    ("time.cfl=0.1", ("time", "cfl", 0.1)),
    ("scheme.name=sph", ("scheme", "name", "sph")),
    ("scheme.name='sph'", ("scheme", "name", "sph")),
    ("domain.box=[1,0.5]", ("domain", "box", [1, 0.5])),
    ("physics.mhd=true", ("physics", "mhd", True)),
    (" time.t_end = 2 ", ("time", "t_end", 2)),
    ("output.prefix=a b", ("output", "prefix", "a b")),
])
def test_parse_override(item: str, expected: tuple):
    assert parse_override(item) == expected


@pytest.mark.parametrize("item", ["cfl=1", "time.cfl", "a.b.c=1", "=1", ".cfl=1"])
def test_parse_override_rejects_malformed(item: str):
    with pytest.raises(SceneError, match="expected section.key=value"):
        parse_override(item)
    assert str(pytest.raises(SceneError, parse_override, item).value).startswith(f"--set {item}:")


def test_overrides_change_values():
    scene = load_text(FULL, PATH, ["time.cfl=0.5", "scheme.name=sph", "scheme.order=1",
                                   "domain.box=[1, 2]", "time.t_end=1"])
    assert scene.get("time.cfl") == 0.5
    assert scene.get("scheme.name") == "sph"
    assert scene.get("domain.box") == (1.0, 2.0)
    assert scene.get("time.t_end") == 1.0 and isinstance(scene.get("time.t_end"), float)
    assert scene.overrides[0] == "time.cfl=0.5"
    assert load_text(scene.to_toml()).data == scene.data


def test_override_adds_a_missing_key_and_section():
    scene = load_text(MINIMAL, PATH, ["physics.gamma=1.4", "output.times=[0.5]"])
    assert scene.get("physics.gamma") == 1.4 and scene.get("output.times") == (0.5,)


@pytest.mark.parametrize(("item", "expected"), [
    ("time.cfl=abc", "--set time.cfl=abc: time.cfl must be a float, got 'abc'"),
    ("time.cfl=2", "--set time.cfl=2: time.cfl = 2 is out of range (must be > 0 and <= 1)"),
    ("time.cfll=0.2", "--set time.cfll=0.2: unknown key 'time.cfll' (did you mean 'time.cfl'?)"),
    ("tiem.cfl=0.2", "--set tiem.cfl=0.2: unknown section 'tiem' (did you mean 'time'?)"),
    ("particles.seed=true", "--set particles.seed=true: particles.seed must be an integer, "
                            "got true"),
    ("cfl=1", "--set cfl=1: expected section.key=value"),
])
def test_override_errors(item: str, expected: str):
    assert error_of(FULL, [item]).startswith(expected)


def test_override_of_dim_checks_list_lengths():
    message = error_of(FULL, ["domain.dim=3"])
    assert message.startswith("runs/x.toml: domain.box must be a list of 3 floats "
                              "(domain.dim = 3 from --set domain.dim=3), got [2.0, 0.5]")


def test_overrides_must_be_a_sequence_of_strings():
    with pytest.raises(TypeError):
        load_text(FULL, PATH, "time.cfl=0.5")  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# describe()
# --------------------------------------------------------------------------------------------


def test_describe_ignores_other_sections(tmp_path: Path):
    path = tmp_path / "broken.toml"
    path.write_text('[meta]\ndescription = """Sod shock\n  tube"""\n\n[time]\ncfl = -3\n'
                    "[nonsense]\nx = 1\n", encoding="utf-8")
    assert describe(path) == "Sod shock tube"
    with pytest.raises(SceneError):
        load_scene(path)


def test_describe_without_description(tmp_path: Path):
    path = tmp_path / "nodesc.toml"
    path.write_text('[meta]\nproblem = "sod"\n', encoding="utf-8")
    with pytest.raises(SceneError, match=r"nodesc\.toml: missing required key 'meta.description'"):
        describe(path)
    with pytest.raises(SceneError, match="no such file"):
        describe(tmp_path / "none.toml")


# --------------------------------------------------------------------------------------------
# The [problem] section
# --------------------------------------------------------------------------------------------


PROBLEM_TEXT = FULL + "x_split = 0.5\n"


def test_problem_schema_validates_and_fills_defaults():
    scene = load_text(PROBLEM_TEXT, PATH, problem_schema=sod_only)
    assert dict(scene["problem"]) == {"rho_left": 1.0, "rho_right": 0.125, "x_split": 0.5,
                                      "b0": (0.0, 0.0)}
    assert list(scene["problem"]) == list(SOD_SCHEMA)
    again = load_text(scene.to_toml(), problem_schema=sod_only)
    assert again.data == scene.data


def test_problem_schema_errors():
    typo = error_of(edit(PROBLEM_TEXT, "rho_right = 0.125", "rho_rigth = 0.125"),
                    problem_schema=sod_only)
    assert typo == ("runs/x.toml: unknown key 'problem.rho_rigth' "
                    "(did you mean 'problem.rho_right'?)")
    missing = error_of(FULL, problem_schema=sod_only)
    assert missing.startswith("runs/x.toml: missing required key 'problem.x_split'")
    bad = error_of(PROBLEM_TEXT, ["problem.rho_right=0"], problem_schema=sod_only)
    assert bad.startswith("--set problem.rho_right=0: problem.rho_right = 0 is out of range")
    length = error_of(PROBLEM_TEXT + "b0 = [1.0]\n", problem_schema=sod_only)
    assert "problem.b0 must be a list of 2 floats (domain.dim = 2), got [1.0]" in length


def test_unknown_problem():
    text = edit(PROBLEM_TEXT, 'problem = "sod"', 'problem = "foo"')
    from_keyerror = error_of(text, problem_schema=sod_only)
    assert from_keyerror.startswith("runs/x.toml: meta.problem = 'foo' is not a known problem")
    from_mapping = error_of(text, problem_schema={"sod": SOD_SCHEMA, "sedov": {}})
    assert from_mapping == ("runs/x.toml: meta.problem = 'foo' is not a known problem "
                            "(known: sedov, sod)")

    def raising(name: str) -> dict[str, Key]:
        raise SceneError(f"meta.problem = {name!r} is not a known problem (known: sod)")

    assert error_of(text, problem_schema=raising) == (
        "runs/x.toml: meta.problem = 'foo' is not a known problem (known: sod)")
    via_override = error_of(PROBLEM_TEXT, ["meta.problem=foo"], problem_schema=sod_only)
    assert via_override.startswith("--set meta.problem=foo: meta.problem = 'foo'")


def test_problem_pass_through_without_schema():
    text = FULL + 'label = "a \\"quoted\\" name"\n[problem.nested]\nb = [1, 2]\na = { c = true }\n'
    scene = load_text(text, PATH, ["problem.extra=3"])
    assert scene.get("problem.extra") == 3
    assert scene["problem"]["nested"]["b"] == (1, 2)
    assert load_text(scene.to_toml()).data == scene.data


# --------------------------------------------------------------------------------------------
# Key declarations
# --------------------------------------------------------------------------------------------


def test_key_declarations_are_checked():
    with pytest.raises(TypeError):
        Key(list, None, "bad type")
    with pytest.raises(TypeError):
        Key(float, None, "length on a scalar", length=2)
    with pytest.raises(TypeError):
        Key(str, None, "bounds on a string", lo=0)
    assert all(key.doc for keys in CORE_SCHEMA.values() for key in keys.values())
    assert Key(float, 0.1, "x", lo=0.0, hi=1.0, lo_open=True).range_text() == "> 0 and <= 1"


# --------------------------------------------------------------------------------------------
# Checkpoint section, unavailable physics, output prefix (issue 10, part 6)
# --------------------------------------------------------------------------------------------


def test_checkpoint_section_values_and_defaults():
    scene = load_text(FULL, PATH)
    assert dict(scene["checkpoint"]) == {"every_steps": 100, "every_time": 0.05, "every_minutes": 30.0,
                                         "keep": 3}
    assert dict(load_text(MINIMAL, PATH)["checkpoint"]) == {"every_steps": 0, "every_time": 0.0,
                                                            "every_minutes": 0.0, "keep": 2}
    assert isinstance(load_text(MINIMAL, PATH, ["checkpoint.every_time=1"]).get("checkpoint.every_time"), float)


@pytest.mark.parametrize(("item", "expected"), [
    ("checkpoint.every_steps=-1", "checkpoint.every_steps = -1 is out of range (must be >= 0)"),
    ("checkpoint.every_steps=1.5", "checkpoint.every_steps must be an integer, got 1.5"),
    ("checkpoint.every_time=-0.1", "checkpoint.every_time = -0.1 is out of range (must be >= 0)"),
    ("checkpoint.every_time=nan", "checkpoint.every_time = nan is not a finite number"),
    ("checkpoint.every_minutes=inf", "checkpoint.every_minutes = inf is not a finite number"),
    ("checkpoint.keep=0", "checkpoint.keep = 0 is out of range (must be >= 1)"),
    ("checkpoint.evry_steps=3", "unknown key 'checkpoint.evry_steps' (did you mean 'checkpoint.every_steps'?)"),
])
def test_checkpoint_errors(item: str, expected: str):
    assert error_of(MINIMAL, [item]) == f"--set {item}: {expected}"


def test_every_gravity_model_the_schema_names_is_registered():
    # scene.UNAVAILABLE refuses the models gpmtree.physics has not registered: none left
    from gpmtree.physics import PHYSICS
    from gpmtree.scene import CORE_SCHEMA, UNAVAILABLE

    assert set(CORE_SCHEMA["physics"]["gravity"].choices) == set(PHYSICS["gravity"])
    assert UNAVAILABLE["physics.gravity"][0] == ()


def test_mhd_is_available_and_owns_its_section():
    scene = load_text(MINIMAL, PATH, ["physics.mhd=true"])
    assert scene.get("physics.mhd") is True and scene.get("mhd.tensile_correction") == "none"


@pytest.mark.parametrize(("items", "expected"), [
    (["mhd.tensile_correction=borve"],
     "--set mhd.tensile_correction=borve: mhd.tensile_correction has no effect with physics.mhd = false"),
    (["physics.mhd=true", "mhd.tensile_correction=borve"],
     "--set mhd.tensile_correction=borve: mhd.tensile_correction = 'borve' is only meaningful with "
     "scheme.name = 'sph'"),
    (["physics.mhd=true", "mhd.tensile_corection=borve"],
     "--set mhd.tensile_corection=borve: unknown key 'mhd.tensile_corection' (did you mean "
     "'mhd.tensile_correction'?)"),
])
def test_physics_section_keys_must_act(items, expected):
    assert error_of(MINIMAL, items).startswith(expected)


@pytest.mark.parametrize("prefix", ["../x", "/tmp/x", "sub/x", "a.b", "..", "", "a b", "x\\y"])
def test_output_prefix_must_be_a_plain_stem(prefix: str):
    text = MINIMAL + f"\n[output]\nprefix = '{prefix}'\n"     # a literal string: no escapes
    message = error_of(text)
    assert message.startswith("runs/x.toml: output.prefix = ") and "plain file-name stem" in message


@pytest.mark.parametrize("prefix", ["snap", "wave_2d", "run-3", "A1"])
def test_output_prefix_plain_stems_pass(prefix: str):
    assert load_text(MINIMAL + f'\n[output]\nprefix = "{prefix}"\n', PATH).get("output.prefix") == prefix


def test_scene_error_is_an_input_error_with_exit_status_2():
    from gpmtree.errors import GpmtreeError, InputError

    assert issubclass(SceneError, InputError) and issubclass(SceneError, ValueError)
    assert issubclass(SceneError, GpmtreeError) and SceneError("x").exit_status == 2


@pytest.mark.parametrize("key", sorted(f"{s}.{k}" for s, keys in CORE_SCHEMA.items() for k, key in keys.items()
                                       if key.elem is float))
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_every_float_key_refuses_nan_and_inf(key: str, value: str):
    """TOML allows nan and inf: every float key (and every entry of a float list) refuses them."""
    section, name = key.split(".")
    raw = f"[{value}]" if CORE_SCHEMA[section][name].is_list and CORE_SCHEMA[section][name].length is None \
        else (f"[{value}, 1.0]" if CORE_SCHEMA[section][name].is_list else value)
    message = error_of(MINIMAL, [f"{key}={raw}"])
    assert "is not a finite number" in message and key in message
