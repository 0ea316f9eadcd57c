"""Compiled kernels (mmctl.engine) against the checked numpy definitions.

* the compiled vector field equals ``ClosedLoop.vector_field`` (batched numpy route) on random
  states of every output/path/variant/level/timing kind, matched and mismatched;
* the warm-started projection with its certificate equals the global projection
  (``ClosedCurve.project``), including near the medial axis and with bad warm starts;
* the compiled run equals ``mmctl.simulate.simulate`` on bundled scenarios;
* an ensemble member equals the single run of that member; a member that meets the
  decoupling singularity stops with that reason while the others complete.
"""

import dataclasses

import numpy as np
import pytest

from mmctl import model, paths
from mmctl.assemble import build_closed_loop, initial_state, sim_options
from mmctl.closedloop import ClosedLoop
from mmctl.control.linear import Gains
from mmctl.control.pathfollowing import PathFollowingController
from mmctl.control.timing import PositionTiming, constant_speed_timing, north_south_timing, traverse_timing
from mmctl.engine import kernels as K
from mmctl.engine.compile import compile_loop, curve_reach
from mmctl.engine.ensemble import integrate_compiled, simulate_ensemble
from mmctl.errors import MmctlInputError
from mmctl.outputs import CircleOutput, CurveOutput, OsculatingOutput
from mmctl.scenario import load_scenario
from mmctl.simulate import SimOptions, StopReason, simulate

PARAMS = model.RobotParams()
MISMATCHED = model.RobotParams(l1=1.05, l2=0.93, mb=6.5, m1=1.3, m2=0.7, Iz=1.4)
POSITION_GAINS = Gains(F_t=[-25, -10], F_k=[-12, -7], F_zeta=[-9, -6])
VELOCITY_GAINS = Gains(F_t=[-25, -10], F_k=[-28], F_zeta=[-9, -6])
ELLIPSE = paths.Ellipse(a=2.0, b=1.0, center=(1.0, 1.0))
TILTED = paths.Ellipse(a=1.5, b=0.8, center=(0.5, -0.3), angle=0.4)
CIRCLE = paths.Circle(radius=1.9, center=(0.2, -0.1))
FOURIER = paths.FourierCurve(x_cos=[1.0, 2.0, 0.15], x_sin=[0.0, 0.0, 0.1], y_cos=[1.0, 0.0, 0.05], y_sin=[0.0, 1.2, -0.1])
_th = np.linspace(0.0, 2 * np.pi, 13)[:-1]
SPLINE = paths.SplineCurve(waypoints=np.stack([1.0 + 2.0 * np.cos(_th), 1.0 + 1.1 * np.sin(_th) + 0.2 * np.cos(2 * _th)], axis=-1))
WAVY = paths.FourierCurve(x_cos=[0.0, 2.0, 0.0, 0.3], x_sin=[0.0, 0.0, 0.0, 0.0], y_cos=[0.0, 0.0, 0.0, 0.0], y_sin=[0.0, 1.0, 0.0, 0.3])
ELLIPSE_POSITION = PositionTiming(S=[[0.0, 1.0], [0.0, 0.0]], Q=[1.0, 0.0], w0=[0.0, 0.8])


def _loop(output_map, timing=None, plant=PARAMS):
    timing = timing or constant_speed_timing(1.0)
    gains = POSITION_GAINS if timing.kind == "position" else VELOCITY_GAINS
    return ClosedLoop(plant=plant, controller=PathFollowingController(output_map, gains, timing, PARAMS))


KINDS = {
    "circle-closed-form-traverse": (CircleOutput(1.9, (0.3, -0.2)), traverse_timing()),
    "circle-closed-form-north-south": (CircleOutput(1.2), north_south_timing()),
    "circle-curve-3.30": (CurveOutput(CIRCLE, variant="thesis-3.30"), None),
    "ellipse-exact-implicit": (CurveOutput(ELLIPSE), None),
    "ellipse-exact-distance": (CurveOutput(ELLIPSE, level="distance"), None),
    "ellipse-3.30-implicit": (CurveOutput(ELLIPSE, variant="thesis-3.30"), None),
    "ellipse-3.30-distance": (CurveOutput(ELLIPSE, variant="thesis-3.30", level="distance"), None),
    "tilted-ellipse-position": (CurveOutput(TILTED), ELLIPSE_POSITION),
    "pf2-ellipse": (OsculatingOutput(ELLIPSE), None),
    "pf2-tilted": (OsculatingOutput(TILTED), None),
    "fourier-exact-distance": (CurveOutput(FOURIER, level="distance"), None),
    "fourier-3.30-position": (CurveOutput(FOURIER, variant="thesis-3.30", level="distance"), ELLIPSE_POSITION),
    "wavy-fourier-distance": (CurveOutput(WAVY, level="distance"), None),
    "spline-exact-distance": (CurveOutput(SPLINE, level="distance"), None),
    "pf2-spline": (OsculatingOutput(SPLINE), None),
}


def _random_states(loop, rng, m):
    """States near the path: the base (0.2, 0.4, 2.2, 2.1) region plus noise, random rates."""
    q = np.array([0.2, 0.4, 2.2, 2.1, 0.1]) + rng.normal(scale=0.35, size=(m, 5))
    x = loop.initial_state(q, rng.normal(scale=0.6, size=(m, 4)))
    x[:, 9:] += rng.normal(scale=0.3, size=(m, loop.n_controller_states))
    return x


