"""Gain synthesis for the linear subsystems of the feedback-linearized loop.

The input-output linearization (3.10) leaves the linear subsystems of Eq. (3.18)/(3.20)
(see :mod:`mmctl.control.linear`): ``xi`` and ``tangential`` (double integrators),
``tangential-velocity`` (single integrator, Remark 3.2.3) and ``zeta`` (two double
integrators on :math:`(y_3, \\dot y_3)` and :math:`(y_4, \\dot y_4)`).  Their gains
``F_t``, ``F_k``, ``F_zeta`` of Eq. (3.22)/(3.23) are left to the user; Sec. 3.3 names
pole placement and LQR.  This module designs them three ways,

* :func:`place_poles` (any self-conjugate set, repeated poles included) and
  :func:`poles_from_damping` (damping ratio and natural frequency),
* :func:`lqr_design` (``control.lqr``),
* :func:`lmi_design` (largest guaranteed decay rate under an input bound, by the
  invariant-ellipsoid LMIs and bisection, with cvxpy),

and reports for every design (a :class:`Design`) the closed-loop poles, damping ratios,
natural frequencies, the 2 % settling time and the peak input from the worst vertex of an
initial-error box, and the margins of the loop broken at the subsystem input.

Sign convention
---------------
A gain ``K`` (shape ``(m, n)``) enters as :math:`v = K x` (the thesis's
:math:`v_t = F_t \\xi`), so stabilizing gains have negative entries: poles
:math:`(-5, -5)` give ``F_t = [-25, -10]``, the thesis's printed "[25 10]" (ERRATA).
Broken at the subsystem input, the loop in python-control's negative-feedback
convention (the closed loop is :math:`u = -L u`) is

.. math:: L(s) = -K (sI - A)^{-1} B,

which is what :func:`loop_transfer` returns and what the margins are computed on.

State orderings
---------------
``zeta`` is ordered :math:`\\zeta = (y_3, y_4, \\dot y_3, \\dot y_4)` as in Eq. (3.18d) and
:func:`mmctl.control.linear.subsystem_matrices`; ``Design.K`` uses that ordering.  The
thesis *prints* ``F_zeta`` on the pairs, i.e. on :math:`(y_3, \\dot y_3, y_4, \\dot y_4)`
("[9 6 0 0; 0 0 9 6]"); :func:`thesis_layout` and the ``gains`` column of
:func:`designs_to_dataframe` use that layout and say so.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from itertools import product

import control
import numpy as np
import pandas as pd
import scipy.linalg

from mmctl.control.linear import SUBSYSTEMS, Gains, subsystem_matrices, zeta_gain_matrix
from mmctl.errors import MmctlInputError

__all__ = [
    "Design",
    "subsystem",
    "loop_transfer",
    "loop_margins",
    "free_response",
    "analyze_gain",
    "place_poles",
    "poles_from_damping",
    "lqr_design",
    "lmi_design",
    "design_from_spec",
    "check_gains",
    "thesis_layout",
    "designs_to_dataframe",
    "gains_to_toml",
    "DATAFRAME_COLUMNS",
    "SETTLING_FRACTION",
]

#: Band of the settling time: the response stays within 2 % of the box for good.
SETTLING_FRACTION = 0.02

#: Columns of :func:`designs_to_dataframe` (and of the CSV written by ``mmctl gains``).
DATAFRAME_COLUMNS = (
    "subsystem", "method", "gains", "poles", "damping", "wn", "settling_time",
    "gm", "pm", "delay_margin", "disk_margin", "peak_input", "wc",
)

_STATE_NAMES = {
    "xi": (("xi1", "xi2"), ("v_t",)),
    "tangential": (("e1", "e2"), ("v_k",)),
    "tangential-velocity": (("eta2_error",), ("v_k",)),
    "zeta": (("y3", "y4", "y3_dot", "y4_dot"), ("v_zeta[0]", "v_zeta[1]")),
}

# Indices of the pairs (y3, y3_dot) and (y4, y4_dot) in zeta = (y3, y4, y3_dot, y4_dot).
_ZETA_PAIRS = ((0, 2), (1, 3))
# Permutation from zeta = (y3, y4, y3_dot, y4_dot) to the thesis's pair ordering.
_ZETA_TO_PAIRS = (0, 2, 1, 3)

# A pole is real when its imaginary part is below this fraction of its modulus; repeated
# poles are computed by eig only to ~sqrt(machine epsilon), so cleaner output needs it.
_IMAG_TOL = 1e-6


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class Design:
    """A gain for one linear subsystem and what it achieves.

    Attributes
    ----------
    subsystem : str
        One of :data:`mmctl.control.linear.SUBSYSTEMS`.
    method : str
        ``"poles"``, ``"lqr"``, ``"lmi"`` or ``"given"`` (gains checked, not designed).
    K : ndarray, shape (m, n)
        Gain in :math:`v = K x` (signs included).
    poles : ndarray, shape (n,)
        Eigenvalues of :math:`A + BK`, sorted by real then imaginary part.
    damping, wn : ndarray, shape (n,)
        Damping ratio :math:`-\\mathrm{Re}\\,p/|p|` and natural frequency :math:`|p|` (rad/s)
        of each pole (``nan`` damping for a pole at 0).
    settling_time : float
        2 % settling time (s) of the free response from the worst vertex of the box
        (see :func:`analyze_gain`); ``inf`` if the loop is not asymptotically stable.
    peak_input : float
        :math:`\\max_{t, i} |v_i(t)|` over the free responses from the box vertices.
    gm : float
        Gain margin (factor, not dB) as ``control.stability_margins`` reports it.
    pm : float
        Phase margin (deg).
    delay_margin : float
        Delay margin (s): :math:`\\min_k \\mathrm{PM}_k / \\omega_{c,k}` over the gain
        crossovers.
    disk_margin : float
        Balanced (skew 0) disk margin :math:`\\alpha_{max}`.
    wc : float
        Gain-crossover frequency (rad/s) at which ``pm`` is attained.
    extra : dict
        Method-specific data: requested poles and algorithm, ``Q``/``R``/Riccati ``S``,
        the LMI solver, status, ``alpha`` and certificate ``P``, per-channel margins,
        disk gain/phase margins, worst vertices.

    Notes
    -----
    For ``zeta`` (two inputs) the margins are loop-at-a-time: channel ``i`` is broken
    with the other channel closed, and the reported figures are the worst over the
    channels (``extra["channels"]`` has each).  Margins of a loop that is not
    asymptotically stable are ``nan``.
    """

    subsystem: str
    method: str
    K: np.ndarray
    poles: np.ndarray
    damping: np.ndarray
    wn: np.ndarray
    settling_time: float
    peak_input: float
    gm: float
    pm: float
    delay_margin: float
    disk_margin: float
    wc: float
    extra: dict = field(default_factory=dict)

    @property
    def stable(self) -> bool:
        """Whether all closed-loop poles are in the open left half-plane."""
        return bool(np.max(self.poles.real) < 0)


# ----------------------------------------------------------------------------- subsystems
def _check_name(name: str) -> str:
    if name not in SUBSYSTEMS:
        raise MmctlInputError("subsystem", f"unknown subsystem {name!r}; expected one of {', '.join(SUBSYSTEMS)}")
    return name


def subsystem(name: str) -> control.StateSpace:
    """A linear subsystem of Eq. (3.18)/(3.20) as a python-control ``StateSpace``.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}

    Returns
    -------
    control.StateSpace
        :math:`\\dot x = A x + B v`, :math:`y = x` (the outputs are the full state, so
        ``control.feedback`` with a static gain reproduces the state feedback).  States and
        inputs are named (``xi1, xi2`` / ``v_t``; ``e1, e2`` / ``v_k``;
        ``eta2_error`` / ``v_k``; ``y3, y4, y3_dot, y4_dot`` / ``v_zeta[0], v_zeta[1]``).

    Notes
    -----
    With :math:`v = K x` the loop broken at the input is
    :math:`L(s) = -K (sI - A)^{-1} B` in python-control's negative-feedback convention;
    see :func:`loop_transfer`.

    Examples
    --------
    >>> sys = subsystem("xi")
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (2, 1, 2)
    """
    A, B = subsystem_matrices(_check_name(name))
    states, inputs = _STATE_NAMES[name]
    return control.ss(A, B, np.eye(A.shape[0]), np.zeros((A.shape[0], B.shape[1])),
                      states=list(states), inputs=list(inputs), outputs=list(states), name=name)


def _as_gain_matrix(name: str, K) -> np.ndarray:
    A, B = subsystem_matrices(name)
    n, m = B.shape
    K = _float_array(K, "K")
    if name == "zeta" and K.shape == (2,):
        K = zeta_gain_matrix(K)
    if K.size == m * n and K.ndim <= 2 and (K.ndim < 2 or K.shape == (m, n)):
        K = K.reshape(m, n)
    if K.shape != (m, n):
        raise MmctlInputError("K", f"the {name} subsystem takes a gain of shape ({m}, {n}), got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise MmctlInputError("K", "must be finite")
    return K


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


def _is_pair_structured(K: np.ndarray) -> bool:
    """Whether the 2x4 zeta gain has no cross terms between the pairs."""
    return bool(np.all(K[0, [1, 3]] == 0) and np.all(K[1, [0, 2]] == 0))


# ----------------------------------------------------------------------------- responses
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


def _sort_poles(p: np.ndarray) -> np.ndarray:
    """Sort by real part, then imaginary part, treating real parts equal to 1e-9 as equal."""
    p = np.asarray(p, dtype=complex)
    scale = max(1.0, float(np.max(np.abs(p)))) if p.size else 1.0
    key_re = np.round(p.real / (1e-9 * scale))
    return p[np.lexsort((p.imag, key_re))]


def _clean_poles(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=complex)
    p = np.where(np.abs(p.imag) <= _IMAG_TOL * np.maximum(1.0, np.abs(p)), p.real + 0j, p)
    return _sort_poles(p)


def _float_array(value, field: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise MmctlInputError(field, f"expected numbers, got {value!r}") from None


def _validate_box(name: str, box, field: str = "box") -> np.ndarray:
    A, _ = subsystem_matrices(name)
    n = A.shape[0]
    if box is None:
        return np.ones(n)
    b = np.atleast_1d(_float_array(box, field)).reshape(-1)
    if name == "zeta" and b.size == 2:
        # Per pair (position, velocity) -> zeta = (y3, y4, y3_dot, y4_dot).
        b = np.array([b[0], b[0], b[1], b[1]])
    if b.size != n:
        expected = f"{n} entries" + (" (or 2, per pair)" if name == "zeta" else "")
        raise MmctlInputError(field, f"the {name} subsystem has {n} states: expected {expected}, got {b.size}")
    if not np.all(np.isfinite(b)) or np.any(b < 0) or not np.any(b > 0):
        raise MmctlInputError(field, f"half-widths must be finite, >= 0 and not all 0; got {b.tolist()}")
    return b


def analyze_gain(name: str, K, *, method: str = "given", box=None, extra: dict | None = None) -> Design:
    """Evaluate a gain on subsystem ``name``: poles, time-domain figures, margins.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    K : array_like, shape (m, n)
        Gain in :math:`v = K x` (for ``zeta`` also the per-pair ``[k0, k1]``).
    method : str, optional
        Recorded in the result (default ``"given"``).
    box : array_like, shape (n,), optional
        Half-widths of the initial-error box (for ``zeta`` also 2 entries, per pair
        (position, velocity)).  Default: all ones.
    extra : dict, optional
        Merged into :attr:`Design.extra`.

    Returns
    -------
    Design

    Notes
    -----
    The free responses :math:`x(t) = e^{(A+BK)t} x_0` from every vertex :math:`x_0` of the
    box are computed exactly (matrix exponential steps) on a uniform grid over 40 slowest
    time constants (20 points per fastest time constant, 4000 to 400 000 points).  The settling time of a
    response is the last time it is outside the 2 % band, i.e. the time after which
    :math:`|x_i(t)| \\le 0.02\\, b_i` for every state ``i`` for good (the envelope; a
    zero-width state uses 2 % of its peak), located on a 2000-step subgrid of the last grid
    interval and interpolated; the reported figure is that of the worst vertex
    (``extra["worst_vertex_settling"]``).  ``peak_input`` is the largest :math:`|v_i(t)|`
    over all vertices and times, refined the same way.  Margins: :func:`loop_margins`.
    """
    A, B = subsystem_matrices(_check_name(name))
    K = _as_gain_matrix(name, K)
    b = _validate_box(name, box)
    poles = _clean_poles(np.linalg.eigvals(A + B @ K))
    wn = np.abs(poles)
    with np.errstate(invalid="ignore", divide="ignore"):
        damping = np.where(wn > 0, -poles.real / np.where(wn > 0, wn, 1.0), np.nan)
    metrics = _box_metrics(A, B, K, b)
    margins = loop_margins(name, K)
    info = dict(extra or {})
    info.update({
        "box": b,
        "channels": margins["channels"],
        "disk_gain_margin": margins["disk_gain_margin"],
        "disk_phase_margin": margins["disk_phase_margin"],
        "worst_vertex_settling": metrics["worst_vertex_settling"],
        "worst_vertex_peak": metrics["worst_vertex_peak"],
    })
    return Design(
        subsystem=name, method=method, K=K, poles=poles, damping=damping, wn=wn,
        settling_time=metrics["settling_time"], peak_input=metrics["peak_input"],
        gm=margins["gm"], pm=margins["pm"], delay_margin=margins["delay_margin"],
        disk_margin=margins["disk_margin"], wc=margins["wc"], extra=info,
    )


# ----------------------------------------------------------------------------- poles
def _validate_poles(values, count: int, field: str = "poles") -> np.ndarray:
    try:
        p = np.atleast_1d(np.asarray([complex(v) for v in np.atleast_1d(np.asarray(values, dtype=object)).reshape(-1)]))
    except (TypeError, ValueError) as exc:
        raise MmctlInputError(field, f"poles must be numbers (complex as '-1+2j'); {exc}") from None
    if p.size != count:
        raise MmctlInputError(field, f"expected {count} poles, got {p.size}")
    if not np.all(np.isfinite(p)):
        raise MmctlInputError(field, "poles must be finite")
    # Self-conjugate: pair every complex pole with a conjugate partner, then make them exact.
    out, pending = [], list(p)
    while pending:
        q = pending.pop(0)
        if abs(q.imag) <= _IMAG_TOL * max(1.0, abs(q)):
            out.append(complex(q.real, 0.0))
            continue
        j = min(range(len(pending)), key=lambda i: abs(pending[i] - q.conjugate()), default=None)
        if j is None or abs(pending[j] - q.conjugate()) > 1e-9 * max(1.0, abs(q)):
            raise MmctlInputError(field, f"the pole set is not self-conjugate: {q:.6g} has no conjugate partner")
        pending.pop(j)
        out += [complex(q.real, abs(q.imag)), complex(q.real, -abs(q.imag))]
    return _sort_poles(np.array(out))


def _check_stable_request(poles: np.ndarray, allow_unstable: bool, field: str = "poles"):
    if not allow_unstable and np.max(poles.real) >= 0:
        shown = ", ".join(_fmt_number(q) for q in poles)
        raise MmctlInputError(
            field,
            f"requested poles {shown} are not all in the open left half-plane; "
            "pass --allow-unstable (allow_unstable=True) to design them anyway",
        )


def _multiplicity(poles: np.ndarray) -> int:
    tol = 1e-9 * max(1.0, float(np.max(np.abs(poles))))
    return max(int(np.sum(np.abs(poles - q) <= tol)) for q in poles)


def _controllability_indices(A: np.ndarray, B: np.ndarray) -> list[int]:
    """Controllability indices by the crate search of b_1, ..., b_m, A b_1, ... (Luenberger 1967)."""
    n, m = B.shape
    mu, active, basis = [0] * m, [True] * m, np.zeros((n, 0))
    AkB = B.copy()
    for _ in range(n):
        for i in range(m):
            if not active[i]:
                continue
            cand = np.column_stack([basis, AkB[:, i]])
            if np.linalg.matrix_rank(cand, tol=1e-9 * max(1.0, np.linalg.norm(cand))) == cand.shape[1]:
                basis, mu[i] = cand, mu[i] + 1
            else:
                active[i] = False
        AkB = A @ AkB
    if sum(mu) != n:
        raise MmctlInputError("poles", "the subsystem is not controllable")
    return mu


def _partition_poles(poles: np.ndarray, sizes: list[int]) -> list[list[complex]] | None:
    """Split a self-conjugate set into self-conjugate groups of the given sizes, spreading
    copies of a repeated pole over different groups; ``None`` if impossible."""
    pairs = [q for q in poles if q.imag > 0]
    reals = [q for q in poles if q.imag == 0]
    groups = [[] for _ in sizes]
    room = list(sizes)

    def pick(q, need):
        cands = [i for i in range(len(sizes)) if room[i] >= need]
        if not cands:
            return None
        # Prefer a group without this pole (keeps the repeated pole non-defective), then most room.
        return max(cands, key=lambda i: (not any(abs(g - q) < 1e-12 for g in groups[i]), room[i]))

    for q in pairs:
        i = pick(q, 2)
        if i is None:
            return None
        groups[i] += [q, q.conjugate()]
        room[i] -= 2
    for q in reals:
        i = pick(q, 1)
        groups[i].append(q)
        room[i] -= 1
    return groups


def _place_chains(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> np.ndarray | None:
    """Multi-input placement through the Luenberger controller form (Luenberger 1967):
    decouple the integrator chains of lengths mu_i and give chain i its own polynomial.

    Returns K with eig(A + B K) = poles, or None if the poles cannot be split into
    self-conjugate groups of sizes mu_i."""
    n, m = B.shape
    mu = _controllability_indices(A, B)
    groups = _partition_poles(poles, mu)
    if groups is None:
        return None
    # C = [b_1, A b_1, ..., A^{mu_1-1} b_1, b_2, ...];  q_i = row sigma_i of C^{-1}.
    C = np.column_stack([np.linalg.matrix_power(A, k) @ B[:, i] for i in range(m) for k in range(mu[i])])
    Cinv = np.linalg.inv(C)
    sigma = np.cumsum(mu) - 1
    q = [Cinv[s] for s in sigma]
    # z = T x with z_i = (q_i x, q_i A x, ..., q_i A^{mu_i-1} x): chains z_ij' = z_i,j+1.
    T = np.vstack([q[i] @ np.linalg.matrix_power(A, k) for i in range(m) for k in range(mu[i])])
    # Chain ends: z_i,last' = N x + M u  (M unit upper triangular).
    M = np.vstack([q[i] @ np.linalg.matrix_power(A, mu[i] - 1) @ B for i in range(m)])
    N = np.vstack([q[i] @ np.linalg.matrix_power(A, mu[i]) for i in range(m)])
    # Desired chain polynomials s^mu_i + a_i,mu_i-1 s^{mu_i-1} + ... + a_i,0.
    G = np.zeros((m, n))
    offset = 0
    for i in range(m):
        coeffs = np.real(np.poly(groups[i]))  # [1, a_{mu-1}, ..., a_0]
        G[i, offset:offset + mu[i]] = coeffs[1:][::-1]
        offset += mu[i]
    # u = M^{-1} (-N x - G z) = K x.
    return -np.linalg.solve(M, N + G @ T)


def _place_cyclic(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Cyclic design: a fixed pre-feedback K0 makes (A + B K0, B g) controllable, then
    Ackermann on that single input (Chen, Linear System Theory and Design, Sec. 8.3)."""
    n, m = B.shape
    rng = np.random.default_rng(0)
    best, best_cond = None, math.inf
    for _ in range(20):
        K0 = rng.standard_normal((m, n))
        g = rng.standard_normal(m)
        A1, b = A + B @ K0, (B @ g)[:, None]
        cond = np.linalg.cond(control.ctrb(A1, b))
        if cond < best_cond:
            best, best_cond = (K0, g, A1, b), cond
    K0, g, A1, b = best
    k = -np.atleast_2d(np.asarray(control.acker(A1, b, poles), dtype=float))
    return K0 + g[:, None] @ k


