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
from typing import Callable, NamedTuple

import numpy as np
import pandas as pd

from mmctl.analysis.continuation import (BoundaryType, ContinuationOptions, ContinuationResult, classify_crossing, continue_orbit,
                                         loop_family_orbits)
from mmctl.errors import MmctlInputError

__all__ = ["orbit_input_peaks", "saturation_frame", "SATURATION_COLUMNS", "MarginOptions", "Verification", "Margin", "gain_margins", "mismatch_margins", "orbit_residual_distance",
           "MISMATCH_PARAMETERS", "verify_orbit_convergence", "MARGIN_COLUMNS", "ReturnCheck", "oscillation_window",
           "return_trend", "reference_orbit", "reference_distances", "REFERENCE_FLOOR", "REFERENCE_STEPS",
           "VERIFICATION_RETURN_COLUMNS", "verification_returns_frame",
           "VERIFICATION_COLUMNS", "DelayOptions", "delay_margins", "verify_delay_convergence",
           "linear_delay_margins", "why_no_compiled_delay_field", "delay_insertion_points", "DELAY_COLUMNS", "DELAY_POINT_EXPLANATIONS", "delay_explanation", "delay_frame"]

#: Columns of ``margins.csv``.
MARGIN_COLUMNS = ("quantity", "channel", "nominal", "lower", "lower_type", "lower_bounded", "upper", "upper_type",
                  "upper_bounded", "residual_distance_nominal", "residual_distance_max", "verified", "evidence")
#: Columns of ``verification.csv``.
VERIFICATION_COLUMNS = ("quantity", "channel", "bound", "value", "factor", "side", "expected", "converged", "decided",
                        "agrees", "ratio", "measured_from", "start_distance", "first_return_distance",
                        "last_return_distance", "laps_watched", "window", "evidence")

#: Columns of ``verification_returns.csv``.
VERIFICATION_RETURN_COLUMNS = ("quantity", "channel", "bound", "factor", "value", "side", "measured_from", "lap",
                               "run_distance")

#: Columns of ``saturation.csv``.
SATURATION_COLUMNS = ("input", "max_abs_u_on_orbit", "u_max", "saturation_margin", "saturates")

#: Plant parameters with a mismatch margin (:class:`mmctl.model.RobotParams`).
MISMATCH_PARAMETERS = ("mb", "m1", "m2", "Iz", "l1", "l2")

# the boundary types that end a margin's interval (every type a continuation reports)
_LOSS_TYPES = frozenset({BoundaryType.FOLD, BoundaryType.BRANCH_POINT, BoundaryType.PERIOD_DOUBLING, BoundaryType.TORUS,
                         BoundaryType.DOMAIN, BoundaryType.LOST, BoundaryType.STABILITY})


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
    laps, laps_max : int
        Poincaré returns watched by each verification run: at least ``laps`` (and two windows),
        doubled while the trend is undecided, at most ``laps_max``
        (:func:`verify_orbit_convergence`).
    decisive : float
        Factor by which the last window's largest return distance must be below (contracts) or
        above (grows) the first window's for a verdict (:func:`return_trend`).
    mismatch_range : (float, float)
        Plant-parameter values searched relative to the nominal value: the continuation runs
        from the nominal value ``p0`` down to ``mismatch_range[0] * p0`` and up to
        ``mismatch_range[1] * p0``.
    continuation : ContinuationOptions
    residual_samples : int
        Points of the orbit at which the residual distance is evaluated.
    perturbation : float
        A verification run starts on the boundary's orbit; when that is nearer than this (max
        norm) to the orbit at the verified value, every coordinate is displaced by it (a run that
        starts on the orbit it is checked against shows nothing).
    """

    gain_range: tuple = (0.05, 5.0)
    channels: tuple = ("all", 0, 1, 2, 3)
    verify_factors: tuple = (0.95, 1.05)
    laps: int = 8
    laps_max: int = 64
    decisive: float = 2.0
    mismatch_range: tuple = (0.2, 5.0)
    residual_samples: int = 128
    perturbation: float = 1e-4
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
        _check_laps("margins", self.laps, self.laps_max, self.decisive)
        if isinstance(self.perturbation, bool) or not (isinstance(self.perturbation, (int, float))
                                                       and 0 < self.perturbation < math.inf):
            raise MmctlInputError("margins.perturbation", f"must be a positive finite distance, got {self.perturbation!r}")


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
    decided: bool = True
    window: int = 1
    measured_from: str = "consecutive returns"
    start_distance: float = float("nan")
    #: every distance judged, in lap order (:attr:`ReturnCheck.distances`): ``verification_returns.csv``
    distances: tuple = field(default=(), repr=False, compare=False)

    @property
    def agrees(self) -> bool:
        """True when the run decided and did what the margin says (converged inside, not outside)."""
        return self.decided and self.converged == self.expected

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
    lower_type, upper_type : BoundaryType
        Boundary type (``FOLD``, ``TORUS``, ...) or ``NONE_IN_RANGE`` (str-valued: ``"fold"``, ``"none in range"``).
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
    lower_type: BoundaryType
    lower_bounded: bool
    upper: float
    upper_type: BoundaryType
    upper_bounded: bool
    residual_distance_nominal: float = float("nan")
    residual_distance_max: float = float("nan")
    verification: tuple = ()
    continuation: tuple = field(default=(), repr=False)
    #: Margin-specific evidence (the delay margin: ``scan``, ``convergence`` DataFrames, ``order``).
    details: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def verified(self) -> bool:
        """Every verification run agrees (and there is at least one)."""
        return bool(self.verification) and all(v.agrees for v in self.verification)

    def row(self) -> dict:
        ev = "; ".join(f"{v.bound} {v.side} at {v.value:.6g}: "
                       f"{'converges' if v.converged else 'does not converge' if v.decided else 'undecided'}"
                       f" (ratio {v.ratio:.4g})" for v in self.verification)
        return {"quantity": self.margin, "channel": self.channel, "nominal": self.nominal, "lower": self.lower,
                "lower_type": self.lower_type, "lower_bounded": self.lower_bounded, "upper": self.upper,
                "upper_type": self.upper_type, "upper_bounded": self.upper_bounded,
                "residual_distance_nominal": self.residual_distance_nominal,
                "residual_distance_max": self.residual_distance_max, "verified": self.verified,
                "evidence": ev}


# ----------------------------------------------------------------------------- verification by simulation


def _verification(chk: ReturnCheck, *, margin, channel, bound, value, factor, inside) -> Verification:
    """A :class:`Verification` row from a run's :class:`ReturnCheck`."""
    return Verification(margin=margin, channel=channel, bound=bound, value=value, factor=factor,
                        side="inside" if inside else "outside", expected=inside, converged=chk.converged, ratio=chk.ratio,
                        first_return_distance=chk.first, last_return_distance=chk.last, laps=chk.laps,
                        evidence=chk.evidence, decided=chk.decided, window=chk.window, measured_from=chk.measured_from,
                        start_distance=chk.start, distances=tuple(chk.distances))


def _check_laps(prefix: str, laps, laps_max, decisive) -> None:
    """Validate a verification's ``laps``, ``laps_max`` and ``decisive`` (fields ``<prefix>.laps`` ...)."""
    if isinstance(laps, bool) or not (isinstance(laps, int) and laps >= 3):
        raise MmctlInputError(f"{prefix}.laps", f"must be an integer >= 3, got {laps!r}")
    if isinstance(laps_max, bool) or not (isinstance(laps_max, int) and laps <= laps_max <= MAX_VERIFICATION_LAPS):
        raise MmctlInputError(f"{prefix}.laps_max", f"must be an integer in [laps = {laps}, {MAX_VERIFICATION_LAPS}], "
                                                    f"got {laps_max!r}")
    if isinstance(decisive, bool) or not (isinstance(decisive, (int, float)) and math.sqrt(2.0) < decisive < math.inf):
        raise MmctlInputError(f"{prefix}.decisive", f"must be finite and exceed sqrt(2) (the most by which a window's maximum "
                                                    f"can miss the envelope, return_trend), got {decisive!r}")


#: Most laps a verification run may watch (``laps_max``).
MAX_VERIFICATION_LAPS = 1024
#: Longest window of :func:`oscillation_window` (a slower rotation is compared over this many returns).
MAX_WINDOW = 16
#: A verification run whose distance between consecutive returns grows beyond this many times its first one
#: (and beyond :data:`DEPARTURE_FLOOR`) has left the orbit's neighbourhood: it does not converge to the orbit, even
#: when it settles afterwards (on another cycle: measured on the rate-limited loop's 1.05x delay run, 1e-4 -> 13).
#: A linear mode's distances vary within one rotation by at most its eccentricity squared (64 for the
#: eccentricity 8 of tests/test_verification_trend.py), far below it.
DEPARTURE = 1e3
#: Distances below this are integration noise for the departure test.
DEPARTURE_FLOOR = 1e-6
#: A return within this (max norm) of the orbit at the verified value has reached it to the runs' accuracy: the
#: rate-limited loop's delay-differential run at 0.95x its margin (rtol = atol = 1e-10) settles at 1e-11..8e-9 from
#: the Padé-8 orbit (docs/robustness.md).  Windows at or below it count as contracted.
REFERENCE_FLOOR = 1e-7
#: The two measures of a verification run (``measured_from``).
FROM_ORBIT, FROM_RETURNS = "orbit at the value", "consecutive returns"


class ReturnCheck(NamedTuple):
    """What a verification run saw (:func:`verify_orbit_convergence`, :func:`verify_delay_convergence`).

    Attributes
    ----------
    converged : bool
        The returns contract towards the orbit (decided), or closed to 1e-11.
    ratio : float
        Geometric-mean change per lap of the window maxima,
        :math:`(d_\\mathrm{last} / d_\\mathrm{first})^{1/(n - w)}` (NaN when the run failed).
    first, last : float
        Largest distance between consecutive returns in the first and in the last window.
    laps : int
        Laps integrated (the last attempt).
    window : int
        Returns per window.
    decided : bool
        False when ``laps_max`` laps did not settle the trend (then ``converged`` is False).
    evidence : str
    measured_from : str
        :data:`FROM_ORBIT`: ``first``, ``last`` (and ``start``) are distances of the returns FROM
        the orbit at the verified value; :data:`FROM_RETURNS`: between consecutive returns (no
        orbit there: e.g. beyond a fold).
    start : float
        The start's distance from the orbit at the verified value (NaN: measured between returns).
    distances : tuple of float
        Every distance judged, in lap order (:data:`FROM_ORBIT`: the start's first, then each
        return's; :data:`FROM_RETURNS`: between return j - 1 and j, the start being return 0).
    """

    converged: bool
    ratio: float
    first: float
    last: float
    laps: int
    window: int
    decided: bool
    evidence: str
    measured_from: str = FROM_RETURNS
    start: float = math.nan
    distances: tuple = ()


