"""Nonlinear margins of the closed loop about its periodic orbit (issue 12).

Each margin is found by continuation of the orbit (:func:`mmctl.analysis.continuation.continue_orbit`)
in the perturbing parameter from its nominal value, each way, up to the first place where the
orbit stops being orbitally asymptotically stable or stops existing (localised by bracketing),
and each is VERIFIED BY SIMULATION on both sides: at 0.95x and 1.05x of the margin the loop is
started on the orbit at the boundary and its Poincaré returns are watched: they contract
towards the orbit inside, and do not (or the run leaves the domain) outside.

* input gain margin: the plant input (the preliminary feedback's force :math:`u`, Eq. (2.27))
  scaled by :math:`k` (:class:`mmctl.closedloop.Actuator`), all channels together and each
  channel alone: the interval of :math:`k` around 1 with a stable orbit.

* parameter-mismatch margins: one plant parameter (a mass, the inertia, a link length; Sec. 2.2,
  :class:`mmctl.model.RobotParams`) varied in the plant only, the controller's model (its
  preliminary feedback (2.27) and its output map) FIXED at the nominal values: the interval of the
  parameter around its nominal value with a stable orbit, and the residual distance to the path on
  the orbit inside it (the TRUE end effector, plant kinematics, projected on the path: with the
  controller's model wrong the output it zeroes is not the true distance).

With :math:`k = 1` (or the nominal parameter) the first continuation point is the nominal loop's
orbit: its exponents are those of ``mmctl orbit``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import pandas as pd
from scipy import integrate

from mmctl.analysis.continuation import ContinuationOptions, ContinuationResult, continue_orbit, loop_family_orbits
from mmctl.errors import MmctlInputError

__all__ = ["orbit_input_peaks", "saturation_frame", "SATURATION_COLUMNS", "MarginOptions", "Verification", "Margin", "gain_margins", "mismatch_margins", "orbit_residual_distance",
           "MISMATCH_PARAMETERS", "verify_orbit_convergence", "MARGIN_COLUMNS",
           "VERIFICATION_COLUMNS"]

#: Columns of ``margins.csv``.
MARGIN_COLUMNS = ("quantity", "channel", "nominal", "lower", "lower_type", "lower_bounded", "upper", "upper_type",
                  "upper_bounded", "residual_distance_nominal", "residual_distance_max", "verified", "evidence")
#: Columns of ``verification.csv``.
VERIFICATION_COLUMNS = ("quantity", "channel", "bound", "value", "factor", "side", "expected", "converged", "agrees",
                        "ratio", "first_return_distance", "last_return_distance", "laps_watched", "evidence")

#: Columns of ``saturation.csv``.
SATURATION_COLUMNS = ("input", "max_abs_u_on_orbit", "u_max", "saturation_margin", "saturates")

#: Plant parameters with a mismatch margin (:class:`mmctl.model.RobotParams`).
MISMATCH_PARAMETERS = ("mb", "m1", "m2", "Iz", "l1", "l2")

_LOSS_TYPES = ("fold", "branch point", "period doubling", "torus", "domain", "lost", "stability")


@dataclass(frozen=True)
class MarginOptions:
    """Options of the margins (keyword-only, all with defaults).

    Parameters
    ----------
    gain_range : (float, float)
        Input gains searched: the continuation runs from 1 down to ``gain_range[0]`` and up to
        ``gain_range[1]``; a margin beyond is reported as a bound (``*_bounded = False``).
    channels : tuple
        ``"all"`` and/or channel indices 0..3 (the four generalized forces).
    verify_factors : (float, float)
        The simulations' values relative to the margin (0.95x and 1.05x).
    laps : int
        Poincaré returns watched by each verification run.
    mismatch_range : (float, float)
        Plant-parameter values searched relative to the nominal value: the continuation runs
        from the nominal value ``p0`` down to ``mismatch_range[0] * p0`` and up to
        ``mismatch_range[1] * p0``.
    continuation : ContinuationOptions
    residual_samples : int
        Points of the orbit at which the residual distance is evaluated.
    """

    gain_range: tuple = (0.05, 5.0)
    channels: tuple = ("all", 0, 1, 2, 3)
    verify_factors: tuple = (0.95, 1.05)
    laps: int = 8
    mismatch_range: tuple = (0.2, 5.0)
    residual_samples: int = 128
    continuation: ContinuationOptions = field(default_factory=lambda: ContinuationOptions(step=0.1, step_max=0.5, easy_iterations=4,
                                                                                            stop_after_fold=0))

    def __post_init__(self):
        lo, hi = self.gain_range
        if not (0 < lo < 1 < hi and math.isfinite(hi)):
            raise MmctlInputError("margins.gain_range", f"need 0 < low < 1 < high (finite), got {self.gain_range!r}")
        for c in self.channels:
            if c != "all" and c not in (0, 1, 2, 3):
                raise MmctlInputError("margins.channels", f"expected 'all' or 0..3, got {c!r}")
        mlo, mhi = self.mismatch_range
        if not (0 < mlo < 1 < mhi and math.isfinite(mhi)):
            raise MmctlInputError("margins.mismatch_range", f"need 0 < low < 1 < high (finite), got {self.mismatch_range!r}")
        if not (isinstance(self.laps, int) and self.laps >= 3):
            raise MmctlInputError("margins.laps", f"must be an integer >= 3, got {self.laps!r}")


@dataclass(frozen=True)
class Verification:
    """One verification run: the loop at ``value`` started on the boundary's orbit."""

    margin: str
    channel: str
    bound: str
    value: float
    factor: float
    side: str
    expected: bool
    converged: bool
    ratio: float
    first_return_distance: float
    last_return_distance: float
    laps: int
    evidence: str

    @property
    def agrees(self) -> bool:
        """True when the run did what the margin says (converged inside, not outside)."""
        return self.converged == self.expected

    def row(self) -> dict:
        d = {k: getattr(self, k) for k in VERIFICATION_COLUMNS if k not in ("agrees", "quantity", "laps_watched")}
        d["agrees"] = self.agrees
        d["quantity"] = self.margin
        d["laps_watched"] = self.laps
        return {k: d[k] for k in VERIFICATION_COLUMNS}


