"""Free responses :math:`x(t) = e^{(A+BK)t} x_0` of a subsystem, and the settling time and
peak input over the vertices of an initial-error box.
"""

from __future__ import annotations

import math
from itertools import product

import numpy as np
import scipy.linalg

from mmctl.control.linear import subsystem_matrices
from mmctl.synthesis.subsystems import _as_gain_matrix, _check_name

__all__ = ["SETTLING_FRACTION", "free_response"]


#: Band of the settling time: the response stays within 2 % of the box for good.
SETTLING_FRACTION = 0.02


def free_response(name: str, K, x0, t) -> tuple[np.ndarray, np.ndarray]:
    """Free response of subsystem ``name`` under :math:`v = K x`: :math:`x(t) = e^{(A+BK)t} x_0`.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    K : array_like, shape (m, n)
    x0 : array_like, shape (..., n)
        Initial errors (batch first).
    t : array_like, shape (T,)
        Times (s).

    Returns
    -------
    x : ndarray, shape (..., T, n)
    v : ndarray, shape (..., T, m)
        :math:`v(t) = K x(t)`.

    Notes
    -----
    Exact (matrix exponential), so it serves as the reference simulation of the linear
    subsystem; the full closed loop is simulated elsewhere.
    """
    A, B = subsystem_matrices(_check_name(name))
    K = _as_gain_matrix(name, K)
    return _free_response(A + B @ K, K, np.asarray(x0, dtype=float), np.asarray(t, dtype=float))


def _free_response(Acl, K, x0, t):
    # x(t) = expm(Acl t) x0.  On a uniform grid by exact steps x_{k+1} = expm(Acl dt) x_k
    # (two levels, blocks of M steps, so only ~2 sqrt(T) matrix products), else batched expm.
    uniform = t.size > 2 and t[0] == 0 and t[1] > 0 and np.allclose(
        t, t[1] * np.arange(t.size), rtol=0, atol=1e-12 * abs(t[-1]))
    if uniform:
        n, T = Acl.shape[0], t.size
        M = int(math.ceil(math.sqrt(T)))
        Phi = scipy.linalg.expm(Acl * t[1])
        powers = np.empty((M, n, n))
        powers[0] = np.eye(n)
        for r in range(1, M):
            powers[r] = Phi @ powers[r - 1]
        PhiM = Phi @ powers[M - 1]
        blocks = int(math.ceil(T / M))
        starts = np.empty(x0.shape[:-1] + (blocks, n))
        starts[..., 0, :] = x0
        for q in range(1, blocks):
            starts[..., q, :] = starts[..., q - 1, :] @ PhiM.T
        x = np.einsum("rij,...qj->...qri", powers, starts).reshape(x0.shape[:-1] + (blocks * M, n))[..., :T, :]
    else:
        Phi = scipy.linalg.expm(Acl[None, :, :] * t[:, None, None])  # (T, n, n)
        x = np.einsum("tij,...j->...ti", Phi, x0)
    v = np.einsum("ij,...tj->...ti", K, x)
    return x, v


def _box_vertices(box: np.ndarray) -> np.ndarray:
    signs = np.array(list(product((1.0, -1.0), repeat=box.size)))
    return np.unique(signs * box[None, :], axis=0)


def _box_metrics(A, B, K, box) -> dict:
    """Settling time and peak input over the free responses from the box vertices."""
    Acl = A + B @ K
    poles = np.linalg.eigvals(Acl)
    vertices = _box_vertices(box)
    if not np.max(poles.real) < 0:
        return {"settling_time": math.inf, "peak_input": math.inf,
                "worst_vertex_settling": None, "worst_vertex_peak": None}
    sigma = -np.max(poles.real)
    fastest = np.max(np.abs(poles))
    # Horizon: 40 slowest time constants covers repeated poles (t^k e^{-sigma t}) and overshoot.
    horizon = 40.0 / sigma
    # Uniform grid resolving the fastest pole (20 points per time constant, within limits).
    steps = int(np.clip(math.ceil(20 * horizon * fastest), 4000, 400000))
    t = np.linspace(0.0, horizon, steps + 1)
    x, v = _free_response(Acl, K, vertices, t)  # (V, T, n), (V, T, m)
    peak_state = np.max(np.abs(x), axis=(0, 1))
    # 2 % band of each state: of its box half-width (or of its peak when the width is 0).
    band = SETTLING_FRACTION * np.where(box > 0, box, peak_state)
    band = np.where(band > 0, band, np.inf)
    ratio = np.max(np.abs(x) / band, axis=-1)  # (V, T): > 1 outside the band
    dt = t[1]
    # Refinement between grid points: exact responses on a 2000-step subgrid.
    sub = np.linspace(0.0, dt, 2001)
    settling = np.zeros(len(vertices))
    # Envelope: the last exit from the band, between t_k and t_k+1 (one batched subgrid).
    last = np.array([np.nonzero(row > 1.0)[0][-1] if np.any(row > 1.0) else -1 for row in ratio])
    refine = np.nonzero((last >= 0) & (last + 1 < t.size))[0]
    settling[(last >= 0) & (last + 1 >= t.size)] = math.inf
    if refine.size:
        xs, _ = _free_response(Acl, K, x[refine, last[refine]], sub)  # (R, S, n)
        r = np.max(np.abs(xs) / band, axis=-1) - 1.0
        for row, j in zip(r, refine):
            i = min(int(np.nonzero(row > 0)[0][-1]) if np.any(row > 0) else 0, sub.size - 2)
            frac = row[i] / (row[i] - row[i + 1]) if row[i] > row[i + 1] else 0.0
            settling[j] = t[last[j]] + sub[i] + frac * (sub[i + 1] - sub[i])
    absv = np.abs(v)
    jv, kv, iv = np.unravel_index(int(np.argmax(absv)), absv.shape)
    peak = float(absv[jv, kv, iv])
    k0 = max(kv - 1, 0)
    if k0 + 1 < t.size:
        _, vs = _free_response(Acl, K, x[jv, k0], np.linspace(0.0, 2 * dt, 4001))
        peak = max(peak, float(np.max(np.abs(vs[:, iv]))))
    js = int(np.argmax(settling))
    return {"settling_time": float(settling[js]), "peak_input": peak,
            "worst_vertex_settling": vertices[js].copy(), "worst_vertex_peak": vertices[jv].copy()}
