"""The controller's domain along a run: the decoupling determinant, its singular set, the domain W.

:func:`domain_along_run` reads a simulated run: the decoupling determinant (ERRATA 4), the
distance to its singular set :math:`\\ell_1\\cos y_4 + \\ell_2\\cos(y_3 + y_4) = 0`
(:func:`singular_set_distance`), and membership of the domain :math:`W` of Prop. 3.2.1 (an
intersection, ERRATA 8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from mmctl import model

__all__ = ["singular_set_distance", "DomainReport", "domain_along_run"]

TWO_PI = 2.0 * math.pi


def _singular_samples(l1, l2, n=4096):
    """Points (y3, y4) of the singular set l1 cos y4 + l2 cos(y3 + y4) = 0 (both parametrizations)."""
    s = np.arange(n) * (TWO_PI / n)
    pts = []
    # by a = y4: cos(b) = -l1 cos a / l2
    c = -l1 * np.cos(s) / l2
    ok = np.abs(c) <= 1
    for sign in (1.0, -1.0):
        b = sign * np.arccos(np.clip(c[ok], -1, 1))
        pts.append(np.stack([b - s[ok], s[ok]], axis=-1))
    # by b = y3 + y4: cos(a) = -l2 cos b / l1
    c = -l2 * np.cos(s) / l1
    ok = np.abs(c) <= 1
    for sign in (1.0, -1.0):
        a = sign * np.arccos(np.clip(c[ok], -1, 1))
        pts.append(np.stack([s[ok] - a, a], axis=-1))
    P = np.concatenate(pts)
    return np.mod(P, TWO_PI)


def singular_set_distance(y3, y4, l1, l2) -> np.ndarray:
    """Distance [rad] in the :math:`(y_3, y_4)` torus to the singular set :math:`\\ell_1\\cos y_4 + \\ell_2\\cos(y_3+y_4) = 0`.

    ERRATA 4: :math:`\\det dh_q G = -(\\ell_1\\cos y_4 + \\ell_2\\cos(y_3 + y_4))`.  The nearest of
    a dense sampling of the set (periodic k-d tree), refined by projecting onto the
    set's normal there (error below 1e-6 rad away from the set's crossing points).
    """
    from scipy.spatial import cKDTree

    y = np.stack(np.broadcast_arrays(np.asarray(y3, dtype=float), np.asarray(y4, dtype=float)), axis=-1)
    P = _singular_samples(l1, l2)
    tree = cKDTree(np.minimum(P, np.nextafter(TWO_PI, 0.0)), boxsize=TWO_PI)
    flat = np.mod(y.reshape(-1, 2), TWO_PI)
    flat = np.minimum(flat, np.nextafter(TWO_PI, 0.0))
    dist, idx = tree.query(flat)
    S = P[idx]
    d = (flat - S + math.pi) % TWO_PI - math.pi
    # normal of F = l1 cos y4 + l2 cos(y3 + y4) at the sample
    g3 = -l2 * np.sin(S[:, 0] + S[:, 1])
    g4 = -l1 * np.sin(S[:, 1]) + g3
    gn = np.hypot(g3, g4)
    ok = gn > 1e-3 * (l1 + l2)
    proj = np.abs(d[:, 0] * g3 + d[:, 1] * g4) / np.where(ok, gn, 1.0)
    out = np.where(ok, np.minimum(proj, dist), dist)
    return out.reshape(y.shape[:-1])


@dataclass(frozen=True)
class DomainReport:
    """The run against the singular set of the decoupling matrix and the domain W of Prop. 3.2.1.

    Attributes
    ----------
    timeseries : pandas.DataFrame
        ``t, det_task`` (ERRATA 4), ``det_decoupling`` (:math:`\\det A_{PF}`),
        ``dist_singular`` [rad], ``w_margin`` (:math:`\\pi/2 - \\max(|y_4|, |y_3 + y_4|)`),
        ``margin, second_gap`` (the projection's, i.e. :math:`U`), ``in_W``.
    summary : dict
        ``min_abs_det_task, t_min_det_task, min_abs_det_decoupling, min_dist_singular,
        t_min_dist_singular, stayed_in_W, fraction_in_W, first_exit_W, run_status, run_reason``.
    """

    timeseries: pd.DataFrame
    summary: dict

    def lines(self) -> list[str]:
        """The summary as printable lines."""
        s = self.summary
        out = [
            f"run        {s['run_status']}" + (f" ({s['run_reason']})" if s["run_reason"] else ""),
            f"min |det dh_q G| = {s['min_abs_det_task']:.6g} at t = {s['t_min_det_task']:.4g} s (ERRATA 4: -(l1 cos y4 + l2 cos(y3+y4)))",
            f"min |det A_PF|   = {s['min_abs_det_decoupling']:.6g}",
            f"min distance to the singular set l1 cos y4 + l2 cos(y3+y4) = 0: {s['min_dist_singular']:.6g} rad at t = {s['t_min_dist_singular']:.4g} s",
            f"stayed in W (Prop. 3.2.1, ERRATA 8: intersection): {s['stayed_in_W']}  "
            f"(fraction of samples in W {s['fraction_in_W']:.4f}"
            + (f", first exit at t = {s['first_exit_W']:.4g} s" if s["first_exit_W"] == s["first_exit_W"] else "")
            + ")",
        ]
        if not s["stayed_in_W"] and s["min_dist_singular"] > 0.05:
            out.append("note: W is a sufficient condition (Lemma 3.2.3); the decoupling matrix stayed non-singular")
        return out


def domain_along_run(loop, result) -> DomainReport:
    """The decoupling determinant, its singular set and the domain W along a simulated run.

    Parameters
    ----------
    loop : ClosedLoop
    result : SimulationResult

    Notes
    -----
    :math:`W = h^{-1}(U \\times S^1 \\times S^1) \\cap \\{|\\theta_1 - \\theta_h| < \\pi/2,
    |\\theta_2 + \\theta_1 - \\theta_h| < \\pi/2\\}` (Prop. 3.2.1 with ERRATA 8); :math:`U` is
    where the projection is unique and smooth (``margin > 0``, ``second_gap > 0``).
    """
    ts = result.timeseries
    params = loop.controller.params
    sig = loop.controller_signals(result.states)
    det_dec = np.linalg.det(sig.decoupling)
    y3, y4 = ts["y3"].to_numpy(), ts["y4"].to_numpy()
    dist = singular_set_distance(y3, y4, params.l1, params.l2)
    w_margin = math.pi / 2 - np.maximum(np.abs(model.wrap_angle(y4)), np.abs(model.wrap_angle(y3 + y4)))
    in_U = (ts["margin"].to_numpy() > 0) & (ts["second_gap"].to_numpy() > 0)
    in_W = in_U & (w_margin > 0)
    t = ts["t"].to_numpy()
    out = pd.DataFrame({
        "t": t, "det_task": ts["det_task"].to_numpy(), "det_decoupling": det_dec, "dist_singular": dist,
        "w_margin": w_margin, "margin": ts["margin"].to_numpy(), "second_gap": ts["second_gap"].to_numpy(),
        "in_W": in_W,
    })
    i_det = int(np.argmin(np.abs(out["det_task"])))
    i_dist = int(np.argmin(dist))
    exits = np.flatnonzero(~in_W)
    summary = {
        "min_abs_det_task": float(np.abs(out["det_task"]).min()),
        "t_min_det_task": float(t[i_det]),
        "min_abs_det_decoupling": float(np.abs(det_dec).min()),
        "min_dist_singular": float(dist.min()),
        "t_min_dist_singular": float(t[i_dist]),
        "stayed_in_W": bool(in_W.all()),
        "fraction_in_W": float(in_W.mean()),
        "first_exit_W": float(t[exits[0]]) if exits.size else float("nan"),
        "run_status": result.status,
        "run_reason": result.reason,
    }
    return DomainReport(timeseries=out, summary=summary)