@pytest.mark.parametrize("plant", [PARAMS, MISMATCHED], ids=["matched", "mismatched"])
@pytest.mark.parametrize("kind", list(KINDS))
def test_compiled_vector_field_equals_checked(kind, plant):
    """compiled rhs == ClosedLoop.vector_field (batched numpy) to 1e-12 relative, cold and warm."""
    output_map, timing = KINDS[kind]
    loop = _loop(output_map, timing, plant)
    c = compile_loop(loop)
    rng = np.random.default_rng(abs(hash(kind)) % 2**32)
    X = _random_states(loop, rng, 60)
    ref = loop.vector_field(0.0, X)
    rows = np.all(np.isfinite(ref), axis=1)
    assert rows.sum() >= 50
    cold = K.rhs_batch(X, c.flags, c.params, np.full(len(X), np.nan))
    # warm starts: the true lambda* perturbed (what the integrator carries between calls)
    if c.flags[K.F_OUT] != K.OUT_CIRCLE:
        p = model.end_effector(X[:, :5], PARAMS)
        lam = output_map.curve.project(p).lam + rng.normal(scale=0.05, size=len(X))
    else:
        lam = np.full(len(X), np.nan)
    warm = K.rhs_batch(X, c.flags, c.params, lam)
    scale = np.max(np.abs(ref[rows]), axis=1, keepdims=True)
    for got in (cold, warm):
        err = np.max(np.abs(got[rows] - ref[rows]) / scale)
        assert err <= 1e-12, f"{kind}: relative deviation {err:.2e}"


@pytest.mark.parametrize("plant", [PARAMS, MISMATCHED], ids=["matched", "mismatched"])
@pytest.mark.parametrize("kind", ["circle-closed-form-traverse", "ellipse-exact-implicit", "pf2-tilted", "spline-exact-distance",
                                  "adaptive-ellipse"])
def test_compiled_field_with_a_static_actuator_equals_checked(kind, plant):
    """A non-unit actuator gain and an ACTIVE saturation (Actuator.apply after (2.27)): compiled ==
    vector_field to 1e-12 relative; the run's u columns are the force the plant receives."""
    from mmctl.closedloop import Actuator
    from mmctl.engine.field import CompiledField, fast_field

    if kind == "adaptive-ellipse":
        base, x0 = ADAPTIVE["fig-4.6-unknown-ellipse"]
        base = dataclasses.replace(base, plant=plant)
        X = x0 + 0.1 * np.random.default_rng(3).standard_normal((60, x0.size))
    else:
        base = _loop(*KINDS[kind], plant)
        X = _random_states(base, np.random.default_rng(8), 60)
    q, v, w = base.split(X)
    u = model.preliminary_feedback(q, v, base.controller_signals(X).tau, base.controller.params)
    gain = (0.8, 1.3, 0.6, 1.1)
    u_max = tuple(float(m) for m in np.median(np.abs(u * np.asarray(gain)), axis=0))  # half the states saturate
    loop = dataclasses.replace(base, actuator=Actuator(gain=gain, u_max=u_max))
    assert not loop.matched and compile_loop(loop, horizon=1.0).flags[K.F_ACTUATED] == 1
    ref = loop.vector_field(0.3, X)
    rows = np.all(np.isfinite(ref), axis=1)
    assert rows.sum() >= 50
    assert np.abs(ref - base.vector_field(0.3, X))[rows][:, 5:9].max() > 1e-3  # the actuator acts
    c = compile_loop(loop, horizon=1.0)
    got = K.rhs_batch(X, c.flags, c.params, np.full(len(X), np.nan), 0.3)
    scale = np.max(np.abs(ref[rows]), axis=1, keepdims=True)
    assert np.max(np.abs(got[rows] - ref[rows]) / scale) <= 1e-12
    if not loop.adaptive:
        assert isinstance(fast_field(loop, engine="compiled"), CompiledField)  # what the margin analyses call
        # a compiled run: max |u| is that of the applied (saturated) force
        opt = SimOptions(t_final=0.5)
        dom = K.domain_batch(X, c.flags, c.params)
        inside = (np.abs(dom[:, 0]) > 0.2) & (dom[:, 1] > 0.2) & (dom[:, 2] > 0.05)
        x_start = X[np.argmax(inside)]  # a state well inside the domain
        assert inside.any()
        a = simulate(loop, x_start, options=opt, engine="compiled")
        b = simulate(loop, x_start, options=opt, engine="numpy")
        assert (a.status, a.stop_reason) == (b.status, b.stop_reason)
        np.testing.assert_allclose(a.states[-1], b.states[-1], rtol=1e-6, atol=1e-6)
        for i in range(4):
            assert a.metrics[f"max_abs_u{i + 1}"] <= u_max[i] * (1 + 1e-12)


