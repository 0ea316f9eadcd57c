"""A closed curve given by Python callables (notebooks), checked by finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

from mmctl.errors import MmctlInputError
from mmctl.paths._support import TWO_PI, _fmt_point
from mmctl.paths.base import ClosedCurve

__all__ = ["ParametricCurve"]


@dataclass(frozen=True)
class ParametricCurve(ClosedCurve):
    """Curve from Python callables :math:`\\sigma, \\sigma', \\sigma'', \\sigma'''` (notebook use).

    Parameters
    ----------
    sigma, dsigma, d2sigma, d3sigma : callable
        Each maps ``lam`` of shape ``(...)`` to an array of shape ``(..., 2)``, e.g.
        ``lambda l: np.stack([np.cos(l), np.sin(l)], axis=-1)``; defined for all real
        ``lam`` with period :math:`2\\pi`.

    Notes
    -----
    Checked at construction: output shape, closure (:math:`\\sigma, \\sigma', \\sigma''` equal at 0
    and :math:`2\\pi`, relative tolerance ``1e-9``), and each derivative against the
    central finite difference of the previous one at 16 points (step ``1e-5``, relative
    tolerance ``1e-5``), then regularity and simplicity like every curve.
    """

    sigma_fn: Callable
    dsigma: Callable
    d2sigma: Callable
    d3sigma: Callable

    _FIELD: ClassVar[str] = "path.sigma"

    def __init__(self, sigma, dsigma, d2sigma, d3sigma, *, grid_size=None):
        object.__setattr__(self, "sigma_fn", sigma)
        object.__setattr__(self, "dsigma", dsigma)
        object.__setattr__(self, "d2sigma", d2sigma)
        object.__setattr__(self, "d3sigma", d3sigma)
        object.__setattr__(self, "grid_size", grid_size)
        self.__post_init__()

    def _fns(self):
        return (
            ("sigma", self.sigma_fn),
            ("dsigma", self.dsigma),
            ("d2sigma", self.d2sigma),
            ("d3sigma", self.d3sigma),
        )

    def __post_init__(self):
        lam = np.linspace(0.0, TWO_PI, 17)[:-1] + 0.1234
        vals = []
        for name, fn in self._fns():
            if not callable(fn):
                raise MmctlInputError(f"path.{name}", f"must be a callable λ -> (..., 2) array, got {fn!r}")
            try:
                v = np.asarray(fn(lam), dtype=float)
            except Exception as exc:  # the user's code: report, do not crash
                raise MmctlInputError(f"path.{name}", f"calling it on λ of shape (16,) failed: {exc}") from None
            if v.shape != (16, 2):
                raise MmctlInputError(
                    f"path.{name}",
                    f"must map λ of shape (n,) to shape (n, 2), got {v.shape} for n = 16 "
                    "(use np.stack([x, y], axis=-1))",
                )
            if not np.all(np.isfinite(v)):
                raise MmctlInputError(f"path.{name}", "returned non-finite values")
            vals.append(v)
        scale = float(np.max(np.abs(vals[0] - vals[0].mean(axis=0)))) + 1e-300
        # Closure: sigma^(k)(0) = sigma^(k)(2 pi), k = 0, 1, 2.
        ends = np.array([0.0, TWO_PI])
        for k, (name, fn) in enumerate(self._fns()[:3]):
            e = np.asarray(fn(ends), dtype=float)
            ref = max(float(np.max(np.abs(vals[k]))), scale)
            if np.max(np.abs(e[1] - e[0])) > 1e-9 * ref:
                what = ("σ(0) ≠ σ(2π)", "σ′(0) ≠ σ′(2π)", "σ″(0) ≠ σ″(2π)")[k]
                raise MmctlInputError(
                    f"path.{name}",
                    f"the curve is not closed: {what} ({_fmt_point(e[0])} vs {_fmt_point(e[1])}); "
                    "σ must have period 2π",
                )
        # Each derivative against the central difference of the previous one.
        step = 1e-5
        for k in range(1, 4):
            name, fn = self._fns()[k]
            prev = self._fns()[k - 1][1]
            fd = (np.asarray(prev(lam + step), float) - np.asarray(prev(lam - step), float)) / (2 * step)
            err = np.hypot(*(fd - vals[k]).T)
            ref = 1.0 * float(np.max(np.hypot(*fd.T))) + 1e-3 * scale
            j = int(np.argmax(err))
            if err[j] > 1e-5 * ref:
                raise MmctlInputError(
                    f"path.{name}",
                    f"does not match the central finite difference of {self._fns()[k - 1][0]} "
                    f"(error {err[j]:.3g} at λ = {lam[j]:.3g}, value {_fmt_point(vals[k][j])}, "
                    f"finite difference {_fmt_point(fd[j])}); check the derivative",
                )
        self._setup()

    def _default_grid_size(self) -> int:
        return 128

    def _check_size(self) -> int:
        return 4096

    def _derivs(self, lam, order):
        fns = (self.sigma_fn, self.dsigma, self.d2sigma, self.d3sigma)
        return tuple(np.asarray(fns[m](lam), dtype=float) for m in range(order + 1))
