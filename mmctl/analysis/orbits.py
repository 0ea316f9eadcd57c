"""Periodic orbits of the closed loop, their Floquet exponents and what the modes are.

A closed loop with velocity tracking settles onto a periodic motion: the end effector
goes round the curve at the commanded rate and the base follows with some heading
pattern.  :func:`analyze_orbit` finds it and linearizes about it:

1. integrate through the transient (:func:`mmctl.simulate.simulate`, which stops with a
   reason when the run leaves the controller's domain);
2. record Poincaré returns to the section :math:`\\lambda^* = \\lambda_{sec}`;
3. solve the periodic boundary-value problem by shooting (:func:`shoot_periodic_orbit`:
   Newton on :math:`x(T; x_0) - x_0 - 2\\pi k = 0`, :math:`s(x_0) = 0`, period unknown,
   angles closed modulo whole turns) to ``tol`` (1e-9);
4. Floquet analysis (:func:`mmctl.analysis.floquet.floquet_analysis`) with the
   self-checks, and attribution of each exponent to the designed poles of the
   :math:`\\xi`, tangential and :math:`\\zeta` subsystems (3.22)/(3.23); what remains is the
   internal (zero-)dynamics mode (3.18a), reported with its eigenvector and a plain-words
   reading of what moves.

Where no periodic orbit exists, the result says so as a verdict with the evidence:
the internal return map of the zero dynamics (:func:`~mmctl.analysis.zerodynamics.internal_return_map`)
has no fixed point (the base heading rotates relative to the path: quasi-periodic
motion), or the shooting does not converge, or the run left the controller's domain.

Phase space (what the orbit lives in)
-------------------------------------
* :math:`\\theta_1, \\theta_2, \\theta_h` are angles: an orbit closes modulo :math:`2\\pi`.
* Velocity tracking (:math:`S = 0`): :math:`w` is constant, a PARAMETER of the field, left
  out of the state.  (Kept in, it would add a second multiplier 1, in a Jordan block with
  the phase direction: a change of :math:`w` changes the period.)
* Position tracking with a traverse exosystem :math:`S = [[0, a], [0, 0]]`: :math:`w_1` is in
  the state (:math:`\\lambda^{ref} = \\arg e^{jQ_1 w_1}`, an angle of period :math:`2\\pi/Q_1`),
  the rate :math:`w_2` is a parameter.  Other exosystems are refused.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from mmctl import model, paths, progress
from mmctl.analysis.attribution import attribute_eigenvalues, designed_poles
from mmctl.analysis.floquet import (FloquetOptions, FloquetResult, StiffVariationalEquation, central_difference_jacobian,
                                    floquet_analysis, integrate_orbit, monodromy_factors)
from mmctl.analysis.zerodynamics import (
    InternalFixedPoint,
    InternalReturnMap,
    internal_fixed_point,
    internal_return_map,
    trailer_circle_exponents,
)
from mmctl.errors import MmctlInputError
from mmctl.simulate import TIMESERIES_COLUMNS, SimOptions, dense_section_crossings, simulate

__all__ = [
    "OrbitOptions",
    "OrbitSpace",
    "PhaseField",
    "ShootingResult",
    "InternalMode",
    "OrbitAnalysis",
    "shoot_periodic_orbit",
    "step_acceptance",
    "analyze_orbit",
    "FLOQUET_COLUMNS",
]

TWO_PI = 2.0 * math.pi
_ANGLES_Q = (0, 1, 4)

#: Columns of ``floquet.csv`` (the first five are the issue's contract).
FLOQUET_COLUMNS = (
    "mode", "exponent_real", "exponent_imag", "multiplier_abs", "attribution",
    "log_multiplier_abs", "block", "block_size", "block_mean_real", "designed_pole_real", "designed_pole_imag",
    "designed_share",
)

#: Readings that are designed coordinates (xi, zeta, the tracking error): zero along an internal mode.
_DESIGNED_READING = ("xi1", "xi2", "y3", "y4", "dy3", "dy4", "e1", "e2")


@dataclass(frozen=True)
class OrbitOptions:
    """Options of :func:`analyze_orbit` (keyword-only, all with defaults).

    Parameters
    ----------
    t_transient : float or None
        Length of the transient simulation [s] (default: the scenario's ``sim.t_final``).
    section : float
        :math:`\\lambda^*` of the Poincaré section.
    laps : int
        Poincaré returns recorded after the transient (evidence, and the shooting's start).
    tol : float
        Shooting tolerance on :math:`\\max(|x(T) - x_0 - 2\\pi k|_\\infty, |s(x_0)|)`
        (or on the Newton step where that residual stalls on the amplified integration floor:
        :func:`step_acceptance`).
    max_newton : int
    rtol, atol : float
        Integration tolerances of the shooting and the orbit (DOP853).
    returns_rtol : float
        Relative tolerance of the Poincaré returns after the transient (evidence and start).
    match_tol : float
        Attribution tolerance: a cluster of designed poles is matched when the mean of
        its exponents is within ``match_tol`` (relative to :math:`\\max(1, |p|)`).
    newton_magnus_steps : int
        Magnus steps of the monodromy used by the Newton iteration (a chord method).
    use_internal_map : bool
        With the nominal model (plant = controller model), decide non-existence from the
        internal return map (no fixed point => no orbit) without a futile shooting.
    internal_map : {"auto", "full", "off"}
        The zero dynamics' return map (:func:`~mmctl.analysis.zerodynamics.internal_return_map`)
        as evidence and cross-check: ``"full"`` always (all fixed points, the rotation
        number); ``"auto"`` only when the Poincaré returns do not converge, else just its
        fixed point from the last return (:func:`~mmctl.analysis.zerodynamics.internal_fixed_point`,
        the cross-check of the internal exponent); ``"off"`` never.
    floquet : FloquetOptions
    """

    t_transient: float | None = None
    section: float = 0.0
    laps: int = 2
    tol: float = 1e-9
    max_newton: int = 15
    rtol: float = 1e-12
    atol: float = 1e-12
    returns_rtol: float = 1e-10
    match_tol: float = 1e-3
    newton_magnus_steps: int = 256
    use_internal_map: bool = True
    internal_map: str = "auto"
    floquet: FloquetOptions = field(default_factory=FloquetOptions)

    def __post_init__(self):
        if self.t_transient is not None and not (self.t_transient > 0 and math.isfinite(self.t_transient)):
            raise MmctlInputError("orbit.t_transient", f"must be positive and finite, got {self.t_transient!r}")
        if not math.isfinite(self.section):
            raise MmctlInputError("orbit.section", f"must be finite, got {self.section!r}")
        if not (isinstance(self.laps, int) and self.laps >= 1):
            raise MmctlInputError("orbit.laps", f"must be an integer >= 1, got {self.laps!r}")
        if self.internal_map not in ("auto", "full", "off"):
            raise MmctlInputError("orbit.internal_map", f"expected 'auto', 'full' or 'off', got {self.internal_map!r}")
        for name in ("tol", "rtol", "atol", "match_tol"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise MmctlInputError(f"orbit.{name}", f"must be positive and finite, got {value!r}")


# ----------------------------------------------------------------------------- phase space


@dataclass(frozen=True)
class OrbitSpace:
    """The closed loop's field on the orbit's phase space (parameters removed).

    Attributes
    ----------
    loop : ClosedLoop
    dynamic : ndarray of int
        Indices of the full closed-loop state that are state here.
    template : ndarray, shape (n_full,)
        Full state holding the parameter values (the constant exosystem components).
    angle_period : ndarray, shape (n,)
        Period of each coordinate as an angle (0: not an angle).
    names : tuple of str
    """

    loop: object
    dynamic: np.ndarray
    template: np.ndarray
    angle_period: np.ndarray
    names: tuple

    @classmethod
    def from_loop(cls, loop, x_full) -> "OrbitSpace":
        """Phase space of ``loop`` with the parameters taken from the full state ``x_full``."""
        timing = loop.exosystem
        if not loop.known_path or loop.controller.n_states != timing.dim:
            raise MmctlInputError(
                "controller.kind",
                "orbit analysis supports PF1/PF2, whose only controller state is the exosystem's; "
                f"{type(loop.controller).__name__} has {loop.controller.n_states} controller states "
                "(an adaptive law's estimates need not settle on an orbit)",
            )
        S, Q = np.asarray(timing.S), np.asarray(timing.Q)
        r = S.shape[0]
        zero_rows = [i for i in range(r) if not np.any(S[i])]
        moving = [i for i in range(r) if i not in zero_rows]
        periods = {i: TWO_PI for i in _ANGLES_Q}
        if moving:
            ok = not loop.velocity_tracking and len(moving) == 1 and not np.any(S[np.ix_(moving, moving)]) and Q[moving[0]] != 0
            if not ok:
                raise MmctlInputError(
                    "timing.S",
                    "orbit analysis supports velocity timing with a constant reference (S = 0) and position timing with "
                    "a traverse exosystem S = [[0, a], [0, 0]], Q = [q1, 0] (lambda_ref = arg exp(j q1 w1)); "
                    f"got {'velocity' if loop.velocity_tracking else 'position'} timing with S = {S.tolist()}",
                )
            periods[9 + moving[0]] = TWO_PI / abs(Q[moving[0]])
        # actuator states (mmctl.actuation.ActuatedLoop) follow the plain loop's and are all dynamic
        extra = list(range(9 + r, int(loop.n_states)))
        dynamic = np.array(list(range(9)) + [9 + i for i in moving] + extra, dtype=int)
        names = tuple(loop.state_names[i] for i in dynamic)
        angle_period = np.array([periods.get(int(i), 0.0) for i in dynamic])
        return cls(loop=loop, dynamic=dynamic, template=np.asarray(x_full, dtype=float).copy(), angle_period=angle_period, names=names)

    @property
    def n(self) -> int:
        """Dimension of the phase space."""
        return self.dynamic.size

    @property
    def parameters(self) -> dict:
        """Names and values of the full-state components held as parameters."""
        out = {}
        for i, name in enumerate(self.loop.state_names):
            if i not in set(self.dynamic.tolist()):
                out[name] = float(self.template[i])
        return out

    def full(self, x) -> np.ndarray:
        """Full closed-loop state(s) from phase-space state(s) (..., n)."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            X = self.template.copy()
        else:
            X = np.empty(x.shape[:-1] + self.template.shape)
            X[...] = self.template
        X[..., self.dynamic] = x
        return X

    def reduce(self, x_full) -> np.ndarray:
        """Phase-space part of full state(s)."""
        return np.asarray(x_full, dtype=float)[..., self.dynamic]

    @property
    def field(self) -> "PhaseField":
        """The closed-loop field on the phase space, ``field(t, x)`` (:class:`PhaseField`, one per space).

        Through the compiled kernels when the loop has them (:func:`mmctl.engine.field.fast_field`),
        else ``ClosedLoop._rhs`` / ``ClosedLoop.vector_field``; with the compiled kernels it also
        offers the compiled DOP853 flow (:meth:`PhaseField.orbit_flow`, taken by
        :func:`~mmctl.analysis.floquet.integrate_orbit`).
        """
        f = self.__dict__.get("_field")
        if f is None:
            f = PhaseField(self)
            object.__setattr__(self, "_field", f)
        return f

    def lam_star(self, x) -> np.ndarray:
        """Closest-point parameter :math:`\\lambda^*` at state(s) ``x`` (batched)."""
        return self.loop.controller_signals(self.full(x)).lam_star

    def section_function(self, section: float):
        """The Poincaré section :math:`\\{\\lambda^*(x) = \\lambda_{sec}\\}` as a zero set (batched ``s(x)``).

        Near the path the level set :math:`\\lambda^* = \\lambda_{sec}` of the closest-point
        projection (3.7) IS the normal line through :math:`\\sigma(\\lambda_{sec})`, so
        :math:`s(x) = \\langle \\sigma'(\\lambda_{sec}), p(x) - \\sigma(\\lambda_{sec}) \\rangle / \\|\\sigma'\\|`
        (metres along the tangent; :math:`p` the end effector) has the same zero set there and
        costs no projection.  It also vanishes where the normal line meets the curve again
        far away: :func:`_returns` checks :math:`\\lambda^*` at each crossing.
        """
        curve = self.loop.curve
        s0, d1 = (np.asarray(a, dtype=float) for a in curve.derivatives(np.array(section))[:2])
        tangent = d1 / np.linalg.norm(d1)
        params = self.loop.controller.params

        def s(x):
            x = np.asarray(x, dtype=float)
            p = model.end_effector(x[..., :5], params)
            return (p - s0) @ tangent
        return s

    def lap_shift(self, dx) -> np.ndarray:
        """The whole-turn shift :math:`2\\pi k` nearest to a displacement ``dx`` over one lap."""
        dx = np.asarray(dx, dtype=float)
        per = self.angle_period
        k = np.where(per > 0, np.round(dx / np.where(per > 0, per, 1.0)), 0.0)
        return k * per


class PhaseField:
    """:math:`f(t, x)` of an :class:`OrbitSpace` (the loop's field at the dynamic indices), and its compiled flow.

    Parameters
    ----------
    space : OrbitSpace

    Notes
    -----
    ``field(t, x)``: one state ``x`` (n,) -> (n,) by the loop's fastest single-state field
    (:func:`mmctl.engine.field.fast_field`), a batch (..., n) -> (..., n).  :meth:`orbit_flow`
    is the compiled DOP853 flow over one period when that field is compiled
    (:class:`~mmctl.engine.field.CompiledField` or :class:`~mmctl.engine.field.ActuatedField`),
    else None: the protocol :func:`mmctl.analysis.floquet.integrate_orbit` looks for.
    """

    def __init__(self, space: OrbitSpace):
        self.space = space
        self._fast = None

    @property
    def fast(self):
        """The loop's single-state field on full states (built on first use)."""
        if self._fast is None:
            from mmctl.engine.field import fast_field

            self._fast = fast_field(self.space.loop)
        return self._fast

    def __call__(self, t, x) -> np.ndarray:
        """:math:`f(t, x)`: ``x`` (n,) -> (n,) or (..., n) -> (..., n)."""
        space = self.space
        x = np.asarray(x, dtype=float)
        fast = self.fast
        if x.ndim == 1:
            return fast(t, space.full(x))[space.dynamic]
        if getattr(fast, "compiled", None) is None:  # the numpy fast path takes one state only
            return space.loop.vector_field(t, space.full(x))[..., space.dynamic]
        return fast(t, space.full(x))[..., space.dynamic]

    @property
    def no_flow_reason(self) -> str | None:
        """Why :meth:`orbit_flow` returns None (one line), or None when it gives the compiled flow.

        The loop's own reason (:func:`mmctl.engine.field.why_no_compiled_field`: no kernel for its
        controller or path, a held sensor, ...), else the engine's: the field was built on the
        numpy route (:func:`mmctl.engine.field.engine_enabled`).
        """
        from mmctl.engine.field import CompiledField, why_no_compiled_field

        if isinstance(self.fast, CompiledField):
            return None
        why = why_no_compiled_field(self.space.loop)
        if why is not None:
            return why
        return ("the loop's field was built on the numpy route (MMCTL_ENGINE=numpy, or engine 'auto' with numba's "
                "cache cold: `python -m mmctl.engine` warms it)")

    def orbit_flow(self, T, x0, *, rtol: float, atol: float):
        """:math:`x(t)` on :math:`[0, T]` from ``x0`` (n,) by the compiled DOP853 flow, or None without compiled kernels.

        Returns
        -------
        mmctl.engine.flow.DenseOrbit or None
            ``sol(t)`` of shape (n,) / (n, k) as ``scipy.integrate.OdeSolution``; ``sol.nfev``.
        """
        from mmctl.engine.field import CompiledField

        fast = self.fast
        if not isinstance(fast, CompiledField):  # ActuatedField is one too
            return None
        from mmctl.engine.flow import orbit_flow

        return orbit_flow(*fast.flow_args(), self.space.dynamic, self.space.template, T, x0, rtol=rtol, atol=atol)


# ----------------------------------------------------------------------------- shooting


@dataclass(frozen=True)
class ShootingResult:
    """Outcome of :func:`shoot_periodic_orbit`.

    Attributes
    ----------
    x0 : ndarray, shape (n,)
    period : float
    converged : bool
    residual : float
        :math:`\\max(|x(T) - x_0 - \\text{shift}|_\\infty, |s(x_0)|)` at the returned point.
    history : tuple of float
        The residual at each iteration.
    iterations : int
    monodromy_updates : int
    message : str
    orbit : object
        Dense solution over one period (``orbit(t)`` of shape (n, ...)), or None.
    converged_on : str
        Which rule accepted: ``"residual"`` (:math:`\\max|F| \\le` ``tol``), ``"step"`` (the Newton
        step at a residual floor, :func:`step_acceptance`), ``""`` when not converged.
    steps : tuple of float
        The max norm over :math:`(\\delta x, \\delta T)` of each Newton correction computed (before
        the step limit), in order; the last belongs to the returned point when ``converged_on`` is ``"step"``.
    """

    x0: np.ndarray
    period: float
    converged: bool
    residual: float
    history: tuple
    iterations: int
    monodromy_updates: int
    message: str
    orbit: object = field(default=None, repr=False)
    converged_on: str = ""
    steps: tuple = ()


#: An iteration whose residual is above this factor times the previous one made no Newton progress
#: (the same factor refreshes the chord monodromy, so a stalled iterate has a fresh Jacobian).
STALL_FACTOR = 0.3
#: The step rule's residual may be at most this multiple of the predicted floor ...
FLOOR_FACTOR = 10.0
#: ... and at most this multiple of ``tol`` in absolute terms (never a large residual).
FLOOR_MAX_TOL = 1e3


def _n_steps(sol) -> int:
    """Accepted integration steps of a dense solution (``OdeSolution`` or ``DenseOrbit``)."""
    ts = getattr(sol, "ts", None)
    return max(1, len(ts) - 1) if ts is not None else 1


def step_acceptance(history, steps, M, *, n_steps: int, x, tol: float, rtol: float, atol: float) -> str | None:
    """Accept a Newton iterate on its step when the residual sits on the amplified integration floor.

    The shooting residual :math:`F_h = F + (e, 0)` carries the integration error :math:`e` of the
    flow over one period.  The smooth part of :math:`e` only moves the zero (Newton converges to the
    numerical orbit); the part that does not depend smoothly on :math:`x_0` (step-size decisions,
    a field evaluated to a tolerance, rounding) is a floor the residual cannot go below (on the
    robot with a Padé delay it does not move with rtol = 1e-10 .. 1e-13: not the integrator's tolerance).  An error
    committed at time :math:`t` reaches :math:`x(T)` multiplied by :math:`\\Phi(T, t)`, so the floor
    is up to :math:`(|\\mu| + 1)\\,\\varepsilon` (:math:`\\mu` the largest multiplier): with an
    error-per-step controller, :math:`\\varepsilon \\le N (\\text{atol} + \\text{rtol}\\,\\|x\\|_\\infty)`
    over :math:`N` steps.  The Newton correction
    :math:`\\delta = -J^{-1} F_h`, :math:`J = [[M - I, f], [\\nabla s^T, 0]]`, divides the part of
    the floor along an unstable direction by :math:`\\mu - 1`: with
    :math:`F_h(y) = J (y - y^*) + (e, 0) + O(|y - y^*|^2)`,

    .. math:: |y - y^*| \\le |\\delta| + |J^{-1} (e, 0)| + O(|y - y^*|^2),

    and :math:`|J^{-1}(e, 0)|` is the unamplified error :math:`\\sim \\varepsilon`.  So the step
    measures the distance to the orbit :math:`y^*` where the residual cannot.

    The rule (all must hold; the residual rule :math:`\\max|F| \\le` ``tol`` is checked first, elsewhere):

    1. stalled twice in a row: ``history[-1] > STALL_FACTOR * history[-2]`` and
       ``history[-2] > STALL_FACTOR * history[-3]`` (the chord monodromy is then fresh; a single stall can be
       a slow iteration that still closes on the residual a few iterations later: found in review on the
       normal form at :math:`|\\mu| = 12`, where one stall accepted 1.2e-9 from the orbit and the residual rule 3.3e-10);
    2. the last two corrections (the one that led here and the one computed here) are both
       :math:`\\le` ``tol`` in max norm over :math:`(\\delta x, \\delta T)` (and :math:`\\delta p`);
    3. the residual is consistent with the floor,
       ``history[-1] <= FLOOR_FACTOR * (|mu| + 1) * n_steps * (atol + rtol * max(1, |x|_inf))``,
       and never above ``FLOOR_MAX_TOL * tol``.

    Parameters
    ----------
    history : sequence of float
        Residuals :math:`\\max|F|` of the iterates so far, the current one last.
    steps : sequence of float
        Max norms of the Newton corrections computed so far; the last is the one at the current iterate.
    M : ndarray, shape (n, n)
        Monodromy at the current iterate (for :math:`|\\mu| = \\max|\\operatorname{eig} M|`).
    n_steps : int
        Accepted integration steps over the period.
    x : ndarray, shape (n,)
        The current iterate's state.
    tol, rtol, atol : float
        Newton tolerance; integration tolerances.

    Returns
    -------
    str or None
        The acceptance message (``"converged on the Newton step ..."``), or None.
    """
    if len(history) < 3 or len(steps) < 2:
        return None
    res = float(history[-1])
    if not (res > STALL_FACTOR * float(history[-2]) and float(history[-2]) > STALL_FACTOR * float(history[-3])):
        return None
    if not max(float(steps[-1]), float(steps[-2])) <= tol:
        return None
    mu = float(np.max(np.abs(np.linalg.eigvals(np.asarray(M, dtype=float)))))
    eps = int(n_steps) * (atol + rtol * max(1.0, float(np.max(np.abs(x)))))
    bound = min(FLOOR_FACTOR * (mu + 1.0) * eps, FLOOR_MAX_TOL * tol)
    if not (math.isfinite(mu) and res <= bound):
        return None
    return (f"converged on the Newton step in {len(history) - 1} Newton iteration(s): steps {steps[-2]:.1e}, "
            f"{steps[-1]:.1e} <= tol {tol:.1e}; the residual {res:.1e} stalled (above tol) within the floor "
            f"bound {bound:.1e} of the integration error amplified by |mu| = {mu:.3g}")


def _step_candidate(history, steps, tol) -> bool:
    """The cheap preconditions of :func:`step_acceptance` (before a correction is computed at the iterate)."""
    return (len(history) >= 3 and history[-1] > STALL_FACTOR * history[-2] and history[-2] > STALL_FACTOR * history[-3]
            and len(steps) >= 1 and steps[-1] <= tol and history[-1] <= FLOOR_MAX_TOL * tol)


def shoot_periodic_orbit(f, x0, T0, section, *, shift=None, tol: float = 1e-9, max_iter: int = 15,
                         rtol: float = 1e-12, atol: float = 1e-12, magnus_steps: int = 256) -> ShootingResult:
    """Periodic orbit by shooting on a Poincaré section, period unknown.

    Solves :math:`F(x_0, T) = (x(T; x_0) - x_0 - \\text{shift},\\ s(x_0)) = 0` by Newton's
    method with the bordered Jacobian

    .. math:: \\begin{bmatrix} M - I & f(x(T)) \\\\ \\nabla s(x_0)^T & 0 \\end{bmatrix}
              \\begin{bmatrix} \\delta x \\\\ \\delta T \\end{bmatrix} = -F,

    :math:`M` the monodromy (variational equation, :func:`~mmctl.analysis.floquet.monodromy_factors`),
    kept between iterations (chord method) and refreshed when the convergence slows.

    Accepted when :math:`\\max|F| \\le` ``tol`` (``converged_on="residual"``), or, on a strongly
    unstable orbit whose residual stalls on the integration error amplified by the largest
    multiplier, when the Newton step is below ``tol`` and the residual within the predicted floor
    (``converged_on="step"``, the rule and its derivation in :func:`step_acceptance`).

    Parameters
    ----------
    f : callable
        Batched vector field ``f(t, X)`` (also called with one state).
    x0 : array_like, shape (n,)
        Start (close to the orbit, e.g. a Poincaré return).
    T0 : float
        Period guess.
    section : callable
        Batched ``s(X) -> (...)``, zero on the section.
    shift : array_like, shape (n,), optional
        Whole turns of angle coordinates over one period (default 0).
    tol : float
    max_iter : int

    Returns
    -------
    ShootingResult
    """
    x = np.asarray(x0, dtype=float).copy()
    n = x.size
    T = float(T0)
    shift = np.zeros(n) if shift is None else np.asarray(shift, dtype=float)
    history = []
    steps = []
    M = None
    updates = 0
    sol = None
    message = ""
    prev = math.inf
    fl_opts = FloquetOptions(magnus_steps=magnus_steps, rtol=rtol, atol=atol)
    for it in range(max_iter + 1):
        if not (T > 0 and math.isfinite(T)) or not np.all(np.isfinite(x)):
            message = "the Newton iteration left the admissible range (non-finite state or non-positive period)"
            break
        try:
            sol, _ = integrate_orbit(f, T, x, rtol=rtol, atol=atol)
        except (RuntimeError, np.linalg.LinAlgError, ValueError) as exc:
            message = f"integration failed during the shooting: {exc}"
            break
        xT = sol(T)
        r = xT - x - shift
        sx = float(np.asarray(section(x[None]))[0])
        res = max(float(np.max(np.abs(r))), abs(sx))
        history.append(res)
        if not math.isfinite(res):
            message = "non-finite residual"
            break
        if res <= tol:
            return ShootingResult(x0=x, period=T, converged=True, residual=res, history=tuple(history), iterations=it,
                                  monodromy_updates=updates, message=f"converged in {it} Newton iteration(s)", orbit=sol,
                                  converged_on="residual", steps=tuple(steps))
        no_conv = f"no convergence in {max_iter} Newton iterations (residual {res:.3e} > tol {tol:.1e})"
        candidate = _step_candidate(history, steps, tol)  # the step rule needs the correction at this iterate
        if it == max_iter and not candidate:
            message = no_conv
            break
        if M is None or res > STALL_FACTOR * prev:
            M = monodromy_factors(f, T, orbit=sol, options=fl_opts).matrix()
            updates += 1
        prev = res
        fT = np.asarray(f(T, xT), dtype=float)
        gs = central_difference_jacobian(lambda t, X: np.asarray(section(X))[..., None], 0.0, x)[0]
        J = np.zeros((n + 1, n + 1))
        J[:n, :n] = M - np.eye(n)
        J[:n, n] = fT
        J[n, :n] = gs
        try:
            delta = np.linalg.solve(J, -np.concatenate([r, [sx]]))
        except np.linalg.LinAlgError:
            message = "singular shooting Jacobian (multiplier 1 is not simple, or the orbit is tangent to the section)"
            break
        steps.append(float(np.max(np.abs(delta))))
        if candidate:
            accepted = step_acceptance(history, steps, M, n_steps=_n_steps(sol), x=x, tol=tol, rtol=rtol, atol=atol)
            if accepted:
                return ShootingResult(x0=x, period=T, converged=True, residual=res, history=tuple(history), iterations=it,
                                      monodromy_updates=updates, message=accepted, orbit=sol, converged_on="step",
                                      steps=tuple(steps))
        if it == max_iter:
            message = f"{no_conv}; the last Newton step {steps[-1]:.1e}"
            break
        step = float(np.max(np.abs(delta[:n])))
        if step > 0.5:
            delta *= 0.5 / step
        x = x + delta[:n]
        T = T + delta[n]
    return ShootingResult(x0=x, period=T, converged=False, residual=history[-1] if history else math.inf,
                          history=tuple(history), iterations=len(history), monodromy_updates=updates,
                          message=message or "no convergence", orbit=sol, steps=tuple(steps))


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class InternalMode:
    """A Floquet mode left to the internal (zero) dynamics.

    Attributes
    ----------
    index : int
        Row of the mode table.
    exponent : complex
    multiplier_abs : float
    eigenvector : dict
        State name -> component (the eigenvector at the orbit point, on the section:
        phase component removed; normalized to :math:`\\delta\\theta_h = 1` when it moves).
    reading : dict
        Named physical quantities -> their change along the eigenvector
        (``xi1, xi2, lambda_star, eta2, y3, y4, dy3, dy4, thetah, hitch, base_x, base_y, ee_x, ee_y``).
    words : str
        What moves, in plain words.
    """

    index: int
    exponent: complex
    multiplier_abs: float
    eigenvector: dict
    reading: dict
    words: str


@dataclass(frozen=True)
class OrbitAnalysis:
    """Result of :func:`analyze_orbit`.

    Attributes
    ----------
    status : str
        ``"orbit"`` (found and linearized), ``"no-orbit"`` or ``"left-domain"``.
    verdict : str
        One line: orbitally asymptotically stable / unstable / no periodic orbit / ...
    explanation : tuple of str
        The evidence, line by line.
    scenario : str
    space : OrbitSpace
    period : float
        NaN without an orbit.
    x0 : ndarray
        Orbit point on the section (phase space); NaN without an orbit.
    shooting : ShootingResult or None
    floquet : FloquetResult or None
    modes : pandas.DataFrame or None
        The mode table (:data:`FLOQUET_COLUMNS`).
    internal_modes : tuple of InternalMode
    checks : dict
    internal_map : InternalReturnMap or None
    internal_fixed : InternalFixedPoint or None
        The zero dynamics' fixed point nearest the orbit (from the map, or found alone).
    returns : pandas.DataFrame
        Poincaré returns after the transient: ``lap, t, period, return_distance,
        thetah_advance_turns``.
    transient : SimulationResult
    timings : dict
    """

    status: str
    verdict: str
    explanation: tuple
    scenario: str
    space: OrbitSpace = field(repr=False)
    period: float = float("nan")
    x0: np.ndarray = field(default=None, repr=False)
    shooting: ShootingResult | None = field(default=None, repr=False)
    floquet: FloquetResult | None = field(default=None, repr=False)
    modes: pd.DataFrame | None = field(default=None, repr=False)
    internal_modes: tuple = ()
    checks: dict = field(default_factory=dict)
    internal_map: InternalReturnMap | None = field(default=None, repr=False)
    internal_fixed: InternalFixedPoint | None = field(default=None, repr=False)
    returns: pd.DataFrame | None = field(default=None, repr=False)
    transient: object = field(default=None, repr=False)
    timings: dict = field(default_factory=dict)

    @property
    def has_orbit(self) -> bool:
        """True when a periodic orbit was found."""
        return self.status == "orbit"

    @property
    def x0_full(self) -> np.ndarray:
        """The orbit point as a full closed-loop state."""
        return self.space.full(self.x0)

    def orbit_frame(self, dt: float | None = None) -> pd.DataFrame:
        """One period of the orbit as a timeseries (the columns of :data:`mmctl.simulate.TIMESERIES_COLUMNS` + ``w``)."""
        if not self.has_orbit:
            raise ValueError(f"no periodic orbit ({self.verdict})")
        dt = 0.01 if dt is None else float(dt)
        n = max(2, int(math.ceil(self.period / dt)) + 1)
        t = np.linspace(0.0, self.period, n)
        X = self.space.full(np.asarray(self.shooting.orbit(t)).T)
        sig = self.space.loop.signals(t, X)
        extra = [k for k in sig if k not in TIMESERIES_COLUMNS]
        return pd.DataFrame({k: np.asarray(sig[k], dtype=float) for k in TIMESERIES_COLUMNS + tuple(extra)})

    def internal_modes_frame(self) -> pd.DataFrame:
        """``internal_modes.csv``: one row per internal mode: ``mode, exponent_real, exponent_imag,
        multiplier_abs, words``, the eigenvector ``d_<state>`` and its reading ``reading_<quantity>``."""
        rows = []
        for im in self.internal_modes:
            row = {"mode": im.index, "exponent_real": im.exponent.real, "exponent_imag": im.exponent.imag,
                   "multiplier_abs": im.multiplier_abs, "words": im.words}
            row.update({f"d_{k}": v for k, v in im.eigenvector.items()})
            row.update({f"reading_{k}": v for k, v in im.reading.items()})
            rows.append(row)
        return pd.DataFrame(rows)

    def report_lines(self) -> list[str]:
        """The printable report: verdict, checks, modes, internal modes, evidence."""
        out = [f"scenario   {self.scenario}", f"verdict    {self.verdict}"]
        c = self.checks
        if self.has_orbit:
            out.append(f"period     T = {self.period:.12g} s" + (
                f"   (reference 2*pi/|rate| = {c['period_reference']:.12g}, difference {c['period_error']:.2e})"
                if "period_reference" in c else ""))
            out.append(f"closing    max |x(T) - x0 - 2*pi*k| = {c['closing_residual']:.2e} (tol {c['tol']:.0e}), "
                       f"{c['newton_iterations']} Newton iteration(s)"
                       + (" (converged on the Newton step: the residual stalls on the amplified integration floor)"
                          if c.get("converged_on") == "step" else ""))
            out.append(f"check      trivial multiplier: exponent {c['trivial_exponent_real']:+.2e} "
                       f"(|mu - 1| = {c['trivial_multiplier_error']:.2e}), |M f - f|/|f| = {c['trivial_residual']:.2e}")
            out.append(f"check      Liouville: sum of exponents {c['liouville_sum']:.10g} vs mean trace {c['mean_trace']:.10g}: "
                       f"residual {c['liouville_residual']:.2e} (relative {c['liouville_relative']:.2e})")
            if self.floquet.gates is not None:
                out.append(self.floquet.gates.line())
            steps = (f"{c['implicit_steps']} Radau IIA steps (implicit route: the loop is stiff)" if c.get("implicit_steps")
                     else f"{c['magnus_steps']} Magnus steps" + (
                         " (doubling step rule: the loop is too stiff for the norm rule)"
                         if c.get("floquet_method") == "magnus-doubling" else ""))
            out.append(f"numerics   {steps}, {c['schur_passes']} periodic-QR passes, "
                       f"blocks {c['blocks']}")
            if "designed_max_error" in c:
                out.append(f"designed   max |block mean - designed pole| = {c['designed_max_error']:.2e}")
            if "internal_map_exponent" in c:
                out.append(f"zero dyn.  internal exponent from the zero-dynamics return map {c['internal_map_exponent']:+.9f} "
                           f"(Floquet {c['internal_floquet_exponent']:+.9f}, difference {c['internal_map_difference']:.1e}); "
                           f"log multiplier per lap {c['internal_map_log_multiplier']:+.9f} (Floquet "
                           f"{c['internal_floquet_log_multiplier']:+.9f})")
                if self.space.loop.output_map.thesis_330:
                    out.append("           (the literal (3.30) variant does not track eta2_ref exactly (ERRATA 5): the map's lap "
                               "time, hence its exponent, is approximate; the multiplier per lap is geometric and agrees)")
            if "closed_form_exponent" in c:
                out.append(f"closed     towed-base formula -|rate| sqrt((R/L)^2 - 1) = {c['closed_form_exponent']:+.9f}")
            out.append(f"transverse linearization (phase direction removed): {len(self.floquet.transverse)} exponents, "
                       f"max real part {self.floquet.max_transverse_real:+.9f} 1/s (the Poincare map's multipliers: "
                       f"|mu| <= {math.exp(self.floquet.max_transverse_real * self.period):.4g})")
            out.append("modes      exponent (real, imag)            |multiplier|     attribution")
            for _, row in self.modes.iterrows():
                out.append(f"  {int(row['mode']):2d}  {row['exponent_real']:+15.9f} {row['exponent_imag']:+12.6f}   "
                           f"{row['multiplier_abs']:11.4e}   {row['attribution']}"
                           + (f"  [block of {int(row['block_size'])}, mean {row['block_mean_real']:+.9f}]" if row["block_size"] > 1 else ""))
            for im in self.internal_modes:
                out.append(f"internal   mode {im.index}: exponent {im.exponent.real:+.9f} 1/s -> {im.words}")
                comp = ", ".join(f"{k} {v:+.4f}" for k, v in im.eigenvector.items() if abs(v) > 1e-6)
                out.append(f"           eigenvector (state coordinates, on the section): {comp}")
        for line in self.explanation:
            out.append(f"evidence   {line}")
        if self.timings:
            out.append("time       " + ", ".join(f"{k} {v:.2f} s" for k, v in self.timings.items()))
        return out


# ----------------------------------------------------------------------------- helpers


class _ShiftedOrbit:
    """A dense orbit shifted by whole turns: ``orbit(t) - offset``."""

    def __init__(self, orbit, offset):
        self.orbit, self.offset = orbit, np.asarray(offset, dtype=float)

    def __call__(self, t):
        y = np.asarray(self.orbit(t))
        return y - (self.offset if y.ndim == 1 else self.offset[:, None])


def _returns(space: OrbitSpace, x_start, T_est, direction, section, laps, rtol, atol):
    """Integrate from ``x_start`` over ``laps + 1.5`` estimated periods and collect ``laps + 1`` section crossings.

    The run is :func:`~mmctl.analysis.floquet.integrate_orbit` (DOP853: the compiled flow when the
    field offers one, else SciPy's ``solve_ivp``, the same steps to rounding).  The crossings are
    SciPy's events: a step whose end values of the section function change sign in ``direction``,
    the crossing located on the step's dense output by Brent's method with ``solve_ivp``'s event
    tolerances (:func:`mmctl.simulate.dense_section_crossings`), the state there the dense output's.

    Returns
    -------
    te : ndarray, shape (k,)
        Crossing times (k <= laps + 1).
    ye : ndarray, shape (k, n)
        States at the crossings.
    note : str
        Empty, or why the run stopped early (``"the run failed: ..."``: no crossings then).
    """
    s = space.section_function(section)
    want = laps + 1
    t_end = (want + 0.5) * T_est
    x_start = np.asarray(x_start, dtype=float)
    try:
        sol, _ = integrate_orbit(space.field, t_end, x_start, rtol=rtol, atol=atol)
    except RuntimeError as exc:  # "orbit integration failed: ..."
        return np.zeros(0), np.zeros((0, x_start.size)), f"the run failed: {exc}"
    # keep the crossings where lambda* is the section's (not where the normal line meets the curve again)
    te, ye = dense_section_crossings(sol, s, direction, after=1e-9, limit=want,
                                     accept=lambda y: abs(float(model.wrap_angle(space.lam_star(y[None])[0] - section))) < 1e-3)
    return te, ye, ""


def _reading(space: OrbitSpace, x, section):
    """Named physical quantities at phase-space states ``x`` (batched), continuous near the section."""
    X = space.full(x)
    sig = space.loop.controller_signals(X)
    curve = space.loop.curve
    lam = sig.lam_star
    d1 = curve.derivatives(lam)[1]
    psi = np.arctan2(d1[..., 1], d1[..., 0])
    thh = X[..., 4]
    return {
        "xi1": sig.xi[..., 0], "xi2": sig.xi[..., 1],
        "lambda_star": model.wrap_angle(lam - section), "eta2": sig.eta[..., 1],
        "y3": sig.zeta[..., 0], "y4": sig.zeta[..., 1], "dy3": sig.zeta[..., 2], "dy4": sig.zeta[..., 3],
        "thetah": thh, "hitch": thh - psi,
        "base_x": X[..., 2], "base_y": X[..., 3], "ee_x": sig.y[..., 0], "ee_y": sig.y[..., 1],
        "v": X[..., 7], "dthetah": X[..., 8],
        "e1": sig.tracking_error[..., 0], "e2": sig.tracking_error[..., 1],
    }


def _reading_jacobian(space, x0, section):
    """Gradients of the readings at ``x0`` (dict name -> (n,)), central differences with step 1e-6,
    the angle readings' differences wrapped."""
    keys = []

    def readings(t, X):
        r = _reading(space, X, section)
        keys[:] = list(r)
        return np.stack([np.asarray(r[k], dtype=float) for k in keys], axis=-1)

    def wrap(dF):
        angles = np.array([k in ("hitch", "lambda_star", "e1") for k in keys])
        return np.where(angles, model.wrap_angle(dF), dF)

    J = central_difference_jacobian(readings, 0.0, x0, rel_step=1e-6, difference=wrap)
    return {k: np.ascontiguousarray(J[i]) for i, k in enumerate(keys)}


def _words(reading, L):
    """A plain-words reading of an internal eigenvector (normalized to d theta_h = 1)."""
    designed = ("xi1", "xi2", "y3", "y4", "dy3", "dy4", "eta2")
    scale = max(abs(v) for v in reading.values()) or 1.0
    still = [k for k in designed if abs(reading[k]) <= 1e-6 * scale]
    parts = []
    if abs(reading["thetah"]) > 1e-6 * scale:
        parts.append(f"the base heading theta_h turns (d theta_h = {reading['thetah']:+.3g})")
        if abs(reading["hitch"] - reading["thetah"]) <= 1e-6 * scale:
            parts.append("and with it the heading RELATIVE TO THE PATH TANGENT (hitch angle; the end effector's place on the path does not change)")
        base = math.hypot(reading["base_x"], reading["base_y"])
        ee = math.hypot(reading["ee_x"], reading["ee_y"])
        if ee <= 1e-6 * scale:
            parts.append(f"the base swings about the end effector, which stays put (|d base| = {base:.3g} = L |d theta_h| with L = {L:g} m)")
        else:
            parts.append(f"the base moves by {base:.3g} and the end effector by {ee:.3g}")
    else:
        big = sorted(reading, key=lambda k: -abs(reading[k]))[:3]
        parts.append("moves mostly " + ", ".join(f"{k} ({reading[k]:+.3g})" for k in big))
    if len(still) == len(designed):
        parts.append("the arm stays straight and aligned and the end effector on the path at the commanded rate "
                     "(xi, zeta and the speed error do not change: the zero dynamics, Eq. (3.18a))")
    else:
        moving = [k for k in designed if k not in still]
        parts.append("also changes " + ", ".join(f"{k} ({reading[k]:+.3g})" for k in moving))
    return "; ".join(parts)


# ----------------------------------------------------------------------------- the analysis, step by step


def _transient(loop, x0, transient, sim_options, options):
    """Step 1: the transient run, given (the report's run) or simulated here from ``x0``.

    A given transient is used as it is unless ``options.t_transient`` asks for another
    length than ``sim_options.t_final``; then the loop is simulated from ``x0`` (default the
    transient's first state) for ``t_transient``.  Returns ``(transient, x0, t_transient)``.
    """
    x0 = np.asarray(transient.states[0] if x0 is None else x0, dtype=float)
    if transient is not None:
        t_made = sim_options.t_final if sim_options is not None else float(transient.timeseries["t"].iloc[-1])
        if options.t_transient is None or options.t_transient == t_made:
            return transient, x0, float(t_made)
    sim_options = sim_options or SimOptions()
    t_tr = options.t_transient or sim_options.t_final
    return simulate(loop, x0, options=replace(sim_options, t_final=float(t_tr))), x0, float(t_tr)


def _travel_rate(transient) -> float:
    """Mean rate of :math:`\\lambda^*` over the last 30 % of the transient [rad/s]."""
    ts = transient.timeseries
    lam = np.unwrap(ts["lambda_star"].to_numpy())
    t = ts["t"].to_numpy()
    tail = t >= t[-1] - 0.3 * (t[-1] - t[0])
    return float(np.polyfit(t[tail], lam[tail], 1)[0]) if tail.sum() > 2 else 0.0


def _returns_frame(space, te, ye) -> pd.DataFrame:
    """Step 2's table: ``lap, t, period, return_distance, thetah_advance_turns``."""
    rows = []
    for k in range(len(te) - 1):
        d = ye[k + 1] - ye[k]
        rows.append({
            "lap": k + 1, "t": te[k + 1], "period": te[k + 1] - te[k],
            "return_distance": float(np.max(np.abs(d - space.lap_shift(d)))),
            "thetah_advance_turns": float(d[4] / TWO_PI),
        })
    return pd.DataFrame(rows)


def _mode_readings(space, fl, x0, section):
    """Eigenvectors on the section (phase component removed), their readings and designed share."""
    s_fun = space.section_function(section)
    f0 = space.field(0.0, x0)
    gs = central_difference_jacobian(lambda t, X: np.asarray(s_fun(X))[..., None], 0.0, x0)[0]
    R = _reading_jacobian(space, x0, section)
    readings, vectors, share = {}, {}, np.full(fl.n, np.nan)
    for i in range(fl.n):
        v = fl.eigenvectors[:, i]
        if i == fl.trivial_index or not np.all(np.isfinite(v)):
            continue
        v = v.real if abs(fl.exponents[i].imag) < 1e-12 else v
        v = np.real_if_close(v - f0 * (gs @ v) / (gs @ f0))
        reading = {k: complex(row @ v) for k, row in R.items()}
        big = max(abs(z) for z in reading.values()) or 1.0
        norm = reading["thetah"] if abs(reading["thetah"]) > 1e-8 * big else max(reading.values(), key=abs)
        readings[i] = {k: float(np.real(z / norm)) for k, z in reading.items()}
        vectors[i] = {name_: float(np.real(c / norm)) for name_, c in zip(space.names, v)}
        d = math.sqrt(sum(abs(reading[k]) ** 2 for k in _DESIGNED_READING))
        share[i] = d / (d + abs(reading["hitch"])) if d + abs(reading["hitch"]) > 0 else np.nan
    return readings, vectors, share


def _actuator_share(space, fl, x0) -> np.ndarray:
    """Per mode, how much of it is the actuator's own motion (an :class:`~mmctl.actuation.ActuatedLoop`; NaN otherwise).

    Along an eigenvector :math:`\\delta X = (\\delta x, \\delta z)` the actuator state at rest under the
    command would move by :math:`\\delta z_{rest} = \\partial_x s(c(x))\\,\\delta x` (``steady_state`` of the
    actuator model, central differences along :math:`\\delta x`); its own motion is the lag
    :math:`\\delta z - \\delta z_{rest}`.  The share :math:`\\|\\delta z - \\delta z_{rest}\\| / (\\|\\delta z -
    \\delta z_{rest}\\| + \\|\\delta z_{rest}\\|)` compares two forces (no unit mix): near 1 for a mode of
    the actuator (the plant barely moves, the actuator relaxes to its command), near 0 for a plant
    mode the actuator follows (a first-order lag of bandwidth :math:`K` under a mode of exponent
    :math:`\\lambda`: about :math:`|\\lambda| / K`).  A mode whose eigenvector underflows (a multiplier
    like :math:`e^{-200 T}`) is the actuator's when its exponent lies within 25 % of one of the actuator's
    own poles (the eigenvalues of :math:`\\partial \\dot z / \\partial z` at the orbit point).
    """
    share = np.full(fl.n, np.nan)
    loop = space.loop
    dynamics = getattr(loop, "dynamics", None)
    if dynamics is None:  # a plain loop: no actuator states
        return share
    nb = loop.n_base_states
    X = space.full(x0)
    xb = X[:nb]

    def rest(x):
        return np.asarray(dynamics.steady_state(loop.command(x)), dtype=float)

    h = 1e-6 * max(1.0, float(np.max(np.abs(xb))))
    # the actuator's own poles at the orbit point (its rate's Jacobian in z): the fallback for a mode so
    # fast that its eigenvector underflows (a multiplier e^{-200 T}: no finite eigenvector to read)
    z0, c0 = X[nb:], loop.command(xb)
    hz = 1e-6 * max(1.0, float(np.max(np.abs(z0))) if z0.size else 1.0)
    Jz = np.column_stack([(dynamics.rate(z0 + hz * e, c0) - dynamics.rate(z0 - hz * e, c0)) / (2 * hz) for e in np.eye(z0.size)])
    own = np.linalg.eigvals(Jz) if Jz.size else np.zeros(0)
    own = own[np.abs(own) > 0]
    for i in range(fl.n):
        v = fl.eigenvectors[:, i]
        if i == fl.trivial_index:
            continue
        if not np.all(np.isfinite(v)):
            lam = complex(fl.exponents[i])
            if own.size and float(np.min(np.abs(lam - own) / np.abs(own))) < 0.25:
                share[i] = 1.0  # within 25 % of an actuator pole and far too fast to read: the actuator's
            continue
        V = np.zeros(loop.n_states, dtype=complex)
        V[space.dynamic] = v
        dxb, dz = V[:nb], V[nb:]
        parts = []
        for comp in (dxb.real, dxb.imag):
            scale = float(np.max(np.abs(comp)))
            if scale == 0.0:
                parts.append(np.zeros(dz.shape))
                continue
            parts.append((rest(xb + h * comp / scale) - rest(xb - h * comp / scale)) / (2 * h) * scale)
        dz_rest = parts[0] + 1j * parts[1]
        lag = float(np.linalg.norm(dz - dz_rest))
        follow = float(np.linalg.norm(dz_rest))
        share[i] = lag / (lag + follow) if lag + follow > 0 else np.nan
    return share


def _attribute(fl, labels, share, n_internal_expected, actuator_share=None, actuator_name="actuator",
               n_actuator=None):
    """Labels of every mode: designed poles matched by exponent; of the rest, the modes that are the
    actuator's own motion (:func:`_actuator_share` above 1/2) are the actuator's, at most ``n_actuator``
    of them (its state count; the largest shares: a slow lag, e.g. a rate limiter of bandwidth 20 1/s
    under a loop with poles near -10 1/s, mixes with the loop, and more modes than it has states would
    pass 1/2), and of the others the modes that move no designed coordinate (no xi, zeta,
    tracking-error part) are the internal ones."""
    attrib = [None] * fl.n
    for i in range(fl.n):
        if i == fl.trivial_index:
            attrib[i] = "phase (trivial multiplier)"
        elif labels[i] is not None:
            attrib[i] = labels[i]
    if actuator_share is not None:
        a_share = np.nan_to_num(np.asarray(actuator_share, dtype=float), nan=0.0)
        candidates = [i for i in range(fl.n) if attrib[i] is None and a_share[i] > 0.5]
        candidates.sort(key=lambda i: -a_share[i])
        if n_actuator is not None:
            candidates = candidates[: max(int(n_actuator), 0)]
        for i in candidates:
            attrib[i] = actuator_name
    rest = [i for i in range(fl.n) if attrib[i] is None]
    rest.sort(key=lambda i: (np.nan_to_num(share[i], nan=1.0), -fl.exponents[i].real))
    for rank, i in enumerate(rest):
        internal = rank < max(n_internal_expected, 0) and np.nan_to_num(share[i], nan=1.0) < 0.5
        attrib[i] = "internal (zero dynamics)" if internal else "unattributed"
    return attrib


def _mode_table(fl, attrib, pole_of, share) -> pd.DataFrame:
    """The mode table (:data:`FLOQUET_COLUMNS`)."""
    sizes = np.array([b - a for a, b in fl.blocks])
    return pd.DataFrame({
        "mode": np.arange(fl.n),
        "exponent_real": fl.exponents.real,
        "exponent_imag": fl.exponents.imag,
        "multiplier_abs": fl.multipliers_abs,
        "attribution": attrib,
        "log_multiplier_abs": fl.log_multipliers.real,
        "block": fl.block,
        "block_size": sizes[fl.block],
        "block_mean_real": fl.block_mean,
        "designed_pole_real": [pole_of[i].real if i in pole_of else np.nan for i in range(fl.n)],
        "designed_pole_imag": [pole_of[i].imag if i in pole_of else np.nan for i in range(fl.n)],
        "designed_share": share,
    })[list(FLOQUET_COLUMNS)]


def _checks(loop, fl, shoot, options, matched, internal_idx, n_internal_expected, imap, ifix, L) -> dict:
    """The self-checks: closing, trivial multiplier, Liouville, designed poles, the internal map, the circle's closed form."""
    T = shoot.period
    ti = fl.trivial_index
    checks = {
        "tol": options.tol,
        "closing_residual": shoot.residual,
        "newton_iterations": shoot.iterations,
        "converged_on": shoot.converged_on,
        "trivial_exponent_real": float(fl.exponents[ti].real) if ti is not None else float("nan"),
        "trivial_exponent_imag": float(fl.exponents[ti].imag) if ti is not None else float("nan"),
        "trivial_multiplier_error": float(abs(np.exp(fl.log_multipliers[ti]) - 1.0)) if ti is not None else float("nan"),
        "trivial_residual": fl.trivial_residual,
        "liouville_sum": fl.liouville_sum,
        "mean_trace": fl.mean_trace,
        "liouville_residual": fl.liouville_residual,
        "liouville_relative": abs(fl.liouville_residual) / max(1.0, abs(fl.mean_trace)),
        "magnus_steps": fl.factors.magnus_steps,
        "implicit_steps": fl.factors.implicit_steps,
        "floquet_method": fl.factors.method,
        "schur_passes": fl.schur.passes,
        "blocks": [b - a for a, b in fl.blocks],
        "n_internal": len(internal_idx),
        "n_internal_expected": n_internal_expected,
    }
    if fl.gates is not None:
        # the accuracy gates (a verdict near 1 whose gates fail is "undecided")
        checks.update(fl.gates.as_dict())
        checks["stability"] = fl.stability
    rate_ref = loop.nominal_rate
    if rate_ref:
        checks["period_reference"] = TWO_PI / abs(rate_ref)
        checks["period_error"] = abs(T - TWO_PI / abs(rate_ref))
    if matched:
        checks["designed_max_error"] = float(max(abs(mean - p) if abs(p.imag) == 0 else abs(mean.real - p.real) for p, _, _, mean in matched))
    fps = list(imap.fixed_points) if imap is not None else ([ifix] if ifix is not None else [])
    if fps and internal_idx:
        fp = min(fps, key=lambda f_: abs(f_.exponent - fl.exponents[internal_idx[0]].real))
        checks["internal_map_exponent"] = fp.exponent
        checks["internal_floquet_exponent"] = float(fl.exponents[internal_idx[0]].real)
        checks["internal_map_difference"] = abs(fp.exponent - fl.exponents[internal_idx[0]].real)
        # the multiplier per lap is geometric (path and L only: the lap map does not depend on the timing);
        # the exponent also needs the lap time, which the map takes from exact tracking of eta2_ref
        checks["internal_map_log_multiplier"] = math.log(fp.multiplier)
        checks["internal_floquet_log_multiplier"] = float(fl.log_multipliers[internal_idx[0]].real)
    curve = loop.curve
    if loop.exact_timing and isinstance(curve, paths.Circle) and rate_ref:
        ce = trailer_circle_exponents(curve.radius, L, rate_ref)
        if ce:
            checks["closed_form_exponent"] = ce[0]
    return checks


def _verdict(fl, attrib, T) -> str:
    """One line: orbitally asymptotically stable / unstable / not asymptotically stable at first order."""
    lead = max(fl.transverse, key=lambda i: fl.exponents[i].real) if fl.transverse.size else None
    lead_txt = f"{attrib[lead]} mode, exponent {fl.exponents[lead].real:+.6f} 1/s" if lead is not None else ""
    stability = fl.stability
    if stability == "undecided":
        return (f"periodic orbit (T = {T:.9g} s), stability UNDECIDED: the deciding multiplier is near 1 and the accuracy "
                f"gates do not hold ({', '.join(fl.gates.failed) or 'doubling spread above the margin'}): {lead_txt}")
    if stability == "stable":
        return f"orbitally asymptotically stable periodic orbit (T = {T:.9g} s); slowest transverse mode: {lead_txt}"
    if stability == "unstable":
        return f"UNSTABLE periodic orbit (T = {T:.9g} s); growing mode: {lead_txt}"
    return f"periodic orbit (T = {T:.9g} s), not asymptotically stable at first order: {lead_txt}"


def _internal_map_evidence(loop, x0, returns, options, use_map, evidence, timings):
    """Step 3: the zero dynamics' return map when the returns do not converge (or ``internal_map = "full"``),
    and the evidence lines (the returns' ratio, the map's explanation).  Returns the map or None."""
    imap = None
    dists = returns["return_distance"].to_numpy()
    converging = dists[-1] < 1e-8 or (dists[-1] < 1e-2 and dists.size >= 2 and dists[-1] < 0.9 * dists[-2])
    if use_map and (options.internal_map == "full" or not converging):
        with _Timer(timings, "internal_map"):
            try:
                imap = internal_return_map(loop.controller, w=x0[9:], section=options.section)
            except (RuntimeError, MmctlInputError, np.linalg.LinAlgError) as exc:
                evidence.append(f"internal return map not available: {exc}")
    if converging and dists.size >= 2 and dists[-2] > 1e-9:
        evidence.append(f"ratio of the last two return distances {dists[-1] / dists[-2]:.4g} "
                        "(the slowest transverse multiplier when the transient has decayed)")
    if imap is not None:
        evidence.append("zero dynamics on the path (Remark 3.2.2; arm straight, base towed by the end effector): " + imap.explanation)
    return imap


def _stiff_loop_error(loop, exc: StiffVariationalEquation) -> StiffVariationalEquation:
    """The Floquet refusal of a stiff variational equation, naming the scenario field that makes it stiff.

    An :class:`~mmctl.actuation.ActuatedLoop` adds actuator states on the actuator's time scale
    (a rate limiter's bandwidth K: its Jacobian rows are K times the command's sensitivity):
    the field named is ``actuators.rate_bandwidth`` (a rate limiter) or ``actuators`` (other
    actuator dynamics); a plain loop keeps the refusing option's field (``floquet.max_magnus_steps``
    with ``floquet.method = "magnus"``, ``floquet.max_implicit_steps`` beyond the implicit route's cap).
    """
    dynamics = getattr(loop, "dynamics", None)
    if dynamics is None:
        return exc
    bandwidth = getattr(dynamics, "bandwidth", None)
    if bandwidth is not None:
        field_name = "actuators.rate_bandwidth"
        why = (f"the rate limiter's first-order model (bandwidth K = {float(np.max(np.atleast_1d(bandwidth))):g} 1/s) "
               f"makes the loop stiff")
    else:
        field_name, why = "actuators", f"the actuator dynamics ({type(dynamics).__name__}) make the loop stiff"
    return StiffVariationalEquation(
        field_name, f"no Floquet analysis of this loop: {why}; {exc.message} ({exc.field}); "
                    "the initial-offset margins (by simulation: mmctl margins --channels none) still apply",
        steps=exc.steps, max_jacobian_norm=exc.max_jacobian_norm)


class _Timer:
    """Wall-clock seconds per step, into a dict (``timings``); each step is announced to :mod:`mmctl.progress`."""

    def __init__(self, timings, key):
        self.timings, self.key = timings, key

    def __enter__(self):
        progress.report(self.key.replace("_", " "))  # the stage, to a CLI bar if one listens
        self.start = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.timings[self.key] = self.timings.get(self.key, 0.0) + time.perf_counter() - self.start
        return False


# ----------------------------------------------------------------------------- the analysis


def analyze_orbit(loop, x0=None, *, transient=None, sim_options: SimOptions | None = None,
                  options: OrbitOptions | None = None, name: str = "<loop>") -> OrbitAnalysis:
    """Find the closed loop's periodic orbit, linearize about it and attribute the modes.

    Parameters
    ----------
    loop : ClosedLoop
        A PF1/PF2 loop (adaptive loops are refused: their estimates need not settle).
    x0 : array_like, shape (n_full,), optional
        Initial state of the transient (default: the first state of ``transient``).
    transient : SimulationResult, optional
        The transient run from ``x0`` with ``sim_options`` (e.g. ``run.result`` of
        :func:`mmctl.run.run_scenario`): not simulated again when given (unless
        ``options.t_transient`` asks for another length).
    sim_options : SimOptions, optional
        Transient integration (default :class:`SimOptions`); with ``transient``, the
        options it was made with (``run.options``).
    options : OrbitOptions, optional
    name : str
        What the report calls the loop (the scenario's name).

    Returns
    -------
    OrbitAnalysis
        Never raises for a missing orbit: ``status`` and ``verdict`` say what was found.

    Raises
    ------
    MmctlInputError
        For a timing law the orbit analysis does not support, or a bad initial state.
    """
    options = options or OrbitOptions()
    timings = {}
    t_start = time.perf_counter()
    if x0 is None and transient is None:
        raise MmctlInputError("x0", "give the initial state x0 or the transient run")
    x_first = np.asarray(transient.states[0] if x0 is None else x0, dtype=float)
    space = OrbitSpace.from_loop(loop, x_first)  # refuses unsupported timing laws
    ctrl = loop.controller
    L = ctrl.params.l1 + ctrl.params.l2

    # 1. the transient
    transient, x0, t_tr = _transient(loop, x0, transient, sim_options, options)
    timings["transient"] = time.perf_counter() - t_start
    common = dict(scenario=name, space=space, transient=transient, timings=timings)
    if transient.status != "completed":
        return OrbitAnalysis(
            status="left-domain",
            verdict=f"no periodic orbit: the run left the controller's domain during the transient ({transient.reason})",
            explanation=(f"transient stopped at t = {transient.metrics['t_end']:.6g} s: {transient.reason}",
                         f"min |det dh_q G| over the run {transient.metrics['min_abs_det']:.4g}"),
            **common,
        )
    rate = _travel_rate(transient)
    if not abs(rate) > 1e-6:
        return OrbitAnalysis(
            status="no-orbit",
            verdict="no periodic orbit: the end effector does not travel along the path (the reference is at rest)",
            explanation=(f"mean rate of lambda* over the end of the transient {rate:.3e} rad/s",), **common)
    direction = 1.0 if rate > 0 else -1.0
    T_est = TWO_PI / abs(rate)
    final_dist = float(abs(transient.timeseries["dist"].iloc[-1]))

    # 2. Poincaré returns after the transient
    with _Timer(timings, "returns"):
        te, ye, note = _returns(space, space.reduce(transient.states[-1]), T_est, direction, options.section, options.laps,
                                options.returns_rtol, options.atol)
    if len(te) < 2:
        return OrbitAnalysis(
            status="no-orbit",
            verdict="no periodic orbit: fewer than two returns to the section after the transient",
            explanation=(f"{len(te)} crossing(s) of lambda* = {options.section:g} in {(options.laps + 1.5) * T_est:.4g} s"
                         + (f" ({note})" if note else ""),), **common)
    shift = space.lap_shift(ye[1] - ye[0])
    returns = _returns_frame(space, te, ye)
    common["returns"] = returns
    evidence = [
        f"transient {t_tr:g} s completed; final distance to the path {final_dist:.2e} m",
        "Poincaré returns to lambda* = {:g}: distance between consecutive returns (modulo whole turns) {}; "
        "base heading advance per lap {} turns".format(
            options.section,
            ", ".join(f"{v:.2e}" for v in returns["return_distance"]),
            ", ".join(f"{v:.6f}" for v in returns["thetah_advance_turns"]),
        ),
    ]

    # 3. the zero dynamics' return map (exact on the path with the nominal model)
    use_map = loop.matched and options.internal_map != "off"
    imap = _internal_map_evidence(loop, x0, returns, options, use_map, evidence, timings)
    ifix = imap.stable_fixed_point if imap is not None else None
    common["internal_map"] = imap
    common["internal_fixed"] = ifix
    if imap is not None:
        if not imap.fixed_points and options.use_internal_map:
            return OrbitAnalysis(
                status="no-orbit",
                verdict=(f"no periodic orbit: the internal motion is quasi-periodic: the base heading rotates relative to the path "
                         f"by {imap.relative_rotation:+.4f} turns per lap (L = {L:g} m)"),
                explanation=tuple(evidence + [
                    "every periodic orbit of the closed loop lies on the path with the designed coordinates at zero "
                    "(they obey stable LTI dynamics, Eq. (3.18)) and is therefore a fixed point of this map: there is none",
                ]), **common)

    # 4. shooting
    with _Timer(timings, "shooting"):
        shoot = shoot_periodic_orbit(space.field, ye[-1], te[-1] - te[-2], space.section_function(options.section), shift=shift,
                                     tol=options.tol, max_iter=options.max_newton, rtol=options.rtol, atol=options.atol,
                                     magnus_steps=options.newton_magnus_steps)
    common["shooting"] = shoot
    evidence.append(f"shooting: {shoot.message}; residuals " + ", ".join(f"{v:.2e}" for v in shoot.history))
    if not shoot.converged:
        return OrbitAnalysis(
            status="no-orbit",
            verdict="no periodic orbit found: the periodic boundary-value problem has no solution near the returns",
            explanation=tuple(evidence), **common)

    # the zero dynamics' fixed point from the orbit's base heading (cross-check of the internal exponent)
    if use_map and imap is None:
        timings.pop("internal_map", None)
        with _Timer(timings, "internal_map"):
            try:
                ifix = internal_fixed_point(ctrl, float(shoot.x0[4]), w=x0[9:], section=options.section,
                                            turns=int(round(shift[4] / TWO_PI)))
            except (RuntimeError, MmctlInputError, np.linalg.LinAlgError) as exc:
                evidence.append(f"internal fixed point not available: {exc}")
        common["internal_fixed"] = ifix
        if ifix is not None:
            evidence.append(f"zero dynamics on the path (Remark 3.2.2): fixed point of the lap map at theta_h = {ifix.theta_h:.6f} rad "
                            f"(hitch angle {ifix.hitch:+.4f} rad to the path tangent), internal exponent {ifix.exponent:+.9f} 1/s")

    # angles of the orbit point to (-pi, pi] (the field does not see whole turns)
    offset = space.lap_shift(shoot.x0)
    if np.any(offset):
        shoot = replace(shoot, x0=shoot.x0 - offset, orbit=_ShiftedOrbit(shoot.orbit, offset))
        common["shooting"] = shoot

    # 5. Floquet, and what each mode is
    with _Timer(timings, "floquet"):
        try:
            fl = floquet_analysis(space.field, shoot.period, shoot.x0, orbit=shoot.orbit, options=options.floquet)
        except StiffVariationalEquation as exc:
            raise _stiff_loop_error(loop, exc) from None
    T = shoot.period
    designed = designed_poles(ctrl.gains)
    labels, matched, unmatched = attribute_eigenvalues(fl.exponents, designed, period=T, tol=options.match_tol,
                                                       exclude=() if fl.trivial_index is None else (fl.trivial_index,))
    pole_of = {i: p for p, _, idx, _ in matched for i in idx}
    readings, vectors, share = _mode_readings(space, fl, shoot.x0, options.section)
    # an actuated loop's actuator states add their own modes (mmctl.actuation): not designed, not internal
    n_actuator = int(getattr(loop, "n_actuator_states", 0))
    n_internal_expected = fl.n - 1 - len(designed) - n_actuator
    actuator_share = _actuator_share(space, fl, shoot.x0) if n_actuator else None
    attrib = _attribute(fl, labels, share, n_internal_expected, actuator_share,
                        f"actuator ({type(getattr(loop, 'dynamics', None)).__name__})", n_actuator=n_actuator)
    internal_idx = [i for i in range(fl.n) if attrib[i].startswith("internal")]
    modes = _mode_table(fl, attrib, pole_of, share)
    internal_modes = tuple(
        InternalMode(index=i, exponent=complex(fl.exponents[i]), multiplier_abs=float(fl.multipliers_abs[i]),
                     eigenvector=vectors[i], reading=readings[i], words=_words(readings[i], L))
        for i in internal_idx if i in readings
    )
    checks = _checks(loop, fl, shoot, options, matched, internal_idx, n_internal_expected, imap, ifix, L)

    # verdict
    if unmatched:
        evidence.append("designed poles without a matching exponent: " + ", ".join(f"{p:.6g} ({'+'.join(nm)})" for p, nm in unmatched)
                        + ("" if loop.matched else " (the controller's model differs from the plant: the loop is not exactly "
                           "linearized and the designed poles move)"))
    if len(internal_idx) != n_internal_expected:
        evidence.append(f"{len(internal_idx)} mode(s) left to the internal dynamics, {n_internal_expected} expected")
    timings["total"] = time.perf_counter() - t_start
    return OrbitAnalysis(
        status="orbit", verdict=_verdict(fl, attrib, T), explanation=tuple(evidence), period=T, x0=shoot.x0, floquet=fl,
        modes=modes, internal_modes=internal_modes, checks=checks, **common,
    )
