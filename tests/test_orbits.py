"""Periodic orbits of the closed loop and their Floquet exponents (mmctl.analysis.orbits, issue 5).

The designed exponents must come out as the gains' poles (block means for repeated poles), the
phase exponent as 0, the internal exponent as the towed-base closed form on a circle and as
the zero dynamics' return map on the ellipse; without an orbit there is a verdict, never an
exception.
"""

import math

import control as ct
import numpy as np
import pandas as pd
import pytest

from mmctl.analysis.orbits import FLOQUET_COLUMNS, OrbitOptions, OrbitSpace, analyze_orbit
from mmctl.analysis.zerodynamics import trailer_circle_exponents
from mmctl.assemble import build_closed_loop, initial_state
from mmctl.cli import main
from mmctl.errors import MmctlInputError
from mmctl.scenario import load_scenario
from mmctl.simulate import TIMESERIES_COLUMNS

TWO_PI = 2.0 * math.pi


def orbit_of(scenario, options=None):
    """The orbit analysis of a scenario's run (its simulation is the transient)."""
    from mmctl.run import run_scenario

    run = run_scenario(scenario)
    return analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, options=options, name=run.name)


@pytest.fixture(scope="module")
def circle():
    return orbit_of(load_scenario("orbit-circle-l0.5"))


@pytest.fixture(scope="module")
def ellipse():
    return orbit_of(load_scenario("orbit-ellipse-l0.5"))


def designed_checks(res, gains):
    """Designed exponents within 1e-3 of the poles (block means), phase within 1e-6 of 0."""
    m = res.modes
    assert list(m.columns[:5]) == ["mode", "exponent_real", "exponent_imag", "multiplier_abs", "attribution"]
    for name, poles in gains.closed_loop_poles().items():
        rows = m[m["attribution"].str.split("+").apply(lambda parts: name in parts)]
        assert len(rows) >= len(poles), (name, m)
        for p in set(np.round(np.real(poles), 9)):
            near = rows[np.abs(rows["block_mean_real"] - p) < 1e-3]
            assert len(near) > 0, (name, p, rows)
        # individual exponents of a defective block split by ~sqrt(error), still within 1e-3
        assert np.all(np.min(np.abs(rows["exponent_real"].to_numpy()[:, None] - np.real(poles)[None, :]), axis=1) < 1e-3)
    phase = m[m["attribution"].str.startswith("phase")]
    assert len(phase) == 1
    assert abs(phase["exponent_real"].iloc[0]) < 1e-6 and abs(phase["exponent_imag"].iloc[0]) < 1e-6
    assert res.checks["trivial_residual"] < 1e-6
    assert res.checks["liouville_relative"] < 1e-9
    assert res.checks["closing_residual"] <= 1e-9


def test_circle_orbit(circle):
    res = circle
    assert res.status == "orbit" and res.has_orbit
    assert "orbitally asymptotically stable" in res.verdict
    assert res.period == pytest.approx(TWO_PI, abs=1e-9)  # eta2 -> eta2_ref = 1
    loop = res.space.loop
    designed_checks(res, loop.controller.gains)
    # the designed blocks: -3 x4 (two defective pairs) and -5 x2 (defective) are blocks
    assert sorted(res.checks["blocks"]) == [1, 1, 1, 2, 4]
    # the internal mode: the towed base, -sqrt((R/L)^2 - 1) with R = 1.9, L = 1
    internal = res.modes[res.modes["attribution"].str.startswith("internal")]
    assert len(internal) == 1
    stable, _ = trailer_circle_exponents(1.9, 1.0, 1.0)
    assert internal["exponent_real"].iloc[0] == pytest.approx(stable, abs=1e-7)
    assert res.checks["internal_map_difference"] < 1e-7


