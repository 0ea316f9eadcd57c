"""The public API: names exported from ``mmctl`` (lazily: ``import mmctl`` stays cheap),
``to_nlsys(params=...)`` for python-control parameter sweeps, and the state-major view of a run."""

from __future__ import annotations

import dataclasses
import importlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mmctl
from mmctl.errors import MmctlInputError

ROOT = Path(__file__).resolve().parents[1]


def test_import_mmctl_and_version_import_no_numerical_library():
    code = ("import sys, mmctl; v = mmctl.__version__; "
            "print(','.join(m for m in ('numpy', 'scipy', 'pandas', 'control', 'cvxpy', 'mmctl.run') if m in sys.modules))")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""


@pytest.mark.parametrize("name", [n for n in mmctl.__all__ if n != "__version__"])
def test_every_exported_name_is_the_defining_modules_object(name):
    value = getattr(mmctl, name)
    assert value is getattr(importlib.import_module(mmctl._API[name]), name)
    assert name in dir(mmctl)


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'no_such_thing'"):
        mmctl.no_such_thing  # noqa: B018


def test_quick_start_through_the_package():
    scenario = mmctl.load_scenario("fig-3.2-known-circle", ["sim.t_final=1.0"])
    run = mmctl.run_scenario(scenario)
    assert isinstance(run, mmctl.Run) and run.result.status == "completed"
    r = run.result
    assert r.states.shape == (len(r.timeseries), run.loop.n_states)  # time-major
    assert r.states_by_state.shape == r.states.shape[::-1] and np.shares_memory(r.states_by_state, r.states)
    np.testing.assert_array_equal(r.states_by_state[2], r.states[:, 2])
    np.testing.assert_array_equal(r.t, r.timeseries["t"].to_numpy())


def _ellipse_loop():
    scenario = mmctl.load_scenario("fig-3.4-known-ellipse-pf1")
    loop = mmctl.build_closed_loop(scenario)
    from mmctl.assemble import initial_state

    return loop, initial_state(scenario, loop)


def test_to_nlsys_params_sweep_the_plant_like_a_rebuilt_loop():
    import control as ct

    loop, x0 = _ellipse_loop()
    sys_ = loop.to_nlsys()
    assert sys_.params["mb"] == loop.plant.mb and sys_.params["nominal_mb"] == loop.controller.params.mb
    t = np.linspace(0.0, 2.0, 81)
    kw = dict(solve_ivp_method="DOP853", solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-11})
    swept = ct.input_output_response(sys_, t, np.zeros((4, len(t))), x0, params={"mb": 7.0, "m2": 0.6}, **kw)
    # the independent route: a loop whose plant is rebuilt with those masses, its own export, no params
    rebuilt = dataclasses.replace(loop, plant=dataclasses.replace(loop.plant, mb=7.0, m2=0.6))
    assert not rebuilt.matched
    direct = ct.input_output_response(rebuilt.to_nlsys(), t, np.zeros((4, len(t))), x0, **kw)
    np.testing.assert_allclose(swept.states, direct.states, atol=1e-9)
    # and against mmctl's own simulator of the rebuilt loop (its states are time-major)
    res = mmctl.simulate_loop(rebuilt, x0, mmctl.SimOptions(t_final=2.0, dt_output=0.025))
    np.testing.assert_allclose(swept.states, res.states_by_state, atol=1e-6)
    nominal = ct.input_output_response(sys_, t, np.zeros((4, len(t))), x0, **kw)
    assert np.max(np.abs(nominal.states - swept.states)) > 1e-3  # the masses matter
    # both the plant and the controller's model swept: a matched loop again
    matched = loop.to_nlsys(params={"mb": 7.0, "nominal_mb": 7.0})
    resp = ct.input_output_response(matched, t, np.zeros((4, len(t))), x0, **kw)
    both = dataclasses.replace(loop, plant=dataclasses.replace(loop.plant, mb=7.0),
                               controller=dataclasses.replace(loop.controller, params=dataclasses.replace(loop.controller.params, mb=7.0)))
    assert both.matched
    np.testing.assert_allclose(resp.states, ct.input_output_response(both.to_nlsys(), t, np.zeros((4, len(t))), x0, **kw).states,
                               atol=1e-9)


def test_to_nlsys_refuses_unknown_or_bad_params():
    loop, _ = _ellipse_loop()
    with pytest.raises(MmctlInputError, match="params: unknown parameter"):
        loop.to_nlsys(params={"mass": 3.0})
    with pytest.raises(MmctlInputError, match="params: mb must be a positive finite number"):
        loop.to_nlsys(params={"mb": -1.0})