@pytest.mark.parametrize("curve", [ELLIPSE, TILTED, FOURIER, WAVY, SPLINE], ids=["ellipse", "tilted", "fourier", "wavy", "spline"])
def test_warm_projection_equals_global(curve):
    """Warm-started Newton + certificate returns the global closest point (ClosedCurve.project)."""
    c = compile_loop(_loop(CurveOutput(curve, level="distance")))
    rng = np.random.default_rng(7)
    lam = rng.uniform(0, 2 * np.pi, 400)
    sig, d1 = curve.derivatives(lam)[:2]
    nu = np.stack([d1[:, 1], -d1[:, 0]], -1) / np.hypot(d1[:, 0], d1[:, 1])[:, None] * curve.orientation
    # points along the normals, inside and outside, up to beyond the medial axis
    P = sig + rng.uniform(-1.2, 1.5, 400)[:, None] * nu
    # and points on/near the medial axis: midpoints between two distinct global candidates
    ref = curve.project(P)
    near = P[rng.choice(400, 60)] + rng.normal(scale=1e-7, size=(60, 2))
    P = np.concatenate([P, near])
    ref = curve.project(P)
    exact = np.mod(ref.lam, 2 * np.pi)
    for warm in (np.full(len(P), np.nan), exact + rng.normal(scale=0.02, size=len(P)), rng.uniform(0, 2 * np.pi, len(P))):
        got = K.project_batch(P, warm, c.flags, c.params)
        dlam = np.angle(np.exp(1j * (got[:, 0] - exact)))
        assert np.max(np.abs(dlam)) < 1e-9
        np.testing.assert_allclose(got[:, 2], ref.distance, atol=1e-12, rtol=0)
        np.testing.assert_allclose(got[:, 3], ref.margin, atol=1e-9, rtol=0)
        # gap: a lower bound where certified, the search's value elsewhere; below gap_min exactly where the search says
        assert np.all(got[:, 1] <= ref.second_gap + 1e-9)
        small = ref.second_gap < 1e-3
        np.testing.assert_allclose(got[small, 1], ref.second_gap[small], atol=1e-12)
        assert np.all((got[:, 1] > 1e-6) == (ref.second_gap > 1e-6))


def test_medial_axis_points_fall_back_to_the_global_search():
    """Points on the ellipse's medial axis (the major-axis segment): the result is the global one."""
    c = compile_loop(_loop(CurveOutput(ELLIPSE, level="distance")))
    s = np.linspace(-1.4, 1.4, 57)
    P = np.stack([1.0 + s, 1.0 + 1e-9 * np.ones_like(s)], -1)
    ref = ELLIPSE.project(P)
    for w in (0.5 * np.pi, 1.5 * np.pi):  # warm start on the wrong side half of the time
        got = K.project_batch(P, np.full(len(P), w), c.flags, c.params)
        np.testing.assert_allclose(np.cos(got[:, 0]), np.cos(ref.lam), atol=1e-9)
        np.testing.assert_allclose(np.sin(got[:, 0]), np.sin(ref.lam), atol=1e-9)
        np.testing.assert_allclose(got[:, 1], ref.second_gap, atol=1e-12)
        assert np.all(got[:, 1] < 1e-6)


def test_reach_of_ellipse_and_sampled_reach():
    """Ellipse reach b^2/a; the sampled (Federer) reach of a Fourier ellipse is below it and close."""
    assert curve_reach(ELLIPSE) == pytest.approx(0.5)
    as_fourier = paths.FourierCurve(x_cos=[1.0, 2.0], x_sin=[0.0, 0.0], y_cos=[1.0, 0.0], y_sin=[0.0, 1.0])
    r = curve_reach(as_fourier)
    assert 0.75 * 0.5 < r <= 0.5


COMPARED = ["fig-3.4-known-ellipse-pf1", "fig-3.2-known-circle", "example-3.1.1-north-south", "table-3.1-ic2-pf2",
            "table-3.1-ic4-pf1-thesis-3.30", "orbit-circle-position-l0.5"]


def _e_pf(loop, t, states):
    dist = np.abs(loop.signals(t, states)["dist"])
    return float(np.trapezoid(dist, t))


@pytest.mark.parametrize("name", COMPARED)
def test_compiled_run_equals_simulate(name):
    """e_PF to 1e-7 relative and the final state to 1e-7 against today's numpy route."""
    sc = load_scenario(name)
    loop = build_closed_loop(sc)
    x0 = initial_state(sc, loop)
    opt = sim_options(sc)
    ref = simulate(loop, x0, options=opt, engine="numpy")
    run = integrate_compiled(loop, x0, options=opt)
    assert run.status == ref.status
    assert run.states.shape == ref.states.shape
    np.testing.assert_allclose(run.states[-1], ref.states[-1], rtol=1e-7, atol=1e-7)
    assert _e_pf(loop, run.t, run.states) == pytest.approx(ref.metrics["e_pf"], rel=1e-7)


def test_compiled_run_stops_at_the_decoupling_singularity_like_simulate():
    """Unstable zeta gains steer into det dh_q G = 0: same stop reason and time as simulate."""
    gains = Gains(F_t=[-25, -10], F_k=[-28], F_zeta=[1.0, 0.5], allow_unstable=True)
    loop = ClosedLoop(plant=PARAMS, controller=PathFollowingController(CurveOutput(ELLIPSE), gains, constant_speed_timing(1.0), PARAMS))
    x0 = loop.initial_state([0.1, 0.2, 2.0, 2.0, 0.0])
    opt = SimOptions(t_final=10.0)
    ref = simulate(loop, x0, options=opt, engine="numpy")
    run = integrate_compiled(loop, x0, options=opt)
    assert run.status == ref.status == "stopped"
    assert run.reason.split(":")[0].split(" at ")[0] == ref.reason.split(":")[0].split(" at ")[0]
    assert run.t[-1] == pytest.approx(ref.metrics["t_end"], rel=1e-7)
    np.testing.assert_allclose(run.states[-1], ref.states[-1], rtol=1e-6, atol=1e-7)


