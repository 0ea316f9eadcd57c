"""Compiled single runs and ensembles of closed-loop runs (issue 10).

* :func:`integrate_compiled`: one run of a :class:`~mmctl.closedloop.ClosedLoop` by the
  compiled DOP853 with domain events; returns the samples on the output grid (what
  :func:`mmctl.simulate.simulate` turns into its timeseries and metrics).
* :func:`simulate_ensemble`: N runs (members) with the same structure and their own
  parameters and initial states, integrated in one compiled call per structure; each member
  has its own adaptive step, its own stop event and reason and its own output grid.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from mmctl.engine import kernels as K
from mmctl.engine.compile import CompiledLoop, compile_loop
from mmctl.errors import MmctlInputError
from mmctl.simulate import METRIC_COLUMNS, SimOptions, StopReason

__all__ = ["CompiledRun", "EnsembleResult", "integrate_compiled", "simulate_ensemble", "output_grid", "STOP_NAMES", "STOP_REASONS"]

#: The :class:`~mmctl.simulate.StopReason` of each stop code of the kernels (``kernels.STOP_*``);
#: ``STOP_INITIAL`` (the initial state outside the domain, not integrated) has none.
STOP_REASONS = {
    K.STOP_COMPLETED: StopReason.COMPLETED,
    K.STOP_DET: StopReason.DET,
    K.STOP_MARGIN: StopReason.MARGIN,
    K.STOP_GAP: StopReason.GAP,
    K.STOP_NONFINITE_RHS: StopReason.NON_FINITE,
    K.STOP_NONFINITE_STATE: StopReason.NON_FINITE,
    K.STOP_FAILED: StopReason.INTEGRATOR_FAILED,
    K.STOP_INITIAL: None,
    K.STOP_DIVERGED: StopReason.DIVERGED,
    K.STOP_RHS_BUDGET: StopReason.RHS_BUDGET,
    K.STOP_STEP_SIZE: StopReason.STEP_SIZE,
}

#: Short name of each stop code: the StopReason's value, or ``"initial"``.
STOP_NAMES = {code: (reason.value if reason is not None else "initial") for code, reason in STOP_REASONS.items()}

_EVENT_REASONS = {name: StopReason(name).message for name in ("det", "margin", "gap")}

_N_ACC = 17


def output_grid(options: SimOptions) -> np.ndarray:
    """The output times of a run, as :func:`mmctl.simulate.simulate` builds them (its ``_output_grid``)."""
    from mmctl.simulate import _output_grid

    return _output_grid(options)


def _thresholds(options: SimOptions) -> np.ndarray:
    """The kernels' ``thr``: the domain thresholds, then the numerical guards (issue 13)."""
    return np.array([options.det_min, options.margin_min, options.gap_min, options.max_state,
                     float(options.max_rhs_evals), options.step_floor], dtype=float)


def reason_text(code: int, t_stop: float, t_fail: float, options: SimOptions) -> str:
    """The stop reason of :func:`mmctl.simulate.simulate` for a kernel stop code ("" when completed)."""
    thr = {"det": options.det_min, "margin": options.margin_min, "gap": options.gap_min}
    if code == K.STOP_COMPLETED:
        return ""
    if code in (K.STOP_DET, K.STOP_MARGIN, K.STOP_GAP):
        name = STOP_NAMES[code]
        return f"{name} at t = {t_stop:.6g}: " + _EVENT_REASONS[name].format(thr=thr[name])
    if code == K.STOP_NONFINITE_RHS:
        return f"non-finite: the vector field is not finite at t = {t_fail:.6g}"
    if code == K.STOP_NONFINITE_STATE:
        return f"non-finite: the state is not finite at t = {t_stop:.6g}"
    if code == K.STOP_FAILED:
        return f"integrator failed at t = {t_stop:.6g}: Required step size is less than spacing between numbers."
    if code == K.STOP_DIVERGED:
        return f"diverged at t = {t_stop:.6g}: |state| = {t_fail:.3g} exceeds the bound {options.max_state:g}"
    if code == K.STOP_RHS_BUDGET:
        return (f"rhs-budget at t = {t_stop:.6g}: {int(t_fail)} vector-field evaluations reached "
                f"sim.max_rhs_evals = {options.max_rhs_evals:g}")
    if code == K.STOP_STEP_SIZE:
        return (f"step-size at t = {t_stop:.6g}: {K.STEP_FLOOR_COUNT} steps in a row shorter than the floor "
                f"{options.step_floor:g} s (last {t_fail:.3g} s; stiff or near-singular dynamics)")
    return _initial_reason(int(t_fail), options)


