"""Accuracy gates of every Floquet result (issue 12): trivial multiplier, Liouville, doubling spread.

A verdict near 1 whose gates do not hold is "undecided", never stable or unstable; doubling the
monodromy's sub-intervals changes no reported exponent (single modes, block means) by more than
1e-8 on the bundled orbit scenarios.
"""

import math

import numpy as np
import pytest

from mmctl.analysis.floquet import FloquetOptions, floquet_analysis
from mmctl.analysis.orbits import analyze_orbit
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario

TWO_PI = 2.0 * math.pi


def orbit_of(name):
    run = run_scenario(load_scenario(name))
    return analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, name=run.name)


def weak_hopf(eps):
    # x' = x (eps - r^2) - y, y' = y (eps - r^2) + x: cycle r = sqrt(eps), radial exponent -2 eps
    def f(t, X):
        X = np.asarray(X, dtype=float)
        x, y = X[..., 0], X[..., 1]
        g = eps - (x * x + y * y)
        return np.stack([x * g - y, y * g + x], axis=-1)
    return f


def test_gates_hold_on_a_resolved_orbit():
    eps = 0.5
    res = floquet_analysis(weak_hopf(eps), TWO_PI, [math.sqrt(eps), 0.0])
    g = res.gates
    assert g.hold, g.line()
    assert g.magnus_steps == (res.factors.magnus_steps, 2 * res.factors.magnus_steps)
    assert g.trivial_distance < 1e-9 and g.liouville_relative < 1e-10 and g.doubling_spread < 1e-9
    assert res.stability == "stable" and res.orbitally_stable
    assert res.exponents[res.transverse][0].real == pytest.approx(-2 * eps, abs=1e-9)
    assert set(g.as_dict()) >= {"gate_trivial_distance", "gate_liouville_relative", "gate_doubling_spread", "gates_hold"}


def test_undecided_near_one_when_the_gates_fail():
    # radial exponent -2e-3: log|mu| = -0.0126, near 1.  Two Magnus steps per period cannot resolve the orbit:
    # the gates fail and the verdict must not be "stable"
    eps = 1e-3
    coarse = floquet_analysis(weak_hopf(eps), TWO_PI, [math.sqrt(eps), 0.0], options=FloquetOptions(magnus_steps=2))
    assert not coarse.gates.hold
    assert coarse.stability == "undecided" and not coarse.orbitally_stable
    fine = floquet_analysis(weak_hopf(eps), TWO_PI, [math.sqrt(eps), 0.0])
    assert fine.gates.hold and fine.stability == "stable"
    assert fine.max_transverse_real == pytest.approx(-2 * eps, abs=1e-9)


def test_far_from_one_a_failed_gate_does_not_hide_the_verdict():
    # radial exponent -2: |mu| = e^{-4 pi}; a loose gate tolerance fails, the verdict stands (far from 1)
    eps = 1.0
    res = floquet_analysis(weak_hopf(eps), TWO_PI, [1.0, 0.0], options=FloquetOptions(doubling_gate=1e-30, liouville_gate=1e-30))
    assert not res.gates.hold
    assert res.stability == "stable"


def test_orbit_analysis_prints_and_records_the_gates():
    res = orbit_of("orbit-circle-l0.5")
    assert res.checks["gates_hold"] is True
    assert res.checks["stability"] == "stable"
    assert res.checks["gate_doubling_spread"] < 1e-8
    assert any(line.startswith("gates ") and "hold" in line for line in res.report_lines())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["orbit-circle-l0.5", "orbit-circle-l0.7", "orbit-circle-position-l0.5",
                                  "orbit-ellipse-l0.5", "orbit-ellipse-l0.7"])
def test_doubling_changes_no_reported_exponent(name):
    res = orbit_of(name)
    assert res.has_orbit, res.verdict
    fl = res.floquet
    assert fl.gates.magnus_steps[1] == 2 * fl.gates.magnus_steps[0]
    # single modes' exponents and block means (a defective block's members split by sqrt(error), see the gate's doc)
    assert fl.gates.doubling_spread <= 1e-8, fl.gates.line()
    # recomputed independently with twice the steps: the same reported values
    fine = floquet_analysis(res.space.field, res.period, res.x0, orbit=res.shooting.orbit,
                            options=FloquetOptions(magnus_steps=2 * fl.factors.magnus_steps, check_doubling=False))
    assert fine.blocks == fl.blocks
    for a, b in fl.blocks:
        if b - a == 1:
            assert abs(fine.exponents[a] - fl.exponents[a]) <= 1e-8
        else:
            assert abs(np.mean(fine.exponents[a:b].real) - np.mean(fl.exponents[a:b].real)) <= 1e-8