def _fig34_members(n, seed=3):
    sc = load_scenario("fig-3.4-known-ellipse-pf1")
    base = build_closed_loop(sc)
    rng = np.random.default_rng(seed)
    loops, x0s = [], []
    for _ in range(n):
        plant = dataclasses.replace(base.plant, mb=float(rng.uniform(4.0, 6.0)), m1=float(rng.uniform(0.8, 1.2)), m2=float(rng.uniform(0.8, 1.2)))
        loops.append(dataclasses.replace(base, plant=plant))
        q0 = np.asarray(sc.initial.q) + np.concatenate([[0.0, 0.0], rng.uniform(-0.3, 0.3, 2), [0.0]])
        x0s.append(base.initial_state(q0))
    return base, loops, np.array(x0s)


def test_ensemble_member_equals_single_run():
    """Member k of an ensemble == the single compiled run of member k (final state to 1e-9)."""
    _, loops, x0s = _fig34_members(4)
    opt = SimOptions(t_final=6.0)
    ens = simulate_ensemble(loops, x0s, options=opt, keep_states=True)
    assert ens.stop == ("completed",) * 4
    for k in range(4):
        single = integrate_compiled(loops[k], x0s[k], options=opt)
        np.testing.assert_allclose(ens.final_states[k], single.states[-1], rtol=1e-9, atol=1e-9)
        m = ens.n_out[k]
        np.testing.assert_allclose(ens.states[k, :m], single.states, rtol=1e-9, atol=1e-9)
        assert ens.metrics["e_pf"][k] == pytest.approx(_e_pf(loops[k], single.t, single.states), rel=1e-9)
        assert ens.metrics["n_rhs"][k] == single.n_rhs


def test_ensemble_metrics_equal_simulate_metrics():
    """The kernel's metrics on the output grid equal mmctl.simulate's (mismatched plant)."""
    _, loops, x0s = _fig34_members(2, seed=11)
    opt = SimOptions(t_final=4.0)
    ens = simulate_ensemble(loops, x0s, options=opt)
    for k in range(2):
        ref = simulate(loops[k], x0s[k], options=opt)
        for key in ("e_pf", "final_dist", "max_abs_u", "max_abs_u1", "max_abs_u3", "winding", "laps", "min_abs_det", "final_tracking_error", "t_end"):
            assert ens.metrics[key][k] == pytest.approx(ref.metrics[key], rel=1e-7, abs=1e-9), key


def test_member_at_the_singularity_stops_while_the_others_complete():
    """y4 = pi/2, y3 = 0.1 at t = 0: det dh_q G goes from +0.1 to -2 and must cross 0."""
    base, loops, x0s = _fig34_members(3)
    x_bad = base.initial_state([np.pi / 2, 0.1, 2.0, 2.0, 0.0])
    x0s = np.vstack([x0s[:1], x_bad[None, :], x0s[1:]])
    loops = [loops[0], base, loops[1], loops[2]]
    opt = SimOptions(t_final=5.0)
    ens = simulate_ensemble(loops, x0s, options=opt)
    assert ens.stop == ("completed", "det", "completed", "completed")
    assert ens.stop_reasons == (StopReason.COMPLETED, StopReason.DET, StopReason.COMPLETED, StopReason.COMPLETED)
    assert ens.metrics["reason"][1].startswith("det at t = ")
    assert 0.0 < ens.metrics["t_end"][1] < 5.0
    single = integrate_compiled(base, x_bad, options=opt)
    assert single.reason == ens.metrics["reason"][1]
    np.testing.assert_allclose(ens.final_states[1], single.states[-1], rtol=1e-9, atol=1e-9)
    ref = simulate(base, x_bad, options=opt, engine="numpy")
    assert ref.reason.startswith("det at t = ")
    assert ref.stop_reason is StopReason.DET
    assert simulate(base, x_bad, options=opt, engine="compiled").stop_reason is StopReason.DET
    assert ref.metrics["t_end"] == pytest.approx(ens.metrics["t_end"][1], rel=1e-7)


def test_ensemble_marks_an_initial_state_outside_the_domain():
    base, loops, x0s = _fig34_members(2)
    x_out = base.initial_state([np.pi / 2, 0.0, 2.0, 2.0, 0.0])  # det = -(cos(pi/2) + cos(pi/2)) = 0
    ens = simulate_ensemble(base, np.vstack([x0s[0], x_out]), options=SimOptions(t_final=1.0))
    assert ens.stop == ("completed", "initial")
    assert ens.stop_reasons == (StopReason.COMPLETED, None)
    assert np.isnan(ens.metrics["e_pf"][1])


def test_noisy_sensor_needs_the_horizon_and_a_held_loop_has_no_field():
    from mmctl.engine.field import CompiledField, fast_field

    sc = load_scenario("fig-4.2-unknown-circle")
    loop = build_closed_loop(sc)
    noisy = dataclasses.replace(loop, sensor=dataclasses.replace(loop.sensor, noise_std=0.01))
    with pytest.raises(MmctlInputError, match="sim.t_final"):
        compile_loop(noisy)  # the noise is pre-drawn over the run's horizon
    held = _held(loop, 0.05)
    assert compile_loop(held).flags[K.F_HOLD] == 1
    # a sampled-data loop has no f(t, x): the compiled field refuses it, fast_field falls back
    with pytest.raises(MmctlInputError, match="sensor.hold"):
        CompiledField(held)
    assert fast_field(held, engine="compiled") == held._rhs


