"""Nonlinear margins about the orbit (mmctl.analysis.margins, issue 12) and the actuator model."""

import math
from dataclasses import replace

import numpy as np
import pytest

from mmctl.analysis.margins import MarginOptions, gain_margins, margins_frame, verification_frame
from mmctl.analysis.orbits import analyze_orbit
from mmctl.assemble import build_closed_loop, initial_state
from mmctl.cli import main
from mmctl.closedloop import Actuator
from mmctl.errors import MmctlInputError
from mmctl import model
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario


@pytest.fixture(scope="module")
def circle_loop():
    sc = load_scenario("orbit-circle-l0.5")
    loop = build_closed_loop(sc)
    return loop, initial_state(sc, loop)


def test_identity_actuator_changes_nothing(circle_loop):
    loop, x = circle_loop
    same = replace(loop, actuator=Actuator())
    assert same.matched and same.actuator.identity
    np.testing.assert_array_equal(same._rhs(0.0, x), loop._rhs(0.0, x))


def test_gain_scales_the_plant_input(circle_loop):
    loop, x = circle_loop
    k = (2.0, 1.0, 0.5, 1.0)
    scaled = replace(loop, actuator=Actuator(gain=k))
    assert not scaled.matched
    q, v = x[:5], x[5:9]
    tau = loop.controller.tau(q, v, x[9:])
    u = model.preliminary_feedback(q, v, tau, loop.controller.params)
    expected = model.forward_dynamics(q, v, np.asarray(k) * u, loop.plant)  # vdot = M^{-1}(k u - m)
    np.testing.assert_allclose(scaled._rhs(0.0, x)[5:9], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(scaled.vector_field(0.0, x[None])[0], scaled._rhs(0.0, x), rtol=1e-12, atol=1e-12)
    # the timeseries' u is the applied force
    assert scaled.signals(0.0, x)["u1"] == pytest.approx(2.0 * u[0])


def test_saturation_clips(circle_loop):
    loop, x = circle_loop
    sat = replace(loop, actuator=Actuator(u_max=(1.0, 1.0, 1.0, 1.0)))
    u = sat.signals(0.0, x)
    assert all(abs(u[f"u{i}"]) <= 1.0 + 1e-15 for i in range(1, 5))


@pytest.mark.parametrize("kwargs, field", [
    (dict(gain=(1.0, 2.0)), "actuator.gain"),
    (dict(gain=(1.0, 1.0, math.inf, 1.0)), "actuator.gain"),
    (dict(u_max=(1.0, -1.0, 1.0, 1.0)), "actuator.u_max"),
    (dict(delay=-0.1), "actuator.delay"),
])
def test_actuator_bad_input(kwargs, field):
    with pytest.raises(MmctlInputError, match=field):
        Actuator(**kwargs)


@pytest.mark.parametrize("kwargs", [dict(delay=0.05), dict(rate_max=(10.0, 10.0, 10.0, 10.0))])
def test_a_loop_refuses_actuator_dynamics_its_field_does_not_model(kwargs):
    loop = build_closed_loop(load_scenario("orbit-circle-l0.5"))
    with pytest.raises(MmctlInputError, match="not modelled"):
        replace(loop, actuator=Actuator(**kwargs))


def test_margin_options_bad_input():
    with pytest.raises(MmctlInputError, match="margins.gain_range"):
        MarginOptions(gain_range=(1.2, 5.0))
    with pytest.raises(MmctlInputError, match="margins.channels"):
        MarginOptions(channels=(4,))


@pytest.mark.parametrize("argv, field", [(["--channels", "5"], "--channels"), (["--gain-range", "0.5"], "--gain-range"),
                                         (["--gain-range", "2,5"], "--gain-range"),
                                         (["--verify-laps", "8"], "--verify-laps"), (["--verify-laps", "2,64"], "--verify-laps"),
                                         (["--verify-laps", "8,4"], "--verify-laps"),
                                         (["--verify-laps", "8,5000"], "--verify-laps")])
def test_cli_margins_bad_input(tmp_path, capsys, argv, field):
    assert main(["margins", "orbit-circle-l0.5", "--out", str(tmp_path)] + argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


@pytest.mark.slow
def test_input_gain_margin_all_channels_verified_by_simulation():
    run = run_scenario(load_scenario("orbit-circle-l0.5"))
    nominal = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options)
    (m,) = gain_margins(run.loop, run.x0, sim_options=run.options, options=MarginOptions(channels=("all",)), start=nominal)
    # k = 1 reproduces the orbit analysis (mmctl orbit): the first continuation point's exponents
    first = m.continuation[0].points[0]
    assert first.parameter == 1.0
    np.testing.assert_allclose(np.sort(first.exponents.real), np.sort(nominal.floquet.exponents.real), atol=1e-8)
    # a loss below 1, none up to 5
    assert m.lower_bounded and 0.05 < m.lower < 1.0
    assert not m.upper_bounded and m.upper == 5.0 and m.upper_type == "none in range"
    # verification on both sides of the lower margin, every run agrees with the margin
    sides = {(v.bound, v.side) for v in m.verification}
    assert sides == {("lower", "inside"), ("lower", "outside")}
    assert m.verified, [v.evidence for v in m.verification]
    inside = [v for v in m.verification if v.side == "inside"][0]
    assert inside.converged and inside.value == pytest.approx(1.05 * m.lower)
    assert margins_frame([m])["verified"].iloc[0]
    assert len(verification_frame([m])) == 2


def test_an_actuator_loop_runs_its_gain_through_the_field(circle_loop):
    # the compiled kernels apply the actuator's gain and saturation after (2.27) (tests/test_engine.py):
    # the margins' orbit field (fast_field) is the numpy field of the scaled loop
    from mmctl.analysis.orbits import OrbitSpace
    from mmctl.engine.compile import supports

    loop, x = circle_loop
    scaled = replace(loop, actuator=Actuator(gain=(0.5, 0.5, 0.5, 0.5)))
    assert supports(scaled)
    space = OrbitSpace.from_loop(scaled, x)
    np.testing.assert_allclose(space.field(0.0, space.reduce(x)), scaled._rhs(0.0, x)[space.dynamic], rtol=1e-12, atol=1e-12)
    assert not np.allclose(space.field(0.0, space.reduce(x)), OrbitSpace.from_loop(loop, x).field(0.0, space.reduce(x)))


# ----------------------------------------------------------------------------- parameter-mismatch margins


def test_mismatch_margin_link_length_residual_distance():
    # the plant's l1 varied, the controller's model fixed at the nominal l1 = 0.5
    from mmctl.analysis.margins import mismatch_margins, orbit_residual_distance

    run = run_scenario(load_scenario("orbit-circle-l0.5"))
    nominal = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options)
    options = MarginOptions(mismatch_range=(0.9, 1.2), channels=())
    (m,) = mismatch_margins(run.loop, run.x0, ("l1",), sim_options=run.options, options=options, start=nominal)
    assert m.margin == "plant mismatch" and m.channel == "l1" and m.nominal == run.loop.plant.l1
    # the interval contains the nominal value; matched at the nominal value: the true end effector is on the path
    assert m.lower <= m.nominal <= m.upper
    assert m.residual_distance_nominal <= 1e-9
    # the controller never sees the plant (the continuation replaced the plant only)
    first = m.continuation[0].points[0]
    assert first.parameter == m.nominal
    np.testing.assert_allclose(np.sort(first.exponents.real), np.sort(nominal.floquet.exponents.real), atol=1e-8)
    # off nominal the controller zeroes ITS model's distance: the true end effector is off the path,
    # by a residual checked here against the circle's closed-form distance | |p - c| - r |
    pt = m.continuation[1].points[-1]
    assert pt.parameter > m.nominal
    loop_p = replace(run.loop, plant=replace(run.loop.plant, l1=pt.parameter))
    assert loop_p.controller is run.loop.controller and loop_p.controller.params.l1 == m.nominal
    d = orbit_residual_distance(loop_p, nominal.space.template, pt, samples=64)
    from mmctl.analysis.orbits import OrbitSpace

    space = OrbitSpace.from_loop(loop_p, nominal.space.template)
    t = np.linspace(0.0, pt.period, 64, endpoint=False)
    p = model.end_effector(space.full(np.asarray(pt.orbit(t)).T)[..., :5], loop_p.plant)
    curve = loop_p.curve
    closed_form = np.max(np.abs(np.hypot(*(p - np.asarray(curve.center)).T) - curve.radius))
    assert d == pytest.approx(closed_form, rel=1e-9, abs=1e-12)
    assert d > 1e-3  # a 20 % longer link moves the true end effector off the path
    assert m.residual_distance_max >= d - 1e-12
    row = margins_frame([m]).iloc[0]
    assert row["residual_distance_max"] == m.residual_distance_max


