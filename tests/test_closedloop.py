"""Closed-loop properties of PF1/PF2 (Sec. 3.2-3.4): invariance, linearization, convergence."""

import numpy as np
import pytest
from scipy.linalg import expm

from mmctl import model, paths
from mmctl.closedloop import ClosedLoop
from mmctl.control.linear import Gains
from mmctl.control.pathfollowing import PathFollowingController
from mmctl.control.timing import constant_speed_timing, north_south_timing, traverse_timing
from mmctl.outputs import CircleOutput, CurveOutput, OsculatingOutput
from mmctl.simulate import SimOptions, simulate

PARAMS = model.RobotParams()
THESIS_POSITION_GAINS = Gains(F_t=[-25, -10], F_k=[-12, -7], F_zeta=[-9, -6])
THESIS_VELOCITY_GAINS = Gains(F_t=[-25, -10], F_k=[-28], F_zeta=[-9, -6])
ELLIPSE = paths.Ellipse(a=2.0, b=1.0, center=(1.0, 1.0))
CIRCLE = paths.Circle(radius=1.9, center=(0.0, 0.0))


def loop_for(output_map, gains=THESIS_VELOCITY_GAINS, timing=None, plant=PARAMS, nominal=PARAMS):
    timing = timing or constant_speed_timing(1.0)
    return ClosedLoop(plant=plant, controller=PathFollowingController(output_map, gains, timing, nominal))


def on_path_state(curve, lam0, speed, heading_offset=0.3, params=PARAMS):
    """q, v with the end effector on the curve, moving tangent to it, y3 = y4 = 0 and rates 0."""
    sig, d1, _, _ = curve.derivatives(np.asarray(lam0))
    thh = np.arctan2(d1[1], d1[0]) + heading_offset
    base = sig - (params.l1 + params.l2) * np.array([np.cos(thh), np.sin(thh)])
    q = np.array([thh, 0.0, base[0], base[1], thh])
    pdot = speed * d1 / np.linalg.norm(d1)
    # pdot = v (cos, sin)(thh) + (l1 + l2) omega (-sin, cos)(thh), with dtheta1 = dthetah = omega
    J = np.array([[np.cos(thh), -(params.l1 + params.l2) * np.sin(thh)], [np.sin(thh), (params.l1 + params.l2) * np.cos(thh)]])
    vb, omega = np.linalg.solve(J, pdot)
    return q, np.array([omega, 0.0, vb, omega])


@pytest.mark.parametrize(
    "output_map",
    [CircleOutput(1.9), CurveOutput(ELLIPSE, variant="exact"), CurveOutput(ELLIPSE, level="distance")],
    ids=["circle", "ellipse-implicit", "ellipse-distance"],
)
def test_path_invariance(output_map):
    """Problem 1 (ii): started on the path, tangent, arm aligned: the output never leaves it."""
    curve = CIRCLE if isinstance(output_map, CircleOutput) else ELLIPSE
    loop = loop_for(output_map)
    q0, v0 = on_path_state(curve, 0.7, speed=1.3)
    res = simulate(loop, loop.initial_state(q0, v0), options=SimOptions(t_final=20.0))
    assert res.status == "completed"
    assert np.max(np.abs(res.timeseries["dist"])) <= 1e-8
    assert np.max(np.abs(res.timeseries[["y3", "y4"]].to_numpy())) <= 1e-8
    assert res.metrics["laps"] > 1.0  # it does move along the path


def _designed_response(K, x0, t):
    A = np.array([[0.0, 1.0], [K[0], K[1]]])
    return np.array([(expm(A * tt) @ x0)[0] for tt in t])


@pytest.mark.parametrize("case", ["circle-position", "ellipse-exact"])
def test_linearization_of_transversal_and_arm_channels(case):
    """Along a PF1 run xi1, y3, y4 follow the designed linear responses of (3.18b), (3.18d)."""
    if case == "circle-position":
        loop = loop_for(CircleOutput(1.9), THESIS_POSITION_GAINS, traverse_timing())
        q0 = [0.0, np.pi / 4, 1.0, 3.0, 0.0]
    else:
        loop = loop_for(CurveOutput(ELLIPSE))
        q0 = [0.3, np.pi / 4, 2.0, 2.0, 0.0]
    v0 = [0.2, -0.1, 0.3, 0.1]
    res = simulate(loop, loop.initial_state(q0, v0), options=SimOptions(t_final=6.0))
    ts = res.timeseries
    assert res.status == "completed"
    t = ts["t"].to_numpy()
    xi0 = ts[["xi1", "xi2"]].to_numpy()[0]
    assert np.max(np.abs(_designed_response([-25, -10], xi0, t) - ts["xi1"])) <= 1e-8
    for name, rate in (("y3", "dtheta2"), ("y4", None)):
        y0 = ts[name].iloc[0]
        ydot0 = ts["dtheta2"].iloc[0] if rate else ts["dtheta1"].iloc[0] - ts["dthetah"].iloc[0]
        assert np.max(np.abs(_designed_response([-9, -6], np.array([y0, ydot0]), t) - ts[name])) <= 1e-8


