"""Tests of mmctl.scenario: loading, validation, overrides, canonical TOML, bundled scenarios."""

from __future__ import annotations

import dataclasses
import math
import textwrap
import tomllib

import pytest

from mmctl.errors import MmctlInputError
from mmctl.scenario import (
    ControllerSection,
    EstimatorSection,
    GainsSection,
    PathSection,
    RobotSection,
    Scenario,
    SensorSection,
    SimSection,
    TimingSection,
    bundled_scenario_path,
    bundled_scenarios,
    load_scenario,
    parse_scenario,
    scenario_hash,
    scenario_to_toml,
)

BUNDLED = bundled_scenarios()
#: Chapter 4's bundled scenarios (adaptive controllers).
CHAPTER_4 = ("fig-4.2-unknown-circle", "fig-4.2-unknown-circle-algebraic", "fig-4.6-unknown-ellipse")

# A minimal valid scenario; malformed variants below replace one of its lines.
BASE = textwrap.dedent(
    """\
    name = "base"

    [robot]
    l1 = 1.0
    mb = 5.0

    [path]
    kind = "circle"
    radius = 1.9

    [controller]
    kind = "pf1"

    [timing]
    kind = "velocity"
    eta2_ref = 1.0

    [initial]
    q = [0.0, 0.7853981633974483, 1.0, 3.0, 0.0]

    [sim]
    t_final = 20.0
    rtol = 1e-9
    """
)


