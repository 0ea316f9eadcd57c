"""Largest initial offset under actuator saturation (mmctl.analysis.margins.offset_margins, issue 12)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from mmctl import model
from mmctl.analysis.margins import (OFFSET_MARGIN_COLUMNS, OFFSET_RUN_COLUMNS, OffsetOptions, offset_margins,
                                    offset_margins_frame, offset_reference_state, offset_runs_frame, offset_state)
from mmctl.assemble import build_closed_loop, initial_state, sim_options
from mmctl.closedloop import Actuator
from mmctl.errors import MmctlInputError
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario


@pytest.fixture(scope="module")
def saturated():
    sc = load_scenario("orbit-circle-l0.5", ["actuators.u_max=20"])
    loop = build_closed_loop(sc)
    return sc, loop, initial_state(sc, loop), sim_options(sc)


def _circle_distance(loop, x):
    # closed form on the circle: |p - c| - r, independent of the projection engine
    p = model.end_effector(x[:5], loop.plant)
    return float(np.hypot(*(p - np.asarray(loop.curve.center))) - loop.curve.radius)


def test_reference_and_offset_states_geometry(saturated):
    _, loop, x0, _ = saturated
    assert _circle_distance(loop, x0) > 1.0  # the scenario starts far outside the circle
    x_ref, lam0, d0 = offset_reference_state(loop, x0)
    assert d0 == pytest.approx(_circle_distance(loop, x0), rel=1e-12)
    assert abs(_circle_distance(loop, x_ref)) < 1e-12
    # only the base moved, along the normal (the radial direction on a circle)
    np.testing.assert_array_equal(np.delete(x_ref, [2, 3]), np.delete(x0, [2, 3]))
    shift = x_ref[2:4] - x0[2:4]
    p_ref = model.end_effector(x_ref[:5], loop.plant)
    radial = p_ref / np.linalg.norm(p_ref)
    assert abs(shift[0] * radial[1] - shift[1] * radial[0]) < 1e-12
    for d in (-0.7, 0.3, 1.0):
        x = offset_state(loop, x_ref, lam0, "distance", d)
        assert _circle_distance(loop, x) == pytest.approx(d, abs=1e-12)
    for delta in (-2.0, 0.5, math.pi):
        x = offset_state(loop, x_ref, lam0, "heading", delta)
        # the end effector stays on the path, the robot is turned rigidly about it
        np.testing.assert_allclose(model.end_effector(x[:5], loop.plant), p_ref, atol=1e-12)
        assert x[4] - x_ref[4] == pytest.approx(delta) and x[0] - x_ref[0] == pytest.approx(delta)
        assert x[1] == x_ref[1]
        assert np.linalg.norm(x[2:4] - p_ref) == pytest.approx(np.linalg.norm(x_ref[2:4] - p_ref), rel=1e-12)
        np.testing.assert_array_equal(x[5:], x_ref[5:])


@pytest.mark.parametrize("kwargs, field", [
    (dict(distance_max=-1.0), "offsets.distance_max"),
    (dict(distance_max=float("nan")), "offsets.distance_max"),
    (dict(distance_max=math.inf), "offsets.distance_max"),
    (dict(heading_max=4.0), "offsets.heading_max"),
    (dict(heading_max=0.0), "offsets.heading_max"),
    (dict(tolerance=float("nan")), "offsets.tolerance"),
    (dict(horizon=-5.0), "offsets.horizon"),
    (dict(horizon=5.0, tail=5.0), "offsets.tail"),
    (dict(scan=0), "offsets.scan"),
    (dict(rel_tol=0.1), "offsets.rel_tol"),
    (dict(verify_factors=(1.05, 0.95)), "offsets.verify_factors"),
    (dict(quantities=("speed",)), "offsets.quantities"),
])
def test_offset_options_bad_input(kwargs, field):
    with pytest.raises(MmctlInputError, match=field):
        OffsetOptions(**kwargs)


def test_tail_longer_than_the_scenario_horizon_is_refused(saturated):
    _, loop, x0, sim = saturated
    with pytest.raises(MmctlInputError, match="offsets.tail"):
        offset_margins(loop, x0, sim_options=replace(sim, t_final=2.0), options=OffsetOptions(tail=3.0))


def test_distance_margin_under_saturation_verified_both_sides(saturated):
    # u_max = 20 on every input (the orbit needs at most 2.4): outward starts beyond ~0.9 m lose
    # the decoupling (the saturated transient turns the arm until det dh_q G vanishes)
    sc, loop, x0, sim = saturated
    opts = OffsetOptions(quantities=("distance",), distance_max=1.0, scan=1, horizon=10.0, tail=2.5)
    (m,) = offset_margins(loop, x0, sim_options=sim, options=opts)
    assert m.quantity == "distance" and m.unit == "m"
    # inward: not lost within the searched range: the range's end, no number invented
    assert not m.lower_bounded and m.lower == -1.0 and m.lower_type == "not lost within [-1, 0] m"
    # outward: a loss, localised, verified at 0.95x (reaches) and 1.05x (does not)
    assert m.upper_bounded and 0.5 < m.upper < 1.0
    assert m.upper_type.startswith("stopped: ")
    sides = {(v.bound, v.side): v for v in m.verification}
    assert set(sides) == {("upper", "inside"), ("upper", "outside")}
    assert sides["upper", "inside"].value == pytest.approx(0.95 * m.upper)
    assert sides["upper", "inside"].reaches and not sides["upper", "outside"].reaches
    # each end its own flag: the outward end is verified; the inward one has no verification run (no loss in
    # range), so it is not, and neither is the margin as a whole (the AND)
    assert m.upper_verified and not m.lower_verified and not m.verified
    # the bracket: the search ran on both sides of the margin within rel_tol
    search = [r for r in m.runs if r.bound == "upper" and r.role in ("scan", "bisection")]
    reached = max(r.value for r in search if r.reaches)
    lost = min(r.value for r in search if not r.reaches)
    assert reached == m.upper and lost - reached <= opts.rel_tol * lost
    # every reaching run has the TRUE end effector within tolerance over the tail; each initial distance is the offset
    for r in m.runs:
        assert r.initial_distance == pytest.approx(r.value, abs=1e-9)
        if r.reaches:
            assert r.tail_max_distance <= opts.tolerance and r.t_end == pytest.approx(10.0)
    # frames
    f = offset_margins_frame([m])
    assert list(f.columns) == list(OFFSET_MARGIN_COLUMNS) and f["upper_verified"].iloc[0] and not f["lower_verified"].iloc[0]
    assert not f["verified"].iloc[0] and f["upper"].iloc[0] == m.upper
    runs = offset_runs_frame([m])
    assert list(runs.columns) == list(OFFSET_RUN_COLUMNS) and len(runs) == len(m.runs)
    # each end's flag is what its own verification rows say (and a row exists for it)
    ver = runs[runs["role"] == "verification"]
    for bound in ("lower", "upper"):
        mine = ver[ver["bound"] == bound]
        assert bool(f[f"{bound}_verified"].iloc[0]) == bool(len(mine) and mine["agrees"].astype(bool).all())
    # independent route: the 0.95x / 1.05x starts written as a scenario's initial state, run by run_scenario
    x_ref, lam0, _ = offset_reference_state(loop, x0)
    for factor, reaches in ((0.95, True), (1.05, False)):
        x = offset_state(loop, x_ref, lam0, "distance", factor * m.upper)
        q = "[" + ", ".join(repr(float(c)) for c in x[:5]) + "]"
        run = run_scenario(load_scenario("orbit-circle-l0.5", ["actuators.u_max=20", "sim.t_final=10", f"initial.q={q}"]))
        ts = run.result.timeseries
        tail_dist = np.abs(ts.loc[ts["t"] >= 7.5, "dist"]).max()
        assert bool(run.result.status == "completed" and tail_dist <= 1e-3) is reaches, (factor, run.result.reason)


def test_without_saturation_the_offset_is_not_lost(saturated):
    # the ideal actuator: the exactly linearized loop converges from the same outward start
    sc, loop, x0, sim = saturated
    ideal = replace(loop, actuator=Actuator())
    (m,) = offset_margins(ideal, x0, sim_options=sim,
                          options=OffsetOptions(quantities=("distance",), distance_max=1.0, scan=1, horizon=8.0, tail=2.0))
    assert not m.lower_bounded and not m.upper_bounded and m.upper == 1.0 and m.lower == -1.0
    assert m.verification == () and not m.verified and not m.lower_verified and not m.upper_verified
    assert all(r.reaches for r in m.runs)


def test_a_reference_start_that_does_not_reach_gives_no_margin(saturated):
    # u_max below what the orbit needs (2.4 N m on u1): even the start on the path does not stay on it
    sc, loop, x0, sim = saturated
    weak = replace(loop, actuator=Actuator(u_max=(0.5, 0.5, 0.5, 0.5)))
    (m,) = offset_margins(weak, x0, sim_options=sim,
                          options=OffsetOptions(quantities=("heading",), scan=1, horizon=8.0, tail=2.0))
    (ref,) = [r for r in m.runs if r.role == "reference"]
    assert not ref.reaches and len(m.runs) == 1
    assert m.lower == 0.0 and m.upper == 0.0 and m.lower_bounded and m.upper_bounded
    assert m.upper_type.startswith("the reference start does not reach the path") and not m.verified


@pytest.mark.slow
def test_cli_margins_writes_the_offset_margins(tmp_path, capsys):
    import pandas as pd

    from mmctl.cli import main

    out = tmp_path / "o"
    # the scenario's own start (1.9 m outside) is lost under u_max = 20: no orbit, the offsets still run ('auto')
    assert main(["margins", "orbit-circle-l0.5", "--set", "actuators.u_max=20", "--set", "sim.t_final=8", "--delay", "none",
                 "--channels", "none", "--offset-heading", "0.5", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "offset     initial distance" in text and "offset     initial heading" in text
    f = pd.read_csv(out / "offset_margins.csv")
    dist = f[f["quantity"] == "initial distance"].iloc[0]
    assert bool(dist["upper_bounded"]) and 0.5 < dist["upper"] < 1.0 and bool(dist["upper_verified"])
    head = f[f["quantity"] == "initial heading"].iloc[0]
    assert not head["lower_bounded"] and head["lower"] == -0.5 and head["upper_type"] == "not lost within [0, 0.5] rad"
    runs = pd.read_csv(out / "offset_runs.csv")
    assert len(runs) == f["runs"].sum()
    ver = runs[runs["role"] == "verification"]
    assert len(ver) == 2 and ver["agrees"].astype(bool).all()
    cols = pd.read_csv(out / "columns.csv")
    mine = cols[cols["file"].isin(["offset_margins.csv", "offset_runs.csv"])]
    assert len(mine) == len(OFFSET_MARGIN_COLUMNS) + len(OFFSET_RUN_COLUMNS) and (mine["unit"] != "?").all()


def test_cli_offsets_off_without_an_orbit_is_bad_input(tmp_path, capsys):
    from mmctl.cli import main

    assert main(["margins", "orbit-circle-l0.5", "--set", "actuators.u_max=20", "--set", "sim.t_final=3", "--channels", "none",
                 "--offsets", "off", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no periodic orbit" in err[0]


@pytest.mark.slow
def test_report_robustness_section_has_the_offset_margins(tmp_path):
    import pandas as pd

    from mmctl.cli import main

    out = tmp_path / "r"
    rc = main(["report", "orbit-circle-l0.5", "--out", str(out), "--quiet", "--robustness", "on", "--orbit", "off",
               "--set", "actuators.u_max=20", "--set", "sim.t_final=8"])
    assert rc in (0, 3)
    f = pd.read_csv(out / "robustness_offsets.csv")
    assert list(f["quantity"]) == ["initial distance", "initial heading"]
    dist = f.iloc[0]
    assert bool(dist["upper_bounded"]) and 0.5 < dist["upper"] < 1.0 and bool(dist["upper_verified"])
    runs = pd.read_csv(out / "robustness_offset_runs.csv")
    assert len(runs) == f["runs"].sum()
    html = (out / "index.html").read_text(encoding="utf-8")
    assert 'id="table-robustness-offsets"' in html and 'id="table-robustness-offset-verification"' in html


def test_report_offsets_not_applicable_without_saturation():
    from mmctl.report.review import ReviewOptions, review

    s = load_scenario("orbit-circle-l0.5", ["sim.t_final=2"])
    rv = review(s, options=ReviewOptions(orbit="off", zero_dynamics=False, robustness="off"))
    assert rv.sections["robustness_offsets"].status == "not applicable"
    assert "robustness_offsets.csv" not in rv.frames


def test_offset_starts_of_a_rate_limited_loop_have_the_actuator_at_rest():
    from mmctl.actuation import ActuatedLoop

    sc = load_scenario("orbit-circle-l0.5", ["actuators.u_max=20", "actuators.rate_max=200"])
    loop = build_closed_loop(sc)
    assert isinstance(loop, ActuatedLoop)
    x_ref, lam0, _ = offset_reference_state(loop, initial_state(sc, loop))
    nb = loop.n_base_states
    for quantity, value in (("distance", 0.4), ("heading", -1.0)):
        x = offset_state(loop, x_ref, lam0, quantity, value)
        assert x.shape == (loop.n_states,)
        np.testing.assert_allclose(x[nb:], np.clip(loop.command(x[:nb]), -20.0, 20.0), rtol=1e-12)
        if quantity == "distance":
            assert _circle_distance(loop, x) == pytest.approx(value, abs=1e-12)


@pytest.mark.slow
def test_rate_limit_enters_the_offset_margin():
    # the same outward search with and without a rate limit on top of u_max = 20
    sc = load_scenario("orbit-circle-l0.5", ["actuators.u_max=20", "actuators.rate_max=200"])
    loop = build_closed_loop(sc)
    opts = OffsetOptions(quantities=("distance",), distance_max=1.0, scan=1, horizon=8.0, tail=2.0)
    (limited,) = offset_margins(loop, initial_state(sc, loop), sim_options=sim_options(sc), options=opts)
    assert limited.rate_max == (200.0,) * 4 and offset_margins_frame([limited])["rate_max"].iloc[0] == "200,200,200,200"
    assert limited.upper_bounded and limited.upper_verified, [v.evidence for v in limited.verification]
    plain = build_closed_loop(load_scenario("orbit-circle-l0.5", ["actuators.u_max=20"]))
    (sat_only,) = offset_margins(plain, initial_state(sc, plain), sim_options=sim_options(sc), options=opts)
    # measured: 0.945 m with the rate limit, 0.902 m without (the slew limit softens the saturated transient);
    # the difference is well above the bisection's resolution
    assert sat_only.upper_bounded and abs(limited.upper - sat_only.upper) > 3 * opts.rel_tol * sat_only.upper


def test_a_slow_rate_limit_loses_even_the_start_on_the_path():
    # rate_max = 100 N/s with u_max = 20: the start on the path, at rest, already loses the decoupling
    sc = load_scenario("orbit-circle-l0.5", ["actuators.u_max=20", "actuators.rate_max=100"])
    loop = build_closed_loop(sc)
    (m,) = offset_margins(loop, initial_state(sc, loop), sim_options=sim_options(sc),
                          options=OffsetOptions(quantities=("distance",), scan=1, horizon=8.0, tail=2.0))
    (ref,) = m.runs
    assert ref.role == "reference" and not ref.reaches and ref.outcome.startswith("stopped: ")
    assert m.lower == m.upper == 0.0 and m.upper_type.startswith("the reference start does not reach the path")