@dataclass(frozen=True)
class Margin:
    """A margin: the interval of the parameter around its nominal value with a stable orbit.

    Attributes
    ----------
    margin : str
        What is varied (``"input gain"``, ``"plant mismatch"``).
    channel : str
        ``"all"`` or ``"u1"`` .. ``"u4"`` (input gain); the plant parameter's name (mismatch).
    nominal : float
    lower, upper : float
        The interval's ends (the searched range's end when no loss was found there: see ``*_bounded``).
    lower_type, upper_type : str
        Boundary type (fold, torus, ...) or ``"none in range"``.
    lower_bounded, upper_bounded : bool
        True when a loss was found (the margin is the value), False when the margin is beyond the range.
    residual_distance_nominal : float
        Max over the orbit of the TRUE end effector's distance to the path at the nominal value [m].
    residual_distance_max : float
        The largest of those maxima over the stable continuation points inside the interval [m].
    verification : tuple of Verification
    continuation : tuple of ContinuationResult
        Downwards and upwards.
    """

    margin: str
    channel: str
    nominal: float
    lower: float
    lower_type: str
    lower_bounded: bool
    upper: float
    upper_type: str
    upper_bounded: bool
    residual_distance_nominal: float = float("nan")
    residual_distance_max: float = float("nan")
    verification: tuple = ()
    continuation: tuple = field(default=(), repr=False)

    @property
    def verified(self) -> bool:
        """Every verification run agrees (and there is at least one)."""
        return bool(self.verification) and all(v.agrees for v in self.verification)

    def row(self) -> dict:
        ev = "; ".join(f"{v.bound} {v.side} at {v.value:.6g}: {'converges' if v.converged else 'does not converge'}"
                       f" (ratio {v.ratio:.4g})" for v in self.verification)
        return {"quantity": self.margin, "channel": self.channel, "nominal": self.nominal, "lower": self.lower,
                "lower_type": self.lower_type, "lower_bounded": self.lower_bounded, "upper": self.upper,
                "upper_type": self.upper_type, "upper_bounded": self.upper_bounded,
                "residual_distance_nominal": self.residual_distance_nominal,
                "residual_distance_max": self.residual_distance_max, "verified": self.verified,
                "evidence": ev}


# ----------------------------------------------------------------------------- verification by simulation