def test_internal_mode_eigenvector_reading(circle):
    (im,) = circle.internal_modes
    r = im.reading
    # the base heading turns about the end effector; arm straight, end effector on the path
    assert r["thetah"] == pytest.approx(1.0)
    assert r["hitch"] == pytest.approx(1.0, abs=1e-6)
    for k in ("xi1", "xi2", "y3", "y4", "dy3", "dy4", "eta2", "ee_x", "ee_y", "lambda_star"):
        assert abs(r[k]) < 1e-6, k
    assert math.hypot(r["base_x"], r["base_y"]) == pytest.approx(1.0, abs=1e-6)  # L |d theta_h|
    assert im.eigenvector["theta1"] == pytest.approx(1.0, abs=1e-6)
    assert "hitch" in im.words and "base" in im.words


def test_orbit_frame_is_one_period(circle):
    df = circle.orbit_frame(0.05)
    assert list(df.columns[: len(TIMESERIES_COLUMNS)]) == list(TIMESERIES_COLUMNS)
    assert df["t"].iloc[0] == 0.0 and df["t"].iloc[-1] == pytest.approx(circle.period)
    first, last = df.iloc[0], df.iloc[-1]
    for col in ("theta1", "thetah"):
        assert (last[col] - first[col]) == pytest.approx(TWO_PI, abs=1e-8)  # towed: one turn per lap
    for col in ("xb", "yb", "v", "dthetah", "theta2"):
        assert last[col] == pytest.approx(first[col], abs=1e-8)
    assert np.max(np.abs(df["dist"])) < 1e-10


def test_jacobian_agrees_with_ct_linearize(circle):
    loop = circle.space.loop
    sys = loop.to_nlsys()
    t = np.linspace(0.0, circle.period, 4, endpoint=False)
    X = circle.space.full(np.asarray(circle.shooting.orbit(t)).T)
    from mmctl.analysis.floquet import central_difference_jacobian

    J = central_difference_jacobian(loop.vector_field, 0.0, X, order=4)  # one batched call, all points
    for k in range(len(t)):
        lin = ct.linearize(sys, X[k], np.zeros(4))
        np.testing.assert_allclose(J[k], lin.A, atol=1e-4 * max(1.0, np.abs(lin.A).max()))


@pytest.mark.slow
def test_ellipse_orbit(ellipse):
    res = ellipse
    assert res.status == "orbit" and "orbitally asymptotically stable" in res.verdict
    assert res.period == pytest.approx(TWO_PI, abs=1e-9)
    designed_checks(res, res.space.loop.controller.gains)
    internal = res.modes[res.modes["attribution"].str.startswith("internal")]
    assert len(internal) == 1
    # the same exponent from the zero dynamics' own return map (a 1-D computation)
    assert res.checks["internal_map_difference"] < 1e-6
    assert internal["exponent_real"].iloc[0] == pytest.approx(-1.0732, abs=1e-4)


def test_position_tracking_includes_the_exosystem():
    res = orbit_of(load_scenario("orbit-circle-position-l0.5"))
    assert res.status == "orbit"
    assert res.space.names[-1] == "w1" and res.space.parameters == {"w2": 1.0}
    assert len(res.modes) == 10
    designed_checks(res, res.space.loop.controller.gains)
    # the tangential pole -3 coincides with zeta's: one block of five
    assert 5 in res.checks["blocks"]
    shared = res.modes[res.modes["attribution"] == "tangential+zeta"]
    assert len(shared) == 5 and shared["block_mean_real"].iloc[0] == pytest.approx(-3.0, abs=1e-6)
    internal = res.modes[res.modes["attribution"].str.startswith("internal")]
    assert internal["exponent_real"].iloc[0] == pytest.approx(trailer_circle_exponents(1.9, 1.0, 1.0)[0], abs=1e-7)


def test_no_orbit_when_the_arm_is_longer_than_the_radius():
    res = orbit_of(load_scenario("orbit-circle-l1.0"))  # L = 2 > R = 1.9
    assert res.status == "no-orbit" and not res.has_orbit
    assert "no periodic orbit" in res.verdict and "quasi-periodic" in res.verdict
    text = " ".join(res.explanation)
    assert "rotation number" in text and "no fixed point" in text
    # towed base: the heading relative to the tangent turns by -sqrt(1 - (R/L)^2) per lap
    assert res.internal_map.relative_rotation == pytest.approx(-math.sqrt(1 - (1.9 / 2.0) ** 2), abs=1e-4)
    assert res.floquet is None and res.modes is None
    assert any("report" not in line for line in res.report_lines())
    with pytest.raises(ValueError, match="no periodic orbit"):
        res.orbit_frame()


