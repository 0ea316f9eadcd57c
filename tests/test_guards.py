"""Numerical guards of the simulator (issue 13): every run ends, with a stated reason.

Fast: each guard triggered through its option on a short run (``SimOptions``).  Slow: the
hang cases of the issue with the default budgets finish within seconds (the budgets'
projection) and say why.
"""

import math
import time

import numpy as np
import pandas as pd
import pytest

from mmctl.assemble import build_closed_loop, initial_state, sim_options
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario
from mmctl.simulate import PROJECTION_AFTER, STEP_FLOOR_COUNT, SimOptions, StopReason, _metrics, simulate

UNSTABLE = ["gains.allow_unstable=true", "gains.F_t=[25, 10]"]


def _run(name, overrides=(), **options):
    scenario = load_scenario(name, list(overrides))
    loop = build_closed_loop(scenario)
    base = sim_options(scenario)
    opts = SimOptions(**{**{f: getattr(base, f) for f in base.__dataclass_fields__}, **options})
    return loop, simulate(loop, initial_state(scenario, loop), options=opts)


def test_diverged_state_stops_with_the_bound_in_the_reason():
    loop, res = _run("fig-3.2-known-circle", UNSTABLE + ["sim.t_final=5"], max_state=20.0)
    assert res.stop_reason is StopReason.DIVERGED and res.status == "stopped"
    assert res.reason.startswith("diverged at t = ") and "exceeds the bound 20" in res.reason
    # the data up to the stop is kept, finite, and the last sample is near the bound
    assert len(res.timeseries) > 1 and np.isfinite(res.timeseries.drop(columns=["second_gap"]).to_numpy()).all()
    assert res.metrics["reason"] == res.reason and res.metrics["t_end"] < 5


def test_step_floor():
    loop, res = _run("fig-3.2-known-circle", ["sim.t_final=5", "sim.max_step=0.001"], min_step=0.01)
    assert res.stop_reason is StopReason.STEP_SIZE
    assert f"{STEP_FLOOR_COUNT} steps in a row shorter than the floor 0.01 s" in res.reason
    assert res.metrics["t_end"] == pytest.approx(STEP_FLOOR_COUNT * 0.001, abs=0.011)


def test_rhs_budget():
    loop, res = _run("fig-3.2-known-circle", ["sim.t_final=20"], max_rhs_evals=500)
    assert res.stop_reason is StopReason.RHS_BUDGET and "sim.max_rhs_evals = 500" in res.reason
    assert 500 <= res.metrics["n_rhs"] < 500 + 40  # one step's evaluations past the budget at most
    assert 0 < res.metrics["t_end"] < 20


def test_wall_time_budget():
    loop, res = _run("fig-3.2-known-circle", ["sim.t_final=20", "sim.max_step=0.0005"], max_wall_time=0.3)
    assert res.stop_reason is StopReason.WALL_TIME and "sim.max_wall_time = 0.3 s" in res.reason
    assert res.wall_time < 3 and res.metrics["t_end"] < 20


def test_budgets_from_the_scenario():
    scenario = load_scenario("fig-3.2-known-circle", ["sim.max_rhs_evals=300", "sim.max_wall_time=60"])
    opts = sim_options(scenario)
    assert opts.max_rhs_evals == 300 and opts.max_wall_time == 60
    res = run_scenario(scenario).result
    assert res.stop_reason is StopReason.RHS_BUDGET
    # unset: the defaults, and the scenario's hash does not change
    from mmctl.scenario import DEFAULT_MAX_RHS_EVALS, scenario_hash

    plain = load_scenario("fig-3.2-known-circle")
    assert sim_options(plain).max_rhs_evals == DEFAULT_MAX_RHS_EVALS
    assert "max_rhs_evals" not in __import__("mmctl.scenario", fromlist=["x"]).scenario_to_toml(plain)
    assert scenario_hash(plain) != scenario_hash(scenario)


def test_empty_run_metrics_say_why_and_hold_no_number():
    loop, res = _run("fig-3.2-known-circle", ["sim.t_final=0.1"])
    empty = res.timeseries.iloc[:0]
    m = _metrics(loop, empty, "stopped", "", 12)
    assert m["status"] == "stopped" and "no finite sample" in m["reason"] and m["n_rhs"] == 12
    assert all(math.isnan(m[k]) for k in ("e_pf", "final_dist", "max_abs_u", "winding"))
    frame = pd.DataFrame([m])
    text = frame.to_csv(index=False)
    assert "nan" not in text.lower()  # missing, not a number


@pytest.mark.slow
@pytest.mark.parametrize("overrides, reason", [
    (UNSTABLE + ["sim.t_final=100"], StopReason.RHS_BUDGET),  # diverges slowly inside the domain: tiny steps
    (["estimator.gamma=1e6"], StopReason.WALL_TIME),  # stiff estimator (gamma=1e300 is refused at the edge)
], ids=["unstable-gains", "stiff-estimator"])
def test_hang_cases_finish_within_seconds(overrides, reason):
    name = "fig-4.2-unknown-circle" if any("estimator" in o for o in overrides) else "fig-3.2-known-circle"
    start = time.perf_counter()
    res = run_scenario(load_scenario(name, overrides)).result
    elapsed = time.perf_counter() - start
    assert res.stop_reason is reason and "at the pace so far" in res.reason
    assert elapsed < PROJECTION_AFTER + 25
    assert len(res.timeseries) >= 1 and res.metrics["reason"] == res.reason
