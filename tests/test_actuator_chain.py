"""Actuator models in series (mmctl.actuation.ActuatorChain): a delay followed by a rate limiter."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mmctl.actuation import ActuatedLoop, ActuatorChain, PadeDelay
from mmctl.assemble import build_closed_loop, initial_state
from mmctl.errors import MmctlInputError
from mmctl.ratelimit import RateLimiter
from mmctl.scenario import load_scenario


def _linearization(dyn):
    """(A, B, C, D) of a linear actuator model by central differences (exact up to rounding for a linear one)."""
    n = dyn.n_states
    z0, c0 = np.zeros(n), np.zeros(4)
    h = 1e-3
    A = np.column_stack([(dyn.rate(z0 + h * e, c0) - dyn.rate(z0 - h * e, c0)) / (2 * h) for e in np.eye(n)])
    B = np.column_stack([(dyn.rate(z0, c0 + h * e) - dyn.rate(z0, c0 - h * e)) / (2 * h) for e in np.eye(4)])
    C = np.column_stack([(dyn.output(z0 + h * e, c0) - dyn.output(z0 - h * e, c0)) / (2 * h) for e in np.eye(n)])
    D = np.column_stack([(dyn.output(z0, c0 + h * e) - dyn.output(z0, c0 - h * e)) / (2 * h) for e in np.eye(4)])
    return A, B, C, D


def test_chain_of_two_delays_has_the_product_frequency_response():
    first, second = PadeDelay(0.03, 4), PadeDelay(0.02, 3)
    chain = ActuatorChain(first, second)
    assert chain.n_states == first.n_states + second.n_states
    assert chain.state_names == first.state_names + second.state_names
    assert chain.delay == pytest.approx(0.05)
    A, B, C, D = _linearization(chain)
    for w in (0.3, 2.0, 15.0, 60.0):
        G = C @ np.linalg.solve(1j * w * np.eye(chain.n_states) - A, B) + D  # (4, 4)
        expected = first.frequency_response(w) * second.frequency_response(w)
        np.testing.assert_allclose(np.diag(G), expected, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(G - np.diag(np.diag(G)), 0.0, atol=1e-9)  # channels stay apart
        # all-pass, the phase of exp(-j w 0.05) to the approximants' order at small w d
        assert abs(abs(expected) - 1.0) < 1e-12
    assert np.angle(first.frequency_response(0.3) * second.frequency_response(0.3)) == pytest.approx(-0.3 * 0.05, rel=1e-9)


def test_chain_at_rest_delivers_the_saturated_command():
    limiter = RateLimiter(rate_max=(50.0, math.inf, 80.0, 30.0), bandwidth=150.0, u_max=(4.0, 5.0, 6.0, 7.0))
    chain = ActuatorChain(PadeDelay(0.04, 5), limiter)
    c = np.array([[1.0, -9.0, 2.5, 10.0], [-3.0, 0.5, -7.0, 0.0]])
    z = chain.steady_state(c)
    assert z.shape == (2, chain.n_states)
    np.testing.assert_allclose(chain.rate(z, c), 0.0, atol=1e-10)
    expected = np.where(limiter.limited, np.clip(c, -np.array(limiter.u_max), np.array(limiter.u_max)), c)
    np.testing.assert_allclose(chain.output(z, c), expected, atol=1e-10)
    assert chain.rate_max == limiter.rate_max
    assert chain.order == 5


def test_chain_slew_is_the_rate_limit_of_the_delayed_command():
    limiter = RateLimiter(rate_max=(10.0,) * 4, bandwidth=200.0)
    chain = ActuatorChain(PadeDelay(0.05, 6), limiter)
    n1 = chain.first.n_states
    z = chain.steady_state(np.zeros(4))
    for c in (np.full(4, 100.0), np.full(4, -100.0), np.array([0.01, -0.01, 0.0, 0.02])):
        zdot = chain.rate(z, c)
        a1 = chain.first.output(z[:n1], c)  # what the delay delivers to the limiter now
        np.testing.assert_allclose(zdot[n1:], np.clip(200.0 * (a1 - z[n1:]), -10.0, 10.0), atol=1e-12)
        assert np.all(np.abs(zdot[n1:]) <= 10.0 + 1e-12)
    z[n1:] = -5.0  # the limiter far below the (delayed, zero) command: it slews at exactly the limit
    np.testing.assert_allclose(chain.rate(z, np.zeros(4))[n1:], 10.0)


def test_loop_with_zero_delay_then_rate_limit_is_the_rate_limited_loop():
    sc = load_scenario("orbit-circle-l0.5-rate-limit")
    limited = build_closed_loop(sc)
    assert isinstance(limited, ActuatedLoop)
    chained = ActuatedLoop(limited.loop, ActuatorChain(PadeDelay(0.0, 2), limited.dynamics), limited.point)
    x0 = initial_state(sc, limited)
    X0 = chained.initial_state(x0[:5], x0[5:9])
    nb = limited.loop.n_states
    np.testing.assert_allclose(X0[:nb], x0[:nb], atol=0)
    np.testing.assert_allclose(X0[-4:], x0[nb:], atol=1e-12)
    a = solve_ivp(limited.vector_field, (0, 0.4), x0, method="LSODA", rtol=1e-10, atol=1e-10)
    b = solve_ivp(chained.vector_field, (0, 0.4), X0, method="LSODA", rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(b.y[:nb, -1], a.y[:nb, -1], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(b.y[-4:, -1], a.y[nb:, -1], rtol=1e-6, atol=1e-6)


def test_chain_refuses_a_part_without_the_contract():
    with pytest.raises(MmctlInputError, match="actuator.second"):
        ActuatorChain(PadeDelay(0.01, 2), object())


def _rate_limited(t_final):
    sc = load_scenario("orbit-circle-l0.5-rate-limit", (f"sim.t_final={t_final}",))
    loop = build_closed_loop(sc)
    x0 = initial_state(sc, loop)
    x0 = x0.copy()
    x0[5:9] += 0.05  # off the orbit: the limiter has to work
    return sc, loop, x0


def test_delay_differential_run_of_a_rate_limited_loop_at_zero_delay_is_its_ode():
    from mmctl.assemble import sim_options
    from mmctl.delay import simulate_delay_result
    from mmctl.simulate import simulate

    sc, loop, x0 = _rate_limited(0.5)
    opts = sim_options(sc)
    dde = simulate_delay_result(loop, x0, 0.0, opts)
    ode = simulate(loop, x0, options=opts)
    np.testing.assert_allclose(dde.states[-1], ode.states[-1], rtol=1e-7, atol=1e-8)
    for col in ("u1", "u3", "rate_z1"):
        np.testing.assert_allclose(dde.timeseries[col], ode.timeseries[col], rtol=1e-6, atol=1e-6)


def test_delay_then_rate_limit_matches_the_chained_pade_ode_at_a_small_delay():
    from mmctl.delay import simulate_delay

    sc, loop, x0 = _rate_limited(0.6)
    d = 0.01
    dde = simulate_delay(loop, x0, d, t_final=0.6)
    assert dde.stop_reason.completed
    chained = ActuatedLoop(loop.loop, ActuatorChain(PadeDelay(d, 8), loop.dynamics), "input")
    nb = loop.loop.n_states
    X0 = np.concatenate([x0[:nb], chained.dynamics.first.steady_state(chained.command(x0[:nb])), x0[nb:]])
    ode = solve_ivp(chained.vector_field, (0, 0.6), X0, method="LSODA", rtol=1e-10, atol=1e-10)
    plain = solve_ivp(loop.vector_field, (0, 0.6), x0, method="LSODA", rtol=1e-10, atol=1e-10)
    x_dde = dde.states[-1]
    x_ode = np.concatenate([ode.y[:nb, -1], ode.y[-4:, -1]])
    effect = np.max(np.abs(plain.y[:, -1] - x_dde))  # what the delay changes
    assert effect > 1e-4
    assert np.max(np.abs(x_ode - x_dde)) < 1e-2 * effect


def test_the_delay_margins_explanation_names_the_rate_limiters_lag():
    from mmctl.analysis.margins import DELAY_POINT_EXPLANATIONS, Margin, _rate_limiter_bandwidth, delay_explanation, delay_frame

    # the bandwidth K is read from the loop's limiter, alone or after a delay in a chain; none without a rate limit
    for K in (200.0, 50.0):
        loop = build_closed_loop(load_scenario("orbit-circle-l0.5-rate-limit", [f"actuators.rate_bandwidth={K!r}"]))
        assert _rate_limiter_bandwidth(loop.dynamics) == K
        assert _rate_limiter_bandwidth(ActuatorChain(PadeDelay(0.01, 2), loop.dynamics)) == K
        # what the text states: in its linear range the limiter is K / (s + K) per channel (its linearization), whose
        # phase -atan(w/K) is that of a further delay 1/K well below w = K (0.03 % off at w = K/20)
        A, B, C, D = _linearization(loop.dynamics)
        np.testing.assert_allclose(A, -K * np.eye(4), rtol=1e-9)
        np.testing.assert_allclose(B, K * np.eye(4), rtol=1e-9)
        w = K / 20
        H = C @ np.linalg.solve(1j * w * np.eye(4) - A, B) + D
        np.testing.assert_allclose(np.angle(np.diag(H)), -w / K, rtol=1e-3)
    assert _rate_limiter_bandwidth(PadeDelay(0.01, 2)) is None
    assert _rate_limiter_bandwidth(RateLimiter()) is None  # no finite rate_max: every channel passes the command through
    assert _rate_limiter_bandwidth(None) is None

    def margin(K):
        return Margin(margin="input delay", channel="input", nominal=0.0, lower=0.0, lower_type="none (d >= 0)",
                      lower_bounded=False, upper=0.05, upper_type="torus", upper_bounded=True,
                      details={"order": 2, "change_last_doubling": math.nan, "rate_bandwidth": K})

    plain = delay_explanation(margin(None))
    assert plain == DELAY_POINT_EXPLANATIONS["input"] and "limiter" not in plain
    for K in (200.0, 50.0):
        text = delay_explanation(margin(K))
        assert text.startswith(plain) and "\n" not in text
        assert "first-order lag" in text and f"time constant 1/K = {1.0 / K:.4g} s" in text and "margin is lower" in text
    # delay_margins.csv's explanation and the CLI's why line are the same text
    assert delay_frame([margin(200.0)], {"xi": 0.06})["explanation"].iloc[0] == delay_explanation(margin(200.0))
    import pandas as pd

    from mmctl.cli.margins import _delay_lines

    m = margin(200.0)
    m.details["convergence"] = pd.DataFrame(columns=["pade_order", "delay_margin", "exponent1_real", "exponent1_imag"])
    assert f"  why      {delay_explanation(m)}" in _delay_lines(m, {"xi": 0.06})


def test_delay_margins_records_the_loops_rate_limiter_bandwidth(monkeypatch):
    # the wiring from the loop to the text: delay_margins stores its limiter's K in details (the family's Floquet
    # search replaced by a stub: no orbit is computed)
    from mmctl.analysis import margins

    class _Stub:
        det_min = margin_min = 0.0

        def __init__(self, loop, *a):
            pass

        def margin(self, n, **k):
            return 0.05, "torus", None, None

    monkeypatch.setattr(margins, "_DelayFamily", _Stub)

    class _Start:
        has_orbit = True

    for K in (200.0, 50.0):
        loop = build_closed_loop(load_scenario("orbit-circle-l0.5-rate-limit", [f"actuators.rate_bandwidth={K!r}"]))
        m = margins.delay_margins(loop, None, point="input", start=_Start(), options=margins.DelayOptions(orders=(2,)))
        assert m.details["rate_bandwidth"] == K and f"1/K = {1.0 / K:.4g} s" in margins.delay_explanation(m)
    plain = build_closed_loop(load_scenario("orbit-circle-l0.5"))
    m = margins.delay_margins(plain, None, point="input", start=_Start(), options=margins.DelayOptions(orders=(2,)))
    assert m.details["rate_bandwidth"] is None and margins.delay_explanation(m) == margins.DELAY_POINT_EXPLANATIONS["input"]


def test_the_rate_limited_delay_margin_runs_by_default_only_on_the_compiled_field(monkeypatch):
    """mmctl margins computes the rate-limited loop's input delay margin by default when the Padé chain has a
    compiled field (minutes on the numpy one); why_no_compiled_delay_field says why not, naming the switch."""
    from mmctl.analysis.margins import why_no_compiled_delay_field

    s = load_scenario("orbit-circle-l0.5-rate-limit", ["sim.t_final=0.1"])
    loop = build_closed_loop(s)
    monkeypatch.setenv("MMCTL_ENGINE", "compiled")
    assert why_no_compiled_delay_field(loop) is None
    monkeypatch.setenv("MMCTL_ENGINE", "numpy")
    assert "MMCTL_ENGINE" in why_no_compiled_delay_field(loop)


@pytest.mark.slow
def test_cli_margins_takes_the_rate_limited_delay_by_default(tmp_path, capsys, monkeypatch):
    import pandas as pd

    from mmctl.cli import main

    monkeypatch.setenv("MMCTL_ENGINE", "compiled")
    out = tmp_path / "rl"
    assert main(["margins", "orbit-circle-l0.5-rate-limit", "--channels", "none", "--offsets", "off", "--delay-order", "2",
                 "--out", str(out), "--quiet"]) == 0
    delays = pd.read_csv(out / "delay_margins.csv")
    assert list(delays["insertion_point"]) == ["input"] and delays["pade_order"].iloc[0] == 2
    # before the limiter, verified by the delay-differential loop with the limiter; the limiter's lag 1/K adds to the
    # delay, so the margin is below the linear subsystems' (the plain loop's is above: test_delay_margin.py)
    assert delays["verified"].iloc[0] and 0 < delays["delay_margin"].iloc[0] < delays["linear_min_delay_margin"].iloc[0]
    assert "at the physical input u only" in (out / "report.txt").read_text()
    monkeypatch.setenv("MMCTL_ENGINE", "numpy")
    out2 = tmp_path / "rl2"
    assert main(["margins", "orbit-circle-l0.5-rate-limit", "--channels", "none", "--offsets", "on", "--set", "sim.t_final=2",
                 "--offset-distance", "0.1", "--offset-heading", "0.1", "--out", str(out2), "--quiet"]) == 0
    assert not (out2 / "delay_margins.csv").exists()
    assert "not computed by default" in (out2 / "report.txt").read_text()
