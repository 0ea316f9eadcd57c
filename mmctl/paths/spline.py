"""A periodic cubic spline through waypoints (a list or a CSV file).
"""

from __future__ import annotations

import bisect
import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
from scipy.interpolate import CubicSpline

from mmctl.errors import MmctlInputError
from mmctl.paths._support import TWO_PI, _fmt_point, _segment_crossings
from mmctl.paths.base import ClosedCurve

__all__ = ["SplineCurve"]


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
