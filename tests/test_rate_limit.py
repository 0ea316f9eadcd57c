"""The rate limit as actuator dynamics (mmctl.ratelimit.RateLimiter, [actuators] rate_max; issue 12)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mmctl.errors import MmctlInputError
from mmctl.ratelimit import DEFAULT_RATE_BANDWIDTH, RateLimiter


def test_rate_is_the_clipped_first_order_law():
    rl = RateLimiter(rate_max=(10.0, math.inf, 2.0, 5.0), bandwidth=100.0)
    z = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, -1.0, 0.5, 0.0]])
    c = np.array([[1.0, 3.0, -0.01, 0.02], [1.0, 1.0, 0.5, -4.0]])
    zdot = rl.rate(z, c)
    expected = np.clip(100.0 * (c - z), [-10.0, -np.inf, -2.0, -5.0], [10.0, np.inf, 2.0, 5.0])
    np.testing.assert_array_equal(zdot, expected)
    assert zdot[0, 0] == 10.0 and zdot[0, 2] == -1.0 and zdot[1, 3] == -5.0  # clipped, linear, clipped
    # an unlimited channel passes the command; a limited one delivers its state
    np.testing.assert_array_equal(rl.output(z, c)[:, 1], c[:, 1])
    np.testing.assert_array_equal(rl.output(z, c)[:, [0, 2, 3]], z[:, [0, 2, 3]])
    # at rest the actuator delivers the command
    np.testing.assert_array_equal(rl.output(rl.steady_state(c), c), c)
    np.testing.assert_array_equal(rl.rate(rl.steady_state(c), c), 0.0)
    assert rl.n_states == 4 and len(rl.state_names) == 4 and rl.limited == (True, False, True, True)
    assert RateLimiter(rate_max=3.0).rate_max == (3.0,) * 4 and RateLimiter().bandwidth == DEFAULT_RATE_BANDWIDTH


def test_step_response_matches_the_closed_form():
    # a command step C from rest: slew at r until K (C - z) = r, then the first-order tail
    r, K, C = 4.0, 50.0, 2.0
    rl = RateLimiter(rate_max=r, bandwidth=K)
    c = np.full(4, C)
    sol = solve_ivp(lambda t, z: rl.rate(z, c), (0.0, 1.0), np.zeros(4), method="DOP853", rtol=1e-11, atol=1e-12,
                    dense_output=True, max_step=1e-3)
    t1 = (C - r / K) / r
    t = np.linspace(0.0, 1.0, 401)
    closed = np.where(t <= t1, r * t, C - (r / K) * np.exp(-K * (t - t1)))
    np.testing.assert_allclose(sol.sol(t)[0], closed, atol=1e-8)
    # the slew never exceeds the limit
    assert np.max(np.abs(np.diff(sol.sol(t)[0]) / np.diff(t))) <= r * (1 + 1e-6)


@pytest.mark.parametrize("kwargs, field", [
    (dict(rate_max=-1.0), "actuators.rate_max"),
    (dict(rate_max=(1.0, 2.0)), "actuators.rate_max"),
    (dict(rate_max=float("nan")), "actuators.rate_max"),
    (dict(rate_max="fast"), "actuators.rate_max"),
    (dict(rate_max=1.0, bandwidth=0.0), "actuators.rate_bandwidth"),
    (dict(rate_max=1.0, bandwidth=math.inf), "actuators.rate_bandwidth"),
])
def test_rate_limiter_bad_input(kwargs, field):
    with pytest.raises(MmctlInputError, match=field):
        RateLimiter(**kwargs)


def test_the_limiter_tracks_the_saturated_command_no_windup():
    # a command far beyond u_max: the state slews to the limit and stays there, and comes back at once
    r, K, u_max = 100.0, 200.0, 5.0
    rl = RateLimiter(rate_max=r, bandwidth=K, u_max=u_max)
    np.testing.assert_array_equal(rl.steady_state(np.array([50.0, -50.0, 1.0, 0.0])), [5.0, -5.0, 1.0, 0.0])

    def command(t):
        return np.full(4, 500.0 if t < 0.5 else -1.0)

    sol = solve_ivp(lambda t, z: rl.rate(z, command(t)), (0.0, 0.6), np.zeros(4), method="DOP853", rtol=1e-10,
                    atol=1e-12, max_step=1e-3, dense_output=True)
    z = sol.sol(np.linspace(0.0, 0.6, 601))[0]
    assert z.max() <= u_max + 1e-9 and z[400:500].min() > u_max - 1e-6
    # after the command drops to -1 at t = 0.5 the state leaves the limit immediately, at the slew rate
    assert sol.sol(0.52)[0] == pytest.approx(u_max - r * 0.02, abs=1e-3)
    # without u_max (the plain first-order law) the state winds up towards the command
    plain = RateLimiter(rate_max=r, bandwidth=K)
    wound = solve_ivp(lambda t, z: plain.rate(z, command(t)), (0.0, 0.5), np.zeros(4), method="DOP853", rtol=1e-10,
                      atol=1e-12, max_step=1e-3).y[0, -1]
    assert wound == pytest.approx(r * 0.5, rel=1e-6)