def _initial_reason(event_index: int, options: SimOptions) -> str:
    name = ("det", "margin", "gap")[int(event_index)]
    thr = {"det": options.det_min, "margin": options.margin_min, "gap": options.gap_min}[name]
    return "the initial state is outside the controller's domain: " + _EVENT_REASONS[name].format(thr=thr)


def _check_options(options: SimOptions):
    if options.method != "DOP853":
        raise MmctlInputError("sim.method", f"the compiled engine integrates with DOP853 only, got {options.method!r}")


@dataclass(frozen=True)
class CompiledRun:
    """Samples of one compiled run on its output grid.

    Attributes
    ----------
    t : ndarray, shape (T,)
    states : ndarray, shape (T, n)
    code : int
        ``mmctl.engine.kernels.STOP_*``.
    stop_reason : StopReason
    status : str
        ``"completed"`` or ``"stopped"``.
    reason : str
        The stop reason (as :func:`mmctl.simulate.simulate` words it; "" when completed).
    n_rhs : int
    wall_time : float
    held : list of (float, float) or None
        The held sensor samples :math:`(s, \\dot s)` taken at :math:`t_k = k h`, k = 0, 1, ... (a
        sampled-data loop, ``sensor.hold > 0``; what :class:`mmctl.sensors.SampleTable` holds), else None.
    """

    t: np.ndarray
    states: np.ndarray
    code: int
    stop_reason: StopReason
    status: str
    reason: str
    n_rhs: int
    wall_time: float
    held: list | None = None


