"""Dynamic model of the SCARA mobile manipulator (Ch. 2).

Conventions (ERRATA, "Conventions the text leaves implicit"):

* configuration :math:`q = (\\theta_1, \\theta_2, x_b, y_b, \\theta_h)`, where
  :math:`\\theta_1` is the ABSOLUTE angle of link 1 in the inertial frame, as (2.20) uses it;
* pseudo-velocities :math:`v = (\\dot\\theta_1, \\dot\\theta_2, v, \\dot\\theta_h)`;
* inputs :math:`u = (\\tau_1, \\tau_2, a, \\alpha)` (generalized forces);
* link masses are point masses at the END of each link.

Every function broadcasts over leading batch axes: ``q.shape == (..., 5)``,
``v.shape == (..., 4)``, matrices ``(..., n, m)``.

The reduced dynamics (2.16) with :math:`G^T B = I_4` is

.. math::  \\dot q = G(q) v, \\qquad M(q) \\dot v + m(q, v) = u .
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from mmctl.errors import MmctlInputError

__all__ = [
    "RobotParams",
    "wrap_angle",
    "inertia_matrix",
    "inertia_matrix_derivatives",
    "coriolis_matrix",
    "constraint_matrix",
    "input_matrix",
    "kinematic_matrix",
    "reduced_inertia_matrix",
    "reduced_bias_vector",
    "preliminary_feedback",
    "forward_dynamics",
    "output",
    "output_jacobian",
    "task_jacobian",
    "task_drift",
    "task_jacobian_determinant",
    "end_effector",
    "end_effector_velocity",
    "D",
    "C",
    "A",
    "B",
    "G",
    "M",
    "m",
    "h",
]


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the mobile manipulator (Sec. 2.2).

    Parameters
    ----------
    l1, l2 : float
        Link lengths [m].  Default 1.0 each: Table 3.1 is reproduced only with
        :math:`\\ell_1 + \\ell_2 = 2` (ERRATA).
    mb : float
        Base mass [kg] (default 5.0; not stated in the thesis).
    m1, m2 : float
        Point masses at the ends of link 1 and link 2 [kg] (default 1.0 each).
    Iz : float
        Base moment of inertia about its vertical axis [kg m^2] (default 1.0).

    Notes
    -----
    Under exact cancellation (controller params == plant params) the closed loop does
    not depend on the masses; they matter under model mismatch and for the size of u.
    """

    l1: float = 1.0
    l2: float = 1.0
    mb: float = 5.0
    m1: float = 1.0
    m2: float = 1.0
    Iz: float = 1.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise MmctlInputError(f"robot.{f.name}", f"must be a number, got {value!r}")
            if not math.isfinite(value) or value <= 0.0:
                raise MmctlInputError(f"robot.{f.name}", f"must be positive and finite, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    @property
    def total_mass(self) -> float:
        """:math:`m_b + m_1 + m_2`."""
        return self.mb + self.m1 + self.m2


def wrap_angle(angle):
    """Principal argument :math:`\\arg(e^{j\\,angle}) \\in (-\\pi, \\pi]` (Sec. 1.3)."""
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2.0 * np.pi)


def _split_q(q):
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (5,):
        raise MmctlInputError("q", f"expected shape (..., 5), got {q.shape}")
    return q[..., 0], q[..., 1], q[..., 2], q[..., 3], q[..., 4]


def _split_v(v):
    v = np.asarray(v, dtype=float)
    if v.shape[-1:] != (4,):
        raise MmctlInputError("v", f"expected shape (..., 4), got {v.shape}")
    return v[..., 0], v[..., 1], v[..., 2], v[..., 3]


