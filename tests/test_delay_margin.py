"""Input delay: the Padé actuator, the actuated loop, the delay-differential simulation and the
nonlinear delay margin of the orbit (issue 12)."""

import math

import control as ct
import numpy as np
import pytest

import mmctl
from mmctl.actuation import ActuatedLoop, PadeDelay, pade_coefficients
from mmctl.closedloop import Actuator, ClosedLoop
from mmctl.errors import MmctlInputError


@pytest.fixture(scope="module")
def circle():
    from mmctl.analysis.orbits import analyze_orbit

    run = mmctl.run_scenario(mmctl.load_scenario("orbit-circle-l0.5"))
    orbit = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options)
    assert orbit.has_orbit
    return run, orbit


# ----------------------------------------------------------------------------- the Padé approximant


@pytest.mark.parametrize("order", [1, 2, 3, 4, 8])
def test_pade_realization_matches_the_closed_form_and_python_control(order):
    d = 0.07
    pade = PadeDelay(d, order)
    w = np.array([0.1, 1.0, 5.0, 20.0, 60.0])
    H = pade.frequency_response(w)
    # independent: the rational closed form sum c_k (-s d)^k / sum c_k (s d)^k ...
    c = pade_coefficients(order)
    x = 1j * w * d
    closed = sum(c[k] * (-x) ** k for k in range(order + 1)) / sum(c[k] * x ** k for k in range(order + 1))
    np.testing.assert_allclose(H, closed, rtol=1e-10, atol=1e-12)
    # ... and python-control's own Padé
    num, den = ct.pade(d, order)
    np.testing.assert_allclose(H, np.polyval(num, 1j * w) / np.polyval(den, 1j * w), rtol=1e-8, atol=1e-10)
    # all-pass, stable
    np.testing.assert_allclose(np.abs(H), 1.0, atol=1e-10)
    A, _, _, _ = pade.matrices()
    assert np.max(np.linalg.eigvals(A).real) < 0


def test_pade_error_against_the_true_delay_shrinks_with_the_order():
    d = 0.056
    w = np.array([5.0, 28.0])  # 28 rad/s: the tangential loop's crossover, w d = pi/2 at the margin
    errs = [np.abs(PadeDelay(d, n).frequency_response(w) - np.exp(-1j * w * d)) for n in (1, 2, 4, 8)]
    for a, b in zip(errs, errs[1:]):
        # smaller with each order, until both reach the rounding floor (~1e-12: order 4 and 8 at w d = 0.28)
        assert np.all((b < a) | (np.maximum(a, b) < 1e-11))
    assert errs[2][1] > 1e-9 and errs[3][1] < 1e-3 * errs[2][1]  # at the crossover, far above the floor: order 8 << order 4
    assert np.max(errs[-1]) < 1e-10
    # the [n/n] error is O((w d)^(2n+1)): at w d = 0.28 (w = 5), n = 2 is within 2e-5
    assert errs[1][0] < 2e-5


def test_pade_steady_state_passes_a_constant_command():
    pade = PadeDelay(0.1, 4)
    c = np.array([[1.0, -2.0, 0.5, 3.0], [0.0, 1.0, 2.0, -1.0]])
    z = pade.steady_state(c)
    assert z.shape == (2, 16)
    np.testing.assert_allclose(pade.output(z, c), c, atol=1e-12)
    np.testing.assert_allclose(pade.rate(z, c), 0.0, atol=1e-10)


@pytest.mark.parametrize("kwargs, field", [
    ({"delay": -0.1}, "delay"), ({"delay": float("nan")}, "delay"), ({"delay": float("inf")}, "delay"),
    ({"delay": 0.1, "order": 0}, "delay.order"), ({"delay": 0.1, "order": 2.5}, "delay.order"),
])
def test_pade_bad_input_names_the_field(kwargs, field):
    with pytest.raises(MmctlInputError) as err:
        PadeDelay(**kwargs)
    assert err.value.field == field


