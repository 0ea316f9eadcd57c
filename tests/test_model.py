"""Model of Ch. 2 checked against an independent sympy derivation and finite differences."""

import numpy as np
import pytest
import sympy as sp

from mmctl import model
from mmctl.errors import MmctlInputError

PARAMS = model.RobotParams(l1=0.8, l2=0.6, mb=4.0, m1=1.3, m2=0.7, Iz=0.9)
rng = np.random.default_rng(1234)


def random_states(n):
    q = rng.uniform(-np.pi, np.pi, size=(n, 5))
    q[:, 2:4] = rng.uniform(-3, 3, size=(n, 2))
    v = rng.normal(size=(n, 4))
    return q, v


@pytest.fixture(scope="module")
def symbolic_model():
    """M(q) and m(q, v) derived from the kinetic energy and the constraint alone.

    Euler-Lagrange with the multiplier eliminated by G^T (Sec. 2.1): the reduced equation
    is G^T (d/dt dK/dqdot - dK/dq) = G^T B u = u with qdot = G v.
    """
    t = sp.symbols("t")
    l1, l2, mb, m1, m2, Iz = sp.symbols("l1 l2 mb m1 m2 Iz", positive=True)
    funcs = [sp.Function(n)(t) for n in ("th1", "th2", "xb", "yb", "thh")]
    th1, th2, xb, yb, thh = funcs
    q = sp.Matrix(funcs)
    p1 = sp.Matrix([xb + l1 * sp.cos(th1), yb + l1 * sp.sin(th1)])
    p2 = p1 + l2 * sp.Matrix([sp.cos(th1 + th2), sp.sin(th1 + th2)])
    K = sp.Rational(1, 2) * (
        m1 * p1.diff(t).dot(p1.diff(t))
        + m2 * p2.diff(t).dot(p2.diff(t))
        + mb * (xb.diff(t) ** 2 + yb.diff(t) ** 2)
        + Iz * thh.diff(t) ** 2
    )
    # The constraint: the base velocity is along its heading.  Its kernel basis G:
    Asym = sp.Matrix([[0, 0, sp.sin(thh), -sp.cos(thh), 0]])
    Gsym = sp.Matrix([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, sp.cos(thh), 0], [0, 0, sp.sin(thh), 0], [0, 0, 0, 1]])
    assert sp.simplify(Asym * Gsym) == sp.zeros(1, 4)
    vf = [sp.Function(n)(t) for n in ("w1", "w2", "vb", "wh")]
    vvec = sp.Matrix(vf)
    EL = sp.Matrix([K.diff(q[i].diff(t)).diff(t) - K.diff(q[i]) for i in range(5)])
    qdot_sub = Gsym * vvec
    subs = {}
    # substitute second derivatives first, then first derivatives
    qddot = (Gsym * vvec).diff(t)
    for i in range(5):
        subs[q[i].diff(t, 2)] = qddot[i]
    EL = EL.subs(subs)
    EL = EL.subs({q[i].diff(t): qdot_sub[i] for i in range(5)})
    reduced = (Gsym.T * EL).applyfunc(sp.expand)
    vdot = [f.diff(t) for f in vf]
    Msym = reduced.jacobian(sp.Matrix(vdot))
    msym = reduced.subs({d: 0 for d in vdot})
    plain = {f: sp.Symbol(f"s_{i}") for i, f in enumerate(funcs + vf)}
    args = [plain[f] for f in funcs + vf] + [l1, l2, mb, m1, m2, Iz]
    Mf = sp.lambdify(args, Msym.subs(plain), "numpy")
    mf = sp.lambdify(args, msym.subs(plain), "numpy")
    # Full (unreduced) inertia matrix D = Hessian of K in qdot
    qd = [sp.Symbol(f"qd{i}") for i in range(5)]
    Kq = K.subs({q[i].diff(t): qd[i] for i in range(5)})
    Dsym = sp.hessian(Kq, qd).subs(plain)
    Df = sp.lambdify(args[:5] + args[9:], Dsym, "numpy")
    return Mf, mf, Df


def _pvals(p):
    return [p.l1, p.l2, p.mb, p.m1, p.m2, p.Iz]


def test_reduced_dynamics_match_sympy_derivation(symbolic_model):
    Mf, mf, Df = symbolic_model
    q, v = random_states(120)
    M_num = model.M(q, PARAMS)
    m_num = model.m(q, v, PARAMS)
    D_num = model.D(q, PARAMS)
    worst = 0.0
    for i in range(len(q)):
        args = list(q[i]) + list(v[i]) + _pvals(PARAMS)
        worst = max(worst, np.max(np.abs(np.array(Mf(*args), dtype=float) - M_num[i])))
        worst = max(worst, np.max(np.abs(np.array(mf(*args), dtype=float).reshape(4) - m_num[i])))
        dargs = list(q[i]) + _pvals(PARAMS)
        worst = max(worst, np.max(np.abs(np.array(Df(*dargs), dtype=float) - D_num[i])))
    assert worst <= 1e-10