def write(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def same_up_to_source(a: Scenario, b: Scenario) -> bool:
    return dataclasses.replace(a, source="") == dataclasses.replace(b, source="")


# --------------------------------------------------------------------------- bundled


def test_bundled_list_is_sorted_and_complete():
    assert BUNDLED == sorted(BUNDLED)
    expected = {"fig-3.2-known-circle", "fig-3.4-known-ellipse-pf1", "fig-3.7-ellipse-pf2"}
    expected |= set(CHAPTER_4)
    for i in range(1, 6):
        for ctrl in ("pf1-thesis-3.30", "pf1-exact", "pf2"):
            expected.add(f"table-3.1-ic{i}-{ctrl}")
    # other engineers add scenarios concurrently (e.g. Example 3.1.1): require ours, allow theirs
    assert expected <= set(BUNDLED)


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_loads_and_round_trips(name):
    s = load_scenario(name)
    assert s.name == name  # the name inside the file is its stem
    assert s.notes.strip(), "every bundled scenario explains its choices"
    text = scenario_to_toml(s)
    again = parse_scenario(tomllib.loads(text))
    assert same_up_to_source(again, s)
    assert scenario_to_toml(again) == text
    assert scenario_hash(again) == scenario_hash(s)
    # By path gives the same scenario as by name.
    assert same_up_to_source(load_scenario(bundled_scenario_path(name)), s)


def test_bundled_unknown_name():
    with pytest.raises(MmctlInputError, match="no bundled scenario") as info:
        bundled_scenario_path("nope")
    assert info.value.field == "scenario"
    with pytest.raises(MmctlInputError, match="fig-3.2-known-circle") as info:
        load_scenario("nope")
    assert info.value.field == "scenario"


def test_fig_3_2_as_printed():
    s = load_scenario("fig-3.2-known-circle")
    assert s.path == PathSection(kind="circle", radius=1.9, center=(0.0, 0.0))
    assert s.controller == ControllerSection(kind="pf1", variant="exact", level="implicit")
    assert s.timing == TimingSection(kind="position", S=((0.0, 1.0), (0.0, 0.0)), Q=(1.0, 0.0), w0=(0.0, 1.0))
    assert s.gains == GainsSection(F_t=(-25.0, -10.0), F_k=(-12.0, -7.0), F_zeta=(-9.0, -6.0))
    assert s.initial.q == (0.0, math.pi / 4, 1.0, 3.0, 0.0)
    assert s.initial.v == (0.0,) * 4
    assert s.sim.t_final == 20.0
    assert s.robot == s.controller_robot == RobotSection()


def test_ellipse_scenarios_as_printed():
    pf1 = load_scenario("fig-3.4-known-ellipse-pf1")
    pf2 = load_scenario("fig-3.7-ellipse-pf2")
    ellipse = PathSection(kind="ellipse", a=2.0, b=1.0, center=(1.0, 1.0), angle=0.0)
    assert pf1.path == pf2.path == ellipse
    assert pf1.controller == ControllerSection(kind="pf1", variant="exact", level="implicit")
    assert pf2.controller == ControllerSection(kind="pf2")
    # ERRATA 9: Sec. 3.3.2's 4-entry q(0) is filled from Sec. 3.4.1's.
    assert pf1.initial.q == pf2.initial.q == (0.0, math.pi / 4, 2.0, 2.0, 0.0)
    assert "ERRATA 9" in pf1.notes
    for s in (pf1, pf2):
        assert s.timing == TimingSection(kind="velocity", S=((0.0,),), Q=(1.0,), w0=(1.0,))
        assert s.gains == GainsSection(F_t=(-25.0, -10.0), F_k=(-28.0,), F_zeta=(-9.0, -6.0))


# Table 3.1 (Sec. 3.4.2): where ERRATA puts the end effector.  Ellipse (3.40): centre (1, 1),
# a = 2, b = 1; vertices with their outward normals.
_VERTEX = {"bottom": ((1.0, 0.0), (0.0, -1.0)), "top": ((1.0, 2.0), (0.0, 1.0)),
           "right": ((3.0, 1.0), (1.0, 0.0)), "left": ((-1.0, 1.0), (-1.0, 0.0))}
TABLE_3_1 = {  # row: (vertex, distance outside it, thesis PF1, thesis PF2)
    1: ("bottom", 0.1, "0.6825", "0.6745"),
    2: ("top", 0.1, "0.6822", "0.6747"),
    3: ("right", 0.1, "0.6221", "0.6945"),
    4: ("left", 0.1, "0.6228", "0.6946"),
    5: ("top", 1.0, "7.5958", "6.9519"),
}


def end_effector(q, robot):
    theta1, theta2, xb, yb, _ = q
    return (xb + robot.l1 * math.cos(theta1) + robot.l2 * math.cos(theta1 + theta2),
            yb + robot.l1 * math.sin(theta1) + robot.l2 * math.sin(theta1 + theta2))


@pytest.mark.parametrize("row", sorted(TABLE_3_1))
def test_table_3_1_initial_conditions(row):
    vertex, offset, e_pf1, e_pf2 = TABLE_3_1[row]
    (vx, vy), (nx, ny) = _VERTEX[vertex]
    scenarios = {c: load_scenario(f"table-3.1-ic{row}-{c}") for c in ("pf1-thesis-3.30", "pf1-exact", "pf2")}
    for ctrl, s in scenarios.items():
        assert s.robot.l1 + s.robot.l2 == 2.0
        hx, hy = end_effector(s.initial.q, s.robot)
        assert hx == pytest.approx(vx + offset * nx, abs=1e-12)
        assert hy == pytest.approx(vy + offset * ny, abs=1e-12)
        assert s.initial.v == (0.0,) * 4
        assert s.path == PathSection(kind="ellipse", a=2.0, b=1.0, center=(1.0, 1.0), angle=0.0)
        assert s.gains == GainsSection(F_t=(-25.0, -10.0), F_k=(-28.0,), F_zeta=(-9.0, -6.0))
        assert s.timing.kind == "velocity" and s.timing.w0 == (1.0,)
        assert s.sim.t_final == 20.0
        assert f"Table 3.1 row {row}" in s.description
        assert f"e_PF = {e_pf2 if ctrl == 'pf2' else e_pf1}" in s.description
    assert scenarios["pf1-thesis-3.30"].controller.variant == "thesis-3.30"
    assert scenarios["pf1-exact"].controller.variant == "exact"
    assert scenarios["pf2"].controller.kind == "pf2"
    assert len({s.initial.q for s in scenarios.values()}) == 1


# --------------------------------------------------------------------------- defaults


def test_defaults_filled(tmp_path):
    s = load_scenario(write(tmp_path, BASE))
    assert s.robot == RobotSection() and s.controller_robot == s.robot
    assert s.path.center == (0.0, 0.0) and s.path.a is None and s.path.waypoints is None
    assert s.controller == ControllerSection(kind="pf1", variant="exact", level="implicit")
    assert s.gains == GainsSection(F_t=(-25.0, -10.0), F_k=(-28.0,), F_zeta=(-9.0, -6.0), allow_unstable=False)
    assert s.sim == SimSection()
    assert s.sim.max_step == math.inf and s.sim.method == "DOP853"
    assert s.description == "" and s.notes == ""


def test_timing_default_and_shorthand():
    raw = tomllib.loads(BASE)
    del raw["timing"]
    s = parse_scenario(raw)
    assert s.timing == TimingSection(kind="velocity", S=((0.0,),), Q=(1.0,), w0=(1.0,))
    raw["timing"] = {"kind": "velocity", "eta2_ref": 0.5}
    assert parse_scenario(raw).timing == TimingSection(kind="velocity", S=((0.0,),), Q=(1.0,), w0=(0.5,))
    raw["timing"] = {"eta2_ref": 0.5}  # kind defaults to velocity
    assert parse_scenario(raw).timing.w0 == (0.5,)
    raw["timing"] = {"kind": "position", "S": [[0, 1], [0, 0]], "Q": [1, 0], "w0": [0, 1]}
    s = parse_scenario(raw)
    assert s.gains.F_k == (-12.0, -7.0)  # the position default
    assert all(isinstance(x, float) for row in s.timing.S for x in row)


def test_gain_forms():
    raw = tomllib.loads(BASE)
    raw["gains"] = {"F_k": -30, "F_zeta": [[-9, 0, -6, 0], [0, -9, 0, -6]], "allow_unstable": True}
    g = parse_scenario(raw).gains
    assert g.F_k == (-30.0,)
    assert g.F_zeta == ((-9.0, 0.0, -6.0, 0.0), (0.0, -9.0, 0.0, -6.0))
    assert g.allow_unstable is True
    raw["gains"] = {"F_t": [25, 10]}  # unsigned, unstable: not this module's business
    assert parse_scenario(raw).gains.F_t == (25.0, 10.0)


def test_controller_level_default_by_path_kind():
    raw = tomllib.loads(BASE)
    raw["path"] = {"kind": "fourier", "x_cos": [1, 2], "x_sin": [0, 0], "y_cos": [1, 0], "y_sin": [0, 1]}
    s = parse_scenario(raw)
    assert s.controller.level == "distance"
    assert s.path.x_cos == (1.0, 2.0) and s.path.radius is None and s.path.center is None
    raw["path"] = {"kind": "ellipse", "a": 2, "b": 1, "angle": 0.3}
    s = parse_scenario(raw)
    assert s.controller.level == "implicit"
    assert s.path == PathSection(kind="ellipse", a=2.0, b=1.0, center=(0.0, 0.0), angle=0.3)


def test_spline_waypoints_and_file(tmp_path):
    raw = tomllib.loads(BASE)
    raw["path"] = {"kind": "spline", "waypoints": [[0, 0], [1, 0], [1, 1], [0, 1]]}
    s = parse_scenario(raw)
    assert s.path.waypoints == ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)) and s.path.file is None
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "curve.csv").write_text("x,y\n0,0\n1,0\n1,1\n0,1\n")
    text = BASE.replace('kind = "circle"\nradius = 1.9', 'kind = "spline"\nfile = "data/curve.csv"')
    s = load_scenario(write(tmp_path, text))
    assert s.path.file == str((tmp_path / "data" / "curve.csv").resolve())
    assert s.controller.level == "distance"
    # The canonical file stores the resolved path, so it round-trips from anywhere.
    assert same_up_to_source(parse_scenario(tomllib.loads(scenario_to_toml(s))), s)


