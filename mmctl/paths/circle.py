"""The circle, Eq. (3.24), with its implicit function (3.25) and closed-form projection (3.26).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from mmctl.errors import MmctlInputError
from mmctl.paths._support import TWO_PI, _point2, _positive, wrap_to_period
from mmctl.paths.base import ClosedCurve
from mmctl.paths.projection import _GAP_RTOL, Projection

__all__ = ["Circle"]


@dataclass(frozen=True)
class Circle(ClosedCurve):
    """Circle :math:`\\sigma(\\lambda) = r(\\cos\\lambda, \\sin\\lambda) + c`, Eq. (3.24), counter-clockwise.

    Parameters
    ----------
    radius : float
        :math:`r > 0`.
    center : array_like, shape (2,)
        :math:`c`.

    Notes
    -----
    Implicit function :math:`s(y) = \\|y - c\\| - r`, Eq. (3.25) (the printed "= r" is "- r"),
    smooth on :math:`U = \\mathbb{R}^2 \\setminus \\{c\\}`.  Closed-form projection
    :math:`\\varpi(y) = \\operatorname{atan2}(y_2 - c_2, y_1 - c_1)`, Eq. (3.26), wrapped to
    :math:`[0, 2\\pi)`.
    """

    radius: float
    center: tuple[float, float] = (0.0, 0.0)
    _c: np.ndarray = field(init=False, repr=False, compare=False)

    _FIELD: ClassVar[str] = "path.radius"

    def __post_init__(self):
        object.__setattr__(self, "radius", _positive(self.radius, "path.radius"))
        object.__setattr__(self, "center", _point2(self.center, "path.center"))
        object.__setattr__(self, "_c", np.array(self.center))
        self._setup()

    def _derivs(self, lam, order):
        c, s = np.cos(lam), np.sin(lam)
        r = self.radius
        # Eq. (3.24) and its derivatives.
        u = np.stack((c, s), axis=-1)
        out = [r * u + self._c]
        if order >= 1:
            out.append(r * np.stack((-s, c), axis=-1))
        if order >= 2:
            out.append(-r * u)
        if order >= 3:
            out.append(r * np.stack((s, -c), axis=-1))
        return tuple(out)

    def _d012(self, lam):
        c, s = math.cos(lam), math.sin(lam)
        r = self.radius
        return (r * c + self.center[0], r * s + self.center[1], -r * s, r * c, -r * c, -r * s)

    def _d0123(self, lam):
        """sigma and its first three derivatives at one parameter, as 8 floats."""
        x, y, x1, y1, x2, y2 = self._d012(lam)
        return (x, y, x1, y1, x2, y2, -x1, -y1)

    def _implicit_single(self, px, py):
        """``(s, s_x, s_y, s_xx, s_xy, s_yy)`` at one point, Eq. (3.25)."""
        dx, dy = px - self.center[0], py - self.center[1]
        rho = math.hypot(dx, dy)
        nx, ny = dx / rho, dy / rho
        return (rho - self.radius, nx, ny, (1.0 - nx * nx) / rho, -nx * ny / rho, (1.0 - ny * ny) / rho)

    @property
    def has_implicit(self) -> bool:
        return True

    def implicit(self, p):
        """:math:`s(p) = \\|p - c\\| - r`, shape ``(...)``, Eq. (3.25)."""
        d = np.asarray(p, dtype=float) - self._c
        return np.hypot(d[..., 0], d[..., 1]) - self.radius

    def implicit_gradient(self, p):
        """:math:`\\nabla s = (p - c)/\\|p - c\\|`, shape ``(..., 2)`` (undefined at :math:`c`)."""
        d = np.asarray(p, dtype=float) - self._c
        with np.errstate(divide="ignore", invalid="ignore"):
            return d / np.hypot(d[..., 0], d[..., 1])[..., None]

    def implicit_hessian(self, p):
        """:math:`\\nabla^2 s = (I - u u^\\top)/\\|p - c\\|`, :math:`u = \\nabla s`, shape ``(..., 2, 2)``."""
        d = np.asarray(p, dtype=float) - self._c
        rho = np.hypot(d[..., 0], d[..., 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            u = d / rho[..., None]
            return (np.eye(2) - u[..., :, None] * u[..., None, :]) / rho[..., None, None]

    def project(self, p, lam0=None, *, gap_tol: float | None = None) -> Projection:
        """Closed-form projection, Eq. (3.26); see :meth:`ClosedCurve.project`.

        Notes
        -----
        ``lam0`` is accepted for interface compatibility and ignored (the closed form is
        exact).  Within ``gap_tol`` (default ``1e-9 r``) of the centre every point of the
        circle is (nearly) as close: there ``unique`` is False and ``second_gap`` is 0;
        elsewhere the closest point is unique and has no competing local minimiser
        (``second_gap = inf``).  ``margin`` is :math:`\\rho / r`, :math:`\\rho = \\|p - c\\|`.
        """
        P = np.asarray(p, dtype=float)
        tol = _GAP_RTOL * self.radius if gap_tol is None else float(gap_tol)
        if P.shape == (2,) and (lam0 is None or np.ndim(lam0) == 0):
            px, py = P.tolist()
            if not (math.isfinite(px) and math.isfinite(py)):
                raise MmctlInputError("p", "points must be finite")
            dx, dy = px - self.center[0], py - self.center[1]
            rho = math.hypot(dx, dy)
            lam = math.atan2(dy, dx) % TWO_PI  # Eq. (3.26)
            if lam >= TWO_PI:
                lam = 0.0
            unique = rho > tol
            r = self.radius
            return Projection(
                lam=np.float64(lam),
                point=np.array((r * math.cos(lam) + self.center[0], r * math.sin(lam) + self.center[1])),
                distance=np.float64(rho - r),
                unique=np.bool_(unique),
                second_gap=np.float64(math.inf if unique else 0.0),
                margin=np.float64(rho / r),
            )
        if P.ndim == 0 or P.shape[-1] != 2:
            raise MmctlInputError("p", f"points must have shape (..., 2), got shape {P.shape}")
        if not np.all(np.isfinite(P)):
            raise MmctlInputError("p", "points must be finite")
        if lam0 is not None:
            try:
                batch = np.broadcast_shapes(P.shape[:-1], np.shape(lam0))
            except ValueError:
                raise MmctlInputError(
                    "lam0", f"shape {np.shape(lam0)} does not broadcast with the batch shape {P.shape[:-1]} of p"
                ) from None
            P = np.broadcast_to(P, batch + (2,))
        d = P - self._c
        rho = np.hypot(d[..., 0], d[..., 1])
        # Eq. (3.26), wrapped to [0, 2 pi).
        lam = wrap_to_period(np.arctan2(d[..., 1], d[..., 0]))
        point = self.radius * np.stack((np.cos(lam), np.sin(lam)), axis=-1) + self._c
        unique = rho > tol
        return Projection(
            lam=lam,
            point=point,
            distance=rho - self.radius,
            unique=unique,
            second_gap=np.where(unique, np.inf, 0.0),
            margin=rho / self.radius,
        )