def oscillation_window(multiplier, *, cap: int = MAX_WINDOW, laps_max: int = 64) -> int:
    """Returns per window over which the distance between consecutive returns is compared.

    Along a complex pair :math:`\\mu = |\\mu| e^{i\\theta}` whose eigenvectors are far from
    orthogonal (an eccentric mode), the deviation after :math:`j` laps is
    :math:`|\\mu|^j E R(j\\theta) c` (:math:`R` a rotation, :math:`E` the real eigenbasis); any
    norm of it is :math:`|\\mu|^j` times a factor of period :math:`\\pi` in :math:`j\\theta`, i.e.
    one that repeats every :math:`P = 2\\pi / \\mathrm{dist}(2\\theta, 2\\pi\\mathbb{Z})` laps and
    can vary by the eccentricity within one repetition.  Window maxima over :math:`\\lceil P \\rceil`
    consecutive returns follow the envelope :math:`|\\mu|^j`; single returns (or too short windows)
    can read a decaying mode as growing (measured on the rate-limited loop: docs/robustness.md).

    Parameters
    ----------
    multiplier : complex
        The leading transverse Floquet multiplier (NaN: unknown).
    cap : int
        Longest window.
    laps_max : int
        The longest watch: a rotation whose phase :math:`2\\theta j` moves by less than 0.5 rad over
        it leaves the factor nearly constant, and needs no window.

    Returns
    -------
    int
        1 for a real multiplier (no rotation), an unknown one or a rotation too slow to matter
        within ``laps_max`` laps, else :math:`\\min(\\lceil P \\rceil, \\mathrm{cap})`.
    """
    mu = complex(multiplier)
    if not (math.isfinite(mu.real) and math.isfinite(mu.imag)) or mu == 0:
        return 1
    two = (2.0 * abs(math.atan2(mu.imag, mu.real))) % (2.0 * math.pi)
    dist = min(two, 2.0 * math.pi - two)
    if dist * laps_max < 0.5:  # a real multiplier (or nearly): the max norm is monotone over the watch
        return 1
    return int(min(cap, math.ceil(2.0 * math.pi / dist - 1e-9)))


def return_trend(distances, window: int = 1, *, decisive: float = 2.0) -> tuple:
    """The trend of the distances between consecutive Poincaré returns over windows of ``window`` returns.

    Parameters
    ----------
    distances : array_like, shape (n,)
        :math:`d_j = \\|x_{j+1} - x_j - \\mathrm{shift}\\|_\\infty`, in lap order; ``n >= 2 window``.
    window : int
        Returns per window (:func:`oscillation_window`).
    decisive : float
        ``"contracts"`` when the last window's maximum is at most the first's divided by it and
        below the previous window's; ``"grows"`` when it is at least the first's times it and
        above the previous window's; else ``"undecided"``.  It must exceed :math:`\\sqrt 2`: a
        window of at least one oscillation holds a return within a quarter of the rotation's
        half-period of the envelope's peak, so its maximum is at least :math:`1/\\sqrt 2` of the
        envelope (the max norm is a maximum of rectified sinusoids of the rotation angle).  For
        one mode of modulus :math:`|\\mu|` the last-to-first ratio is then within
        :math:`\\sqrt 2\\, |\\mu|^{\\pm(w - 1)}` of :math:`|\\mu|^{n - w}` (the peak sample anywhere in
        its window), so with ``n >= 2 window`` a decaying mode cannot read "grows" (nor a growing
        one "contracts"); tested on random eccentric planar maps.

    Returns
    -------
    verdict : str
    ratio : float
        :math:`(d_\\mathrm{last} / d_\\mathrm{first})^{1/(n - w)}` of the window maxima.
    first, last, previous : float
        Window maxima: the first, the last and the one before the last window.
    """
    d = np.asarray(distances, dtype=float).reshape(-1)
    w = int(window)
    if w < 1 or d.size < 2 * w:
        raise MmctlInputError("distances", f"need at least 2 windows of {w} returns, got {d.size}")
    first, last, previous = float(d[:w].max()), float(d[-w:].max()), float(d[-2 * w:-w].max())
    ratio = (last / first) ** (1.0 / (d.size - w)) if first > 0 else math.inf
    if last <= first / decisive and last < previous:
        verdict = "contracts"
    elif last >= first * decisive and last > previous:
        verdict = "grows"
    else:
        verdict = "undecided"
    return verdict, float(ratio), first, last, previous


def _check_window(window) -> int:
    """``window`` as an int >= 1 (a verification's returns per window), else MmctlInputError naming it."""
    if isinstance(window, bool) or not (isinstance(window, (int, np.integer)) and 1 <= window <= MAX_WINDOW * 64):
        raise MmctlInputError("window", f"must be an integer >= 1, got {window!r}")
    return int(window)


def _return_distances(points, shift) -> np.ndarray:
    """:math:`\\|x_{j+1} - x_j - \\mathrm{shift}\\|_\\infty` between consecutive points (shape (k - 1,))."""
    pts = np.asarray(points, dtype=float)
    return np.max(np.abs(pts[1:] - pts[:-1] - shift), axis=1)


def reference_distances(points, reference, shift) -> np.ndarray:
    """Max-norm distances of ``points`` from ``reference``, the turning coordinates taken modulo their whole turns.

    Parameters
    ----------
    points : array_like, shape (k, n)
        The start and the Poincaré returns of a run.
    reference : array_like, shape (n,)
        The orbit's point on the section.
    shift : array_like, shape (n,)
        Whole turns per lap (:math:`2\\pi m`; 0 for the coordinates that do not turn): a coordinate
        with a nonzero shift is compared modulo it, so the distance does not depend on the lap count.

    Returns
    -------
    ndarray, shape (k,)
    """
    dx = np.asarray(points, dtype=float) - np.asarray(reference, dtype=float)
    per = np.abs(np.asarray(shift, dtype=float))
    dx = np.where(per > 0, dx - per * np.round(dx / np.where(per > 0, per, 1.0)), dx)
    return np.max(np.abs(dx), axis=1)


def _reference_start(reference, x_start, shift, floor) -> tuple:
    """``(measured_from, start distance)`` of a verification run; MmctlInputError for a bad ``reference``/``floor``."""
    if reference is None:
        return FROM_RETURNS, math.nan
    ref = np.asarray(reference, dtype=float)
    if ref.shape != x_start.shape or not np.all(np.isfinite(ref)):
        raise MmctlInputError("reference", f"must be a finite state of shape {x_start.shape}, got shape {ref.shape}")
    if not (isinstance(floor, (int, float)) and not isinstance(floor, bool) and 0 < floor < math.inf):
        raise MmctlInputError("floor", f"must be a positive finite distance, got {floor!r}")
    return FROM_ORBIT, float(reference_distances(x_start[None], ref, shift)[0])


def _distances_so_far(points, reference, shift) -> tuple:
    """The distances a run's returns so far give (from ``reference``, or between consecutive ones) as floats."""
    pts = np.asarray(points, dtype=float).reshape(len(points), -1)
    if reference is not None:
        return tuple(float(x) for x in reference_distances(pts, reference, shift))
    return tuple(float(x) for x in _return_distances(pts, shift)) if len(pts) > 1 else ()


