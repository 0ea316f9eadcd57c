"""The closed curve :math:`\\sigma : S^1 \\to \\mathbb{R}^2` of Eq. (3.3): checks and geometry.

:class:`ClosedCurve` checks regularity and simplicity at construction and gives the
signed curvature, Eq. (3.34), centre of curvature, Eq. (3.35), osculating circle,
Eqs. (3.36)-(3.37), outward normal, orientation, arc length, strict convexity and the
implicit-function interface; the projection comes from
:class:`~mmctl.paths.projection.ProjectionEngine`.  Signs: see :mod:`mmctl.paths`.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from mmctl.errors import MmctlInputError
from mmctl.paths._support import TWO_PI, _cross, _dot, _fmt_point, _rot, _segment_crossings, wrap_to_period
from mmctl.paths.projection import ProjectionEngine, _Grid, _bracketed_newton, build_grid

__all__ = ["CONVEXITY_RTOL", "ClosedCurve"]


#: Relative tolerance of the strict-convexity test: :math:`o\,\kappa > ` ``CONVEXITY_RTOL`` times
#: the mean curvature :math:`2\pi / L` of the curve (:math:`L` its length).
CONVEXITY_RTOL = 1e-8

# Regular parametrization: min ||sigma'|| must exceed this fraction of the mean speed L / 2 pi.
_REGULAR_RTOL = 1e-6


@dataclass(frozen=True)
class _Geometry:
    orientation: int
    length: float
    scale: float  # largest distance of the curve from its centroid
    max_d1: float  # max ||sigma'|| (with a safety factor)
    max_d2: float  # max ||sigma''|| (with a safety factor)


@dataclass(frozen=True)
class ClosedCurve(ProjectionEngine, abc.ABC):
    """A closed, regular, simple curve :math:`\\sigma : S^1 \\to \\mathbb{R}^2`, Eq. (3.3).

    Subclasses implement :meth:`_derivs` and call :meth:`_setup` at the end of
    ``__post_init__``; :meth:`_setup` checks regularity and simplicity on a fine grid,
    computes orientation and length and caches the samples used by :meth:`project`.

    Parameters
    ----------
    grid_size : int, optional, keyword-only
        Number of uniform samples of :math:`S^1` in the global search of :meth:`project`
        (default: chosen per curve, at least 64).  Increase it for curves with fine detail.
    """

    grid_size: int | None = field(default=None, kw_only=True)
    _grid: _Grid = field(init=False, repr=False, compare=False)
    _geom: _Geometry = field(init=False, repr=False, compare=False)

    #: Field named by geometric validation errors (self-intersection, singularity).
    _FIELD: ClassVar[str] = "path"
    _WHAT: ClassVar[str] = "the curve"
    _HINT: ClassVar[str] = ""

    # ------------------------------------------------------------------ to implement
    @abc.abstractmethod
    def _derivs(self, lam: np.ndarray, order: int) -> tuple[np.ndarray, ...]:
        """``(sigma, sigma', ..., sigma^(order))`` at ``lam`` (any real values), each ``(..., 2)``."""

    def _default_grid_size(self) -> int:
        return 64

    def _check_size(self) -> int:
        return 2048

    def _panels(self) -> np.ndarray:
        """Breakpoints of the Gauss-Legendre panels of the arc-length integral."""
        return np.linspace(0.0, TWO_PI, 129)

    def _lam_label(self, lam: float) -> str:
        return f"λ = {lam:.3g}"

    # ------------------------------------------------------------------ construction
    def _setup(self) -> None:
        field_name = self._FIELD
        if self.grid_size is not None:
            gs = np.asarray(self.grid_size)
            if gs.shape != () or gs.dtype.kind not in "iu" or int(gs) < 8:
                raise MmctlInputError("path.grid_size", f"must be an integer >= 8, got {self.grid_size!r}")
            object.__setattr__(self, "grid_size", int(gs))

        n = self._check_size()
        lam = np.arange(n) * (TWO_PI / n)
        s0, s1, s2 = self._derivs(lam, 2)
        if not (np.all(np.isfinite(s0)) and np.all(np.isfinite(s1)) and np.all(np.isfinite(s2))):
            bad = int(np.flatnonzero(~(np.isfinite(s0) & np.isfinite(s1) & np.isfinite(s2)).all(-1))[0])
            raise MmctlInputError(field_name, f"σ(λ) or its derivatives are not finite at λ = {lam[bad]:.3g}")
        speed = np.hypot(s1[:, 0], s1[:, 1])
        mean_speed = float(speed.mean())  # = L / 2 pi (trapezoid rule, spectral for smooth curves)
        if not mean_speed > 0.0:
            raise MmctlInputError(field_name, "the curve is a single point (σ′ ≡ 0)")

        # Eq. (3.3): sigma'(lambda) != 0 for all lambda.
        lam_min, speed_min = self._min_speed(lam, s1, s2, speed)
        if speed_min <= _REGULAR_RTOL * mean_speed:
            pt = self._derivs(np.asarray(lam_min), 0)[0]
            raise MmctlInputError(
                field_name,
                f"singular parametrization: σ′(λ) = 0 near {self._lam_label(lam_min)} (point {_fmt_point(pt)}); "
                "Eq. (3.3) requires σ′(λ) ≠ 0 for all λ",
            )

        # Sec. 3.1.1: no self-intersections.
        i, j, where = _segment_crossings(s0)
        if i.size:
            raise MmctlInputError(
                field_name,
                f"{self._WHAT} crosses itself near {self._lam_label(lam[i[0]])} and {self._lam_label(lam[j[0]])} "
                f"(point {_fmt_point(where[0])}); a path must be a simple closed curve (Sec. 3.1.1){self._HINT}",
            )

        # Signed area A = 1/2 \oint (x y' - y x') d lambda; orientation = sign(A).
        centroid = s0.mean(axis=0)
        area = 0.5 * float(np.mean(_cross(s0 - centroid, s1))) * TWO_PI
        orientation = 1 if area > 0.0 else -1
        scale = float(np.max(np.hypot(*(s0 - centroid).T)))
        geom = _Geometry(
            orientation=orientation,
            length=self._arc_length(),
            scale=scale,
            max_d1=1.25 * float(speed.max()),
            max_d2=1.25 * float(np.max(np.hypot(s2[:, 0], s2[:, 1]))),
        )
        object.__setattr__(self, "_geom", geom)

        object.__setattr__(self, "_grid", build_grid(self._derivs, self.grid_size or self._default_grid_size()))

    def _min_speed(self, lam, s1, s2, speed) -> tuple[float, float]:
        """Minimum of :math:`\\|\\sigma'\\|`: grid minimum, refined by Newton near small values."""
        j = int(np.argmin(speed))
        best_lam, best = float(lam[j]), float(speed[j])
        # h(lambda) = <sigma', sigma''> = 1/2 d/dlambda ||sigma'||^2 changes sign - to + at a minimum.
        h = _dot(s1, s2)
        nxt = np.roll(np.arange(lam.size), -1)
        cand = np.flatnonzero((h < 0.0) & (h[nxt] >= 0.0) & (speed < 1e-2 * speed.mean()))
        if cand.size:
            step = lam[1] - lam[0]

            def fun(x):
                _, d1, d2, d3 = self._derivs(x, 3)
                # Root of -h (so that the bracket has fun(lo) > 0 >= fun(hi)).
                return -_dot(d1, d2), -(_dot(d2, d2) + _dot(d1, d3))

            x = _bracketed_newton(fun, lam[cand], lam[cand] + step, -h[cand], -h[nxt][cand])
            _, d1 = self._derivs(x, 1)
            sp = np.hypot(d1[:, 0], d1[:, 1])
            k = int(np.argmin(sp))
            if sp[k] < best:
                best_lam, best = float(wrap_to_period(x[k])), float(sp[k])
        return best_lam, best

    def _arc_length(self) -> float:
        nodes, weights = np.polynomial.legendre.leggauss(8)
        br = self._panels()
        half = 0.5 * np.diff(br)
        mid = 0.5 * (br[1:] + br[:-1])
        x = mid[:, None] + half[:, None] * nodes[None, :]
        d1 = self._derivs(x, 1)[1]
        return float(np.sum(half[:, None] * weights[None, :] * np.hypot(d1[..., 0], d1[..., 1])))

    # ------------------------------------------------------------------ evaluation
    def derivatives(self, lam) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:math:`\\sigma, \\sigma', \\sigma'', \\sigma'''` at ``lam``.

        Parameters
        ----------
        lam : array_like, shape (...)
            Parameters (any real values; the curve has period :math:`2\\pi`).

        Returns
        -------
        sigma, dsigma, d2sigma, d3sigma : ndarray, shape (..., 2)
        """
        return self._derivs(np.asarray(lam, dtype=float), 3)

    def sigma(self, lam) -> np.ndarray:
        """:math:`\\sigma(\\lambda)`, shape ``(..., 2)``, Eq. (3.3)."""
        return self._derivs(np.asarray(lam, dtype=float), 0)[0]

    def curvature(self, lam) -> np.ndarray:
        """Signed curvature :math:`\\kappa(\\lambda)`, shape ``(...)``, Eq. (3.34).

        Notes
        -----
        :math:`\\kappa = (\\sigma_1'\\sigma_2'' - \\sigma_2'\\sigma_1'')/\\|\\sigma'\\|^3`, positive on a
        counter-clockwise convex curve (ERRATA 6: the printed numerator has the opposite sign).
        """
        _, d1, d2 = self._derivs(np.asarray(lam, dtype=float), 2)
        # Eq. (3.34) with the sign of ERRATA 6.
        return _cross(d1, d2) / np.hypot(d1[..., 0], d1[..., 1]) ** 3

    def curvature_center(self, lam) -> np.ndarray:
        """Centre of curvature :math:`\\epsilon(\\lambda)`, shape ``(..., 2)``, Eq. (3.35).

        Notes
        -----
        :math:`\\epsilon = \\sigma + \\kappa^{-1} R\\, \\sigma'/\\|\\sigma'\\|`,
        :math:`R = [[0, -1], [1, 0]]` (ERRATA 7); valid for either orientation.  Infinite
        where :math:`\\kappa = 0`.
        """
        s0, d1, d2 = self._derivs(np.asarray(lam, dtype=float), 2)
        speed = np.hypot(d1[..., 0], d1[..., 1])
        kappa = _cross(d1, d2) / speed**3
        with np.errstate(divide="ignore", invalid="ignore"):
            # Eq. (3.35) with the rotation of ERRATA 7.
            return s0 + (1.0 / kappa)[..., None] * _rot(d1) / speed[..., None]

    def osculating_circle(self, lam) -> tuple[np.ndarray, np.ndarray]:
        """Osculating circle at :math:`\\sigma(\\lambda)`, Eqs. (3.36)-(3.37).

        Returns
        -------
        radius : ndarray, shape (...)
            :math:`1/|\\kappa(\\lambda)|` (``inf`` where :math:`\\kappa = 0`).
        center : ndarray, shape (..., 2)
            :math:`\\epsilon(\\lambda)`, Eq. (3.35).
        """
        lam = np.asarray(lam, dtype=float)
        with np.errstate(divide="ignore"):
            radius = 1.0 / np.abs(self.curvature(lam))
        return radius, self.curvature_center(lam)

    def outward_normal(self, lam) -> np.ndarray:
        """Unit normal pointing out of the region enclosed by the curve, shape ``(..., 2)``.

        Notes
        -----
        :math:`n = -o\\, R\\, \\sigma'/\\|\\sigma'\\|` with :math:`o` = :attr:`orientation`: the tangent
        turned clockwise on a counter-clockwise curve, counter-clockwise on a clockwise one.
        """
        d1 = self._derivs(np.asarray(lam, dtype=float), 1)[1]
        t = d1 / np.hypot(d1[..., 0], d1[..., 1])[..., None]
        return -self._geom.orientation * _rot(t)

    @property
    def orientation(self) -> int:
        """+1 if :math:`\\lambda` runs counter-clockwise (positive signed area), -1 if clockwise."""
        return self._geom.orientation

    @property
    def length(self) -> float:
        """Arc length :math:`\\int_0^{2\\pi} \\|\\sigma'(\\lambda)\\| d\\lambda` (Gauss-Legendre panels)."""
        return self._geom.length

    # ------------------------------------------------------------------ convexity
    def _convexity_failure(self, n: int) -> str | None:
        n = int(n)
        lam = np.arange(n) * (TWO_PI / n)
        k = self.curvature(lam) * self.orientation
        tol = CONVEXITY_RTOL * TWO_PI / self.length
        if np.all(k > tol):
            return None
        nxt = np.roll(np.arange(n), -1)
        change = np.flatnonzero((k > 0.0) & (k[nxt] < 0.0))
        if change.size:
            j = int(change[0])
            # Linear interpolation of the zero of kappa between lam[j] and lam[j+1].
            lz = lam[j] + (TWO_PI / n) * k[j] / (k[j] - k[nxt[j]])
            what = "curvature changes sign"
        else:
            j = int(np.argmin(k))
            lz = lam[j]
            what = "curvature vanishes"
        pt = self.sigma(lz)
        return (
            f"{what} near λ = {lz:.3g} (point {_fmt_point(pt)}); PF2 and the adaptive convex "
            "controller need a strictly convex curve"
        )

    def is_strictly_convex(self, n: int = 4096) -> bool:
        """Whether :math:`o\\,\\kappa(\\lambda) > 0` on a uniform grid of ``n`` points.

        Parameters
        ----------
        n : int
            Grid size.

        Notes
        -----
        Tolerance: :math:`o\\,\\kappa >` ``CONVEXITY_RTOL`` :math:`\\cdot 2\\pi/L` (a fraction
        ``1e-8`` of the mean curvature), :math:`o` = :attr:`orientation`.  A simple closed
        curve (checked at construction) with this property is strictly convex.
        """
        return self._convexity_failure(n) is None

    def require_strictly_convex(self, field: str = "path", n: int = 4096) -> None:
        """Raise :class:`~mmctl.errors.MmctlInputError` (naming ``field``) unless strictly convex.

        Parameters
        ----------
        field : str
            Dotted name to blame, e.g. ``"path"``.
        n : int
            Grid size, see :meth:`is_strictly_convex`.
        """
        msg = self._convexity_failure(n)
        if msg is not None:
            raise MmctlInputError(field, msg)

    # ------------------------------------------------------------------ implicit function
    @property
    def has_implicit(self) -> bool:
        """Whether the curve has a closed-form implicit function :math:`s`, Assumption 3.1."""
        return False

    def _no_implicit(self):
        raise MmctlInputError(
            "path",
            f"a {type(self).__name__} has no closed-form implicit function s (Assumption 3.1); "
            "use the signed distance instead (only Circle (3.25) and Ellipse (3.28) have one)",
        )

    def implicit(self, p) -> np.ndarray:
        """Implicit function :math:`s(p)`, shape ``(...)``, Eq. (3.4); zero on the curve."""
        self._no_implicit()

    def implicit_gradient(self, p) -> np.ndarray:
        """Gradient :math:`\\nabla s(p)`, shape ``(..., 2)``."""
        self._no_implicit()

    def implicit_hessian(self, p) -> np.ndarray:
        """Hessian :math:`\\nabla^2 s(p)`, shape ``(..., 2, 2)``."""
        self._no_implicit()
