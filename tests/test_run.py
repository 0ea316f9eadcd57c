"""One closed loop, one run, handed down (issue 9): Run, what the loop says it is, the
controller protocol, stop reasons as values, and one simulation per design review."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mmctl import paths
from mmctl.analysis.excitation import DEFAULT_STRIDE, default_window, excitation_tables, true_parameters
from mmctl.analysis.orbits import OrbitOptions, analyze_orbit
from mmctl.assemble import build_closed_loop, initial_state, sim_options
from mmctl.cli import main
from mmctl.closedloop import ClosedLoop
from mmctl.control.protocol import Controller, KnownPathController, SensedController
from mmctl.errors import MmctlInputError
from mmctl.outputs import CircleOutput, KnownPathOutput, OutputMap
from mmctl.run import Run, run_scenario
from mmctl.scenario import load_scenario
from mmctl.simulate import StopReason, simulate


# ----------------------------------------------------------------------------- Run


def test_run_is_built_and_simulated_once_and_matches_a_direct_simulation():
    scenario = load_scenario("fig-3.2-known-circle", ["sim.t_final=2"])
    run = run_scenario(scenario)
    assert isinstance(run, Run) and run.scenario is scenario and run.name == scenario.name
    loop = build_closed_loop(scenario)
    x0 = initial_state(scenario, loop)
    np.testing.assert_array_equal(run.x0, x0)
    assert run.options == sim_options(scenario)
    direct = simulate(loop, x0, options=sim_options(scenario))
    pd.testing.assert_frame_equal(run.result.timeseries, direct.timeseries)
    assert run.result.metrics == {**direct.metrics}
    with pytest.raises(Exception):
        run.loop = loop  # frozen


# ----------------------------------------------------------------------------- the loop says what it is


def test_loop_properties_of_pf1_pf2_and_adaptive_loops():
    circle = build_closed_loop(load_scenario("fig-3.2-known-circle"))
    sc = load_scenario("fig-3.2-known-circle")
    assert isinstance(circle.curve, paths.Circle)
    assert circle.curve.radius == sc.path.radius and tuple(circle.curve.center) == tuple(sc.path.center)
    assert not circle.adaptive and circle.known_path and circle.sensor is None
    assert circle.velocity_tracking == (sc.timing.kind == "velocity")
    assert circle.exosystem is circle.controller.timing
    np.testing.assert_array_equal(circle.curve_centroid, np.asarray(sc.path.center, dtype=float))

    ellipse = build_closed_loop(load_scenario("fig-3.7-ellipse-pf2"))
    assert isinstance(ellipse.curve, paths.Ellipse) and ellipse.velocity_tracking
    assert not ellipse.exact_timing and ellipse.nominal_rate is None  # PF2's frozen circle: eta2 is not dlam*/dt

    adaptive = build_closed_loop(load_scenario("fig-4.2-unknown-circle"))
    assert adaptive.adaptive and not adaptive.known_path and adaptive.sensor is not None
    assert adaptive.curve is adaptive.sensor.curve  # the TRUE path, not the controller's estimate
    # the centroid of the sampled true circle is its centre
    np.testing.assert_allclose(adaptive.curve_centroid, adaptive.curve.center, atol=1e-12)


def test_nominal_rate_is_the_commanded_rate_on_exact_loops():
    loop = build_closed_loop(load_scenario("orbit-circle-l0.5"))
    assert loop.exact_timing
    t = loop.exosystem
    assert loop.nominal_rate == pytest.approx(float(t.Q @ t.w0))
    pos = build_closed_loop(load_scenario("orbit-circle-position-l0.5"))
    assert not pos.velocity_tracking and pos.nominal_rate == pytest.approx(float(pos.exosystem.Q @ pos.exosystem.S @ pos.exosystem.w0))


def test_with_robot_replaces_plant_and_controller_model():
    loop = build_closed_loop(load_scenario("orbit-circle-l0.5", ["controller_robot.mb=6.0"]))
    other = loop.with_robot(l1=0.3, l2=0.9)
    assert (other.plant.l1, other.plant.l2) == (0.3, 0.9)
    assert (other.controller.params.l1, other.controller.params.l2) == (0.3, 0.9)
    assert other.controller.params.mb == 6.0 and other.plant.mb == loop.plant.mb  # the rest kept
    assert other.controller.gains == loop.controller.gains and other.curve == loop.curve
    # the same as building the scenario at those lengths
    sc = load_scenario("orbit-circle-l0.5", ["controller_robot.mb=6.0", "robot.l1=0.3", "robot.l2=0.9",
                                             "controller_robot.l1=0.3", "controller_robot.l2=0.9"])
    built = build_closed_loop(sc)
    x = built.initial_state(sc.initial.q)
    np.testing.assert_allclose(other.vector_field(0.0, x), built.vector_field(0.0, x), rtol=0, atol=0)


# ----------------------------------------------------------------------------- protocol


def test_controllers_and_output_maps_subclass_the_protocol():
    pf = build_closed_loop(load_scenario("fig-3.2-known-circle")).controller
    ad = build_closed_loop(load_scenario("fig-4.2-unknown-circle")).controller
    assert isinstance(pf, KnownPathController) and isinstance(pf.output_map, KnownPathOutput)
    assert isinstance(ad, SensedController) and ad.needs_sensor and ad.adaptive
    assert isinstance(ad.output_map, OutputMap) and not isinstance(ad.output_map, KnownPathOutput)
    # the scalar fast paths agree with the batched evaluation (contract points 2, 8, 9)
    loop = build_closed_loop(load_scenario("fig-3.2-known-circle"))
    x = loop.initial_state(load_scenario("fig-3.2-known-circle").initial.q, [0.1, -0.2, 0.3, 0.05])
    sig = loop.controller_signals(x)
    np.testing.assert_allclose(pf._tau_single(x[:5].tolist(), x[5:9].tolist(), x[9:].tolist()), sig.tau, rtol=1e-12, atol=1e-12)
    det, margin, gap = loop._domain_single(x)
    assert det == pytest.approx(float(sig.det_task), rel=1e-12) and margin == pytest.approx(float(sig.margin), rel=1e-12)


def test_an_incomplete_controller_cannot_be_made_and_a_foreign_one_is_refused():
    class Half(KnownPathController):  # no _tau_single, _domain_single, evaluate, ...
        pass

    with pytest.raises(TypeError):
        Half()

    class Incomplete(OutputMap):
        def evaluate(self, p, pdot):
            return None

    with pytest.raises(TypeError):
        Incomplete()
    loop = build_closed_loop(load_scenario("fig-3.2-known-circle"))
    with pytest.raises(MmctlInputError, match="controller"):
        ClosedLoop(plant=loop.plant, controller=object())


# ----------------------------------------------------------------------------- stop reasons


def test_stop_reasons_are_values_with_the_sentence_as_message():
    ok = run_scenario(load_scenario("fig-3.2-known-circle", ["sim.t_final=1"])).result
    assert ok.stop_reason is StopReason.COMPLETED and ok.stop_reason.completed and ok.reason == ""
    # a margin too large to keep: the run leaves the projection's domain and stops with MARGIN
    run = run_scenario(load_scenario("orbit-circle-l0.5", ["sim.margin_min=1.5"]))
    res = run.result
    assert res.status == "stopped" and res.stop_reason is StopReason.MARGIN
    assert res.reason.startswith(StopReason.MARGIN.value + " at t = ")
    assert res.reason.endswith(StopReason.MARGIN.message.format(thr=1.5))
    assert res.metrics["reason"] == res.reason and res.metrics["status"] == "stopped"
    assert {r.value for r in StopReason} == {"completed", "det", "margin", "gap", "non-finite", "integrator-failed",
                                             "diverged", "step-size", "rhs-budget", "wall-time", "interrupted"}


# ----------------------------------------------------------------------------- one simulation per review


def _count_simulations(monkeypatch, log: Path):
    """Count every closed-loop simulation, also in the forked orbit process (appends to ``log``)."""
    import mmctl.analysis.orbits as orbits_mod
    import mmctl.run as run_mod
    import mmctl.simulate as simulate_mod

    real = simulate_mod.simulate

    def counted(*args, **kwargs):
        with open(log, "a") as fh:
            fh.write("simulate\n")
        return real(*args, **kwargs)

    for mod in (simulate_mod, run_mod, orbits_mod):
        monkeypatch.setattr(mod, "simulate", counted)
    return lambda: len(log.read_text().splitlines()) if log.exists() else 0


@pytest.mark.slow
def test_design_review_of_a_velocity_tracking_loop_simulates_once(monkeypatch, tmp_path):
    from mmctl.report.review import ReviewOptions, review

    scenario = load_scenario("orbit-circle-l0.5", ["sim.t_final=12"])
    count = _count_simulations(monkeypatch, tmp_path / "calls.log")
    rv = review(scenario, options=ReviewOptions(orbit="on", orbit_timeout=600))
    assert rv.sections["orbit"].status == "ok", rv.sections["orbit"].message
    assert rv.loop.velocity_tracking and not rv.adaptive
    assert count() == 1  # the report's run IS the orbit analysis's transient
    # its numbers are those of the orbit analysis simulating its own transient (the old way)
    monkeypatch.undo()
    loop = build_closed_loop(scenario)
    alone = analyze_orbit(loop, initial_state(scenario, loop), sim_options=sim_options(scenario), options=OrbitOptions(),
                          name=scenario.name)
    frames = rv.sections["orbit"].data.frames
    pd.testing.assert_frame_equal(frames["floquet.csv"], alone.modes.reset_index(drop=True))
    pd.testing.assert_frame_equal(frames["returns.csv"], alone.returns.reset_index(drop=True))
    pd.testing.assert_frame_equal(frames["internal_modes.csv"], alone.internal_modes_frame())
    assert rv.sections["orbit"].data.verdict == alone.verdict
    pd.testing.assert_frame_equal(rv.frames["metrics.csv"], alone.transient.metrics_frame())


# ----------------------------------------------------------------------------- PE: one default, one builder


def test_pe_defaults_live_in_the_analysis_and_follow_the_loop():
    loop = build_closed_loop(load_scenario("fig-4.2-unknown-circle"))
    t = loop.exosystem
    assert default_window(loop) == pytest.approx(2 * np.pi / abs(float(t.Q @ t.w0)))
    assert default_window(build_closed_loop(load_scenario("fig-4.6-unknown-ellipse"))) == 40.0
    from mmctl.report.review import ReviewOptions

    assert ReviewOptions().pe_stride == DEFAULT_STRIDE


def test_true_parameters_on_the_circle_are_the_loops_path():
    run = run_scenario(load_scenario("fig-4.2-unknown-circle", ["sim.t_final=1", "sim.dt_output=0.1"]))
    est = true_parameters(run.loop, run.result.timeseries)
    assert np.all(est["r_true"] == run.loop.curve.radius)
    assert np.all(est["c1_true"] == run.loop.curve.center[0]) and np.all(est["c2_true"] == run.loop.curve.center[1])
    pe, est2 = excitation_tables(run.loop, run.result.timeseries, window=0.5)
    pd.testing.assert_frame_equal(est, est2)
    assert pe.window == 0.5


@pytest.mark.slow
def test_mmctl_pe_and_the_report_give_the_same_pe_numbers(tmp_path):
    overrides = ["--set", "sim.t_final=30"]
    assert main(["pe", "fig-4.2-unknown-circle", *overrides, "--out", str(tmp_path / "pe")]) == 0
    rc = main(["report", "fig-4.2-unknown-circle", *overrides, "--orbit", "off", "--quiet", "--out", str(tmp_path / "report")])
    assert rc in (0, 3)
    for name in ("pe.csv", "estimates.csv"):
        a = pd.read_csv(tmp_path / "pe" / name)
        b = pd.read_csv(tmp_path / "report" / name)
        assert len(a) > 10
        pd.testing.assert_frame_equal(a, b)
