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
from mmctl.simulate import StopReason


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
    assert dde.stop_reason is StopReason.COMPLETED and dde.message == "" and dde.t_stop == T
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


def _numpy_options(run, **kw):
    from dataclasses import replace

    return replace(run.options, **kw)


def test_delay_result_at_zero_delay_is_simulate_of_the_plain_loop(circle):
    """simulate_delay_result(d = 0) == simulate (numpy route): the same grid, columns, metrics; final state 1e-8."""
    from mmctl.delay import simulate_delay_result
    from mmctl.simulate import StopReason, simulate

    run, _ = circle
    opt = _numpy_options(run, t_final=2.0, rtol=1e-11, atol=1e-11)
    got = simulate_delay_result(run.loop, run.x0, 0.0, opt)
    ref = simulate(run.loop, run.x0, options=opt, engine="numpy")
    assert got.stop_reason is ref.stop_reason is StopReason.COMPLETED and (got.status, got.reason) == ("completed", "")
    assert list(got.timeseries.columns) == list(ref.timeseries.columns)
    np.testing.assert_array_equal(got.t, ref.t)
    np.testing.assert_allclose(got.states[-1], ref.states[-1], atol=1e-8)
    for col in ("dist", "u1", "u2", "u3", "u4", "tau1", "det_task"):
        np.testing.assert_allclose(got.timeseries[col], ref.timeseries[col], rtol=1e-7, atol=1e-7, err_msg=col)
    assert got.metrics["e_pf"] == pytest.approx(ref.metrics["e_pf"], rel=1e-8)
    assert got.metrics["t_end"] == ref.metrics["t_end"] == 2.0 and list(got.metrics) == list(ref.metrics)


def test_delay_result_is_close_to_the_pade_ode_at_a_small_delay(circle):
    """At d = 0.02 s the delay-differential result and simulate() of the [8/8] Padé-augmented loop agree to a
    small fraction of the delay's effect: the states, and u1..u4 (what the plant RECEIVES in both)."""
    from mmctl.delay import simulate_delay_result
    from mmctl.simulate import StopReason, simulate

    run, _ = circle
    d = 0.02
    opt = _numpy_options(run, t_final=0.8, rtol=1e-10, atol=1e-10)
    got = simulate_delay_result(run.loop, run.x0, d, opt)
    aloop = ActuatedLoop(run.loop, PadeDelay(d, 8), "input")
    pade = simulate(aloop, aloop.augment(run.x0), options=opt)
    plain = simulate(run.loop, run.x0, options=opt, engine="numpy")
    assert got.stop_reason is pade.stop_reason is StopReason.COMPLETED
    np.testing.assert_array_equal(got.t, pade.t)
    n = run.loop.n_states
    effect = float(np.max(np.abs(plain.states - got.states)))
    assert effect > 1e-3  # the delay matters over this run
    assert float(np.max(np.abs(pade.states[:, :n] - got.states))) < 1e-3 * effect
    u = ["u1", "u2", "u3", "u4"]
    u_effect = np.max(np.abs(plain.timeseries[u].to_numpy() - got.timeseries[u].to_numpy()), axis=1)
    u_error = np.max(np.abs(pade.timeseries[u].to_numpy() - got.timeseries[u].to_numpy()), axis=1)
    # measured: 2.6e-2 of the effect overall (at t = d, where the Padé cannot follow the command's fast start),
    # 4e-8 from t = 5 d on
    assert u_error.max() < 5e-2 * u_effect.max()
    late = got.t >= 5 * d
    assert u_error[late].max() < 1e-6 * u_effect[late].max()
    # the received force lags: u(t) is the command (2.27) at the state d earlier; before d, the command at x0
    ug = got.timeseries[u].to_numpy()
    for t in (0.3, 0.7):
        k, j = np.searchsorted(got.t, t - 1e-12), np.searchsorted(got.t, t - d - 1e-12)
        assert got.t[k] - got.t[j] == pytest.approx(d)
        np.testing.assert_allclose(ug[k], aloop.command(got.states[j]), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ug[got.t < d - 1e-12], np.broadcast_to(aloop.command(run.x0), ug[got.t < d - 1e-12].shape),
                               rtol=1e-12, atol=1e-12)