@pytest.mark.parametrize(
    "content, match",
    [("a,b\n0,0\n1,0\n1,1\n0,1\n", "header"), ("x,y\n0,0\n1,0\n1,1\n", "at least 4"), ("x,y\n0,0\n1,x\n1,1\n0,1\n", "row 3")],
)
def test_spline_file_contents_checked(tmp_path, content, match):
    (tmp_path / "curve.csv").write_text(content)
    text = BASE.replace('kind = "circle"\nradius = 1.9', 'kind = "spline"\nfile = "curve.csv"')
    with pytest.raises(MmctlInputError, match=match) as info:
        load_scenario(write(tmp_path, text))
    assert info.value.field == "path.file"


def test_name_defaults_to_file_stem(tmp_path):
    s = load_scenario(write(tmp_path, BASE.replace('name = "base"\n', ""), "my-run.toml"))
    assert s.name == "my-run"
    with pytest.raises(MmctlInputError) as info:
        parse_scenario({k: v for k, v in tomllib.loads(BASE).items() if k != "name"})
    assert info.value.field == "name"


# --------------------------------------------------------------------------- malformed

# (edit or list of edits (replace this text of BASE, by this text; None: append at the end,
# "^": prepend), expected field, message fragment)
MALFORMED = [
    ("malformed TOML", ("radius = 1.9", "radius = = 1.9"), "case.toml", "line 9"),
    ("unknown top-level key", ("^", 'colour = "red"'), "colour", "allowed: name, description"),
    ("unknown key in [robot]", ("mb = 5.0", "l3 = 1.0"), "robot.l3", r"\[robot\] \(allowed: l1, l2, mb"),
    ("negative l1", ("l1 = 1.0", "l1 = -1.0"), "robot.l1", "> 0"),
    ("zero mass", ("mb = 5.0", "mb = 0"), "robot.mb", "> 0"),
    ("NaN in q", ("q = [0.0, 0.7853981633974483", "q = [nan, 0.7853981633974483"), "initial.q", "finite"),
    ("q with 4 entries", ("q = [0.0, 0.7853981633974483, 1.0, 3.0, 0.0]", "q = [0.0, 0.785, 2.0, 0.0]"),
     "initial.q", "expected 5 entries, got 4"),
    ("bool where a float is expected", ("mb = 5.0", "mb = true"), "robot.mb", "boolean"),
    ("bool inside a vector", ("q = [0.0, 0.7853981633974483", "q = [false, 0.7853981633974483"), "initial.q", "boolean"),
    ("string where a list is expected", ("radius = 1.9", 'radius = 1.9\ncenter = "origin"'), "path.center", "array"),
    ("unknown path kind", ('kind = "circle"', 'kind = "square"'), "path.kind", "circle, ellipse, spline, fourier"),
    ("pf2 with position timing",
     [('kind = "pf1"', 'kind = "pf2"'),
      ('kind = "velocity"\neta2_ref = 1.0', 'kind = "position"\nS = [[0.0, 1.0], [0.0, 0.0]]\nQ = [1.0, 0.0]\nw0 = [0.0, 1.0]'),
      ("[initial]", "[gains]\nF_k = [-12.0, -7.0]\n\n[initial]")],
     "timing.kind", r"pf2 requires velocity timing.*\(3\.39\)"),
    ("F_k wrong length for velocity", (None, "[gains]\nF_k = [-12.0, -7.0]"), "gains.F_k", "velocity timing expects 1"),
    ("F_zeta wrong shape", (None, "[gains]\nF_zeta = [-9.0, -6.0, 0.0]"), "gains.F_zeta", "2x4"),
    ("F_t infinite", (None, "[gains]\nF_t = [-inf, -10.0]"), "gains.F_t", "finite"),
    ("allow_unstable not a bool", (None, "[gains]\nallow_unstable = 1"), "gains.allow_unstable", "boolean"),
    ("rtol = 0", ("rtol = 1e-9", "rtol = 0"), "sim.rtol", "> 0"),
    ("rtol = 1", ("rtol = 1e-9", "rtol = 1.0"), "sim.rtol", "< 1"),
    ("t_final negative", ("t_final = 20.0", "t_final = -1.0"), "sim.t_final", "> 0"),
    ("t_final infinite", ("t_final = 20.0", "t_final = inf"), "sim.t_final", "finite"),
    ("dt_output above t_final", ("t_final = 20.0", "t_final = 1.0\ndt_output = 2.0"), "sim.dt_output", "t_final"),
    ("unknown method", ("rtol = 1e-9", 'method = "Euler"'), "sim.method", "DOP853"),
    ("a key of another path kind", ("radius = 1.9", "radius = 1.9\na = 2.0"), "path.a",
     r"not a key of a circle path \(allowed: kind, radius, center\)"),
    ("spline with both waypoints and file",
     ('kind = "circle"\nradius = 1.9', 'kind = "spline"\nwaypoints = [[0,0],[1,0],[1,1],[0,1]]\nfile = "c.csv"'),
     "path.file", "exactly one of waypoints or file"),
    ("spline with neither", ('kind = "circle"\nradius = 1.9', 'kind = "spline"'), "path.waypoints", "exactly one"),
    ("spline with 3 waypoints", ('kind = "circle"\nradius = 1.9', 'kind = "spline"\nwaypoints = [[0,0],[1,0],[1,1]]'),
     "path.waypoints", "at least 4"),
    ("missing spline file", ('kind = "circle"\nradius = 1.9', 'kind = "spline"\nfile = "missing.csv"'),
     "path.file", "does not exist"),
    ("fourier lists of unequal lengths",
     ('kind = "circle"\nradius = 1.9', 'kind = "fourier"\nx_cos = [1.0]\nx_sin = [0.0, 1.0]\ny_cos = [0.0]\ny_sin = [1.0]'),
     "path.x_sin", "equal lengths"),
    ("implicit level on a spline",
     [('kind = "circle"\nradius = 1.9', 'kind = "spline"\nwaypoints = [[0,0],[1,0],[1,1],[0,1]]'),
      ('kind = "pf1"', 'kind = "pf1"\nlevel = "implicit"')],
     "controller.level", "distance"),
    ("variant for pf2", ('kind = "pf1"', 'kind = "pf2"\nvariant = "exact"'), "controller.variant", "only for pf1"),
    ("missing radius", ("radius = 1.9", ""), "path.radius", "missing"),
    ("eta2_ref and S", ("eta2_ref = 1.0", "eta2_ref = 1.0\nS = [[0.0]]"), "timing.eta2_ref", "not both"),
    ("Q does not match S",
     ('kind = "velocity"\neta2_ref = 1.0', 'kind = "velocity"\nS = [[0.0, 1.0], [0.0, 0.0]]\nQ = [1.0]\nw0 = [0.0, 1.0]'),
     "timing.Q", "expected 2 entries"),
    ("S not square",
     ('kind = "velocity"\neta2_ref = 1.0', 'kind = "velocity"\nS = [[0.0, 1.0]]\nQ = [1.0]\nw0 = [0.0]'),
     "timing.S", "square"),
    ("position timing without S", ('kind = "velocity"\neta2_ref = 1.0', 'kind = "position"'), "timing.S", "missing"),
    ("unknown key in [controller_robot]", (None, "[controller_robot]\nlink = 1.0"), "controller_robot.link", "allowed"),
    ("unknown top-level table", ("rtol = 1e-9", "rtol = 1e-9\n\n[x]\n"), "x", "unknown key"),
]