def verify_orbit_convergence(problem, x_start, period, *, laps: int = 8, rtol: float = 1e-10, atol: float = 1e-10):
    """Start on ``x_start`` and watch ``laps`` Poincaré returns of ``problem`` (a :class:`PeriodicProblem`).

    Returns
    -------
    converged : bool
        The returns contract: the distance between consecutive returns (modulo whole turns)
        shrinks by the geometric-mean ratio ``ratio < 1`` and the run stays in the domain.
    ratio, first, last : float
    evidence : str
    """
    x_start = np.asarray(x_start, dtype=float)
    s = problem.section
    f0 = np.asarray(problem.field(0.0, x_start), dtype=float)
    from mmctl.analysis.floquet import central_difference_jacobian

    gs = central_difference_jacobian(lambda t, X: np.asarray(s(X))[..., None], 0.0, x_start)[0]
    direction = 1.0 if float(gs @ f0) > 0 else -1.0

    def event(t, x):
        return float(np.asarray(s(x[None]))[0])

    event.direction = direction
    shift = np.zeros(x_start.size) if problem.shift is None else np.asarray(problem.shift, dtype=float)
    try:
        sol = integrate.solve_ivp(problem.field, (0.0, (laps + 0.5) * period), x_start, method="DOP853", rtol=rtol, atol=atol,
                                  events=event, dense_output=True)
    except (RuntimeError, ValueError, np.linalg.LinAlgError, MmctlInputError) as exc:
        return False, float("nan"), float("nan"), float("nan"), f"the run failed: {exc}"
    te, ye = sol.t_events[0], sol.y_events[0]
    keep = te > 0.5 * period
    te, ye = te[keep], ye[keep]
    if not sol.success:
        return False, float("nan"), float("nan"), float("nan"), f"the run stopped: {sol.message}"
    if problem.domain is not None:
        margin, what = problem.domain(sol.sol, sol.t[-1])
        if margin <= 0:
            return False, float("nan"), float("nan"), float("nan"), f"the run left the domain ({what})"
    pts = np.vstack([x_start[None], ye])
    if len(pts) < 3:
        return False, float("nan"), float("nan"), float("nan"), f"only {len(ye)} return(s) to the section in {laps} periods"
    d = np.array([float(np.max(np.abs(pts[j + 1] - pts[j] - shift))) for j in range(len(pts) - 1)])
    first, last = float(d[0]), float(d[-1])
    if not (np.all(np.isfinite(d))):
        return False, float("nan"), first, last, "non-finite returns"
    if last <= 1e-11:
        return True, 0.0, first, last, f"the returns closed to {last:.1e} (max norm)"
    ratio = (last / first) ** (1.0 / (len(d) - 1)) if first > 0 else float("inf")
    converged = bool(ratio < 1.0)
    return converged, float(ratio), first, last, (
        f"{len(d)} returns: distance between consecutive returns {first:.3e} -> {last:.3e}, geometric ratio per lap "
        f"{ratio:.4g}")


# ----------------------------------------------------------------------------- gain margins


def _gain_vector(k, channel):
    if channel == "all":
        return (float(k),) * 4
    g = [1.0] * 4
    g[int(channel)] = float(k)
    return tuple(g)


def _first_loss(result: ContinuationResult):
    for b in result.boundaries:
        if b.type in _LOSS_TYPES and (b.side_before is None or b.side_before.stability == "stable" or b.type == "lost"):
            return b
    return None


def orbit_residual_distance(loop, template, point, *, samples: int = 128) -> float:
    """Max over one period of the TRUE end effector's distance to the path on a continuation point's orbit.

    Parameters
    ----------
    loop : ClosedLoop
        The loop of the point (its plant's kinematics give the end effector).
    template : ndarray, shape (n_full,)
        Full state holding the orbit space's constant components.
    point : ContinuationPoint
    samples : int

    Returns
    -------
    float
        :math:`\\max_t |d(t)|` [m], :math:`d` the signed distance of :math:`p(q)` (Eq. (2.5), plant
        parameters) to the path's closest point (Eq. (3.7)); NaN without a dense orbit.
    """
    from mmctl import model
    from mmctl.analysis.orbits import OrbitSpace

    if point.orbit is None:
        return float("nan")
    space = OrbitSpace.from_loop(loop, template)
    t = np.linspace(0.0, point.period, samples, endpoint=False)
    X = space.full(np.asarray(point.orbit(t)).T)
    p = model.end_effector(X[..., :5], loop.plant)
    return float(np.max(np.abs(loop.curve.project(p).distance)))