@pytest.mark.slow
def test_no_orbit_shooting_fails_gracefully():
    res = orbit_of(load_scenario("orbit-circle-l1.0"), options=OrbitOptions(use_internal_map=False, max_newton=1))
    assert res.status == "no-orbit"
    assert "no solution" in res.verdict
    assert not res.shooting.converged and len(res.shooting.history) == 2
    assert res.internal_map is not None and not res.internal_map.fixed_points  # the evidence is still there


def test_left_domain_is_a_verdict():
    res = orbit_of(load_scenario("orbit-circle-l0.5", ["sim.margin_min=1.5"]))
    assert res.status == "left-domain"
    assert "left the controller's domain" in res.verdict and "margin" in res.verdict


def test_unsupported_timing_is_an_input_error():
    from mmctl.control.timing import north_south_timing

    import dataclasses

    loop = build_closed_loop(load_scenario("fig-3.2-known-circle"))  # position gains
    ctrl = dataclasses.replace(loop.controller, timing=north_south_timing())
    with pytest.raises(MmctlInputError, match="timing.S"):
        OrbitSpace.from_loop(dataclasses.replace(loop, controller=ctrl), np.zeros(11))


def test_phase_space_of_velocity_tracking_drops_w():
    sc = load_scenario("orbit-ellipse-l0.5")
    loop = build_closed_loop(sc)
    space = OrbitSpace.from_loop(loop, initial_state(sc, loop))
    assert space.n == 9 and space.parameters == {"w1": 1.0}
    x = space.reduce(initial_state(sc, loop))
    np.testing.assert_allclose(space.field(0.0, x), loop.vector_field(0.0, initial_state(sc, loop))[:9])
    X = np.stack([x, x + 0.01])
    np.testing.assert_allclose(space.field(0.0, X), np.stack([space.field(0.0, X[0]), space.field(0.0, X[1])]), atol=1e-12)


def test_cli_orbit_with_override(tmp_path, capsys):
    out = tmp_path / "orbit"
    rc = main(["orbit", "orbit-circle-l1.0", "--set", "robot.l1=0.7", "--set", "robot.l2=0.7", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "orbitally asymptotically stable" in text and "trivial multiplier" in text and "Liouville" in text
    fl = pd.read_csv(out / "floquet.csv")
    assert list(fl.columns) == list(FLOQUET_COLUMNS)
    internal = fl[fl["attribution"].str.startswith("internal")]
    assert internal["exponent_real"].iloc[0] == pytest.approx(trailer_circle_exponents(1.9, 1.4, 1.0)[0], abs=1e-6)
    orbit = pd.read_csv(out / "orbit.csv")
    assert set(TIMESERIES_COLUMNS) <= set(orbit.columns) and orbit["t"].iloc[-1] == pytest.approx(TWO_PI)
    assert (out / "report.txt").read_text().startswith("scenario")


def test_cli_orbit_without_orbit(tmp_path, capsys):
    out = tmp_path / "none"
    assert main(["orbit", "orbit-circle-l1.0", "--out", str(out)]) == 0
    assert "no periodic orbit" in capsys.readouterr().out
    assert len(pd.read_csv(out / "floquet.csv")) == 0  # header only
    assert len(pd.read_csv(out / "returns.csv")) >= 2


@pytest.mark.parametrize("args, field", [
    (["--section", "abc"], "--section"),
    (["--laps", "0"], "--laps"),
    (["--set", "robot.l1=-1"], "robot.l1"),
])
def test_cli_orbit_bad_input(tmp_path, capsys, args, field):
    assert main(["orbit", "orbit-circle-l0.5", "--out", str(tmp_path / "x")] + args) == 2
    err = capsys.readouterr().err
    assert field in err and len(err.strip().splitlines()) == 1
