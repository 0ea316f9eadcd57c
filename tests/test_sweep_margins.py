"""The sweep's ``margins`` analysis: per member the orbit's nonlinear input gain and delay margins.

The slow test runs a two-member sweep over the total arm length L on the circle r = 1.9
(``orbit-circle-l0.5``): L = 1 has a stable orbit, L = 2.2 > r has none (the orbit is lost at
L = r).  Its columns are checked against :func:`gain_margins` / :func:`delay_margins` called
directly on the member's own loop (their own orbit analysis, not the sweep's).
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mmctl.errors import MmctlInputError
from mmctl.sweep import parse_sweep, run_sweep
from mmctl.sweep.evaluate import MARGIN_COLUMNS, ChunkJob, evaluate_chunk
from mmctl.sweep.members import build_members

BASE = "orbit-circle-l0.5"
AXIS = {"name": "L", "fields": ["robot.l1", "robot.l2"], "scale": [0.5, 0.5], "values": [1.0, 2.2]}


def spec(**extra) -> dict:
    return {"name": "margins", "base": BASE, "chunk_size": 1, "axis": [AXIS], **extra}


# ----------------------------------------------------------------------------- the sweep file (fast)


def test_margins_is_an_analysis_and_its_metrics_can_be_required():
    s = parse_sweep(spec(analyses=["margins"], requirements={"min": {"margin_delay": 0.02, "margin_gain_upper": 2.0},
                                                              "max": {"margin_gain_lower": 0.5}}))
    assert s.analyses == ("simulate", "margins")
    assert s.requirements.min == (("margin_delay", 0.02), ("margin_gain_upper", 2.0))
    assert s.requirements.max == (("margin_gain_lower", 0.5),)


@pytest.mark.parametrize("extra, field", [
    ({"analyses": ["orbit"], "requirements": {"min": {"margin_delay": 0.02}}}, "requirements.min.margin_delay"),
    ({"requirements": {"max": {"margin_gain_lower": 0.5}}}, "requirements.max.margin_gain_lower"),
    ({"analyses": ["margins"], "requirements": {"min": {"margin_status": 1.0}}}, "requirements.min.margin_status"),
    ({"analyses": ["margins", "margin"]}, "analyses[1]"),
    ({"analyses": "margins"}, "analyses"),
])
def test_bad_margins_entries_name_the_field(extra, field):
    with pytest.raises(MmctlInputError) as err:
        parse_sweep(spec(**extra))
    assert err.value.field == field and "\n" not in str(err.value)


# ----------------------------------------------------------------------------- the adapter's wiring (fast)


def test_one_orbit_analysis_serves_orbit_and_margins_and_starts_both_margins(monkeypatch):
    """Stubbed analyses: the adapter calls analyze_orbit once per member, hands that object to both
    margins as ``start`` with the options the brief fixes, and copies their values unchanged."""
    import mmctl.analysis.margins as margins
    import mmctl.analysis.orbits as orbits
    from mmctl.analysis.margins import DelayOptions, MarginOptions

    calls = {"orbit": [], "gain": [], "delay": []}
    stable = SimpleNamespace(orbitally_stable=True, max_transverse_real=-0.5)

    def fake_orbit(loop, x0, **kw):
        oa = SimpleNamespace(status="orbit", has_orbit=True, floquet=stable, period=2 * math.pi, checks={},
                             verdict="stub", loop=loop)
        calls["orbit"].append(oa)
        return oa

    def fake_gain(loop, x0, *, sim_options=None, options=None, start=None, progress=None):
        calls["gain"].append((start, options))
        return [SimpleNamespace(lower=0.125 * loop.plant.l1, lower_type="torus", upper=5.0, upper_type="none in range",
                                verified=True)]

    def fake_delay(loop, x0, *, point="input", sim_options=None, options=None, start=None, progress=None):
        calls["delay"].append((start, point, options))
        return SimpleNamespace(upper=0.0625 * loop.plant.l1, upper_type="torus", verified=False)

    monkeypatch.setattr(orbits, "analyze_orbit", fake_orbit)
    monkeypatch.setattr(margins, "gain_margins", fake_gain)
    monkeypatch.setattr(margins, "delay_margins", fake_delay)
    s = parse_sweep(spec(analyses=["orbit", "margins"], set={"sim.t_final": 0.5}))
    members = tuple(build_members(s))
    job = ChunkJob(chunk=0, base=s.base, members=members, analyses=s.analyses, metrics=("status", "reason"), route="single")
    rows = evaluate_chunk(job)["rows"]
    assert len(calls["orbit"]) == len(members) == 2
    assert [c[0] for c in calls["gain"]] == calls["orbit"] and [c[0] for c in calls["delay"]] == calls["orbit"]
    assert all(o.channels == ("all",) and o.gain_range == MarginOptions().gain_range for _, o in calls["gain"])
    assert all(p == "input" and o.orders == (2, 4) and o.delay_max == DelayOptions().delay_max for _, p, o in calls["delay"])
    for row, oa in zip(rows, calls["orbit"]):
        l1 = oa.loop.plant.l1
        assert l1 == pytest.approx(0.5 * row["L"])
        assert set(MARGIN_COLUMNS) <= set(row) and row["margin_status"] == "ok"
        assert row["margin_gain_lower"] == 0.125 * l1 and row["margin_delay"] == 0.0625 * l1
        assert row["margin_gain_upper_type"] == "none in range" and row["margin_gain_verified"]
        assert not row["margin_delay_verified"] and row["orbit_verdict"] == "stub"


def test_a_margin_that_raises_is_an_error_status_and_the_other_is_kept(monkeypatch):
    import mmctl.analysis.margins as margins
    import mmctl.analysis.orbits as orbits

    stable = SimpleNamespace(orbitally_stable=True, max_transverse_real=-0.5)
    monkeypatch.setattr(orbits, "analyze_orbit", lambda loop, x0, **kw: SimpleNamespace(
        status="orbit", has_orbit=True, floquet=stable, period=1.0, checks={}, verdict="stub"))
    monkeypatch.setattr(margins, "gain_margins", lambda *a, **k: [SimpleNamespace(
        lower=0.25, lower_type="fold", upper=3.0, upper_type="torus", verified=True)])

    def broken(*a, **k):
        raise RuntimeError("shooting diverged")

    monkeypatch.setattr(margins, "delay_margins", broken)
    s = parse_sweep({**spec(analyses=["margins"], set={"sim.t_final": 0.5}), "axis": [{**AXIS, "values": [1.0]}]})
    job = ChunkJob(chunk=0, base=s.base, members=tuple(build_members(s)), analyses=s.analyses, metrics=("status", "reason"))
    (row,) = evaluate_chunk(job)["rows"]
    assert row["margin_status"] == "error: delay: RuntimeError: shooting diverged"
    assert row["margin_gain_lower"] == 0.25 and row["margin_gain_upper"] == 3.0
    assert math.isnan(row["margin_delay"]) and not row["margin_delay_verified"] and row["margin_delay_type"] == ""
    assert "orbit_status" not in row  # margins alone add no orbit columns


def test_no_margins_around_an_unstable_orbit_nor_for_an_invalid_member(monkeypatch):
    """An orbit that is not orbitally stable: NaN margins, status unstable-orbit, neither margin called;
    an invalid member (negative arm length): not-run."""
    import mmctl.analysis.margins as margins
    import mmctl.analysis.orbits as orbits

    unstable = SimpleNamespace(orbitally_stable=False, max_transverse_real=0.3)
    monkeypatch.setattr(orbits, "analyze_orbit", lambda loop, x0, **kw: SimpleNamespace(
        status="orbit", has_orbit=True, floquet=unstable, period=1.0, checks={}, verdict="unstable stub"))

    def never(*a, **k):
        raise AssertionError("a margin was computed around an unstable orbit")

    monkeypatch.setattr(margins, "gain_margins", never)
    monkeypatch.setattr(margins, "delay_margins", never)
    s = parse_sweep({**spec(analyses=["margins"], set={"sim.t_final": 0.5}), "axis": [{**AXIS, "values": [1.0, -1.0]}]})
    job = ChunkJob(chunk=0, base=s.base, members=tuple(build_members(s)), analyses=s.analyses, metrics=("status", "reason"))
    unstable_row, invalid_row = evaluate_chunk(job)["rows"]
    assert unstable_row["margin_status"] == "unstable-orbit"
    assert invalid_row["status"] == "invalid" and invalid_row["margin_status"].startswith("not-run: ")
    for row in (unstable_row, invalid_row):
        assert np.isnan([row["margin_gain_lower"], row["margin_gain_upper"], row["margin_delay"]]).all()
        assert not row["margin_gain_verified"] and not row["margin_delay_verified"]


# ----------------------------------------------------------------------------- the real margins (slow)


@pytest.mark.slow
def test_sweep_margins_equal_the_margins_of_each_members_loop(tmp_path):
    """L = 1: the columns equal gain_margins / delay_margins on the member's loop, started from their own
    orbit analysis; L = 2.2 > r = 1.9: no orbit, NaN margins, status no-orbit."""
    from mmctl.analysis.margins import DelayOptions, MarginOptions, delay_margins, gain_margins
    from mmctl.assemble import initial_state, sim_options
    from mmctl.run import run_scenario
    from mmctl.scenario import load_scenario

    s = spec(analyses=["orbit", "margins"], requirements={"min": {"margin_delay": 0.0}})
    frame = run_sweep(s, out=tmp_path, workers=1, progress=False)
    assert list(frame["L"]) == [1.0, 2.2] and (frame["status"] == "completed").all()
    ok, lost = frame.iloc[0], frame.iloc[1]

    members = build_members(parse_sweep(s))
    scenario = load_scenario(BASE, members[0].overrides)
    run = run_scenario(scenario)
    x0, sim = initial_state(scenario, run.loop), sim_options(scenario)
    g = gain_margins(run.loop, x0, sim_options=sim, options=MarginOptions(channels=("all",)))[0]
    d = delay_margins(run.loop, x0, point="input", sim_options=sim, options=DelayOptions(orders=(2, 4)))
    assert ok["margin_status"] == "ok" and ok["orbit_stable"]
    # another transient to the same orbit (the direct calls find their own): the margins agree far inside the
    # continuation's and the bracket's tolerances (rel_tol 1e-5)
    assert ok["margin_gain_lower"] == pytest.approx(g.lower, rel=1e-7)
    assert ok["margin_gain_upper"] == pytest.approx(g.upper, rel=1e-7)
    assert (ok["margin_gain_lower_type"], ok["margin_gain_upper_type"]) == (str(g.lower_type), str(g.upper_type))
    assert ok["margin_delay"] == pytest.approx(d.upper, rel=1e-7) and ok["margin_delay_type"] == str(d.upper_type)
    assert bool(ok["margin_gain_verified"]) == g.verified and bool(ok["margin_delay_verified"]) == d.verified
    assert 0 < ok["margin_gain_lower"] < 1 < ok["margin_gain_upper"] and ok["margin_delay"] > 0

    assert lost["orbit_status"] == "no-orbit" and not lost["orbit_stable"]
    assert lost["margin_status"] == "no-orbit"
    assert np.isnan([lost["margin_gain_lower"], lost["margin_gain_upper"], lost["margin_delay"]]).all()
    assert not lost["margin_gain_verified"] and not lost["margin_delay_verified"]
    # the requirement on the margin: a member without margins does not meet it
    assert list(frame["meets_requirements"]) == [True, False]
    from mmctl.sweep.runner import summary_text
    assert "margins    1 of 2 members with margins (1 verified), 1 without" in summary_text(frame)
    # the members table on disk keeps the columns (text, bool, float)
    import pandas as pd
    disk = pd.read_csv(tmp_path / "members.csv", keep_default_na=False)
    assert disk.loc[1, "margin_status"] == "no-orbit" and disk.loc[0, "margin_gain_upper_type"] == str(g.upper_type)
    for metric in ("margin_gain_lower", "margin_gain_upper", "margin_delay"):  # the margins against the axis
        assert (tmp_path / f"{metric}_vs_L.svg").stat().st_size > 1000


def test_a_margin_bound_needs_the_margin_verified():
    """A member meets a bound on a nonlinear margin only when that margin's verification runs agree (as the
    report's min_gain_margin / min_delay_margin); other bounds are untouched."""
    import pandas as pd

    from mmctl.sweep.review import member_checks

    members = pd.DataFrame({"status": ["completed"] * 3, "margin_delay": [0.05, 0.05, 0.01],
                            "margin_delay_verified": [True, False, True], "margin_gain_lower": [0.13, 0.13, 0.13],
                            "margin_gain_verified": [True, True, False], "e_pf": [0.1, 0.1, 0.1]})
    req = SimpleNamespace(completed=False, orbit_stable=False, max=(("margin_gain_lower", 0.2), ("e_pf", 1.0)),
                          min=(("margin_delay", 0.02),))
    checks = member_checks(members, req)
    assert list(checks["margin_delay >= 0.02"]) == [True, False, False]  # unverified, then too small
    assert list(checks["margin_gain_lower <= 0.2"]) == [True, True, False]  # the third's gain margin is not verified
    assert checks["e_pf <= 1"].all()