def test_reduced_matrices_are_projections_of_full_model():
    q, v = random_states(50)
    Gq = model.G(q)
    D_ = model.D(q, PARAMS)
    np.testing.assert_allclose(model.M(q, PARAMS), np.swapaxes(Gq, -1, -2) @ D_ @ Gq, atol=1e-12)
    # m = G^T (D Gdot v + C(q, Gv) G v), Eq. (2.15); Gdot by central differences in time
    qdot = np.einsum("...ij,...j->...i", Gq, v)
    eps = 1e-6
    Gdot = (model.G(q + eps * qdot) - model.G(q - eps * qdot)) / (2 * eps)
    Cq = model.C(q, qdot, PARAMS)
    inner = np.einsum("...ij,...j->...i", D_ @ Gdot, v) + np.einsum("...ij,...j->...i", Cq, qdot)
    expected = np.einsum("...ji,...j->...i", Gq, inner)
    np.testing.assert_allclose(model.m(q, v, PARAMS), expected, atol=1e-7)


def test_christoffel_skew_symmetry_and_constraint():
    q, v = random_states(40)
    qdot = rng.normal(size=(40, 5))
    eps = 1e-6
    Ddot = (model.D(q + eps * qdot, PARAMS) - model.D(q - eps * qdot, PARAMS)) / (2 * eps)
    N = Ddot - 2 * model.C(q, qdot, PARAMS)
    np.testing.assert_allclose(N, -np.swapaxes(N, -1, -2), atol=1e-7)
    np.testing.assert_allclose(model.A(q) @ model.G(q), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.swapaxes(model.G(q), -1, -2) @ model.B(q), np.broadcast_to(np.eye(4), (40, 4, 4)))


def test_inertia_derivatives_by_finite_differences():
    q, _ = random_states(20)
    eps = 1e-6
    dD = model.inertia_matrix_derivatives(q, PARAMS)
    for k in range(5):
        e = np.zeros(5)
        e[k] = eps
        fd = (model.D(q + e, PARAMS) - model.D(q - e, PARAMS)) / (2 * eps)
        np.testing.assert_allclose(dD[:, k], fd, atol=1e-8)


def test_task_jacobian_and_drift_by_finite_differences():
    q, v = random_states(60)
    eps = 1e-6
    # dh_q G v equals d/dt h(q(t)) along qdot = G v
    qdot = np.einsum("...ij,...j->...i", model.G(q), v)
    y_plus = model.h(q + eps * qdot, PARAMS)
    y_minus = model.h(q - eps * qdot, PARAMS)
    fd_ydot = model.wrap_angle(y_plus - y_minus) / (2 * eps)
    J = model.task_jacobian(q, PARAMS)
    np.testing.assert_allclose(np.einsum("...ij,...j->...i", J, v), fd_ydot, atol=1e-7)
    np.testing.assert_allclose(J, model.output_jacobian(q, PARAMS) @ model.G(q), atol=1e-14)
    # drift: d/dt (dh_q G(q) v) at fixed v, along qdot
    Jp = model.task_jacobian(q + eps * qdot, PARAMS)
    Jm = model.task_jacobian(q - eps * qdot, PARAMS)
    fd_drift = np.einsum("...ij,...j->...i", (Jp - Jm) / (2 * eps), v)
    np.testing.assert_allclose(model.task_drift(q, v, PARAMS), fd_drift, atol=1e-7)


def test_determinant_is_a_sum_and_equals_minus_l1_plus_l2_on_path():
    q, _ = random_states(50)
    np.testing.assert_allclose(model.task_jacobian_determinant(q, PARAMS), np.linalg.det(model.task_jacobian(q, PARAMS)), atol=1e-12)
    q_on = q.copy()
    q_on[:, 1] = 0.0
    q_on[:, 4] = q_on[:, 0]
    np.testing.assert_allclose(model.task_jacobian_determinant(q_on, PARAMS), -(PARAMS.l1 + PARAMS.l2))


def test_preliminary_feedback_compensates_matched_plant():
    q, v = random_states(30)
    tau = rng.normal(size=(30, 4))
    u = model.preliminary_feedback(q, v, tau, PARAMS)
    np.testing.assert_allclose(model.forward_dynamics(q, v, u, PARAMS), tau, atol=1e-10)
    other = model.RobotParams(mb=8.0, m1=2.0)
    assert np.max(np.abs(model.forward_dynamics(q, v, u, other) - tau)) > 1e-2


@pytest.mark.parametrize(
    "fn",
    [
        lambda q, v: model.D(q, PARAMS),
        lambda q, v: model.M(q, PARAMS),
        lambda q, v: model.m(q, v, PARAMS),
        lambda q, v: model.C(q, np.concatenate([v, v[..., :1]], axis=-1), PARAMS),
        lambda q, v: model.G(q),
        lambda q, v: model.h(q, PARAMS),
        lambda q, v: model.task_jacobian(q, PARAMS),
        lambda q, v: model.task_drift(q, v, PARAMS),
        lambda q, v: model.forward_dynamics(q, v, v, PARAMS),
    ],
)
def test_batch_equals_stack_of_singles(fn):
    q, v = random_states(6)
    qb, vb = q.reshape(2, 3, 5), v.reshape(2, 3, 4)
    batch = fn(qb, vb)
    singles = np.stack([fn(q[i], v[i]) for i in range(6)])
    assert batch.shape[:2] == (2, 3)
    np.testing.assert_allclose(batch.reshape(singles.shape), singles, atol=1e-14)


@pytest.mark.parametrize("field,value", [("l1", -1.0), ("m2", 0.0), ("Iz", float("nan")), ("mb", float("inf")), ("l2", True)])
def test_params_validated(field, value):
    with pytest.raises(MmctlInputError, match=f"robot.{field}"):
        model.RobotParams(**{field: value})
