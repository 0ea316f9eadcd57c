"""A closed curve given by a trigonometric polynomial (a scenario's "analytic" path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from mmctl.errors import MmctlInputError
from mmctl.paths._support import TWO_PI
from mmctl.paths.base import ClosedCurve

__all__ = ["FourierCurve"]


@dataclass(frozen=True)
class FourierCurve(ClosedCurve):
    """Trigonometric-polynomial curve (the analytic :math:`\\sigma(\\lambda)` of a scenario).

    .. math::
        \\sigma_1 = \\sum_{k=0}^N x^c_k \\cos k\\lambda + x^s_k \\sin k\\lambda, \\qquad
        \\sigma_2 = \\sum_{k=0}^N y^c_k \\cos k\\lambda + y^s_k \\sin k\\lambda.

    Parameters
    ----------
    x_cos, x_sin, y_cos, y_sin : array_like, shape (N + 1,)
        Coefficients for :math:`k = 0, \\dots, N` (shorter lists are padded with zeros).
        ``x_sin[0]`` and ``y_sin[0]`` multiply :math:`\\sin 0 = 0` and must be 0.

    Notes
    -----
    Derivatives are exact.  The circle (3.24) is ``x_cos = [c1, r]``, ``x_sin = [0, 0]``,
    ``y_cos = [c2, 0]``, ``y_sin = [0, r]``; the ellipse (3.27) the same with ``a`` and ``b``.
    """

    x_cos: tuple
    x_sin: tuple
    y_cos: tuple
    y_sin: tuple
    _Cc: np.ndarray = field(init=False, repr=False, compare=False)
    _Cs: np.ndarray = field(init=False, repr=False, compare=False)
    _k: np.ndarray = field(init=False, repr=False, compare=False)
    _W: np.ndarray = field(init=False, repr=False, compare=False)
    _terms: tuple = field(init=False, repr=False, compare=False)

    _FIELD: ClassVar[str] = "path"

    def __post_init__(self):
        names = ("x_cos", "x_sin", "y_cos", "y_sin")
        arrs = []
        for name in names:
            raw = getattr(self, name)
            try:
                arr = np.asarray(raw, dtype=float)
            except (TypeError, ValueError):
                raise MmctlInputError(f"path.{name}", f"must be a list of numbers, got {raw!r}") from None
            if arr.ndim != 1 or arr.size == 0:
                raise MmctlInputError(f"path.{name}", f"must be a non-empty list of numbers, got {raw!r}")
            if not np.all(np.isfinite(arr)):
                raise MmctlInputError(f"path.{name}", "coefficients must be finite")
            arrs.append(arr)
        for name, arr in zip(names, arrs):
            if name.endswith("_sin") and arr[0] != 0.0:
                raise MmctlInputError(
                    f"path.{name}",
                    f"{name}[0] multiplies sin(0·λ) = 0 and must be 0, got {float(arr[0])!r} "
                    f"(the entries are k = 0, 1, ..., N)",
                )
        n = max(a.size for a in arrs)
        if n < 2:
            raise MmctlInputError("path.x_cos", "need at least the k = 1 harmonic (lists of length >= 2)")
        xc, xs, yc, ys = (np.pad(a, (0, n - a.size)) for a in arrs)
        for name, arr in zip(names, (xc, xs, yc, ys)):
            object.__setattr__(self, name, tuple(arr.tolist()))
        k = np.arange(n, dtype=float)
        # d/dlam (A cos k lam + B sin k lam) = (k B) cos k lam + (-k A) sin k lam.
        Cc = [np.stack((xc, yc), axis=-1)]
        Cs = [np.stack((xs, ys), axis=-1)]
        for _ in range(3):
            Cc.append(k[:, None] * Cs[-1])
            Cs.append(-k[:, None] * Cc[-2])
        object.__setattr__(self, "_Cc", np.stack(Cc))
        object.__setattr__(self, "_Cs", np.stack(Cs))
        object.__setattr__(self, "_k", k)
        Cc, Cs = self._Cc, self._Cs
        W = np.vstack((np.hstack((Cc[0], Cc[1], Cc[2])), np.hstack((Cs[0], Cs[1], Cs[2]))))
        object.__setattr__(self, "_W", W)  # (2 (N + 1), 6): [cos k lam, sin k lam] -> (sigma, sigma', sigma'')
        object.__setattr__(self, "_terms", tuple(zip(k.tolist(), xc.tolist(), xs.tolist(), yc.tolist(), ys.tolist())))
        self._setup()

    @property
    def order(self) -> int:
        """Highest harmonic :math:`N`."""
        return self._k.size - 1

    def _default_grid_size(self) -> int:
        return max(64, 16 * self.order)

    def _check_size(self) -> int:
        return max(2048, 64 * self.order)

    def _panels(self) -> np.ndarray:
        return np.linspace(0.0, TWO_PI, max(129, 8 * self.order + 1))

    def _d012(self, lam):
        if self._k.size > 17:
            kl = lam * self._k
            return tuple((np.concatenate((np.cos(kl), np.sin(kl))) @ self._W).tolist())
        # Few harmonics: Python floats, e^{ik lam} = (e^{i lam})^k.
        z = complex(math.cos(lam), math.sin(lam))
        zk = 1.0 + 0.0j
        x = y = x1 = y1 = x2 = y2 = 0.0
        for k, xc, xs, yc, ys in self._terms:
            c, s = zk.real, zk.imag
            x += xc * c + xs * s
            y += yc * c + ys * s
            x1 += k * (xs * c - xc * s)
            y1 += k * (ys * c - yc * s)
            x2 -= k * k * (xc * c + xs * s)
            y2 -= k * k * (yc * c + ys * s)
            zk *= z
        return (x, y, x1, y1, x2, y2)

    def _derivs(self, lam, order):
        kl = lam[..., None] * self._k
        c, s = np.cos(kl), np.sin(kl)
        return tuple(c @ self._Cc[m] + s @ self._Cs[m] for m in range(order + 1))