def _placement_error(A: np.ndarray, B: np.ndarray, K: np.ndarray, poles: np.ndarray) -> float:
    """Relative error of the characteristic polynomial of A + B K (well conditioned for
    repeated poles, unlike the eigenvalues themselves)."""
    if not np.all(np.isfinite(K)):
        return math.inf
    want = np.real(np.poly(poles))
    got = np.real(np.poly(A + B @ K))
    return float(np.max(np.abs(got - want)) / max(1.0, np.max(np.abs(want))))


def _place(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> tuple[np.ndarray, str]:
    """K (v = K x) with eig(A + B K) = poles, and the algorithm used.

    Tries, in order, Tits-Yang (if no pole is repeated more than rank(B) times),
    Ackermann (single input), Luenberger chains and the cyclic design, keeping the first
    whose characteristic polynomial matches to 1e-8."""
    m = B.shape[1]
    candidates = []
    if _multiplicity(poles) <= np.linalg.matrix_rank(B):
        # Tits-Yang robust placement; control.place returns K' for u = -K' x.
        def tits_yang():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return -np.asarray(control.place(A, B, poles), dtype=float).reshape(m, -1)
        candidates.append(("tits-yang", tits_yang))
    if m == 1:
        candidates.append(("ackermann", lambda: -np.atleast_2d(np.asarray(control.acker(A, B, poles), dtype=float))))
    else:
        candidates.append(("luenberger-chains", lambda: _place_chains(A, B, poles)))
        candidates.append(("cyclic-ackermann", lambda: _place_cyclic(A, B, poles)))
    for algorithm, make in candidates:
        try:
            K = make()
        except (ValueError, np.linalg.LinAlgError):
            continue
        if K is not None and _placement_error(A, B, K, poles) < 1e-8:
            return K, algorithm
    shown = ", ".join(_fmt_number(q) for q in poles)
    raise MmctlInputError("poles", f"could not place the poles {shown} accurately (tried {', '.join(a for a, _ in candidates)})")


def _pair_split(poles: np.ndarray) -> np.ndarray | None:
    """The pair p if ``poles`` (4, sorted) is p taken twice, else None."""
    for cand in ((poles[0], poles[1]), (poles[0], poles[2])):
        rest = list(poles)
        ok = True
        for q in cand + cand:
            j = min(range(len(rest)), key=lambda i: abs(rest[i] - q)) if rest else None
            if j is None or abs(rest[j] - q) > 1e-9 * max(1.0, abs(q)):
                ok = False
                break
            rest.pop(j)
        pair = np.sort_complex(np.array(cand))
        if ok and (np.all(pair.imag == 0) or abs(pair[0] - pair[1].conjugate()) < 1e-12):
            return pair
    return None


def place_poles(name: str, poles, *, allow_unstable: bool = False, box=None) -> Design:
    """State feedback placing the closed-loop poles of subsystem ``name``.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    poles : array_like of complex, shape (n,)
        A self-conjugate set, repeated poles allowed.  For ``zeta`` either 2 poles (given to
        each pair (y3, y3_dot), (y4, y4_dot)) or all 4.
    allow_unstable : bool, optional
        Design poles outside the open left half-plane too (refused by default).
    box : array_like, optional
        Initial-error box for the settling time and peak input (:func:`analyze_gain`).

    Returns
    -------
    Design
        ``extra["requested_poles"]`` and ``extra["algorithm"]``: ``"tits-yang"``
        (``control.place``), ``"ackermann"`` (``control.acker``, single input),
        ``"luenberger-chains"``, ``"cyclic-ackermann"``, or ``"per-pair"`` (zeta).

    Notes
    -----
    ``control.place`` (Tits and Yang, IEEE TAC 41(10), 1996) refuses a pole repeated more
    than rank(B) times, and the thesis's gains are double poles (ERRATA: "[25 10]" is
    :math:`(s+5)^2`).  Then a single-input subsystem uses Ackermann's formula, and a
    multi-input one the Luenberger controller form: the state splits into integrator
    chains of lengths :math:`\\mu_i` (the controllability indices); the chain ends are
    decoupled and each chain gets a self-conjugate group of :math:`\\mu_i` poles, copies
    of a repeated pole going to different chains (so the closed loop has no Jordan block
    for it where avoidable).  If no such grouping exists, a cyclic design (pre-feedback,
    then Ackermann on one input combination) is used.  For ``zeta`` with two poles, or
    four that are one pair taken twice, one double integrator is designed and replicated
    on both pairs, which gives the thesis's block structure Eq. (3.22c).

    Examples
    --------
    >>> place_poles("xi", [-5, -5]).K
    array([[-25., -10.]])
    """
    A, B = subsystem_matrices(_check_name(name))
    n = A.shape[0]
    if name == "zeta":
        count = np.atleast_1d(np.asarray(poles, dtype=object)).size
        if count not in (2, 4):
            raise MmctlInputError("poles", f"expected 2 poles (given to each pair) or 4 for the zeta subsystem, got {count}")
        p = _validate_poles(poles, count)
        pair = p if count == 2 else _pair_split(p)
        if pair is not None:
            _check_stable_request(pair, allow_unstable)
            A2, B2 = subsystem_matrices("xi")
            k, algorithm = _place(A2, B2, pair)
            K = zeta_gain_matrix(k.reshape(-1))
            requested = _sort_poles(np.concatenate([pair, pair]))
            return analyze_gain(name, K, method="poles", box=box, extra={
                "requested_poles": requested, "algorithm": f"per-pair ({algorithm})"})
    else:
        p = _validate_poles(poles, n)
    _check_stable_request(p, allow_unstable)
    K, algorithm = _place(A, B, p)
    return analyze_gain(name, K, method="poles", box=box,
                        extra={"requested_poles": p, "algorithm": algorithm})


def poles_from_damping(name: str, zeta: float, wn: float) -> np.ndarray:
    """Poles of a second-order specification (damping ratio, natural frequency).

    Parameters
    ----------
    name : {"xi", "tangential", "zeta"}
        A subsystem made of double integrators (``tangential-velocity`` is first order).
    zeta : float
        Damping ratio (> 0 for stable poles).
    wn : float
        Natural frequency (rad/s), > 0.

    Returns
    -------
    ndarray of complex, shape (n,)
        :math:`-\\zeta\\omega_n \\pm \\omega_n\\sqrt{\\zeta^2 - 1}` (a double pole for
        :math:`\\zeta = 1`); for ``zeta`` the same pair for each of the two pairs.

    Examples
    --------
    >>> poles_from_damping("xi", 1.0, 5.0)
    array([-5.+0.j, -5.+0.j])
    """
    _check_name(name)
    if name == "tangential-velocity":
        raise MmctlInputError("zeta_wn", "the tangential-velocity subsystem is first order: give its pole, e.g. --poles=-28")
    try:
        zeta, wn = float(zeta), float(wn)
    except (TypeError, ValueError):
        raise MmctlInputError("zeta_wn", f"expected two numbers (damping ratio, natural frequency), got {zeta!r}, {wn!r}") from None
    if not (np.isfinite(zeta) and np.isfinite(wn)) or wn <= 0:
        raise MmctlInputError("zeta_wn", f"natural frequency must be finite and > 0, got {wn}")
    if abs(zeta) >= 1:
        root = wn * math.sqrt(zeta * zeta - 1)
        pair = np.array([-zeta * wn - root, -zeta * wn + root], dtype=complex)
    else:
        root = wn * math.sqrt(1 - zeta * zeta)
        pair = np.array([complex(-zeta * wn, root), complex(-zeta * wn, -root)])
    pair = np.sort_complex(pair)
    return np.sort_complex(np.concatenate([pair, pair])) if name == "zeta" else pair


# ----------------------------------------------------------------------------- LQR
def _as_weight(value, sizes: tuple[int, ...], field: str, *, definite: bool) -> np.ndarray:
    W = _float_array(value, field)
    if W.ndim <= 1:
        W = np.atleast_1d(W)
        if W.size not in sizes:
            raise MmctlInputError(field, f"expected a diagonal of {' or '.join(map(str, sizes))} entries or a full matrix, got {W.size} entries")
        W = np.diag(W)
    if W.ndim != 2 or W.shape[0] != W.shape[1] or W.shape[0] not in sizes:
        raise MmctlInputError(field, f"expected a square matrix of size {' or '.join(map(str, sizes))}, got shape {W.shape}")
    if not np.all(np.isfinite(W)):
        raise MmctlInputError(field, "must be finite")
    if not np.allclose(W, W.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(W).max())):
        raise MmctlInputError(field, "must be symmetric")
    eig = np.linalg.eigvalsh(W)
    scale = max(1.0, float(np.abs(eig).max()))
    if definite and eig.min() <= 1e-12 * scale:
        raise MmctlInputError(field, f"must be positive definite; eigenvalues {', '.join(f'{e:.4g}' for e in eig)}")
    if not definite and eig.min() < -1e-12 * scale:
        raise MmctlInputError(field, f"must be positive semidefinite; eigenvalues {', '.join(f'{e:.4g}' for e in eig)}")
    return W