def test_exact_variant_linearizes_tangential_channel_and_literal_does_not():
    """ERRATA 5: with the exact d(varpi)/dt, eta2 - eta2_ref decays as exp(-28 t); with (3.30) it does not."""
    errs = {}
    for variant in ("exact", "thesis-3.30"):
        loop = loop_for(CurveOutput(ELLIPSE, variant=variant))
        res = simulate(loop, loop.initial_state([0.0, np.pi / 4, 2.0, 2.0, 0.0]), options=SimOptions(t_final=2.0))
        ts = res.timeseries
        e = ts["eta2"].to_numpy() - 1.0
        errs[variant] = np.max(np.abs(e - e[0] * np.exp(-28.0 * ts["t"].to_numpy())))
    assert errs["exact"] <= 1e-8
    assert errs["thesis-3.30"] > 1e-3


def test_general_curve_output_on_a_circle_equals_closed_form():
    """The projection-based output, on a circle, reproduces the closed form (3.25)/(3.26)."""
    rng = np.random.default_rng(3)
    p = rng.uniform(-3, 3, size=(50, 2))
    p = p[np.linalg.norm(p, axis=-1) > 0.3]
    pdot = rng.normal(size=p.shape)
    a = CircleOutput(1.9).evaluate(p, pdot)
    b = CurveOutput(CIRCLE, level="implicit").evaluate(p, pdot)
    np.testing.assert_allclose(np.mod(a.value[:, 1], 2 * np.pi), b.value[:, 1], atol=1e-10)
    for field in ("rate", "jacobian", "curvature_term"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=1e-9)
    np.testing.assert_allclose(a.value[:, 0], b.value[:, 0], atol=1e-12)


@pytest.mark.parametrize(
    "output_map",
    [CircleOutput(1.9, (0.2, -0.1)), CurveOutput(ELLIPSE), CurveOutput(ELLIPSE, level="distance"),
     CurveOutput(ELLIPSE, variant="thesis-3.30"), OsculatingOutput(ELLIPSE)],
    ids=["circle", "ellipse-exact", "ellipse-distance", "ellipse-3.30", "osculating"],
)
def test_output_second_derivative_by_finite_differences(output_map):
    """(xi2, eta2) are the time derivatives of (xi1, eta1), and J pddot + c those of (xi2, eta2).

    For PF2 the osculating circle is frozen in the differential (Sec. 3.4), so the check
    is made with kappa and epsilon held at their value at t = 0.
    """
    rng = np.random.default_rng(7)
    p0 = np.array([2.6, 1.9])
    pdot, pddot = rng.normal(size=2), rng.normal(size=2)
    eps = 1e-5
    path = lambda tt: p0 + pdot * tt + 0.5 * pddot * tt**2
    vel = lambda tt: pdot + pddot * tt
    if isinstance(output_map, OsculatingOutput):
        lam = ELLIPSE.project(p0).lam
        frozen = CircleOutput(1.0 / abs(float(ELLIPSE.curvature(lam))), tuple(ELLIPSE.curvature_center(lam)))
        ev = frozen.evaluate
        np.testing.assert_allclose(output_map.evaluate(p0, pdot).rate, frozen.evaluate(p0, pdot).rate, atol=1e-12)
    else:
        ev = output_map.evaluate
    o0 = ev(p0, pdot)
    op, om = ev(path(eps), vel(eps)), ev(path(-eps), vel(-eps))
    dvalue = (op.value - om.value) / (2 * eps)
    drate = (op.rate - om.rate) / (2 * eps)
    if isinstance(output_map, CurveOutput) and output_map.variant == "thesis-3.30":
        # (3.30) is not the derivative of lambda*: only xi is consistent
        np.testing.assert_allclose(dvalue[0], o0.rate[0], atol=1e-7)
        assert abs(dvalue[1] - o0.rate[1]) > 1e-3
        return
    np.testing.assert_allclose(dvalue, o0.rate, atol=1e-7)
    np.testing.assert_allclose(drate, o0.jacobian @ pddot + o0.curvature_term, atol=1e-6)


