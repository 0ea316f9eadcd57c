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
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import DOP853
from scipy.optimize import brentq

from mmctl.actuation import INSERTION_POINTS, ActuatedLoop
from mmctl.errors import MmctlInputError

__all__ = ["DelaySimulation", "simulate_delay"]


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
        Step ends (the first is :math:`t_0 = 0`).
    states : ndarray, shape (T, n)
        The plain loop's state at ``t``.
    section_times : ndarray, shape (K,)
    section_states : ndarray, shape (K, n)
        Crossings of the Poincaré section (when asked for).
    status : str
        ``"completed"``, ``"domain"`` (left the controller's domain), ``"diverged"``, ``"rhs-budget"`` or ``"failed"``.
    message : str
    n_rhs : int
    """

    t: np.ndarray
    states: np.ndarray
    section_times: np.ndarray
    section_states: np.ndarray
    status: str
    message: str
    n_rhs: int
    dense: tuple = ()

    def __call__(self, t) -> np.ndarray:
        """The state at time ``t`` (scalar, inside the run) from the stored dense output, shape (n,)."""
        starts = [s for s, _, _ in self.dense]
        i = max(0, bisect.bisect_right(starts, float(t)) - 1)
        return np.asarray(self.dense[i][2](float(t)), dtype=float)


def simulate_delay(loop, x0, delay: float, *, point: str = "input", t_final: float, section=None, direction: float = 1.0,
                   section_check=None, rtol: float = 1e-10, atol: float = 1e-10, max_step: float = math.inf,
                   det_min: float = 1e-3, margin_min: float = 1e-3, diverge: float = 1e8,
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
        located (Brent on the dense output) and returned.
    section_check : callable, optional
        ``section_check(x) -> bool``: keep a crossing only when true (e.g. :math:`\\lambda^*` near the section's).
    rtol, atol, max_step : float
        DOP853's tolerances; the step is also at most ``delay``.
    det_min, margin_min : float
        The domain's thresholds (the run stops when it leaves it).
    diverge : float
        The run stops when :math:`\\max|x|` exceeds it (status ``"diverged"``).
    max_rhs : int
        The run stops after this many field evaluations (status ``"rhs-budget"``).

    Returns
    -------
    DelaySimulation

    Raises
    ------
    MmctlInputError
        ``delay`` negative or not finite, ``point`` unknown, ``x0`` of the wrong shape or not finite.
    """
    if isinstance(delay, bool) or not isinstance(delay, (int, float, np.floating, np.integer)) or not (math.isfinite(delay) and delay >= 0):
        raise MmctlInputError("delay", f"must be a finite number >= 0 [s], got {delay!r}")
    if point not in INSERTION_POINTS:
        raise MmctlInputError("delay.point", f"expected one of {', '.join(INSERTION_POINTS)}, got {point!r}")
    if not (isinstance(t_final, (int, float)) and t_final > 0 and math.isfinite(t_final)):
        raise MmctlInputError("t_final", f"must be positive and finite, got {t_final!r}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (loop.n_states,) or not np.all(np.isfinite(x0)):
        raise MmctlInputError("initial", f"expected a finite state of {loop.n_states} entries, got shape {x0.shape}")
    d = float(delay)
    wrapped = ActuatedLoop(loop, _NoDynamics(), point)  # command and plant acceleration at the insertion point
    c0 = wrapped.command(x0)
    starts: list = []
    dense: list = []
    n_rhs = [0]

    def delayed_command(t):
        td = t - d
        if td <= 0.0 or not dense:
            return c0
        i = bisect.bisect_right(starts, td) - 1
        return wrapped.command(np.asarray(dense[max(i, 0)][2](td), dtype=float))

    def rhs(t, x):
        n_rhs[0] += 1
        q, v, w = x[:5], x[5:9], x[9:]
        a = wrapped.command(x) if d == 0.0 else delayed_command(t)
        vdot = wrapped.plant_acceleration(x, a)
        thh, vb = float(q[4]), float(v[2])
        qdot = [v[0], v[1], math.cos(thh) * vb, math.sin(thh) * vb, v[3]]
        wdot = loop.controller.timing._exosystem_rate_single(w.tolist())
        return np.concatenate([qdot, vdot, wdot])

    step_cap = min(max_step, d) if d > 0 else max_step
    solver = DOP853(rhs, 0.0, x0, float(t_final), rtol=rtol, atol=atol, max_step=step_cap)
    ts, xs = [0.0], [x0.copy()]
    sec_t, sec_x = [], []
    status, message = "completed", f"reached t = {t_final:g} s"
    s_prev = float(np.asarray(section(x0[None]))[0]) if section is not None else None
    while solver.status == "running":
        t_old = solver.t
        try:
            msg = solver.step()
        except (np.linalg.LinAlgError, ValueError, MmctlInputError) as exc:
            status, message = "failed", f"the step from t = {t_old:.6g} failed: {exc}"
            break
        if solver.status == "failed":
            status, message = "failed", f"DOP853 failed at t = {solver.t:.6g}: {msg}"
            break
        sol = solver.dense_output()
        starts.append(t_old)
        dense.append((t_old, solver.t, sol))
        x = solver.y.copy()
        ts.append(solver.t)
        xs.append(x)
        if n_rhs[0] > max_rhs:
            status, message = "rhs-budget", f"{n_rhs[0]} field evaluations by t = {solver.t:.6g} s (max_rhs = {max_rhs})"
            break
        if not np.all(np.isfinite(x)) or float(np.max(np.abs(x))) > diverge:
            status, message = "diverged", f"|x| > {diverge:g} (or non-finite) at t = {solver.t:.6g}"
            break
        det, margin, _ = loop._domain_single(x)
        if abs(det) <= det_min or margin <= margin_min:
            status = "domain"
            message = (f"left the controller's domain at t = {solver.t:.6g} s ("
                       + ("decoupling determinant" if abs(det) <= det_min else "distance margin") + ")")
            break
        if section is not None:
            s_new = float(np.asarray(section(x[None]))[0])
            if s_prev is not None and (s_prev < 0.0 <= s_new if direction > 0 else s_prev > 0.0 >= s_new) and s_new != s_prev:
                g = lambda tt: float(np.asarray(section(np.asarray(sol(tt))[None]))[0])  # noqa: E731
                try:
                    tc = brentq(g, t_old, solver.t, xtol=1e-13, rtol=4 * np.finfo(float).eps)
                except ValueError:
                    tc = None
                if tc is not None:
                    xc = np.asarray(sol(tc), dtype=float)
                    if section_check is None or section_check(xc):
                        sec_t.append(tc)
                        sec_x.append(xc)
            s_prev = s_new
    n = loop.n_states
    return DelaySimulation(t=np.asarray(ts), states=np.asarray(xs).reshape(-1, n), section_times=np.asarray(sec_t),
                           section_states=np.asarray(sec_x).reshape(-1, n), status=status, message=message, n_rhs=n_rhs[0],
                           dense=tuple(dense))