def _held(loop, hold, **sensor):
    """``loop`` with a sample-and-hold sensor of period ``hold`` (its own empty SampleTable)."""
    from mmctl.sensors import SampleTable

    return dataclasses.replace(loop, sensor=dataclasses.replace(loop.sensor, hold=hold, table=SampleTable(hold), **sensor))


def test_compiled_held_field_equals_checked():
    """With a hold the controller sees the table's sample of the interval: compiled == vector_field."""
    loop = _held(build_closed_loop(load_scenario("fig-4.6-unknown-ellipse")), 0.1)
    x0 = initial_state(load_scenario("fig-4.6-unknown-ellipse"), loop)
    loop.sensor.table.values[:] = [(0.31, -0.2), (-0.05, 0.7), (0.12, 0.03)]
    c = compile_loop(loop, horizon=1.0)
    X = x0 + 0.1 * np.random.default_rng(5).standard_normal((30, x0.size))
    for t, k in ((0.0, 0), (0.1712, 1), (0.25, 2)):
        ref = loop.vector_field(t, X)
        s, rate = loop.sensor.table.values[k]
        got = K.rhs_batch(X, c.flags, c.params, np.full(len(X), np.nan), t, s, rate)
        scale = np.max(np.abs(ref), axis=1, keepdims=True)
        assert np.max(np.abs(got - ref) / scale) <= 1e-12


#: Adaptive scenarios with a sample-and-hold sensor: (scenario, overrides, hold, t_final).
HELD = {
    "circle-0.05": ("fig-4.2-unknown-circle", [], 0.05, 6.0),
    "circle-algebraic-0.02": ("fig-4.2-unknown-circle-algebraic", [], 0.02, 4.0),
    "ellipse-0.005": ("fig-4.6-unknown-ellipse", [], 0.005, 1.5),
    "circle-noisy-0.03": ("fig-4.2-unknown-circle", ["sensor.noise_std=0.01", "sensor.rate_noise_std=0.02", "sensor.seed=7"], 0.03, 4.0),
    "circle-0.04-grid-off": ("fig-4.2-unknown-circle", ["sim.dt_output=0.03"], 0.04, 2.5),
}


def _held_scenario(key):
    name, sets, hold, t_final = HELD[key]
    sc = load_scenario(name, sets + [f"sensor.hold={hold}", f"sim.t_final={t_final}"])
    loop = build_closed_loop(sc)
    return loop, initial_state(sc, loop), sim_options(sc)


@pytest.mark.parametrize("key", list(HELD))
def test_compiled_held_run_equals_simulate_sampled(key):
    """The compiled sampled-data run == simulate_sampled (the checked numpy route): final state and
    e_PF to 1e-7 at the same tolerances, the same held samples, the same timeseries columns."""
    from mmctl.simulate import simulate_sampled

    loop, x0, opt = _held_scenario(key)
    ref = simulate_sampled(loop, x0, options=opt)
    ref_samples = np.array(loop.sensor.table.values)
    run = simulate(loop, x0, options=opt, engine="compiled")
    assert (run.status, run.stop_reason) == (ref.status, ref.stop_reason) == ("completed", StopReason.COMPLETED)
    assert run.states.shape == ref.states.shape
    np.testing.assert_array_equal(run.timeseries["t"], ref.timeseries["t"])
    np.testing.assert_allclose(run.states[-1], ref.states[-1], rtol=1e-7, atol=1e-7)
    assert run.metrics["e_pf"] == pytest.approx(ref.metrics["e_pf"], rel=1e-7)
    got_samples = np.array(loop.sensor.table.values)  # the compiled run filled the table
    assert got_samples.shape == ref_samples.shape == (int(np.ceil(opt.t_final / loop.sensor.hold - 1e-9)), 2)
    np.testing.assert_allclose(got_samples, ref_samples, rtol=1e-7, atol=1e-7)
    for col in ("s_meas", "dist", "u1", "u3", "r_hat", "c1_hat"):
        np.testing.assert_allclose(run.timeseries[col], ref.timeseries[col], rtol=1e-6, atol=1e-6, err_msg=col)
    for k in ("max_abs_u", "final_dist", "laps", "min_abs_det"):
        assert run.metrics[k] == pytest.approx(ref.metrics[k], rel=1e-7, abs=1e-9), k
    # the held measurement: constant on each interval, the sample of the true state at its start
    t = run.timeseries["t"].to_numpy()
    k = np.floor(t / loop.sensor.hold + 1e-9).astype(int).clip(max=len(got_samples) - 1)
    np.testing.assert_array_equal(run.timeseries["s_meas"], got_samples[k, 0])
    if not loop.sensor.noisy:
        on_grid = np.abs(t - k * loop.sensor.hold) < 1e-12
        np.testing.assert_allclose(run.timeseries["s_meas"][on_grid], run.timeseries["dist"][on_grid], atol=1e-12)


