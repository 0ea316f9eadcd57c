"""The closed loop with a pure input delay, simulated as a delay-differential equation.

.. math::
    \\dot x(t) = f\\big(x(t),\\ c(x(t - d))\\big), \\qquad x(t) = x_0 \\ (t \\le t_0)

with :math:`c` the command at the insertion point (:class:`mmctl.actuation.ActuatedLoop`):
the preliminary feedback's force :math:`u` (Eq. (2.27), ``point="input"``: the plant receives
:math:`u(t - d)`) or the linear subsystems' input :math:`v` (Eq. (3.22), ``point="linearized"``: the
plant receives the preliminary feedback of :math:`A_{PF}(q)^{-1}(v(t - d) - b_{PF}(q, v))` at the
current state).  The
controller's state evolves with the current state.

Method of steps: SciPy's DOP853 is stepped by hand with ``max_step <= d``; each step's dense
output is kept, and the delayed command at :math:`t - d` (which then always lies in a finished
step, or before :math:`t_0`) is the command at the interpolated past state.  The initial history
is CONSTANT: the delayed command is :math:`c(x_0)` for :math:`t - d < t_0` (the loop has been at
rest at :math:`x_0` before).

Why a run ended is a :class:`mmctl.simulate.StopReason`, as for :func:`mmctl.simulate.simulate`:
the domain (det, margin, gap) is checked on every step and a crossing is LOCATED on the step's
dense output (:func:`mmctl.simulate._first_crossing`, Brent's method) and the run cut there; the
numerical guards (non-finite, diverged, step-size, rhs-budget, wall-time, interrupted) are
simulate's.  :func:`simulate_delay_result` gives the run as a :class:`mmctl.simulate.SimulationResult`
(simulate's output grid, columns and metrics).
"""

from __future__ import annotations

import bisect
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from mmctl import model, progress
from mmctl.actuation import INSERTION_POINTS, ActuatedLoop
from mmctl.errors import MmctlInputError
from mmctl.simulate import (METHODS, STEP_FLOOR_COUNT, SimOptions, SimulationResult, StopReason, _domain_stop_reason,
                            _event_values, _first_crossing, _guards, _initial_events, _output_grid, _result, _Stop,
                            section_crossing)

__all__ = ["DelaySimulation", "simulate_delay", "simulate_delay_result"]


class _NoDynamics:
    """Actuator dynamics with no state (the DDE carries the delay itself)."""

    n_states = 0
    state_names = ()

    def rate(self, z, c):
        return np.zeros(np.shape(c)[:-1] + (0,))

    def output(self, z, c):
        return np.asarray(c, dtype=float)

    def steady_state(self, c):
        return np.zeros(np.shape(c)[:-1] + (0,))


@dataclass(frozen=True)
class DelaySimulation:
    """Outcome of :func:`simulate_delay`.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Step ends (the first is :math:`t_0 = 0`; the last is :attr:`t_stop`: a located domain
        crossing replaces its step's end).
    states : ndarray, shape (T, n)
        The plain loop's state at ``t``.
    section_times : ndarray, shape (K,)
    section_states : ndarray, shape (K, n)
        Crossings of the Poincaré section (when asked for; none after :attr:`t_stop`).
    stop_reason : StopReason
        Why the run ended (``StopReason.COMPLETED``: it reached ``t_final``).
    message : str
        Its sentence with the numbers (as ``SimulationResult.reason``; "" when completed).
    n_rhs : int
        Field evaluations.
    t_stop : float
        Where the run ended [s]: ``t_final``, the located domain crossing, or the last step's end.
    dense : tuple
        ``(t_start, t_end, dense_output)`` per accepted step.
    wall_time : float
        Seconds spent integrating.
    """

    t: np.ndarray
    states: np.ndarray
    section_times: np.ndarray
    section_states: np.ndarray
    stop_reason: StopReason
    message: str
    n_rhs: int
    t_stop: float = 0.0
    dense: tuple = ()
    wall_time: float = 0.0

    def __call__(self, t) -> np.ndarray:
        """The state at time ``t`` (scalar, inside the run) from the stored dense output, shape (n,)."""
        if not self.dense:
            return np.asarray(self.states[0], dtype=float)
        starts = [s for s, _, _ in self.dense]
        i = max(0, bisect.bisect_right(starts, float(t)) - 1)
        return np.asarray(self.dense[i][2](float(t)), dtype=float)


