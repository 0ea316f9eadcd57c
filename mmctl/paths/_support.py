"""What the curves and the projection share: the period of :math:`S^1`, plane-vector helpers,
the polyline self-intersection test and the checks of constructor arguments.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from mmctl.errors import MmctlInputError

__all__ = ["TWO_PI", "wrap_to_period"]


#: The period of the parameter, :math:`\lambda \in S^1 = [0, 2\pi)`.
TWO_PI = 2.0 * math.pi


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