THESIS_IC = {
    "fig-3.2": ([0.0, np.pi / 4, 1.0, 3.0, 0.0], "circle"),
    "table-ic3": ([np.pi / 2, 0.0, 3.1, -1.0, np.pi / 2], "ellipse"),
}


@pytest.mark.parametrize(
    "kind",
    ["circle-position", "ellipse-pf1", "ellipse-pf2"],
)
def test_convergence_from_thesis_initial_conditions(kind):
    if kind == "circle-position":
        loop = loop_for(CircleOutput(1.9), THESIS_POSITION_GAINS, traverse_timing())
        q0 = [0.0, np.pi / 4, 1.0, 3.0, 0.0]
    elif kind == "ellipse-pf1":
        loop = loop_for(CurveOutput(ELLIPSE))
        q0 = [0.0, np.pi / 4, 2.0, 2.0, 0.0]
    else:
        loop = loop_for(OsculatingOutput(ELLIPSE))
        q0 = [0.0, np.pi / 4, 2.0, 2.0, 0.0]
    res = simulate(loop, loop.initial_state(q0), options=SimOptions(t_final=12.0))
    ts = res.timeseries
    assert res.status == "completed"
    late = ts["t"] > 8.0
    assert np.max(np.abs(ts.loc[late, "dist"])) < 1e-4
    assert np.max(np.abs(ts.loc[late, ["y3", "y4"]].to_numpy())) < 1e-4
    # the timing law is tracked
    if kind == "circle-position":
        assert np.max(np.abs(ts.loc[late, "e1"])) < 1e-4  # lambda* tracks lambda_ref
    elif kind == "ellipse-pf1":
        assert np.max(np.abs(ts.loc[late, "eta2"] - 1.0)) < 1e-4
    else:
        # unit speed along the ellipse: eta2 -> kappa(lambda*), so |pdot| -> 1
        speed = np.hypot(np.gradient(ts["y1"], ts["t"]), np.gradient(ts["y2"], ts["t"]))
        assert np.max(np.abs(speed[late.to_numpy()] - 1.0)) < 0.05
        assert np.max(np.abs(ts.loc[late, "e1"])) < 0.05
    assert res.metrics["winding"] > 1.0


def test_position_timing_north_south_oscillates():
    """Example 3.1.1, first case: lambda* follows (pi/2) cos t between the poles."""
    loop = loop_for(CircleOutput(1.9), THESIS_POSITION_GAINS, north_south_timing())
    res = simulate(loop, loop.initial_state([0.0, 0.0, -0.5, 1.0, 0.0]), options=SimOptions(t_final=10.0))
    ts = res.timeseries
    late = ts["t"] > 6
    expected = np.pi / 2 * np.cos(ts.loc[late, "t"])
    assert res.status == "completed"
    assert np.max(np.abs(model.wrap_angle(ts.loc[late, "eta1"] - expected))) < 1e-3


def test_model_mismatch_completes_and_differs():
    plant = model.RobotParams(mb=7.0, m1=1.5, m2=0.6, Iz=1.4)
    matched = loop_for(CurveOutput(ELLIPSE))
    mismatched = loop_for(CurveOutput(ELLIPSE), plant=plant)
    assert matched.matched and not mismatched.matched
    q0 = [0.0, np.pi / 4, 2.0, 2.0, 0.0]
    opts = SimOptions(t_final=10.0)
    a = simulate(matched, matched.initial_state(q0), options=opts)
    b = simulate(mismatched, mismatched.initial_state(q0), options=opts)
    assert a.status == b.status == "completed"
    assert abs(a.metrics["e_pf"] - b.metrics["e_pf"]) > 1e-4
    # u at t = 0 is the same (same state, same nominal controller); afterwards the motions differ
    du = a.timeseries[["u1", "u2", "u3", "u4"]].to_numpy() - b.timeseries[["u1", "u2", "u3", "u4"]].to_numpy()
    assert np.max(np.abs(du)) > 1e-2
    assert np.max(np.abs(a.states[-1, :5] - b.states[-1, :5])) > 1e-4
    # exact cancellation is lost: the matched loop converges, the mismatched one keeps a
    # bounded residual distance (measured: ~1.4 cm with these masses)
    assert a.metrics["final_dist"] < 1e-6
    assert 1e-4 < b.metrics["final_dist"] < 0.1


