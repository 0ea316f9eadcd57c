"""The doubling step rule of FloquetOptions.method = "auto" for stiff loops (Magnus checked by doubling, then implicit).

Independent routes: a linear periodic system whose monodromy is known in closed form (a rotating frame, as in
tests/test_floquet_implicit.py) with an actuator-lag row whose coupling makes ||A|| >> the spectral radius (the
norm step rule refuses Magnus); the implicit (Radau IIA) route; on the rate-limited orbit (slow) the forced
implicit route.
"""

import numpy as np
import pytest

from mmctl.analysis.floquet import (FloquetOptions, StiffVariationalEquation, _match_spread, _reported, floquet_analysis,
                                    monodromy_factors)
from mmctl.errors import MmctlInputError
from periodic_systems import TWO_PI, rotating_lag_system  # tests/periodic_systems.py



def lag_system(fast=-1.0e3, gain=1.0e5, turns=1, a0=(6.0, -8.0)):
    """The rotating frame with a lag row of large command gain (:func:`periodic_systems.rotating_lag_system`,
    omega = 2 pi turns, T = 1): the third exponent is ``fast``, while ||A|| ~ gain (1e5: the norm rule asks
    T ||A|| / 0.5 = 2e5 Magnus steps, more than the default max_magnus_steps = 1e5) and the spectral radius is
    |fast| (the implicit route: 2e4 steps)."""
    return rotating_lag_system(fast, gain=gain, omega=TWO_PI * turns, a0=a0)


def _analyse(f, A_of, **opts):
    return floquet_analysis(f, 1.0, np.zeros(3), orbit=lambda t: np.zeros((3, np.size(t))), jacobian=lambda t, X: A_of(t),
                            options=FloquetOptions(**opts))


def _closed_form_error(res, slow, fast):
    """Largest distance of the exponents to the closed form (imaginary parts modulo 2 pi / T)."""
    return _match_spread(res.exponents, np.concatenate([slow, [fast]]), 1.0)


def test_auto_takes_the_doubling_rule_on_a_stiff_lag_and_matches_the_closed_form_and_the_implicit_route():
    f, A_of, slow = lag_system()
    assert np.all(np.isreal(slow))
    # the norm rule refuses Magnus here (forced Magnus: the refusal, as before the rule)
    with pytest.raises(StiffVariationalEquation) as info:
        _analyse(f, A_of, method="magnus")
    assert info.value.steps > FloquetOptions().max_magnus_steps
    # (the rule starts at 128 steps here, 512 by default: the periodic QR over the factors is the cost of a test)
    res = _analyse(f, A_of, doubling_start=128)
    fac, gates = res.factors, res.gates
    assert fac.method == "magnus-doubling" and gates.method == "magnus-doubling"
    # the rule starts at doubling_start and the result is the finer product of the first pair that holds
    assert fac.doubling_steps[0] == 128 and fac.magnus_steps == fac.doubling_steps[-1]
    assert gates.magnus_steps == tuple(fac.doubling_steps[-2:]) and gates.doubled
    assert gates.doubling_spread == fac.doubling_spreads[-1] <= FloquetOptions().doubling_gate
    assert gates.rule_steps == fac.doubling_steps and gates.hold, gates.line()
    assert "doubling step rule from 128" in gates.line()
    # the Schur decomposition the rule computed is the result's (not recomputed)
    assert res.schur is fac.schur
    # the closed form: slow exponents and the lag's own (e^{-1000} per period, kept as a sum of logarithms)
    assert _closed_form_error(res, slow, -1.0e3) <= 1e-8
    imp = _analyse(f, A_of, method="implicit")
    assert imp.factors.method == "implicit" and imp.factors.doubling_steps == ()
    # the implicit route's own error on the fast exponent is ~4e-8 (relative 4e-11): the slow ones to 1e-8
    assert _match_spread(_reported(res.exponents, res.blocks), _reported(imp.exponents, imp.blocks), 1.0) <= 1e-7
    np.testing.assert_allclose(np.sort(res.exponents.real)[::-1][:2], np.sort(imp.exponents.real)[::-1][:2], atol=1e-8,
                               rtol=0)


#: A strong, faster-rotating slow block (3 turns, ||A0|| = 25): the Magnus error is visible at 64 .. 256 steps.
FAST_TURNS = {"turns": 3, "a0": (19.0, -25.0)}


def test_the_rule_doubles_while_the_spread_exceeds_the_gate():
    f, A_of, slow = lag_system(**FAST_TURNS)
    assert np.all(np.isreal(slow))
    res = _analyse(f, A_of, doubling_start=64)
    fac = res.factors
    assert fac.method == "magnus-doubling" and len(fac.doubling_steps) >= 3
    assert fac.doubling_steps == tuple(64 * 2 ** k for k in range(len(fac.doubling_steps)))
    sp = fac.doubling_spreads
    assert all(s > 1e-6 for s in sp[:-1]) and sp[-1] <= 1e-6
    assert all(30.0 < a / b < 100.0 for a, b in zip(sp[:-1], sp[1:]))  # the order-6 convergence of the pairs (64)
    # the finer product's own error is about the last spread / 63
    assert _closed_form_error(res, slow, -1.0e3) <= sp[-1]