def test_auto_takes_the_compiled_route_for_a_held_sensor():
    """simulate(engine="auto") takes the compiled route for a held sensor when numba's cache is warm:
    the same evaluation count and e_PF as engine="compiled" (the numpy route counts differently)."""
    import os

    from mmctl.engine.cache import cache_is_warm

    if os.environ.get("MMCTL_ENGINE", "auto") not in ("", "auto"):
        pytest.skip(f"MMCTL_ENGINE={os.environ['MMCTL_ENGINE']} overrides engine='auto'")
    if not cache_is_warm():
        pytest.skip("numba's on-disk cache is cold (a fresh checkout; `python -m mmctl.engine` warms it): "
                    "engine='auto' then takes the numpy route by design")
    loop, x0, opt = _held_scenario("circle-0.05")
    run = simulate(loop, x0, options=opt, engine="compiled")
    auto = simulate(loop, x0, options=opt)
    assert auto.stop_reason is StopReason.COMPLETED
    assert auto.metrics["n_rhs"] == run.metrics["n_rhs"] and auto.metrics["e_pf"] == run.metrics["e_pf"]


def test_held_ensemble_member_equals_single_run_and_is_reproducible():
    """Members with their own hold, seed and initial offset: member k == single run k (1e-9); a seeded
    noise + hold run repeated is the same bit for bit, another seed is another run."""
    loop, x0, _ = _held_scenario("circle-noisy-0.03")
    opt = SimOptions(t_final=3.0)
    rng = np.random.default_rng(1)
    loops, x0s = [], []
    for k, hold in enumerate((0.03, 0.03, 0.05, 0.02)):
        loops.append(_held(loop, hold, seed=k))
        x0s.append(x0 + np.concatenate([[0.0, 0.0], rng.uniform(-0.1, 0.1, 2), np.zeros(x0.size - 4)]))
    x0s = np.array(x0s)
    ens = simulate_ensemble(loops, x0s, options=opt, keep_states=True)
    assert ens.stop == ("completed",) * 4
    for k in range(4):
        single = integrate_compiled(loops[k], x0s[k], options=opt)
        np.testing.assert_allclose(ens.final_states[k], single.states[-1], rtol=1e-9, atol=1e-9)
        assert ens.metrics["n_rhs"][k] == single.n_rhs
        assert ens.held[k] == single.held and len(single.held) == int(np.ceil(3.0 / loops[k].sensor.hold - 1e-9))
        ref = simulate(loops[k], x0s[k], options=opt)
        for key in ("e_pf", "final_dist", "max_abs_u", "laps", "min_abs_det", "final_tracking_error"):
            assert ens.metrics[key][k] == pytest.approx(ref.metrics[key], rel=1e-9, abs=1e-12), key
    again = simulate_ensemble(loops, x0s, options=opt, keep_states=True)
    np.testing.assert_array_equal(again.states, ens.states)
    assert again.metrics.equals(ens.metrics)
    a = simulate(loops[0], x0s[0], options=opt).timeseries
    b = simulate(loops[0], x0s[0], options=opt).timeseries
    assert a.equals(b)
    other = simulate(_held(loop, 0.03, seed=99), x0s[0], options=opt).timeseries
    assert np.max(np.abs(other["s_meas"] - a["s_meas"])) > 1e-3


def test_held_run_that_leaves_the_domain_stops_like_simulate_sampled():
    """Unstable zeta gains with a held sensor: the same stop reason and time on both routes."""
    from mmctl.simulate import simulate_sampled

    sc = load_scenario("fig-4.2-unknown-circle", ["sensor.hold=0.05", "sim.t_final=10", "gains.F_zeta=[1.0, 0.5]",
                                                  "gains.allow_unstable=true"])
    loop = build_closed_loop(sc)
    x0, opt = initial_state(sc, loop), sim_options(sc)
    ref = simulate_sampled(loop, x0, options=opt)
    run = simulate(loop, x0, options=opt, engine="compiled")
    assert ref.status == run.status == "stopped"
    assert ref.stop_reason == run.stop_reason
    assert ref.reason.split(" at ")[0] == run.reason.split(" at ")[0]
    assert run.metrics["t_end"] == pytest.approx(ref.metrics["t_end"], rel=1e-7)
    np.testing.assert_allclose(run.states[-1], ref.states[-1], rtol=1e-6, atol=1e-6)


def _adaptive_variants():
    from mmctl.control.adaptive import LeastSquaresLaw, ProjectionLaw

    out = {}
    for name in ("fig-4.2-unknown-circle", "fig-4.2-unknown-circle-algebraic", "fig-4.6-unknown-ellipse"):
        sc = load_scenario(name)
        out[name] = (build_closed_loop(sc), initial_state(sc, build_closed_loop(sc)))
    base, x0 = out["fig-4.6-unknown-ellipse"]
    est = base.controller.estimator
    ctrl = base.controller
    out["convex-projection"] = (dataclasses.replace(base, controller=dataclasses.replace(
        ctrl, estimator=ProjectionLaw(gamma=est.gamma, beta=est.beta, omega0=est.omega0, r_min=0.5))), x0)
    ls = dataclasses.replace(ctrl, estimator=LeastSquaresLaw(beta=est.beta, omega0=est.omega0, p0=2.0, forgetting=0.5, p_max=50.0))
    loop_ls = dataclasses.replace(base, controller=ls)
    out["convex-least-squares"] = (loop_ls, loop_ls.initial_state(x0[:5], x0[5:9]))
    out["convex-noisy"] = (dataclasses.replace(base, sensor=dataclasses.replace(base.sensor, noise_std=0.01, rate_noise_std=0.02, seed=4)), x0)
    out["convex-mismatched"] = (dataclasses.replace(base, plant=MISMATCHED), x0)
    return out


ADAPTIVE = _adaptive_variants()