def inertia_matrix(q, params: RobotParams) -> np.ndarray:
    """Inertia matrix :math:`D(q)` of the kinetic energy, Eq. (2.21).

    With the ERRATA 1 correction :math:`d_{11} = (m_1+m_2)\\ell_1^2 + m_2\\ell_2^2 +
    2 m_2 \\ell_1\\ell_2\\cos\\theta_2`.

    Parameters
    ----------
    q : array_like, shape (..., 5)
    params : RobotParams

    Returns
    -------
    ndarray, shape (..., 5, 5)
    """
    th1, th2, _, _, _ = _split_q(q)
    l1, l2, m1, m2 = params.l1, params.l2, params.m1, params.m2
    s1, c1 = np.sin(th1), np.cos(th1)
    s12, c12 = np.sin(th1 + th2), np.cos(th1 + th2)
    c2 = np.cos(th2)
    D = np.zeros(th1.shape + (5, 5))
    # Eq. (2.21) with ERRATA 1
    D[..., 0, 0] = (m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * c2
    D[..., 0, 1] = D[..., 1, 0] = m2 * l2**2 + m2 * l1 * l2 * c2
    D[..., 1, 1] = m2 * l2**2
    D[..., 0, 2] = D[..., 2, 0] = -(m1 + m2) * l1 * s1 - m2 * l2 * s12
    D[..., 0, 3] = D[..., 3, 0] = (m1 + m2) * l1 * c1 + m2 * l2 * c12
    D[..., 1, 2] = D[..., 2, 1] = -m2 * l2 * s12
    D[..., 1, 3] = D[..., 3, 1] = m2 * l2 * c12
    D[..., 2, 2] = D[..., 3, 3] = params.total_mass
    D[..., 4, 4] = params.Iz
    return D


def inertia_matrix_derivatives(q, params: RobotParams) -> np.ndarray:
    """Partial derivatives :math:`\\partial D / \\partial q_k`, shape (..., 5, 5, 5) indexed [k, i, j].

    Only :math:`\\theta_1` and :math:`\\theta_2` enter :math:`D`, so slices k = 2, 3, 4 are zero.
    """
    th1, th2, _, _, _ = _split_q(q)
    l1, l2, m1, m2 = params.l1, params.l2, params.m1, params.m2
    s1, c1 = np.sin(th1), np.cos(th1)
    s12, c12 = np.sin(th1 + th2), np.cos(th1 + th2)
    s2 = np.sin(th2)
    dD = np.zeros(th1.shape + (5, 5, 5))
    # d/dtheta1
    dD[..., 0, 0, 2] = dD[..., 0, 2, 0] = -(m1 + m2) * l1 * c1 - m2 * l2 * c12
    dD[..., 0, 0, 3] = dD[..., 0, 3, 0] = -(m1 + m2) * l1 * s1 - m2 * l2 * s12
    dD[..., 0, 1, 2] = dD[..., 0, 2, 1] = -m2 * l2 * c12
    dD[..., 0, 1, 3] = dD[..., 0, 3, 1] = -m2 * l2 * s12
    # d/dtheta2
    dD[..., 1, 0, 0] = -2 * m2 * l1 * l2 * s2
    dD[..., 1, 0, 1] = dD[..., 1, 1, 0] = -m2 * l1 * l2 * s2
    dD[..., 1, 0, 2] = dD[..., 1, 2, 0] = -m2 * l2 * c12
    dD[..., 1, 0, 3] = dD[..., 1, 3, 0] = -m2 * l2 * s12
    dD[..., 1, 1, 2] = dD[..., 1, 2, 1] = -m2 * l2 * c12
    dD[..., 1, 1, 3] = dD[..., 1, 3, 1] = -m2 * l2 * s12
    return dD


def coriolis_matrix(q, qdot, params: RobotParams) -> np.ndarray:
    """Christoffel Coriolis matrix :math:`C(q, \\dot q)`, Eq. (2.7) as corrected by ERRATA 3.

    .. math:: c_{ij} = \\sum_k \\tfrac12\\left(\\frac{\\partial d_{ij}}{\\partial q_k}
              + \\frac{\\partial d_{ik}}{\\partial q_j} - \\frac{\\partial d_{kj}}{\\partial q_i}\\right)\\dot q_k

    With this choice :math:`\\dot D - 2C` is skew-symmetric (the printed (2.24) gives
    the same :math:`C\\dot q` but is not the Christoffel matrix).

    Parameters
    ----------
    q, qdot : array_like, shape (..., 5)

    Returns
    -------
    ndarray, shape (..., 5, 5)
    """
    dD = inertia_matrix_derivatives(q, params)
    qdot = np.asarray(qdot, dtype=float)
    term1 = np.einsum("...kij,...k->...ij", dD, qdot)
    term2 = np.einsum("...jik,...k->...ij", dD, qdot)
    term3 = np.einsum("...ikj,...k->...ij", dD, qdot)
    return 0.5 * (term1 + term2 - term3)


def constraint_matrix(q) -> np.ndarray:
    """Rolling-without-slipping constraint :math:`A(q)\\dot q = 0`, Eq. (2.22).

    :math:`A(q) = [0, 0, \\sin\\theta_h, -\\cos\\theta_h, 0]` (the extraction lost the minus:
    the base moves along its heading, :math:`\\dot x_b \\sin\\theta_h - \\dot y_b\\cos\\theta_h = 0`).

    Returns
    -------
    ndarray, shape (..., 1, 5)
    """
    *_, thh = _split_q(q)
    A_ = np.zeros(thh.shape + (1, 5))
    A_[..., 0, 2] = np.sin(thh)
    A_[..., 0, 3] = -np.cos(thh)
    return A_


def kinematic_matrix(q) -> np.ndarray:
    """:math:`G(q)` whose columns span :math:`\\ker A(q)`, Eqs. (2.11), (3.2).

    Returns
    -------
    ndarray, shape (..., 5, 4)
    """
    *_, thh = _split_q(q)
    G_ = np.zeros(thh.shape + (5, 4))
    G_[..., 0, 0] = 1.0
    G_[..., 1, 1] = 1.0
    G_[..., 2, 2] = np.cos(thh)
    G_[..., 3, 2] = np.sin(thh)
    G_[..., 4, 3] = 1.0
    return G_


def input_matrix(q) -> np.ndarray:
    """Input map :math:`B(q)` of the generalized forces, Eq. (2.23); equal to :math:`G(q)`."""
    return kinematic_matrix(q)


def reduced_inertia_matrix(q, params: RobotParams) -> np.ndarray:
    """:math:`M(q) = G^T D G`, Eqs. (2.14), (2.25).

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    th1, th2, _, _, thh = _split_q(q)
    l1, l2, m1, m2 = params.l1, params.l2, params.m1, params.m2
    c2 = np.cos(th2)
    s1h = np.sin(th1 - thh)
    s12h = np.sin(th1 + th2 - thh)
    M_ = np.zeros(th1.shape + (4, 4))
    # Eq. (2.25)
    M_[..., 0, 0] = (m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * c2
    M_[..., 0, 1] = M_[..., 1, 0] = m2 * l2**2 + m2 * l1 * l2 * c2
    M_[..., 1, 1] = m2 * l2**2
    M_[..., 0, 2] = M_[..., 2, 0] = -(m1 + m2) * l1 * s1h - m2 * l2 * s12h
    M_[..., 1, 2] = M_[..., 2, 1] = -m2 * l2 * s12h
    M_[..., 2, 2] = params.total_mass
    M_[..., 3, 3] = params.Iz
    return M_


def reduced_bias_vector(q, v, params: RobotParams) -> np.ndarray:
    """:math:`m(q, v) = G^T D \\dot G v + G^T C(q, Gv) G v`, Eqs. (2.15), (2.26).

    With the ERRATA 2 correction (Coriolis factor 2 in :math:`m_1`):

    .. math::
        m_1 &= -\\ell_1\\ell_2 m_2 \\sin\\theta_2(\\dot\\theta_2^2 + 2\\dot\\theta_1\\dot\\theta_2)
               + ((m_1+m_2)\\ell_1\\cos(\\theta_1-\\theta_h) + m_2\\ell_2\\cos(\\theta_1+\\theta_2-\\theta_h)) v\\dot\\theta_h \\\\
        m_2 &= \\ell_1\\ell_2 m_2\\sin\\theta_2\\,\\dot\\theta_1^2 + m_2\\ell_2\\cos(\\theta_1+\\theta_2-\\theta_h) v\\dot\\theta_h \\\\
        m_3 &= -(m_1+m_2)\\ell_1\\cos(\\theta_1-\\theta_h)\\dot\\theta_1^2
               - m_2\\ell_2\\cos(\\theta_1+\\theta_2-\\theta_h)(\\dot\\theta_1+\\dot\\theta_2)^2 \\\\
        m_4 &= 0

    Returns
    -------
    ndarray, shape (..., 4)
    """
    th1, th2, _, _, thh = _split_q(q)
    w1, w2, vb, wh = _split_v(v)
    l1, l2, m1, m2 = params.l1, params.l2, params.m1, params.m2
    s2 = np.sin(th2)
    c1h = np.cos(th1 - thh)
    c12h = np.cos(th1 + th2 - thh)
    shape = np.broadcast_shapes(th1.shape, w1.shape)
    out = np.zeros(shape + (4,))
    # Eq. (2.26) with ERRATA 2
    out[..., 0] = -l1 * l2 * m2 * s2 * (w2**2 + 2 * w1 * w2) + ((m1 + m2) * l1 * c1h + m2 * l2 * c12h) * vb * wh
    out[..., 1] = l1 * l2 * m2 * s2 * w1**2 + m2 * l2 * c12h * vb * wh
    out[..., 2] = -(m1 + m2) * l1 * c1h * w1**2 - m2 * l2 * c12h * (w1 + w2) ** 2
    return out


def preliminary_feedback(q, v, tau, params: RobotParams) -> np.ndarray:
    """Partially compensating feedback :math:`u = m(q, v) + M(q)\\tau`, Eq. (2.27).

    ``params`` are the CONTROLLER's nominal parameters; under exact knowledge the
    plant becomes :math:`\\dot v = \\tau` (2.28).
    """
    M_ = reduced_inertia_matrix(q, params)
    return reduced_bias_vector(q, v, params) + np.einsum("...ij,...j->...i", M_, tau)


def forward_dynamics(q, v, u, params: RobotParams) -> np.ndarray:
    """:math:`\\dot v = M(q)^{-1}(u - m(q, v))`, Eq. (2.17), with the PLANT's parameters."""
    M_ = reduced_inertia_matrix(q, params)
    rhs = np.asarray(u, dtype=float) - reduced_bias_vector(q, v, params)
    return np.linalg.solve(M_, rhs[..., None])[..., 0]


def end_effector(q, params: RobotParams) -> np.ndarray:
    """End-effector position :math:`(y_1, y_2)` of Eq. (2.29), shape (..., 2)."""
    th1, th2, xb, yb, _ = _split_q(q)
    l1, l2 = params.l1, params.l2
    return np.stack(
        [xb + l1 * np.cos(th1) + l2 * np.cos(th1 + th2), yb + l1 * np.sin(th1) + l2 * np.sin(th1 + th2)],
        axis=-1,
    )


def output(q, params: RobotParams) -> np.ndarray:
    """Output :math:`y = h(q)`, Eq. (2.29).

    .. math:: h(q) = (x_b + \\ell_1 c_1 + \\ell_2 c_{12},\\; y_b + \\ell_1 s_1 + \\ell_2 s_{12},\\;
              \\theta_2,\\; \\arg e^{j(\\theta_1 - \\theta_h)})

    Returns
    -------
    ndarray, shape (..., 4)
    """
    th1, th2, _, _, thh = _split_q(q)
    p = end_effector(q, params)
    return np.concatenate([p, th2[..., None], wrap_angle(th1 - thh)[..., None]], axis=-1)


def output_jacobian(q, params: RobotParams) -> np.ndarray:
    """:math:`dh_q`, the Jacobian of (2.29), shape (..., 4, 5)."""
    th1, th2, _, _, _ = _split_q(q)
    l1, l2 = params.l1, params.l2
    s1, c1 = np.sin(th1), np.cos(th1)
    s12, c12 = np.sin(th1 + th2), np.cos(th1 + th2)
    J = np.zeros(th1.shape + (4, 5))
    J[..., 0, 0] = -l1 * s1 - l2 * s12
    J[..., 0, 1] = -l2 * s12
    J[..., 0, 2] = 1.0
    J[..., 1, 0] = l1 * c1 + l2 * c12
    J[..., 1, 1] = l2 * c12
    J[..., 1, 3] = 1.0
    J[..., 2, 1] = 1.0
    J[..., 3, 0] = 1.0
    J[..., 3, 4] = -1.0
    return J


def task_jacobian(q, params: RobotParams) -> np.ndarray:
    """:math:`dh_q G(q)`, the map from pseudo-velocities to :math:`\\dot y`, shape (..., 4, 4).

    .. math:: \\dot y = dh_q G(q) v
    """
    th1, th2, _, _, thh = _split_q(q)
    l1, l2 = params.l1, params.l2
    s1, c1 = np.sin(th1), np.cos(th1)
    s12, c12 = np.sin(th1 + th2), np.cos(th1 + th2)
    J = np.zeros(th1.shape + (4, 4))
    J[..., 0, 0] = -l1 * s1 - l2 * s12
    J[..., 0, 1] = -l2 * s12
    J[..., 0, 2] = np.cos(thh)
    J[..., 1, 0] = l1 * c1 + l2 * c12
    J[..., 1, 1] = l2 * c12
    J[..., 1, 2] = np.sin(thh)
    J[..., 2, 1] = 1.0
    J[..., 3, 0] = 1.0
    J[..., 3, 3] = -1.0
    return J


def task_drift(q, v, params: RobotParams) -> np.ndarray:
    """Drift of the output acceleration, :math:`\\frac{\\partial}{\\partial q}(dh_q G(q) v)\\,G(q) v`.

    So that :math:`\\ddot y = dh_q G(q)\\,\\dot v + \\text{task\\_drift}(q, v)` (the first
    term of :math:`\\ddot y_{PF}` in Sec. 3.2, before the chain rule through :math:`h_{PF}`).

    Returns
    -------
    ndarray, shape (..., 4); the last two entries are zero.
    """
    th1, th2, _, _, thh = _split_q(q)
    w1, w2, vb, wh = _split_v(v)
    l1, l2 = params.l1, params.l2
    s1, c1 = np.sin(th1), np.cos(th1)
    s12, c12 = np.sin(th1 + th2), np.cos(th1 + th2)
    w12 = w1 + w2
    shape = np.broadcast_shapes(th1.shape, w1.shape)
    out = np.zeros(shape + (4,))
    out[..., 0] = -l1 * c1 * w1**2 - l2 * c12 * w12**2 - np.sin(thh) * vb * wh
    out[..., 1] = -l1 * s1 * w1**2 - l2 * s12 * w12**2 + np.cos(thh) * vb * wh
    return out


def task_jacobian_determinant(q, params: RobotParams) -> np.ndarray:
    """:math:`\\det(dh_q G(q)) = -(\\ell_1\\cos(\\theta_1-\\theta_h) + \\ell_2\\cos(\\theta_1+\\theta_2-\\theta_h))`.

    A SUM, not the product printed in Sec. 3.2 (ERRATA 4); equal to
    :math:`-(\\ell_1+\\ell_2)` on the path.  Its zero set is the singular set of the
    decoupling matrix (with :math:`y_3 = \\theta_2`, :math:`y_4 = \\theta_1 - \\theta_h`:
    :math:`\\ell_1\\cos y_4 + \\ell_2\\cos(y_3+y_4) = 0`).
    """
    th1, th2, _, _, thh = _split_q(q)
    return -(params.l1 * np.cos(th1 - thh) + params.l2 * np.cos(th1 + th2 - thh))


def end_effector_velocity(q, v, params: RobotParams) -> np.ndarray:
    """:math:`(\\dot y_1, \\dot y_2)` from :math:`\\dot y = dh_q G(q) v`, shape (..., 2)."""
    J = task_jacobian(q, params)
    return np.einsum("...ij,...j->...i", J[..., :2, :], np.asarray(v, dtype=float))


# Short aliases with the thesis's letters (Ch. 2).  The constraint matrix is A(q) of
# (2.22); the decoupling matrix of Ch. 3 is mmctl.outputs.decoupling_matrix.
D = inertia_matrix
C = coriolis_matrix
A = constraint_matrix
B = input_matrix
G = kinematic_matrix
M = reduced_inertia_matrix
m = reduced_bias_vector
h = output
