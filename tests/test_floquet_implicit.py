"""The implicit (Radau IIA) monodromy route of stiff variational equations (FloquetOptions.method).

Independent routes: a linear periodic system whose monodromy is known in closed form (a rotating
frame) with a stiff non-normal block; the Magnus route on a non-stiff robot orbit; a finite-difference
monodromy of the full nonlinear rate-limited loop (slow).
"""

import math

import numpy as np
import pytest

from mmctl.analysis.floquet import FloquetOptions, _match_spread, _reported, floquet_analysis, monodromy_factors
from mmctl.errors import MmctlInputError
from periodic_systems import TWO_PI, rotating_lag_system  # tests/periodic_systems.py



def rotating_system(fast, omega=TWO_PI, a0=(6.0, -8.0)):
    """The unit-gain lag z' = fast (z - x_1) on the rotating frame (:func:`periodic_systems.rotating_lag_system`):
    the slow exponents sorted by real part, descending; the third exponent is ``fast``."""
    f, A_of, slow = rotating_lag_system(fast, omega=omega, a0=a0)
    return f, A_of, np.sort(slow.real)[::-1]


def _analyse(f, A_of, T, **opts):
    return floquet_analysis(f, T, np.zeros(3), orbit=lambda t: np.zeros((3, np.size(t))), jacobian=lambda t, X: A_of(t),
                            options=FloquetOptions(**opts))


def test_implicit_route_equals_the_closed_form_with_a_stiff_block():
    fast = -1.0e3
    f, A_of, slow = rotating_system(fast)
    assert np.all(np.abs(slow.imag if np.iscomplexobj(slow) else 0.0) == 0.0)
    res = _analyse(f, A_of, 1.0, method="implicit")
    assert res.factors.method == "implicit" and res.gates.method == "implicit"
    assert res.factors.magnus_steps == 0 and res.factors.implicit_steps >= 1000
    ex = np.sort(res.exponents.real)[::-1]
    np.testing.assert_allclose(ex[:2], slow, atol=1e-8, rtol=0)
    assert np.all(np.abs(res.exponents.imag) <= 1e-9)
    # the fast exponent itself (e^{-1000} is far below the floating-point range: kept as a sum of logs)
    assert abs(ex[2] - fast) <= 1e-6 * abs(fast)
    # the doubling gate doubles the Radau steps
    assert res.gates.implicit_steps == (res.factors.implicit_steps, 2 * res.factors.implicit_steps)
    assert res.gates.doubling_spread <= 1e-6 * abs(fast)
    assert "Radau IIA steps (implicit route)" in res.gates.line()


def test_auto_takes_the_implicit_route_only_where_magnus_is_refused():
    f, A_of, slow = rotating_system(-1.0e3)
    # Magnus: T max||A|| / step_norm ~ 2.8e3 steps: below the cap, auto keeps Magnus
    mag = _analyse(f, A_of, 1.0, check_doubling=False)
    assert mag.factors.method == "magnus" and mag.factors.magnus_steps > 0
    # with a cap below the steps Magnus needs, "magnus" refuses and "auto" goes implicit
    from mmctl.analysis.floquet import StiffVariationalEquation

    with pytest.raises(StiffVariationalEquation):
        _analyse(f, A_of, 1.0, method="magnus", max_magnus_steps=1000, check_doubling=False)
    auto = _analyse(f, A_of, 1.0, max_magnus_steps=1000, check_doubling=False)
    assert auto.factors.method == "implicit"
    np.testing.assert_allclose(np.sort(auto.exponents.real)[::-1][:2], slow, atol=1e-8, rtol=0)
    assert _match_spread(auto.exponents, mag.exponents, 1.0) <= 1e-3  # the fast exponent: relative 1e-6 (h |fast| = 0.25)
    # an explicit Magnus step count is kept by auto (no probe: the result is as before)
    fixed = _analyse(f, A_of, 1.0, magnus_steps=4000, max_magnus_steps=1000, check_doubling=False)
    assert fixed.factors.method == "magnus" and fixed.factors.magnus_steps == 4000


