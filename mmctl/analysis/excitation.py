"""Persistence of excitation (PE) of the adaptive laws' regressor, Eqs. (4.6) and (4.22).

The gradient law (4.13) drives the parameter error :math:`\\tilde\\Omega = \\Omega - \\Omega^*` by

.. math:: \\dot{\\tilde\\Omega} = -\\Gamma\\,\\frac{\\phi\\phi^\\top}{m^2}\\,\\tilde\\Omega, \\qquad m^2 = 1 + \\beta\\|\\phi\\|^2

(for a constant :math:`\\Omega^*`: :math:`\\mu - \\Omega^\\top\\phi = -\\tilde\\Omega^\\top\\phi`).  It converges
to zero iff :math:`\\phi` is persistently exciting: there are :math:`T_0, \\alpha_0 > 0` with

.. math:: G(t) = \\int_{t - T_0}^{t} \\phi(\\tau)\\phi(\\tau)^\\top\\, d\\tau \\;\\ge\\; \\alpha_0 T_0 I \\quad \\forall t.

Over sliding windows of length :math:`T_0` this module computes :math:`G`, its eigenvalues and
condition number, the least-excited direction (the eigenvector of :math:`\\lambda_{min}`) in
parameter coordinates :math:`(r, c_1, c_2)`, and, per parameter :math:`i`, the excitation

.. math:: e_i = \\min_{x:\\,x_i = 1} x^\\top G x = \\frac{1}{(G^{-1})_{ii}}

(the Schur complement: the information about parameter :math:`i` that the other parameters
cannot explain away; 0 iff :math:`e_i` lies in the span of the unexcited directions).

Verdict
-------
Parameter :math:`i` is *persistently excited* on the run iff in EVERY complete window
:math:`e_i \\ge \\delta\\,\\lambda_{max}(G)` (the "for all t" of the definition), with
:math:`\\delta` = ``threshold`` (default :math:`10^{-4}`).  Why relative to :math:`\\lambda_{max}`:
the averaged error dynamics :math:`\\dot{\\tilde\\Omega} \\approx -\\Gamma\\bar G\\tilde\\Omega/(T_0\\bar m^2)`
decay in each direction at a rate proportional to its eigenvalue, so :math:`e_i/\\lambda_{max}`
is how much slower parameter :math:`i` converges than the best-excited direction, whatever
:math:`\\Gamma = \\gamma I` and :math:`T_0`.  :math:`10^{-4}` means "at least ten thousand times
slower": with the thesis's time scales (best direction ~ seconds) that is beyond any horizon.
It is far above the numerical floor (:math:`e_i/\\lambda_{max} \\sim 10^{-9}` or less for a
signal that is zero up to the integration error) and far below the values of a genuinely
excited parameter (:math:`\\sim 10^{-1}` to 1).  The absolute level :math:`\\alpha_i = e_i/T_0`
(units of :math:`\\phi^2`) is reported too.  :math:`T_0` should cover at least one period of
the motion along the path (one turn: :math:`2\\pi/\\eta_2^{ref}` on the circle), or a rotating
:math:`\\dot p` looks unexcited in one direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from mmctl.errors import MmctlInputError

__all__ = [
    "DEFAULT_STRIDE",
    "default_window",
    "true_parameters",
    "excitation_tables",
    "PARAMETERS",
    "DEFAULT_THRESHOLD",
    "regressor_from_timeseries",
    "sliding_gram",
    "parameter_excitation",
    "ParameterVerdict",
    "ExcitationAnalysis",
    "persistence_of_excitation",
]

#: Parameter coordinates of :math:`\\Omega`, Eq. (4.6).
PARAMETERS = ("r", "c1", "c2")
#: Default relative threshold :math:`\\delta` of the verdict (see the module notes).
DEFAULT_THRESHOLD = 1e-4

#: Default spacing of the windows' ends [s] (``mmctl pe``, the report and the reproduction all use it).
DEFAULT_STRIDE = 0.5


def regressor_from_timeseries(ts: pd.DataFrame, params=None) -> tuple[np.ndarray, np.ndarray]:
    """``(t, phi)`` with :math:`\\phi = (\\xi_2, \\dot p_1, \\dot p_2)` (4.6) from a timeseries.

    Uses the columns ``phi1, phi2, phi3`` written by the adaptive controllers; otherwise
    recomputes :math:`\\phi` from ``sdot_meas`` (or ``xi2``) and the state columns (``params``,
    a :class:`mmctl.model.RobotParams`, default :math:`\\ell_1 = \\ell_2 = 1`).

    Returns
    -------
    t : ndarray, shape (T,)
    phi : ndarray, shape (T, 3)
    """
    if "t" not in ts:
        raise MmctlInputError("timeseries", "no column 't'")
    t = ts["t"].to_numpy(dtype=float)
    if all(c in ts for c in ("phi1", "phi2", "phi3")):
        return t, ts[["phi1", "phi2", "phi3"]].to_numpy(dtype=float)
    from mmctl import model

    needed = ("theta1", "theta2", "xb", "yb", "thetah", "dtheta1", "dtheta2", "v", "dthetah")
    missing = [c for c in needed if c not in ts]
    rate_col = "sdot_meas" if "sdot_meas" in ts else "xi2"
    if missing or rate_col not in ts:
        raise MmctlInputError("timeseries", f"cannot form the regressor (4.6): need phi1..phi3, or xi2 and {', '.join(needed)}; missing {missing or [rate_col]}")
    params = params or model.RobotParams()
    q = ts[list(needed[:5])].to_numpy(dtype=float)
    v = ts[list(needed[5:])].to_numpy(dtype=float)
    pdot = model.end_effector_velocity(q, v, params)
    return t, np.concatenate([ts[rate_col].to_numpy(dtype=float)[:, None], pdot], axis=-1)


def sliding_gram(t, phi, window: float, *, stride: float | None = None):
    """:math:`G(t_k) = \\int_{t_k - T_0}^{t_k} \\phi\\phi^\\top dt` for window ends :math:`t_k \\ge t_0 + T_0`.

    Trapezoid rule on the samples; the window start is interpolated on the cumulative
    integral (exact for piecewise-linear :math:`\\phi\\phi^\\top`).

    Parameters
    ----------
    t : array_like, shape (T,)
        Increasing sample times.
    phi : array_like, shape (T, n)
    window : float
        :math:`T_0 > 0`, at most the run's length.
    stride : float, optional
        Spacing of the window ends (default: every sample).

    Returns
    -------
    t_end : ndarray, shape (K,)
    G : ndarray, shape (K, n, n)
    """
    t = np.asarray(t, dtype=float)
    phi = np.asarray(phi, dtype=float)
    if not (np.isfinite(window) and window > 0):
        raise MmctlInputError("window", f"must be > 0, got {window!r}")
    if len(t) < 2 or t[-1] - t[0] < window - 1e-9:
        raise MmctlInputError("window", f"T0 = {window:g} s is longer than the run ({t[-1] - t[0]:g} s)")
    outer = phi[:, :, None] * phi[:, None, :]
    dt = np.diff(t)
    inc = 0.5 * (outer[1:] + outer[:-1]) * dt[:, None, None]
    cum = np.concatenate([np.zeros((1,) + outer.shape[1:]), np.cumsum(inc, axis=0)], axis=0)
    ends = np.where(t >= t[0] + window - 1e-9)[0]
    if stride is not None and stride > 0:
        marks = np.arange(t[ends[0]], t[-1] + 1e-9, stride)
        ends = np.unique(np.searchsorted(t, marks - 1e-9))
        ends = ends[ends < len(t)]
    t_end = t[ends]
    starts = t_end - window
    n = phi.shape[1]
    flat = cum.reshape(len(t), -1)
    c_start = np.stack([np.interp(starts, t, flat[:, k]) for k in range(n * n)], axis=-1).reshape(-1, n, n)
    G = cum[ends] - c_start
    return t_end, 0.5 * (G + np.swapaxes(G, -1, -2))


def parameter_excitation(G):
    """Per-parameter excitation :math:`e_i = 1/(G^{-1})_{ii}`, eigenvalues and eigenvectors of ``G`` (..., n, n).

    Returns
    -------
    exc : ndarray, shape (..., n)
        0 where :math:`G` is singular in a direction that involves parameter :math:`i`.
    eigvals : ndarray, shape (..., n)
        Ascending (negative round-off clipped to 0).
    eigvecs : ndarray, shape (..., n, n)
        Columns; ``eigvecs[..., :, 0]`` is the least-excited direction.
    """
    lam, V = np.linalg.eigh(np.asarray(G, dtype=float))
    lam = np.maximum(lam, 0.0)
    scale = np.maximum(lam[..., -1:], 1e-300)
    floor = 1e-300 + 1e-30 * scale  # below any meaningful relative excitation
    with np.errstate(divide="ignore", over="ignore"):
        inv_diag = np.einsum("...ik,...k->...i", V**2, 1.0 / np.maximum(lam, floor))
        exc = 1.0 / inv_diag
    return exc, lam, V


@dataclass(frozen=True)
class ParameterVerdict:
    """Verdict of one parameter.

    Attributes
    ----------
    parameter : str
        ``"r"``, ``"c1"`` or ``"c2"``.
    excited : bool
        Persistently excited: :math:`e_i \\ge \\delta\\lambda_{max}` in every window.
    min_relative : float
        :math:`\\min_k e_i/\\lambda_{max}` over the windows.
    final_relative : float
        :math:`e_i/\\lambda_{max}` in the last window.
    final_level : float
        :math:`\\alpha_i = e_i/T_0` in the last window (units of :math:`\\phi^2`).
    """

    parameter: str
    excited: bool
    min_relative: float
    final_relative: float
    final_level: float


@dataclass(frozen=True)
class ExcitationAnalysis:
    """Result of :func:`persistence_of_excitation`.

    Attributes
    ----------
    frame : pandas.DataFrame
        One row per window end: ``t, lambda_min, lambda_mid, lambda_max, cond, exc_r, exc_c1,
        exc_c2, rel_r, rel_c1, rel_c2, vmin_r, vmin_c1, vmin_c2`` (``exc_*`` = :math:`e_i`,
        ``rel_*`` = :math:`e_i/\\lambda_{max}`, ``vmin_*`` the unit least-excited direction).
    verdicts : dict of str -> ParameterVerdict
    window : float
        :math:`T_0` [s].
    threshold : float
        :math:`\\delta`.
    """

    frame: pd.DataFrame
    verdicts: dict
    window: float
    threshold: float

    def summary(self) -> str:
        """Human-readable verdicts, with the threshold and why."""
        f = self.frame
        last = f.iloc[-1]
        lines = [
            f"persistence of excitation of phi = (xi2, dp1, dp2), Eq. (4.6); windows T0 = {self.window:g} s, "
            f"{len(f)} windows ending in [{f['t'].iloc[0]:g}, {f['t'].iloc[-1]:g}] s",
            f"threshold: parameter i is excited iff e_i = 1/(G^-1)_ii >= delta * lambda_max(G) in every window, "
            f"delta = {self.threshold:g}",
            "  (e_i / lambda_max is how much slower parameter i converges than the best-excited direction under "
            "a gradient law; delta = 1e-4 means >= 10^4 times slower)",
            f"last window: lambda_min = {last['lambda_min']:.3e}, lambda_max = {last['lambda_max']:.3e}, cond = {last['cond']:.3e}; "
            f"least-excited direction (r, c1, c2) = ({last['vmin_r']:+.4f}, {last['vmin_c1']:+.4f}, {last['vmin_c2']:+.4f})",
        ]
        for name, v in self.verdicts.items():
            lines.append(
                f"  {name:3s} {'PERSISTENTLY EXCITED' if v.excited else 'NOT persistently excited':26s} "
                f"min e/lambda_max = {v.min_relative:.3e}, last = {v.final_relative:.3e}, level e/T0 = {v.final_level:.3e}"
            )
        return "\n".join(lines)


def persistence_of_excitation(timeseries: pd.DataFrame, *, window: float, threshold: float = DEFAULT_THRESHOLD,
                              stride: float | None = DEFAULT_STRIDE, params=None) -> ExcitationAnalysis:
    """Sliding-window Gram matrix of the regressor (4.6)/(4.22) and per-parameter PE verdicts.

    Parameters
    ----------
    timeseries : pandas.DataFrame
        A run of an adaptive controller (see :func:`regressor_from_timeseries`).
    window : float
        :math:`T_0` [s].
    threshold : float
        :math:`\\delta` of the verdict (module notes).
    stride : float or None
        Spacing of the window ends [s] (default :data:`DEFAULT_STRIDE`; None: every sample).
    params : RobotParams, optional
        Only when the regressor must be recomputed from the state columns.

    Returns
    -------
    ExcitationAnalysis
    """
    if not (np.isfinite(threshold) and 0 < threshold < 1):
        raise MmctlInputError("threshold", f"must be in (0, 1), got {threshold!r}")
    t, phi = regressor_from_timeseries(timeseries, params)
    t_end, G = sliding_gram(t, phi, window, stride=stride)
    exc, lam, V = parameter_excitation(G)
    vmin = V[..., :, 0]
    # sign convention: the largest entry of the least-excited direction is positive
    idx = np.argmax(np.abs(vmin), axis=-1)
    sign = np.sign(np.take_along_axis(vmin, idx[:, None], axis=-1))
    vmin = vmin * np.where(sign == 0, 1.0, sign)
    lmax = lam[:, -1]
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = exc / np.maximum(lmax, 1e-300)[:, None]
        cond = np.where(lam[:, 0] > 0, lmax / np.maximum(lam[:, 0], 1e-300), np.inf)
    frame = pd.DataFrame({
        "t": t_end,
        "lambda_min": lam[:, 0],
        "lambda_mid": lam[:, 1],
        "lambda_max": lmax,
        "cond": cond,
        **{f"exc_{p}": exc[:, i] for i, p in enumerate(PARAMETERS)},
        **{f"rel_{p}": rel[:, i] for i, p in enumerate(PARAMETERS)},
        **{f"vmin_{p}": vmin[:, i] for i, p in enumerate(PARAMETERS)},
    })
    verdicts = {}
    for i, p in enumerate(PARAMETERS):
        verdicts[p] = ParameterVerdict(
            parameter=p,
            excited=bool(np.all(rel[:, i] >= threshold)),
            min_relative=float(np.min(rel[:, i])),
            final_relative=float(rel[-1, i]),
            final_level=float(exc[-1, i] / window),
        )
    return ExcitationAnalysis(frame=frame, verdicts=verdicts, window=float(window), threshold=float(threshold))


def default_window(loop) -> float:
    """The default PE window :math:`T_0` of an adaptive loop [s].

    One turn of the reference, :math:`2\\pi/\\eta_2^{ref}`, for the circle controller (Sec. 4.2,
    whose reference is an angular rate); 40 s for the convex-curve controller (Sec. 4.3) or a
    reference at rest.
    """
    from mmctl.control.adaptive import AdaptiveConvexController

    ctrl = loop.controller
    if loop.adaptive and not isinstance(ctrl, AdaptiveConvexController):
        rate = abs(float(np.dot(ctrl.timing.Q, ctrl.timing.w0)))
        if rate > 0:
            return 2.0 * np.pi / rate
    return 40.0


def excitation_tables(loop, timeseries: pd.DataFrame, *, window: float | None = None,
                      threshold: float = DEFAULT_THRESHOLD, stride: float | None = DEFAULT_STRIDE):
    """The PE analysis and the estimates table of an adaptive run: ``pe.csv`` and ``estimates.csv``.

    The one builder of both tables (``mmctl pe``, the report and the reproduction call it).

    Parameters
    ----------
    loop : ClosedLoop
        An adaptive loop (its true path gives the true parameters).
    timeseries : pandas.DataFrame
        Its run.
    window : float, optional
        :math:`T_0` [s] (default :func:`default_window`).
    threshold, stride : float
        See :func:`persistence_of_excitation`.

    Returns
    -------
    analysis : ExcitationAnalysis
        ``analysis.frame`` is ``pe.csv``.
    estimates : pandas.DataFrame
        ``estimates.csv`` (:func:`true_parameters`).
    """
    window = default_window(loop) if window is None else window
    analysis = persistence_of_excitation(timeseries, window=window, threshold=threshold, stride=stride)
    return analysis, true_parameters(loop, timeseries)


def true_parameters(loop, timeseries: pd.DataFrame) -> pd.DataFrame:
    """Estimates and the TRUE :math:`\\Omega^*` along a run (the simulator knows the path: ``loop.curve``).

    For a circle :math:`\\Omega^* = (r, c)`; for a curve the osculating circle at the closest
    point, :math:`(1/|\\kappa(\\lambda^*)|, \\epsilon(\\lambda^*))` (Sec. 4.3, (3.35)).
    """
    from mmctl.paths import Circle

    curve = loop.curve
    lam = timeseries["lambda_star"].to_numpy(dtype=float)
    if isinstance(curve, Circle):
        r = np.full_like(lam, curve.radius)
        c = np.broadcast_to(np.asarray(curve.center, dtype=float), lam.shape + (2,))
    else:
        r, c = curve.osculating_circle(lam)
    out = pd.DataFrame({"t": timeseries["t"].to_numpy(dtype=float)})
    for col in ("r_hat", "c1_hat", "c2_hat", "eps_est"):
        if col in timeseries:
            out[col] = timeseries[col].to_numpy(dtype=float)
    out["r_true"], out["c1_true"], out["c2_true"] = r, c[..., 0], c[..., 1]
    if "r_hat" in out:
        out["r_err"] = out["r_hat"] - out["r_true"]
        out["c_err"] = np.hypot(out["c1_hat"] - out["c1_true"], out["c2_hat"] - out["c2_true"])
    return out
