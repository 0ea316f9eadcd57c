"""Feedback-linearizing path-following controllers PF1 and PF2 (Sec. 3.2-3.4).

The controller maps the state :math:`(q, v)` and the exosystem state :math:`w` to the
auxiliary input :math:`\\tau` of the partially compensated plant (2.28):

.. math::
    \\ddot y_{PF} = A_{PF}(q)\\,\\tau + b_{PF}(q, v), \\qquad
    \\tau = A_{PF}(q)^{-1}\\,(v_{aux} - b_{PF}(q, v))           \\qquad \\text{Eq. (3.10)}

with the decoupling matrix :math:`A_{PF} = dh_{PF}|_{h(q)}\\, dh_q G(q)` and drift
:math:`b_{PF}` (ERRATA: the drift enters with a minus), and the linear laws (3.22):
:math:`v_{aux} = (v_t, v_k, v_\\zeta)`, :math:`v_t = F_t\\xi`, :math:`v_k` from the timing
law, :math:`v_\\zeta = F_\\zeta\\zeta`, in the coordinates (3.14):
:math:`\\xi = (y_{PF,1}, \\dot y_{PF,1})`, :math:`\\eta = (y_{PF,2}, \\dot y_{PF,2})`,
:math:`\\zeta = (y_3, y_4, \\dot y_3, \\dot y_4)`.

PF1 is this controller with a :class:`~mmctl.outputs.CircleOutput` or
:class:`~mmctl.outputs.CurveOutput`; PF2 with an :class:`~mmctl.outputs.OsculatingOutput`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mmctl import model
from mmctl.control.linear import Gains
from mmctl.control.protocol import KnownPathController
from mmctl.errors import MmctlInputError
from mmctl.outputs import OsculatingOutput

__all__ = ["ControlSignals", "PathFollowingController", "decoupling_matrix"]


@dataclass(frozen=True)
class ControlSignals:
    """Everything the controller computes at a batch of states (all arrays, batch-first).

    Attributes
    ----------
    tau : (..., 4)        auxiliary input of (2.28), Eq. (3.10)
    xi : (..., 2)         transversal coordinates :math:`(\\xi_1, \\xi_2)`, Eq. (3.14)
    eta : (..., 2)        tangential coordinates :math:`(\\eta_1, \\eta_2)`
    zeta : (..., 4)       :math:`(y_3, y_4, \\dot y_3, \\dot y_4)`
    v_aux : (..., 4)      :math:`(v_t, v_k, v_{\\zeta,1}, v_{\\zeta,2})`, Eq. (3.22)
    tracking_error : (..., 2)  :math:`(e_1, e_2)` (position) or (speed error, 0) (velocity)
    reference : (...)     :math:`\\lambda^{ref}` or :math:`\\eta_2^{ref}` (scaled by κ for PF2)
    decoupling : (..., 4, 4)   :math:`A_{PF}(q)`
    det_task : (...)      :math:`\\det dh_q G(q)` (ERRATA 4)
    y : (..., 4)          output (2.29)
    lam_star, distance, margin, second_gap : (...)  see :class:`~mmctl.outputs.PlanarOutput`
    extra : dict of name -> (...) arrays
        Controller-specific signals (e.g. an estimator's normalized error); they become
        timeseries columns.
    """

    tau: np.ndarray
    xi: np.ndarray
    eta: np.ndarray
    zeta: np.ndarray
    v_aux: np.ndarray
    tracking_error: np.ndarray
    reference: np.ndarray
    decoupling: np.ndarray
    det_task: np.ndarray
    y: np.ndarray
    lam_star: np.ndarray
    distance: np.ndarray
    margin: np.ndarray
    second_gap: np.ndarray
    extra: dict = field(default_factory=dict)


def decoupling_matrix(planar_jacobian, task_jac):
    """:math:`A_{PF} = dh_{PF}|_{h(q)}\\, dh_q G(q)`, the matrix multiplying :math:`\\tau` (Sec. 3.2).

    Parameters
    ----------
    planar_jacobian : (..., 2, 2)
        :math:`\\partial(\\xi_1, \\eta_1)/\\partial p`.
    task_jac : (..., 4, 4)
        :math:`dh_q G(q)`.
    """
    top = np.einsum("...ij,...jk->...ik", planar_jacobian, task_jac[..., :2, :])
    return np.concatenate([top, np.broadcast_to(task_jac[..., 2:, :], top.shape)], axis=-2)


@dataclass(frozen=True)
class PathFollowingController(KnownPathController):
    """PF1/PF2 path-following controller, Eqs. (3.10), (3.14), (3.22)/(3.23), (3.39).

    Parameters
    ----------
    output_map : CircleOutput | CurveOutput | OsculatingOutput
        The path-following output (3.8) or its osculating-circle version (3.38).
    gains : Gains
    timing : PositionTiming | VelocityTiming
    params : RobotParams
        The controller's NOMINAL robot model (used in (3.10) and the preliminary
        feedback (2.27)); the plant may differ.
    """

    output_map: Any
    gains: Gains
    timing: Any
    params: model.RobotParams

    def __post_init__(self):
        if len(self.gains.F_k) != self.timing.n_tangential_gains:
            raise MmctlInputError(
                "gains.F_k",
                f"{self.timing.kind} tracking takes {self.timing.n_tangential_gains} tangential gain(s), got {len(self.gains.F_k)}",
            )
        if isinstance(self.output_map, OsculatingOutput) and not self.timing.tracks_velocity:
            raise MmctlInputError("timing.kind", "pf2 tracks a speed reference eta2_ref * kappa(lambda*) (3.39); use timing.kind = \"velocity\"")
        object.__setattr__(self, "_F_t", np.asarray(self.gains.F_t))
        object.__setattr__(self, "_F_k", np.asarray(self.gains.F_k))
        object.__setattr__(self, "_F_zeta", np.asarray(self.gains.F_zeta))
        object.__setattr__(self, "_F_t_f", tuple(self.gains.F_t))
        object.__setattr__(self, "_F_k_f", tuple(self.gains.F_k))
        object.__setattr__(self, "_F_zeta_f", tuple(map(tuple, self.gains.F_zeta)))

    @property
    def n_states(self) -> int:
        """The controller's own state is the timing law's exosystem state :math:`w` (3.6a)."""
        return self.timing.dim

    @property
    def state_names(self) -> tuple[str, ...]:
        """``w1..wr``."""
        return tuple(f"w{i + 1}" for i in range(self.timing.dim))

    @property
    def initial_state(self) -> np.ndarray:
        """:math:`w(0)`."""
        return self.timing.w0

    def state_rate(self, q, v, w):
        """:math:`\\dot w = S w`, Eq. (3.6a)."""
        return self.timing.exosystem_rate(w)

    @property
    def name(self) -> str:
        """``"pf2"`` or ``"pf1"``."""
        return "pf2" if isinstance(self.output_map, OsculatingOutput) else "pf1"

    def evaluate(self, q, v, w) -> ControlSignals:
        """All controller signals at states ``q`` (..., 5), ``v`` (..., 4), ``w`` (..., r)."""
        params = self.params
        task_jac = model.task_jacobian(q, params)
        drift = model.task_drift(q, v, params)
        ydot = np.einsum("...ij,...j->...i", task_jac, v)
        y = model.output(q, params)
        planar = self.output_map.evaluate(y[..., :2], ydot[..., :2])
        A_pf = decoupling_matrix(planar.jacobian, task_jac)
        # drift of y_PF: dh_PF (task drift) + second-order terms of h_PF (Sec. 3.2)
        b_top = np.einsum("...ij,...j->...i", planar.jacobian, drift[..., :2]) + planar.curvature_term
        b_pf = np.concatenate([b_top, drift[..., 2:]], axis=-1)
        xi = np.stack([planar.value[..., 0], planar.rate[..., 0]], axis=-1)
        eta = np.stack([planar.value[..., 1], planar.rate[..., 1]], axis=-1)
        zeta = np.concatenate([y[..., 2:], ydot[..., 2:]], axis=-1)
        # Eq. (3.22a)
        v_t = xi @ self._F_t
        # Eq. (3.22b) / (3.23) / (3.39)
        scale = planar.reference_scale
        v_k, e1, e2 = self.timing.tangential_law(eta[..., 0], eta[..., 1], w, self._F_k, scale=scale)
        # Eq. (3.22c)
        v_zeta = np.einsum("ij,...j->...i", self._F_zeta, zeta)
        v_aux = np.concatenate([v_t[..., None], v_k[..., None], v_zeta], axis=-1)
        # Eq. (3.10), with the drift entering with a minus (ERRATA)
        tau = np.linalg.solve(A_pf, (v_aux - b_pf)[..., None])[..., 0]
        reference = self.timing.reference(w) * (scale if self.timing.tracks_velocity else 1.0)
        return ControlSignals(
            tau=tau,
            xi=xi,
            eta=eta,
            zeta=zeta,
            v_aux=v_aux,
            tracking_error=np.stack([e1, e2], axis=-1),
            reference=np.asarray(reference, dtype=float) * np.ones_like(e1),
            decoupling=A_pf,
            det_task=model.task_jacobian_determinant(q, params),
            y=y,
            lam_star=planar.lam_star,
            distance=planar.distance,
            margin=planar.margin,
            second_gap=planar.second_gap * np.ones_like(e1),
        )

    def tau(self, q, v, w):
        """Auxiliary input :math:`\\tau` only (see :meth:`evaluate`)."""
        return self.evaluate(q, v, w).tau

    def _domain_single(self, q):
        """``(det dh_q G, margin, second_gap)`` at one configuration (fast path of the domain events)."""
        th1, th2, xb, yb, thh = q
        l1, l2 = self.params.l1, self.params.l2
        p0 = xb + l1 * math.cos(th1) + l2 * math.cos(th1 + th2)
        p1 = yb + l1 * math.sin(th1) + l2 * math.sin(th1 + th2)
        det = -(l1 * math.cos(th1 - thh) + l2 * math.cos(th1 + th2 - thh))
        return (det,) + tuple(self.output_map._domain_single(p0, p1))

    def _tau_single(self, q, v, w):
        """Fast path: :math:`\\tau` at ONE state (see :meth:`_decoupled_single`)."""
        return self._decoupled_single(q, v, w)[1]

    def _decoupled_single(self, q, v, w, v_aux=None):
        """Fast path: :math:`\\tau` at ONE state with plain floats (the same equations as :meth:`evaluate`).

        Uses the block structure of the decoupling matrix: rows 3-4 give
        :math:`\\tau_2 = v_{\\zeta,1}` and :math:`\\tau_1 - \\tau_4 = v_{\\zeta,2}`; rows 1-2 give the
        required end-effector acceleration :math:`\\ddot p = J^{-1}(v_{t,k} - c)`, and then
        :math:`(\\tau_1, \\tau_3)` from a 2x2 solve whose determinant is :math:`\\det dh_q G`.
        Checked against :meth:`evaluate` in the tests.

        Returns ``(v_aux, tau)`` (tuples of 4 floats): the linear subsystems' inputs
        :math:`(v_t, v_k, v_{\\zeta,1}, v_{\\zeta,2})` (3.22) and :math:`\\tau` (3.10); with ``v_aux``
        given, :math:`\\tau = A_{PF}^{-1}(v_{aux} - b_{PF})` for THAT input (a delayed one, say).
        """
        th1, th2, xb, yb, thh = q
        w1, w2, vb, wh = v
        l1, l2 = self.params.l1, self.params.l2
        s1, c1 = math.sin(th1), math.cos(th1)
        s12, c12 = math.sin(th1 + th2), math.cos(th1 + th2)
        sh, ch = math.sin(thh), math.cos(thh)
        a, b = -l1 * s1 - l2 * s12, -l2 * s12
        c, d = l1 * c1 + l2 * c12, l2 * c12
        p0, p1 = xb + l1 * c1 + l2 * c12, yb + l1 * s1 + l2 * s12
        pd0 = a * w1 + b * w2 + ch * vb
        pd1 = c * w1 + d * w2 + sh * vb
        w12 = w1 + w2
        dr0 = -l1 * c1 * w1 * w1 - l2 * c12 * w12 * w12 - sh * vb * wh
        dr1 = -l1 * s1 * w1 * w1 - l2 * s12 * w12 * w12 + ch * vb * wh
        xi1, eta1, xi2, eta2, J00, J01, J10, J11, cx, ce, scale = self.output_map._evaluate_single(p0, p1, pd0, pd1)
        y4 = th1 - thh
        y4 = math.pi - (math.pi - y4) % (2.0 * math.pi)
        zeta = (th2, y4, w2, w1 - wh)
        Ft, Fz = self._F_t_f, self._F_zeta_f
        v_t = Ft[0] * xi1 + Ft[1] * xi2
        v_k = self.timing._tangential_single(eta1, eta2, w, self._F_k_f, scale)
        vz1 = Fz[0][0] * zeta[0] + Fz[0][1] * zeta[1] + Fz[0][2] * zeta[2] + Fz[0][3] * zeta[3]
        vz2 = Fz[1][0] * zeta[0] + Fz[1][1] * zeta[1] + Fz[1][2] * zeta[2] + Fz[1][3] * zeta[3]
        aux = (v_t, v_k, vz1, vz2)
        if v_aux is not None:
            v_t, v_k, vz1, vz2 = v_aux
        r_t, r_k = v_t - cx, v_k - ce
        detJ = J00 * J11 - J01 * J10
        g0 = (J11 * r_t - J01 * r_k) / detJ - dr0
        g1 = (-J10 * r_t + J00 * r_k) / detJ - dr1
        tau2 = vz1
        r0, r1 = g0 - b * tau2, g1 - d * tau2
        det2 = a * sh - ch * c
        tau1 = (sh * r0 - ch * r1) / det2
        tau3 = (-c * r0 + a * r1) / det2
        return aux, (tau1, tau2, tau3, tau1 - vz2)