@pytest.mark.parametrize("case, edit, field, match", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed(tmp_path, case, edit, field, match):
    text = BASE
    for old, new in edit if isinstance(edit, list) else [edit]:
        if old is None:
            text = text + "\n" + new + "\n"
        elif old == "^":
            text = new + "\n" + text
        else:
            assert old in text, case
            text = text.replace(old, new, 1)
    with pytest.raises(MmctlInputError, match=match) as info:
        load_scenario(write(tmp_path, text))
    assert info.value.field == field
    assert str(info.value).startswith(f"{field}: ")


def test_malformed_toml_reports_line_and_column(tmp_path):
    with pytest.raises(MmctlInputError, match=r"line \d+, column \d+") as info:
        load_scenario(write(tmp_path, BASE + "\n[robot\n", "broken.toml"))
    assert info.value.field == "broken.toml"


def test_string_where_table_expected():
    raw = tomllib.loads(BASE)
    raw["robot"] = "default"
    with pytest.raises(MmctlInputError, match="table") as info:
        parse_scenario(raw)
    assert info.value.field == "robot"


def test_position_timing_with_velocity_gain_length():
    raw = tomllib.loads(BASE)
    raw["timing"] = {"kind": "position", "S": [[0, 1], [0, 0]], "Q": [1, 0], "w0": [0, 1]}
    raw["gains"] = {"F_k": -28}
    with pytest.raises(MmctlInputError, match="position timing expects 2 entries") as info:
        parse_scenario(raw)
    assert info.value.field == "gains.F_k"


# --------------------------------------------------------------------------- overrides


def test_overrides_parse_toml_values_and_bare_strings():
    s = load_scenario(
        "fig-3.4-known-ellipse-pf1",
        ["robot.l1=0.7", "initial.q=[0,0,1,1,0]", 'sim.method="RK45"', "controller.variant=thesis-3.30"],
    )
    assert s.robot.l1 == 0.7
    assert s.initial.q == (0.0, 0.0, 1.0, 1.0, 0.0)
    assert s.sim.method == "RK45"
    assert s.controller.variant == "thesis-3.30"
    with pytest.raises(MmctlInputError) as info:  # variant and level are pf1-only
        load_scenario("fig-3.4-known-ellipse-pf1", ["controller.kind=pf2"])
    assert info.value.field == "controller.variant"
    s = load_scenario("fig-3.7-ellipse-pf2", ["controller = {kind = 'pf1', variant = 'thesis-3.30'}", "sim.max_step = 0.01"])
    assert s.controller == ControllerSection(kind="pf1", variant="thesis-3.30", level="implicit")
    assert s.sim.max_step == 0.01


def test_override_of_whole_table_switches_path_kind():
    s = load_scenario("fig-3.2-known-circle", ["path={kind='ellipse', a=2, b=1}"])
    assert s.path == PathSection(kind="ellipse", a=2.0, b=1.0, center=(0.0, 0.0), angle=0.0)


def test_override_creates_missing_table(tmp_path):
    text = BASE.replace('[timing]\nkind = "velocity"\neta2_ref = 1.0\n', "")
    s = load_scenario(write(tmp_path, text), ["timing.eta2_ref=0.5"])
    assert s.timing.w0 == (0.5,)


def test_override_robot_with_explicit_controller_robot(tmp_path):
    text = BASE + "\n[controller_robot]\nl1 = 1.0\n"
    s = load_scenario(write(tmp_path, text), ["robot.l1=0.7"])
    assert s.robot.l1 == 0.7
    assert s.controller_robot.l1 == 1.0
    # keys absent from [controller_robot] still follow the final [robot]
    s = load_scenario(write(tmp_path, text), ["robot.mb=7"])
    assert s.controller_robot == dataclasses.replace(RobotSection(), mb=7.0)


def test_override_robot_without_controller_robot_keeps_models_matched(tmp_path):
    # Documented choice: [controller_robot] defaults come from the FINAL [robot].
    s = load_scenario(write(tmp_path, BASE), ["robot.l1=0.7"])
    assert s.robot.l1 == 0.7
    assert s.controller_robot == s.robot
    # A mismatch is what the user asks for explicitly.
    s = load_scenario(write(tmp_path, BASE), ["controller_robot.m2=2.0"])
    assert s.robot.m2 == 1.0 and s.controller_robot.m2 == 2.0


def test_overrides_are_validated():
    with pytest.raises(MmctlInputError, match="> 0") as info:
        load_scenario("fig-3.2-known-circle", ["robot.l1=-1"])
    assert info.value.field == "robot.l1"
    with pytest.raises(MmctlInputError, match="expected 5 entries") as info:
        load_scenario("fig-3.2-known-circle", ["initial.q=[0,0,1,1]"])
    assert info.value.field == "initial.q"


@pytest.mark.parametrize(
    "override, field, match",
    [
        ("robot.l3=1.0", "robot.l3", r"unknown key in \[robot\] \(allowed: l1, l2"),
        ("review.gain=1.0", "review.gain", "no top-level key 'review'"),
        ("requirements.gain=1.0", "requirements.gain", r"unknown key in \[requirements\]"),
        ("estimator.gain=1.0", "estimator.gain", r"unknown key in \[estimator\] \(allowed: kind, omega0"),
        ("robot.l1.x=1.0", "robot.l1.x", "not a table"),
        ("name.x=1", "name.x", "not a table"),
        ("robot.l1", "robot.l1", "KEY=VALUE"),
        ("=1", "--set", "dotted key"),
        ("initial.q=[0,0", "initial.q", "cannot parse"),
    ],
)
def test_bad_overrides(override, field, match):
    with pytest.raises(MmctlInputError, match=match) as info:
        load_scenario("fig-3.2-known-circle", [override])
    assert info.value.field == field


# --------------------------------------------------------------------------- writer and hash


def test_to_toml_escapes_strings_and_writes_inf(tmp_path):
    raw = tomllib.loads(BASE)
    raw["description"] = 'quote " backslash \\ tab \t bell \x07 unicode π'
    raw["notes"] = 'line 1\nline "2" with """triple""" quotes\\\r\nends with quote"'
    raw["sim"]["max_step"] = math.inf
    raw["sim"]["atol"] = 1e-300
    raw["path"]["radius"] = 0.1 + 0.2
    s = parse_scenario(raw)
    text = scenario_to_toml(s)
    assert "max_step = inf" in text
    assert "radius = 0.30000000000000004" in text
    again = parse_scenario(tomllib.loads(text))
    assert again == s
    assert again.notes == raw["notes"] and again.description == raw["description"]


def test_to_toml_omits_none_and_writes_defaults():
    s = load_scenario("fig-3.7-ellipse-pf2")
    data = tomllib.loads(scenario_to_toml(s))
    assert data["controller"] == {"kind": "pf2"}
    assert "radius" not in data["path"]
    assert data["sim"]["rtol"] == 1e-9 and data["sim"]["method"] == "DOP853"
    assert data["controller_robot"] == data["robot"]
    assert data["timing"] == {"kind": "velocity", "S": [[0.0]], "Q": [1.0], "w0": [1.0]}
    assert "source" not in data


def test_hash():
    a = load_scenario("fig-3.2-known-circle")
    h = scenario_hash(a)
    assert len(h) == 16 and int(h, 16) >= 0
    assert scenario_hash(dataclasses.replace(a, source="elsewhere")) == h
    assert scenario_hash(load_scenario("fig-3.2-known-circle", ["sim.t_final=20"])) == h
    assert scenario_hash(load_scenario("fig-3.2-known-circle", ["sim.t_final=21"])) != h
    # Defaults written out or left implicit hash the same.
    explicit = parse_scenario(tomllib.loads(scenario_to_toml(a)))
    assert scenario_hash(explicit) == h
    assert len({scenario_hash(load_scenario(n)) for n in BUNDLED}) == len(BUNDLED)


def test_scenario_is_frozen():
    s = load_scenario("fig-3.2-known-circle")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.robot.l1 = 2.0  # type: ignore[misc]


# --------------------------------------------------------------------------- [requirements]


def test_requirements_absent_or_default_is_none_and_hash_unchanged():
    a = load_scenario("fig-3.2-known-circle")
    assert a.requirements is None
    same = load_scenario("fig-3.2-known-circle", ["requirements.completed=true", "requirements.min_disk_margin=0.5"])
    assert same.requirements is None and scenario_hash(same) == scenario_hash(a)
    assert "[requirements]" not in scenario_to_toml(a)


def test_requirements_round_trip_and_hash():
    s = load_scenario("fig-3.2-known-circle", ["requirements.settling_time=5", "requirements.max_abs_u=[1e3, 1e3, 50, 50]",
                                                "requirements.orbit_stable=true"])
    r = s.requirements
    assert r.settling_time == 5.0 and r.max_abs_u == (1e3, 1e3, 50.0, 50.0) and r.orbit_stable
    assert r.distance_band == 0.01 and r.persistently_excited == ()
    text = scenario_to_toml(s)
    assert "[requirements]" in text and "settling_time = 5.0" in text
    again = parse_scenario(tomllib.loads(text), source=s.source)
    assert again == s and scenario_hash(again) == scenario_hash(s)
    assert scenario_hash(s) != scenario_hash(load_scenario("fig-3.2-known-circle"))


def test_requirements_pe_parameters():
    s = load_scenario("fig-4.2-unknown-circle", ["requirements.persistently_excited=['c2', 'c1']"])
    assert s.requirements.persistently_excited == ("c1", "c2")
    assert load_scenario("fig-4.2-unknown-circle", ["requirements.persistently_excited=true"]).requirements.persistently_excited == ("r", "c1", "c2")
    assert load_scenario("fig-4.2-unknown-circle", ["requirements.persistently_excited=false"]).requirements is None


@pytest.mark.parametrize(
    "override, field, match",
    [
        ("requirements.persistently_excited=true", "requirements.persistently_excited", "only for the adaptive"),
        ("requirements.max_abs_u=[1, 2]", "requirements.max_abs_u", "a number or 4 entries"),
        ("requirements.max_abs_u=-1", "requirements.max_abs_u", "> 0"),
        ("requirements.settling_time=0", "requirements.settling_time", "> 0"),
        ("requirements.orbit_stable=1", "requirements.orbit_stable", "boolean"),
        ("requirements.min_singular_distance=nan", "requirements.min_singular_distance", "finite"),
        ("requirements={speed=1}", "requirements.speed", r"unknown key in \[requirements\]"),
    ],
)
def test_requirements_bad_input(override, field, match):
    with pytest.raises(MmctlInputError, match=match) as info:
        load_scenario("fig-3.2-known-circle", [override])
    assert info.value.field == field


def test_requirements_bad_pe_name():
    with pytest.raises(MmctlInputError, match="unknown parameter 'x'") as info:
        load_scenario("fig-4.2-unknown-circle", ["requirements.persistently_excited=['x']"])
    assert info.value.field == "requirements.persistently_excited"


# --------------------------------------------------------------------------- Chapter 4: [estimator], [sensor]

ADAPTIVE = BASE.replace('kind = "pf1"', 'kind = "adaptive-circle"') + textwrap.dedent(
    """
    [estimator]
    omega0 = [1.0, 0.2, 0.0]
    """
)


def test_fig_4_2_as_printed():
    s = load_scenario("fig-4.2-unknown-circle")
    assert s.path == PathSection(kind="circle", radius=1.9, center=(1.0, 1.0))
    assert s.controller == ControllerSection(kind="adaptive-circle")
    assert s.estimator == EstimatorSection(kind="gradient", omega0=(1.0, 0.2, 0.0), beta=0.8, radius="estimated",
                                           gamma=((20.0, 0.0, 0.0), (0.0, 20.0, 0.0), (0.0, 0.0, 20.0)))
    assert s.sensor == SensorSection()
    assert s.initial.q == (0.0, math.pi / 4, 3.0, 3.0, 0.0)
    assert s.gains == GainsSection(F_t=(-81.0, -18.0), F_k=(-28.0,), F_zeta=(-9.0, -6.0))
    assert s.timing == TimingSection(kind="velocity", S=((0.0,),), Q=(1.0,), w0=(0.5,))
    alg = load_scenario("fig-4.2-unknown-circle-algebraic")
    assert alg.estimator.radius == "algebraic"
    assert dataclasses.replace(alg.estimator, radius="estimated") == s.estimator


def test_fig_4_6_as_printed_and_filled():
    s = load_scenario("fig-4.6-unknown-ellipse")
    assert s.path == PathSection(kind="ellipse", a=3.0, b=1.0, center=(0.0, 0.0), angle=0.0)
    assert s.controller == ControllerSection(kind="adaptive-convex")
    assert s.estimator.gamma == tuple(tuple(700.0 if i == j else 0.0 for j in range(3)) for i in range(3))
    assert s.estimator.beta == 0.8 and s.timing.w0 == (0.5,)  # c_k = 0.5
    # ERRATA 9: q(0) and Omega(0) filled (4 -> 5 and 2 -> 3 entries) and said so
    assert s.initial.q == (0.0, math.pi / 4, 3.0, 0.0, 0.0) and s.estimator.omega0 == (1.0, 0.0, 0.0)
    assert "ERRATA 9" in s.notes
    # the end effector starts 1.8 m outside the ellipse, beyond its right vertex
    x, y = end_effector(s.initial.q, s.robot)
    assert (x, y) == pytest.approx((4 + math.sqrt(0.5), math.sqrt(0.5)))
    assert (x / 3) ** 2 + y**2 > 1


def test_estimator_forms_and_defaults(tmp_path):
    s = load_scenario(write(tmp_path, ADAPTIVE))
    assert s.estimator.kind == "gradient" and s.estimator.gamma[0] == (20.0, 0.0, 0.0)
    assert s.estimator.r_min is None and s.estimator.p0 is None
    assert s.sensor == SensorSection()
    s = load_scenario(write(tmp_path, ADAPTIVE), ["estimator.gamma=[1.0, 2.0, 3.0]"])
    assert s.estimator.gamma == ((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 3.0))
    s = load_scenario(write(tmp_path, ADAPTIVE), ["estimator.kind=projection"])
    assert s.estimator.r_min == 0.1
    s = load_scenario(write(tmp_path, ADAPTIVE), ["estimator.kind=least-squares"])
    assert (s.estimator.gamma, s.estimator.p0, s.estimator.forgetting, s.estimator.p_max) == (None, 100.0, 0.1, 1e4)
    s = load_scenario(write(tmp_path, ADAPTIVE), ["sensor.noise_std=0.01", "sensor.seed=3", "sensor.hold=0.05"])
    assert s.sensor == SensorSection(noise_std=0.01, seed=3, hold=0.05)
    text = scenario_to_toml(s)
    assert same_up_to_source(parse_scenario(tomllib.loads(text)), s)
    # a PF1 scenario has neither table and its canonical TOML (and hash) are unchanged
    pf1 = load_scenario(write(tmp_path, BASE))
    assert pf1.estimator is None and pf1.sensor is None
    assert "[estimator]" not in scenario_to_toml(pf1) and "[sensor]" not in scenario_to_toml(pf1)


@pytest.mark.parametrize("overrides, field, match", [
    (["estimator.gamma=[[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]"], "estimator.gamma", "symmetric"),
    (["estimator.gamma=-1.0"], "estimator.gamma", "positive definite"),
    (["estimator.omega0=[1.0, 0.0]"], "estimator.omega0", "expected 3 entries"),
    (["estimator.kind=kalman"], "estimator.kind", "unknown value"),
    (["estimator.r_min=0.5"], "estimator.r_min", "not a key of a gradient estimator"),
    (["estimator.kind=least-squares"], "estimator.gamma", "not a key of a least-squares"),
    (["estimator.kind=projection", "estimator.r_min=2.0"], "estimator.omega0", "below r_min"),
    (["estimator.radius=exact"], "estimator.radius", "unknown value"),
    (["estimator.beta=0"], "estimator.beta", "> 0"),
    (["sensor.noise_std=-1"], "sensor.noise_std", ">= 0"),
    (["sensor.seed=1.5"], "sensor.seed", "integer"),
    (["controller.variant=exact"], "controller.variant", "only for pf1"),
    (["timing={kind='position', S=[[0.0, 1.0], [0.0, 0.0]], Q=[1.0, 0.0], w0=[0.0, 1.0]}", "gains.F_k=[-12.0, -7.0]"],
     "timing.kind", "requires velocity timing"),
])
def test_estimator_errors(tmp_path, overrides, field, match):
    text = ADAPTIVE
    if "estimator.kind=least-squares" in overrides:
        text = ADAPTIVE.replace("[estimator]\n", "[estimator]\ngamma = 20.0\n")
    with pytest.raises(MmctlInputError, match=match) as info:
        load_scenario(write(tmp_path, text), overrides)
    assert info.value.field == field


def test_estimator_required_for_adaptive_and_refused_for_pf(tmp_path):
    with pytest.raises(MmctlInputError, match="missing required table") as info:
        load_scenario(write(tmp_path, BASE.replace('kind = "pf1"', 'kind = "adaptive-circle"')))
    assert info.value.field == "estimator"
    with pytest.raises(MmctlInputError, match="only for the adaptive") as info:
        load_scenario(write(tmp_path, BASE), ["estimator.omega0=[1.0, 0.0, 0.0]"])
    assert info.value.field == "estimator"
    with pytest.raises(MmctlInputError, match="only for the adaptive") as info:
        load_scenario(write(tmp_path, BASE), ["sensor.hold=0.1"])
    assert info.value.field == "sensor"


def test_override_spline_file_is_relative_to_the_working_directory(tmp_path, monkeypatch):
    (tmp_path / "wp.csv").write_text("x,y\n3,0\n0,2\n-3,0\n0,-2\n1.5,-1.5\n")
    monkeypatch.chdir(tmp_path)
    sc = load_scenario("fig-3.2-known-circle", ["path={kind='spline', file='wp.csv'}", "controller={kind='pf1'}",
                                                "timing={eta2_ref=1.0}", "gains.F_k=[-28]"])
    assert sc.path.file == str(tmp_path / "wp.csv")
