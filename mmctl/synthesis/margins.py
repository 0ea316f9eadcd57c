"""Loop margins at the subsystem input: gain, phase, delay and disk margins of
:math:`L(s) = -K (sI - A)^{-1} B` (python-control's negative-feedback convention).
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np

from mmctl.control.linear import subsystem_matrices
from mmctl.errors import MmctlInputError
from mmctl.synthesis.subsystems import _ZETA_PAIRS, _as_gain_matrix, _check_name, _is_pair_structured

__all__ = ["loop_transfer", "loop_margins"]


def loop_transfer(name: str, K, *, channel: int | None = None) -> control.StateSpace:
    """The loop broken at the input of subsystem ``name`` under :math:`v = K x`.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    K : array_like, shape (m, n)
        Gain in :math:`v = K x` (for ``zeta`` also the per-pair form ``[k0, k1]``).
    channel : int, optional
        Break only input ``channel`` with the other inputs closed (loop-at-a-time).  By
        default the whole input vector is broken (an m x m loop).

    Returns
    -------
    control.StateSpace
        :math:`L(s) = -K_i (sI - A - B_{\\bar\\imath} K_{\\bar\\imath})^{-1} b_i` (or the full
        :math:`-K (sI - A)^{-1} B`), in python-control's negative-feedback convention:
        the closed loop is stable iff ``control.feedback(L, 1)`` is.

    Examples
    --------
    >>> L = loop_transfer("xi", [-25, -10])      # (10 s + 25) / s^2
    >>> round(float(L(1j).real), 6)
    -25.0
    """
    A, B = subsystem_matrices(_check_name(name))
    K = _as_gain_matrix(name, K)
    m = B.shape[1]
    if channel is None:
        return control.ss(A, B, -K, np.zeros((m, m)))
    if not 0 <= channel < m:
        raise MmctlInputError("channel", f"the {name} subsystem has {m} input(s); got channel {channel}")
    others = [j for j in range(m) if j != channel]
    # Others closed: x' = (A + B_o K_o) x + b_i u_i, output -K_i x.
    A_i = A + B[:, others] @ K[others, :]
    return control.ss(A_i, B[:, [channel]], -K[[channel], :], np.zeros((1, 1)))


def _frequency_grid(L: control.StateSpace, closed_loop_poles: np.ndarray, wc: float) -> np.ndarray:
    # The loop's own frequencies: open-loop poles, zeros, closed-loop poles (where S - T
    # peaks) and the crossover; two decades either side, dense near lightly damped poles.
    freqs = [abs(p) for p in np.concatenate([np.linalg.eigvals(L.A), np.atleast_1d(L.zeros()), closed_loop_poles])]
    if np.isfinite(wc):
        freqs.append(wc)
    freqs = np.array([f for f in freqs if np.isfinite(f) and f > 1e-9]) if freqs else np.array([])
    if freqs.size == 0:
        freqs = np.array([1.0])
    grid = [np.geomspace(freqs.min() / 100.0, freqs.max() * 100.0, 1200)]
    for p in closed_loop_poles:
        wn = abs(p)
        if wn > 1e-9:
            width = max(-p.real, 1e-3 * wn)
            grid.append(np.linspace(max(wn - 10 * width, wn / 10), wn + 10 * width, 201))
    return np.unique(np.concatenate(grid))


def _disk_margin(L: control.StateSpace, omega: np.ndarray) -> tuple[float, float]:
    """Balanced disk margin of a SISO loop with ``control.disk_margins`` on ``omega``,
    refined on a fine grid around the worst frequency; returns ``(alpha, omega_worst)``."""
    dm = np.asarray(control.disk_margins(L, omega, skew=0.0, returnall=True)[0], dtype=float)
    k = int(np.argmin(dm))
    lo, hi = omega[max(k - 1, 0)], omega[min(k + 1, omega.size - 1)]
    if hi > lo:
        fine = np.linspace(lo, hi, 201)
        dm_fine = np.asarray(control.disk_margins(L, fine, skew=0.0, returnall=True)[0], dtype=float)
        j = int(np.argmin(dm_fine))
        if dm_fine[j] < dm[k]:
            return float(dm_fine[j]), float(fine[j])
    return float(dm[k]), float(omega[k])


def _siso_margins(L: control.StateSpace, closed_loop_poles: np.ndarray) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, _, _, wc, _ = control.stability_margins(L)
        _, pms, _, _, wcs, _ = control.stability_margins(L, returnall=True)
    gm, pm, wc = float(gm), float(pm), float(wc)
    pms, wcs = np.atleast_1d(np.asarray(pms, dtype=float)), np.atleast_1d(np.asarray(wcs, dtype=float))
    # Delay margin: a delay tau rotates L(j wc) by -wc tau, so tau = PM / wc at the worst crossover.
    delays = [np.deg2rad(p) / w if p > 0 else 0.0 for p, w in zip(pms, wcs) if w > 0]
    delay = float(min(delays)) if delays else math.inf
    omega = _frequency_grid(L, closed_loop_poles, wc)
    alpha, w_disk = _disk_margin(L, omega)
    # Balanced disk D(alpha, 0) = {(1 + d alpha/2)/(1 - d alpha/2): |d| <= 1} (Seiler et al. 2020):
    # gain interval [(1 - alpha/2)/(1 + alpha/2), (1 + alpha/2)/(1 - alpha/2)], phase 2 atan(alpha/2).
    dgm = (1 + alpha / 2) / (1 - alpha / 2) if alpha < 2 * (1 - 1e-9) else math.inf
    dpm = float(np.rad2deg(2 * np.arctan(alpha / 2)))
    return {
        "gm": gm if np.isfinite(gm) or gm == math.inf else math.nan,
        "pm": pm if np.isfinite(pm) else math.nan,
        "wc": wc if np.isfinite(wc) else math.nan,
        "delay_margin": delay,
        "disk_margin": alpha,
        "disk_gain_margin": dgm,
        "disk_phase_margin": dpm,
        "disk_margin_frequency": w_disk,
        "omega_range": (float(omega[0]), float(omega[-1])),
    }


def loop_margins(name: str, K) -> dict:
    """Margins of the loop broken at the input of subsystem ``name``.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    K : array_like, shape (m, n)
        Gain in :math:`v = K x`.

    Returns
    -------
    dict
        ``gm`` (factor), ``pm`` (deg), ``wc`` (rad/s), ``delay_margin`` (s),
        ``disk_margin`` (balanced :math:`\\alpha_{max}`), ``disk_gain_margin`` (factor),
        ``disk_phase_margin`` (deg), and ``channels`` (one such dict per input).
        Multi-input loops are analysed loop-at-a-time (each channel broken with the
        others closed) and the worst channel is reported; ``wc`` is the crossover of the
        channel with the smallest phase margin.  All ``nan`` if the closed loop is not
        asymptotically stable.

    Notes
    -----
    Gain and phase margins are ``control.stability_margins`` of :func:`loop_transfer`.
    The delay margin is :math:`\\min_k \\mathrm{PM}_k/\\omega_{c,k}` over all gain
    crossovers.  The disk margin is the balanced (skew :math:`\\sigma = 0`) one of
    Seiler, Packard and Gahinet, "An Introduction to Disk Margins", IEEE Control Systems
    Magazine 40(5), 2020:

    .. math:: \\alpha_{max} = \\frac{1}{\\| S - \\tfrac12 \\|_\\infty}
              = \\frac{2}{\\| S - T \\|_\\infty}, \\qquad S = (1 + L)^{-1},\\ T = 1 - S,

    computed with ``control.disk_margins`` on a grid built from the loop's poles, zeros,
    closed-loop poles and crossover (two decades beyond them, dense near lightly damped
    poles) and refined around the worst frequency.  The disk gain margin is
    :math:`(1 + \\alpha/2)/(1 - \\alpha/2)` and the disk phase margin
    :math:`2 \\arctan(\\alpha/2)`.  For the double integrator under
    :math:`K = [-k_0, -k_1]`, :math:`L = (k_1 s + k_0)/s^2` and
    :math:`\\alpha_{max} = 2 k_1 / \\sqrt{k_1^2 + 4 k_0}` (attained at
    :math:`\\omega^2 = k_0`).
    """
    A, B = subsystem_matrices(_check_name(name))
    K = _as_gain_matrix(name, K)
    m = B.shape[1]
    cl = np.linalg.eigvals(A + B @ K)
    keys = ("gm", "pm", "wc", "delay_margin", "disk_margin", "disk_gain_margin", "disk_phase_margin")
    if not np.max(cl.real) < 0:
        out = {k: math.nan for k in keys}
        out["channels"] = [dict(out) for _ in range(m)]
        return out
    if name == "zeta" and _is_pair_structured(K):
        # Decoupled pairs: channel i with the other closed is pair i's double integrator
        # (the other pair is neither reachable nor observable from it).
        pair_gains = [K[i, list(idx)] for i, idx in enumerate(_ZETA_PAIRS)]
        first = _siso_margins(loop_transfer("xi", pair_gains[0]), cl)
        channels = [first, first if np.array_equal(*pair_gains) else _siso_margins(loop_transfer("xi", pair_gains[1]), cl)]
        channels = [dict(c) for c in channels]
    else:
        channels = [_siso_margins(loop_transfer(name, K, channel=i if m > 1 else None), cl) for i in range(m)]
    worst_pm = min(range(m), key=lambda i: channels[i]["pm"])
    out = {k: min(c[k] for c in channels) for k in keys if k != "wc"}
    out["wc"] = channels[worst_pm]["wc"]
    out["channels"] = channels
    return out