def test_mismatch_bad_parameter():
    from mmctl.analysis.margins import mismatch_margins

    run = run_scenario(load_scenario("orbit-circle-l0.5"))
    with pytest.raises(MmctlInputError, match="margins.mismatch"):
        mismatch_margins(run.loop, run.x0, ("mass",), sim_options=run.options)
    with pytest.raises(MmctlInputError, match="margins.mismatch_range"):
        MarginOptions(mismatch_range=(0.5, 0.9))


@pytest.mark.parametrize("argv, field", [(["--mismatch", "l3"], "--mismatch"), (["--mismatch-range", "0.5"], "--mismatch-range")])
def test_cli_mismatch_bad_input(tmp_path, capsys, argv, field):
    assert main(["margins", "orbit-circle-l0.5", "--out", str(tmp_path), "--channels", "none"] + argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


def test_saturation_margin_of_the_orbit_matches_a_simulation():
    # the peak force on the orbit (shooting solution) against the settled tail of a plain simulation
    from mmctl.analysis.margins import orbit_input_peaks, saturation_frame

    run = run_scenario(load_scenario("orbit-circle-l0.5", ["sim.t_final=40"]))
    nominal = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options)
    peaks = orbit_input_peaks(run.loop, nominal, samples=2000)
    ts = run.result.timeseries
    tail = ts[ts["t"] >= ts["t"].iloc[-1] - nominal.period]
    sim_peaks = np.array([np.abs(tail[f"u{i}"]).max() for i in range(1, 5)])
    np.testing.assert_allclose(sim_peaks, peaks, rtol=2e-3, atol=1e-6)
    frame = saturation_frame(run.loop, nominal)
    assert np.isinf(frame["saturation_margin"]).all() and not frame["saturates"].any()  # no [actuators]: no limit
    limited = replace(run.loop, actuator=Actuator(u_max=tuple(2.0 * p if p > 0 else 1.0 for p in peaks[:3]) + (0.5 * peaks[3],)))
    frame = saturation_frame(limited, nominal, samples=2000)
    np.testing.assert_allclose(frame["saturation_margin"].to_numpy()[:3], 2.0, rtol=1e-3)
    assert list(frame["saturates"]) == [False, False, False, True]