def test_bad_delay_options_and_points_name_the_field(circle):
    from mmctl.analysis.margins import DelayOptions, delay_margins
    from mmctl.delay import simulate_delay

    run, orbit = circle
    for kwargs, field in (({"orders": (0,)}, "delay.order"), ({"orders": (2, -1)}, "delay.order"),
                          ({"orders": (4, 2)}, "delay.orders"), ({"orders": ()}, "delay.orders"),
                          ({"delay_start": float("nan")}, "delay.delay_start"), ({"delay_max": -1.0}, "delay.delay_max"),
                          ({"laps": 1}, "delay.laps")):
        with pytest.raises(MmctlInputError) as err:
            DelayOptions(**kwargs)
        assert err.value.field == field
    with pytest.raises(MmctlInputError) as err:
        delay_margins(run.loop, run.x0, point="torque", start=orbit)
    assert err.value.field == "delay.point"
    for d in (-0.01, float("nan")):
        with pytest.raises(MmctlInputError) as err:
            simulate_delay(run.loop, run.x0, d, t_final=1.0)
        assert err.value.field == "delay"
    with pytest.raises(MmctlInputError) as err:
        ActuatedLoop(run.loop, PadeDelay(0.1, 2), "somewhere")
    assert err.value.field == "actuator.point"


def test_closed_loop_still_refuses_a_delay_it_cannot_model(circle):
    run, _ = circle
    from dataclasses import replace

    with pytest.raises(MmctlInputError) as err:
        replace(run.loop, actuator=Actuator(delay=0.05))
    assert err.value.field == "actuator"


# ----------------------------------------------------------------------------- the actuated loop