def integrate_compiled(loop, x0, *, options: SimOptions | None = None, compiled: CompiledLoop | None = None) -> CompiledRun:
    """Integrate ``loop`` from ``x0`` with the compiled DOP853 and domain events.

    Parameters
    ----------
    loop : ClosedLoop
    x0 : array_like, shape (n,)
    options : SimOptions, optional
        ``method`` must be ``"DOP853"``.
    compiled : CompiledLoop, optional
        ``compile_loop(loop)`` when already at hand.

    Returns
    -------
    CompiledRun

    Raises
    ------
    MmctlInputError
        ``initial`` when ``x0`` has the wrong shape, is not finite or lies outside the domain;
        ``controller.kind`` for loops without a compiled kernel.
    """
    options = options or SimOptions()
    _check_options(options)
    compiled = compiled or compile_loop(loop, horizon=options.t_final)
    x0 = np.ascontiguousarray(x0, dtype=float)
    if x0.shape != (compiled.n_states,):
        raise MmctlInputError("initial", f"expected a state of {compiled.n_states} entries, got shape {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise MmctlInputError("initial", "initial state must be finite")
    grid = output_grid(options)
    out_t = np.empty((1, grid.size + 1))
    out_x = np.empty((1, grid.size + 1, x0.size))
    acc = np.zeros((1, _N_ACC))
    res = np.zeros((1, 5))
    n_held = _n_hold_intervals(loop, options)
    held = np.full((1, n_held, 2), np.nan)
    start = time.perf_counter()
    # the ensemble kernel with one member: one compiled entry point for single runs and ensembles
    K.integrate_ensemble(
        x0[None, :], compiled.flags, compiled.params[None, :], float(options.t_final), float(options.rtol),
        float(options.atol), float(options.max_step), grid, _thresholds(options), True, out_t, out_x, acc, res, held,
    )
    wall = time.perf_counter() - start
    code, n_out, t_stop, n_rhs, t_fail = int(res[0, 0]), int(res[0, 1]), res[0, 2], int(res[0, 3]), res[0, 4]
    if code == K.STOP_INITIAL:
        raise MmctlInputError("initial", _initial_reason(int(t_fail), options))
    out_t, out_x = out_t[0], out_x[0]
    status = "completed" if code == K.STOP_COMPLETED else "stopped"
    samples = held[0][np.all(np.isfinite(held[0]), axis=1)]
    return CompiledRun(
        t=out_t[:n_out].copy(), states=out_x[:n_out].copy(), code=int(code), stop_reason=STOP_REASONS[code], status=status,
        reason=reason_text(code, t_stop, t_fail, options), n_rhs=int(n_rhs), wall_time=wall,
        held=[(float(a), float(b)) for a, b in samples] if n_held else None,
    )


def _n_hold_intervals(loop, options: SimOptions) -> int:
    """Hold intervals of a sampled-data run (``sensor.hold > 0``) up to ``t_final``; 0 without a hold."""
    sensor = getattr(loop, "sensor", None)
    if sensor is None or not sensor.hold > 0:
        return 0
    return int(math.ceil(options.t_final / sensor.hold - 1e-9))


@dataclass(frozen=True)
class EnsembleResult:
    """Outcome of :func:`simulate_ensemble` for N members.

    Attributes
    ----------
    final_states : ndarray, shape (N, n)
        State at each member's last output sample (its ``t_end``).
    codes : ndarray of int, shape (N,)
        ``mmctl.engine.kernels.STOP_*`` (7: initial state outside the domain, not integrated).
    stop : tuple of str, shape (N,)
        Short names: the :class:`~mmctl.simulate.StopReason` values (``completed``, ``det``,
        ``margin``, ``gap``, ``non-finite``, ``integrator-failed``) or ``initial``.
    stop_reasons : tuple of (StopReason or None), shape (N,)
        The same as values (None: the initial state was outside the domain).
    metrics : pandas.DataFrame
        One row per member, columns :data:`mmctl.simulate.METRIC_COLUMNS` (``e_pf`` by the
        trapezoid rule on the member's output grid, as :func:`mmctl.simulate.simulate`).
    t : ndarray, shape (N, T + 1) or None
        Output times (NaN past each member's ``n_out``), with ``keep_states=True``.
    states : ndarray, shape (N, T + 1, n) or None
        Output samples (NaN past ``n_out``), with ``keep_states=True``.
    n_out : ndarray of int, shape (N,)
        Number of output samples of each member.
    wall_time : float
        Seconds in the compiled calls.
    held : tuple of (list of (float, float) or None), shape (N,), or None
        With ``keep_states=True``: each sampled-data member's held sensor samples (as
        :attr:`CompiledRun.held`; None for the others).
    """

    final_states: np.ndarray
    codes: np.ndarray
    stop: tuple
    stop_reasons: tuple
    metrics: pd.DataFrame
    t: np.ndarray | None
    states: np.ndarray | None
    n_out: np.ndarray
    wall_time: float
    held: tuple | None = None

    @property
    def completed(self) -> np.ndarray:
        """Boolean mask (N,) of the members that reached ``t_final``."""
        return self.codes == K.STOP_COMPLETED


def simulate_ensemble(loops, x0s, *, options: SimOptions | None = None, keep_states: bool = False) -> EnsembleResult:
    """Integrate N closed-loop runs in compiled calls, each with its own step, events and grid.

    Parameters
    ----------
    loops : ClosedLoop or sequence of N ClosedLoop
        One loop shared by all members, or one per member (e.g. built with
        ``dataclasses.replace`` of a base loop: other plant masses, gains, path size, timing
        law).  Members are grouped by structure (path kind, output, variant, level, timing
        kind, matched, sizes); each group is one compiled call.
    x0s : array_like, shape (N, n)
        Initial states (:meth:`ClosedLoop.initial_state`).
    options : SimOptions, optional
        Shared by all members; ``method`` must be ``"DOP853"``.
    keep_states : bool
        Also return every member's samples on the output grid (memory N x T x n).

    Returns
    -------
    EnsembleResult

    Raises
    ------
    MmctlInputError
        ``x0s`` of the wrong shape or not finite; the field without a compiled kernel when a
        loop has none.

    Notes
    -----
    A member whose initial state is outside the controller's domain is not integrated
    (``stop == "initial"``, NaN metrics); a member that leaves the domain stops with its
    reason and keeps its samples and metrics up to the cut; the others go on.  A member whose
    sensor has a sample-and-hold (``sensor.hold > 0``) is integrated as
    :func:`mmctl.simulate.simulate_sampled` defines it (hold interval by hold interval, the sample
    of the TRUE end effector plus its seeded noise held in the kernel's state).
    """
    options = options or SimOptions()
    _check_options(options)
    X0 = np.ascontiguousarray(x0s, dtype=float)
    if X0.ndim != 2:
        raise MmctlInputError("x0s", f"expected shape (N, n), got {X0.shape}")
    N = X0.shape[0]
    if isinstance(loops, (list, tuple)):
        if len(loops) != N:
            raise MmctlInputError("loops", f"expected {N} loops (one per row of x0s), got {len(loops)}")
        compiled = []
        cache = {}
        for lp in loops:
            key = id(lp)
            if key not in cache:
                cache[key] = compile_loop(lp, horizon=options.t_final)
            compiled.append(cache[key])
    else:
        c = compile_loop(loops, horizon=options.t_final)
        compiled = [c] * N
    n = compiled[0].n_states if N else 0
    if X0.shape[1:] != (n,) or any(c.n_states != n for c in compiled):
        raise MmctlInputError("x0s", f"expected shape (N, {n}) matching the loops' states, got {X0.shape}")
    if not np.all(np.isfinite(X0)):
        raise MmctlInputError("x0s", "initial states must be finite")
    grid = output_grid(options)
    T = grid.size + 1
    thr = _thresholds(options)
    codes = np.full(N, K.STOP_INITIAL, dtype=np.int64)
    acc = np.full((N, _N_ACC), np.nan)
    res = np.zeros((N, 5))
    final = np.full((N, n), np.nan)
    out_t_all = np.full((N, T), np.nan) if keep_states else None
    out_x_all = np.full((N, T, n), np.nan) if keep_states else None
    loops_of = list(loops) if isinstance(loops, (list, tuple)) else [loops] * N
    held_all = [None] * N
    groups: dict = {}
    for i, c in enumerate(compiled):
        groups.setdefault(c.structure, []).append(i)
    wall = 0.0
    for idx in groups.values():
        sel = np.asarray(idx)
        flags = compiled[idx[0]].flags
        Pg = np.ascontiguousarray(np.stack([compiled[i].params for i in idx]))
        Xg = np.ascontiguousarray(X0[sel])
        if keep_states:
            ot = np.empty((sel.size, T))
            ox = np.empty((sel.size, T, n))
        else:
            ot = np.empty((sel.size, 1))
            ox = np.empty((sel.size, 1, n))
        ag = np.zeros((sel.size, _N_ACC))
        rg = np.zeros((sel.size, 5))
        # the held samples are kept with the states (the metrics are the kernel's)
        n_held = max(_n_hold_intervals(loops_of[i], options) for i in idx) if keep_states else 0
        held = np.full((sel.size, n_held, 2), np.nan)
        start = time.perf_counter()
        K.integrate_ensemble(Xg, flags, Pg, float(options.t_final), float(options.rtol), float(options.atol),
                             float(options.max_step), grid, thr, keep_states, ot, ox, ag, rg, held)
        wall += time.perf_counter() - start
        codes[sel] = rg[:, 0].astype(np.int64)
        acc[sel] = ag
        res[sel] = rg
        started = rg[:, 0] != K.STOP_INITIAL
        if keep_states:
            for k, i in enumerate(sel):
                m = int(rg[k, 1])
                if m:
                    out_t_all[i, :m] = ot[k, :m]
                    out_x_all[i, :m] = ox[k, :m]
                    final[i] = ox[k, m - 1]
                if n_held and _n_hold_intervals(loops_of[i], options):
                    taken = held[k][np.all(np.isfinite(held[k]), axis=1)]
                    held_all[i] = [(float(a), float(b)) for a, b in taken]
        else:
            final[sel[started]] = ox[started, 0, :]  # the kernel keeps the last sample there
    rows = []
    for i in range(N):
        code = int(codes[i])
        a = acc[i]
        status = "completed" if code == K.STOP_COMPLETED else "stopped"
        reason = reason_text(code, res[i, 2], res[i, 4], options)
        rows.append({
            "e_pf": a[0], "final_dist": a[1], "max_abs_u": a[2],
            "max_abs_u1": a[3], "max_abs_u2": a[4], "max_abs_u3": a[5], "max_abs_u4": a[6],
            "winding": a[7], "laps": a[8], "min_abs_det": a[9], "final_tracking_error": a[10],
            "t_end": a[11], "n_rhs": int(res[i, 3]), "status": status, "reason": reason,
        })
    metrics = pd.DataFrame(rows, columns=list(METRIC_COLUMNS))
    return EnsembleResult(
        final_states=final, codes=codes, stop=tuple(STOP_NAMES[int(c)] for c in codes),
        stop_reasons=tuple(STOP_REASONS[int(c)] for c in codes), metrics=metrics,
        t=out_t_all, states=out_x_all, n_out=res[:, 1].astype(np.int64), wall_time=wall,
        held=tuple(held_all) if keep_states else None,
    )