@pytest.mark.parametrize("name", list(ADAPTIVE))
def test_compiled_adaptive_field_equals_checked(name):
    """Adaptive controllers, estimators and sensors (Ch. 4): compiled == vector_field at several times."""
    loop, x0 = ADAPTIVE[name]
    c = compile_loop(loop, horizon=5.0)
    rng = np.random.default_rng(9)
    X = x0 + 0.1 * rng.standard_normal((40, x0.size))
    if name == "convex-projection":
        X[:20, 9 + loop.controller.timing.dim] = 0.45  # r_hat below r_min: the projection acts
    for t in (0.0, 0.3712, 2.05):
        ref = loop.vector_field(t, X)
        got = K.rhs_batch(X, c.flags, c.params, np.full(len(X), np.nan), t)
        scale = np.max(np.abs(ref), axis=1, keepdims=True)
        assert np.max(np.abs(got - ref) / scale) <= 1e-12


@pytest.mark.parametrize("name", ["fig-4.2-unknown-circle-algebraic", "convex-least-squares", "convex-noisy"])
def test_compiled_adaptive_run_equals_simulate(name):
    """Runs of the adaptive loops: final state and e_PF against the numpy route.

    With sensor noise the field has kinks on the noise grid, where the two integrators' step
    sequences part by round-off: there the agreement is that of the integration (1e-5)."""
    loop, x0 = ADAPTIVE[name]
    opt = SimOptions(t_final=4.0)
    a = simulate(loop, x0, options=opt, engine="numpy")
    b = simulate(loop, x0, options=opt, engine="compiled")
    tol = 1e-5 if loop.sensor.noisy else 1e-7
    assert (a.status, a.stop_reason) == (b.status, b.stop_reason)
    np.testing.assert_allclose(b.states[-1], a.states[-1], rtol=tol, atol=tol)
    assert b.metrics["e_pf"] == pytest.approx(a.metrics["e_pf"], rel=tol)
    ens = simulate_ensemble([loop], x0[None, :], options=opt)
    for key in ("e_pf", "final_dist", "max_abs_u", "laps", "min_abs_det", "final_tracking_error"):
        assert ens.metrics[key][0] == pytest.approx(b.metrics[key], rel=1e-9, abs=1e-12), key


def test_ensemble_of_noisy_sensors_each_member_its_seed():
    loop, x0 = ADAPTIVE["convex-noisy"]
    loops = [dataclasses.replace(loop, sensor=dataclasses.replace(loop.sensor, seed=k)) for k in range(3)]
    opt = SimOptions(t_final=2.0)
    ens = simulate_ensemble(loops, np.repeat(x0[None, :], 3, axis=0), options=opt)
    assert ens.stop == ("completed",) * 3
    assert len({round(v, 12) for v in ens.metrics["e_pf"]}) == 3  # different noise, different runs
    for k in range(3):
        single = integrate_compiled(loops[k], x0, options=opt)
        np.testing.assert_allclose(ens.final_states[k], single.states[-1], rtol=1e-9, atol=1e-9)


def test_bad_ensemble_input():
    base, _, x0s = _fig34_members(1)
    with pytest.raises(MmctlInputError, match="x0s"):
        simulate_ensemble(base, x0s[:, :5])
    with pytest.raises(MmctlInputError, match="sim.method"):
        simulate_ensemble(base, x0s, options=SimOptions(method="RK45"))


@pytest.mark.parametrize("name", ["fig-3.4-known-ellipse-pf1", "table-3.1-ic5-pf2", "example-3.1.1-north-south"])
def test_simulate_engines_agree(name):
    """simulate(engine="compiled") == simulate(engine="numpy"): timeseries and metrics within tolerance."""
    sc = load_scenario(name)
    loop = build_closed_loop(sc)
    x0 = initial_state(sc, loop)
    opt = dataclasses.replace(sim_options(sc), t_final=8.0)
    a = simulate(loop, x0, options=opt, engine="compiled")
    b = simulate(loop, x0, options=opt, engine="numpy")
    assert list(a.timeseries.columns) == list(b.timeseries.columns)
    assert a.timeseries.shape == b.timeseries.shape
    cols = [c for c in a.timeseries.columns if c != "second_gap"]
    np.testing.assert_allclose(a.timeseries[cols].to_numpy(), b.timeseries[cols].to_numpy(), rtol=1e-7, atol=1e-7)
    for key in ("e_pf", "final_dist", "max_abs_u", "winding", "laps", "min_abs_det"):
        assert a.metrics[key] == pytest.approx(b.metrics[key], rel=1e-7, abs=1e-10), key
    assert (a.status, a.reason, a.stop_reason) == (b.status, b.reason, b.stop_reason)


def test_simulate_compiled_refuses_what_it_cannot_run():
    sc = load_scenario("fig-3.4-known-ellipse-pf1")
    loop = build_closed_loop(sc)
    x0 = initial_state(sc, loop)
    with pytest.raises(MmctlInputError, match="engine"):
        simulate(loop, x0, options=SimOptions(t_final=0.1, method="RK45"), engine="compiled")
    with pytest.raises(MmctlInputError, match="engine"):
        simulate(loop, x0, options=SimOptions(t_final=0.1), engine="fast")
    # the same initial-domain error as the numpy route
    bad = loop.initial_state([np.pi / 2, 0.0, 2.0, 2.0, 0.0])
    msgs = []
    for engine in ("compiled", "numpy"):
        with pytest.raises(MmctlInputError) as err:
            simulate(loop, bad, options=SimOptions(t_final=0.1), engine=engine)
        msgs.append(str(err.value))
    assert msgs[0] == msgs[1]


