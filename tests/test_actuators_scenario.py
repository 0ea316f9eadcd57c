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
    ("actuators.rate_max=3", "actuators"),
])
def test_actuators_bad_input(override, match):
    with pytest.raises(MmctlInputError, match=match):
        load_scenario("orbit-circle-l0.5", [override])


def test_actuators_not_for_adaptive_loops():
    with pytest.raises(MmctlInputError, match="actuators"):
        load_scenario("fig-4.2-unknown-circle", ["actuators.u_max=50"])
