"""Indirect adaptive path following of unknown circles and strictly convex curves (Secs. 4.2, 4.3).

Certainty equivalence: an estimator (:mod:`mmctl.control.adaptive.estimators`) runs on the
sensor signals of Assumption 4.1/4.2 (:mod:`mmctl.sensors`), and the PF1 circle controller
of Sec. 3.3.1 is applied to the ESTIMATED circle :math:`(\\hat r, \\hat c)`:

.. math::
    h_{PF}(y, t) = \\big(\\|(y_1, y_2) - \\hat c\\| - \\hat r,\\;
                  \\operatorname{atan2}(y_2 - \\hat c_2, y_1 - \\hat c_1),\\; y_3,\\; y_4\\big)
                  \\qquad \\text{(Sec. 4.2.1, Sec. 4.3.1)}

with :math:`\\hat r, \\hat c` treated as CONSTANTS in :math:`dh_{PF}` (the decoupling matrix and
drift of (3.10) are those of the frozen circle, computed by
:func:`mmctl.outputs._circle_output`).  Then, in the linear laws (3.22):

* :math:`v_t = F_t (s, \\dot s)` with the MEASURED distance and rate (Sec. 4.2.1: "the true
  values of :math:`\\xi` are used"; Sec. 4.3.1: ":math:`s, \\dot s` are used"; ERRATA 14), so
  :math:`\\hat r` does not enter the distance channel at all;
* velocity tracking :math:`v_k = F_k(\\eta_2 - \\eta_2^{ref})`, Eq. (4.16), with
  :math:`\\eta_2^{ref}` = ``timing`` (constant, (3.33)) for the circle, and
  :math:`\\eta_2^{ref} = c_k\\hat\\kappa = c_k/\\hat r` for the convex curve, Eq. (4.26)
  (ERRATA 13; :math:`c_k` is the timing law's :math:`Qw`, as PF2's (3.39) scales it);
* :math:`v_\\zeta = F_\\zeta\\zeta` unchanged.

The controller is a :class:`~mmctl.control.pathfollowing.PathFollowingController` whose
output map is rebuilt from the current estimates at every evaluation (composition, no
copy of (3.10)).  Its own state is :math:`(w, z_{est})`: the exosystem and the estimator.
It declares ``needs_sensor = True``; :class:`mmctl.closedloop.ClosedLoop` then passes the
sensor reading to :meth:`evaluate`, :meth:`state_rate` and :meth:`tau`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mmctl import model
from mmctl.control.adaptive.estimators import algebraic_radius, circle_regressor, normalization, normalized_error
from mmctl.control.linear import Gains
from mmctl.control.protocol import SensedController
from mmctl.control.pathfollowing import ControlSignals, PathFollowingController
from mmctl.errors import MmctlInputError
from mmctl.outputs import OutputMap, PlanarOutput, _circle_output, _circle_output_single

__all__ = [
    "RADIUS_MODES",
    "EstimatedCircleOutput",
    "AdaptiveCircleController",
    "AdaptiveConvexController",
]

#: ``"estimated"``: :math:`\\hat r` is the law's; ``"algebraic"``: :math:`\\hat r = \\|p - \\hat c\\| - s` (variant (c)).
RADIUS_MODES = ("estimated", "algebraic")


@dataclass(frozen=True)
class EstimatedCircleOutput(OutputMap):
    """Circle output (3.25), (3.26) of the estimated circle, estimates frozen in the differential.

    The transversal value and rate are replaced by the measurement when given (ERRATA 14):
    ``value[..., 0] = s``, ``rate[..., 0] = sdot``; the Jacobian and curvature term stay
    those of the frozen circle :math:`(\\hat r, \\hat c)` (Sec. 4.2.1).

    Parameters
    ----------
    radius : float or ndarray, shape (...)
        :math:`\\hat r`.
    center : array_like, shape (..., 2)
        :math:`\\hat c`.
    measured_distance, measured_rate : ndarray, shape (...), optional
        :math:`s, \\dot s` from the sensors.
    true_distance, lam_star, sensor_margin, second_gap : ndarray, shape (...), optional
        From the simulator's true projection (metrics and domain checks only).
    reference_scale : float or ndarray
        1 (circle) or :math:`\\hat\\kappa = 1/\\hat r` (convex curve, Eq. (4.26)).
    """

    radius: Any
    center: Any
    measured_distance: Any = None
    measured_rate: Any = None
    true_distance: Any = None
    lam_star: Any = None
    sensor_margin: Any = None
    second_gap: Any = None
    reference_scale: Any = 1.0

    def _evaluate_single(self, p0, p1, pd0, pd1):
        """Scalar twin of :meth:`evaluate` (one state, plain floats; the PF1 fast kernel's interface)."""
        c = self.center
        out = _circle_output_single(p0, p1, pd0, pd1, self.radius, c[0], c[1])
        xi1, eta1, xi2, eta2 = out[:4]
        if self.measured_distance is not None:
            # ERRATA 14: measured distance and rate in v_t
            xi1, xi2 = self.measured_distance, self.measured_rate
        return (xi1, eta1, xi2, eta2) + out[4:] + (self.reference_scale,)

    def evaluate(self, p, pdot) -> PlanarOutput:
        """Output, rates and second-derivative data at ``p``, ``pdot`` (..., 2)."""
        center = np.asarray(self.center, dtype=float)
        radius = np.asarray(self.radius, dtype=float)
        value, rate, jac, curv, rho = _circle_output(p, pdot, radius, center)
        if self.measured_distance is not None:
            # Sec. 4.2.1 / 4.3.1: v_t uses the measured distance and rate (ERRATA 14)
            value = np.stack([np.broadcast_to(self.measured_distance, value.shape[:-1]), value[..., 1]], axis=-1)
            rate = np.stack([np.broadcast_to(self.measured_rate, rate.shape[:-1]), rate[..., 1]], axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            margin = rho / np.maximum(np.abs(radius), 1e-300)
        if self.sensor_margin is not None:
            margin = np.minimum(margin, self.sensor_margin)
        distance = value[..., 0] if self.true_distance is None else np.asarray(self.true_distance, dtype=float)
        lam = np.mod(value[..., 1], 2.0 * np.pi) if self.lam_star is None else np.asarray(self.lam_star, dtype=float)
        gap = np.where(rho > 0.0, np.inf, 0.0) if self.second_gap is None else np.asarray(self.second_gap, dtype=float)
        return PlanarOutput(
            value=value,
            rate=rate,
            jacobian=jac,
            curvature_term=curv,
            lam_star=lam * np.ones_like(rho),
            distance=distance * np.ones_like(rho),
            margin=margin,
            second_gap=gap * np.ones_like(rho),
            reference_scale=self.reference_scale,
        )


@dataclass(frozen=True)
class AdaptiveCircleController(SensedController):
    """Indirect adaptive path following of an unknown circle, Sec. 4.2 (Fig. 4.1).

    Parameters
    ----------
    estimator : GradientLaw | ProjectionLaw | LeastSquaresLaw
        The adaptive law (4.13) or a variant.
    gains : Gains
        :math:`F_t, F_k` (one entry, velocity tracking (4.16)), :math:`F_\\zeta`.
    timing : VelocityTiming
        :math:`\\eta_2^{ref} = Qw`, Eq. (3.33) (e.g. 0.5 rad/s in Sec. 4.2.2).
    params : RobotParams
        The controller's nominal robot model.
    radius : {"estimated", "algebraic"}
        Where :math:`\\hat r` comes from (see :data:`RADIUS_MODES`).

    Notes
    -----
    State :math:`(w, z_{est})`, names ``w1..wr`` then the estimator's (``r_hat, c1_hat,
    c2_hat[, P..]``; with ``radius = "algebraic"`` the law's radius is ``r_law`` and
    ``r_hat`` is an extra signal).  Extra signals (timeseries columns): ``eps_est``
    (Eq. (4.9)), ``mu``, ``phi1..phi3`` (Eq. (4.6)), ``m2`` (the normalization),
    ``s_meas``, ``sdot_meas`` (the sensor), ``kappa_hat``.
    """

    estimator: Any
    gains: Gains
    timing: Any
    params: model.RobotParams
    radius: str = "estimated"

    #: ClosedLoop passes the sensor reading (Assumption 4.1/4.2) to this controller.
    needs_sensor = True
    #: Eq. (4.16) with a constant reference (Sec. 4.2) or (4.26) (Sec. 4.3).
    reference_kind = "constant"
    name = "adaptive-circle"

    def __post_init__(self):
        if self.radius not in RADIUS_MODES:
            raise MmctlInputError("estimator.radius", f"unknown value {self.radius!r}; expected one of {', '.join(RADIUS_MODES)}")
        if not getattr(self.timing, "tracks_velocity", False):
            raise MmctlInputError("timing.kind", f"{self.name} uses velocity tracking (4.16); use timing.kind = \"velocity\"")
        # validates the gains/timing combination once, as PF1 does
        PathFollowingController(output_map=self.output_map, gains=self.gains, timing=self.timing, params=self.params)

    # -- state layout ---------------------------------------------------------------
    @property
    def n_timing(self) -> int:
        """Dimension of the exosystem state."""
        return self.timing.dim

    @property
    def n_states(self) -> int:
        """Exosystem + estimator states."""
        return self.timing.dim + self.estimator.n_states

    @property
    def state_names(self) -> tuple[str, ...]:
        """``w1..wr`` then the estimator's state names."""
        names = tuple(self.estimator.state_names)
        if self.radius == "algebraic":
            names = tuple("r_law" if n == "r_hat" else n for n in names)
        return tuple(f"w{i + 1}" for i in range(self.timing.dim)) + names

    @property
    def initial_state(self) -> np.ndarray:
        """:math:`(w(0), z_{est}(0))`."""
        return np.concatenate([self.timing.w0, self.estimator.initial_state])

    @property
    def output_map(self) -> EstimatedCircleOutput:
        """The output map of the INITIAL estimate (for reports; the live one is rebuilt per evaluation)."""
        om = self.estimator.omega0
        return EstimatedCircleOutput(radius=float(om[0]), center=tuple(om[1:3].tolist()))

    # -- estimates --------------------------------------------------------------------
    def _estimates(self, q, v, z, sensed):
        """Regressor, normalized error and the circle used by the controller."""
        nw = self.timing.dim
        ze = z[..., nw:]
        y = model.output(q, self.params)
        p = y[..., :2]
        pdot = model.end_effector_velocity(q, v, self.params)
        s, sdot = sensed.distance, sensed.rate
        # Eq. (4.6) / (4.22) with xi1 = s, xi2 = sdot
        mu, phi = circle_regressor(p, pdot, s, sdot)
        omega = self.estimator.omega(ze)
        # Eq. (4.9)
        eps = normalized_error(mu, phi, omega, self.estimator.beta)
        c_hat = omega[..., 1:3]
        if self.radius == "algebraic":
            # variant (c): Eq. (4.1) solved for r
            r_hat = algebraic_radius(p, c_hat, s)
        else:
            r_hat = omega[..., 0]
        return {"ze": ze, "p": p, "pdot": pdot, "s": s, "sdot": sdot, "mu": mu, "phi": phi, "eps": eps,
                "omega": omega, "r_hat": r_hat, "c_hat": c_hat}

    def _reference_scale(self, r_hat):
        return 1.0

    def _controller(self, est, sensed) -> PathFollowingController:
        # PF1 on the estimated circle, estimates frozen in dh_PF (Sec. 4.2.1)
        out = EstimatedCircleOutput(
            radius=est["r_hat"],
            center=est["c_hat"],
            measured_distance=est["s"],
            measured_rate=est["sdot"],
            true_distance=sensed.true_distance,
            lam_star=sensed.lam_star,
            sensor_margin=sensed.margin,
            second_gap=sensed.second_gap,
            reference_scale=self._reference_scale(est["r_hat"]),
        )
        return PathFollowingController(output_map=out, gains=self.gains, timing=self.timing, params=self.params)

    def _signals(self, q, v, z, sensed):
        est = self._estimates(q, v, z, sensed)
        w = z[..., : self.timing.dim]
        sig = self._controller(est, sensed).evaluate(q, v, w)
        return est, sig

    def _rate(self, z, est):
        w = z[..., : self.timing.dim]
        # Eq. (3.6a) and Eq. (4.13) (or the variant's law)
        return np.concatenate([self.timing.exosystem_rate(w), self.estimator.rate(est["ze"], est["mu"], est["phi"])], axis=-1)

    # -- the controller protocol ------------------------------------------------------
    def evaluate(self, q, v, z, sensed) -> ControlSignals:
        """All controller signals at states ``q`` (..., 5), ``v`` (..., 4), ``z`` (..., n_states).

        Parameters
        ----------
        sensed : SensorReading
            The sensors of Assumption 4.1/4.2 (:meth:`mmctl.sensors.PathSensor.measure`).
        """
        est, sig = self._signals(q, v, z, sensed)
        shape = sig.tau.shape[:-1]
        extra = {
            "eps_est": est["eps"],
            "mu": est["mu"],
            "phi1": est["phi"][..., 0],
            "phi2": est["phi"][..., 1],
            "phi3": est["phi"][..., 2],
            "m2": normalization(est["phi"], self.estimator.beta),
            "s_meas": np.broadcast_to(est["s"], shape),
            "sdot_meas": np.broadcast_to(est["sdot"], shape),
            "kappa_hat": 1.0 / est["r_hat"],
        }
        if self.radius == "algebraic":
            extra["r_hat"] = est["r_hat"]
        return dataclasses.replace(sig, extra=extra)

    def state_rate(self, q, v, z, sensed):
        """:math:`(\\dot w, \\dot z_{est})`: Eq. (3.6a) and the adaptive law."""
        return self._rate(z, self._estimates(q, v, z, sensed))

    def tau(self, q, v, z, sensed):
        """Auxiliary input :math:`\\tau`, Eq. (3.10) on the estimated circle."""
        return self._signals(q, v, z, sensed)[1].tau

    def tau_and_state_rate(self, q, v, z, sensed):
        """``(tau, state_rate)`` from one evaluation (what the closed-loop field needs).

        One state (``q`` of shape (5,), the integrators' case) goes through the scalar
        kernel of :meth:`PathFollowingController._tau_single` with the estimated circle's
        :meth:`EstimatedCircleOutput._evaluate_single` (same equations; checked in the tests).
        """
        if np.ndim(q) == 1:
            return self._tau_and_rate_single(q, v, z, sensed)
        est, sig = self._signals(q, v, z, sensed)
        return sig.tau, self._rate(z, est)

    def _tau_and_rate_single(self, q, v, z, sensed):
        l1, l2 = self.params.l1, self.params.l2
        th1, th2, xb, yb, thh = q.tolist()
        w1, w2, vb, wh = v.tolist()
        s1, c1 = math.sin(th1), math.cos(th1)
        s12, c12 = math.sin(th1 + th2), math.cos(th1 + th2)
        p0, p1 = xb + l1 * c1 + l2 * c12, yb + l1 * s1 + l2 * s12
        pd0 = (-l1 * s1 - l2 * s12) * w1 - l2 * s12 * w2 + math.cos(thh) * vb
        pd1 = (l1 * c1 + l2 * c12) * w1 + l2 * c12 * w2 + math.sin(thh) * vb
        s, sdot = float(sensed.distance), float(sensed.rate)
        nw = self.timing.dim
        ze = z[nw:]
        omega = self.estimator.omega(ze)
        r_law, ch0, ch1 = omega.tolist()
        if self.radius == "algebraic":
            r_hat = math.hypot(p0 - ch0, p1 - ch1) - s  # variant (c), Eq. (4.1) solved for r
        else:
            r_hat = r_law
        out = EstimatedCircleOutput(radius=r_hat, center=(ch0, ch1), measured_distance=s, measured_rate=sdot,
                                    reference_scale=self._reference_scale(r_hat))
        pf = PathFollowingController(output_map=out, gains=self.gains, timing=self.timing, params=self.params)
        tau = pf._tau_single(q.tolist(), v.tolist(), z[:nw].tolist())
        # Eq. (4.6)
        mu = p0 * pd0 + p1 * pd1 - s * sdot
        phi = np.array([sdot, pd0, pd1])
        rate = np.concatenate([self.timing.exosystem_rate(z[:nw]), self.estimator.rate(ze, mu, phi)])
        return np.asarray(tau), rate


@dataclass(frozen=True)
class AdaptiveConvexController(AdaptiveCircleController):
    """Indirect adaptive path following of an unknown strictly convex curve, Sec. 4.3 (Fig. 4.5).

    The controller of :class:`AdaptiveCircleController` on the estimated OSCULATING circle
    (4.25), with :math:`s, \\dot s` the signed distance to the curve and its rate (Assumption
    4.2, ERRATA 12) and the reference :math:`\\eta_2^{ref} = c_k\\hat\\kappa = c_k/\\hat r`,
    Eq. (4.26) (ERRATA 13), where :math:`c_k` is the timing law's :math:`Qw`.
    """

    reference_kind = "curvature"
    name = "adaptive-convex"

    def _reference_scale(self, r_hat):
        # Eq. (4.26): kappa_hat = 1 / r_hat (ERRATA 13)
        return 1.0 / r_hat
