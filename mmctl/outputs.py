"""Path-following outputs :math:`y_{PF}` and their derivatives (Eqs. (3.8), (3.29)-(3.31), (3.38)).

The path-following output replaces the end-effector position :math:`p = (y_1, y_2)` by
a transversal coordinate :math:`\\xi_1` (distance-like, zero on the path) and a
tangential coordinate :math:`\\eta_1` (where along the path), Eq. (3.8).  The arm
outputs :math:`y_3, y_4` pass through unchanged.

Every output map here returns, for a batch of positions :math:`p` and velocities
:math:`\\dot p`, a :class:`PlanarOutput` holding

* ``value`` :math:`(\\xi_1, \\eta_1)` and ``rate`` :math:`(\\xi_2, \\eta_2) = (\\dot\\xi_1, \\dot\\eta_1)`;
* ``jacobian`` :math:`J` and ``curvature_term`` :math:`c` such that the second derivative is
  :math:`(\\dot\\xi_2, \\dot\\eta_2) = J\\,\\ddot p + c(p, \\dot p)`.  :math:`J` forms the first two
  rows of the decoupling matrix of (3.10) (after multiplication by :math:`dh_q G`).

Three maps:

* :class:`CircleOutput` -- closed form for a circle, Eqs. (3.25), (3.26);
* :class:`CurveOutput` -- any smooth closed curve through the closest-point projection
  :math:`\\varpi` (3.7), with the EXACT derivative of :math:`\\varpi` (default) or the thesis's
  literal (3.30)/(3.31) (ERRATA 5);
* :class:`OsculatingOutput` -- PF2's circle through the osculating circle at the closest
  point, Eq. (3.38), with :math:`\\kappa` and :math:`\\varepsilon` frozen in the differential.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mmctl.errors import MmctlInputError

__all__ = [
    "OutputMap",
    "KnownPathOutput",
    "PlanarOutput",
    "CircleOutput",
    "CurveOutput",
    "OsculatingOutput",
    "CURVE_VARIANTS",
]

#: Variants of the tangential coordinate of :class:`CurveOutput`.
CURVE_VARIANTS = ("exact", "thesis-3.30")


class OutputMap(abc.ABC):
    """The output-map protocol: what (3.10) needs of a planar path-following output.

    A subclass must provide:

    1. ``evaluate(p, pdot) -> PlanarOutput``: batched over leading axes, ``p`` and ``pdot``
       of shape (..., 2); every field of :class:`PlanarOutput` of the batch shape (``value``,
       ``rate`` (..., 2), ``jacobian`` (..., 2, 2), ...).  Pure: no state, no side effects.
    2. ``_evaluate_single(p0, p1, pd0, pd1) -> tuple`` of 11 plain floats
       ``(xi1, eta1, xi2, eta2, J00, J01, J10, J11, c_xi, c_eta, reference_scale)``: the same
       numbers as :meth:`evaluate` at ONE point (the integrators' fast path; the tests check
       that both agree).
    3. ``exact_timing`` (class attribute or property, bool): whether :math:`\\eta_2` is the true
       :math:`\\dot\\lambda^*`, so that on the path :math:`\\lambda^*` advances at exactly the
       commanded rate (False for the literal (3.30), ERRATA 5, and for PF2's frozen circle).
    4. ``thesis_330`` (bool, default False): the literal (3.30)/(3.31) variant.
    """

    #: Point 3 of the contract.
    exact_timing: bool = False
    #: Point 4 of the contract.
    thesis_330: bool = False

    @abc.abstractmethod
    def evaluate(self, p, pdot) -> "PlanarOutput":
        """Point 1 of the contract."""

    @abc.abstractmethod
    def _evaluate_single(self, p0, p1, pd0, pd1) -> tuple:
        """Point 2 of the contract."""


class KnownPathOutput(OutputMap):
    """An output map of a KNOWN path (PF1, PF2): :class:`OutputMap` plus

    5. ``curve``: the :class:`mmctl.paths.ClosedCurve` it follows (a :class:`mmctl.paths.Circle`
       for the closed-form circle output);
    6. ``_domain_single(p0, p1) -> (margin, second_gap)``: the domain quantities of
       :class:`PlanarOutput` (``margin``, ``second_gap``) at one point, plain floats (the fast
       path of the simulator's domain events, :mod:`mmctl.simulate`).
    """

    #: Point 5 of the contract (a dataclass field or a property of the subclass).
    curve: Any

    @abc.abstractmethod
    def _domain_single(self, p0, p1) -> tuple:
        """Point 6 of the contract."""



def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _rot90(a):
    """:math:`R a` with :math:`R = [[0, -1], [1, 0]]` (counter-clockwise quarter turn)."""
    return np.stack([-a[..., 1], a[..., 0]], axis=-1)


def _scalar_d0123(curve, lam: float):
    """sigma and its first three derivatives at one parameter, as 8 floats (fast path)."""
    fast = getattr(curve, "_d0123", None)
    if fast is not None:
        return fast(lam)
    sig, d1, d2, d3 = curve.derivatives(np.float64(lam))
    return (*sig.tolist(), *d1.tolist(), *d2.tolist(), *d3.tolist())


def _scalar_implicit(curve, px: float, py: float):
    """``(s, s_x, s_y, s_xx, s_xy, s_yy)`` of a curve's implicit function at one point (fast path)."""
    fast = getattr(curve, "_implicit_single", None)
    if fast is not None:
        return fast(px, py)
    p = np.array((px, py))
    g = curve.implicit_gradient(p)
    H = curve.implicit_hessian(p)
    return (float(curve.implicit(p)), float(g[0]), float(g[1]), float(H[0, 0]), float(H[0, 1]), float(H[1, 1]))


@dataclass(frozen=True)
class PlanarOutput:
    """Planar part of the path-following output and what (3.10) needs of it.

    Attributes
    ----------
    value : ndarray, shape (..., 2)
        :math:`(\\xi_1, \\eta_1)`.
    rate : ndarray, shape (..., 2)
        :math:`(\\xi_2, \\eta_2)`.
    jacobian : ndarray, shape (..., 2, 2)
        Coefficient of :math:`\\ddot p` in :math:`(\\dot\\xi_2, \\dot\\eta_2)`.
    curvature_term : ndarray, shape (..., 2)
        The rest of :math:`(\\dot\\xi_2, \\dot\\eta_2)` (quadratic in :math:`\\dot p`).
    lam_star : ndarray, shape (...)
        Closest-point parameter :math:`\\lambda^* = \\varpi(p)` on the TARGET curve.
    distance : ndarray, shape (...)
        Signed Euclidean distance from :math:`p` to the target curve (positive outside).
    margin : ndarray, shape (...)
        Non-degeneracy of the projection, :math:`(\\|\\sigma'\\|^2 - \\langle\\sigma'', p-\\sigma\\rangle)/\\|\\sigma'\\|^2`;
        it vanishes at the centre of curvature, where :math:`\\varpi` stops being smooth.
    second_gap : ndarray, shape (...)
        How much farther the best competing local closest point is (inf when none):
        zero on the medial axis, where :math:`\\varpi` jumps.
    reference_scale : ndarray, shape (...)
        Factor applied to a velocity reference: 1, or :math:`\\kappa(\\lambda^*)` for PF2 (3.39).
    """

    value: np.ndarray
    rate: np.ndarray
    jacobian: np.ndarray
    curvature_term: np.ndarray
    lam_star: np.ndarray
    distance: np.ndarray
    margin: np.ndarray
    second_gap: np.ndarray
    reference_scale: Any = 1.0


def _circle_output(p, pdot, radius, center):
    """Closed-form circle output, Eqs. (3.25), (3.26).

    :math:`\\xi_1 = \\|p - c\\| - r`, :math:`\\eta_1 = \\operatorname{atan2}(p_2 - c_2, p_1 - c_1)`.
    With :math:`d = p - c`, :math:`\\rho = \\|d\\|`:

    .. math::
        \\dot\\xi_1 = \\frac{\\langle d, \\dot p\\rangle}{\\rho}, \\quad
        \\ddot\\xi_1 = \\frac{\\langle d, \\ddot p\\rangle}{\\rho} + \\frac{(d \\times \\dot p)^2}{\\rho^3}, \\quad
        \\dot\\eta_1 = \\frac{d \\times \\dot p}{\\rho^2}, \\quad
        \\ddot\\eta_1 = \\frac{d \\times \\ddot p}{\\rho^2} - \\frac{2 \\langle d, \\dot p\\rangle (d\\times\\dot p)}{\\rho^4}.

    ``radius`` and ``center`` may be batched (PF2 and the adaptive laws pass arrays);
    they are treated as constants in the differential.
    """
    d = p - center
    rho2 = _dot(d, d)
    rho = np.sqrt(rho2)
    cross = d[..., 0] * pdot[..., 1] - d[..., 1] * pdot[..., 0]
    radial = _dot(d, pdot)
    value = np.stack([rho - radius, np.arctan2(d[..., 1], d[..., 0])], axis=-1)
    rate = np.stack([radial / rho, cross / rho2], axis=-1)
    jac = np.stack([d / rho[..., None], _rot90(d) / rho2[..., None]], axis=-2)
    curv = np.stack([cross**2 / (rho2 * rho), -2.0 * radial * cross / (rho2 * rho2)], axis=-1)
    return value, rate, jac, curv, rho


def _circle_output_single(p0, p1, pd0, pd1, radius, c0, c1):
    """Scalar twin of :func:`_circle_output` (fast path; same equations (3.25), (3.26)).

    Returns ``(xi1, eta1, xi2, eta2, J00, J01, J10, J11, c_xi, c_eta)``.
    """
    d0, d1 = p0 - c0, p1 - c1
    rho2 = d0 * d0 + d1 * d1
    rho = math.sqrt(rho2)
    cross = d0 * pd1 - d1 * pd0
    radial = d0 * pd0 + d1 * pd1
    return (
        rho - radius, math.atan2(d1, d0), radial / rho, cross / rho2,
        d0 / rho, d1 / rho, -d1 / rho2, d0 / rho2,
        cross * cross / (rho2 * rho), -2.0 * radial * cross / (rho2 * rho2),
    )


@dataclass(frozen=True)
class CircleOutput(KnownPathOutput):
    """Path-following output of a circle in closed form, Eqs. (3.24)-(3.26).

    Parameters
    ----------
    radius : float
    center : array_like, shape (2,)
    """

    radius: float
    center: tuple = (0.0, 0.0)

    #: :math:`\eta_2 = \dot\lambda^*` in closed form (3.26).
    exact_timing = True

    @property
    def curve(self):
        """The circle as a :class:`mmctl.paths.Circle`."""
        from mmctl.paths import Circle

        return Circle(radius=self.radius, center=tuple(self.center))

    def _evaluate_single(self, p0, p1, pd0, pd1):
        """Fast path for one point: the tuple of :func:`_circle_output_single` and the reference scale 1."""
        return _circle_output_single(p0, p1, pd0, pd1, self.radius, self.center[0], self.center[1]) + (1.0,)

    def _domain_single(self, p0, p1):
        """``(margin, second_gap)`` at one point: rho / r and inf (0 at the centre)."""
        rho = math.hypot(p0 - self.center[0], p1 - self.center[1])
        return rho / self.radius, (math.inf if rho > 0.0 else 0.0)

    def evaluate(self, p, pdot) -> PlanarOutput:
        """Output, rates and second-derivative data at positions ``p`` (..., 2), velocities ``pdot``."""
        c = np.asarray(self.center, dtype=float)
        value, rate, jac, curv, rho = _circle_output(p, pdot, self.radius, c)
        lam = np.mod(value[..., 1], 2.0 * np.pi)
        return PlanarOutput(
            value=value,
            rate=rate,
            jacobian=jac,
            curvature_term=curv,
            lam_star=lam,
            distance=value[..., 0],
            margin=rho / self.radius,
            second_gap=np.where(rho > 0.0, np.inf, 0.0),
        )


class _ProjectedOutput(KnownPathOutput):
    """Shared by the outputs built on the closest-point projection of ``self.curve``."""

    def _domain_single(self, p0, p1):
        """``(margin, second_gap)`` of the projection onto the target curve at one point."""
        proj = self.curve.project(np.array((p0, p1)))
        return float(proj.margin), float(proj.second_gap)


@dataclass(frozen=True)
class CurveOutput(_ProjectedOutput):
    """Path-following output of a general closed curve through the projection (3.7).

    Parameters
    ----------
    curve : mmctl.paths.ClosedCurve
    variant : {"exact", "thesis-3.30"}
        How :math:`\\eta_2` is defined.

        ``"exact"`` (default): :math:`\\eta_1 = \\lambda^* = \\varpi(p)` and :math:`\\eta_2` is its true
        time derivative, by the implicit function theorem applied to
        :math:`g(\\lambda, p) = \\langle\\sigma'(\\lambda), p - \\sigma(\\lambda)\\rangle = 0`:

        .. math:: \\eta_2 = \\dot\\lambda^* = \\frac{\\langle\\sigma', \\dot p\\rangle}{D},
                  \\qquad D = \\|\\sigma'\\|^2 - \\langle\\sigma'', p - \\sigma\\rangle,

        and :math:`\\dot\\eta_2 = (\\dot N - \\eta_2 \\dot D)/D` with :math:`N = \\langle\\sigma', \\dot p\\rangle`,
        :math:`\\dot N = \\eta_2\\langle\\sigma'', \\dot p\\rangle + \\langle\\sigma', \\ddot p\\rangle`,
        :math:`\\dot D = 2\\eta_2\\langle\\sigma', \\sigma''\\rangle - \\eta_2\\langle\\sigma''', p-\\sigma\\rangle
        - \\langle\\sigma'', \\dot p - \\sigma'\\eta_2\\rangle`.  The tangential channel is then exactly
        the double integrator of (3.18c).

        ``"thesis-3.30"``: the literal Eqs. (3.30), (3.31): :math:`\\eta_2 = \\langle\\sigma'(\\lambda^*), \\dot p\\rangle`
        and :math:`\\dot\\eta_2 = \\langle\\sigma''(\\lambda^*)\\eta_2, \\dot p\\rangle + \\langle\\sigma', \\ddot p\\rangle`.
        This :math:`\\eta_2` is not :math:`d\\varpi/dt` (ERRATA 5; it is off by the factor :math:`D`), and
        (3.31) uses :math:`\\eta_2` in place of :math:`\\dot\\lambda^*`, so the tangential channel is NOT
        linearized.  It is offered because the thesis's Table 3.1 PF1 column was computed with it.
    level : {"implicit", "distance"}
        What :math:`\\xi_1` is: the curve's implicit function :math:`s` (Assumption 3.1; circle
        (3.25), ellipse (3.28)) or the signed Euclidean distance (every curve).  For the
        distance, :math:`\\nabla d = \\nu(\\lambda^*)` (outward unit normal) and
        :math:`\\ddot d = \\langle\\nu, \\ddot p\\rangle + \\dot\\lambda^*\\langle\\nu'(\\lambda^*), \\dot p\\rangle`.
    """

    curve: Any
    variant: str = "exact"
    level: str = "implicit"

    @property
    def exact_timing(self) -> bool:
        """True for ``variant = "exact"`` (see :class:`OutputMap`, point 3)."""
        return self.variant == "exact"

    @property
    def thesis_330(self) -> bool:
        """True for ``variant = "thesis-3.30"``."""
        return self.variant == "thesis-3.30"

    def __post_init__(self):
        if self.variant not in CURVE_VARIANTS:
            raise MmctlInputError("controller.variant", f"unknown variant {self.variant!r}; expected one of {', '.join(CURVE_VARIANTS)}")
        if self.level not in ("implicit", "distance"):
            raise MmctlInputError("controller.level", f"unknown level {self.level!r}; expected 'implicit' or 'distance'")
        if self.level == "implicit" and not getattr(self.curve, "has_implicit", False):
            raise MmctlInputError(
                "controller.level",
                f"a {type(self.curve).__name__} has no implicit function s (Assumption 3.1); use level = \"distance\"",
            )

    def _evaluate_single(self, p0, p1, pd0, pd1):
        """Fast path for one point: plain-float twin of :meth:`evaluate` (same equations)."""
        lam = float(self.curve.project(np.array((p0, p1))).lam)
        sx, sy, ax, ay, bx, by, cx, cy = _scalar_d0123(self.curve, lam)
        ex, ey = p0 - sx, p1 - sy
        speed2 = ax * ax + ay * ay
        denom = speed2 - (bx * ex + by * ey)
        a_pd = ax * pd0 + ay * pd1
        b_pd = bx * pd0 + by * pd1
        lam_dot = a_pd / denom
        if self.variant == "exact":
            denom_dot = 2.0 * lam_dot * (ax * bx + ay * by) - lam_dot * (cx * ex + cy * ey) - (
                bx * (pd0 - ax * lam_dot) + by * (pd1 - ay * lam_dot)
            )
            eta2 = lam_dot
            J10, J11 = ax / denom, ay / denom
            c_eta = (lam_dot * b_pd - lam_dot * denom_dot) / denom
        else:
            eta2 = a_pd
            J10, J11 = ax, ay
            c_eta = eta2 * b_pd
        if self.level == "implicit":
            xi1, gx, gy, hxx, hxy, hyy = _scalar_implicit(self.curve, p0, p1)
            J00, J01 = gx, gy
            c_xi = hxx * pd0 * pd0 + 2.0 * hxy * pd0 * pd1 + hyy * pd1 * pd1
        else:
            speed = math.sqrt(speed2)
            orient = float(self.curve.orientation)
            tx, ty = ax / speed, ay / speed
            # nu = -orient * R t with R = [[0, -1], [1, 0]]
            J00, J01 = orient * ty, -orient * tx
            k = (ax * bx + ay * by) / (speed2 * speed)
            dtx, dty = bx / speed - ax * k, by / speed - ay * k
            xi1 = ex * J00 + ey * J01
            c_xi = lam_dot * (orient * dty * pd0 - orient * dtx * pd1)
        xi2 = J00 * pd0 + J01 * pd1
        return (xi1, lam, xi2, eta2, J00, J01, J10, J11, c_xi, c_eta, 1.0)

    def evaluate(self, p, pdot, lam0=None) -> PlanarOutput:
        """Output, rates and second-derivative data at positions ``p`` (..., 2), velocities ``pdot``."""
        proj = self.curve.project(p, lam0=lam0)
        lam = proj.lam
        sig, d1, d2, d3 = self.curve.derivatives(lam)
        e = p - sig
        speed2 = _dot(d1, d1)
        denom = speed2 - _dot(d2, e)
        # Eq. (3.7) differentiated: exact d(lambda*)/dt (ERRATA 5)
        lam_dot = _dot(d1, pdot) / denom
        if self.variant == "exact":
            d2_pdot = _dot(d2, pdot)
            denom_dot = 2.0 * lam_dot * _dot(d1, d2) - lam_dot * _dot(d3, e) - _dot(d2, pdot - d1 * lam_dot[..., None])
            eta2 = lam_dot
            eta_row = d1 / denom[..., None]
            eta_curv = (lam_dot * d2_pdot - lam_dot * denom_dot) / denom
        else:
            # Eqs. (3.30), (3.31), literally
            eta2 = _dot(d1, pdot)
            eta_row = d1
            eta_curv = eta2 * _dot(d2, pdot)

        # outward unit normal nu and d nu / d lambda
        speed = np.sqrt(speed2)
        orient = float(self.curve.orientation)
        tangent = d1 / speed[..., None]
        nu = -orient * _rot90(tangent)
        dtangent = d2 / speed[..., None] - d1 * (_dot(d1, d2) / (speed2 * speed))[..., None]
        dnu = -orient * _rot90(dtangent)
        distance = _dot(e, nu)
        if self.level == "implicit":
            xi1 = self.curve.implicit(p)
            grad = self.curve.implicit_gradient(p)
            hess = self.curve.implicit_hessian(p)
            xi_row = grad
            xi_curv = np.einsum("...i,...ij,...j->...", pdot, hess, pdot)
        else:
            xi1 = distance
            xi_row = nu
            xi_curv = lam_dot * _dot(dnu, pdot)
        xi2 = _dot(xi_row, pdot)
        return PlanarOutput(
            value=np.stack([xi1, lam], axis=-1),
            rate=np.stack([xi2, eta2], axis=-1),
            jacobian=np.stack([xi_row, eta_row], axis=-2),
            curvature_term=np.stack([xi_curv, eta_curv], axis=-1),
            lam_star=lam,
            distance=distance,
            margin=denom / speed2,
            second_gap=np.asarray(proj.second_gap, dtype=float),
        )


@dataclass(frozen=True)
class OsculatingOutput(_ProjectedOutput):
    """PF2: the circle output of the osculating circle at the closest point, Eq. (3.38).

    At :math:`\\lambda^* = \\varpi(p)` take :math:`r = 1/|\\kappa(\\lambda^*)|` and
    :math:`c = \\varepsilon(\\lambda^*)` (3.34)-(3.37) and apply the circle output
    (3.25), (3.26) with :math:`\\kappa, \\varepsilon` treated as CONSTANTS in the differential
    (Sec. 3.4): the decoupling matrix and drift are those of the frozen circle.
    The velocity reference is scaled by :math:`\\kappa(\\lambda^*)`, Eq. (3.39), so that
    ``eta2_ref = 1`` asks for unit speed.

    Parameters
    ----------
    curve : mmctl.paths.ClosedCurve
        Must be strictly convex (checked).
    """

    curve: Any

    def __post_init__(self):
        self.curve.require_strictly_convex("path")

    def _evaluate_single(self, p0, p1, pd0, pd1):
        """Fast path for one point: plain-float twin of :meth:`evaluate` (same equations)."""
        lam = float(self.curve.project(np.array((p0, p1))).lam)
        sx, sy, ax, ay, bx, by, _, _ = _scalar_d0123(self.curve, lam)
        speed2 = ax * ax + ay * ay
        speed = math.sqrt(speed2)
        # Eq. (3.34) with ERRATA 6, Eq. (3.35) with ERRATA 7
        kappa = (ax * by - ay * bx) / (speed2 * speed)
        cx = sx - ay / (kappa * speed)
        cy = sy + ax / (kappa * speed)
        return _circle_output_single(p0, p1, pd0, pd1, 1.0 / abs(kappa), cx, cy) + (kappa,)

    def evaluate(self, p, pdot, lam0=None) -> PlanarOutput:
        """Output, rates and second-derivative data at positions ``p`` (..., 2), velocities ``pdot``."""
        proj = self.curve.project(p, lam0=lam0)
        lam = proj.lam
        kappa = self.curve.curvature(lam)
        center = self.curve.curvature_center(lam)
        radius = 1.0 / np.abs(kappa)
        value, rate, jac, curv, rho = _circle_output(p, pdot, radius, center)
        return PlanarOutput(
            value=value,
            rate=rate,
            jacobian=jac,
            curvature_term=curv,
            lam_star=lam,
            distance=np.asarray(proj.distance, dtype=float),
            margin=np.asarray(proj.margin, dtype=float),
            second_gap=np.asarray(proj.second_gap, dtype=float),
            reference_scale=kappa,
        )