def _margin_by_continuation(loop_of, p0, low, high, *, margin, label, x0_full, sim_options, options, start, progress,
                            residual: bool) -> Margin:
    """Continue the orbit of ``loop_of(p)`` from ``p0`` down to ``low`` and up to ``high``; verify each loss found."""
    problem_of, start, _ = loop_family_orbits(loop_of, p0, x0_full, sim_options=sim_options, start=start,
                                              parameter_name=f"{margin} {label}")
    template = start.space.template.copy()
    ends, results = {}, []
    for bound, target in (("lower", low), ("upper", high)):
        res = continue_orbit(problem_of, start.x0, start.period, p0, target, parameter_name=f"{margin} {label}",
                             options=options.continuation)
        results.append(res)
        b = _first_loss(res)
        ends[bound] = (b.parameter, b.type, True, b) if b is not None else (target, "none in range", False, None)
        if progress:
            progress(f"{margin} {label} {bound}: " + (f"{b.type} at {b.parameter:.6g}" if b else
                                                     f"none in [{min(p0, target):g}, {max(p0, target):g}]"))
    lo, up = ends["lower"], ends["upper"]
    res_nominal = res_max = float("nan")
    if residual:
        dists = []
        for res in results:
            for pt in res.points:
                if lo[0] <= pt.parameter <= up[0] and pt.stability == "stable":
                    dists.append((pt.parameter, orbit_residual_distance(loop_of(pt.parameter), template, pt,
                                                                        samples=options.residual_samples)))
        if results[0].points:
            first = results[0].points[0]
            res_nominal = orbit_residual_distance(loop_of(first.parameter), template, first, samples=options.residual_samples)
        finite = [d for _, d in dists if math.isfinite(d)]
        res_max = max(finite) if finite else float("nan")
    verifications = []
    for bound, (value, typ, bounded, b) in ends.items():
        if not bounded:
            continue
        x_start = (b.before or b.side_before).x0
        for factor in options.verify_factors:
            v = value * factor
            inside = (v > value) if bound == "lower" else (v < value)
            conv, ratio, first, last, ev = verify_orbit_convergence(problem_of(v), x_start, start.period, laps=options.laps)
            verifications.append(Verification(
                margin=margin, channel=label, bound=bound, value=float(v), factor=float(factor),
                side="inside" if inside else "outside", expected=inside, converged=conv, ratio=ratio,
                first_return_distance=first, last_return_distance=last, laps=options.laps, evidence=ev))
    return Margin(margin=margin, channel=label, nominal=float(p0), lower=float(lo[0]), lower_type=lo[1],
                  lower_bounded=lo[2], upper=float(up[0]), upper_type=up[1], upper_bounded=up[2],
                  residual_distance_nominal=res_nominal, residual_distance_max=res_max,
                  verification=tuple(verifications), continuation=tuple(results))


def gain_margins(loop, x0_full, *, sim_options=None, options: MarginOptions | None = None, start=None,
                 progress: Callable | None = None) -> list:
    """Input gain margins of the loop's periodic orbit, all channels and per channel.

    Parameters
    ----------
    loop : ClosedLoop
        The nominal loop (its actuator's gain is replaced by :math:`k`).
    x0_full : array_like, shape (n_full,)
        Initial state of the transient that finds the nominal orbit.
    sim_options : SimOptions, optional
    options : MarginOptions, optional
    start : OrbitAnalysis, optional
        The nominal orbit, when already found.
    progress : callable, optional
        ``progress(text)``.

    Returns
    -------
    list of Margin
        One per channel; the residual distances are left NaN (see :func:`mismatch_margins`).
    """
    options = options or MarginOptions()
    out = []
    for channel in options.channels:
        label = "all" if channel == "all" else f"u{int(channel) + 1}"

        def loop_of(k, channel=channel):
            return replace(loop, actuator=replace(loop.actuator, gain=_gain_vector(k, channel)))

        out.append(_margin_by_continuation(loop_of, 1.0, options.gain_range[0], options.gain_range[1], margin="input gain",
                                           label=label, x0_full=x0_full, sim_options=sim_options, options=options,
                                           start=start, progress=progress, residual=False))
    return out