@pytest.mark.parametrize("bad", [{"method": "rk4"}, {"method": None}, {"implicit_steps": 0}, {"implicit_steps": 2.5},
                                 {"max_implicit_steps": 0}, {"implicit_step_radius": 0.0}, {"implicit_step_radius": math.inf}])
def test_implicit_options_are_validated(bad):
    with pytest.raises(MmctlInputError, match="floquet." + next(iter(bad))):
        FloquetOptions(**bad)


def test_the_implicit_step_cap_refuses_by_name():
    f, A_of, _ = rotating_system(-1.0e3)
    from mmctl.analysis.floquet import StiffVariationalEquation

    with pytest.raises(StiffVariationalEquation, match="implicit route") as info:
        monodromy_factors(f, 1.0, np.zeros(3), orbit=lambda t: np.zeros((3, np.size(t))), jacobian=lambda t, X: A_of(t),
                          options=FloquetOptions(method="implicit", max_implicit_steps=100))
    assert info.value.field == "floquet.max_implicit_steps"


@pytest.mark.slow
def test_implicit_route_gives_the_magnus_exponents_on_a_robot_orbit():
    # ~10-20 s (the orbit analysis, then 3522 + 7044 Radau steps)
    # a non-stiff orbit: the Magnus product (auto) and the forced implicit route, same orbit and Jacobians
    from mmctl.analysis.orbits import analyze_orbit
    from mmctl.run import run_scenario
    from mmctl.scenario import load_scenario

    run = run_scenario(load_scenario("orbit-circle-l0.5"))
    res = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, name=run.name)
    fl = res.floquet
    assert fl.factors.method == "magnus"
    imp = floquet_analysis(res.space.field, res.period, res.x0, orbit=res.shooting.orbit,
                           options=FloquetOptions(method="implicit"))
    assert imp.factors.method == "implicit" and imp.gates.hold, imp.gates.line()
    assert imp.blocks == fl.blocks
    # the reported values (single modes, block means: a defective block's members split by sqrt(error))
    assert _match_spread(_reported(imp.exponents, imp.blocks), _reported(fl.exponents, fl.blocks), res.period) <= 1e-7


@pytest.mark.slow
def test_rate_limited_orbit_transition_matrix_matches_finite_differences():
    # the stiff loop (K = 200 1/s, max||A|| ~ 5e4 1/s): the implicit route, forced (auto takes the Magnus doubling
    # step rule there: tests/test_floquet_doubling_rule.py).  The scenario starts ON its
    # orbit (T = 2 pi, periodic to 1e-9: tests/test_rate_limited_orbit.py), so the orbit is integrated from there.
    # Independent route: central differences of the full nonlinear actuated loop's flow (columns of Phi) over the
    # first factors (about T/8: over a whole period the slow multipliers e^{-10} ... e^{-39} are below what the
    # differences resolve)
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
    fl = floquet_analysis(space.field, T, x0, orbit=orbit, options=FloquetOptions(method="implicit"))
    assert fl.factors.method == "implicit" and fl.gates.method == "implicit"
    assert fl.gates.doubled and fl.gates.hold, fl.gates.line()
    # the bundled orbits' doubling gate (tests/test_floquet_gates.py, Magnus): doubling the Radau steps changes no
    # reported exponent by more than 1e-8 here too (measured 8.1e-9 with 24357 -> 48714 steps)
    assert fl.gates.doubling_spread <= 1e-8, fl.gates.line()
    assert fl.stability == "stable"
    n = x0.size
    k = int(np.searchsorted(fl.factors.boundaries, T / 8))
    tb = float(fl.factors.boundaries[k])
    Phi = np.eye(n)
    for F in fl.factors.factors[:k]:
        Phi = F @ Phi
    eps = 1e-6
    fd = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = eps
        xp = integrate_orbit(space.field, tb, x0 + e, rtol=1e-13, atol=1e-13)[0](tb)
        xm = integrate_orbit(space.field, tb, x0 - e, rtol=1e-13, atol=1e-13)[0](tb)
        fd[:, j] = (xp - xm) / (2 * eps)
    assert np.max(np.abs(fd - Phi)) <= 1e-5 * np.max(np.abs(Phi)), np.max(np.abs(fd - Phi))