def _singular_start():
    from mmctl.assemble import build_closed_loop

    base = build_closed_loop(mmctl.load_scenario("fig-3.4-known-ellipse-pf1"))
    return base, base.initial_state([np.pi / 2, 0.1, 2.0, 2.0, 0.0])  # det dh_q G goes from +0.1 towards -2


@pytest.mark.parametrize("d", [0.0, 0.01])
def test_delay_run_leaving_the_domain_stops_at_the_located_crossing(d):
    """A run whose decoupling determinant crosses 0 stops with StopReason.DET at the located time
    (|det| = det_min there), keeps every grid row before it (all inside the domain), and at d = 0 at
    simulate's located time.  At d = 0.01 the plant (delayed input) crosses the singular set within
    one step: the band |det| <= det_min is still located."""
    from mmctl.delay import simulate_delay, simulate_delay_result
    from mmctl.simulate import SimOptions, StopReason, simulate

    loop, x0 = _singular_start()
    opt = SimOptions(t_final=5.0)
    res = simulate_delay_result(loop, x0, d, opt)
    assert res.stop_reason is StopReason.DET and res.status == "stopped"
    assert res.reason.startswith("det at t = ") and res.reason.endswith(StopReason.DET.message.format(thr=opt.det_min))
    t_stop = res.metrics["t_end"]
    assert 0.0 < t_stop < 1.0 and res.t[-1] == t_stop
    assert abs(loop._domain_single(res.states[-1])[0]) == pytest.approx(opt.det_min, rel=1e-6)
    # what it computed is kept: the grid up to the stop, every row before it inside the domain
    np.testing.assert_allclose(res.t[:-1], opt.dt_output * np.arange(len(res.t) - 1), atol=1e-12)
    assert len(res.t) > 2 and np.all(np.abs(res.timeseries["det_task"].to_numpy()[:-1]) > opt.det_min)
    # the lower-level run: the same stop, time and state
    dde = simulate_delay(loop, x0, d, t_final=5.0, rtol=opt.rtol, atol=opt.atol, det_min=opt.det_min)
    assert dde.stop_reason is StopReason.DET and dde.t_stop == pytest.approx(t_stop, abs=1e-9) and dde.t[-1] == dde.t_stop
    if d == 0.0:
        ref = simulate(loop, x0, options=opt, engine="numpy")
        assert ref.stop_reason is StopReason.DET and t_stop == pytest.approx(ref.metrics["t_end"], rel=1e-9)


def test_delay_result_refuses_a_start_outside_the_domain():
    from mmctl.delay import simulate_delay, simulate_delay_result
    from mmctl.simulate import SimOptions, StopReason

    loop, x0 = _singular_start()
    opt = SimOptions(t_final=1.0, det_min=0.5)  # |det| = 0.1 at the start
    with pytest.raises(MmctlInputError) as err:
        simulate_delay_result(loop, x0, 0.01, opt)
    assert err.value.field == "initial"
    dde = simulate_delay(loop, x0, 0.01, t_final=1.0, det_min=0.5)  # the lower level says why, nothing integrated
    assert dde.stop_reason is StopReason.DET and dde.t_stop == 0.0 and dde.n_rhs == 0