def test_a_rule_that_never_holds_falls_back_to_the_implicit_route():
    f, A_of, slow = lag_system(**FAST_TURNS)
    # a cap below the count where the rule holds: the implicit route, the rule's attempts recorded
    capped = _analyse(f, A_of, doubling_start=64, max_doubling_magnus_steps=256)
    cf = capped.factors
    assert cf.method == "implicit" and cf.magnus_steps == 0 and cf.implicit_steps > 0
    assert cf.doubling_steps == (64, 128, 256) and all(s > 1e-6 for s in cf.doubling_spreads)
    assert capped.gates.method == "implicit" and capped.gates.implicit_steps[1] == 2 * cf.implicit_steps
    assert capped.gates.rule_steps == cf.doubling_steps
    assert capped.gates.hold and "did not hold 64 -> 256" in capped.gates.line()
    assert _closed_form_error(capped, slow, -1.0e3) <= 1e-7

def test_the_memory_bound_caps_the_rule():
    # max_magnus_steps (the Jacobians held at once) caps the rule too: 1000 < 2 x 512, no Magnus product at all
    f, A_of, _ = lag_system()
    mem = monodromy_factors(f, 1.0, np.zeros(3), orbit=lambda t: np.zeros((3, np.size(t))), jacobian=lambda t, X: A_of(t),
                            options=FloquetOptions(max_magnus_steps=1000))
    assert mem.method == "implicit" and mem.doubling_steps == ()


def test_explicit_methods_and_non_stiff_loops_are_untouched():
    f, A_of, slow = lag_system(gain=1.0e3)  # ||A|| ~ 1.4e3: the norm rule asks 2.8e3 steps, no refusal
    res = _analyse(f, A_of, check_doubling=False)
    assert res.factors.method == "magnus" and res.factors.doubling_steps == () and res.gates.rule_steps == ()
    assert res.factors.magnus_steps >= 2800 and not res.gates.doubled
    ref = _analyse(f, A_of, method="magnus", check_doubling=False)
    np.testing.assert_array_equal(res.exponents, ref.exponents)
    f, A_of, _ = lag_system()
    imp = _analyse(f, A_of, method="implicit", check_doubling=False)
    assert imp.factors.method == "implicit" and imp.factors.doubling_steps == ()
    # a given step count is kept by auto however stiff
    fixed = _analyse(f, A_of, magnus_steps=700, check_doubling=False)
    assert fixed.factors.method == "magnus" and fixed.factors.magnus_steps == 700


def test_the_rule_pair_is_reported_without_check_doubling():
    # the rule's pair is how the step count was chosen: the gate is there at no cost, nothing is computed again
    f, A_of, _ = lag_system()
    res = _analyse(f, A_of, check_doubling=False, doubling_start=64)
    assert res.factors.method == "magnus-doubling" and res.gates.doubled and res.gates.hold
    assert res.gates.magnus_steps == (64, 128)


@pytest.mark.parametrize("bad", [{"doubling_start": 0}, {"doubling_start": -512}, {"doubling_start": 512.0},
                                 {"doubling_start": True}, {"doubling_start": None},
                                 {"max_doubling_magnus_steps": 0}, {"max_doubling_magnus_steps": 1.5e4},
                                 {"max_doubling_magnus_steps": False}, {"max_doubling_magnus_steps": "16384"}])
def test_doubling_rule_options_are_validated(bad):
    with pytest.raises(MmctlInputError, match="floquet." + next(iter(bad))):
        FloquetOptions(**bad)


@pytest.mark.slow
def test_rate_limited_orbit_auto_takes_the_doubling_rule_and_equals_the_implicit_route():
    # ~2-4 min on a loaded 2-core machine (the forced implicit route with its doubling dominates)
    # the stiff loop (K = 200 1/s, max||A|| ~ 4.8e4 1/s: the norm rule asks ~6e5 Magnus steps); the scenario starts ON
    # its orbit (T = 2 pi, periodic to 1e-9: tests/test_rate_limited_orbit.py)
    from mmctl.analysis.floquet import integrate_orbit
    from mmctl.analysis.orbits import OrbitSpace
    from mmctl.assemble import build_closed_loop, initial_state
    from mmctl.scenario import load_scenario

    sc = load_scenario("orbit-circle-l0.5-rate-limit")
    loop = build_closed_loop(sc)
    X0 = initial_state(sc, loop)
    space = OrbitSpace.from_loop(loop, X0)
    x0, T = space.reduce(X0), TWO_PI
    orbit, _ = integrate_orbit(space.field, T, x0)
    auto = floquet_analysis(space.field, T, x0, orbit=orbit)
    assert auto.factors.method == "magnus-doubling" and auto.gates.method == "magnus-doubling"
    assert auto.gates.doubled and auto.gates.hold, auto.gates.line()
    imp = floquet_analysis(space.field, T, x0, orbit=orbit, options=FloquetOptions(method="implicit"))
    assert imp.factors.method == "implicit" and imp.gates.hold, imp.gates.line()
    assert auto.blocks == imp.blocks
    assert _match_spread(_reported(auto.exponents, auto.blocks), _reported(imp.exponents, imp.blocks), T) <= 1e-7
    assert auto.stability == imp.stability == "stable"
