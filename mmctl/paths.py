"""Closed parametric paths :math:`\\sigma : S^1 \\to \\mathbb{R}^2` and the closest-point map.

Every curve is parametrized over :math:`\\lambda \\in S^1 = [0, 2\\pi)` (period
:math:`2\\pi`), is closed, regular (:math:`\\sigma' \\neq 0`) and simple (no
self-intersection), Eq. (3.3), Sec. 3.1.1.  The constructors check all of it and raise
:class:`~mmctl.errors.MmctlInputError` naming the offending ``path.<key>``.

Curves
------
* :class:`Circle` -- Eq. (3.24), implicit function (3.25), closed-form projection (3.26);
* :class:`Ellipse` -- Eq. (3.27), implicit function (3.28), numeric projection;
* :class:`FourierCurve` -- a trigonometric polynomial, the "analytic" curve of a scenario;
* :class:`ParametricCurve` -- Python callables (notebooks), checked by finite differences;
* :class:`SplineCurve` -- a periodic cubic spline through waypoints (list or CSV file).

Geometry (all on :class:`ClosedCurve`): signed curvature, Eq. (3.34); centre of
curvature, Eq. (3.35); osculating circle, Eqs. (3.36)-(3.37); outward normal, signed
distance, orientation, arc length, strict convexity; and the closest-point projection
:math:`\\varpi`, Eq. (3.7), returned as a :class:`Projection`.

Shapes are batch first: ``lam`` has shape ``(...)``, points ``(..., 2)``, Hessians
``(..., 2, 2)``; nothing is squeezed.

Notes
-----
Signs (ERRATA 6, 7 and "extraction damage"), each re-derived and tested numerically:

* signed curvature :math:`\\kappa = (\\sigma_1'\\sigma_2'' - \\sigma_2'\\sigma_1'')/\\|\\sigma'\\|^3`,
  positive on a counter-clockwise convex curve (the printed (3.34) has the opposite sign);
* centre of curvature :math:`\\epsilon = \\sigma + \\kappa^{-1} R\\, \\sigma'/\\|\\sigma'\\|`
  with the rotation :math:`R = [[0, -1], [1, 0]]` (the printed (3.35) has a reflection);
  this formula holds for either orientation;
* circle: :math:`s(y) = \\|y - c\\| - r` (3.25); ellipse: :math:`s = x'^2/a^2 + y'^2/b^2 - 1` (3.28);
* outward normal :math:`n = -o\\, R\\, \\sigma'/\\|\\sigma'\\|` with :math:`o` the orientation
  (+1 counter-clockwise); signed distance positive outside.
"""

from __future__ import annotations

import abc
import bisect
import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, ClassVar

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from mmctl.errors import MmctlInputError

__all__ = [
    "TWO_PI",
    "CONVEXITY_RTOL",
    "wrap_to_period",
    "Projection",
    "ClosedCurve",
    "Circle",
    "Ellipse",
    "FourierCurve",
    "ParametricCurve",
    "SplineCurve",
]

#: The period of the parameter, :math:`\lambda \in S^1 = [0, 2\pi)`.
TWO_PI = 2.0 * math.pi

#: Relative tolerance of the strict-convexity test: :math:`o\,\kappa > ` ``CONVEXITY_RTOL`` times
#: the mean curvature :math:`2\pi / L` of the curve (:math:`L` its length).
CONVEXITY_RTOL = 1e-8

# Regular parametrization: min ||sigma'|| must exceed this fraction of the mean speed L / 2 pi.
_REGULAR_RTOL = 1e-6
# Newton on the projection equation stops at |d lambda| <= _LAM_TOL (the step is applied).
_LAM_TOL = 1e-13
_MAXITER = 100
_WARM_MAXITER = 8
# Candidate local minimisers refined by the cold (global) projection.
_N_CANDIDATES = 3
# Default gap tolerance of Projection.unique, relative to the size of the curve.
_GAP_RTOL = 1e-9
# Rows per block in the projection of large batches (bounds the (rows, grid) temporaries).
_BLOCK = 4096


def wrap_to_period(lam):
    """Wrap parameters to :math:`[0, 2\\pi)`.

    Parameters
    ----------
    lam : array_like, shape (...)

    Returns
    -------
    ndarray, shape (...)
        ``lam mod 2 pi``; the value :math:`2\\pi` that ``np.mod`` returns for tiny negative
        inputs is mapped to 0.
    """
    w = np.mod(lam, TWO_PI)
    return np.where(w >= TWO_PI, 0.0, w)