def test_section_crossing_is_one_helper_checked_against_scipy_events(circle):
    """mmctl.simulate.section_crossing: closed forms; the returns of simulate_delay at d = 0 equal the crossings
    SciPy's own event location (solve_ivp events) finds, and so do dense_section_crossings' on the run's dense
    solution; simulate_delay calls section_crossing, verify_orbit_convergence and the orbit's returns call
    dense_section_crossings (and none has a Brent search or a step loop of its own)."""
    import inspect

    from scipy.integrate import solve_ivp

    import mmctl.analysis.orbits
    import mmctl.delay
    from mmctl import model
    from mmctl.analysis.margins import verify_orbit_convergence
    from mmctl.simulate import dense_section_crossings, section_crossing

    # closed forms: sin crosses upwards at 2 pi, downwards at pi
    assert section_crossing(math.sin, 5.0, 7.0, math.sin(5.0), math.sin(7.0), 1.0) == pytest.approx(2 * math.pi, abs=1e-14)
    assert section_crossing(math.sin, 5.0, 7.0, math.sin(5.0), math.sin(7.0), -1.0) is None
    assert section_crossing(math.sin, 3.0, 4.0, math.sin(3.0), math.sin(4.0), -1.0) == pytest.approx(math.pi, abs=1e-14)
    assert section_crossing(math.sin, 0.5, 1.0, math.sin(0.5), math.sin(1.0), 1.0) is None
    run, orbit = circle
    loop = run.loop
    s0, d1 = (np.asarray(a, dtype=float) for a in loop.curve.derivatives(np.array(0.0))[:2])
    tangent = d1 / np.linalg.norm(d1)

    def s(x):
        return (model.end_effector(np.asarray(x, dtype=float)[..., :5], loop.controller.params) - s0) @ tangent

    T, x_on = 2.05 * orbit.period, run.result.states[-1]  # the end of the 20 s transient: on the orbit
    dde = mmctl.delay.simulate_delay(loop, x_on, 0.0, t_final=T, section=s, direction=1.0, rtol=1e-11, atol=1e-11)
    event = lambda t, x: float(s(x))  # noqa: E731
    event.direction = 1.0
    ref = solve_ivp(loop._rhs, (0.0, T), x_on, method="DOP853", rtol=1e-11, atol=1e-11, events=event, dense_output=True)
    te = ref.t_events[0][ref.t_events[0] > 1e-9]
    assert len(dde.section_times) == len(te) >= 2
    np.testing.assert_allclose(dde.section_times, te, atol=1e-7)
    # the same crossings located afterwards on the run's dense solution, step by step
    tc, yc = dense_section_crossings(ref.sol, s, 1.0, after=1e-9)
    np.testing.assert_allclose(tc, te, rtol=0, atol=1e-12)
    np.testing.assert_allclose(yc, ref.y_events[0][ref.t_events[0] > 1e-9], rtol=0, atol=1e-10)
    assert dense_section_crossings(ref.sol, s, 1.0, after=te[0])[0].size == te.size - 1  # strictly after
    assert dense_section_crossings(ref.sol, s, 1.0, after=1e-9, limit=1)[0].size == 1
    assert dense_section_crossings(ref.sol, s, 1.0, after=1e-9, accept=lambda y: False)[0].size == 0
    assert "section_crossing(" in inspect.getsource(mmctl.delay._run)
    for fn in (verify_orbit_convergence, mmctl.analysis.orbits._returns):
        src = inspect.getsource(fn)
        assert "dense_section_crossings(" in src and "section_crossing(" not in src and "brentq" not in src
    assert "brentq" not in inspect.getsource(mmctl.delay)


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
                 "--verify-laps", "6,32", "--out", str(out), "--quiet"]) == 0
    delays = pd.read_csv(out / "delay_margins.csv")
    assert list(delays["insertion_point"]) == ["linearized"] and delays["pade_order"].iloc[0] == 2
    # order 2 is within 1 % of pi/56 (the [2/2] phase error at w d = pi/2)
    assert delays["delay_margin"].iloc[0] == pytest.approx(math.pi / 56, rel=1e-2)
    assert delays["linear_min_delay_margin"].iloc[0] == pytest.approx(math.pi / 56, rel=1e-6)
    margins = pd.read_csv(out / "margins.csv")
    assert (margins["quantity"] == "input delay").sum() == 1
    verification = pd.read_csv(out / "verification.csv")
    runs = verification[verification["quantity"] == "input delay"]
    assert len(runs) == 2 and runs["decided"].all() and runs["agrees"].all()
    # --verify-laps reaches the runs: at least 6 laps (and two windows), at most 32
    assert ((runs["laps_watched"] >= np.maximum(6, 2 * runs["window"])) & (runs["laps_watched"] <= 32)).all()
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
