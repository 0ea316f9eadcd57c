"""The closest-point projection :math:`\\varpi(p) = \\arg\\min_\\lambda \\|p - \\sigma(\\lambda)\\|`, Eq. (3.7).

:class:`Projection` is its result; :class:`ProjectionEngine` the algorithm (a global grid
search refined by safeguarded Newton, a certified warm start, and a scalar twin for one
point), mixed into every :class:`~mmctl.paths.base.ClosedCurve`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mmctl.errors import MmctlInputError
from mmctl.paths._support import TWO_PI, _cross, _dot, wrap_to_period

__all__ = ["Projection", "ProjectionEngine", "build_grid"]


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
    Q: np.ndarray  # (3, 2 (N + 1)), single-point search, see build_grid


def build_grid(derivs, N: int) -> _Grid:
    """Samples of a curve on a uniform grid of ``N`` points of :math:`S^1`, cached for :meth:`ProjectionEngine.project`.

    Parameters
    ----------
    derivs : callable
        ``derivs(lam, order)`` returns ``(sigma, sigma', ...)`` at ``lam``, each ``(..., 2)``.
    N : int
        Grid size.
    """
    glam = np.arange(N) * (TWO_PI / N)
    g0, g1 = derivs(glam, 1)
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
    return grid


class ProjectionEngine:
    """The closest-point projection :math:`\\varpi`, Eq. (3.7), of a :class:`~mmctl.paths.base.ClosedCurve`.

    A mixin of :class:`~mmctl.paths.base.ClosedCurve`: it reads the curve's ``_derivs`` and
    ``_d012``, the grid ``_grid`` (:func:`build_grid`) and the geometry ``_geom`` (orientation,
    size, derivative bounds) that the curve caches at construction.
    """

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
