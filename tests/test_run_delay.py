"""A scenario with an [actuators] delay: simulated as the delay-differential loop (run_scenario, mmctl simulate)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mmctl.assemble import build_closed_loop
from mmctl.closedloop import ClosedLoop
from mmctl.delay import simulate_delay_result
from mmctl.errors import MmctlInputError
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario

SETS = ("actuators.delay=0.05", "sim.t_final=3.0")


def test_a_delay_scenario_runs_the_delay_differential_loop():
    sc = load_scenario("orbit-circle-l0.5", SETS)
    run = run_scenario(sc, delay_model="history")
    assert run.delay == 0.05
    assert isinstance(run.loop, ClosedLoop)  # the plain loop: the delay is the simulator's
    ref = simulate_delay_result(run.loop, run.x0, 0.05, run.options)
    np.testing.assert_allclose(run.result.states[-1], ref.states[-1], rtol=0, atol=1e-12)
    # the plain loop's run differs: the delay acts
    plain = run_scenario(load_scenario("orbit-circle-l0.5", ("sim.t_final=3.0",)))
    assert plain.delay == 0.0
    assert np.max(np.abs(plain.result.states[-1] - run.result.states[-1])) > 1e-3


def test_a_delay_scenario_is_refused_where_a_vector_field_is_analysed():
    sc = load_scenario("orbit-circle-l0.5", SETS)
    with pytest.raises(MmctlInputError, match="actuators.delay"):
        run_scenario(sc)
    with pytest.raises(MmctlInputError, match="actuators.delay"):
        build_closed_loop(sc)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "mmctl.cli", *args], capture_output=True, text=True, timeout=600)


def test_cli_simulate_of_a_delay_scenario_agrees_with_its_pade_approximation(tmp_path):
    common = ["simulate", "orbit-circle-l0.5", "--set", "actuators.delay=0.05", "--set", "sim.t_final=1.0", "--json"]
    dde = _cli(*common, "--out", str(tmp_path / "dde"))
    assert dde.returncode == 0, dde.stderr
    pade = _cli(*common, "--delay-model", "pade", "--out", str(tmp_path / "pade"))
    assert pade.returncode == 0, pade.stderr
    j_dde, j_pade = json.loads(dde.stdout), json.loads(pade.stdout)
    assert (j_dde["input_delay_s"], j_dde["delay_model"]) == (0.05, "dde")
    assert (j_pade["input_delay_s"], j_pade["delay_model"]) == (0.05, "pade")
    m_dde, m_pade = j_dde["metrics"], j_pade["metrics"]
    # two routes to the same delayed loop: the [8/8] approximant's error at the loop's frequencies is tiny
    assert m_dde["e_pf"] == pytest.approx(m_pade["e_pf"], rel=1e-4)
    assert m_dde["final_dist"] == pytest.approx(m_pade["final_dist"], rel=1e-3, abs=1e-6)


def test_cli_simulate_prints_how_the_delay_was_simulated(tmp_path):
    r = _cli("simulate", "orbit-circle-l0.5", "--set", "actuators.delay=0.05", "--set", "sim.t_final=0.5",
             "--out", str(tmp_path / "d"))
    assert r.returncode == 0, r.stderr
    assert "delay      0.05 s" in r.stdout and "delay-differential" in r.stdout


def test_cli_orbit_of_a_delay_scenario_is_one_line_naming_the_field(tmp_path):
    r = _cli("orbit", "orbit-circle-l0.5", "--set", "actuators.delay=0.05", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "actuators.delay" in lines[0] and "Traceback" not in r.stderr