def mismatch_margins(loop, x0_full, parameters=MISMATCH_PARAMETERS, *, sim_options=None, options: MarginOptions | None = None,
                     start=None, progress: Callable | None = None) -> list:
    """Parameter-mismatch margins: each plant parameter varied alone, the controller's model fixed.

    For each name the loop's plant becomes ``replace(loop.plant, name=value)`` (the controller,
    its nominal :class:`~mmctl.model.RobotParams` and its output map untouched) and the orbit is
    continued from the nominal value ``p0`` down to ``options.mismatch_range[0] * p0`` and up to
    ``options.mismatch_range[1] * p0``.

    Parameters
    ----------
    loop : ClosedLoop
        The nominal loop (plant and controller's model may already differ).
    x0_full : array_like, shape (n_full,)
    parameters : sequence of str
        Names in :data:`MISMATCH_PARAMETERS`.
    sim_options, options, start, progress
        As :func:`gain_margins` (``start``: the orbit at the nominal plant).

    Returns
    -------
    list of Margin
        ``channel`` is the parameter's name; ``residual_distance_nominal`` (0 up to the
        shooting's accuracy when the plant equals the controller's model) and
        ``residual_distance_max`` over the stable interval.

    Raises
    ------
    MmctlInputError
        ``margins.mismatch`` for a name that is not a plant parameter.
    """
    options = options or MarginOptions()
    for name in parameters:
        if name not in MISMATCH_PARAMETERS:
            raise MmctlInputError("margins.mismatch", f"expected plant parameters among {', '.join(MISMATCH_PARAMETERS)}, got {name!r}")
    out = []
    for name in parameters:
        p0 = float(getattr(loop.plant, name))

        def loop_of(value, name=name):
            return replace(loop, plant=replace(loop.plant, **{name: float(value)}))

        out.append(_margin_by_continuation(loop_of, p0, options.mismatch_range[0] * p0, options.mismatch_range[1] * p0,
                                           margin="plant mismatch", label=name, x0_full=x0_full, sim_options=sim_options,
                                           options=options, start=start, progress=progress, residual=True))
    return out


def orbit_input_peaks(loop, orbit_analysis, *, samples: int = 512) -> np.ndarray:
    """Largest force each input is asked for on the orbit: :math:`\\max_t |k_i u_i(t)|`, shape (4,).

    ``u`` is the preliminary feedback's force (2.27) before the saturation (what the
    controller demands), times the actuator's gain; ``orbit_analysis`` an
    :class:`~mmctl.analysis.orbits.OrbitAnalysis` with an orbit.
    """
    from mmctl import model

    space = orbit_analysis.space
    t = np.linspace(0.0, orbit_analysis.period, samples, endpoint=False)
    X = space.full(np.asarray(orbit_analysis.shooting.orbit(t)).T)
    q, v, _ = loop.split(X)
    sig = loop.controller_signals(X)
    u = model.preliminary_feedback(q, v, sig.tau, loop.controller.params) * np.asarray(loop.actuator.gain)
    return np.max(np.abs(u), axis=0)


def saturation_frame(loop, orbit_analysis, *, samples: int = 512) -> pd.DataFrame:
    """``saturation.csv``: per input the peak force on the orbit, the limit and the margin ``u_max / peak``.

    A margin above 1: the orbit never reaches the limit (the saturated loop has the same
    orbit); at or below 1 the orbit saturates (``saturates``) and the nominal orbit is not the
    saturated loop's.  ``u_max = inf`` (no ``[actuators]`` limit): margin ``inf``.
    """
    peaks = orbit_input_peaks(loop, orbit_analysis, samples=samples)
    rows = []
    for i, (peak, lim) in enumerate(zip(peaks, loop.actuator.u_max)):
        margin = float(lim / peak) if peak > 0 else math.inf
        rows.append({"input": f"u{i + 1}", "max_abs_u_on_orbit": float(peak), "u_max": float(lim),
                     "saturation_margin": margin, "saturates": bool(margin <= 1.0)})
    return pd.DataFrame(rows, columns=list(SATURATION_COLUMNS))


def margins_frame(margins) -> pd.DataFrame:
    """``margins.csv`` (:data:`MARGIN_COLUMNS`)."""
    return pd.DataFrame([m.row() for m in margins], columns=list(MARGIN_COLUMNS))


def verification_frame(margins) -> pd.DataFrame:
    """``verification.csv`` (:data:`VERIFICATION_COLUMNS`)."""
    return pd.DataFrame([v.row() for m in margins for v in m.verification], columns=list(VERIFICATION_COLUMNS))
