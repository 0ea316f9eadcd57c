"""The ellipse, Eq. (3.27), with its implicit function (3.28); numeric projection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from mmctl.paths._support import _finite, _point2, _positive
from mmctl.paths.base import ClosedCurve

__all__ = ["Ellipse"]


@dataclass(frozen=True)
class Ellipse(ClosedCurve):
    """Ellipse :math:`\\sigma(\\lambda) = c + R(\\phi)(a\\cos\\lambda, b\\sin\\lambda)`, Eq. (3.27).

    Parameters
    ----------
    a, b : float
        Semi-axes, :math:`a, b > 0` (``a`` along the rotated x axis).
    center : array_like, shape (2,)
        :math:`c`.
    angle : float
        Rotation :math:`\\phi` of the ``a`` axis from the x axis [rad] (0 in the thesis).

    Notes
    -----
    Counter-clockwise.  Implicit function in the rotated frame
    :math:`(x', y') = R(\\phi)^\\top (y - c)`: :math:`s = x'^2/a^2 + y'^2/b^2 - 1`, Eq. (3.28)
    (not a distance; ERRATA 12).  The projection is numeric (no closed form, Sec. 3.3.2).
    """

    a: float
    b: float
    center: tuple[float, float] = (0.0, 0.0)
    angle: float = 0.0
    _c: np.ndarray = field(init=False, repr=False, compare=False)
    _A: np.ndarray = field(init=False, repr=False, compare=False)
    _Rm: np.ndarray = field(init=False, repr=False, compare=False)
    _Af: tuple = field(init=False, repr=False, compare=False)
    _cf: tuple = field(init=False, repr=False, compare=False)

    _FIELD: ClassVar[str] = "path"

    def __post_init__(self):
        object.__setattr__(self, "a", _positive(self.a, "path.a"))
        object.__setattr__(self, "b", _positive(self.b, "path.b"))
        object.__setattr__(self, "center", _point2(self.center, "path.center"))
        object.__setattr__(self, "angle", _finite(self.angle, "path.angle"))
        co, si = math.cos(self.angle), math.sin(self.angle)
        Rm = np.array([[co, -si], [si, co]])
        object.__setattr__(self, "_c", np.array(self.center))
        object.__setattr__(self, "_Rm", Rm)
        # sigma = c + A (cos, sin) with A = R(phi) diag(a, b); stored transposed for (..., 2) @ A^T.
        object.__setattr__(self, "_A", (Rm @ np.diag([self.a, self.b])).T.copy())
        object.__setattr__(self, "_Af", tuple(self._A.ravel().tolist()))
        object.__setattr__(self, "_cf", self.center)
        self._setup()

    def _default_grid_size(self) -> int:
        ratio = max(self.a, self.b) / min(self.a, self.b)
        return 64 if ratio <= 4.0 else int(min(1024, 16 * math.ceil(ratio)))

    def _check_size(self) -> int:
        return max(2048, 4 * self._default_grid_size())

    def _derivs(self, lam, order):
        c, s = np.cos(lam), np.sin(lam)
        A = self._A
        # Eq. (3.27) and its derivatives.
        u = np.stack((c, s), axis=-1) @ A
        out = [u + self._c]
        if order >= 1:
            v = np.stack((-s, c), axis=-1) @ A
            out.append(v)
        if order >= 2:
            out.append(-u)
        if order >= 3:
            out.append(-v)
        return tuple(out)

    def _d012(self, lam):
        c, s = math.cos(lam), math.sin(lam)
        a00, a01, a10, a11 = self._Af
        ux, uy = c * a00 + s * a10, c * a01 + s * a11
        return (ux + self._cf[0], uy + self._cf[1], c * a10 - s * a00, c * a11 - s * a01, -ux, -uy)

    @property
    def has_implicit(self) -> bool:
        return True

    def _local(self, p):
        return (np.asarray(p, dtype=float) - self._c) @ self._Rm  # R^T (p - c), batch-first

    def implicit(self, p):
        """:math:`s(p) = x'^2/a^2 + y'^2/b^2 - 1`, shape ``(...)``, Eq. (3.28)."""
        q = self._local(p)
        return (q[..., 0] / self.a) ** 2 + (q[..., 1] / self.b) ** 2 - 1.0

    def implicit_gradient(self, p):
        """:math:`\\nabla s = R\\,(2x'/a^2, 2y'/b^2)`, shape ``(..., 2)``."""
        q = self._local(p)
        gl = np.stack((2.0 * q[..., 0] / self.a**2, 2.0 * q[..., 1] / self.b**2), axis=-1)
        return gl @ self._Rm.T

    def implicit_hessian(self, p):
        """:math:`\\nabla^2 s = R\\,\\mathrm{diag}(2/a^2, 2/b^2) R^\\top` (constant), shape ``(..., 2, 2)``."""
        H = self._Rm @ np.diag([2.0 / self.a**2, 2.0 / self.b**2]) @ self._Rm.T
        batch = np.shape(p)[:-1]
        return np.broadcast_to(H, batch + (2, 2)).copy()

    # -- scalar kernels for the closed-loop fast path (mmctl.outputs)
    def _d0123(self, lam):
        """sigma and its first three derivatives at one parameter, as 8 floats (sigma3 = -sigma1)."""
        x, y, x1, y1, x2, y2 = self._d012(lam)
        return (x, y, x1, y1, x2, y2, -x1, -y1)

    def _implicit_single(self, px, py):
        """``(s, s_x, s_y, s_xx, s_xy, s_yy)`` at one point, Eq. (3.28)."""
        co, si = math.cos(self.angle), math.sin(self.angle)
        dx, dy = px - self.center[0], py - self.center[1]
        u, w = co * dx + si * dy, -si * dx + co * dy  # R^T (p - c)
        ia, ib = 1.0 / (self.a * self.a), 1.0 / (self.b * self.b)
        gu, gw = 2.0 * u * ia, 2.0 * w * ib
        hxx = 2.0 * (co * co * ia + si * si * ib)
        hxy = 2.0 * co * si * (ia - ib)
        hyy = 2.0 * (si * si * ia + co * co * ib)
        return (u * u * ia + w * w * ib - 1.0, co * gu - si * gw, si * gu + co * gw, hxx, hxy, hyy)