def test_compiled_field_equals_fast_path_and_carries_the_warm_start():
    from mmctl.engine.field import CompiledField

    loop = _loop(CurveOutput(ELLIPSE), None, MISMATCHED)
    f = CompiledField(loop)
    rng = np.random.default_rng(2)
    X = _random_states(loop, rng, 20)
    for x in X:  # consecutive calls: warm start from the previous state's lambda*
        np.testing.assert_allclose(f(0.0, x), loop._rhs(0.0, x), rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(f(0.0, X.reshape(4, 5, -1)), loop.vector_field(0.0, X).reshape(4, 5, -1), rtol=1e-11, atol=1e-11)
    # times per row (the Floquet probes pass a (..., 1) time array)
    np.testing.assert_allclose(f(np.linspace(0.0, 1.0, 20).reshape(4, 5, 1)[..., 0], X.reshape(4, 5, -1)),
                               loop.vector_field(0.0, X).reshape(4, 5, -1), rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("plant", [PARAMS, MISMATCHED], ids=["matched", "mismatched"])
def test_compiled_export_with_the_disturbance_input_equals_to_nlsys(plant):
    """compiled_nlsys: the python-control export on the compiled field, u_d the kernel's input;
    updfcn == ClosedLoop.to_nlsys's (1e-12 relative) with u_d, other parameters and a batch."""
    import control as ct

    from mmctl.closedloop import Actuator
    from mmctl.engine.field import CompiledField, compiled_nlsys

    loop = _loop(CurveOutput(TILTED), None, plant)
    rng = np.random.default_rng(12)
    X = _random_states(loop, rng, 30)
    UD = rng.normal(scale=5.0, size=(30, 4))
    for lp in (loop, dataclasses.replace(loop, actuator=Actuator(gain=(0.9, 1.1, 1.2, 0.7)))):
        ref_sys, sys = lp.to_nlsys(), compiled_nlsys(lp, engine="compiled")
        assert (sys.ninputs, sys.noutputs, sys.nstates) == (ref_sys.ninputs, ref_sys.noutputs, ref_sys.nstates)
        for values in ({}, {"mb": 7.5, "nominal_m2": 1.4}):
            ref = np.array([ref_sys.updfcn(0.0, x, u, {**ref_sys.params, **values}) for x, u in zip(X, UD)])
            got = np.array([sys.updfcn(0.0, x, u, {**sys.params, **values}) for x, u in zip(X, UD)])
            scale = np.max(np.abs(ref), axis=1, keepdims=True)
            assert np.max(np.abs(got - ref) / scale) <= 1e-12
            assert np.abs(got - np.array([sys.updfcn(0.0, x, 0 * u, {**sys.params, **values}) for x, u in zip(X, UD)])).max() > 1e-3
        field = CompiledField(lp)
        np.testing.assert_allclose(field(0.0, X, UD), lp.vector_field(0.0, X, UD), rtol=1e-11, atol=1e-11)
    with pytest.raises(MmctlInputError, match="params"):
        compiled_nlsys(loop).updfcn(0.0, X[0], UD[0], {**ref_sys.params, "mb": -1.0})
    # a response with a disturbance input: the compiled export follows the numpy export (python-control
    # interpolates U linearly: the kinks at the T points part the two step sequences by round-off,
    # so the agreement is that of the integration)
    x0 = loop.initial_state([0.0, 0.785, 2.0, 2.0, 0.0])
    T = np.linspace(0.0, 0.5, 51)
    U = np.vstack([np.sin(7 * T), np.zeros_like(T), 2.0 * np.cos(3 * T), np.zeros_like(T)])
    kw = {"solve_ivp_method": "DOP853", "solve_ivp_kwargs": {"rtol": 1e-10, "atol": 1e-11}}
    a = ct.input_output_response(loop.to_nlsys(), T, U, x0, **kw)
    b = ct.input_output_response(compiled_nlsys(loop, engine="compiled"), T, U, x0, **kw)
    np.testing.assert_allclose(b.states, a.states, rtol=1e-6, atol=1e-7)


@pytest.mark.slow
@pytest.mark.parametrize("name", __import__("mmctl.scenario.io", fromlist=["bundled_scenarios"]).bundled_scenarios())
def test_every_bundled_scenario_compiled_equals_the_numpy_route(name):
    """Issue 10: every bundled scenario the engine compiles gives today's numpy result (e_PF to 1e-7
    relative, final state to 1e-7); a scenario it does not compile is named with the reason."""
    from mmctl.engine.compile import _why_not

    sc = load_scenario(name)
    loop = build_closed_loop(sc)
    why = _why_not(loop)
    if why is not None:
        pytest.skip(f"not compiled: {why[0]}: {why[1]}")
    x0 = initial_state(sc, loop)
    opt = sim_options(sc)
    ref = simulate(loop, x0, options=opt, engine="numpy")
    run = simulate(loop, x0, options=opt, engine="compiled")
    assert run.status == ref.status and run.stop_reason == ref.stop_reason
    assert run.states.shape == ref.states.shape
    np.testing.assert_allclose(run.states[-1], ref.states[-1], rtol=1e-7, atol=1e-7)
    assert float(run.metrics["e_pf"]) == pytest.approx(float(ref.metrics["e_pf"]), rel=1e-7)
