"""The scenario's ``[actuators]`` table (issue 12): the saturation of the plant input, built into the loop."""

import tomllib

import numpy as np
import pytest

from mmctl.errors import MmctlInputError
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario, scenario_hash, scenario_to_toml
from mmctl.scenario.validation import parse_scenario


def test_no_table_is_the_ideal_actuator():
    s = load_scenario("orbit-circle-l0.5", ["sim.t_final=1"])
    assert s.actuators is None and "[actuators]" not in scenario_to_toml(s)
    r = run_scenario(s)
    assert r.loop.actuator.identity and r.loop.matched


def test_saturation_reaches_the_plant():
    base = ["sim.t_final=2"]
    free = run_scenario(load_scenario("orbit-circle-l0.5", base))
    s = load_scenario("orbit-circle-l0.5", base + ["actuators.u_max=[1000, 1000, 5, 1000]"])
    assert s.actuators.u_max == (1000.0, 1000.0, 5.0, 1000.0)
    # canonical TOML round trip, and a different hash from the ideal actuator's
    assert parse_scenario(tomllib.loads(scenario_to_toml(s))).actuators == s.actuators
    assert scenario_hash(s) != scenario_hash(load_scenario("orbit-circle-l0.5", base))
    r = run_scenario(s)
    assert r.loop.actuator.u_max == s.actuators.u_max and not r.loop.matched
    u3_free = np.abs(free.result.timeseries["u3"].to_numpy())
    u3 = np.abs(r.result.timeseries["u3"].to_numpy())
    assert u3_free.max() > 5.0  # the ideal run asks for more than the limit
    assert u3.max() <= 5.0 + 1e-12 and u3.max() == pytest.approx(5.0)  # the plant receives at most the limit
    # a number applies to all four inputs
    assert load_scenario("orbit-circle-l0.5", ["actuators.u_max=20"]).actuators.u_max == (20.0,) * 4


@pytest.mark.parametrize("override, match", [
    ("actuators.u_max=-1", "actuators.u_max"),
    ("actuators.u_max=[1, 2, 3]", "actuators.u_max"),
    ("actuators.rate_max=-3", "actuators.rate_max"),
    ("actuators.rate_max=[1, 2]", "actuators.rate_max"),
    ("actuators.rate_bandwidth=0", "actuators.rate_bandwidth"),
    ("actuators.rate_bandwidth=nan", "actuators.rate_bandwidth"),
])
def test_actuators_bad_input(override, match):
    with pytest.raises(MmctlInputError, match=match):
        load_scenario("orbit-circle-l0.5", [override])


def test_actuators_not_for_adaptive_loops():
    with pytest.raises(MmctlInputError, match="actuators"):
        load_scenario("fig-4.2-unknown-circle", ["actuators.u_max=50"])


# the scenario's start moved close to the circle (the bundled one starts 1.9 m outside)
NEAR = ["initial.q=[0.0, 0.7853981633974483, -0.15, 1.31, 0.0]"]


def test_rate_limit_reaches_the_plant():
    from mmctl.actuation import ActuatedLoop
    from mmctl.ratelimit import RateLimiter

    s = load_scenario("orbit-circle-l0.5", ["sim.t_final=1.5", "actuators.u_max=20", "actuators.rate_max=[150, 150, 80, 150]"] + NEAR)
    assert s.actuators.rate_max == (150.0, 150.0, 80.0, 150.0) and s.actuators.rate_bandwidth == 200.0
    assert parse_scenario(tomllib.loads(scenario_to_toml(s))).actuators == s.actuators
    r = run_scenario(s)
    assert isinstance(r.loop, ActuatedLoop) and isinstance(r.loop.dynamics, RateLimiter) and r.loop.point == "input"
    assert r.loop.dynamics.bandwidth == 200.0 and r.loop.actuator.u_max == (20.0,) * 4
    # the initial actuator state: at rest under the initial command, what it can deliver of it (sat to u_max)
    z0 = r.x0[r.loop.n_base_states:]
    c0 = r.loop.command(r.x0[:r.loop.n_base_states])
    assert np.abs(c0).max() > 20.0  # the start asks for more than the limit
    np.testing.assert_allclose(z0, np.clip(c0, -20.0, 20.0), rtol=1e-12)
    ts = r.result.timeseries
    assert r.result.status == "completed", r.result.reason
    t = ts["t"].to_numpy()
    free = run_scenario(load_scenario("orbit-circle-l0.5", ["sim.t_final=1.5", "actuators.u_max=20"] + NEAR)).result.timeseries
    for i, limit in enumerate(s.actuators.rate_max, start=1):
        u = ts[f"u{i}"].to_numpy()
        assert np.abs(u).max() <= 20.0 + 1e-12  # the saturation after the limiter
        z = ts[f"rate_z{i}"].to_numpy()
        # the delivered force never slews faster than the limit (chords of the output grid)
        assert np.max(np.abs(np.diff(z) / np.diff(t))) <= limit * (1 + 1e-6)
    # and the limit is active: the unlimited run's force slews faster on the base's forward force
    u3 = free["u3"].to_numpy()
    assert np.max(np.abs(np.diff(u3) / np.diff(free["t"].to_numpy()))) > 2 * 80.0


def test_a_fast_wide_rate_limiter_approaches_the_unlimited_loop():
    # K -> inf and r -> inf: the first-order actuator becomes the identity (lag 1/K)
    base = ["sim.t_final=0.5", "actuators.u_max=20"] + NEAR
    free = run_scenario(load_scenario("orbit-circle-l0.5", base)).result.states[-1]
    diffs = []
    for K in (200.0, 2000.0):
        r = run_scenario(load_scenario("orbit-circle-l0.5", base + ["actuators.rate_max=1e6", f"actuators.rate_bandwidth={K}"]))
        diffs.append(np.max(np.abs(r.result.states[-1][:free.size] - free)))
    assert diffs[1] < diffs[0] / 5  # first order in 1/K
    assert diffs[1] < 1e-2