def _rot(v):
    """:math:`R v` with the rotation :math:`R = [[0, -1], [1, 0]]` (ERRATA 7)."""
    return np.stack((-v[..., 1], v[..., 0]), axis=-1)


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _dot(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _fmt_point(pt) -> str:
    return f"({pt[0]:.4g}, {pt[1]:.4g})"


def _real_scalar(value, name: str) -> float:
    arr = np.asarray(value)
    if arr.shape != () or arr.dtype.kind not in "iuf":
        raise MmctlInputError(name, f"must be a real number, got {value!r}")
    return float(arr)


def _positive(value, name: str) -> float:
    x = _real_scalar(value, name)
    if not (math.isfinite(x) and x > 0.0):
        raise MmctlInputError(name, f"must be a positive finite number, got {value!r}")
    return x


def _finite(value, name: str) -> float:
    x = _real_scalar(value, name)
    if not math.isfinite(x):
        raise MmctlInputError(name, f"must be a finite number, got {value!r}")
    return x


def _point2(value, name: str) -> tuple[float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise MmctlInputError(name, f"must be 2 finite numbers [x, y], got {value!r}") from None
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise MmctlInputError(name, f"must be 2 finite numbers [x, y], got {value!r}")
    return (float(arr[0]), float(arr[1]))


def _segment_crossings(pts: np.ndarray, closed: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of non-adjacent segments of a closed polyline that intersect (touching counts).

    Segment ``i`` joins ``pts[i]`` and ``pts[(i + 1) % n]``.  Candidate pairs come from a
    k-d tree on the segment midpoints (two segments can only meet if their midpoints are
    closer than the longest segment), then an exact orientation test.

    Returns
    -------
    i, j : ndarray of int, shape (k,)
        Crossing pairs, ``i < j``.
    where : ndarray, shape (k, 2)
        A point of each intersection.
    """
    n = len(pts)
    a = pts
    b = np.roll(pts, -1, axis=0)
    mid = 0.5 * (a + b)
    seg_len = np.hypot(*(b - a).T)
    radius = float(seg_len.max()) * (1.0 + 1e-9)
    pairs = cKDTree(mid).query_pairs(radius, output_type="ndarray")
    empty = (np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)))
    if pairs.size == 0:
        return empty
    i, j = pairs[:, 0], pairs[:, 1]
    swap = i > j
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    adjacent = (j - i == 1) | ((i == 0) & (j == n - 1))
    i, j = i[~adjacent], j[~adjacent]
    if i.size == 0:
        return empty
    p1, p2, q1, q2 = a[i], b[i], a[j], b[j]
    dp, dq = p2 - p1, q2 - q1
    o1, o2 = _cross(dp, q1 - p1), _cross(dp, q2 - p1)
    o3, o4 = _cross(dq, p1 - q1), _cross(dq, p2 - q1)
    hit = (o1 * o2 <= 0.0) & (o3 * o4 <= 0.0)
    colinear = (o1 == 0.0) & (o2 == 0.0)
    if np.any(colinear):
        # Colinear segments meet only if their projections on the common line overlap.
        t_q1, t_q2 = _dot(q1 - p1, dp), _dot(q2 - p1, dp)
        overlap = (np.maximum(t_q1, t_q2) >= 0.0) & (np.minimum(t_q1, t_q2) <= _dot(dp, dp))
        hit &= ~colinear | overlap
    i, j = i[hit], j[hit]
    p1, dp, q1, dq = p1[hit], dp[hit], q1[hit], dq[hit]
    den = _cross(dp, dq)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(den != 0.0, _cross(q1 - p1, dq) / den, 0.0)
    where = p1 + np.clip(t, 0.0, 1.0)[:, None] * dp
    order = np.lexsort((j, i))
    return i[order], j[order], where[order]


@dataclass(frozen=True)
class Projection:
    """Result of the closest-point projection :math:`\\varpi`, Eq. (3.7).

    Attributes
    ----------
    lam : ndarray, shape (...)
        :math:`\\lambda^* = \\varpi(p) \\in [0, 2\\pi)`.
    point : ndarray, shape (..., 2)
        :math:`\\sigma(\\lambda^*)`.
    distance : ndarray, shape (...)
        Signed Euclidean distance :math:`\\pm\\|p - \\sigma(\\lambda^*)\\|`, positive outside the
        region enclosed by the curve (whatever its orientation), negative inside.
    unique : ndarray of bool, shape (...)
        False where another, well-separated local minimiser of :math:`\\|p - \\sigma\\|` is as
        close to within the gap tolerance (the circle's centre, the medial axis).
    second_gap : ndarray, shape (...)
        :math:`\\|p - \\sigma(\\lambda_c)\\| - \\|p - \\sigma(\\lambda^*)\\| \\ge 0` for the best
        well-separated competing local minimiser :math:`\\lambda_c`; ``+inf`` if there is none.
    margin : ndarray, shape (...)
        Non-degeneracy factor :math:`D / \\|\\sigma'\\|^2` with
        :math:`D = \\|\\sigma'\\|^2 - \\langle \\sigma'', p - \\sigma \\rangle` at :math:`\\lambda^*`,
        the implicit-function-theorem denominator of
        :math:`d\\lambda^*/dt = \\langle \\sigma', \\dot p \\rangle / D` (ERRATA 5).  It is 1 on the
        curve and 0 at the centre of curvature; the controllers need it positive.
    """

    lam: np.ndarray
    point: np.ndarray
    distance: np.ndarray
    unique: np.ndarray
    second_gap: np.ndarray
    margin: np.ndarray


@dataclass(frozen=True)
class _Grid:
    """Cached samples of the curve on a uniform grid of :math:`S^1` (projection search)."""

    lam: np.ndarray  # (N,)
    step: float
    sigma: np.ndarray  # (N, 2)
    dsigma: np.ndarray  # (N, 2)
    sq: np.ndarray  # (N,)   ||sigma||^2
    sd: np.ndarray  # (N,)   <sigma', sigma>
    nxt: np.ndarray  # (N,)   index of the next grid point
    Q: np.ndarray  # (3, 2 (N + 1)), single-point search, see ClosedCurve._setup


@dataclass(frozen=True)
class _Geometry:
    orientation: int
    length: float
    scale: float  # largest distance of the curve from its centroid
    max_d1: float  # max ||sigma'|| (with a safety factor)
    max_d2: float  # max ||sigma''|| (with a safety factor)


@dataclass(frozen=True)
class ClosedCurve(abc.ABC):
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

        N = self.grid_size or self._default_grid_size()
        glam = np.arange(N) * (TWO_PI / N)
        g0, g1 = self._derivs(glam, 1)
        sq, sd = _dot(g0, g0), _dot(g1, g0)
        # (px, py, 1) @ Q = [||s_j||^2 - 2 <s_j, p>  (j = 0..N), <s'_j, p> - <s'_j, s_j>  (j = 0..N)],
        # s_j = sigma(lam_j), with sample 0 repeated at the end.
        wrap = np.append(np.arange(N), 0)
        Q = np.hstack((
            np.vstack((-2.0 * g0[wrap].T, sq[wrap])),
            np.vstack((g1[wrap].T, -sd[wrap])),
        ))
        grid = _Grid(
            lam=glam,
            step=TWO_PI / N,
            sigma=np.ascontiguousarray(g0),
            dsigma=np.ascontiguousarray(g1),
            sq=sq,
            sd=sd,
            nxt=np.roll(np.arange(N), -1),
            Q=np.ascontiguousarray(Q),
        )
        object.__setattr__(self, "_grid", grid)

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

    # ------------------------------------------------------------------ projection
    def signed_distance(self, p) -> np.ndarray:
        """Signed Euclidean distance to the curve, shape ``(...)``: positive outside.

        Computed through the projection, ``self.project(p).distance``.
        """
        return self.project(p).distance

    def project(self, p, lam0=None, *, gap_tol: float | None = None) -> Projection:
        """Closest-point projection :math:`\\varpi(p) = \\arg\\min_\\lambda \\|p - \\sigma(\\lambda)\\|`, Eq. (3.7).

        Parameters
        ----------
        p : array_like, shape (..., 2)
            Points.
        lam0 : array_like, shape (...), optional
            Warm start (e.g. the previous :math:`\\lambda^*` along a trajectory), broadcast
            against the batch shape of ``p``.
        gap_tol : float, optional
            ``unique`` is False where ``second_gap <= gap_tol`` (default ``1e-9`` times the size
            of the curve).

        Returns
        -------
        Projection
            All fields have the batch shape of ``p`` (and ``lam0``).

        Notes
        -----
        Cold start (global): the distance and
        :math:`g(\\lambda) = \\langle \\sigma'(\\lambda), p - \\sigma(\\lambda) \\rangle` (zero at
        critical points, :math:`g = -\\tfrac12 d\\|p - \\sigma\\|^2/d\\lambda`) are evaluated on
        the cached grid (``grid_size``); every grid interval where :math:`g` changes sign from
        + to - brackets a local minimiser.  The three best brackets (by the distance at their
        ends) are refined together by a safeguarded Newton iteration on :math:`g = 0`
        (derivative :math:`\\langle \\sigma'', p - \\sigma \\rangle - \\|\\sigma'\\|^2`; a step leaving
        the bracket is replaced by bisection) until :math:`|\\Delta\\lambda| \\le 10^{-13}`.
        The closest is :math:`\\lambda^*`; the competitor of ``second_gap`` is the closest
        of the others whose point is more than ``1e-6`` times the size of the curve away
        (candidates come from disjoint brackets, separated by a local maximum: "well
        separated").  This assumes the grid resolves the distance function (two minima
        closer than a grid step are not told apart), which the default sizes do for the
        curves here; raise ``grid_size`` for finer detail.

        Warm start: Newton from ``lam0`` (steps limited to one grid step, at most 8
        iterations).  It is accepted where it converged to a non-degenerate minimum
        (:math:`D > 0`), did not increase the distance from that of ``lam0``, no cached
        grid sample is closer, and the grid proves every other local minimum farther by
        more than ``gap_tol`` (so ``unique`` is True); there ``second_gap`` is estimated from
        the grid samples (an upper bound, exact to :math:`O(h^2)`).  Everywhere else the
        cold search is used, so the returned :math:`\\lambda^*` is the global minimiser in
        both cases.  For a single point the warm start saves little time (its certificate
        costs about what the skipped search does); for large batches it is about twice as
        fast.

        A single point (batch shape ``()``) runs a scalar twin of the same algorithm in
        Python floats (the closed-loop vector field calls it at every step); it agrees with
        the batch path to round-off.
        """
        P = np.asarray(p, dtype=float)
        tol = _GAP_RTOL * self._geom.scale if gap_tol is None else float(gap_tol)
        if P.shape == (2,) and (lam0 is None or np.ndim(lam0) == 0):
            # Lean single-point path (the closed-loop vector field): Python floats, same algorithm.
            px, py = P.tolist()
            if not (math.isfinite(px) and math.isfinite(py)):
                raise MmctlInputError("p", "points must be finite")
            if lam0 is not None:
                lam0 = float(lam0)
                if not math.isfinite(lam0):
                    raise MmctlInputError("lam0", "warm start must be finite")
            return self._project_point(px, py, lam0, tol)
        if P.ndim == 0 or P.shape[-1] != 2:
            raise MmctlInputError("p", f"points must have shape (..., 2), got shape {P.shape}")
        if not np.all(np.isfinite(P)):
            raise MmctlInputError("p", "points must be finite")
        batch = P.shape[:-1]
        L0 = None
        if lam0 is not None:
            L0 = np.asarray(lam0, dtype=float)
            try:
                batch = np.broadcast_shapes(batch, L0.shape)
            except ValueError:
                raise MmctlInputError(
                    "lam0", f"shape {L0.shape} does not broadcast with the batch shape {P.shape[:-1]} of p"
                ) from None
            if not np.all(np.isfinite(L0)):
                raise MmctlInputError("lam0", "warm start must be finite")
            L0 = np.broadcast_to(L0, batch).reshape(-1)
            P = np.broadcast_to(P, batch + (2,))
        if batch == ():
            return self._project_point(float(P[0]), float(P[1]), None if L0 is None else float(L0[0]), tol)
        flat = P.reshape(-1, 2)
        M = flat.shape[0]
        if M <= _BLOCK:
            out = self._project_flat(flat, None if L0 is None else L0, tol)
        else:
            parts = [
                self._project_flat(flat[k : k + _BLOCK], None if L0 is None else L0[k : k + _BLOCK], tol)
                for k in range(0, M, _BLOCK)
            ]
            out = tuple(np.concatenate(col, axis=0) for col in zip(*parts))
        lam, point, dist, unique, gap, margin = out
        return Projection(
            lam=lam.reshape(batch),
            point=point.reshape(batch + (2,)),
            distance=dist.reshape(batch),
            unique=unique.reshape(batch),
            second_gap=gap.reshape(batch),
            margin=margin.reshape(batch),
        )

    # -- single point: scalar kernels
    def _d012(self, lam: float) -> tuple[float, float, float, float, float, float]:
        """``(x, y, x', y', x'', y'')`` at a scalar ``lam`` (override for speed)."""
        s0, s1, s2 = self._derivs(np.asarray(lam, dtype=float), 2)
        return (float(s0[0]), float(s0[1]), float(s1[0]), float(s1[1]), float(s2[0]), float(s2[1]))

    def _newton_point(self, px, py, lo, hi, glo, ghi):
        """Scalar twin of :func:`_bracketed_newton` for g = <sigma', p - sigma>."""
        d012 = self._d012
        x = lo + (hi - lo) * (glo / (glo - ghi))
        for _ in range(_MAXITER):
            sx, sy, ax, ay, bx, by = d012(x)
            rx, ry = px - sx, py - sy
            g = ax * rx + ay * ry
            if g > 0.0:
                lo = x
            else:
                hi = x
            if g == 0.0:
                break
            dg = bx * rx + by * ry - (ax * ax + ay * ay)
            step = g / dg if dg != 0.0 else math.inf
            xn = x - step
            if not (lo < xn < hi or abs(step) <= _LAM_TOL):
                xn = 0.5 * (lo + hi)
            dx = abs(xn - x)
            x = xn
            if dx <= _LAM_TOL:
                break
        return x

    def _point_result(self, px, py, lam, vals, unique, gap) -> Projection:
        sx, sy, ax, ay, bx, by = vals
        rx, ry = px - sx, py - sy
        d = math.hypot(rx, ry)
        # Sign: <p - sigma, n_out>, n_out = -o R t (outward normal).
        side = -self._geom.orientation * (ax * ry - ay * rx)
        margin = 1.0 - (bx * rx + by * ry) / (ax * ax + ay * ay)
        return Projection(
            lam=np.float64(lam),
            point=np.array((sx, sy)),
            distance=np.float64(d if side >= 0.0 else -d),
            unique=np.bool_(unique),
            second_gap=np.float64(gap),
            margin=np.float64(margin),
        )

    def _vector_result(self, px, py, lam0, tol) -> Projection:
        P = np.array([[px, py]])
        out = self._project_cold(P, tol) if lam0 is None else self._project_warm(P, np.array([lam0]), tol)
        lam, point, dist, unique, gap, margin = out
        return Projection(lam[0], point[0], dist[0], unique[0], gap[0], margin[0])

    def _grid_point(self, px, py):
        """Grid search for one point.

        Returns ``(d2, g, js)``: squared distances without the constant :math:`\\|p\\|^2` and
        :math:`g` at the N + 1 samples (sample 0 repeated at the end; lists for small grids,
        arrays otherwise), and the list of brackets ``j`` with ``g[j] > 0 >= g[j + 1]``.
        """
        G = self._grid
        N = G.lam.size
        out = np.array((px, py, 1.0)) @ G.Q
        if N <= 256:
            out = out.tolist()
            d2, g = out[: N + 1], out[N + 1 :]
            return d2, g, [j for j in range(N) if g[j] > 0.0 and g[j + 1] <= 0.0]
        d2, g = out[: N + 1], out[N + 1 :]
        pos = g > 0.0
        return d2, g, (pos[:-1] & ~pos[1:]).nonzero()[0].tolist()

    def _project_point(self, px, py, lam0, tol) -> Projection:
        if lam0 is not None:
            res = self._point_warm(px, py, lam0, tol)
            if res is not None:
                return res
        G = self._grid
        d2, g, js = self._grid_point(px, py)  # d2 without the constant ||p||^2
        if not js:
            return self._vector_result(px, py, None, tol)
        if len(js) > _N_CANDIDATES:
            js = sorted(js, key=lambda j: min(float(d2[j]), float(d2[j + 1])))[:_N_CANDIDATES]
        h = G.step
        cands = []
        for j in js:
            lo = j * h
            lam = self._newton_point(px, py, lo, lo + h, float(g[j]), float(g[j + 1])) % TWO_PI
            if lam >= TWO_PI:
                lam = 0.0
            vals = self._d012(lam)
            cands.append(((px - vals[0]) ** 2 + (py - vals[1]) ** 2, lam, vals))
        cands.sort(key=lambda c: c[0])
        dsq, lam, vals = cands[0]
        sep_tol = 1e-6 * self._geom.scale
        dc = math.inf
        for dsq_c, _, vc in cands[1:]:
            if math.hypot(vc[0] - vals[0], vc[1] - vals[1]) > sep_tol:
                dc = math.sqrt(dsq_c)
                break
        gap = max(dc - math.sqrt(dsq), 0.0)
        return self._point_result(px, py, lam, vals, gap > tol, gap)

    def _point_warm(self, px, py, lam0, tol) -> Projection | None:
        """Scalar twin of :meth:`_project_warm`; None where the cold search is needed."""
        G, geom = self._grid, self._geom
        h = G.step
        d012 = self._d012
        x = lam0
        d0sq = None
        step = math.inf
        for _ in range(_WARM_MAXITER):
            sx, sy, ax, ay, bx, by = d012(x)
            rx, ry = px - sx, py - sy
            if d0sq is None:
                d0sq = rx * rx + ry * ry
            g = ax * rx + ay * ry
            dg = bx * rx + by * ry - (ax * ax + ay * ay)
            step = -g / dg if dg < 0.0 else math.copysign(h, g)
            step = min(max(step, -h), h)
            x += step
            if abs(step) <= _LAM_TOL:
                break
        if not abs(step) <= _LAM_TOL:
            return None
        lam = x % TWO_PI
        if lam >= TWO_PI:
            lam = 0.0
        vals = d012(lam)
        sx, sy, ax, ay, bx, by = vals
        rx, ry = px - sx, py - sy
        dsq = rx * rx + ry * ry
        pp = px * px + py * py
        slack = 1e-12 * (pp + geom.scale**2 + 1.0)
        if ax * ax + ay * ay - (bx * rx + by * ry) <= 0.0 or dsq > d0sq + slack:
            return None
        d2, _, js = self._grid_point(px, py)  # d2 without the constant ||p||^2
        if (min(d2) if isinstance(d2, list) else float(d2.min())) + pp < dsq - slack:
            return None
        N = G.lam.size
        jstar = int(lam // h) % N
        score = math.inf
        for j in js:
            if 1 < (j - jstar) % N < N - 1:
                score = min(score, float(d2[j]), float(d2[j + 1]))
        d = math.sqrt(dsq)
        if score == math.inf:
            return self._point_result(px, py, lam, vals, True, math.inf)
        score = max(score + pp, 0.0)
        # Lower bound of a competitor's distance: F = ||p - sigma||^2 has |F''| <= B inside a bracket.
        B = 2.0 * (geom.max_d1**2 + geom.max_d2 * (math.sqrt(score) + geom.max_d1 * h))
        if math.sqrt(max(score - B * h * h / 8.0, 0.0)) - d <= tol:
            return None
        return self._point_result(px, py, lam, vals, True, max(math.sqrt(score) - d, 0.0))

    # -- kernels on flat batches: P (M, 2)
    def _project_flat(self, P, lam0, tol):
        if lam0 is None:
            return self._project_cold(P, tol)
        return self._project_warm(P, lam0, tol)

    def _grid_fields(self, P):
        """Squared distance and g = <sigma', p - sigma> at the grid samples, both (M, N)."""
        G = self._grid
        d2 = _dot(P, P)[:, None] - 2.0 * (P @ G.sigma.T) + G.sq
        g = P @ G.dsigma.T - G.sd
        return d2, g

    def _finish(self, P, lam, s0, s1, s2, unique, gap):
        """Signed distance and margin at the accepted lambda*."""
        r = P - s0
        d = np.hypot(r[:, 0], r[:, 1])
        a = _dot(s1, s1)
        margin = 1.0 - _dot(s2, r) / a
        # Sign: <p - sigma, n_out>, n_out = -o R t (outward normal).
        side = -self._geom.orientation * _cross(s1, r)
        dist = np.where(side >= 0.0, d, -d)
        return lam, s0, dist, unique, gap, margin

    def _project_cold(self, P, tol):
        G = self._grid
        M, N = P.shape[0], G.lam.size
        d2, g = self._grid_fields(P)
        gn = g[:, G.nxt]
        bracket = (g > 0.0) & (gn <= 0.0)
        score = np.where(bracket, np.minimum(d2, d2[:, G.nxt]), np.inf)
        K = min(_N_CANDIDATES, N)
        idx = np.argpartition(score, K - 1, axis=1)[:, :K]
        sc = np.take_along_axis(score, idx, axis=1)
        valid = np.isfinite(sc)
        lo = G.lam[idx]
        glo = np.take_along_axis(g, idx, axis=1)
        ghi = np.take_along_axis(gn, idx, axis=1)
        hi = lo + G.step
        none = ~valid.any(axis=1)
        if np.any(none):
            self._fallback_brackets(P, d2, none, lo, hi, glo, ghi, valid)
        # Invalid slots are frozen (lo = hi = x) so that they converge at once.
        glo = np.where(valid, glo, 1.0)
        ghi = np.where(valid, ghi, -1.0)
        hi = np.where(valid, hi, lo)
        x0 = lo + (hi - lo) * (glo / (glo - ghi))  # regula falsi start inside the bracket
        Pk = P[:, None, :]

        def fun(x):
            s0, s1, s2 = self._derivs(x, 2)
            r = Pk - s0
            return _dot(s1, r), _dot(s2, r) - _dot(s1, s1)

        x = _bracketed_newton(fun, lo, hi, glo, ghi, x0=x0)
        lam = wrap_to_period(x)
        s0, s1, s2 = self._derivs(lam, 2)
        r = Pk - s0
        dsq = np.where(valid, _dot(r, r), np.inf)
        best = np.argmin(dsq, axis=1)
        rows = np.arange(M)
        sb = s0[rows, best]
        # Competitor: another valid candidate at a distinct point of the curve.
        sep = np.hypot(*(s0 - sb[:, None, :]).transpose(2, 0, 1))
        other = valid & (np.arange(K)[None, :] != best[:, None]) & (sep > 1e-6 * self._geom.scale)
        dc = np.sqrt(np.min(np.where(other, dsq, np.inf), axis=1))
        db = np.sqrt(dsq[rows, best])
        gap = np.maximum(dc - db, 0.0)
        unique = gap > tol
        return self._finish(P, lam[rows, best], sb, s1[rows, best], s2[rows, best], unique, gap)

    def _fallback_brackets(self, P, d2, none, lo, hi, glo, ghi, valid):
        """Rows without a sign change of g on the grid: search around the closest sample."""
        G = self._grid
        rows = np.flatnonzero(none)
        j = np.argmin(d2[rows], axis=1)
        m = 65
        t = np.linspace(-G.step, G.step, m)
        lam = G.lam[j][:, None] + t[None, :]  # (R, m)
        s0, s1 = self._derivs(lam, 1)
        r = P[rows][:, None, :] - s0
        gl, dl = _dot(s1, r), _dot(r, r)
        br = (gl[:, :-1] > 0.0) & (gl[:, 1:] <= 0.0)
        score = np.where(br, np.minimum(dl[:, :-1], dl[:, 1:]), np.inf)
        k = np.argmin(score, axis=1)
        found = np.isfinite(score[np.arange(rows.size), k])
        kk = np.where(found, k, np.argmin(dl, axis=1))
        r_i = np.arange(rows.size)
        lo[rows, 0] = lam[r_i, kk]
        hi[rows, 0] = np.where(found, lam[r_i, np.minimum(kk + 1, m - 1)], lam[r_i, kk])
        glo[rows, 0] = np.where(found, gl[r_i, kk], 1.0)
        ghi[rows, 0] = np.where(found, gl[r_i, np.minimum(kk + 1, m - 1)], -1.0)
        valid[rows, 0] = True

    def _project_warm(self, P, lam0, tol):
        G, geom = self._grid, self._geom
        h = G.step
        x = lam0
        step = np.full_like(x, np.inf)
        d0sq = None
        for it in range(_WARM_MAXITER):
            s0, s1, s2 = self._derivs(x, 2)
            r = P - s0
            if it == 0:
                d0sq = _dot(r, r)
            g = _dot(s1, r)
            dg = _dot(s2, r) - _dot(s1, s1)
            with np.errstate(divide="ignore", invalid="ignore"):
                newton = -g / dg
            # Where the distance is not locally convex, move downhill by one grid step.
            step = np.clip(np.where(dg < 0.0, newton, np.copysign(h, g)), -h, h)
            x = x + step
            if np.max(np.abs(step), initial=0.0) <= _LAM_TOL:
                break
        lam = wrap_to_period(x)
        s0, s1, s2 = self._derivs(lam, 2)
        r = P - s0
        dsq = _dot(r, r)
        D = _dot(s1, s1) - _dot(s2, r)
        d2, gg = self._grid_fields(P)
        slack = 1e-12 * (_dot(P, P) + geom.scale**2 + 1.0)
        ok = (np.abs(step) <= _LAM_TOL) & (D > 0.0) & (dsq <= d0sq + slack) & (d2.min(axis=1) >= dsq - slack)
        # Competitors from the grid: brackets of other local minima (away from lambda*).
        N = G.lam.size
        bracket = (gg > 0.0) & (gg[:, G.nxt] <= 0.0)
        jstar = np.floor(lam / h).astype(int) % N
        near = (np.arange(N)[None, :] - jstar[:, None]) % N
        bracket &= (near > 1) & (near < N - 1)
        score = np.min(np.where(bracket, np.minimum(d2, d2[:, G.nxt]), np.inf), axis=1)
        d = np.sqrt(dsq)
        gap = np.sqrt(np.maximum(score, 0.0)) - d
        # Lower bound of a competitor's distance: F = ||p - sigma||^2 has |F''| <= B inside a bracket.
        B = 2.0 * (geom.max_d1**2 + geom.max_d2 * (np.sqrt(np.maximum(score, 0.0)) + geom.max_d1 * h))
        with np.errstate(invalid="ignore"):
            low = np.sqrt(np.maximum(score - B * h * h / 8.0, 0.0)) - d
        ok &= ~(low <= tol)
        unique = np.ones(P.shape[0], dtype=bool)
        res = list(self._finish(P, lam, s0, s1, s2, unique, np.maximum(gap, 0.0)))
        if not np.all(ok):
            bad = np.flatnonzero(~ok)
            cold = self._project_cold(P[bad], tol)
            for k in range(6):
                res[k] = res[k].copy()
                res[k][bad] = cold[k]
        return tuple(res)


def _bracketed_newton(fun, lo, hi, glo, ghi, x0=None, tol=_LAM_TOL, maxiter=_MAXITER):
    """Safeguarded Newton for a root of ``fun`` in brackets ``fun(lo) > 0 >= fun(hi)``, vectorized.

    ``fun(x)`` returns ``(f, df)``.  A Newton step leaving the current bracket is replaced
    by bisection; the brackets are updated with the sign of ``f``.  Stops when every
    step satisfies ``|dx| <= tol`` (that step is applied) or after ``maxiter`` iterations.
    """
    lo = np.array(lo, dtype=float)
    hi = np.array(hi, dtype=float)
    x = 0.5 * (lo + hi) if x0 is None else np.array(x0, dtype=float)
    for _ in range(maxiter):
        f, df = fun(x)
        pos = f > 0.0
        lo = np.where(pos, x, lo)
        hi = np.where(pos, hi, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(f == 0.0, 0.0, f / df)
        xn = x - step
        # Steps below tol are accepted even at the bracket ends (round-off in f near the root).
        inside = ((xn > lo) & (xn < hi)) | (np.abs(step) <= tol)
        xn = np.where(inside, xn, 0.5 * (lo + hi))
        dx = np.abs(xn - x)
        x = xn
        if np.max(dx, initial=0.0) <= tol:
            break
    return x


# ---------------------------------------------------------------------- circle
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


# ---------------------------------------------------------------------- ellipse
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


# ---------------------------------------------------------------------- Fourier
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


# ---------------------------------------------------------------------- callables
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


# ---------------------------------------------------------------------- spline
@dataclass(frozen=True)
class SplineCurve(ClosedCurve):
    """Periodic cubic spline through waypoints, parametrized over :math:`[0, 2\\pi)`.

    Parameters
    ----------
    waypoints : array_like, shape (n, 2)
        At least 4 distinct points ``[x, y]``, in the order of travel; a last point equal to
        the first is dropped.  ``sigma(0)`` is ``waypoints[0]``.

    Notes
    -----
    Knots :math:`\\lambda_i = 2\\pi\\, \\ell_i / \\ell_n` with :math:`\\ell_i` the cumulative
    chord length (closing chord included); interpolation by
    ``scipy.interpolate.CubicSpline(bc_type="periodic")`` (:math:`C^2`).  :math:`\\sigma'''` is
    piecewise constant (it jumps at the knots).  Rejected: fewer than 4 waypoints, NaN,
    consecutive duplicates, a self-intersecting waypoint polygon (the crossing segments are
    named), a spline that crosses itself or has :math:`\\sigma' = 0`.
    """

    waypoints: tuple
    _knots: np.ndarray = field(init=False, repr=False, compare=False)
    _coef: np.ndarray = field(init=False, repr=False, compare=False)
    _spline: CubicSpline = field(init=False, repr=False, compare=False)
    _knots_list: list = field(init=False, repr=False, compare=False)
    _seg_list: list = field(init=False, repr=False, compare=False)

    _FIELD: ClassVar[str] = "path.waypoints"
    _WHAT: ClassVar[str] = "the periodic spline through the waypoints (their polygon is simple)"
    _HINT: ClassVar[str] = "; add waypoints there or soften the sharp turns"

    def __post_init__(self):
        name = "path.waypoints"
        raw = self.waypoints
        try:
            W = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            raise MmctlInputError(name, "must be a list of [x, y] pairs") from None
        if W.ndim != 2 or W.shape[1] != 2:
            raise MmctlInputError(name, f"must be a list of [x, y] pairs, got shape {W.shape}")
        bad = np.flatnonzero(~np.all(np.isfinite(W), axis=1))
        if bad.size:
            raise MmctlInputError(name, f"waypoints[{bad[0]}] = {W[bad[0]].tolist()} is not finite")
        spread = float(np.max(np.ptp(W, axis=0))) if len(W) else 0.0
        eps = 1e-12 * max(spread, 1e-300)
        dropped = ""
        if len(W) >= 2 and np.max(np.abs(W[-1] - W[0])) <= eps:
            W = W[:-1]
            dropped = " (after dropping the last, which repeats the first)"
        if len(W) < 4:
            raise MmctlInputError(name, f"need at least 4 waypoints, got {len(W)}{dropped}")
        nxt = np.roll(np.arange(len(W)), -1)
        chord = np.hypot(*(W[nxt] - W).T)
        dup = np.flatnonzero(chord <= eps)
        if dup.size:
            i = int(dup[0])
            raise MmctlInputError(
                name,
                f"waypoints[{i}] and waypoints[{nxt[i]}] coincide ({_fmt_point(W[i])}); "
                "consecutive waypoints must be distinct",
            )
        i, j, where = _segment_crossings(W)
        if i.size:
            a, b = int(i[0]), int(j[0])
            raise MmctlInputError(
                name,
                f"the waypoint polygon crosses itself: segment waypoints[{a}]→waypoints[{nxt[a]}] meets "
                f"waypoints[{b}]→waypoints[{nxt[b]}] near {_fmt_point(where[0])}",
            )
        object.__setattr__(self, "waypoints", tuple(map(tuple, W.tolist())))
        knots = np.concatenate(([0.0], np.cumsum(chord)))
        knots *= TWO_PI / knots[-1]
        knots[-1] = TWO_PI
        spline = CubicSpline(knots, np.vstack((W, W[:1])), bc_type="periodic")
        object.__setattr__(self, "_spline", spline)
        object.__setattr__(self, "_knots", knots)
        object.__setattr__(self, "_coef", np.ascontiguousarray(spline.c))  # (4, n, 2)
        object.__setattr__(self, "_knots_list", knots.tolist())
        object.__setattr__(self, "_seg_list", spline.c.transpose(1, 0, 2).reshape(len(W), 8).tolist())
        self._setup()

    @classmethod
    def from_csv(cls, path, *, field: str = "path.file", grid_size: int | None = None) -> "SplineCurve":
        """Spline through the waypoints of a CSV file with header ``x,y``.

        Parameters
        ----------
        path : str or Path
            CSV file: a header row naming columns ``x`` and ``y`` (other columns ignored),
            then one waypoint per row.
        field : str
            Dotted name blamed by errors (the scenario key of the file).
        grid_size : int, optional
            See :class:`ClosedCurve`.
        """
        path = Path(path)
        try:
            with path.open(newline="") as fh:
                rows = [row for row in csv.reader(fh) if row and any(c.strip() for c in row)]
        except OSError as exc:
            raise MmctlInputError(field, f"cannot read {str(path)!r}: {exc.strerror or exc}") from None
        if not rows:
            raise MmctlInputError(field, f"{str(path)!r} is empty; expected a header 'x,y' and waypoints")
        header = [c.strip().lower() for c in rows[0]]
        if "x" not in header or "y" not in header:
            raise MmctlInputError(field, f"{str(path)!r} must start with the header 'x,y', got {rows[0]}")
        ix, iy = header.index("x"), header.index("y")
        pts = []
        for lineno, row in enumerate(rows[1:], start=2):
            try:
                x, y = float(row[ix]), float(row[iy])
            except (IndexError, ValueError):
                message = f"{str(path)!r}, row {lineno}: expected two numbers x,y, got {row}"
                raise MmctlInputError(field, message) from None
            pts.append((x, y))
        try:
            return cls(pts, grid_size=grid_size)
        except MmctlInputError as exc:
            raise MmctlInputError(field, f"{str(path)!r}: {exc.message}") from None

    def _default_grid_size(self) -> int:
        return max(64, 8 * len(self.waypoints))

    def _check_size(self) -> int:
        return max(2048, 32 * len(self.waypoints))

    def _panels(self) -> np.ndarray:
        k = self._knots
        return np.sort(np.concatenate((k, 0.5 * (k[1:] + k[:-1]))))

    def _lam_label(self, lam: float) -> str:
        i = int(np.clip(np.searchsorted(self._knots, lam, side="right") - 1, 0, len(self.waypoints) - 1))
        return f"λ = {lam:.3g} (between waypoints[{i}] and waypoints[{(i + 1) % len(self.waypoints)}])"

    def _d012(self, lam):
        lam = lam % TWO_PI
        k = self._knots_list
        i = min(max(bisect.bisect_right(k, lam) - 1, 0), len(k) - 2)
        t = lam - k[i]
        c0x, c0y, c1x, c1y, c2x, c2y, c3x, c3y = self._seg_list[i]
        return (
            ((c0x * t + c1x) * t + c2x) * t + c3x,
            ((c0y * t + c1y) * t + c2y) * t + c3y,
            (3.0 * c0x * t + 2.0 * c1x) * t + c2x,
            (3.0 * c0y * t + 2.0 * c1y) * t + c2y,
            6.0 * c0x * t + 2.0 * c1x,
            6.0 * c0y * t + 2.0 * c1y,
        )

    def _d0123(self, lam):
        """sigma and its first three derivatives at one parameter, as 8 floats (sigma3 piecewise constant)."""
        lam_w = lam % TWO_PI
        k = self._knots_list
        i = min(max(bisect.bisect_right(k, lam_w) - 1, 0), len(k) - 2)
        c0x, c0y = self._seg_list[i][0], self._seg_list[i][1]
        return self._d012(lam) + (6.0 * c0x, 6.0 * c0y)

    def _derivs(self, lam, order):
        # Piecewise-cubic evaluation from the CubicSpline coefficients (all orders at once).
        lam = np.mod(lam, TWO_PI)
        k = self._knots
        i = np.clip(np.searchsorted(k, lam, side="right") - 1, 0, k.size - 2)
        t = (lam - k[i])[..., None]
        c = self._coef
        c0, c1, c2, c3 = c[0, i], c[1, i], c[2, i], c[3, i]
        out = [((c0 * t + c1) * t + c2) * t + c3]
        if order >= 1:
            out.append((3.0 * c0 * t + 2.0 * c1) * t + c2)
        if order >= 2:
            out.append(6.0 * c0 * t + 2.0 * c1)
        if order >= 3:
            out.append(6.0 * c0 + 0.0 * t)
        return tuple(out)