def _lqr(A, B, Q, R):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            K, S, E = control.lqr(A, B, Q, R)
    except Exception as exc:  # python-control/SciPy raise several types for (A, Q) not detectable
        raise MmctlInputError("Q", f"control.lqr failed ({exc}); Q must make every integrator observable (detectable)") from None
    K = -np.asarray(K, dtype=float)
    if not np.max(np.linalg.eigvals(A + B @ K).real) < -1e-9:
        raise MmctlInputError("Q", "the LQR loop is not asymptotically stable: Q must weight the position state (detectability)")
    return K, np.asarray(S, dtype=float), np.asarray(E)


def lqr_design(name: str, Q, R, *, box=None) -> Design:
    """Linear-quadratic regulator for subsystem ``name`` through ``control.lqr``.

    Minimizes :math:`\\int_0^\\infty x^\\top Q x + v^\\top R v \\, dt`.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    Q : array_like, shape (n,) or (n, n)
        State weight, a diagonal or a full symmetric positive semidefinite matrix.  For
        ``zeta`` a 2-entry diagonal or 2x2 matrix weighs each pair (position, velocity),
        4 entries or 4x4 the full :math:`\\zeta = (y_3, y_4, \\dot y_3, \\dot y_4)`.
    R : array_like, shape (m,) or (m, m)
        Input weight, positive definite.  For a per-pair ``zeta`` design, 1 entry.
    box : array_like, optional
        Initial-error box for the settling time and peak input.

    Returns
    -------
    Design
        ``K = -K_lqr`` where ``K_lqr, S, E = control.lqr(A, B, Q, R)`` (python-control's
        :math:`u = -K_{lqr} x`); ``extra`` has ``Q``, ``R``, the Riccati solution ``S`` and
        the poles ``E``.

    Notes
    -----
    A per-pair ``zeta`` design solves one double integrator and replicates it: it is the
    4-state LQR with the block-diagonal weights, since the pairs are decoupled.  Closed
    form for the double integrator, :math:`Q = I, R = 1`: :math:`K = -[1, \\sqrt 3]`.

    Examples
    --------
    >>> lqr_design("xi", [1, 1], [1]).K.round(6)
    array([[-1.      , -1.732051]])
    """
    A, B = subsystem_matrices(_check_name(name))
    n, m = B.shape
    if name == "zeta":
        Qa = _float_array(Q, "Q")
        per_pair = Qa.size in (2,) or Qa.shape == (2, 2)
        if per_pair:
            Qp = _as_weight(Q, (2,), "Q", definite=False)
            Rp = _as_weight(R, (1,), "R", definite=True)
            A2, B2 = subsystem_matrices("xi")
            k, S2, E2 = _lqr(A2, B2, Qp, Rp)
            K = zeta_gain_matrix(k.reshape(-1))
            S = np.zeros((4, 4))
            for idx in _ZETA_PAIRS:
                S[np.ix_(idx, idx)] = S2
            return analyze_gain(name, K, method="lqr", box=box, extra={
                "Q": Qp, "R": Rp, "S": S, "E": _sort_poles(np.concatenate([E2, E2])), "structure": "per-pair"})
    Qm = _as_weight(Q, (n,), "Q", definite=False)
    Rm = _as_weight(R, (m,), "R", definite=True)
    K, S, E = _lqr(A, B, Qm, Rm)
    return analyze_gain(name, K, method="lqr", box=box,
                        extra={"Q": Qm, "R": Rm, "S": S, "E": _sort_poles(E), "structure": "full"})


