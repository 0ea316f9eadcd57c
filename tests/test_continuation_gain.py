"""Continuation in the actuator's gain and delay, scenario fields of ``[actuators]`` (issue 12).

The input gain k scales the force the plant receives (sat(k u), u of Eq. (2.27)).  On
orbit-circle-l0.5 the orbit loses stability through a torus (a complex pair of multipliers
through the unit circle) as k decreases; the continuation in the scenario field must find the
same k as the margins' own family (:func:`mmctl.analysis.margins.gain_margins`, which replaces
the actuator's gain in the built loop), and a simulation 10 % either side must converge inside
and not outside (an independent route: the nonlinear returns, no Floquet exponents).

Each continuation starts ON the nominal orbit (the transient from the scenario's start leaves
the domain at such low gains) and spans a narrow range around the boundary.
"""

import math

import numpy as np
import pytest

from mmctl.analysis.continuation import ContinuationOptions, continue_orbit, loop_family_orbits
from mmctl.analysis.margins import verify_orbit_convergence
from mmctl.analysis.orbits import analyze_orbit
from mmctl.assemble import build_closed_loop
from mmctl.errors import MmctlInputError
from mmctl.families import ScenarioFamily, parse_fields
from mmctl.scenario import load_scenario

BASE = "orbit-circle-l0.5"
OPTS = ContinuationOptions(step=0.005, step_max=0.01)


def _on_orbit(loop_of, fam):
    """A full state on the nominal (k = 1) orbit."""
    nom = analyze_orbit(loop_of(1.0), fam.initial_state(1.0), sim_options=fam.sim_options(1.0))
    assert nom.has_orbit, nom.verdict
    return nom.space.full(nom.x0)


def _torus(loop_of, x_on, sim, a, b, name):
    problem_of, start, beyond = loop_family_orbits(loop_of, a, x_on, sim_options=sim, parameter_name=name)
    res = continue_orbit(problem_of, start.x0, start.period, a, b, parameter_name=name, options=OPTS, beyond_evidence=beyond)
    tori = [bd for bd in res.boundaries if bd.type == "torus"]
    assert len(tori) == 1, res.report_lines()
    (bd,) = tori
    # a complex pair through the unit circle: |mu| ~ 1 at an angle away from 0 and pi, stable before, unstable after
    assert abs(abs(bd.multiplier) - 1.0) < 1e-3 and 0.01 < abs(np.angle(bd.multiplier)) < math.pi - 0.01
    assert bd.side_before.stability == "stable" and bd.side_after.stability == "unstable"
    assert bd.side_before.gates.hold and bd.side_after.gates.hold
    return bd, problem_of


def _returns(problem, bd, k):
    """Verification by simulation at gain ``k``: started next to the boundary's orbit (1e-5 off, every
    component: u4 vanishes on this orbit, so a start exactly on it would stay there whatever k4)."""
    x = np.asarray(bd.side_before.x0, dtype=float) + 1e-5
    return verify_orbit_convergence(problem(k), x, bd.side_before.period, laps=8)


def _gain_torus(field, a, b):
    """The family in ``field`` (e.g. ``"actuators.gain"``), its torus continued from ``a`` to ``b``
    starting on the nominal orbit: ``(fam, sim, x_on, bd, problem_of)``."""
    fam = ScenarioFamily(BASE, parse_fields(field))
    sim = fam.sim_options(1.0)
    x_on = _on_orbit(fam.loop, fam)
    bd, problem_of = _torus(fam.loop, x_on, sim, a, b, fam.name)
    return fam, sim, x_on, bd, problem_of


def _assert_inside_not_outside(problem_of, bd):
    """By simulation: 10 % above the boundary's gain the returns contract, 10 % below they do not."""
    k = bd.parameter
    inside, outside = _returns(problem_of, bd, 1.1 * k), _returns(problem_of, bd, 0.9 * k)
    assert inside[0] and not outside[0], (inside[-1], outside[-1])


def _margins_loop_of(loop, channel, monkeypatch):
    """The family gain_margins continues in (its ``loop_of``), captured."""
    from mmctl.analysis import margins

    seen = {}
    monkeypatch.setattr(margins, "_margin_by_continuation", lambda loop_of, *a, label, **k: seen.setdefault(label, loop_of))
    margins.gain_margins(loop, None, options=margins.MarginOptions(channels=(channel,)))
    return next(iter(seen.values()))