@pytest.mark.slow
def test_cli_margins_writes_every_verification_distance_and_its_figure(tmp_path, capsys):
    """verification_returns.csv holds every distance each run judged: its window maxima, start and ratio are
    verification.csv's (recomputed here from the lap-by-lap rows); the figure of them is a real SVG and PNG."""
    import xml.etree.ElementTree as ET

    import pandas as pd

    import json

    out = tmp_path / "u4"
    capsys.readouterr()
    assert main(["margins", "orbit-circle-l0.5", "--channels", "4", "--gain-range", "0.08,1.5", "--offsets", "off",
                 "--delay", "none", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    runs = pd.read_csv(out / "verification.csv")
    # --json carries the same verification rows as verification.csv
    assert [r["agrees"] for r in summary["verification"]] == list(runs["agrees"])
    assert [r["value"] for r in summary["verification"]] == pytest.approx(list(runs["value"]), rel=1e-9)
    laps = pd.read_csv(out / "verification_returns.csv")
    assert len(runs) == 2 and runs["agrees"].all()
    for r in runs.itertuples():
        d = laps[(laps["bound"] == r.bound) & (laps["factor"] == r.factor)].sort_values("lap")
        assert set(d["measured_from"]) == {r.measured_from} == {"orbit at the value"}
        x, w = d["run_distance"].to_numpy(), int(r.window)
        assert list(d["lap"]) == list(range(len(x))) and len(x) == r.laps_watched + 1  # the start, then one per lap
        assert x[0] == pytest.approx(r.start_distance, rel=1e-9)
        assert x[:w].max() == pytest.approx(r.first_return_distance, rel=1e-9)
        assert x[-w:].max() == pytest.approx(r.last_return_distance, rel=1e-9)
        assert (x[-w:].max() / x[:w].max()) ** (1.0 / (len(x) - w)) == pytest.approx(r.ratio, rel=1e-9)
    assert ET.parse(out / "verification.svg").getroot().tag.endswith("svg")
    assert (out / "verification.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    columns = pd.read_csv(out / "columns.csv")
    assert not (columns["unit"] == "?").any()