# ----------------------------------------------------------------------------- LMI
_LMI_ALPHA_FLOOR = 1e-6
# cvxpy solvers that handle semidefinite constraints (CLARABEL and SCS ship with cvxpy).
_SDP_SOLVERS = ("CLARABEL", "SCS", "MOSEK", "CVXOPT", "SDPA", "COPT")
_LMI_BACKOFF = 1e-6


def _lmi_problem(A, B, box, vmax, parts=("decay", "box", "input")):
    """cvxpy feasibility problem in scaled coordinates, alpha a parameter."""
    import cvxpy as cp

    n, m = B.shape
    d = np.where(box > 0, box, box.max())
    # z = D^{-1} x, v = diag(vmax) w: unit box (entries 0 or +-1), |w_i| <= 1.
    Az = A * d[None, :] / d[:, None]
    Bz = B / d[:, None] * vmax[None, :]
    verts = _box_vertices(box / d)
    verts = verts[: max(1, len(verts) // 2)] if len(verts) > 1 else verts  # z and -z: same constraint
    Q = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((m, n))
    alpha = cp.Parameter(nonneg=True)
    one = np.ones((1, 1))
    cons = [Q >> 1e-9 * np.eye(n)]
    if "decay" in parts:
        # V = z' Q^{-1} z:  V' <= -2 alpha V  <=>  Az Q + Q Az' + Bz Y + Y' Bz' + 2 alpha Q <= 0.
        cons.append(Az @ Q + Q @ Az.T + Bz @ Y + Y.T @ Bz.T + 2 * alpha * Q << 0)
    if "box" in parts:
        # Every vertex in the ellipsoid {z' Q^{-1} z <= 1}: [[1, z'], [z, Q]] >= 0.
        cons += [cp.bmat([[one, z[None, :]], [z[:, None], Q]]) >> 0 for z in verts]
    if "input" in parts:
        # |w_i| = |Y_i Q^{-1} z| <= 1 on the ellipsoid: [[1, Y_i], [Y_i', Q]] >= 0 (backed off).
        cons += [cp.bmat([[one * (1 - _LMI_BACKOFF), Y[i:i + 1, :]], [Y[i:i + 1, :].T, Q]]) >> 0 for i in range(m)]
    return cp.Problem(cp.Minimize(0), cons), alpha, Q, Y, d


def _solve(problem, solver):
    import cvxpy as cp

    try:
        problem.solve(solver=solver)
    except cp.error.SolverError as exc:
        return "solver_error: " + str(exc).splitlines()[0]
    return problem.status


def _lmi_pair(A, B, box, vmax, *, solver, alpha_max, rtol):
    """Bisection on the decay rate (the LMIs are convex for fixed alpha)."""
    problem, alpha, Q, Y, d = _lmi_problem(A, B, box, vmax)
    vertices = _box_vertices(box)
    solves = 0

    def feasible(a):
        # Solve at rate a, then check the certificate a posteriori (solver tolerances).
        nonlocal solves
        alpha.value = a
        status = _solve(problem, solver)
        solves += 1
        if status not in ("optimal", "optimal_inaccurate") or Q.value is None:
            return status, None
        cert = _lmi_certificate(A, B, Q.value, Y.value, d, vmax, vertices)
        if cert is None or cert["alpha"] < a * (1 - 1e-3):
            return f"{status} (certificate check failed)", None
        cert["status"] = status
        return status, cert

    lo, hi, best = None, None, None
    status, cert = feasible(1.0)
    if cert is not None:
        lo, best = 1.0, cert
        a = 2.0
        while a <= alpha_max:
            status, cert = feasible(a)
            if cert is None:
                hi = a
                break
            lo, best = a, cert
            a *= 2.0
    else:
        hi = 1.0
        a = 0.5
        while a >= _LMI_ALPHA_FLOOR:
            status, cert = feasible(a)
            if cert is not None:
                lo, best = a, cert
                break
            hi = a
            a /= 2.0
    if lo is None:
        return {"feasible": False, "alpha": 0.0, "solves": solves, "last_status": status}
    while hi is not None and hi - lo > rtol * lo:
        mid = 0.5 * (lo + hi)
        status, cert = feasible(mid)
        if cert is None:
            hi = mid
        else:
            lo, best = mid, cert
    return {"feasible": True, "alpha": min(lo, best["alpha"]), "alpha_bisection": lo, "alpha_upper": hi,
            "K": best["K"], "P": best["P"], "status": best["status"], "solves": solves, "capped": hi is None}


def _lmi_certificate(A, B, Qz, Yz, d, vmax, vertices):
    """K and a normalized P from a solution in scaled coordinates, checked: returns None
    unless P > 0, every vertex has x'Px <= 1 and |K_i x| <= vmax_i on {x'Px <= 1}."""
    # Back to x = D z, v = diag(vmax) w:  K = diag(vmax) Y Q^{-1} D^{-1},  P = D^{-1} Q^{-1} D^{-1}.
    Qz = 0.5 * (Qz + Qz.T)
    try:
        np.linalg.cholesky(Qz)
        Qinv = np.linalg.inv(Qz)
    except np.linalg.LinAlgError:
        return None
    Qinv = 0.5 * (Qinv + Qinv.T)
    K = (vmax[:, None] * (Yz @ Qinv)) / d[None, :]
    P = Qinv / d[:, None] / d[None, :]
    # Scale P so the worst vertex is on the boundary; then the input bound must still hold.
    c = float(np.max(np.einsum("vi,ij,vj->v", vertices, P, vertices)))
    if not c > 0:
        return None
    P = P / c
    Pinv = np.linalg.inv(P)
    peak = np.sqrt(np.einsum("ij,jk,ik->i", K, Pinv, K))  # max of |K_i x| on the ellipsoid
    if np.any(peak > vmax * (1 + 1e-9)):
        return None
    try:
        rate = _certified_rate(A, B, K, P)
    except np.linalg.LinAlgError:
        return None
    return {"K": K, "P": P, "alpha": rate, "input_peak_bound": peak}


def _lmi_diagnose(A, B, box, vmax, alpha_test, solver) -> str:
    """Which constraint is to blame when the LMIs are infeasible at ``alpha_test``."""
    for dropped, keep in (("input", ("decay", "box")), ("box", ("decay", "input"))):
        problem, alpha, *_ = _lmi_problem(A, B, box, vmax, parts=keep)
        alpha.value = alpha_test
        if _solve(problem, solver) in ("optimal", "optimal_inaccurate"):
            return dropped
    return "decay"


def _certified_rate(A, B, K, P) -> float:
    """Largest alpha with (A+BK)'P + P(A+BK) + 2 alpha P <= 0."""
    Acl = A + B @ K
    L = np.linalg.cholesky(P)
    Linv = np.linalg.inv(L)
    M = Linv @ (Acl.T @ P + P @ Acl) @ Linv.T
    return float(-np.max(np.linalg.eigvalsh(0.5 * (M + M.T))) / 2)


def lmi_design(name: str, vmax, box, *, solver: str | None = None, alpha_min: float | None = None,
               alpha_max: float = 1e4, rtol: float = 1e-4) -> Design:
    """State feedback with the largest guaranteed decay rate under an input bound (LMI).

    Finds :math:`K` and :math:`P \\succ 0` maximizing :math:`\\alpha` such that
    :math:`V = x^\\top P x` satisfies :math:`\\dot V \\le -2\\alpha V` (so
    :math:`\\sqrt{V}` decays at least as :math:`e^{-\\alpha t}` and every closed-loop pole
    has real part :math:`\\le -\\alpha`), every vertex of the initial-error box lies in the
    invariant ellipsoid :math:`\\mathcal E = \\{x^\\top P x \\le 1\\}`, and
    :math:`|v_i| = |K_i x| \\le v_{max}` on :math:`\\mathcal E`; hence from every initial
    error in the box the input never exceeds ``vmax``.

    Parameters
    ----------
    name : {"xi", "tangential", "tangential-velocity", "zeta"}
    vmax : float or array_like, shape (m,)
        Bound on :math:`|v_i|`, > 0.
    box : array_like, shape (n,)
        Half-widths of the box of initial errors (for ``zeta`` 2 entries give each pair
        the same (position, velocity) box).
    solver : str, optional
        A cvxpy solver for semidefinite programs (default ``"CLARABEL"``; ``"SCS"`` also
        ships with cvxpy; MOSEK, CVXOPT, SDPA, COPT if installed).
    alpha_min : float, optional
        Required decay rate; refused (with the largest achievable one) if not attainable.
    alpha_max : float, optional
        Upper end of the search (1/s).
    rtol : float, optional
        Relative tolerance of the bisection on :math:`\\alpha`.

    Returns
    -------
    Design
        ``extra``: ``solver``, ``status``, ``alpha`` (guaranteed decay rate),
        ``alpha_upper`` (an infeasible rate, bracketing the optimum), ``P`` (certificate),
        ``vmax``, ``solves``.

    Raises
    ------
    MmctlInputError
        If no rate :math:`\\ge` ``alpha_min`` (or :math:`10^{-6}`) is feasible; the message
        names the constraint that cannot be met (the input bound, the box, or the decay rate).

    Notes
    -----
    With :math:`Q = P^{-1}`, :math:`Y = K Q` the conditions are the LMIs (Boyd, El Ghaoui,
    Feron and Balakrishnan, *Linear Matrix Inequalities in System and Control Theory*,
    SIAM 1994, Ch. 7: decay rate and input constraints under state feedback)

    .. math::
        A Q + Q A^\\top + B Y + Y^\\top B^\\top + 2\\alpha Q \\preceq 0, \\quad
        \\begin{bmatrix} 1 & x_j^\\top \\\\ x_j & Q \\end{bmatrix} \\succeq 0, \\quad
        \\begin{bmatrix} v_{max}^2 & Y_i \\\\ Y_i^\\top & Q \\end{bmatrix} \\succeq 0,

    for every vertex :math:`x_j` and input :math:`i`.  They are jointly convex in
    :math:`(Q, Y)` for fixed :math:`\\alpha` and feasible on an interval
    :math:`[0, \\alpha^*]` (quasi-convex), so :math:`\\alpha^*` is found by bisection.  The
    problem is scaled to a unit box and unit input bound, and the input LMI is backed
    off by a relative :math:`10^{-6}` so the returned certificate holds despite solver
    tolerances.  ``zeta`` is designed per pair (the pairs are decoupled, each input drives
    one), replicated when both pairs have the same box; the reported rate is the smaller.
    """
    A, B = subsystem_matrices(_check_name(name))
    n, m = B.shape
    b = _validate_box(name, box)
    v = np.atleast_1d(_float_array(vmax, "vmax")).reshape(-1)
    if v.size == 1:
        v = np.full(m, v[0])
    if v.size != m or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise MmctlInputError("vmax", f"expected {m} positive finite bound(s), got {np.asarray(vmax).tolist()}")
    if alpha_min is not None:
        a_min = _float_array(alpha_min, "alpha_min")
        if a_min.shape != () or not (np.isfinite(a_min) and a_min > 0):
            raise MmctlInputError("alpha_min", f"must be a positive decay rate, got {alpha_min!r}")
        alpha_min = float(a_min)
    import cvxpy as cp

    solver = "CLARABEL" if solver is None else str(solver).upper()
    usable = [name_ for name_ in _SDP_SOLVERS if name_ in cp.installed_solvers()]
    if solver not in usable:
        raise MmctlInputError("solver", f"{solver!r} is not an installed cvxpy solver for semidefinite programs; use one of {', '.join(usable)}")
    if name == "zeta":
        A2, B2 = subsystem_matrices("xi")
        jobs = [(A2, B2, b[list(idx)], v[[i]]) for i, idx in enumerate(_ZETA_PAIRS)]
        if np.array_equal(jobs[0][2], jobs[1][2]) and jobs[0][3][0] == jobs[1][3][0]:
            jobs = jobs[:1]
    else:
        jobs = [(A, B, b, v)]
    results = []
    for Aj, Bj, bj, vj in jobs:
        res = _lmi_pair(Aj, Bj, bj, vj, solver=solver, alpha_max=alpha_max, rtol=rtol)
        need = alpha_min if alpha_min is not None else _LMI_ALPHA_FLOOR
        if not res["feasible"] or res["alpha"] < need:
            blame = _lmi_diagnose(Aj, Bj, bj, vj, need, solver)
            vb, bb = _fmt_list(vj), _fmt_list(bj)
            field_, what = {
                "input": ("vmax", f"the input bound |v| <= {vb} cannot be met with a decay rate alpha >= {need:g} 1/s "
                                  f"from every initial error in the box {bb}"),
                "box": ("box", f"the box {bb} cannot be held in an ellipsoid that is invariant with a decay rate "
                               f"alpha >= {need:g} 1/s and |v| <= {vb}"),
                "decay": ("alpha_min", f"the decay rate alpha >= {need:g} 1/s cannot be met with |v| <= {vb} "
                                       f"from the box {bb}"),
            }[blame]
            best = (f"the largest guaranteed decay rate is {res['alpha']:.4g} 1/s" if res["feasible"]
                    else f"no decay rate >= {_LMI_ALPHA_FLOOR:g} 1/s could be certified (solver status: {res['last_status']})")
            raise MmctlInputError(
                field_,
                f"LMI design of {name} infeasible: {what} ({best}); relax vmax, shrink the box or lower alpha_min",
            )
        results.append(res)
    if name == "zeta":
        pair = results if len(results) == 2 else results * 2
        K = np.zeros((2, 4))
        P = np.zeros((4, 4))
        for i, (idx, res) in enumerate(zip(_ZETA_PAIRS, pair)):
            K[i, list(idx)] = res["K"][0]
            P[np.ix_(idx, idx)] = res["P"]
    else:
        K, P = results[0]["K"], results[0]["P"]
    alpha = min(r["alpha"] for r in results)
    statuses = sorted({r["status"] for r in results})
    extra = {
        "solver": solver,
        "status": statuses[-1] if len(statuses) == 1 else ", ".join(statuses),
        "alpha": alpha,
        "alpha_upper": min((r["alpha_upper"] for r in results if r["alpha_upper"] is not None), default=math.inf),
        "alpha_capped": any(r["capped"] for r in results),
        "P": P,
        "vmax": v,
        "solves": sum(r["solves"] for r in results),
        "structure": "per-pair" if name == "zeta" else "full",
    }
    return analyze_gain(name, K, method="lmi", box=b, extra=extra)


# ----------------------------------------------------------------------------- spec
_METHOD_KEYS = {
    "poles": {"method", "poles", "zeta_wn", "box", "allow_unstable"},
    "lqr": {"method", "Q", "R", "box"},
    "lmi": {"method", "vmax", "box", "alpha_min", "solver"},
}


def design_from_spec(spec: dict) -> list[Design]:
    """Design the controller from a spec (the parsed TOML of ``mmctl gains --spec``).

    Parameters
    ----------
    spec : dict
        One table per subsystem (``xi``, ``tangential`` or ``tangential-velocity``,
        ``zeta``), each with ``method`` and its parameters, and an optional top-level
        ``allow_unstable``::

            [xi]
            method = "poles"
            poles = [-5, -5]          # or zeta_wn = [0.9, 6]; complex poles as "-1+2j"
            box = [1, 1]              # optional initial-error box (default all ones)

            [tangential-velocity]
            method = "lqr"
            Q = [1]                   # diagonal, or a full matrix [[...], ...]
            R = [1]

            [zeta]
            method = "lmi"
            vmax = 10
            box = [1, 1]              # per pair (position, velocity), or 4 entries
            alpha_min = 0.5           # optional
            solver = "CLARABEL"       # optional

    Returns
    -------
    list of Design
        In the order xi, tangential[-velocity], zeta (those present).

    Raises
    ------
    MmctlInputError
        Unknown tables or keys, a missing ``method``, both tangential variants, or any
        error of the design functions (the field is prefixed with the table name).
    """
    if not isinstance(spec, dict):
        raise MmctlInputError("spec", f"expected a table, got {type(spec).__name__}")
    unknown = set(spec) - set(SUBSYSTEMS) - {"allow_unstable"}
    if unknown:
        raise MmctlInputError(sorted(unknown)[0], f"unknown table or key; expected tables {', '.join(SUBSYSTEMS)} and optional allow_unstable")
    if "tangential" in spec and "tangential-velocity" in spec:
        raise MmctlInputError("tangential", "give either [tangential] (position tracking) or [tangential-velocity], not both")
    allow_top = spec.get("allow_unstable", False)
    if not isinstance(allow_top, bool):
        raise MmctlInputError("allow_unstable", f"expected true or false, got {allow_top!r}")
    designs = []
    for name in SUBSYSTEMS:
        if name not in spec:
            continue
        table = spec[name]
        if not isinstance(table, dict):
            raise MmctlInputError(name, f"expected a table [{name}], got {type(table).__name__}")
        method = table.get("method")
        if method not in _METHOD_KEYS:
            raise MmctlInputError(f"{name}.method", f"expected one of {', '.join(_METHOD_KEYS)}, got {method!r}")
        extra_keys = set(table) - _METHOD_KEYS[method]
        if extra_keys:
            raise MmctlInputError(f"{name}.{sorted(extra_keys)[0]}", f"not a parameter of method {method!r}; expected {', '.join(sorted(_METHOD_KEYS[method] - {'method'}))}")
        try:
            designs.append(_design_table(name, method, table, allow_top))
        except MmctlInputError as exc:
            raise MmctlInputError(f"{name}.{exc.field}" if exc.field else name, exc.message) from None
    if not designs:
        raise MmctlInputError("spec", f"no subsystem table; expected some of {', '.join(SUBSYSTEMS)}")
    return designs


def _design_table(name, method, table, allow_top):
    box = table.get("box")
    if method == "poles":
        allow = table.get("allow_unstable", allow_top)
        if not isinstance(allow, bool):
            raise MmctlInputError("allow_unstable", f"expected true or false, got {allow!r}")
        if ("poles" in table) == ("zeta_wn" in table):
            raise MmctlInputError("poles", "give exactly one of poles or zeta_wn")
        if "zeta_wn" in table:
            zw = np.atleast_1d(np.asarray(table["zeta_wn"], dtype=object)).reshape(-1)
            if zw.size != 2:
                raise MmctlInputError("zeta_wn", f"expected [damping ratio, natural frequency], got {table['zeta_wn']!r}")
            poles = poles_from_damping(name, zw[0], zw[1])
        else:
            poles = table["poles"]
        return place_poles(name, poles, allow_unstable=allow, box=box)
    if method == "lqr":
        for key in ("Q", "R"):
            if key not in table:
                raise MmctlInputError(key, "required by method 'lqr'")
        return lqr_design(name, _numeric(table["Q"], "Q"), _numeric(table["R"], "R"), box=box)
    for key in ("vmax", "box"):
        if key not in table:
            raise MmctlInputError(key, "required by method 'lmi'")
    return lmi_design(name, _numeric(table["vmax"], "vmax"), _numeric(box, "box"),
                      solver=table.get("solver"), alpha_min=table.get("alpha_min"))


def _numeric(value, field):
    return _float_array(value, field)


# ----------------------------------------------------------------------------- check
def check_gains(gains: Gains, *, timing_kind: str | None = None, box: dict | None = None) -> list[Design]:
    """Poles and margins of the gains a scenario uses.

    Parameters
    ----------
    gains : Gains
    timing_kind : {"position", "velocity"}, optional
        The scenario's tangential law; checked against the number of entries of ``F_k``
        (2 for position tracking (3.22b), 1 for velocity tracking (3.23)).
    box : dict, optional
        Initial-error boxes by subsystem name (default all ones).

    Returns
    -------
    list of Design
        ``method == "given"``, for ``xi``, the tangential subsystem and ``zeta``.
    """
    if not isinstance(gains, Gains):
        raise MmctlInputError("gains", f"expected a Gains, got {type(gains).__name__}")
    tangential = gains.tangential_subsystem
    if timing_kind is not None:
        expected = {"position": "tangential", "velocity": "tangential-velocity"}.get(timing_kind)
        if expected is None:
            raise MmctlInputError("timing.kind", f"expected 'position' or 'velocity', got {timing_kind!r}")
        if expected != tangential:
            raise MmctlInputError("gains.F_k", f"{timing_kind} tracking needs {2 if expected == 'tangential' else 1} gain(s) in F_k, got {len(gains.F_k)}")
    box = box or {}
    return [analyze_gain(name, gains.matrix(name), method="given", box=box.get(name))
            for name in ("xi", tangential, "zeta")]


# ----------------------------------------------------------------------------- outputs
def _fmt_number(x) -> str:
    x = complex(x)
    if x.imag == 0:
        return f"{x.real:.6g}"
    return f"{x.real:.6g}{x.imag:+.6g}j"


def _fmt_list(values) -> str:
    return "[" + ", ".join(_fmt_number(x) for x in np.asarray(values).reshape(-1)) + "]"


def _fmt_matrix(M: np.ndarray) -> str:
    rows = ["  ".join(_fmt_number(0.0 if abs(x) < 1e-12 * max(1.0, np.abs(M).max()) else x) for x in row) for row in M]
    return "[" + "; ".join(rows) + "]"


def _pair_symmetric(K: np.ndarray) -> np.ndarray | None:
    """``[k0, k1]`` if the 2x4 ``K`` on zeta = (y3, y4, y3', y4') is the per-pair form."""
    k = np.array([K[0, 0], K[0, 2]])
    tol = 1e-9 * max(1.0, np.abs(K).max())
    return k if np.allclose(K, zeta_gain_matrix(k), rtol=0, atol=tol) else None


def thesis_layout(design: Design) -> str:
    """The gain as the thesis prints it (with its signs), e.g. ``F_t = [-25  -10]``.

    ``F_zeta`` is printed on the pairs :math:`(y_3, \\dot y_3, y_4, \\dot y_4)`, as in
    Sec. 3.3 ("[9 6 0 0; 0 0 9 6]", signs restored), whatever the design's structure.
    """
    K = design.K
    if design.subsystem == "xi":
        return f"F_t = {_fmt_matrix(K)}"
    if design.subsystem == "tangential":
        return f"F_k = {_fmt_matrix(K)}"
    if design.subsystem == "tangential-velocity":
        return f"F_k = {_fmt_number(K[0, 0])}"
    return f"F_zeta = {_fmt_matrix(K[:, list(_ZETA_TO_PAIRS)])} on (y3, y3_dot, y4, y4_dot)"


def designs_to_dataframe(designs) -> pd.DataFrame:
    """One row per design, columns :data:`DATAFRAME_COLUMNS`.

    ``gains`` is :func:`thesis_layout`; ``poles``, ``damping`` and ``wn`` are
    ``[a, b, ...]`` strings; the figures are floats (``pm`` in degrees,
    ``delay_margin`` and ``settling_time`` in seconds, ``gm`` a factor, ``disk_margin``
    the balanced :math:`\\alpha_{max}`, ``wc`` in rad/s).
    """
    rows = []
    for d in designs:
        rows.append({
            "subsystem": d.subsystem,
            "method": d.method,
            "gains": thesis_layout(d),
            "poles": _fmt_list(d.poles),
            "damping": _fmt_list(np.round(d.damping, 6)),
            "wn": _fmt_list(d.wn),
            "settling_time": d.settling_time,
            "gm": d.gm,
            "pm": d.pm,
            "delay_margin": d.delay_margin,
            "disk_margin": d.disk_margin,
            "peak_input": d.peak_input,
            "wc": d.wc,
        })
    return pd.DataFrame(rows, columns=list(DATAFRAME_COLUMNS))


def _toml_float(x: float) -> str:
    x = float(f"{float(x):.12g}")
    if x == 0:
        x = 0.0
    return repr(x)


def _toml_array(values) -> str:
    values = np.asarray(values, dtype=float)
    if values.ndim == 2:
        return "[" + ", ".join(_toml_array(row) for row in values) + "]"
    return "[" + ", ".join(_toml_float(x) for x in values) + "]"


def gains_to_toml(designs) -> str:
    """A ``[gains]`` table for a scenario from designs of ``xi``, the tangential subsystem
    and ``zeta``.

    Parameters
    ----------
    designs : iterable of Design
        At most one design per gain (``F_t``, ``F_k``, ``F_zeta``).

    Returns
    -------
    str
        TOML with ``F_t`` (2 entries), ``F_k`` (2 entries, or 1 for velocity tracking),
        ``F_zeta`` (``[k0, k1]`` per pair when the design is pair-symmetric, else the 2x4
        matrix on :math:`\\zeta = (y_3, y_4, \\dot y_3, \\dot y_4)`) with their signs, and
        ``allow_unstable = true`` if a design is not stable.  Comment lines record the
        method and poles of each design.  The table loads into
        :class:`mmctl.control.linear.Gains` (``Gains(**tomllib.loads(text)["gains"])``).
    """
    slots = {"xi": "F_t", "tangential": "F_k", "tangential-velocity": "F_k", "zeta": "F_zeta"}
    table, comments, unstable = {}, [], False
    for d in designs:
        key = slots[d.subsystem]
        if key in table:
            raise MmctlInputError("designs", f"two designs for {key}; give one per gain")
        if d.subsystem == "zeta":
            k = _pair_symmetric(d.K)
            table[key] = _toml_array(k) if k is not None else _toml_array(np.where(np.abs(d.K) < 1e-12 * max(1.0, np.abs(d.K).max()), 0.0, d.K))
        else:
            table[key] = _toml_array(d.K.reshape(-1))
        comments.append(f"# {key} ({d.subsystem}, {d.method}): poles {', '.join(_fmt_number(p) for p in d.poles)}")
        unstable |= not d.stable
    lines = [
        "# Gains from `mmctl gains`, as they enter v = K x (signs included: the thesis prints them",
        "# without). F_zeta: [k0, k1] per pair (y3, y3_dot), (y4, y4_dot), or 2x4 on (y3, y4, y3_dot, y4_dot).",
        *comments,
        "[gains]",
        *[f"{key} = {table[key]}" for key in ("F_t", "F_k", "F_zeta") if key in table],
    ]
    if unstable:
        lines.append("allow_unstable = true")
    return "\n".join(lines) + "\n"