@pytest.mark.parametrize("point", ["input", "linearized"])
def test_actuated_loop_single_state_fast_path_equals_the_batch(circle, point):
    run, orbit = circle
    aloop = ActuatedLoop(run.loop, PadeDelay(0.04, 3), point)
    rng = np.random.default_rng(3)
    X = aloop.augment(orbit.space.full(orbit.x0)) + 1e-2 * rng.standard_normal((5, aloop.n_states))
    batch = aloop.vector_field(0.0, X)
    assert batch.shape == (5, aloop.n_states)
    single = np.stack([aloop.vector_field(0.0, x) for x in X])
    np.testing.assert_allclose(single, batch, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("point", ["input", "linearized"])
def test_actuator_at_rest_gives_the_plain_loop_field(circle, point):
    # z at rest under the current command: the applied signal IS the command, the plant sees the plain loop
    run, orbit = circle
    aloop = ActuatedLoop(run.loop, PadeDelay(0.04, 4), point)
    x = run.x0
    X = aloop.augment(x)
    np.testing.assert_allclose(aloop.vector_field(0.0, X)[: run.loop.n_states], run.loop.vector_field(0.0, x),
                               rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(aloop.applied_force(X), run.loop.signals(0.0, x)["u1"] * 0 + np.array(
        [run.loop.signals(0.0, x)[f"u{i + 1}"] for i in range(4)]), rtol=1e-9, atol=1e-9)


def _clusters_sizes(values, tol=1e-3):
    values = np.sort(np.asarray(values, dtype=float))
    groups = [[values[0]]]
    for v in values[1:]:
        if v - groups[-1][-1] <= tol:
            groups[-1].append(v)
        else:
            groups.append([v])
    return [(float(np.mean(g)), len(g)) for g in groups]


def _clusters(values):
    return [m for m, _ in _clusters_sizes(values)]


def test_zero_delay_monodromy_contains_the_plain_loops(circle):
    """d = 0: the actuator's states do not act on the loop; the augmented monodromy is block-triangular with
    the plain loop's monodromy (and so its exponents) in the loop block and e^(A0 T) in the actuator's."""
    from scipy.linalg import expm

    from mmctl.analysis.floquet import FloquetOptions, monodromy_factors
    from mmctl.analysis.orbits import OrbitSpace

    run, orbit = circle
    aloop = ActuatedLoop(run.loop, PadeDelay(0.0, 2), "input")
    X0 = aloop.augment(orbit.space.full(orbit.x0))
    space = OrbitSpace.from_loop(aloop, X0)
    opts = FloquetOptions(magnus_steps=256)
    M = monodromy_factors(space.field, orbit.period, space.reduce(X0), options=opts).matrix()
    M0 = monodromy_factors(orbit.space.field, orbit.period, orbit.x0, options=opts).matrix()
    n = orbit.space.n
    np.testing.assert_allclose(M[:n, :n], M0, atol=1e-8)
    np.testing.assert_allclose(M[:n, n:], 0.0, atol=1e-12)
    A0 = PadeDelay(0.0, 2).matrices()[0]
    np.testing.assert_allclose(M[n:, n:], np.kron(np.eye(4), expm(A0 * orbit.period)), atol=1e-8)


@pytest.mark.slow
def test_zero_delay_reproduces_the_orbit_exponents(circle):
    """d = 0: the actuated loop's Floquet exponents are analyze_orbit's plus the inert filters' poles."""
    from mmctl.actuation import pade_poles
    from mmctl.analysis.floquet import FloquetOptions, floquet_analysis
    from mmctl.analysis.orbits import OrbitSpace, shoot_periodic_orbit

    run, orbit = circle
    aloop = ActuatedLoop(run.loop, PadeDelay(0.0, 1), "input")
    X0 = aloop.augment(orbit.space.full(orbit.x0))
    space = OrbitSpace.from_loop(aloop, X0)
    assert space.n == orbit.space.n + 4
    shift = np.concatenate([orbit.space.lap_shift(np.asarray(orbit.shooting.orbit(orbit.period)) - orbit.x0), np.zeros(4)])
    sh = shoot_periodic_orbit(space.field, space.reduce(X0), orbit.period, space.section_function(0.0), shift=shift)
    assert sh.converged
    fl = floquet_analysis(space.field, sh.period, sh.x0, orbit=sh.orbit, options=FloquetOptions(check_doubling=False))
    extra = [pade_poles(1)[0].real] * 4
    want = np.concatenate([orbit.floquet.exponents.real, extra])
    # the defective -3 / -5 blocks' own members split by sqrt(error): compare cluster means and sizes
    assert _clusters(fl.exponents.real) == pytest.approx(_clusters(want), abs=1e-8)
    assert [n for _, n in _clusters_sizes(fl.exponents.real)] == [n for _, n in _clusters_sizes(want)]
    assert abs(sh.period - orbit.period) < 1e-9


# ----------------------------------------------------------------------------- the delay-differential loop


def test_dde_agrees_with_the_pade_ode_at_a_small_delay(circle):
    """Constant history c(x0) = the Padé state at rest under c(x0): both start alike, and agree to the Padé error."""
    from scipy.integrate import solve_ivp

    from mmctl.delay import simulate_delay

    run, _ = circle
    d, T = 0.02, 1.5
    x0 = run.x0
    dde = simulate_delay(run.loop, x0, d, point="input", t_final=T, rtol=1e-10, atol=1e-10)
    assert dde.status == "completed"
    errors = {}
    for n in (2, 4):
        aloop = ActuatedLoop(run.loop, PadeDelay(d, n), "input")
        sol = solve_ivp(aloop._rhs, (0.0, T), aloop.augment(x0), method="DOP853", rtol=1e-10, atol=1e-10)
        errors[n] = float(np.max(np.abs(sol.y[: run.loop.n_states, -1] - dde.states[-1])))
    plain = solve_ivp(run.loop._rhs, (0.0, T), x0, method="DOP853", rtol=1e-10, atol=1e-10).y[:, -1]
    effect = float(np.max(np.abs(plain - dde.states[-1])))
    assert effect > 1e-3  # the delay matters over this run
    assert errors[4] < 1e-3 * effect and errors[4] < errors[2]


def test_dde_with_zero_delay_is_the_plain_loop(circle):
    from scipy.integrate import solve_ivp

    from mmctl.delay import simulate_delay

    run, _ = circle
    dde = simulate_delay(run.loop, run.x0, 0.0, t_final=1.0, rtol=1e-11, atol=1e-11)
    plain = solve_ivp(run.loop._rhs, (0.0, 1.0), run.x0, method="DOP853", rtol=1e-11, atol=1e-11).y[:, -1]
    np.testing.assert_allclose(dde.states[-1], plain, atol=1e-8)


# ----------------------------------------------------------------------------- the margin


def _linear_delay_margin_python_control(gains) -> float:
    """Smallest delay margin PM/wc of the three subsystems' loops, from python-control alone."""
    Ft, Fk, Fz = gains.F_t, gains.F_k, gains.F_zeta
    loops = [ct.tf([-Ft[1], -Ft[0]], [1, 0, 0]),  # xi: double integrator under v = F_t xi
             ct.tf([-Fk[0]], [1, 0]),  # velocity tracking: integrator under v = F_k e
             ct.tf([-Fz[0][2], -Fz[0][0]], [1, 0, 0]),  # zeta pairs: rows (y3, y4, y3', y4')
             ct.tf([-Fz[1][3], -Fz[1][1]], [1, 0, 0])]
    out = []
    for L in loops:
        gm, pm, wcg, wcp = ct.margin(L)
        out.append(math.radians(pm) / wcp)
    return min(out)


@pytest.mark.slow
def test_linearized_input_delay_margin_equals_the_linear_subsystems(circle):
    from mmctl.analysis.margins import DelayOptions, delay_margins, linear_delay_margins

    run, orbit = circle
    lin = _linear_delay_margin_python_control(run.loop.controller.gains)
    assert lin == pytest.approx(math.pi / 56, rel=1e-6)
    assert min(linear_delay_margins(run.loop).values()) == pytest.approx(lin, rel=1e-6)
    m = delay_margins(run.loop, run.x0, point="linearized", start=orbit, options=DelayOptions(orders=(2, 4), laps=6))
    assert m.upper_bounded and m.margin == "input delay"
    assert m.upper == pytest.approx(lin, rel=1e-2)
    assert "torus" in m.upper_type
    # verification runs (delay-differential) agree: converge at 0.95x, not at 1.05x
    assert len(m.verification) == 2 and m.verified
    conv = m.details["convergence"]
    assert list(conv["pade_order"]) == [2, 4]
    assert conv["change_from_previous_order"].iloc[-1] < 1e-2 * m.upper


@pytest.mark.slow
def test_physical_input_delay_margin_is_verified(circle):
    from mmctl.analysis.margins import DelayOptions, delay_margins

    run, orbit = circle
    m = delay_margins(run.loop, run.x0, point="input", start=orbit, options=DelayOptions(orders=(2, 4), laps=6))
    assert m.upper_bounded and 0 < m.upper < 1.0
    assert m.verified
    for v in m.verification:
        assert v.converged == (v.side == "inside")


@pytest.mark.slow
def test_cli_margins_writes_the_delay_rows(tmp_path, capsys):
    import pandas as pd

    from mmctl.cli import main

    out = tmp_path / "m"
    assert main(["margins", "orbit-circle-l0.5", "--channels", "none", "--delay", "linearized", "--delay-order", "2",
                 "--out", str(out), "--quiet"]) == 0
    delays = pd.read_csv(out / "delay_margins.csv")
    assert list(delays["insertion_point"]) == ["linearized"] and delays["pade_order"].iloc[0] == 2
    # order 2 is within 1 % of pi/56 (the [2/2] phase error at w d = pi/2)
    assert delays["delay_margin"].iloc[0] == pytest.approx(math.pi / 56, rel=1e-2)
    assert delays["linear_min_delay_margin"].iloc[0] == pytest.approx(math.pi / 56, rel=1e-6)
    margins = pd.read_csv(out / "margins.csv")
    assert (margins["quantity"] == "input delay").sum() == 1
    verification = pd.read_csv(out / "verification.csv")
    assert len(verification[verification["quantity"] == "input delay"]) == 2
    assert "input delay [linearized]" in (out / "report.txt").read_text()
    columns = pd.read_csv(out / "columns.csv")
    assert not (columns["unit"] == "?").any()


def test_simulate_runs_the_actuated_loop_on_the_numpy_route(circle):
    """mmctl.simulate takes an ActuatedLoop (its compiled kernels are the plain field's: never used for it)."""
    from dataclasses import replace

    from scipy.integrate import solve_ivp

    from mmctl.columns import UNKNOWN, describe
    from mmctl.engine.compile import supports
    from mmctl.simulate import simulate

    run, _ = circle
    aloop = ActuatedLoop(run.loop, PadeDelay(0.03, 2), "input")
    assert not supports(aloop)
    X0 = aloop.augment(run.x0)
    res = simulate(aloop, X0, options=replace(run.options, t_final=1.0))
    assert res.metrics["status"] == "completed" and res.states.shape[1] == aloop.n_states
    ref = solve_ivp(aloop._rhs, (0.0, 1.0), X0, method=run.options.method, rtol=1e-10, atol=1e-10).y[:, -1]
    np.testing.assert_allclose(res.states[-1], ref, atol=1e-5)
    assert all(describe(c)[0] != UNKNOWN for c in res.timeseries.columns if c.startswith("pade"))