def _judge(dist, laps, laps_max, window, decisive, what, *, reference: bool = False, floor: float = 1e-11):
    """A :class:`ReturnCheck` from the distances so far, or None to watch more laps.

    ``reference``: ``dist`` holds the start's and each return's distance from the orbit at the verified value
    (:func:`reference_distances`); else the distances between consecutive returns (the first from the start).
    ``floor``: distances at or below it are reached (the runs' accuracy).
    """
    measured = FROM_ORBIT if reference else FROM_RETURNS
    noun = "distance from the orbit at the value" if reference else "distance between consecutive returns"
    n = dist.size
    start = float(dist[0]) if (reference and n) else math.nan

    def check(converged, ratio, first, last, decided, text):
        return ReturnCheck(bool(converged), float(ratio), float(first), float(last), laps, window, bool(decided),
                           f"{what}: {text}", measured, start, tuple(float(x) for x in dist))

    if n and not np.all(np.isfinite(dist)):
        return check(False, math.nan, dist[0], dist[-1], True, "non-finite returns")
    if n >= 2:
        j = int(np.argmax(dist))
        if dist[j] > DEPARTURE * dist[0] and dist[j] > DEPARTURE_FLOOR:
            # a run that contracts afterwards has found ANOTHER motion (a different cycle), not the orbit
            where = f"return {j}" if reference else f"return {j + 1}"
            first = "the start's" if reference else "the first"
            return check(False, math.nan, dist[0], dist[-1], True,
                         f"the run left the orbit's neighbourhood: the {noun} reached {dist[j]:.3e} at {where}, more "
                         f"than {DEPARTURE:g} x {first} ({dist[0]:.3e})")
    if not reference and n >= 1 and dist[-1] <= floor:
        return check(True, 0.0, dist[0], dist[-1], True, f"the returns closed to {dist[-1]:.1e} (max norm)")
    if n < 2 * window:
        if laps >= laps_max:
            return check(False, math.nan, dist[0] if n else math.nan, dist[-1] if n else math.nan, True,
                         f"only {max(n - 1, 0) if reference else n} return(s) to the section in {laps} periods")
        return None
    verdict, ratio, first, last, previous = return_trend(dist, window, decisive=decisive)
    if verdict == "undecided" and reference and last <= floor and last <= first / decisive:
        verdict = "contracts"  # at the runs' accuracy: the windows' noise cannot keep falling
    if verdict == "contracts" and not last <= dist[0] / decisive:
        # the window maxima fell, but the returns are not nearer each other than at the start: a run that
        # jumped away in its first laps and wanders (measured: the rate-limited loop's 1.05x delay run, 13.4 -> 6.6)
        verdict = "undecided"
    middle = float(dist[n // 2:n // 2 + window].max())
    if verdict == "contracts" and not (last <= middle / decisive or (reference and last <= floor)):
        # the fall must go on over the run's second half too: a run that settles on a plateau (an invariant torus
        # around an unstable orbit, past a torus boundary) drops once and then passes "last < previous" by chance;
        # a constant envelope moves a window maximum by at most sqrt(2) < decisive (return_trend)
        verdict = "undecided"
    if verdict == "undecided" and laps < laps_max:
        return None
    lead = (f"start {dist[0]:.3e} from the orbit at the value, then {n - 1} returns" if reference else f"{n} returns")
    text = (f"{lead} in {laps} periods, windows of {window}: largest {noun} {first:.3e} (first window) -> "
            f"{middle:.3e} (middle) -> {previous:.3e} -> {last:.3e} (last), geometric ratio per lap {ratio:.4g}: ")
    if verdict == "undecided":
        text += f"undecided after {laps} laps (laps_max; the factor {decisive:g} not reached)"
    elif verdict == "contracts" and reference and last <= floor:
        text += f"contracts (to the runs' accuracy {floor:.0e})"
    else:
        text += verdict
    return check(verdict == "contracts", ratio, first, last, verdict != "undecided", text)


def verify_orbit_convergence(problem, x_start, period, *, laps: int = 8, laps_max: int = 64, window: int = 1,
                             decisive: float = 2.0, rtol: float = 1e-10, atol: float = 1e-10,
                             engine: str = "auto", reference=None, floor: float = REFERENCE_FLOOR) -> ReturnCheck:
    """Start on ``x_start`` and watch the Poincaré returns of ``problem`` (a :class:`PeriodicProblem`).

    The run lasts ``max(laps, 2 window) + 1/2`` periods and is extended (doubled) while
    :func:`return_trend` is undecided, up to ``laps_max``.  With ``reference`` (the orbit of
    ``problem`` on the section, :func:`reference_orbit`) the trend is that of each return's
    distance FROM that orbit (:func:`reference_distances`, the start's first): the run converges
    to it when the window maxima fall by ``decisive`` below the first window's and the start's
    (or to ``floor``), and does not when they grow by ``decisive`` or beyond :data:`DEPARTURE`
    times the start's.  Without one (no orbit there, e.g. beyond a fold) the trend is that of the
    distances between consecutive returns, which cannot tell a run that wanders far from any
    orbit from one that slowly contracts (it is then often undecided).  The field is integrated by
    :func:`mmctl.analysis.floquet.integrate_orbit` (DOP853: the compiled flow when the field
    offers one); the field is autonomous.

    Parameters
    ----------
    problem : PeriodicProblem
    x_start : array_like, shape (n,)
    period : float
        The orbit's period near which the run is watched (its returns are taken after half of it).
    laps, laps_max, window, decisive
        As :class:`MarginOptions` (``window``: :func:`oscillation_window` of the leading multiplier).
    rtol, atol : float
    engine : {"auto", "compiled", "numpy"}
    reference : array_like, shape (n,), optional
        The orbit's point on the section at the verified value.
    floor : float
        With ``reference``: distances at or below it count as reached (:data:`REFERENCE_FLOOR`).

    Returns
    -------
    ReturnCheck
        ``converged``: the distances contract (:func:`return_trend`), the run stays in the domain and
        near the orbit (no distance beyond :data:`DEPARTURE` times the first: a run that settles on
        another cycle does not converge to this one).
    """
    from mmctl.analysis.floquet import central_difference_jacobian, integrate_orbit
    from mmctl.simulate import dense_section_crossings

    x_start = np.asarray(x_start, dtype=float)
    window = _check_window(window)
    s = problem.section
    f0 = np.asarray(problem.field(0.0, x_start), dtype=float)
    gs = central_difference_jacobian(lambda t, X: np.asarray(s(X))[..., None], 0.0, x_start)[0]
    direction = 1.0 if float(gs @ f0) > 0 else -1.0
    shift = np.zeros(x_start.size) if problem.shift is None else np.asarray(problem.shift, dtype=float)
    target = max(int(laps), 2 * window)
    laps_max = max(int(laps_max), target)
    t_done, x, pts = 0.0, x_start, [x_start]

    measured, start = _reference_start(reference, x_start, shift, floor)

    def fail(text):  # the distances of the returns found so far are kept (verification_returns.csv)
        return ReturnCheck(False, math.nan, math.nan, math.nan, target, window, True, text, measured, start,
                           _distances_so_far(pts, reference, shift))

    while True:
        span = (target + 0.5) * period - t_done
        try:
            sol, _ = integrate_orbit(problem.field, span, x, rtol=rtol, atol=atol, engine=engine)
        except (RuntimeError, ValueError, np.linalg.LinAlgError, MmctlInputError) as exc:
            return fail(f"the run failed: {exc}")
        ts = np.asarray(sol.ts, dtype=float)
        ys = np.asarray(sol(ts), dtype=float).T.reshape(ts.size, x_start.size)
        if not np.all(np.isfinite(ys)):
            return fail("the run stopped: non-finite states")
        # the returns: each step's crossing of the section, located on the dense output (simulate_delay's rule)
        pts.extend(dense_section_crossings(sol, s, direction, after=0.5 * period - t_done)[1])
        if problem.domain is not None:
            margin, what = problem.domain(sol, ts[-1])
            if margin <= 0:
                return fail(f"the run left the domain ({what}) after {target} laps")
        t_done, x = t_done + float(ts[-1]), ys[-1]
        if reference is None:
            check = _judge(_return_distances(pts, shift), target, laps_max, window, decisive, "orbit run")
        else:
            check = _judge(reference_distances(pts, reference, shift), target, laps_max, window, decisive, "orbit run",
                           reference=True, floor=floor)
        if check is not None:
            return check
        target = min(2 * target, laps_max)


#: Natural-parameter steps by which :func:`reference_orbit` follows the branch from the boundary to the value.
REFERENCE_STEPS = 4


def reference_orbit(family, p_from: float, x_from, period_from: float, p_to: float,
                    options: ContinuationOptions | None = None, *, steps: int = REFERENCE_STEPS) -> tuple:
    """The periodic orbit at ``p_to`` on the branch through the boundary's orbit: a verification run's reference.

    The branch is followed from ``(p_from, x_from, period_from)`` in ``steps`` equal natural-parameter
    steps, each shot (:func:`mmctl.analysis.orbits.shoot_periodic_orbit`, the continuation's
    tolerances) from the previous orbit, and from the third orbit shot on each must lie within ``max_change``
    times the previous step (plus 1e3 ``tol``) of the secant's prediction, so a far-away cycle is not taken for the branch's.  On
    both sides of a torus or period-doubling boundary the orbit exists (stable inside, unstable
    outside); beyond a fold or where it is lost it does not (a step fails, or closes on an
    equilibrium), and the run is then judged by its consecutive returns.

    Parameters
    ----------
    family : callable
        ``family(p) -> PeriodicProblem``.
    p_from : float
        The boundary's parameter (its orbit's).
    x_from : array_like, shape (n,)
        The boundary's orbit on the section.
    period_from : float
    p_to : float
        The verified value.
    options : ContinuationOptions, optional
        ``tol``, ``max_newton``, ``rtol``, ``atol``, ``magnus_steps``.
    steps : int

    Returns
    -------
    x0 : ndarray, shape (n,) or None
        The orbit's point on the section at ``p_to`` (None: not found).
    period : float
    note : str
        How it was found, or why not.
    """
    from mmctl.analysis.continuation import _at_equilibrium
    from mmctl.analysis.orbits import shoot_periodic_orbit

    if isinstance(steps, bool) or not (isinstance(steps, (int, np.integer)) and steps >= 1):
        raise MmctlInputError("steps", f"must be an integer >= 1, got {steps!r}")
    o = options or ContinuationOptions()
    x, T = np.asarray(x_from, dtype=float), float(period_from)
    sh = None
    previous = []  # the orbits shot so far (x_from may be a guess near the boundary's orbit)
    for k in range(1, int(steps) + 1):
        p = float(p_from) + (float(p_to) - float(p_from)) * k / int(steps)
        problem = family(p)
        try:
            sh = shoot_periodic_orbit(problem.field, x, T, problem.section, shift=problem.shift, tol=o.tol,
                                      max_iter=o.max_newton, rtol=o.rtol, atol=o.atol, magnus_steps=o.magnus_steps)
        except (RuntimeError, ValueError, np.linalg.LinAlgError, MmctlInputError) as exc:
            return None, math.nan, f"no orbit found at {p:.6g} on the way to the value ({exc}): judged by consecutive returns"
        if not sh.converged:
            return None, math.nan, (f"no orbit found at {p:.6g} on the way to the value (shooting {sh.message}): judged "
                                    f"by consecutive returns")
        if _at_equilibrium(problem, sh.x0):
            return None, math.nan, (f"the shooting closed on an equilibrium at {p:.6g}, not an orbit: judged by "
                                    f"consecutive returns")
        x, T = np.asarray(sh.x0, dtype=float), float(sh.period)
        shift = np.zeros(x.size) if problem.shift is None else np.asarray(problem.shift, dtype=float)
        jump = _off_branch(previous, x, shift, o.max_change, o.tol)
        if jump:
            return None, math.nan, f"the orbit at {p:.6g} {jump}; judged by consecutive returns"
        previous.append(x)
    return x, T, (f"the orbit at the value followed from the boundary's in {int(steps)} natural steps "
                  f"(T = {T:.9g}, residual {sh.residual:.1e})")


def _off_branch(previous, x, shift, max_change: float, tol: float) -> str:
    """Why ``x`` is not the next orbit of a smooth branch through ``previous`` (empty: it is).  From the third orbit on,
    each must lie within ``max_change`` times the previous step (plus 1e3 ``tol``) of the secant's prediction (the
    continuation's rule); else the shooting jumped to another cycle."""
    if len(previous) < 2:
        return ""
    predicted = 2.0 * previous[-1] - previous[-2]
    miss = float(reference_distances(np.asarray(x, dtype=float)[None], predicted, shift)[0])
    allowed = max_change * float(reference_distances(previous[-1][None], previous[-2], shift)[0]) + 1e3 * tol
    if miss > allowed:
        return (f"is {miss:.3e} from the branch's secant prediction (more than {allowed:.3e}): another cycle, not the "
                f"branch's")
    return ""


def _with_note(chk: ReturnCheck, note: str) -> ReturnCheck:
    return chk._replace(evidence=f"{chk.evidence} [{note}]") if note else chk


# ----------------------------------------------------------------------------- gain margins


def _gain_vector(k, channel, base=(1.0, 1.0, 1.0, 1.0)):
    """The actuator gain :math:`k_0 \\odot (k, k, k, k)` (``"all"``) or :math:`k_0` with entry ``channel`` times
    :math:`k`: the relative gain :math:`k` applied on top of the loop's own gain :math:`k_0` (``base``)."""
    g = [float(b) for b in base]
    if channel == "all":
        return tuple(b * float(k) for b in g)
    g[int(channel)] *= float(k)
    return tuple(g)


def _base(loop):
    """The plain :class:`~mmctl.closedloop.ClosedLoop` of ``loop`` (an :class:`~mmctl.actuation.ActuatedLoop` wraps one)."""
    return loop.loop if hasattr(loop, "dynamics") and hasattr(loop, "loop") else loop


def _replace_base(loop, **changes):
    """``loop`` with fields of its plain closed loop replaced (the actuator dynamics kept)."""
    if _base(loop) is not loop:
        return replace(loop, loop=replace(loop.loop, **changes))
    return replace(loop, **changes)


def _first_loss(result: ContinuationResult):
    for b in result.boundaries:
        if b.type in _LOSS_TYPES and (b.side_before is None or b.side_before.stability == "stable" or b.type is BoundaryType.LOST):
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
        ends[bound] = (b.parameter, b.type, True, b) if b is not None else (target, BoundaryType.NONE_IN_RANGE, False, None)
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
        # started on the boundary's orbit (its stable side), watched near ITS period, windows from ITS leading multiplier
        pt = b.before if b.before is not None else b.side_before
        window = oscillation_window(np.exp(pt.exponents[pt.leading()] * pt.period) if pt.exponents.size > 1 else math.nan,
                                    laps_max=options.laps_max)
        for factor in options.verify_factors:
            v = value * factor
            inside = (v > value) if bound == "lower" else (v < value)
            prob = problem_of(v)
            # judged against the orbit at v on the boundary's branch, when there is one
            ref, _, note = reference_orbit(problem_of, pt.parameter, pt.x0, pt.period, v, options.continuation)
            x_start = np.asarray(pt.x0, dtype=float)
            shift = np.zeros(x_start.size) if prob.shift is None else np.asarray(prob.shift, dtype=float)
            if ref is not None and reference_distances(x_start[None], ref, shift)[0] < options.perturbation:
                x_start = x_start + options.perturbation
                note += f"; the start displaced by {options.perturbation:g} in every coordinate"
            chk = _with_note(verify_orbit_convergence(prob, x_start, pt.period, laps=options.laps,
                                                      laps_max=options.laps_max, window=window,
                                                      decisive=options.decisive, reference=ref), note)
            verifications.append(_verification(chk, margin=margin, channel=label, bound=bound, value=float(v),
                                               factor=float(factor), inside=inside))
            if progress:
                progress(f"{margin} {label} {bound}: run at {v:.6g} ({factor:g}x, {'inside' if inside else 'outside'}): "
                         + ("converges" if chk.converged else "does not converge" if chk.decided else "undecided"))
    return Margin(margin=margin, channel=label, nominal=float(p0), lower=float(lo[0]), lower_type=lo[1],
                  lower_bounded=lo[2], upper=float(up[0]), upper_type=up[1], upper_bounded=up[2],
                  residual_distance_nominal=res_nominal, residual_distance_max=res_max,
                  verification=tuple(verifications), continuation=tuple(results))


def gain_margins(loop, x0_full, *, sim_options=None, options: MarginOptions | None = None, start=None,
                 progress: Callable | None = None) -> list:
    """Input gain margins of the loop's periodic orbit, all channels and per channel.

    The margins are RELATIVE to the loop's own input gain :math:`k_0` (``loop.actuator.gain``, the
    scenario's ``[actuators] gain``): the loop at relative gain :math:`k` has the actuator gain
    :math:`k\\,k_0` (``"all"``) or :math:`k_0` with the channel's entry times :math:`k`, so the plant
    receives :math:`\\operatorname{sat}(k\\,k_0 \\odot u)`, :math:`u` the force (2.27), and :math:`k = 1`
    is the loop as given.  A loop whose own gain is 1 (the default) has relative = absolute; e.g. a
    loop built with gain 0.5 whose absolute lower boundary is 0.1318 reports the lower margin 0.2636.

    Parameters
    ----------
    loop : ClosedLoop
        The nominal loop (its actuator's gain :math:`k_0` is replaced by :math:`k\\,k_0`, see above).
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
            act = _base(loop).actuator
            return _replace_base(loop, actuator=replace(act, gain=_gain_vector(k, channel, act.gain)))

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
            return _replace_base(loop, plant=replace(loop.plant, **{name: float(value)}))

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


def verification_returns_frame(margins) -> pd.DataFrame:
    """``verification_returns.csv`` (:data:`VERIFICATION_RETURN_COLUMNS`): every distance each verification run judged.

    Parameters
    ----------
    margins : list of Margin

    Returns
    -------
    pandas.DataFrame
        One row per run and lap: ``lap`` 0 is the start (its distance from the orbit at the value;
        no row when measured between consecutive returns, whose first distance is lap 1's).
    """
    rows = []
    for m in margins:
        for v in m.verification:
            first_lap = 0 if v.measured_from == FROM_ORBIT else 1
            for j, dist in enumerate(v.distances):
                rows.append({"quantity": m.margin, "channel": m.channel, "bound": v.bound, "factor": v.factor,
                             "value": v.value, "side": v.side, "measured_from": v.measured_from, "lap": first_lap + j,
                             "run_distance": dist})
    return pd.DataFrame(rows, columns=list(VERIFICATION_RETURN_COLUMNS))


def verification_frame(margins) -> pd.DataFrame:
    """``verification.csv`` (:data:`VERIFICATION_COLUMNS`)."""
    return pd.DataFrame([v.row() for m in margins for v in m.verification], columns=list(VERIFICATION_COLUMNS))


# ----------------------------------------------------------------------------- initial-offset margins (saturation)

__all__ += ["OffsetOptions", "OffsetRun", "OffsetMargin", "offset_margins", "offset_reference_state", "offset_state",
            "offset_margins_frame", "offset_runs_frame", "rate_limits", "OFFSET_MARGIN_COLUMNS", "OFFSET_RUN_COLUMNS",
            "OFFSET_QUANTITIES"]

#: Columns of ``offset_margins.csv``.
OFFSET_MARGIN_COLUMNS = ("quantity", "unit", "lower", "lower_type", "lower_bounded", "lower_verified", "upper", "upper_type",
                         "upper_bounded", "upper_verified", "searched_low", "searched_high", "tolerance", "horizon", "tail",
                         "u_max", "rate_max", "runs", "verified", "reference_start", "evidence")
#: Columns of ``offset_runs.csv`` (every simulation of the search; ``role`` says which).
OFFSET_RUN_COLUMNS = ("quantity", "role", "bound", "value", "factor", "side", "expected", "reaches", "agrees",
                      "initial_distance", "tail_max_distance", "e_pf", "t_end", "outcome", "evidence")

#: The offsets searched: the end effector's signed distance to the path, the robot's heading error.
OFFSET_QUANTITIES = ("distance", "heading")

# a loss closer to the reference start than this fraction of the searched range is reported as a margin 0
_OFFSET_FLOOR = 1e-4


@dataclass(frozen=True)
class OffsetOptions:
    """Options of :func:`offset_margins` (keyword-only, all with defaults).

    Parameters
    ----------
    quantities : tuple of str
        Among :data:`OFFSET_QUANTITIES`.
    distance_max : float
        Largest offset distance searched on each side [m] (the search covers
        ``[-distance_max, distance_max]``).
    heading_max : float
        Largest heading error searched on each side [rad], in (0, pi].
    tolerance : float
        "Reaches the path": the TRUE end effector's distance to the path stays below this [m]
        over the last ``tail`` seconds of the horizon.
    horizon : float, optional
        Length of each run [s]; default the scenario's ``sim.t_final``.
    tail : float, optional
        The final window watched [s]; default a quarter of the horizon.
    scan : int
        Grid points on each side (the first loss on the grid ``max * k / scan``, k = 1..scan,
        is then bisected).
    rel_tol : float
        The bisection stops when the bracket is shorter than ``rel_tol`` times its upper end
        (below the verification factors' spacing: the 0.95x / 1.05x runs fall outside it).
    verify_factors : (float, float)
        The verification runs' offsets relative to the margin (inside, outside).
    """

    quantities: tuple = OFFSET_QUANTITIES
    distance_max: float = 1.0
    heading_max: float = math.pi
    tolerance: float = 1e-3
    horizon: float | None = None
    tail: float | None = None
    scan: int = 8
    rel_tol: float = 5e-3
    verify_factors: tuple = (0.95, 1.05)

    def __post_init__(self):
        for q in self.quantities:
            if q not in OFFSET_QUANTITIES:
                raise MmctlInputError("offsets.quantities", f"expected some of {', '.join(OFFSET_QUANTITIES)}, got {q!r}")

        def positive(name, value, upper=math.inf):
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and 0 < value <= upper
            if not ok:
                bound = f" and <= {upper:g}" if math.isfinite(upper) else ""
                raise MmctlInputError(f"offsets.{name}", f"must be a finite number > 0{bound}, got {value!r}")

        positive("distance_max", self.distance_max)
        positive("heading_max", self.heading_max, math.pi)
        positive("tolerance", self.tolerance)
        if self.horizon is not None:
            positive("horizon", self.horizon)
        if self.tail is not None:
            positive("tail", self.tail)
            if self.horizon is not None and not self.tail < self.horizon:
                raise MmctlInputError("offsets.tail", f"must be shorter than the horizon {self.horizon:g} s, got {self.tail!r}")
        if not (isinstance(self.scan, int) and not isinstance(self.scan, bool) and 1 <= self.scan <= 100):
            raise MmctlInputError("offsets.scan", f"must be an integer in 1..100, got {self.scan!r}")
        inside, outside = self.verify_factors
        if not (0 < inside < 1 < outside and math.isfinite(outside)):
            raise MmctlInputError("offsets.verify_factors", f"need 0 < inside < 1 < outside, got {self.verify_factors!r}")
        if not (isinstance(self.rel_tol, float) and 0 < self.rel_tol < min(1 - inside, outside - 1)):
            raise MmctlInputError("offsets.rel_tol", f"must be in (0, {min(1 - inside, outside - 1):g}) (inside the verification "
                                  f"factors' spacing), got {self.rel_tol!r}")


@dataclass(frozen=True)
class OffsetRun:
    """One simulation from an offset start: does the loop reach the path?

    ``reaches``: the run completed its horizon (no domain event, no guard) and the TRUE end
    effector's distance to the path stayed at or below the tolerance over the final window.
    ``outcome``: ``"reaches"``, ``"not settled"`` (completed, the distance above the tolerance),
    ``"stopped: <StopReason value>"`` or ``"outside the domain at the start"``.
    """

    quantity: str
    role: str
    bound: str
    value: float
    factor: float
    side: str
    expected: bool | None
    reaches: bool
    initial_distance: float
    tail_max_distance: float
    e_pf: float
    t_end: float
    outcome: str
    evidence: str

    @property
    def agrees(self) -> bool | None:
        """A verification run: it did what the margin says (reaches inside, not outside); None for search runs."""
        return None if self.expected is None else self.reaches == self.expected

    def row(self) -> dict:
        d = {k: getattr(self, k) for k in OFFSET_RUN_COLUMNS}
        return d


@dataclass(frozen=True)
class OffsetMargin:
    """The interval of an initial offset around 0 from which the saturated loop reaches the path.

    Attributes
    ----------
    quantity : str
        ``"distance"`` (the end effector moved along the path normal: negative inside the curve,
        positive outside) or ``"heading"`` (the robot turned rigidly about its end effector:
        positive counter-clockwise).
    unit : str
        ``"m"`` or ``"rad"``.
    lower, upper : float
        The margins on both sides (``lower <= 0 <= upper``); the searched range's end when no
        loss was found (``*_bounded = False``).
    lower_type, upper_type : str
        What the run just beyond the margin does (an :attr:`OffsetRun.outcome`), or
        ``"not lost within [..]"``.
    lower_bounded, upper_bounded : bool
    search : (float, float)
        The range searched.
    runs : tuple of OffsetRun
        Every simulation (search and verification).
    """

    quantity: str
    unit: str
    lower: float
    lower_type: str
    lower_bounded: bool
    upper: float
    upper_type: str
    upper_bounded: bool
    search: tuple
    tolerance: float
    horizon: float
    tail: float
    u_max: tuple
    reference: str
    runs: tuple = ()
    rate_max: tuple = (math.inf,) * 4

    @property
    def verification(self) -> tuple:
        """The verification runs (0.95x / 1.05x of each bounded margin)."""
        return tuple(r for r in self.runs if r.role == "verification")

    def side_verified(self, bound: str) -> bool:
        """The margin at one end (``"lower"`` or ``"upper"``) is confirmed by simulation: that end has
        verification runs (0.95x must reach, 1.05x must not) and every one agrees.

        An end without verification runs is NOT verified: no loss within the searched range (the
        scan's grid is all that was run there), or a margin 0 (lost just beyond the reference start).
        """
        runs = [v for v in self.verification if v.bound == bound]
        return bool(runs) and all(v.agrees for v in runs)

    @property
    def lower_verified(self) -> bool:
        """:meth:`side_verified` of the lower (negative) end."""
        return self.side_verified("lower")

    @property
    def upper_verified(self) -> bool:
        """:meth:`side_verified` of the upper (positive) end."""
        return self.side_verified("upper")

    @property
    def verified(self) -> bool:
        """Both ends verified (:attr:`lower_verified` and :attr:`upper_verified`)."""
        return self.lower_verified and self.upper_verified

    def row(self) -> dict:
        ev = "; ".join(f"{v.bound} at {v.value:.6g} {self.unit}: {v.outcome} (tail max distance {v.tail_max_distance:.3g} m)"
                       for v in self.verification)
        if not self.verification:
            ev = "; ".join(f"{r.role} at {r.value:.6g} {self.unit}: {r.outcome}" for r in self.runs if r.role == "reference")
        return {"quantity": f"initial {self.quantity}", "unit": self.unit, "lower": self.lower, "lower_type": self.lower_type,
                "lower_bounded": self.lower_bounded, "lower_verified": self.lower_verified, "upper": self.upper,
                "upper_type": self.upper_type, "upper_bounded": self.upper_bounded, "upper_verified": self.upper_verified,
                "searched_low": self.search[0], "searched_high": self.search[1],
                "tolerance": self.tolerance, "horizon": self.horizon, "tail": self.tail,
                "u_max": ",".join(f"{u:g}" for u in self.u_max),
                "rate_max": ",".join(f"{r:g}" for r in self.rate_max), "runs": len(self.runs), "verified": self.verified,
                "reference_start": self.reference, "evidence": ev}


def offset_reference_state(loop, x0_full) -> tuple:
    """The reference start: ``x0_full`` with the robot translated so that its end effector is ON the path.

    The end effector :math:`p(q_0)` (Eq. (2.29), plant kinematics) is projected on the path
    (Eq. (3.7)): :math:`\\lambda_0 = \\varpi(p)`; the base is moved by :math:`-d_0 n(\\lambda_0)`
    (:math:`d_0` the signed distance, :math:`n` the outward normal); arm angles, heading,
    velocities and the controller's state are kept.

    Returns
    -------
    x_ref : ndarray, shape (n,)
    lam0 : float
        :math:`\\lambda_0`.
    d0 : float
        The signed distance the scenario's start had [m].
    """
    from mmctl import model

    x = np.asarray(x0_full, dtype=float).copy()
    p = model.end_effector(x[:5], loop.plant)
    proj = loop.curve.project(p)
    lam0, d0 = float(proj.lam), float(proj.distance)
    n = np.asarray(loop.curve.outward_normal(lam0), dtype=float)
    x[2:4] -= d0 * n
    return _at_rest(loop, x), lam0, d0


def _at_rest(loop, x):
    """``x`` with the actuator states (an :class:`~mmctl.actuation.ActuatedLoop`'s z, e.g. a rate
    limiter's) at rest under the command at ``x``'s robot state; a plain loop's ``x`` unchanged."""
    augment = getattr(loop, "augment", None)
    if augment is None:
        return x
    return np.asarray(augment(x[: loop.n_base_states]), dtype=float)


def offset_state(loop, x_ref, lam0, quantity: str, value: float) -> np.ndarray:
    """The reference start with an initial offset, shape (n,).

    * ``"distance"``: the whole robot translated by ``value`` along the outward normal
      :math:`n(\\lambda_0)`: the end effector starts at :math:`\\sigma(\\lambda_0) + d\\, n`, at the
      signed distance :math:`d` = ``value`` from the path (negative: inside the closed curve;
      exact while :math:`|d|` is below the radius of curvature on the inside).
    * ``"heading"``: the whole robot turned rigidly by ``value`` [rad] (counter-clockwise
      positive) about its end effector: :math:`\\theta_1, \\theta_h \\mathrel{+}= \\delta` (both are
      inertial angles), the base rotated about :math:`p`, :math:`\\theta_2` and the
      pseudo-velocities kept: the end effector stays on the path, the robot's heading relative
      to the path tangent changes by :math:`\\delta`.

    The controller's state is kept; actuator states (a rate limiter's delivered forces,
    :class:`mmctl.actuation.ActuatedLoop`) start at rest under the offset start's command, as
    :meth:`~mmctl.actuation.ActuatedLoop.initial_state` does for a scenario's start.
    """
    from mmctl import model

    x = np.asarray(x_ref, dtype=float).copy()
    if quantity == "distance":
        x[2:4] += float(value) * np.asarray(loop.curve.outward_normal(lam0), dtype=float)
    elif quantity == "heading":
        p = model.end_effector(x[:5], loop.plant)
        c, s = math.cos(value), math.sin(value)
        rel = x[2:4] - p
        x[2:4] = p + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
        x[0] += value
        x[4] += value
    else:
        raise MmctlInputError("offsets.quantities", f"expected one of {', '.join(OFFSET_QUANTITIES)}, got {quantity!r}")
    return _at_rest(loop, x)


def _true_distance(loop, states) -> np.ndarray:
    """Signed distance of the TRUE end effector (plant kinematics) to the path, shape (...,)."""
    from mmctl import model

    return np.asarray(loop.curve.project(model.end_effector(np.asarray(states)[..., :5], loop.plant)).distance, dtype=float)


def _offset_run(loop, x, sim, *, horizon, tail, tolerance, quantity, role, bound, value, factor=float("nan"), side="",
                expected=None) -> OffsetRun:
    """Simulate from ``x`` and decide whether the loop reaches the path (:class:`OffsetRun`)."""
    from mmctl.simulate import simulate

    d_init = float(_true_distance(loop, x))
    common = dict(quantity=quantity, role=role, bound=bound, value=float(value), factor=float(factor), side=side,
                  expected=expected, initial_distance=d_init)
    try:
        res = simulate(loop, x, options=sim)
    except MmctlInputError as exc:
        if exc.field != "initial":
            raise
        return OffsetRun(reaches=False, tail_max_distance=float("nan"), e_pf=float("nan"), t_end=0.0,
                         outcome="outside the domain at the start", evidence=exc.message, **common)
    t = res.t
    e_pf = float(res.metrics["e_pf"])
    t_end = float(res.metrics["t_end"]) if len(t) else 0.0
    if not res.stop_reason.completed:
        tail_d = float(np.max(np.abs(_true_distance(loop, res.states[-1:])))) if len(t) else float("nan")
        return OffsetRun(reaches=False, tail_max_distance=tail_d, e_pf=e_pf, t_end=t_end,
                         outcome=f"stopped: {res.stop_reason.value}", evidence=res.reason, **common)
    keep = t >= horizon - tail - 1e-12
    dmax = float(np.max(np.abs(_true_distance(loop, res.states[keep]))))
    reaches = bool(dmax <= tolerance)
    return OffsetRun(reaches=reaches, tail_max_distance=dmax, e_pf=e_pf, t_end=t_end,
                     outcome="reaches" if reaches else "not settled",
                     evidence=(f"completed {horizon:g} s; max |distance| over the last {tail:g} s {dmax:.3e} m "
                               f"({'<=' if reaches else '>'} {tolerance:g} m); e_PF {e_pf:.4g} m s"), **common)


def offset_margins(loop, x0_full, *, sim_options=None, options: OffsetOptions | None = None,
                   progress: Callable | None = None) -> list:
    """Largest initial offsets (distance, heading) from which the loop, saturation included, reaches the path.

    The loop is taken as it is: its :class:`~mmctl.closedloop.Actuator`'s saturation ``u_max``
    (issue 12, actuator saturation) and, for an :class:`~mmctl.actuation.ActuatedLoop` built from
    ``[actuators] rate_max``, the rate limit (:class:`~mmctl.ratelimit.RateLimiter`: a first-order
    actuator of bandwidth K whose slew is clipped; its states start at rest under each start's
    command).  From the reference start
    (:func:`offset_reference_state`: the scenario's start with the end effector moved onto the
    path) the offset of :func:`offset_state` is applied, on each side (negative and positive),
    and each start is simulated for ``horizon`` seconds.  A start REACHES the path when the run
    completes (no domain event, no guard stopped it) and the true end effector's distance to the
    path stays at or below ``tolerance`` over the last ``tail`` seconds.

    Search, on each side: the reference start (offset 0) first (when it does not reach, the
    margin is 0 on both sides); then the grid ``max * k / scan``, k = 1..scan, up to its first
    start that does not reach; between it and the last start that does, bisection until the
    bracket is shorter than ``rel_tol`` times its upper end.  The margin is the bracket's
    lower end (a start that reached).  It is VERIFIED by two runs, at ``verify_factors`` (0.95x
    and 1.05x) of the margin: the first must reach, the second must not.  When no start of the
    grid fails the margin is "not lost within [0, max]" (``*_bounded = False``; no number beyond
    the range is claimed).  The reached set need not be an interval: the grid finds the FIRST
    loss at its resolution, a disagreeing verification run says where it is not monotone.

    Parameters
    ----------
    loop : ClosedLoop
    x0_full : array_like, shape (n,)
        The scenario's initial state (its own offset is removed: see :func:`offset_reference_state`).
    sim_options : SimOptions, optional
        The scenario's integration settings; ``t_final`` is replaced by ``options.horizon``
        when given.
    options : OffsetOptions, optional
    progress : callable, optional
        ``progress(text)``.

    Returns
    -------
    list of OffsetMargin
        One per quantity of ``options.quantities``.
    """
    from mmctl.simulate import SimOptions

    options = options or OffsetOptions()
    sim = sim_options or SimOptions()
    horizon = float(options.horizon if options.horizon is not None else sim.t_final)
    tail = float(options.tail if options.tail is not None else 0.25 * horizon)
    if not tail < horizon:
        raise MmctlInputError("offsets.tail", f"must be shorter than the horizon {horizon:g} s, got {tail!r}")
    sim = replace(sim, t_final=horizon)
    x_ref, lam0, d0 = offset_reference_state(loop, x0_full)
    reference = (f"the scenario's start moved {-d0:+.6g} m along the path normal at lambda = {lam0:.6g} rad onto the path "
                 f"(distance 0); heading, arm, velocities as the scenario's")
    run_kw = dict(horizon=horizon, tail=tail, tolerance=options.tolerance)
    ref_runs = {}
    out = []
    for quantity in options.quantities:
        unit, vmax = ("m", options.distance_max) if quantity == "distance" else ("rad", options.heading_max)
        runs = []
        if "ref" not in ref_runs:
            ref_runs["ref"] = _offset_run(loop, x_ref, sim, quantity=quantity, role="reference", bound="", value=0.0, **run_kw)
        ref = replace(ref_runs["ref"], quantity=quantity)
        runs.append(ref)
        ends = {}
        if not ref.reaches:
            ends = {"lower": (0.0, f"the reference start does not reach the path ({ref.outcome})", True, None),
                    "upper": (0.0, f"the reference start does not reach the path ({ref.outcome})", True, None)}
        for bound, sign in (("lower", -1.0), ("upper", 1.0)):
            if bound in ends:
                continue

            def run_at(a, role, sign=sign, bound=bound, **kw):
                r = _offset_run(loop, offset_state(loop, x_ref, lam0, quantity, sign * a), sim, quantity=quantity, role=role,
                                bound=bound, value=sign * a, **run_kw, **kw)
                runs.append(r)
                return r

            lo, hi, hi_run = 0.0, None, None
            for k in range(1, options.scan + 1):
                a = vmax * k / options.scan
                r = run_at(a, "scan")
                if not r.reaches:
                    hi, hi_run = a, r
                    break
                lo = a
            if hi is None:
                span = f"[{-vmax:g}, 0]" if sign < 0 else f"[0, {vmax:g}]"
                ends[bound] = (sign * vmax, f"not lost within {span} {unit}", False, None)
            else:
                while hi - lo > options.rel_tol * hi and hi > _OFFSET_FLOOR * vmax:
                    mid = 0.5 * (lo + hi)
                    r = run_at(mid, "bisection")
                    if r.reaches:
                        lo = mid
                    else:
                        hi, hi_run = mid, r
                ends[bound] = (sign * lo, hi_run.outcome, True, (lo, hi))
            if progress:
                value, typ, bounded, _ = ends[bound]
                progress(f"initial {quantity} {bound}: " + (f"{value:.6g} {unit} ({typ})" if bounded else typ))
        for bound, sign in (("lower", -1.0), ("upper", 1.0)):
            value, typ, bounded, bracket = ends[bound]
            if bracket is None or bracket[0] == 0.0:
                continue  # nothing to verify: no loss in range, or lost just beyond the reference start
            margin = bracket[0]
            for factor in options.verify_factors:
                inside = factor < 1.0
                a = margin * factor
                r = _offset_run(loop, offset_state(loop, x_ref, lam0, quantity, sign * a), sim, quantity=quantity,
                                role="verification", bound=bound, value=sign * a, factor=factor,
                                side="inside" if inside else "outside", expected=inside, **run_kw)
                runs.append(r)
        lo_, up_ = ends["lower"], ends["upper"]
        out.append(OffsetMargin(quantity=quantity, unit=unit, lower=float(lo_[0]), lower_type=lo_[1], lower_bounded=lo_[2],
                                upper=float(up_[0]), upper_type=up_[1], upper_bounded=up_[2], search=(-vmax, vmax),
                                tolerance=options.tolerance, horizon=horizon, tail=tail, u_max=tuple(loop.actuator.u_max),
                                rate_max=rate_limits(loop), reference=reference, runs=tuple(runs)))
    return out


def rate_limits(loop) -> tuple:
    """The loop's rate limits (a :class:`~mmctl.ratelimit.RateLimiter` in its actuator dynamics), inf: none."""
    rates = getattr(getattr(loop, "dynamics", None), "rate_max", None)
    return tuple(float(r) for r in rates) if rates is not None else (math.inf,) * 4


def offset_margins_frame(margins) -> pd.DataFrame:
    """``offset_margins.csv`` (:data:`OFFSET_MARGIN_COLUMNS`)."""
    return pd.DataFrame([m.row() for m in margins], columns=list(OFFSET_MARGIN_COLUMNS))


def offset_runs_frame(margins) -> pd.DataFrame:
    """``offset_runs.csv`` (:data:`OFFSET_RUN_COLUMNS`): every simulation of the search and the verification."""
    return pd.DataFrame([r.row() for m in margins for r in m.runs], columns=list(OFFSET_RUN_COLUMNS))


# ----------------------------------------------------------------------------- input delay margins

#: Columns of ``delay_margins.csv``.
DELAY_COLUMNS = ("insertion_point", "delay_margin", "type", "pade_order", "change_last_doubling", "linear_min_delay_margin",
                 "linear_subsystem", "ratio_to_linear", "verified", "explanation")

#: Why the two insertion points differ (``delay_margins.csv``'s explanation).
DELAY_POINT_EXPLANATIONS = {
    "linearized": ("delay on the linear subsystems' inputs v (Eq. (3.22), after the decoupling): with the controller's "
                   "model equal to the plant the outputs obey y'' = v(t - d), the loops are exactly the linear subsystems "
                   "with a delay, and the margin is their smallest delay margin"),
    "input": ("delay on the physical generalized force u (Eq. (2.27)), what the plant really receives: the delayed force "
              "also carries the cancellation of the nonlinear terms m(q, v) and M(q) computed at the past state, so the "
              "loop is no longer exactly linear (the difference to the linearized-input margin is that mismatch)"),
}


def _rate_limiter_bandwidth(dynamics) -> float | None:
    """The bandwidth :math:`K` [1/s] of the rate limiter among a loop's actuator dynamics, None without one.

    A part with a ``bandwidth`` and a finite ``rate_max`` on some channel (:class:`mmctl.ratelimit.RateLimiter`),
    the dynamics themselves or a part of an :class:`~mmctl.actuation.ActuatorChain` (``first``, ``second``).
    """
    if dynamics is None:
        return None
    parts = [dynamics.first, dynamics.second] if hasattr(dynamics, "first") and hasattr(dynamics, "second") else [dynamics]
    for part in parts:
        if hasattr(part, "bandwidth") and any(math.isfinite(float(r)) for r in getattr(part, "rate_max", ())):
            return float(part.bandwidth)
    return None


def delay_explanation(m) -> str:
    """Why the delay margin ``m`` (from :func:`delay_margins`) is what it is, one line (``delay_margins.csv``'s
    explanation, the CLI's ``why``): the insertion point's :data:`DELAY_POINT_EXPLANATIONS` and, when the loop
    has a rate limiter after the delay (``m.details["rate_bandwidth"]``, :math:`K`), its lag.

    In its linear range the limiter is the first-order lag :math:`1/(1 + s/K)` (:mod:`mmctl.ratelimit`), of phase
    :math:`-\\arctan(\\omega/K) \\approx -\\omega/K` for :math:`\\omega \\ll K`: the phase of a further delay
    :math:`1/K`, which adds to the delay's :math:`-\\omega d` at the crossing and lowers the margin.
    """
    text = DELAY_POINT_EXPLANATIONS[m.channel]
    K = m.details.get("rate_bandwidth")
    if K is not None and math.isfinite(K) and K > 0:
        text += (f"; the rate limiter after the delay is, in its linear range, a first-order lag of time constant "
                 f"1/K = {1.0 / K:.4g} s (K = {K:.4g} 1/s, actuators.rate_bandwidth): its phase -atan(w/K) ~ -w/K "
                 f"(about {1.0 / K:.4g} s of further delay for w << K) adds to the delay's -w d, so the margin is lower "
                 "than the same loop's without the limiter")
    return text


@dataclass(frozen=True)
class DelayOptions:
    """Options of :func:`delay_margins` (keyword-only, all with defaults).

    Parameters
    ----------
    orders : tuple of int
        Padé orders :math:`n` of the Floquet side (:class:`mmctl.actuation.PadeDelay`), increasing:
        the scan and the first bracket use the first, each next one refines the previous
        order's margin within ``bracket`` (relative); the margin reported is the last order's,
        with its change from the previous order (the convergence study).
    bracket : float
        Relative half-width of the bracket around the previous order's margin.
    delay_start, delay_max : float
        The scan in :math:`d` [s] runs from ``delay_start`` (default: half the linear subsystems'
        smallest delay margin; halved while the orbit is unstable there) by factors ``growth`` up to
        ``delay_max``.
    growth : float
    rel_tol : float
        The margin's bracket is refined until it is shorter than ``rel_tol * d``.
    magnus_steps : int
        Magnus steps of the monodromy (variational equation) per period.
    verify_factors : (float, float)
    laps, laps_max : int
        Poincaré returns watched by each delay-differential verification run: at least ``laps``
        (and two windows), doubled while the trend is undecided, at most ``laps_max``
        (:func:`verify_delay_convergence`).
    decisive : float
        As :class:`MarginOptions` (:func:`return_trend`).
    perturbation : float
        Added to each pseudo-velocity of the verification runs' start on the orbit (on the
        circle the orbit does not move with the delay: the runs must be perturbed off it).
    rtol, atol : float
        Integration tolerances (DOP853) of the orbit, the monodromy and the verification runs.
    """

    orders: tuple = (2, 4, 8)
    bracket: float = 0.03
    delay_start: float | None = None
    delay_max: float = 1.0
    growth: float = 1.25
    rel_tol: float = 1e-5
    magnus_steps: int = 512
    verify_factors: tuple = (0.95, 1.05)
    laps: int = 8
    laps_max: int = 64
    decisive: float = 2.0
    perturbation: float = 1e-4
    rtol: float = 1e-10
    atol: float = 1e-10

    def __post_init__(self):
        from mmctl.actuation import _check_order

        if not isinstance(self.orders, (tuple, list)) or not self.orders:
            raise MmctlInputError("delay.orders", f"need at least one Padé order, got {self.orders!r}")
        orders = tuple(_check_order(o) for o in self.orders)
        if any(b <= a for a, b in zip(orders, orders[1:])):
            raise MmctlInputError("delay.orders", f"the Padé orders must increase, got {orders!r}")
        object.__setattr__(self, "orders", orders)
        if not (isinstance(self.bracket, (int, float)) and 0 < self.bracket < 0.5):
            raise MmctlInputError("delay.bracket", f"must be in (0, 0.5), got {self.bracket!r}")
        for name in ("delay_start", "delay_max", "rel_tol", "rtol", "atol", "perturbation"):
            value = getattr(self, name)
            if name == "delay_start" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (value > 0 and math.isfinite(value)):
                raise MmctlInputError(f"delay.{name}", f"must be positive and finite, got {value!r}")
        if self.delay_start is not None and not self.delay_max > self.delay_start:
            raise MmctlInputError("delay.delay_max", f"must exceed delay_start ({self.delay_start!r}), got {self.delay_max!r}")
        if not (isinstance(self.growth, (int, float)) and self.growth > 1 and math.isfinite(self.growth)):
            raise MmctlInputError("delay.growth", f"must be > 1 and finite, got {self.growth!r}")
        if not (isinstance(self.magnus_steps, int) and self.magnus_steps >= 16):
            raise MmctlInputError("delay.magnus_steps", f"must be an integer >= 16, got {self.magnus_steps!r}")
        _check_laps("delay", self.laps, self.laps_max, self.decisive)


def _check_point(point):
    from mmctl.actuation import INSERTION_POINTS

    if point not in INSERTION_POINTS:
        raise MmctlInputError("delay.point", f"expected one of {', '.join(INSERTION_POINTS)}, got {point!r}")
    return point


def _delay_crossing_type(pt) -> str:
    """What leaves the unit circle at the unstable end of the bracket.

    A complex pair whose angle is a multiple of :math:`2\\pi` (the subsystem's crossing frequency
    times the period, e.g. 28 rad/s x 2 pi s) shows in the monodromy as a DOUBLE multiplier
    near +1: two leading transverse exponents with equal real parts count as a pair (torus).
    """
    if not pt["converged"]:
        return "lost"
    ex = np.asarray(pt["exponents"])
    crossing = classify_crossing(pt["leading_log_mu"])
    if crossing == "complex":
        return "torus"
    if ex.size > 1 and abs(ex[0].real - ex[1].real) <= 1e-3 * max(1.0, abs(ex[0].real)) and crossing == "+1":
        return "torus (a complex pair at a resonant angle, multiplier pair near +1)"
    return {"+1": "fold or branch point", "-1": "period doubling"}[crossing]


class _DelayFamily:
    """The orbit of the Padé-augmented loop as a function of the delay (one loop, point, order)."""

    def __init__(self, loop, point, start, options: DelayOptions, sim_options=None):
        from mmctl.simulate import SimOptions

        self.loop, self.point, self.options = loop, point, options
        # an actuated loop (a rate limiter): the delay comes first, its dynamics follow (ActuatorChain)
        self.after = getattr(loop, "dynamics", None)
        self.base = loop.loop if self.after is not None else loop
        self.n_after = int(self.after.n_states) if self.after is not None else 0
        self.plain_space = start.space
        self.plain_x0 = np.asarray(start.x0, dtype=float)
        self.period0 = float(start.period)
        self.shift_plain = start.space.lap_shift(np.asarray(start.shooting.orbit(start.period)) - start.x0)
        self.section_value = float(getattr(getattr(start, "options", None), "section", 0.0) or 0.0)
        sim = sim_options or SimOptions()
        self.det_min, self.margin_min = sim.det_min, sim.margin_min
        self.guess = {}
        if options.delay_start is not None:
            self.delay_start = float(options.delay_start)
        else:  # half the linear subsystems' smallest delay margin
            lin = [v for v in linear_delay_margins(loop).values() if math.isfinite(v) and v > 0]
            self.delay_start = min(0.5 * min(lin), 0.5 * options.delay_max) if lin else 0.01 * options.delay_max

    def evaluate(self, d: float, order: int) -> dict:
        """Shoot the augmented orbit at delay ``d`` and return its dominant transverse exponents."""
        from mmctl.actuation import ActuatedLoop, PadeDelay
        from mmctl.analysis.floquet import FloquetOptions, monodromy_factors
        from mmctl.analysis.orbits import OrbitSpace, shoot_periodic_orbit

        opts = self.options
        pade = PadeDelay(float(d), int(order))
        start_full = self.plain_space.full(self.plain_x0)
        if self.after is None:
            aloop = ActuatedLoop(self.loop, pade, self.point)
            template = aloop.augment(start_full)
        else:
            from mmctl.actuation import ActuatorChain

            aloop = ActuatedLoop(self.base, ActuatorChain(pade, self.after), self.point)
            nb = self.base.n_states
            template = np.concatenate([start_full[:nb], pade.steady_state(aloop.command(start_full[:nb])), start_full[nb:]])
        space = OrbitSpace.from_loop(aloop, template)
        n_keep = self.plain_space.n - self.n_after  # the plain loop's dynamic coordinates, then the actuator's
        shift = np.concatenate([self.shift_plain[:n_keep], np.zeros(pade.n_states), self.shift_plain[n_keep:]])
        x_guess, T_guess = self.guess.get(order, (space.reduce(template), self.period0))
        sh = shoot_periodic_orbit(space.field, x_guess, T_guess, space.section_function(self.section_value), shift=shift,
                                  tol=1e-9, rtol=opts.rtol, atol=opts.atol, magnus_steps=opts.magnus_steps)
        out = {"delay": float(d), "order": int(order), "converged": bool(sh.converged), "message": sh.message}
        if not sh.converged:
            out.update(leading=math.nan, leading_log_mu=complex(math.nan), exponents=np.array([]))
            return out
        self.guess[order] = (sh.x0, sh.period)
        fac = monodromy_factors(space.field, sh.period, orbit=sh.orbit,
                                options=FloquetOptions(magnus_steps=opts.magnus_steps, rtol=opts.rtol, atol=opts.atol))
        log_mu = np.log(np.linalg.eigvals(fac.matrix()).astype(complex))
        trivial = int(np.argmin(np.abs(log_mu)))
        transverse = np.delete(log_mu, trivial)
        transverse = transverse[np.argsort(-transverse.real)]
        plain_x0 = np.concatenate([sh.x0[:n_keep], sh.x0[n_keep + pade.n_states:]])  # the Padé states dropped
        out.update(period=float(sh.period), x0=sh.x0, plain_x0=plain_x0, trivial=complex(log_mu[trivial]),
                   leading=float(transverse[0].real / sh.period), leading_log_mu=complex(transverse[0]),
                   exponents=transverse / sh.period)
        return out

    def locate(self, order: int, lo: dict, hi: dict) -> tuple:
        """Refine the bracket ``lo`` (stable) / ``hi`` (unstable or lost) in ``d`` (Illinois false position)."""
        rel = self.options.rel_tol
        side = 0
        for _ in range(60):
            if hi["delay"] - lo["delay"] <= rel * lo["delay"]:
                break
            ga, gb = lo["leading"], hi["leading"]
            if math.isfinite(gb) and gb > 0 and ga < 0:
                wa, wb = (0.5 if side == 1 else 1.0), (0.5 if side == -1 else 1.0)
                d = (lo["delay"] * gb * wb - hi["delay"] * ga * wa) / (gb * wb - ga * wa)
                span = hi["delay"] - lo["delay"]
                d = min(max(d, lo["delay"] + 0.02 * span), hi["delay"] - 0.02 * span)
            else:
                d = 0.5 * (lo["delay"] + hi["delay"])
            mid = self.evaluate(d, order)
            if mid["converged"] and mid["leading"] < 0:
                lo, side = mid, -1
            else:
                hi, side = mid, 1
        ga, gb = lo["leading"], hi["leading"]
        if math.isfinite(gb) and gb > 0:
            value = lo["delay"] + (hi["delay"] - lo["delay"]) * (-ga) / (gb - ga)
        else:
            value = hi["delay"]
        return value, lo, hi

    def margin(self, order: int, *, bracket: tuple | None = None, scan: list | None = None) -> tuple:
        """``(margin, type, lo, hi)`` at ``order``: scan from ``delay_start`` (or check ``bracket``) and refine."""
        opts = self.options
        lo = hi = None
        if bracket is not None:
            a, b = (self.evaluate(bracket[0], order), self.evaluate(bracket[1], order))
            if scan is not None:
                scan.extend([a, b])
            if a["converged"] and a["leading"] < 0 and not (b["converged"] and b["leading"] < 0):
                lo, hi = a, b
        if lo is None:
            d = self.delay_start
            prev = None
            while d <= opts.delay_max * (1 + 1e-12):
                pt = self.evaluate(d, order)
                if scan is not None:
                    scan.append(pt)
                if not (pt["converged"] and pt["leading"] < 0):
                    lo, hi = prev, pt
                    break
                prev = pt
                d = min(d * opts.growth, opts.delay_max) if d < opts.delay_max else d * opts.growth
            if hi is None:
                return opts.delay_max, "none in range", prev, None
            d = hi["delay"]
            for _ in range(12):  # unstable at the first delay: halve until stable
                if lo is not None:
                    break
                d *= 0.5
                pt = self.evaluate(d, order)
                if scan is not None:
                    scan.append(pt)
                if pt["converged"] and pt["leading"] < 0:
                    lo = pt
                else:
                    hi = pt
            if lo is None:
                return hi["delay"], "unstable at the smallest delay tried", None, hi
        value, lo, hi = self.locate(order, lo, hi)
        return value, _delay_crossing_type(hi), lo, hi


def verify_delay_convergence(loop, delay, point, x_start, period, shift, *, section: float = 0.0, laps: int = 8,
                             laps_max: int = 64, window: int = 1, decisive: float = 2.0,
                             rtol: float = 1e-10, atol: float = 1e-10, det_min: float = 1e-3, margin_min: float = 1e-3,
                             max_rhs: int = 1_000_000, reference=None, floor: float = REFERENCE_FLOOR) -> ReturnCheck:
    """Simulate the delay-differential loop (:func:`mmctl.delay.simulate_delay`, constant history) from ``x_start``
    and watch its Poincaré returns: ``max(laps, 2 window)`` laps, the run repeated with twice the laps
    while :func:`return_trend` is undecided, up to ``laps_max`` (as :func:`verify_orbit_convergence`).

    Parameters
    ----------
    loop : ClosedLoop
    delay : float
    point : {"input", "linearized"}
    x_start : array_like, shape (n_plain,)
        The plain loop's state at :math:`t_0` (and its constant history).
    period : float
    shift : array_like, shape (n_plain,)
        Whole turns of the angles per lap.
    max_rhs : int
        Field-evaluation budget of ``laps`` laps, scaled with the laps of each attempt (a growing oscillation makes the steps short): a run stopped by
        it, by leaving the domain or by growing beyond 100x the start's magnitude (plus the angles' whole turns)
        does not converge.
    laps_max, window, decisive
        As :func:`verify_orbit_convergence`.
    reference : array_like, shape (n_plain,), optional
        The delayed loop's orbit on the section at ``delay`` (the plain states of the Padé
        orbit, :meth:`_DelayFamily.evaluate`): the returns' distances from it are judged (as
        :func:`verify_orbit_convergence`), else the distances between consecutive returns.
    floor : float
        As :func:`verify_orbit_convergence` (it also absorbs the Padé orbit's approximation error).

    Returns
    -------
    ReturnCheck
        As :func:`verify_orbit_convergence`.
    """
    from mmctl import model
    from mmctl.analysis.floquet import central_difference_jacobian
    from mmctl.delay import simulate_delay

    x_start = np.asarray(x_start, dtype=float)
    curve = loop.curve
    s0, d1 = (np.asarray(a, dtype=float) for a in curve.derivatives(np.array(section))[:2])
    tangent = d1 / np.linalg.norm(d1)
    params = loop.controller.params

    def s(x):
        return (model.end_effector(np.asarray(x, dtype=float)[..., :5], params) - s0) @ tangent

    def on_section(x):
        lam = loop.controller_signals(x[None]).lam_star[0]
        return abs(float(model.wrap_angle(lam - section))) < 1e-3

    f0 = loop.vector_field(0.0, x_start)
    gs = central_difference_jacobian(lambda t, X: np.asarray(s(X))[..., None], 0.0, x_start)[0]
    direction = 1.0 if float(gs @ f0) > 0 else -1.0
    # a run that grows away from the orbit is stopped early: |x| beyond 100 x the start's, or the evaluation budget
    shift = np.asarray(shift, dtype=float)
    window = _check_window(window)
    target = max(int(laps), 2 * window)
    laps_max = max(int(laps_max), target)
    measured, start = _reference_start(reference, x_start, shift, floor)
    while True:
        # the angles advance by whole turns each lap: the bound allows them, on top of 100 x the start's magnitude
        bound = 100.0 * max(1.0, float(np.max(np.abs(x_start)))) + (target + 1) * float(np.max(np.abs(shift), initial=0.0))
        run = simulate_delay(loop, x_start, float(delay), point=point, t_final=(target + 0.5) * period, section=s,
                             direction=direction, section_check=on_section, rtol=rtol, atol=atol, det_min=det_min,
                             margin_min=margin_min, diverge=bound, max_rhs=int(max_rhs * max(1.0, target / laps)))
        keep = run.section_times > 0.5 * period
        pts = np.vstack([x_start[None], run.section_states[keep]])
        if not run.stop_reason.completed:
            return ReturnCheck(False, math.nan, math.nan, math.nan, target, window, True,
                               f"the delay-differential run stopped: {run.message}", measured, start,
                               _distances_so_far(pts, reference, shift))
        what = f"delay-differential run ({run.n_rhs} field evaluations)"
        if reference is None:
            check = _judge(_return_distances(pts, shift), target, laps_max, window, decisive, what)
        else:
            check = _judge(reference_distances(pts, reference, shift), target, laps_max, window, decisive, what,
                           reference=True, floor=floor)
        if check is not None:
            return check
        target = min(2 * target, laps_max)


def linear_delay_margins(loop) -> dict:
    """The linear subsystems' delay margins of the loop's gains (:func:`mmctl.synthesis.spec.check_gains`):
    ``{subsystem: delay margin [s]}``."""
    from mmctl.synthesis.spec import check_gains

    kind = "velocity" if loop.velocity_tracking else "position"
    return {d.subsystem: float(d.delay_margin) for d in check_gains(loop.controller.gains, timing_kind=kind)}


def delay_margins(loop, x0_full, *, point: str = "input", sim_options=None, options: DelayOptions | None = None,
                  start=None, progress: Callable | None = None) -> Margin:
    """Input delay margin of the loop's periodic orbit: a pure delay :math:`d` on all four channels.

    The Floquet side: the loop with the [n/n] Padé approximant of :math:`e^{-s d}` per channel
    (:class:`mmctl.actuation.PadeDelay` in :class:`mmctl.actuation.ActuatedLoop` at ``point``),
    its orbit found by shooting at each :math:`d` (warm-started from the previous one), its
    dominant multipliers from the monodromy matrix (the trivial one removed).  :math:`d` is
    scanned from ``delay_start`` by factors ``growth``; the first :math:`d` where a multiplier
    leaves the unit circle (or the orbit is lost) is bracketed and refined (Illinois false
    position on the largest transverse exponent).  The margin is located again with each order
    of ``options.orders`` (the convergence study).  The simulation side: the delay-differential
    loop (:func:`mmctl.delay.simulate_delay`, a true delay, constant initial history) at
    0.95x and 1.05x the margin, started on the Padé orbit's state at the bracket's stable end
    with the pseudo-velocities perturbed by ``options.perturbation`` (constant initial history).

    Parameters
    ----------
    loop : ClosedLoop or ActuatedLoop
        A PF1/PF2 loop with a periodic orbit (its actuator's static part stays applied).  An
        :class:`~mmctl.actuation.ActuatedLoop` (a rate limiter, ``point="input"``): the delay acts
        BEFORE its actuator dynamics (:class:`~mmctl.actuation.ActuatorChain`: the delayed command
        drives the limiter), on both sides (Padé-augmented Floquet, delay-differential verification).
    x0_full : array_like, shape (n_full,)
        Initial state of the transient that finds the undelayed orbit.
    point : {"input", "linearized"}
        ``"input"``: the physical generalized force :math:`u` (2.27) is delayed (what users
        get); ``"linearized"``: the linear subsystems' inputs :math:`v` (3.22) are delayed.
    sim_options : SimOptions, optional
    options : DelayOptions, optional
    start : OrbitAnalysis, optional
        The undelayed orbit, when already found.
    progress : callable, optional

    Returns
    -------
    Margin
        ``margin = "input delay"``, ``channel`` the point, ``lower = 0`` (not a bound),
        ``upper`` the delay margin [s] with its type (``torus``: a complex pair leaves the unit
        circle), the verification runs; ``details``: ``order`` (the last order), ``scan`` (every
        evaluated d: order, leading exponent), ``convergence`` (per order: the margin, its change
        from the previous order, the dominant exponents at the bracket's unstable end),
        ``change_last_doubling``, ``exponents_at_margin``, ``rate_bandwidth`` (the rate limiter's
        :math:`K` [1/s] after the delay, None without one: :func:`delay_explanation`).

    Raises
    ------
    MmctlInputError
        ``delay.point`` unknown, options out of range, no orbit to start from.
    """
    from mmctl.analysis.orbits import OrbitOptions, analyze_orbit
    from mmctl.simulate import SimOptions

    _check_point(point)
    from mmctl.actuation import ActuatedLoop

    if isinstance(loop, ActuatedLoop) and loop.point != point:
        # the delay goes before the loop's actuator dynamics (ActuatorChain): both act on the same signal
        raise MmctlInputError("delay.point", f"the loop's actuator dynamics act at {loop.point!r}: a delay before them is "
                              f"taken at the same point, not {point!r}")
    options = options or DelayOptions()
    sim = sim_options or SimOptions()
    if start is None:
        start = analyze_orbit(loop, np.asarray(x0_full, dtype=float), sim_options=sim, options=OrbitOptions())
    if not start.has_orbit:
        raise MmctlInputError("delay.start", f"no periodic orbit of the undelayed loop: {start.verdict}")
    fam = _DelayFamily(loop, point, start, options, sim)
    scan: list = []
    # the scan with the lowest order; each higher order refines the previous order's margin
    conv_rows = []
    value = typ = lo = hi = None
    prev = None
    for k, n in enumerate(options.orders):
        if k == 0:
            value, typ, lo, hi = fam.margin(n, scan=scan)
        elif lo is not None and hi is not None:
            value, typ, lo, hi = fam.margin(n, bracket=(value * (1 - options.bracket), value * (1 + options.bracket)),
                                            scan=scan)
        else:
            break
        ex = np.asarray((hi or {}).get("exponents", [])) if hi is not None and hi.get("converged") else np.asarray(
            (lo or {}).get("exponents", []))
        row = {"pade_order": n, "delay_margin": float(value) if hi is not None and lo is not None else math.nan, "type": typ,
               "change_from_previous_order": float(abs(value - prev)) if prev is not None else math.nan}
        for i in range(3):
            row[f"exponent{i + 1}_real"] = float(ex[i].real) if ex.size > i else math.nan
            row[f"exponent{i + 1}_imag"] = float(ex[i].imag) if ex.size > i else math.nan
        conv_rows.append(row)
        prev = value
        if progress:
            progress(f"input delay [{point}]: Padé order {n}: {typ} at {value:.8g} s")
    bounded = hi is not None and lo is not None
    order_used = int(conv_rows[-1]["pade_order"])
    convergence = pd.DataFrame(conv_rows)
    change_last = float(convergence["change_from_previous_order"].iloc[-1]) if len(convergence) > 1 else math.nan
    verifications = []
    if bounded:
        # start on the orbit at the bracket's stable end, the velocities perturbed by options.perturbation
        x_start = fam.plain_space.full(lo["plain_x0"])
        x_start[5:9] += options.perturbation
        window = oscillation_window(np.exp(complex(lo.get("leading_log_mu", math.nan))), laps_max=options.laps_max)
        for factor in options.verify_factors:
            v = value * factor
            inside = v < value
            ref, note = _delay_reference(fam, lo, v)
            chk = _with_note(verify_delay_convergence(
                loop, v, point, x_start, lo["period"], _full_shift(fam),
                section=fam.section_value, laps=options.laps, laps_max=options.laps_max, window=window,
                decisive=options.decisive, rtol=options.rtol, atol=options.atol, det_min=fam.det_min,
                margin_min=fam.margin_min, reference=ref), note)
            verifications.append(_verification(chk, margin="input delay", channel=point, bound="upper", value=float(v),
                                               factor=float(factor), inside=inside))
            if progress:
                progress(f"input delay [{point}]: DDE at {v:.6g} s: "
                         + ("converges" if chk.converged else "does not converge" if chk.decided else "undecided"))
    scan_frame = pd.DataFrame([{"delay": p["delay"], "pade_order": p["order"], "converged": p["converged"],
                                "leading_exponent_real": p["leading"],
                                "leading_exponent_imag": (complex(p["leading_log_mu"]).imag / p["period"]
                                                          if p.get("period") else math.nan)} for p in scan])
    return Margin(margin="input delay", channel=point, nominal=0.0, lower=0.0, lower_type="none (d >= 0)",
                  lower_bounded=False, upper=float(value), upper_type=typ, upper_bounded=bool(bounded),
                  verification=tuple(verifications),
                  details={"order": order_used, "scan": scan_frame, "convergence": convergence,
                           "change_last_doubling": change_last,
                           "exponents_at_margin": (lo or {}).get("exponents", np.array([])),
                           "rate_bandwidth": _rate_limiter_bandwidth(getattr(loop, "dynamics", None))})


def _delay_reference(fam: _DelayFamily, lo: dict, d: float, *, steps: int = REFERENCE_STEPS) -> tuple:
    """The Padé orbit at delay ``d`` (its plain loop's full state on the section), followed from the bracket's stable
    end ``lo`` in ``steps`` natural steps, each near the secant's prediction (as :func:`reference_orbit`):
    ``(state or None, note)``.  No equilibrium can close the shooting here: the lap shift of the path's angle is
    nonzero (an equilibrium returns to itself, not shifted by a whole turn)."""
    order = int(lo["order"])
    fam.guess[order] = (lo["x0"], lo["period"])
    previous = [np.asarray(lo["x0"], dtype=float)]
    shift = np.zeros(previous[0].size)  # the augmented states on the section: angles compared as they are
    for k in range(1, int(steps) + 1):
        dk = lo["delay"] + (float(d) - lo["delay"]) * k / int(steps)
        at = fam.evaluate(dk, order)
        if not at["converged"]:
            return None, (f"no Padé-{order} orbit found at {dk:.6g} s on the way to the value ({at['message']}): judged "
                          f"by consecutive returns")
        jump = _off_branch(previous, at["x0"], shift, ContinuationOptions().max_change, 1e-9)
        if jump:
            return None, f"the Padé-{order} orbit at {dk:.6g} s {jump}; judged by consecutive returns"
        previous.append(np.asarray(at["x0"], dtype=float))
    return fam.plain_space.full(at["plain_x0"]), (f"the Padé-{order} orbit at the value followed from the bracket's "
                                                  f"stable end in {int(steps)} natural steps (T = {at['period']:.9g})")


def delay_insertion_points(loop) -> tuple:
    """The insertion points a delay margin of ``loop`` can take: ``("input", "linearized")``, or ``("input",)`` on a
    loop with actuator dynamics (a rate limiter acts on the physical input u; the delay is taken there, before it)."""
    from mmctl.actuation import ActuatedLoop

    return ("input",) if isinstance(loop, ActuatedLoop) else ("input", "linearized")


def why_no_compiled_delay_field(loop) -> str | None:
    """Why the Padé-augmented loop of :func:`delay_margins` at ``"input"`` would run on the numpy field, else None.

    On a loop with actuator dynamics (a rate limiter) the delay goes before them
    (:class:`~mmctl.actuation.ActuatorChain`); that loop has a compiled field
    (:class:`~mmctl.engine.field.ActuatedField`) when the plain loop has kernels and the engine is on.
    Measured on orbit-circle-l0.5-rate-limit: the margin at Padé orders 2, 4, 8 and its two
    delay-differential runs took 2 min wall compiled; order 2 alone 8 min 50 s on the numpy field.
    """
    from mmctl.actuation import ActuatedLoop, ActuatorChain, PadeDelay
    from mmctl.engine.field import ActuatedField, fast_field, why_no_compiled_field

    pade = PadeDelay(0.01, 2)
    if isinstance(loop, ActuatedLoop):
        aloop = ActuatedLoop(loop.loop, ActuatorChain(pade, loop.dynamics), "input")
    else:
        aloop = ActuatedLoop(loop, pade, "input")
    if isinstance(fast_field(aloop), ActuatedField):
        return None
    return why_no_compiled_field(aloop) or "the compiled engine is switched off (MMCTL_ENGINE) or unavailable"


def _full_shift(fam: _DelayFamily) -> np.ndarray:
    """The whole-turn shift per lap on the plain loop's FULL state."""
    full = np.zeros(fam.loop.n_states)
    full[fam.plain_space.dynamic] = fam.shift_plain
    return full


def delay_frame(delays, linear: dict) -> pd.DataFrame:
    """``delay_margins.csv`` (:data:`DELAY_COLUMNS`): each delay margin beside the linear subsystems' smallest.

    Parameters
    ----------
    delays : list of Margin
        From :func:`delay_margins`.
    linear : dict
        :func:`linear_delay_margins`.
    """
    sub, lin = min(linear.items(), key=lambda kv: kv[1]) if linear else ("", math.nan)
    rows = []
    for m in delays:
        rows.append({"insertion_point": m.channel, "delay_margin": m.upper if m.upper_bounded else math.nan, "type": m.upper_type,
                     "pade_order": m.details.get("order"), "change_last_doubling": m.details.get("change_last_doubling"),
                     "linear_min_delay_margin": lin, "linear_subsystem": sub,
                     "ratio_to_linear": (m.upper / lin) if (m.upper_bounded and lin > 0) else math.nan,
                     "verified": m.verified, "explanation": delay_explanation(m)})
    return pd.DataFrame(rows, columns=list(DELAY_COLUMNS))