def _check(loop, x0, delay, point) -> np.ndarray:
    if isinstance(delay, bool) or not isinstance(delay, (int, float, np.floating, np.integer)) or not (math.isfinite(delay) and delay >= 0):
        raise MmctlInputError("delay", f"must be a finite number >= 0 [s], got {delay!r}")
    if point not in INSERTION_POINTS:
        raise MmctlInputError("delay.point", f"expected one of {', '.join(INSERTION_POINTS)}, got {point!r}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (loop.n_states,) or not np.all(np.isfinite(x0)):
        raise MmctlInputError("initial", f"expected a finite state of {loop.n_states} entries, got shape {x0.shape}")
    return x0


def _parts(loop, point):
    """``(wrapped, after)``: the plain loop wrapped for its command and plant acceleration at ``point``,
    and the actuator dynamics that follow the delay (None for a plain loop)."""
    if isinstance(loop, ActuatedLoop):
        if loop.point != point:
            raise MmctlInputError("delay.point", f"the loop's actuator dynamics act at {loop.point!r}; a delay before them "
                                  f"must be at the same point, got {point!r}")
        return ActuatedLoop(loop.loop, _NoDynamics(), point), loop.dynamics
    return ActuatedLoop(loop, _NoDynamics(), point), None


def _run(loop, x0, d: float, point: str, options: SimOptions, *, section=None, direction: float = 1.0,
         section_check=None) -> DelaySimulation:
    """The method of steps (see the module) with ``options``' integrator, tolerances, domain thresholds and guards.

    ``loop`` may be an :class:`~mmctl.actuation.ActuatedLoop` (e.g. a rate limiter): its actuator
    dynamics then FOLLOW the delay, :math:`\\dot z = g(z, c(x(t - d)))`, :math:`a = h(z, c(x(t - d)))`
    (the delayed command drives the actuator), and its state carries :math:`z`.
    """
    wrapped, after = _parts(loop, point)
    nb = wrapped.loop.n_states
    c0 = wrapped.command(x0[:nb])
    starts: list = []
    dense: list = []
    n_rhs = [0]

    def delayed_command(t):
        td = t - d
        if td <= 0.0 or not dense:
            return c0
        i = bisect.bisect_right(starts, td) - 1
        return wrapped.command(np.asarray(dense[max(i, 0)][2](td), dtype=float)[:nb])

    def rhs(t, x):
        n_rhs[0] += 1
        xb, z = x[:nb], x[nb:]
        q, v, w = xb[:5], xb[5:9], xb[9:]
        try:
            c = wrapped.command(xb) if d == 0.0 else delayed_command(t)
            if after is None:
                a, zdot = c, ()
            else:
                a, zdot = after.output(z, c), after.rate(z, c)
            vdot = wrapped.plant_acceleration(xb, a)
        except np.linalg.LinAlgError as exc:
            raise _Stop(StopReason.NON_FINITE, f"non-finite: linear solve failed at t = {t:.6g} ({exc})") from None
        thh, vb = float(q[4]), float(v[2])
        qdot = [v[0], v[1], math.cos(thh) * vb, math.sin(thh) * vb, v[3]]
        wdot = wrapped.loop.controller.timing._exosystem_rate_single(w.tolist())
        dx = np.concatenate([qdot, vdot, wdot, zdot])
        if not np.all(np.isfinite(dx)):
            raise _Stop(StopReason.NON_FINITE, f"non-finite: the vector field is not finite at t = {t:.6g}")
        return dx

    n = loop.n_states
    ts, xs = [0.0], [x0.copy()]
    sec_t, sec_x = [], []
    stop, message = StopReason.COMPLETED, ""
    start = time.perf_counter()
    ev_prev = _event_values(loop, x0, options)
    det_prev = loop._domain_single(x0)[0]
    bad = [name for name, value in ev_prev.items() if not value > 0]
    if bad:  # outside the domain at the start: nothing to integrate
        return DelaySimulation(t=np.asarray(ts), states=np.asarray(xs).reshape(-1, n), section_times=np.zeros(0),
                               section_states=np.zeros((0, n)), stop_reason=StopReason(bad[0]),
                               message=_domain_stop_reason(bad[0], 0.0, options), n_rhs=0, t_stop=0.0)
    s_prev = float(np.asarray(section(x0[None]))[0]) if section is not None else None
    step_cap = min(options.max_step, d) if d > 0 else options.max_step
    floor = options.step_floor
    short_steps = 0
    listening = progress.active()
    solver = METHODS[options.method](rhs, 0.0, x0, options.t_final, rtol=options.rtol, atol=options.atol, max_step=step_cap)
    while solver.status == "running":
        t_old = solver.t
        try:
            msg = solver.step()
        except _Stop as exc:
            stop, message = exc.args
            break
        except (ValueError, MmctlInputError) as exc:
            stop, message = StopReason.INTEGRATOR_FAILED, f"integrator failed: the step from t = {t_old:.6g} failed: {exc}"
            break
        if solver.status == "failed":
            stop, message = StopReason.INTEGRATOR_FAILED, f"integrator failed at t = {solver.t:.6g}: {msg}"
            break
        t_new = solver.t
        short_steps = short_steps + 1 if (t_new - t_old) < floor and solver.status == "running" else 0
        sol = solver.dense_output()
        starts.append(t_old)
        dense.append((t_old, t_new, sol))
        x = solver.y.copy()
        t_cut, cut_name = None, None
        if np.all(np.isfinite(x)):
            ev_new = _event_values(loop, x, options)
            det_new = loop._domain_single(x)[0]  # signed: the plant may cross the singular set within one step
            t_cut, cut_name = _first_crossing(loop, sol, t_old, t_new, ev_new, options, ev_start=ev_prev,
                                              det_signs=(det_prev, det_new))
        t_end = t_new if t_cut is None else t_cut
        x_end = x if t_cut is None else np.asarray(sol(t_cut), dtype=float)
        if listening:
            progress.report("simulate (delay)", t_end, options.t_final, "s")
        if section is not None and np.all(np.isfinite(x_end)):
            s_new = float(np.asarray(section(x_end[None]))[0])
            tc = section_crossing(lambda tt: float(np.asarray(section(np.asarray(sol(tt))[None]))[0]), t_old, t_end,
                                  s_prev, s_new, direction)
            if tc is not None:
                xc = np.asarray(sol(tc), dtype=float)
                if section_check is None or section_check(xc):
                    sec_t.append(tc)
                    sec_x.append(xc)
            s_prev = s_new
        ts.append(t_end)
        xs.append(x_end)
        if t_cut is not None:
            stop, message = StopReason(cut_name), _domain_stop_reason(cut_name, t_cut, options)
            break
        if not np.all(np.isfinite(x)):
            stop, message = StopReason.NON_FINITE, f"non-finite: the state is not finite at t = {t_new:.6g}"
            break
        if short_steps >= STEP_FLOOR_COUNT:
            stop = StopReason.STEP_SIZE
            message = (f"step-size at t = {t_new:.6g}: {STEP_FLOOR_COUNT} steps in a row shorter than the floor "
                       f"{floor:g} s (last {t_new - t_old:.3g} s; stiff or near-singular dynamics)")
            break
        stopped = _guards(t_new, x, n_rhs[0], start, options)
        if stopped is not None:
            stop, message = stopped
            break
        ev_prev, det_prev = ev_new, det_new
    return DelaySimulation(t=np.asarray(ts), states=np.asarray(xs).reshape(-1, n), section_times=np.asarray(sec_t),
                           section_states=np.asarray(sec_x).reshape(-1, n), stop_reason=stop, message=message,
                           n_rhs=n_rhs[0], t_stop=float(ts[-1]), dense=tuple(dense), wall_time=time.perf_counter() - start)


def simulate_delay(loop, x0, delay: float, *, point: str = "input", t_final: float, section=None, direction: float = 1.0,
                   section_check=None, rtol: float = 1e-10, atol: float = 1e-10, max_step: float = math.inf,
                   det_min: float = 1e-3, margin_min: float = 1e-3, gap_min: float = 1e-6, diverge: float = 1e8,
                   max_rhs: int = 5_000_000) -> DelaySimulation:
    """Simulate the loop with a pure delay ``delay`` at ``point`` (method of steps, constant initial history).

    Parameters
    ----------
    loop : ClosedLoop
        A PF1/PF2 loop (known path).
    x0 : array_like, shape (n,)
        The plain loop's state at :math:`t_0 = 0` (also the history: constant).
    delay : float
        :math:`d` [s], >= 0 (0: the plain loop).
    point : {"input", "linearized"}
    t_final : float
    section : callable, optional
        Batched ``s(x) -> (...)`` on the plain state; its zeros crossed in ``direction`` are
        located (:func:`mmctl.simulate.section_crossing` on the step's dense output) and returned.
    section_check : callable, optional
        ``section_check(x) -> bool``: keep a crossing only when true (e.g. :math:`\\lambda^*` near the section's).
    rtol, atol, max_step : float
        DOP853's tolerances; the step is also at most ``delay``.
    det_min, margin_min, gap_min : float
        The domain's thresholds (:class:`~mmctl.simulate.SimOptions`): a crossing is located and the run cut there.
    diverge : float
        The run stops as ``StopReason.DIVERGED`` when :math:`\\max|x|` exceeds it.
    max_rhs : int
        The run stops as ``StopReason.RHS_BUDGET`` after this many field evaluations.

    Returns
    -------
    DelaySimulation
        No wall-clock bound (the largest float): callers bound the work by ``max_rhs``.

    Raises
    ------
    MmctlInputError
        ``delay`` negative or not finite, ``point`` unknown, ``x0`` of the wrong shape or not finite,
        ``t_final`` not positive and finite.
    """
    x0 = _check(loop, x0, delay, point)
    if not (isinstance(t_final, (int, float)) and t_final > 0 and math.isfinite(t_final)):
        raise MmctlInputError("t_final", f"must be positive and finite, got {t_final!r}")
    options = SimOptions(t_final=float(t_final), method="DOP853", rtol=rtol, atol=atol, max_step=max_step,
                         dt_output=float(t_final), det_min=det_min, margin_min=margin_min, gap_min=gap_min,
                         max_state=diverge, max_rhs_evals=max_rhs, max_wall_time=sys.float_info.max)
    return _run(loop, x0, float(delay), point, options, section=section, direction=direction, section_check=section_check)


def _applied_force(wrapped: ActuatedLoop, x, applied) -> np.ndarray:
    """The generalized force the plant receives at plain states ``x`` (T, n) for the delayed command ``applied`` (T, 4)
    (as :meth:`mmctl.actuation.ActuatedLoop.applied_force`: the preliminary feedback (2.27) of the applied
    :math:`\\tau_a` at ``"linearized"``, then the static actuator)."""
    loop = wrapped.loop
    a = np.asarray(applied, dtype=float)
    if wrapped.point == "linearized":
        a = model.preliminary_feedback(x[..., :5], x[..., 5:9], wrapped.applied_tau(x, a), loop.controller.params)
    if not loop.actuator.static_identity:
        a = loop.actuator.apply(a)
    return a


class _DelayedSignals:
    """The plain loop with ``u1..u4`` replaced by the force the plant receives (the delayed command)."""

    def __init__(self, loop, applied):
        self._loop = loop
        self._applied = applied

    def __getattr__(self, name):
        return getattr(self._loop, name)

    def signals(self, t, x):
        out = self._loop.signals(t, x)
        for i in range(4):
            out[f"u{i + 1}"] = self._applied[..., i]
        return out


def simulate_delay_result(loop, x0, delay: float, options: SimOptions | None = None, point: str = "input") -> SimulationResult:
    """The delay-differential run (:func:`simulate_delay`) as a :class:`~mmctl.simulate.SimulationResult`.

    What :func:`mmctl.simulate.simulate` returns for the plain loop, with the pure input delay
    ``delay`` at ``point``: the output grid of ``options`` (interpolated on each step's dense
    output), the same columns (:data:`~mmctl.simulate.TIMESERIES_COLUMNS` and the controller's),
    the same metrics, the stop reason as a :class:`~mmctl.simulate.StopReason` (a domain crossing
    located, the run cut there, its sample kept as the last row; ``metrics["t_end"]`` the stop).
    ``u1..u4`` are the force the plant RECEIVES, :math:`c(x(t - d))` (saturated) at ``"input"``
    (as :meth:`mmctl.actuation.ActuatedLoop.signals`); ``tau1..tau4`` the controller's command at
    the current state.  The integrator is ``options.method`` with the step at most ``delay``.

    Parameters
    ----------
    loop : ClosedLoop
        A PF1/PF2 loop (known path).
    x0 : array_like, shape (n,)
        The state at :math:`t_0 = 0` and the constant history.
    delay : float
        :math:`d` [s], >= 0.
    options : SimOptions, optional
        Horizon, integrator, output grid, domain thresholds and budgets.
    point : {"input", "linearized"}

    Returns
    -------
    SimulationResult

    Raises
    ------
    MmctlInputError
        As :func:`simulate_delay`; ``initial`` when ``x0`` lies outside the controller's domain
        (as :func:`mmctl.simulate.simulate`); ``controller.kind`` for an adaptive loop (the
        delay-differential field is the known-path PF1/PF2 one, as :class:`~mmctl.actuation.ActuatedLoop`'s).
    """
    options = options or SimOptions()
    x0 = _check(loop, x0, delay, point)
    _initial_events(loop, x0, options)
    d = float(delay)
    run = _run(loop, x0, d, point, options)
    grid = _output_grid(options)
    keep = grid[grid <= run.t_stop + 1e-12]
    samples_t = list(keep)
    if run.stop_reason in (StopReason.DET, StopReason.MARGIN, StopReason.GAP) and samples_t[-1] < run.t_stop - 1e-12:
        samples_t.append(run.t_stop)  # the located crossing, as simulate keeps it
    samples_t = np.asarray(samples_t, dtype=float)
    states = np.asarray([x0 if tt == 0.0 else run(tt) for tt in samples_t]).reshape(-1, loop.n_states)
    wrapped, after = _parts(loop, point)
    nb = wrapped.loop.n_states
    c0 = wrapped.command(x0[:nb])
    commands = np.asarray([c0 if (tt - d <= 0.0 and d > 0.0) else wrapped.command((x if d == 0.0 else run(tt - d))[:nb])
                           for tt, x in zip(samples_t, states)]).reshape(-1, 4)
    if after is not None:  # the actuator that follows the delay delivers h(z, c(t - d))
        commands = np.asarray(after.output(states[:, nb:], commands))
    applied = _applied_force(wrapped, states[:, :nb], commands)
    status = "completed" if run.stop_reason.completed else "stopped"
    return _result(_DelayedSignals(loop, applied), samples_t, states, status, run.message, run.n_rhs, run.wall_time,
                   run.stop_reason)
