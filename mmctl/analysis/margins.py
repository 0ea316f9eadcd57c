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

With :math:`k = 1` the first continuation point is the nominal loop's orbit: its exponents are
those of ``mmctl orbit``.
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

__all__ = ["MarginOptions", "Verification", "Margin", "gain_margins", "verify_orbit_convergence", "MARGIN_COLUMNS",
           "VERIFICATION_COLUMNS"]

#: Columns of ``margins.csv``.
MARGIN_COLUMNS = ("margin", "channel", "nominal", "lower", "lower_type", "lower_bounded", "upper", "upper_type",
                  "upper_bounded", "verified", "evidence")
#: Columns of ``verification.csv``.
VERIFICATION_COLUMNS = ("margin", "channel", "bound", "value", "factor", "side", "expected", "converged", "agrees",
                        "ratio", "first_return_distance", "last_return_distance", "laps", "evidence")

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
    continuation : ContinuationOptions
    """

    gain_range: tuple = (0.05, 5.0)
    channels: tuple = ("all", 0, 1, 2, 3)
    verify_factors: tuple = (0.95, 1.05)
    laps: int = 8
    continuation: ContinuationOptions = field(default_factory=lambda: ContinuationOptions(step=0.1, step_max=0.5, easy_iterations=4,
                                                                                            stop_after_fold=0))

    def __post_init__(self):
        lo, hi = self.gain_range
        if not (0 < lo < 1 < hi and math.isfinite(hi)):
            raise MmctlInputError("margins.gain_range", f"need 0 < low < 1 < high (finite), got {self.gain_range!r}")
        for c in self.channels:
            if c != "all" and c not in (0, 1, 2, 3):
                raise MmctlInputError("margins.channels", f"expected 'all' or 0..3, got {c!r}")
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
        d = {k: getattr(self, k) for k in VERIFICATION_COLUMNS if k != "agrees"}
        d["agrees"] = self.agrees
        return {k: d[k] for k in VERIFICATION_COLUMNS}


@dataclass(frozen=True)
class Margin:
    """A margin: the interval of the parameter around its nominal value with a stable orbit.

    Attributes
    ----------
    margin : str
        What is varied (``"input gain"``).
    channel : str
        ``"all"`` or ``"u1"`` .. ``"u4"``.
    nominal : float
    lower, upper : float
        The interval's ends (the searched range's end when no loss was found there: see ``*_bounded``).
    lower_type, upper_type : str
        Boundary type (fold, torus, ...) or ``"none in range"``.
    lower_bounded, upper_bounded : bool
        True when a loss was found (the margin is the value), False when the margin is beyond the range.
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
    verification: tuple = ()
    continuation: tuple = field(default=(), repr=False)

    @property
    def verified(self) -> bool:
        """Every verification run agrees (and there is at least one)."""
        return bool(self.verification) and all(v.agrees for v in self.verification)

    def row(self) -> dict:
        ev = "; ".join(f"{v.bound} {v.side} at {v.value:.6g}: {'converges' if v.converged else 'does not converge'}"
                       f" (ratio {v.ratio:.4g})" for v in self.verification)
        return {"margin": self.margin, "channel": self.channel, "nominal": self.nominal, "lower": self.lower,
                "lower_type": self.lower_type, "lower_bounded": self.lower_bounded, "upper": self.upper,
                "upper_type": self.upper_type, "upper_bounded": self.upper_bounded, "verified": self.verified,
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
    """
    options = options or MarginOptions()
    out = []
    for channel in options.channels:
        label = "all" if channel == "all" else f"u{int(channel) + 1}"

        def loop_of(k, channel=channel):
            return replace(loop, actuator=replace(loop.actuator, gain=_gain_vector(k, channel)))

        problem_of, start, _ = loop_family_orbits(loop_of, 1.0, x0_full, sim_options=sim_options, start=start,
                                                  parameter_name=f"gain {label}")
        ends = {}
        results = []
        for bound, target in (("lower", options.gain_range[0]), ("upper", options.gain_range[1])):
            res = continue_orbit(problem_of, start.x0, start.period, 1.0, target, parameter_name=f"gain {label}",
                                 options=options.continuation)
            results.append(res)
            b = _first_loss(res)
            ends[bound] = (b.parameter, b.type, True, b) if b is not None else (target, "none in range", False, None)
            if progress:
                progress(f"input gain {label} {bound}: " + (f"{b.type} at k = {b.parameter:.6g}" if b else f"none in [{min(1, target):g}, {max(1, target):g}]"))
        verifications = []
        for bound, (value, typ, bounded, b) in ends.items():
            if not bounded:
                continue
            x_start = (b.before or b.side_before).x0
            for factor in options.verify_factors:
                k = value * factor
                inside = (k > value) if bound == "lower" else (k < value)
                conv, ratio, first, last, ev = verify_orbit_convergence(problem_of(k), x_start, start.period, laps=options.laps)
                verifications.append(Verification(
                    margin="input gain", channel=label, bound=bound, value=float(k), factor=float(factor),
                    side="inside" if inside else "outside", expected=inside, converged=conv, ratio=ratio,
                    first_return_distance=first, last_return_distance=last, laps=options.laps, evidence=ev))
        lo, up = ends["lower"], ends["upper"]
        out.append(Margin(margin="input gain", channel=label, nominal=1.0, lower=float(lo[0]), lower_type=lo[1],
                          lower_bounded=lo[2], upper=float(up[0]), upper_type=up[1], upper_bounded=up[2],
                          verification=tuple(verifications), continuation=tuple(results)))
    return out


def margins_frame(margins) -> pd.DataFrame:
    """``margins.csv`` (:data:`MARGIN_COLUMNS`)."""
    return pd.DataFrame([m.row() for m in margins], columns=list(MARGIN_COLUMNS))


def verification_frame(margins) -> pd.DataFrame:
    """``verification.csv`` (:data:`VERIFICATION_COLUMNS`)."""
    return pd.DataFrame([v.row() for m in margins for v in m.verification], columns=list(VERIFICATION_COLUMNS))