@pytest.mark.slow
def test_all_channel_gain_torus_is_the_margins_boundary(monkeypatch):
    _, sim, x_on, bd, problem_of = _gain_torus("actuators.gain", 0.14, 0.125)
    k = bd.parameter
    # the margins' family on a loop whose OWN gain is 0.5: relative k, the same absolute gain 0.5 k_rel
    half = build_closed_loop(load_scenario(BASE, ["actuators.gain=0.5"]))
    rel_of = _margins_loop_of(half, "all", monkeypatch)
    bd_rel, _ = _torus(rel_of, x_on, sim, 0.28, 0.25, "relative k")
    assert 0.5 * bd_rel.parameter == pytest.approx(k, abs=1e-8)
    _assert_inside_not_outside(problem_of, bd)


@pytest.mark.slow
def test_channel_4_gain_torus_is_the_per_channel_margin(monkeypatch):
    fam, _, _, bd, problem_of = _gain_torus("actuators.gain[3]", 0.105, 0.098)
    k = bd.parameter
    assert fam.loop(k).actuator.gain[:3] == (1.0, 1.0, 1.0)
    # the margins' per-channel family is the same loop at every k (so the same continuation, the same boundary)
    loop_of = _margins_loop_of(build_closed_loop(load_scenario(BASE)), 3, monkeypatch)
    for kk in (0.098, k, 0.105):
        assert loop_of(kk) == fam.loop(kk)
    _assert_inside_not_outside(problem_of, bd)
    # the channel alone is less sensitive than all four together
    assert bd.parameter < 0.13


@pytest.mark.slow
def test_cli_continue_in_the_gain_finds_the_torus(tmp_path, capsys):
    import pandas as pd

    from mmctl.cli import main

    fam = ScenarioFamily(BASE, ("actuators.gain",))
    x_on = _on_orbit(fam.loop, fam)
    q, v = x_on[:5].tolist(), x_on[5:9].tolist()
    out = tmp_path / "c"
    rc = main(["continue", BASE, "--param", "actuators.gain", "--from", "0.14", "--to", "0.125", "--step", "0.005",
               "--step-max", "0.01", "--set", f"initial.q={q!r}", "--set", f"initial.v={v!r}", "--out", str(out)])
    assert rc == 0
    b = pd.read_csv(out / "boundaries.csv")
    assert b["type"].tolist() == ["torus"]
    assert b["stability_before"].iloc[0] == "stable" and b["stability_after"].iloc[0] == "unstable"
    row = b.iloc[0]
    assert abs(row["multiplier_abs"] - 1.0) < 1e-3 and 0.01 < abs(row["multiplier_angle"]) < math.pi - 0.01
    assert row["bracket_low"] <= row["parameter"] <= row["bracket_high"]
    assert row["bracket_high"] - row["bracket_low"] < 1e-5
    c = pd.read_csv(out / "continuation.csv")
    assert c["parameter"].iloc[0] == 0.14 and c["gates_hold"].all()
    assert "gain = [0.14, 0.14, 0.14, 0.14]" in (out / "scenario.toml").read_text()
    assert "torus" in capsys.readouterr().out


@pytest.mark.slow
def test_cli_continue_in_the_delay_finds_the_torus_of_the_delay_margins(tmp_path, capsys):
    """Continuation in actuators.delay (the Padé-2 loop: 21 states; Magnus steps by the doubling rule, periodic
    Schur) loses the orbit in a torus, and the margins' own route (eigenvalues of the
    monodromy matrix of the same Padé loop, shot again) confirms the sign change across it."""
    import pandas as pd

    from mmctl.analysis.margins import DelayOptions, _DelayFamily
    from mmctl.cli import main
    from mmctl.run import run_scenario

    out = tmp_path / "d"
    rc = main(["continue", BASE, "--param", "actuators.delay", "--set", "actuators.delay_order=2", "--from", "0.057",
               "--to", "0.061", "--step", "0.002", "--step-max", "0.002", "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    b = pd.read_csv(out / "boundaries.csv")
    lost = b[b["type"] == "torus"]
    assert len(lost) == 1, b
    d_star = float(lost["parameter"].iloc[0])
    assert 0.057 < d_star < 0.061 and lost["stability_before"].iloc[0] == "stable"
    c = pd.read_csv(out / "continuation.csv")
    assert c["gates_hold"].all() and (c["floquet_method"] == "magnus-doubling").all()
    assert "delay = 0.057" in (out / "scenario.toml").read_text()
    # the delay margins' route on either side of the boundary: 0.2 % inside stable, 0.2 % outside unstable
    run = run_scenario(load_scenario(BASE))
    start = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options)
    fam = _DelayFamily(run.loop, "input", start, DelayOptions(orders=(2,)))
    inside, outside = fam.evaluate(0.998 * d_star, 2), fam.evaluate(1.002 * d_star, 2)
    assert inside["converged"] and outside["converged"]
    assert inside["leading"] < 0 < outside["leading"], (inside["leading"], outside["leading"])
