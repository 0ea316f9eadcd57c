"""Closed-loop simulation: integration, domain events, timeseries and metrics.

The integrator is one of SciPy's ``OdeSolver`` classes (the ones behind
``scipy.integrate.solve_ivp``) driven step by step, so that a run which leaves the
controller's domain stops with a stated reason and KEEPS what it computed:

* ``det``: :math:`|\\det dh_q G(q)|` falls below ``det_min`` (decoupling matrix
  near-singular, ERRATA 4);
* ``margin``: the projection's non-degeneracy margin falls below ``margin_min`` (the
  end effector approaches a centre of curvature, where :math:`\\varpi` is not smooth);
* ``gap``: another closest point becomes (nearly) as close (the medial axis, where
  :math:`\\varpi` jumps);
* ``non-finite``: the state or the vector field is not finite, or a linear solve fails.

Numerical guards (issue 13) stop a run that would otherwise hang or write garbage, each
with its reason and the data up to the stop:

* ``diverged``: a state component exceeds :attr:`SimOptions.max_state` in magnitude (the
  run grew past what the maths holds, e.g. unstable gains inside the domain);
* ``step-size``: :data:`STEP_FLOOR_COUNT` accepted steps in a row shorter than
  :attr:`SimOptions.min_step`;
* ``rhs-budget``: more than :attr:`SimOptions.max_rhs_evals` vector-field evaluations;
* ``wall-time``: the integration ran longer than :attr:`SimOptions.max_wall_time` seconds;
* ``interrupted``: SIGINT / SIGTERM inside :func:`mmctl.interrupt.polling` (the caller
  writes what was computed, then re-raises).

Event crossings are located on the step's dense output (Brent's method) and the
run is cut there.  Why a run ended is a :class:`StopReason` value
(``result.stop_reason``); ``result.reason`` (and the ``reason`` column of ``metrics.csv``)
is its sentence with the numbers.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pandas as pd
from scipy import integrate, optimize

from mmctl import interrupt, progress
from mmctl.closedloop import ClosedLoop
from mmctl.errors import MmctlInputError
# default budgets (sim.max_rhs_evals, sim.max_wall_time): owned by the scenario schema
from mmctl.scenario.schema import DEFAULT_MAX_RHS_EVALS, DEFAULT_MAX_WALL_TIME

__all__ = ["StopReason", "SimOptions", "SimulationResult", "simulate", "simulate_sampled", "section_crossing", "METHODS", "TIMESERIES_COLUMNS", "METRIC_COLUMNS"]

METHODS = {
    "RK45": integrate.RK45,
    "RK23": integrate.RK23,
    "DOP853": integrate.DOP853,
    "Radau": integrate.Radau,
    "BDF": integrate.BDF,
    "LSODA": integrate.LSODA,
}

#: Largest output grid a run may ask for (34 columns of float64: ~1.4 GB at this size).
MAX_OUTPUT_SAMPLES = 5_000_000
#: Default bound on every state component: past it the run stops as ``diverged``.
DEFAULT_MAX_STATE = 1e8
#: Default step-size floor [s]: relative to the horizon, ``1e-12 * max(1, t_final)``.
DEFAULT_MIN_STEP_RELATIVE = 1e-12
#: Wall-clock seconds after which the budgets are also checked against their projection:
#: when the pace so far says the whole horizon would need more than the budget, the run
#: stops now (with the projection in its reason) instead of spending it.
PROJECTION_AFTER = 5.0
#: Accepted steps in a row below the floor that stop the run (one short step is normal:
#: the last step is clipped to ``t_final``, and a step after a rejection may be short).
STEP_FLOOR_COUNT = 50

#: Columns of the timeseries, in order.
TIMESERIES_COLUMNS = (
    "t", "theta1", "theta2", "xb", "yb", "thetah", "dtheta1", "dtheta2", "v", "dthetah",
    "y1", "y2", "y3", "y4", "xi1", "xi2", "eta1", "eta2", "e1", "e2", "reference",
    "lambda_star", "dist", "margin", "second_gap", "det_task",
    "tau1", "tau2", "tau3", "tau4", "u1", "u2", "u3", "u4",
)

#: Columns of the one-row metrics table.
METRIC_COLUMNS = (
    "e_pf", "final_dist", "max_abs_u", "max_abs_u1", "max_abs_u2", "max_abs_u3", "max_abs_u4",
    "winding", "laps", "min_abs_det", "final_tracking_error", "t_end", "n_rhs", "status", "reason",
)


class StopReason(enum.Enum):
    """Why a run ended: compare values (``result.stop_reason is StopReason.DET``), not substrings.

    The value is the short code that also starts the ``reason`` text of the metrics
    (``"det at t = ..."``); :attr:`message` is the human sentence (with ``{thr}``, the
    threshold, where it has one).
    """

    COMPLETED = "completed"
    DET = "det"
    MARGIN = "margin"
    GAP = "gap"
    NON_FINITE = "non-finite"
    INTEGRATOR_FAILED = "integrator-failed"
    DIVERGED = "diverged"
    STEP_SIZE = "step-size"
    RHS_BUDGET = "rhs-budget"
    WALL_TIME = "wall-time"
    INTERRUPTED = "interrupted"

    @property
    def message(self) -> str:
        """The human sentence of this stop reason."""
        return _STOP_MESSAGES[self]

    @property
    def completed(self) -> bool:
        """True for a run that reached ``t_final``."""
        return self is StopReason.COMPLETED


_STOP_MESSAGES = {
    StopReason.COMPLETED: "the run reached t_final",
    StopReason.DET: "decoupling matrix near-singular: |det dh_q G| fell below sim.det_min = {thr:g} (ERRATA 4)",
    StopReason.MARGIN: "left the projection's domain: the end effector reached a centre of curvature (margin below sim.margin_min = {thr:g})",
    StopReason.GAP: "left the projection's domain: the closest point on the path is no longer unique (medial axis)",
    StopReason.NON_FINITE: "the state or the vector field is not finite, or a linear solve failed",
    StopReason.INTEGRATOR_FAILED: "the integrator failed",
    StopReason.DIVERGED: "diverged: a state component exceeded {thr:g} in magnitude (sim's divergence bound)",
    StopReason.STEP_SIZE: "the step size fell below the floor {thr:g} s for " + f"{STEP_FLOOR_COUNT}" + " steps in a row (stiff or singular)",
    StopReason.RHS_BUDGET: "the evaluation budget sim.max_rhs_evals = {thr:g} is spent",
    StopReason.WALL_TIME: "the wall-clock budget sim.max_wall_time = {thr:g} s is spent",
    StopReason.INTERRUPTED: "interrupted by a signal; the data up to the stop is kept",
}


@dataclass(frozen=True)
class SimOptions:
    """Integration options (keyword-only in :func:`simulate`).

    Parameters
    ----------
    t_final : float
        Horizon [s].
    method : str
        One of ``RK45, RK23, DOP853, Radau, BDF, LSODA``.
    rtol, atol : float
        Tolerances of the integrator.  The defaults (1e-9, 1e-10 with DOP853) keep the
        path-invariance error below 1e-8 over 20 s.
    max_step : float
        Largest step [s].
    dt_output : float
        Spacing of the output grid [s] (interpolated on the dense output).
    det_min : float
        Stop when :math:`|\\det dh_q G|` falls below this.
    margin_min : float
        Stop when the projection's margin falls below this.
    gap_min : float
        Stop when a competing closest point comes within this distance [m].
    max_state : float
        Stop as ``diverged`` when a state component exceeds this in magnitude.
    max_rhs_evals : int
        Stop when the vector field has been evaluated this many times.
    max_wall_time : float
        Stop when the integration has run this many seconds.
    min_step : float, optional
        Step-size floor [s] (default ``1e-12 * max(1, t_final)``); :data:`STEP_FLOOR_COUNT`
        accepted steps in a row below it stop the run.
    """

    t_final: float = 20.0
    method: str = "DOP853"
    rtol: float = 1e-9
    atol: float = 1e-10
    max_step: float = math.inf
    dt_output: float = 0.01
    det_min: float = 1e-3
    margin_min: float = 1e-3
    gap_min: float = 1e-6
    max_state: float = DEFAULT_MAX_STATE
    max_rhs_evals: int = DEFAULT_MAX_RHS_EVALS
    max_wall_time: float = DEFAULT_MAX_WALL_TIME
    min_step: float | None = None

    @property
    def step_floor(self) -> float:
        """The step-size floor [s] in use."""
        return self.min_step if self.min_step is not None else DEFAULT_MIN_STEP_RELATIVE * max(1.0, self.t_final)

    def __post_init__(self):
        if self.method not in METHODS:
            raise MmctlInputError("sim.method", f"unknown method {self.method!r}; expected one of {', '.join(METHODS)}")
        for name in ("t_final", "rtol", "atol", "max_step", "dt_output"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0 and not math.isnan(value)):
                raise MmctlInputError(f"sim.{name}", f"must be positive, got {value!r}")
        if not math.isfinite(self.t_final):
            raise MmctlInputError("sim.t_final", "must be finite")
        n_samples = self.t_final / self.dt_output
        if n_samples > MAX_OUTPUT_SAMPLES:
            raise MmctlInputError(
                "sim.dt_output",
                f"t_final / dt_output = {n_samples:.3g} output rows exceeds {MAX_OUTPUT_SAMPLES:.0e}; "
                "increase dt_output or shorten t_final",
            )
        for name in ("det_min", "margin_min", "gap_min"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value >= 0 and math.isfinite(value)):
                raise MmctlInputError(f"sim.{name}", f"must be finite and >= 0, got {value!r}")
        for name in ("max_state", "max_rhs_evals", "max_wall_time"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise MmctlInputError(f"sim.{name}", f"must be finite and > 0, got {value!r}")
        if self.min_step is not None and not (self.min_step >= 0 and math.isfinite(self.min_step)):
            raise MmctlInputError("sim.min_step", f"must be finite and >= 0, got {self.min_step!r}")


@dataclass(frozen=True)
class SimulationResult:
    """Outcome of :func:`simulate`.

    Attributes
    ----------
    timeseries : pandas.DataFrame
        One row per output time; columns :data:`TIMESERIES_COLUMNS` (plus ``w1..wr``).
    metrics : dict
        Keys :data:`METRIC_COLUMNS`: ``e_pf`` (Eq. (3.42)), ``final_dist``, ``max_abs_u``
        (and per input), ``winding`` (turns of the end effector about the curve's centroid,
        counter-clockwise positive), ``laps`` (unwrapped progress of :math:`\\lambda^*` / 2π),
        ``min_abs_det``, ``final_tracking_error``, ``t_end``, ``n_rhs``, ``status``, ``reason``.
    status : str
        ``"completed"`` or ``"stopped"``.
    reason : str
        Why the run stopped early ("" when completed).
    states : ndarray, shape (T, n)
        The closed-loop states on the output grid, TIME-MAJOR (batch-first, as every mmctl
        array: ``states[k]`` is the state at ``timeseries["t"][k]``).  python-control's
        ``TimeResponseData.states`` is state-major, shape (n, T): use :attr:`states_by_state`
        (a transposed view, no copy) to compare or to hand it to python-control code.
    wall_time : float
        Seconds spent integrating.
    stop_reason : StopReason
        Why the run ended, as a value (``reason`` is its sentence with the numbers).
    """

    timeseries: pd.DataFrame
    metrics: dict
    status: str
    reason: str
    states: np.ndarray
    wall_time: float = field(default=0.0)
    stop_reason: StopReason = StopReason.COMPLETED

    @property
    def t(self) -> np.ndarray:
        """The output times, shape (T,) (``timeseries["t"]``)."""
        return self.timeseries["t"].to_numpy()

    @property
    def states_by_state(self) -> np.ndarray:
        """The states STATE-MAJOR, shape (n, T), python-control's layout: a view of :attr:`states`.

        Examples
        --------
        >>> import numpy as np, pandas as pd
        >>> r = SimulationResult(pd.DataFrame({"t": [0.0, 1.0]}), {}, "completed", "", np.arange(6.0).reshape(2, 3))
        >>> r.states.shape, r.states_by_state.shape, r.states_by_state[2, 1] == r.states[1, 2]
        ((2, 3), (3, 2), True)
        """
        return self.states.T

    def metrics_frame(self) -> pd.DataFrame:
        """The metrics as a one-row DataFrame."""
        return pd.DataFrame([{k: self.metrics[k] for k in METRIC_COLUMNS}])


class _Stop(Exception):
    pass


def _event_values(loop: ClosedLoop, x, options: SimOptions):
    if x.ndim == 1 and loop.known_path:
        det, margin, gap = loop._domain_single(x)
        return {
            "det": abs(det) - options.det_min,
            "margin": margin - options.margin_min,
            "gap": min(gap, 1e6) - options.gap_min,
        }
    sig = loop.controller_signals(x)
    gap = np.minimum(sig.second_gap, 1e6)
    return {
        "det": np.abs(sig.det_task) - options.det_min,
        "margin": sig.margin - options.margin_min,
        "gap": gap - options.gap_min,
    }


_EVENT_REASONS = {name: StopReason(name).message for name in ("det", "margin", "gap")}


def _first_crossing(loop: ClosedLoop, dense, t_a: float, t_b: float, ev_end: dict, options: SimOptions,
                    ev_start: dict | None = None, det_signs: tuple | None = None) -> tuple[float | None, str | None]:
    """The first domain crossing (det, margin, gap) in ``[t_a, t_b]``, located on a dense output.

    Each event whose value (:func:`_event_values`: ``|det| - det_min``, ``margin - margin_min``,
    ``gap - gap_min``) is not positive at ``t_b`` (and, when ``ev_start`` is given, was positive
    at ``t_a``) is located by Brent's method (``xtol = 1e-12``) on ``dense``; when the bracket
    does not change sign (``brentq`` refuses) the crossing is put at ``t_b``.  The earliest
    located crossing wins.

    Parameters
    ----------
    loop : ClosedLoop
    dense : callable
        ``dense(t) -> ndarray, shape (n,)`` on ``[t_a, t_b]`` (a step's or an interval's dense output).
    t_a, t_b : float
        The step (interval) ends.
    ev_end : dict
        :func:`_event_values` at ``t_b``.
    options : SimOptions
        The thresholds.
    ev_start : dict, optional
        :func:`_event_values` at ``t_a``: only events that were positive there count.
    det_signs : (float, float), optional
        The SIGNED :math:`\\det dh_q G` at ``t_a`` and ``t_b`` (known-path loops): when it changes
        sign while :math:`|\\det|` is above ``det_min`` at both ends, the step jumped over the band
        :math:`|\\det| \\le` ``det_min``; its entry is located (Brent on the signed det for a point
        inside the band, then on the event before it).  :func:`simulate` does not pass it (near
        the singularity its commands grow and its steps shrink); the delay-differential loop
        (:mod:`mmctl.delay`), whose plant at ``"input"`` crosses the singular set smoothly, does.

    Returns
    -------
    t_cut : float or None
        The located crossing time, None when the step stays in the domain.
    name : str or None
        Its event (``"det"``, ``"margin"`` or ``"gap"``: a :class:`StopReason` value).
    """
    t_cut, cut_name = None, None
    for name, value in ev_end.items():
        if value > 0 or (ev_start is not None and not ev_start[name] > 0):
            continue
        fn = lambda tt, name=name: _event_values(loop, dense(tt), options)[name]  # noqa: E731
        try:
            root = optimize.brentq(fn, t_a, t_b, xtol=1e-12)
        except ValueError:
            root = t_b
        if t_cut is None or root < t_cut:
            t_cut, cut_name = root, name
    if (det_signs is not None and det_signs[0] * det_signs[1] < 0 and ev_end.get("det", 0.0) > 0
            and (ev_start is None or ev_start["det"] > 0)):
        try:
            t0 = optimize.brentq(lambda tt: loop._domain_single(dense(tt))[0], t_a, t_b, xtol=1e-12)
            fn = lambda tt: _event_values(loop, dense(tt), options)["det"]  # noqa: E731
            root = optimize.brentq(fn, t_a, t0, xtol=1e-12)
        except ValueError:
            root = None
        if root is not None and (t_cut is None or root < t_cut):
            t_cut, cut_name = root, "det"
    return t_cut, cut_name


def _projection(elapsed: float, t: float, n_rhs: int, options: SimOptions):
    """(StopReason, reason) when the pace so far projects past a budget, else None (see :data:`PROJECTION_AFTER`)."""
    if elapsed < PROJECTION_AFTER or not t > 0:
        return None
    fraction = min(t / options.t_final, 1.0)
    wall = elapsed / fraction
    if wall > options.max_wall_time:
        return StopReason.WALL_TIME, (f"wall-time at t = {t:.6g}: at the pace so far ({elapsed:.1f} s for {fraction:.2%} "
                                      f"of t_final) the run would take ~{wall:.3g} s, above sim.max_wall_time = "
                                      f"{options.max_wall_time:g} s (raise it to let the run go on)")
    evals = n_rhs / fraction
    if evals > options.max_rhs_evals:
        return StopReason.RHS_BUDGET, (f"rhs-budget at t = {t:.6g}: at the pace so far ({n_rhs} evaluations for "
                                       f"{fraction:.2%} of t_final) the run would need ~{evals:.3g} evaluations, above "
                                       f"sim.max_rhs_evals = {options.max_rhs_evals:g} (raise it to let the run go on)")
    return None


def _guards(t_new: float, y, n_rhs: int, start: float, options: SimOptions) -> tuple[StopReason, str] | None:
    """The numerical guards after an accepted step: diverged, budgets (and their projection), interrupt.

    Parameters
    ----------
    t_new : float
        The step's end [s].
    y : ndarray, shape (n,)
        The state there.
    n_rhs : int
        Vector-field evaluations so far.
    start : float
        ``time.perf_counter()`` when the integration began.
    options : SimOptions

    Returns
    -------
    (StopReason, str) or None
        The first guard that stops the run, with its sentence; None to go on.
    """
    if np.all(np.isfinite(y)):
        big = float(np.max(np.abs(y)))
        if big > options.max_state:
            return StopReason.DIVERGED, (f"diverged at t = {t_new:.6g}: |state| = {big:.3g} exceeds the bound "
                                         f"{options.max_state:g}")
    if n_rhs >= options.max_rhs_evals:
        return StopReason.RHS_BUDGET, (f"rhs-budget at t = {t_new:.6g}: {n_rhs} vector-field evaluations reached "
                                       f"sim.max_rhs_evals = {options.max_rhs_evals:g}")
    elapsed = time.perf_counter() - start
    if elapsed > options.max_wall_time:
        return StopReason.WALL_TIME, (f"wall-time at t = {t_new:.6g}: {elapsed:.1f} s exceed sim.max_wall_time = "
                                      f"{options.max_wall_time:g} s")
    projected = _projection(elapsed, t_new, n_rhs, options)
    if projected is not None:
        return projected
    signal_name = interrupt.requested()
    if signal_name:
        return StopReason.INTERRUPTED, f"interrupted at t = {t_new:.6g} by {signal_name}; the data up to the stop is kept"
    return None


def _output_grid(options: SimOptions) -> np.ndarray:
    """The output grid of a run, shape (T,): ``0, dt_output, ...`` up to ``t_final`` (which it always ends on)."""
    grid = np.arange(0.0, options.t_final + 0.5 * options.dt_output, options.dt_output)
    grid = grid[grid <= options.t_final + 1e-12]
    if grid[-1] < options.t_final - 1e-12:
        grid = np.append(grid, options.t_final)
    return grid


def _initial_events(loop: ClosedLoop, x0, options: SimOptions) -> dict:
    """:func:`_event_values` at the initial state; raises ``MmctlInputError("initial", ...)`` when it lies outside the domain."""
    ev0 = _event_values(loop, x0, options)
    for name, value in ev0.items():
        if not value > 0:
            thr = {"det": options.det_min, "margin": options.margin_min, "gap": options.gap_min}[name]
            raise MmctlInputError("initial", "the initial state is outside the controller's domain: " + _EVENT_REASONS[name].format(thr=thr))
    return ev0


def _domain_stop_reason(name: str, t_cut: float, options: SimOptions) -> str:
    """The sentence of a located domain crossing ``name`` (det, margin, gap) at ``t_cut``."""
    thr = {"det": options.det_min, "margin": options.margin_min, "gap": options.gap_min}[name]
    return f"{name} at t = {t_cut:.6g}: " + _EVENT_REASONS[name].format(thr=thr)


def section_crossing(section_at: Callable[[float], float], t_a: float, t_b: float, s_a: float, s_b: float,
                     direction: float) -> float | None:
    """The time a scalar section function crosses zero in ``direction`` within one step, or None.

    The step ``[t_a, t_b]`` crosses when :math:`s_a < 0 \\le s_b` (``direction > 0``) or
    :math:`s_a > 0 \\ge s_b` (``direction <= 0``); the crossing is then located by Brent's method
    on ``section_at`` (the section function on the step's dense output) with SciPy
    ``solve_ivp``'s event tolerances (``xtol = rtol = 4 eps``).  Used for the Poincaré returns
    of :func:`mmctl.analysis.margins.verify_orbit_convergence` and of the delay-differential
    loop (:func:`mmctl.delay.simulate_delay`).

    Parameters
    ----------
    section_at : callable
        ``section_at(t) -> float``: the section function at the dense output's state.
    t_a, t_b : float
        The step's ends.
    s_a, s_b : float
        ``section_at`` at the ends (the step-end states' values).
    direction : float
        ``> 0``: upward crossings (negative to non-negative), else downward.

    Returns
    -------
    float or None
        The crossing time, None when the step does not cross (or Brent's bracket fails).
    """
    crosses = (s_a < 0.0 <= s_b) if direction > 0 else (s_a > 0.0 >= s_b)
    if not crosses or s_a == s_b:
        return None
    eps = np.finfo(float).eps
    try:
        return float(optimize.brentq(section_at, t_a, t_b, xtol=4 * eps, rtol=4 * eps))
    except ValueError:
        return None


def dense_section_crossings(sol, section: Callable, direction: float, *, after: float = -math.inf,
                            accept: Callable | None = None, limit: int | None = None) -> tuple:
    """The crossings of ``section`` along a dense solution, step by step (:func:`section_crossing` on each step).

    SciPy's event location on a finished run: a step whose end values of the section function
    change sign in ``direction`` holds a crossing, located on the step's dense output by Brent's
    method with ``solve_ivp``'s event tolerances; the state there is the dense output's.  Used
    for the Poincaré returns of :func:`mmctl.analysis.orbits.analyze_orbit` and of
    :func:`mmctl.analysis.margins.verify_orbit_convergence`.

    Parameters
    ----------
    sol : callable
        Dense solution with step times ``sol.ts`` (shape (k,)); ``sol(t)`` is the state (n,) at
        a scalar ``t``, (n, m) at m times (e.g. :func:`mmctl.analysis.floquet.integrate_orbit`'s).
    section : callable
        Batched ``s(X) -> (...)`` on states ``X.shape == (..., n)``.
    direction : float
        ``> 0``: upward crossings, else downward.
    after : float
        Only crossings at times strictly greater.
    accept : callable, optional
        ``accept(x) -> bool`` on a crossing's state: False drops it (e.g. where the section's
        normal line meets the curve again far away).
    limit : int, optional
        Stop after this many crossings.

    Returns
    -------
    times : ndarray, shape (m,)
    states : ndarray, shape (m, n)
    """
    ts = np.asarray(sol.ts, dtype=float)
    ys = np.asarray(sol(ts), dtype=float)
    n = ys.shape[0]
    s_ends = np.asarray(section(ys.T), dtype=float).reshape(-1)
    times, states = [], []
    for j in range(ts.size - 1):
        if limit is not None and len(times) >= limit:
            break
        tc = section_crossing(lambda tt: float(np.asarray(section(np.asarray(sol(tt))[None]))[0]), ts[j], ts[j + 1],
                              s_ends[j], s_ends[j + 1], direction)
        if tc is None or not tc > after:
            continue
        y = np.asarray(sol(tc), dtype=float)
        if accept is None or accept(y):
            times.append(tc)
            states.append(y)
    return np.asarray(times, dtype=float), np.asarray(states, dtype=float).reshape(-1, n)


def _metrics(loop: ClosedLoop, ts: pd.DataFrame, status, reason, n_rhs):
    if len(ts) == 0:
        # an empty run (not even the initial state's signals are finite): no number is
        # made up; the metrics are missing (NaN, written as empty cells) and say why
        nan = float("nan")
        metrics = {k: nan for k in METRIC_COLUMNS}
        metrics.update(t_end=0.0, n_rhs=int(n_rhs), status="stopped",
                       reason=reason or "non-finite: no finite sample (the signals at the initial state are not finite)")
        return metrics
    t = ts["t"].to_numpy()
    dist = np.abs(ts["dist"].to_numpy())
    u = ts[["u1", "u2", "u3", "u4"]].to_numpy()
    centroid = loop.curve_centroid
    ang = np.unwrap(np.arctan2(ts["y2"].to_numpy() - centroid[1], ts["y1"].to_numpy() - centroid[0]))
    lam = np.unwrap(ts["lambda_star"].to_numpy())
    finite = len(t) > 1
    metrics = {
        # Eq. (3.42), trapezoid rule on the output grid
        "e_pf": float(np.trapezoid(dist, t)) if finite else 0.0,
        "final_dist": float(dist[-1]),
        "max_abs_u": float(np.max(np.abs(u))),
        **{f"max_abs_u{i + 1}": float(np.max(np.abs(u[:, i]))) for i in range(4)},
        "winding": float((ang[-1] - ang[0]) / (2 * np.pi)),
        "laps": float((lam[-1] - lam[0]) / (2 * np.pi)),
        "min_abs_det": float(np.min(np.abs(ts["det_task"].to_numpy()))),
        "final_tracking_error": float(abs(ts["e1"].to_numpy()[-1])),
        "t_end": float(t[-1]),
        "n_rhs": int(n_rhs),
        "status": status,
        "reason": reason,
    }
    return metrics


def simulate(loop: ClosedLoop, x0, *, options: SimOptions | None = None, engine: str = "auto") -> SimulationResult:
    """Integrate the closed loop from ``x0`` and collect its signals.

    Parameters
    ----------
    loop : ClosedLoop
    x0 : array_like, shape (n,)
        Initial state (see :meth:`ClosedLoop.initial_state`).
    options : SimOptions, optional
    engine : {"auto", "compiled", "numpy"}
        ``"compiled"``: the compiled DOP853 with the domain events inside the step
        (:func:`mmctl.engine.ensemble.integrate_compiled`; method DOP853);
        ``"numpy"``: SciPy's solver driven step by step on ``ClosedLoop._rhs`` with the event
        checks below (a sample-and-hold sensor, ``sensor.hold > 0``: :func:`simulate_sampled`,
        which the compiled route reproduces interval by interval); ``"auto"`` (default, or the environment's ``MMCTL_ENGINE``): compiled when
        the loop has kernels, the method is DOP853 and numba's cache holds the kernels
        (:func:`mmctl.engine.field.engine_enabled`), else numpy.  Both give the same run within
        the integration tolerance (tests/test_engine.py).

    Returns
    -------
    SimulationResult
    """
    options = options or SimOptions()
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (loop.n_states,):
        raise MmctlInputError("initial", f"expected a state of {loop.n_states} entries, got shape {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise MmctlInputError("initial", "initial state must be finite")
    from mmctl.engine.compile import supports
    from mmctl.engine.field import engine_enabled

    sampled = loop.sensor is not None and loop.sensor.hold > 0
    if sampled and loop.sensor.table is None:
        raise MmctlInputError("sensor.hold", "a held sensor needs its SampleTable (mmctl.sensors.SampleTable(hold))")
    if options.method == "DOP853" and engine != "numpy" and supports(loop) and engine_enabled(engine):
        from mmctl.engine.ensemble import integrate_compiled

        run = integrate_compiled(loop, x0, options=options)
        if sampled:
            # the held samples of the run: the timeseries reads the measurement from the table
            loop.sensor.table.values[:] = run.held
        return _result(loop, run.t, run.states, run.status, run.reason, run.n_rhs, run.wall_time, run.stop_reason)
    if engine == "compiled":
        why = "the compiled engine integrates with DOP853 only" if options.method != "DOP853" else "this loop has no compiled kernel"
        raise MmctlInputError("engine", f"engine 'compiled' unavailable: {why}")
    if sampled:
        return simulate_sampled(loop, x0, options=options)
    n_rhs = [0]

    def rhs(t, x):
        n_rhs[0] += 1
        try:
            dx = loop._rhs(t, x)
        except np.linalg.LinAlgError as exc:
            raise _Stop(StopReason.NON_FINITE, f"non-finite: linear solve failed at t = {t:.6g} ({exc})") from None
        if not np.all(np.isfinite(dx)):
            raise _Stop(StopReason.NON_FINITE, f"non-finite: the vector field is not finite at t = {t:.6g}")
        return dx

    ev0 = _initial_events(loop, x0, options)  # the initial state must lie in the domain

    grid = _output_grid(options)
    solver_cls = METHODS[options.method]
    start = time.perf_counter()
    status, reason, stop = "completed", "", StopReason.COMPLETED
    samples_t = [0.0]
    samples_x = [x0.copy()]
    gi = 1
    short_steps = 0
    floor = options.step_floor

    try:
        solver = solver_cls(rhs, 0.0, x0, options.t_final, rtol=options.rtol, atol=options.atol, max_step=options.max_step)
        listening = progress.active()  # one lookup: a CLI bar listens (mmctl.progress), else no cost
        ev_prev = ev0
        while solver.status == "running":
            msg = solver.step()
            if solver.status == "failed":
                status, reason, stop = "stopped", f"integrator failed at t = {solver.t:.6g}: {msg}", StopReason.INTEGRATOR_FAILED
                break
            t_old, t_new = solver.t_old, solver.t
            short_steps = short_steps + 1 if (t_new - t_old) < floor and solver.status == "running" else 0
            dense = solver.dense_output()
            ev_new = _event_values(loop, solver.y, options)
            t_cut, cut_name = _first_crossing(loop, dense, t_old, t_new, ev_new, options, ev_start=ev_prev)
            t_end = t_new if t_cut is None else t_cut
            if listening:
                progress.report("simulate", t_end, options.t_final, "s")
            while gi < len(grid) and grid[gi] <= t_end + 1e-12:
                samples_t.append(grid[gi])
                samples_x.append(dense(grid[gi]))
                gi += 1
            if t_cut is not None:
                if samples_t[-1] < t_cut - 1e-12:
                    samples_t.append(t_cut)
                    samples_x.append(dense(t_cut))
                status, stop, reason = "stopped", StopReason(cut_name), _domain_stop_reason(cut_name, t_cut, options)
                break
            if not np.all(np.isfinite(solver.y)):
                status, reason, stop = "stopped", f"non-finite: the state is not finite at t = {t_new:.6g}", StopReason.NON_FINITE
                break
            if short_steps >= STEP_FLOOR_COUNT:
                status, stop = "stopped", StopReason.STEP_SIZE
                reason = (f"step-size at t = {t_new:.6g}: {STEP_FLOOR_COUNT} steps in a row shorter than the floor "
                          f"{floor:g} s (last {t_new - t_old:.3g} s; stiff or near-singular dynamics)")
                break
            stopped = _guards(t_new, solver.y, n_rhs[0], start, options)
            if stopped is not None:
                stop, reason = stopped
                status = "stopped"
                break
            ev_prev = ev_new
    except _Stop as exc:
        status, stop, reason = "stopped", exc.args[0], exc.args[1]
    wall = time.perf_counter() - start
    return _result(loop, np.array(samples_t), np.array(samples_x), status, reason, n_rhs[0], wall, stop)


def _result(loop, samples_t, states, status, reason, n_rhs, wall, stop) -> SimulationResult:
    """Timeseries and metrics of the samples of a run on its output grid."""
    signals = loop.signals(samples_t, states)
    extra = [k for k in signals if k not in TIMESERIES_COLUMNS]  # controller states and extra signals
    ts = pd.DataFrame({k: np.asarray(signals[k], dtype=float) for k in TIMESERIES_COLUMNS + tuple(extra)})
    finite_rows = np.all(np.isfinite(ts.drop(columns=["second_gap"]).to_numpy()), axis=1)
    if not finite_rows.all():
        first_bad = int(np.argmin(finite_rows))
        ts = ts.iloc[:first_bad].reset_index(drop=True)
        states = states[:first_bad]
        if status == "completed":
            status, reason, stop = "stopped", "non-finite signals", StopReason.NON_FINITE
    metrics = _metrics(loop, ts, status, reason, n_rhs)
    return SimulationResult(timeseries=ts, metrics=metrics, status=status, reason=reason, states=states, wall_time=wall,
                            stop_reason=stop)


def simulate_sampled(loop, x0, *, options=None):
    """Simulate a closed loop whose sensor has a sample-and-hold (``loop.sensor.hold > 0``).

    Exact sampled-data simulation: for :math:`k = 0, 1, \\dots` the sensor is sampled on the
    true state at :math:`t_k = k h` (plus its seeded noise), the sample is held in the
    sensor's :class:`SampleTable`, and the (then smooth) field is integrated over
    :math:`[t_k, t_{k+1}]` with ``scipy.integrate.solve_ivp`` and the method and
    tolerances of ``options``.  After each interval the domain conditions of
    :func:`simulate` (det, margin, gap) are checked at the interval's end; a violation is
    located on the interval's dense output (Brent's method) and the run is cut there, with
    :func:`simulate`'s stop reason.  ``simulate(loop, x0)`` takes a held sensor itself: by the
    compiled engine (the same interval-by-interval integration) or by this function.

    Parameters
    ----------
    loop : ClosedLoop
        With ``loop.sensor.hold > 0`` and ``loop.sensor.table`` an empty :class:`SampleTable`.
    x0 : array_like, shape (n,)
    options : SimOptions, optional

    Returns
    -------
    SimulationResult
        As :func:`simulate` (same columns and metrics).
    """
    from mmctl import model

    options = options or SimOptions()
    sensor = loop.sensor
    if sensor is None or sensor.hold <= 0 or sensor.table is None:
        raise MmctlInputError("sensor.hold", "simulate_sampled needs a sensor with hold > 0 and a SampleTable")
    table = sensor.table
    table.values.clear()
    h = sensor.hold
    x = np.asarray(x0, dtype=float).copy()
    _initial_events(loop, x, options)
    grid = _output_grid(options)  # the same output grid as simulate
    n_int = int(math.ceil(options.t_final / h - 1e-9))
    ts_t, ts_x = [], []
    status, reason, stop = "completed", "", StopReason.COMPLETED
    n_rhs = 0
    start = time.perf_counter()
    plant = loop.plant
    listening = progress.active()
    for k in range(n_int):
        t0, t1 = k * h, min((k + 1) * h, options.t_final)
        if listening:
            progress.report("simulate (sampled)", t0, options.t_final, "s")
        q, v = x[:5], x[5:9]
        table.values.append(sensor.sample(t0, model.end_effector(q, plant), model.end_effector_velocity(q, v, plant)))
        last = k == n_int - 1
        sel = (grid >= t0 - 1e-12) & ((grid <= t1 + 1e-12) if last else (grid < t1 - 1e-12))
        sol = integrate.solve_ivp(
            loop._rhs, (t0, t1), x, method=options.method, rtol=options.rtol, atol=options.atol,
            max_step=min(options.max_step, h), dense_output=True,
        )
        n_rhs += sol.nfev
        if not sol.success or not np.all(np.isfinite(sol.y)):
            status, reason, stop = "stopped", f"integrator failed in [{t0:.6g}, {t1:.6g}]: {sol.message}", StopReason.INTEGRATOR_FAILED
            break
        x = sol.y[:, -1].copy()
        ev = _event_values(loop, x, options)
        # the crossing located on the interval's dense output, as simulate does in its step
        t_cut, cut_name = _first_crossing(loop, sol.sol, t0, t1, ev, options)
        t_end = t1 if t_cut is None else t_cut
        for tg in grid[sel]:
            if tg <= t_end + 1e-12:
                ts_t.append(float(tg))
                ts_x.append(sol.sol(tg))
        if t_cut is not None:
            if not ts_t or ts_t[-1] < t_cut - 1e-12:
                ts_t.append(float(t_cut))
                ts_x.append(sol.sol(t_cut))
            status, stop, reason = "stopped", StopReason(cut_name), _domain_stop_reason(cut_name, t_cut, options)
            break
        # the numerical guards, once per hold interval
        big = float(np.max(np.abs(x)))
        elapsed = time.perf_counter() - start
        signal_name = interrupt.requested()
        if big > options.max_state:
            status, stop = "stopped", StopReason.DIVERGED
            reason = f"diverged at t = {t1:.6g}: |state| = {big:.3g} exceeds the bound {options.max_state:g}"
        elif n_rhs >= options.max_rhs_evals:
            status, stop = "stopped", StopReason.RHS_BUDGET
            reason = (f"rhs-budget at t = {t1:.6g}: {n_rhs} vector-field evaluations reached "
                      f"sim.max_rhs_evals = {options.max_rhs_evals:g}")
        elif elapsed > options.max_wall_time:
            status, stop = "stopped", StopReason.WALL_TIME
            reason = f"wall-time at t = {t1:.6g}: {elapsed:.1f} s exceed sim.max_wall_time = {options.max_wall_time:g} s"
        elif _projection(elapsed, t1, n_rhs, options) is not None:
            status = "stopped"
            stop, reason = _projection(elapsed, t1, n_rhs, options)
        elif signal_name:
            status, stop = "stopped", StopReason.INTERRUPTED
            reason = f"interrupted at t = {t1:.6g} by {signal_name}; the data up to the stop is kept"
        if stop is not StopReason.COMPLETED:
            break
    wall = time.perf_counter() - start
    if not ts_t:
        ts_t, ts_x = [0.0], [np.asarray(x0, dtype=float).tolist()]
    states = np.asarray(ts_x)
    signals = loop.signals(np.asarray(ts_t), states)
    extra = [k for k in signals if k not in TIMESERIES_COLUMNS]
    frame = pd.DataFrame({k: np.asarray(signals[k], dtype=float) for k in TIMESERIES_COLUMNS + tuple(extra)})
    finite_rows = np.all(np.isfinite(frame.drop(columns=["second_gap"]).to_numpy()), axis=1)
    if not finite_rows.all():  # never a NaN written as a number: cut at the first non-finite sample
        first_bad = int(np.argmin(finite_rows))
        frame = frame.iloc[:first_bad].reset_index(drop=True)
        states = states[:first_bad]
        if status == "completed":
            status, reason, stop = "stopped", "non-finite signals", StopReason.NON_FINITE
    metrics = _metrics(loop, frame, status, reason, n_rhs)
    return SimulationResult(timeseries=frame, metrics=metrics, status=status, reason=reason, states=states, wall_time=wall,
                            stop_reason=stop)