def test_vector_field_batch_equals_stack_of_singles():
    loop = loop_for(CurveOutput(ELLIPSE), plant=model.RobotParams(mb=6.0))
    rng = np.random.default_rng(11)
    x = loop.initial_state(np.array([[0.1, 0.5, 2.0, 2.0, 0.0]] * 6) + rng.normal(scale=0.2, size=(6, 5)), rng.normal(scale=0.3, size=(6, 4)))
    batch = loop.vector_field(0.0, x.reshape(2, 3, -1))
    singles = np.stack([loop.vector_field(0.0, xi) for xi in x])
    np.testing.assert_allclose(batch.reshape(6, -1), singles, atol=1e-12)


def test_python_control_export_reproduces_trajectory():
    import control as ct

    loop = loop_for(CurveOutput(ELLIPSE), plant=model.RobotParams(mb=6.0))
    x0 = loop.initial_state([0.0, np.pi / 4, 2.0, 2.0, 0.0])
    opts = SimOptions(t_final=3.0, dt_output=0.05)
    res = simulate(loop, x0, options=opts)
    sys = loop.to_nlsys()
    t = res.timeseries["t"].to_numpy()
    resp = ct.input_output_response(sys, t, np.zeros((4, len(t))), x0, solve_ivp_method="DOP853",
                                    solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-11})
    assert np.max(np.abs(resp.states.T - res.states)) <= 1e-6
    np.testing.assert_allclose(resp.outputs[6], res.timeseries["dist"], atol=1e-6)


def test_singular_configuration_stops_with_reason():
    """A run steered into det dh_q G = 0 stops there, keeps its data and says why."""
    # gains on zeta that drive y4 towards +pi/2 * ... : use unstable zeta gains (explicitly allowed)
    gains = Gains(F_t=[-25, -10], F_k=[-28], F_zeta=[1.0, 0.5], allow_unstable=True)
    loop = loop_for(CurveOutput(ELLIPSE), gains=gains)
    res = simulate(loop, loop.initial_state([0.1, 0.2, 2.0, 2.0, 0.0]), options=SimOptions(t_final=10.0))
    assert res.status == "stopped"
    assert "det" in res.reason or "domain" in res.reason
    assert len(res.timeseries) > 10
    assert np.all(np.isfinite(res.timeseries.drop(columns=["second_gap"]).to_numpy()))
    assert res.metrics["t_end"] < 10.0


@pytest.mark.parametrize(
    "output_map,timing",
    [(CircleOutput(1.9, (0.3, -0.2)), traverse_timing()), (CircleOutput(1.2), north_south_timing()),
     (CurveOutput(ELLIPSE), None), (CurveOutput(ELLIPSE, variant="thesis-3.30"), None),
     (CurveOutput(ELLIPSE, level="distance"), None), (OsculatingOutput(ELLIPSE), None)],
    ids=["circle-traverse", "circle-north-south", "ellipse-exact", "ellipse-3.30", "ellipse-distance", "osculating"],
)
@pytest.mark.parametrize("plant", [PARAMS, model.RobotParams(mb=7.0, m2=0.5)], ids=["matched", "mismatched"])
def test_fast_path_equals_checked_batched_path(output_map, timing, plant):
    """The scalar kernel used by the integrators equals the public batched evaluation."""
    gains = THESIS_POSITION_GAINS if timing is not None else THESIS_VELOCITY_GAINS
    loop = loop_for(output_map, gains, timing, plant=plant)
    assert loop._scalar_ok
    rng = np.random.default_rng(5)
    for _ in range(25):
        q = np.array([0.2, 0.4, 2.2, 2.1, 0.1]) + rng.normal(scale=0.3, size=5)
        x = loop.initial_state(q, rng.normal(scale=0.5, size=4))
        x[9:] += rng.normal(scale=0.3, size=loop.n_controller_states)
        fast = loop._rhs(0.0, x)
        checked = loop.vector_field(0.0, x[None, :])[0]
        np.testing.assert_allclose(fast, checked, rtol=1e-10, atol=1e-10)
