"""Actuator dynamics in the loop: a closed loop whose input passes through a dynamic system.

:class:`ActuatedLoop` wraps a :class:`mmctl.closedloop.ClosedLoop` and appends the states
:math:`z` of an actuator model to its state, :math:`X = (x, z)`:

.. math::
    \\dot x = f(x, a), \\qquad \\dot z = g(z, c(x)), \\qquad a = h(z, c(x)),

where :math:`c(x)` is the COMMAND the controller issues and :math:`a` what is APPLIED in its
place.  Two insertion points (``point``):

* ``"input"`` (the physical input): :math:`c = u = \\hat m(q, v) + \\hat M(q)\\tau(x)`, the
  preliminary feedback's generalized force (Eq. (2.27)); the plant receives :math:`a`
  (then the base loop's static :class:`~mmctl.closedloop.Actuator`, gain and saturation):
  :math:`\\dot v = M(q)^{-1}(a - m(q, v))` (Eq. (2.17), the PLANT's parameters);
* ``"linearized"`` (after the decoupling): :math:`c = v = (v_t, v_k, v_{\\zeta,1}, v_{\\zeta,2})`,
  the inputs of the linear subsystems (Eq. (3.22)); the plant receives the preliminary
  feedback (2.27) of :math:`\\tau_a = A_{PF}(q)^{-1}(a - b_{PF}(q, v))` (Eq. (3.10) with :math:`a`
  in place of :math:`v`, at the current :math:`q, v`).  With the controller's model equal to
  the plant and a static identity, :math:`\\dot v = \\tau_a` (2.28) and the outputs obey
  :math:`\\ddot y_{PF} = a`: each output loop is EXACTLY its linear subsystem with the actuator
  in series.  (Acting on :math:`\\tau` instead would not: :math:`\\tau(t-d)` carries
  :math:`A_{PF}(q(t-d))^{-1}`, applied at :math:`q(t)`.)

The controller's own state (the exosystem (3.6a)) evolves with the current state.

The actuator contract (duck-typed; :class:`PadeDelay` is one, a rate limiter another)
-------------------------------------------------------------------------------------
1. ``n_states`` (int): the dimension of :math:`z` (all four channels together);
2. ``state_names`` (tuple of str, length ``n_states``): timeseries column names;
3. ``rate(z, c) -> zdot``: :math:`g`, ``z`` shape (..., n_states), ``c`` shape (..., 4), batched;
4. ``output(z, c) -> a``: :math:`h`, shape (..., 4), batched;
5. ``steady_state(c) -> z``: the actuator state at rest under a constant command (the
   initial actuator state of :meth:`ActuatedLoop.initial_state`), shape (..., n_states).

The wrapper offers what simulation, the orbit space (:class:`mmctl.analysis.orbits.OrbitSpace`,
whose phase space keeps the actuator states), shooting, Floquet and continuation use of a
closed loop: ``n_states``, ``state_names``, ``initial_state``, ``split``, ``vector_field`` /
``_rhs`` (batched over leading axes), ``controller_signals``, ``signals``, ``_domain_single``,
``curve``, ``controller``, ``plant``, the timing-law properties.  Its ``actuator`` property
reports a non-static actuator so that the compiled kernels of the PLAIN field are never used
for it: simulation takes the numpy route.  Its vector field has a compiled twin at the point
``"input"`` for :class:`PadeDelay`, :class:`mmctl.ratelimit.RateLimiter` and their
:class:`ActuatorChain` (:class:`mmctl.engine.field.ActuatedField`, what
:func:`mmctl.engine.field.fast_field` returns, used by the orbit space, shooting and Floquet);
the point ``"linearized"`` and other actuator models keep :meth:`ActuatedLoop._rhs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from mmctl import model
from mmctl.closedloop import Actuator, ClosedLoop
from mmctl.errors import MmctlInputError

__all__ = ["ActuatedLoop", "ActuatorChain", "PadeDelay", "pade_coefficients", "pade_poles", "INSERTION_POINTS", "DynamicActuator"]

#: Where the actuator dynamics act: the physical generalized force or the linearized input.
INSERTION_POINTS = ("input", "linearized")


# ----------------------------------------------------------------------------- Padé delay


def pade_coefficients(order: int) -> np.ndarray:
    """Coefficients :math:`c_k` of the [n/n] Padé approximant of :math:`e^{-s}`, shape (n + 1,).

    .. math:: e^{-s} \\approx \\frac{\\sum_k c_k (-s)^k}{\\sum_k c_k s^k}, \\qquad
              c_k = \\frac{(2n - k)!\\, n!}{(2n)!\\, k!\\, (n - k)!}

    (Baker & Graves-Morris, *Padé Approximants*, 2nd ed., Sec. 1.2).
    """
    n = _check_order(order)
    return np.array([math.factorial(2 * n - k) * math.factorial(n)
                     / (math.factorial(2 * n) * math.factorial(k) * math.factorial(n - k)) for k in range(n + 1)])


def _check_order(order) -> int:
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= int(order) <= 32:
        raise MmctlInputError("delay.order", f"the Padé order must be an integer in 1..32, got {order!r}")
    return int(order)


@lru_cache(maxsize=None)
def _pade_modal(order: int):
    """Poles :math:`p_i` and residues :math:`r_i` of the [n/n] Padé approximant of :math:`e^{-s}`,
    :math:`P(s) = (-1)^n + \\sum_i r_i / (s - p_i)`, in 50-digit arithmetic (mpmath), sorted by
    imaginary part; every pole in the open left half plane."""
    import mpmath

    n = _check_order(order)
    with mpmath.workdps(50):
        c = [mpmath.mpf(math.factorial(2 * n - k)) * math.factorial(n) / (math.factorial(2 * n) * math.factorial(k)
                                                                         * math.factorial(n - k)) for k in range(n + 1)]
        roots = mpmath.polyroots(c[::-1], maxsteps=400, extraprec=200)
        num = lambda s: mpmath.fsum(c[k] * (-s) ** k for k in range(n + 1))  # noqa: E731
        dden = lambda s: mpmath.fsum(k * c[k] * s ** (k - 1) for k in range(1, n + 1))  # noqa: E731
        pairs = sorted(((complex(r), complex(num(r) / dden(r))) for r in roots), key=lambda pr: (pr[0].imag, pr[0].real))
    return tuple(pairs)


def pade_poles(order: int) -> tuple:
    """Poles of the [n/n] Padé approximant of :math:`e^{-s}` (roots of :math:`\\sum_k c_k s^k`), complex."""
    return tuple(p for p, _ in _pade_modal(order))


@lru_cache(maxsize=None)
def _pade_realization(order: int):
    """``(A0, B0, C0, D0)`` of the [n/n] Padé approximant of :math:`e^{-s}` (unit delay), one channel.

    Modal (real block-diagonal) form: a conjugate pair :math:`p = a + jb`, residue :math:`r`, is
    the block :math:`\\begin{bmatrix} a & -b \\\\ b & a \\end{bmatrix}` with :math:`B = \\sigma [1, 0]`,
    :math:`C = (2/\\sigma)[\\Re r, -\\Im r]`, :math:`\\sigma = \\sqrt{2|r|}`; a real pole :math:`p`
    the scalar :math:`p`, :math:`B = \\sqrt{|r|}`, :math:`C = r / \\sqrt{|r|}`; :math:`D_0 = (-1)^n`.
    :math:`\\|A_0\\|_2` is the largest pole's modulus, which keeps the Floquet (Magnus) steps few.
    """
    modal = _pade_modal(order)
    blocks_A, blocks_B, blocks_C = [], [], []
    for p, r in modal:
        if abs(p.imag) <= 1e-12 * max(1.0, abs(p)):
            sg = math.sqrt(abs(r.real))
            blocks_A.append(np.array([[p.real]]))
            blocks_B.append(np.array([sg]))
            blocks_C.append(np.array([r.real / sg]))
        elif p.imag > 0:
            a, b = p.real, p.imag
            sg = math.sqrt(2.0 * abs(r))
            blocks_A.append(np.array([[a, -b], [b, a]]))
            blocks_B.append(np.array([sg, 0.0]))
            blocks_C.append(np.array([2.0 * r.real / sg, -2.0 * r.imag / sg]))
    from scipy.linalg import block_diag

    A = block_diag(*blocks_A)
    B = np.concatenate(blocks_B)
    C = np.concatenate(blocks_C)
    for arr in (A, B, C):
        arr.setflags(write=False)
    return A, B, C, float((-1) ** order)


@dataclass(frozen=True)
class PadeDelay:
    """A pure delay :math:`e^{-s d}` on each of the four channels, as its [n/n] Padé approximant.

    Per channel :math:`\\dot z_i = (A_0 z_i + B_0 c_i)/d`, :math:`a_i = C_0 z_i + D_0 c_i` with
    :math:`(A_0, B_0, C_0, D_0)` the approximant of the unit delay (:func:`_pade_realization`):
    the time scale :math:`d` makes the realization that of :math:`e^{-s d}`.  Its error at
    frequency :math:`\\omega` depends on :math:`\\omega d` only; the approximant is all-pass
    (:math:`|P(j\\omega)| = 1`), its phase matches :math:`-\\omega d` to
    :math:`O((\\omega d)^{2n+1})`.

    With ``delay = 0`` the output is the command (:math:`a = c`) and the states are inert
    filters :math:`\\dot z_i = A_0 z_i + B_0 c_i` (time scale 1 s) that do not act on the loop:
    the augmented loop's Floquet exponents are the plain loop's plus the unit approximant's poles.

    Parameters
    ----------
    delay : float
        :math:`d` [s], >= 0.
    order : int
        :math:`n`, 1..32.
    """

    delay: float
    order: int = 8

    def __post_init__(self):
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, (int, float, np.floating, np.integer)) or not (math.isfinite(d) and d >= 0):
            raise MmctlInputError("delay", f"must be a finite number >= 0 [s], got {d!r}")
        object.__setattr__(self, "delay", float(d))
        object.__setattr__(self, "order", _check_order(self.order))
        A0, B0, C0, D0 = _pade_realization(self.order)
        scale = 1.0 / self.delay if self.delay > 0 else 1.0
        object.__setattr__(self, "_A", A0 * scale)
        object.__setattr__(self, "_B", B0 * scale)
        object.__setattr__(self, "_C", C0 if self.delay > 0 else np.zeros_like(C0))
        object.__setattr__(self, "_D", D0 if self.delay > 0 else 1.0)

    @property
    def n_per_channel(self) -> int:
        return self.order

    @property
    def n_states(self) -> int:
        """4 channels x the order."""
        return 4 * self.order

    @property
    def state_names(self) -> tuple:
        return tuple(f"pade{i + 1}_{k + 1}" for i in range(4) for k in range(self.order))

    def matrices(self):
        """``(A, B, C, D)`` of one channel: shapes (n, n), (n,), (n,), scalar."""
        return self._A, self._B, self._C, self._D

    def frequency_response(self, omega) -> np.ndarray:
        """:math:`C (j\\omega I - A)^{-1} B + D`, ``omega`` shape (...,) [rad/s] -> complex (...)."""
        w = np.asarray(omega, dtype=float)
        n = self.order
        out = np.empty(w.shape, dtype=complex)
        for idx, wi in np.ndenumerate(w):
            out[idx] = self._C @ np.linalg.solve(1j * wi * np.eye(n) - self._A, self._B) + self._D
        return out

    def rate(self, z, c) -> np.ndarray:
        """:math:`\\dot z`, ``z`` (..., 4 n), ``c`` (..., 4)."""
        z = np.asarray(z, dtype=float)
        Z = z.reshape(z.shape[:-1] + (4, self.order))
        Zdot = Z @ self._A.T + np.asarray(c, dtype=float)[..., None] * self._B
        return Zdot.reshape(z.shape)

    def output(self, z, c) -> np.ndarray:
        """:math:`a = C z + D c`, shape (..., 4)."""
        z = np.asarray(z, dtype=float)
        Z = z.reshape(z.shape[:-1] + (4, self.order))
        return Z @ self._C + self._D * np.asarray(c, dtype=float)

    def steady_state(self, c) -> np.ndarray:
        """:math:`z = -A^{-1} B c` per channel (the output then equals the constant command), (..., 4 n)."""
        c = np.asarray(c, dtype=float)
        z1 = -np.linalg.solve(self._A, self._B)
        return (c[..., None] * z1).reshape(c.shape[:-1] + (4 * self.order,))


# ----------------------------------------------------------------------------- actuators in series


_CONTRACT = ("n_states", "state_names", "rate", "output", "steady_state")


@dataclass(frozen=True)
class ActuatorChain:
    """Two actuator models in series: the command passes through ``first``, its output drives ``second``.

    .. math::
        \\dot z_1 = g_1(z_1, c), \\quad a_1 = h_1(z_1, c), \\qquad
        \\dot z_2 = g_2(z_2, a_1), \\quad a = h_2(z_2, a_1),

    e.g. ``ActuatorChain(PadeDelay(d), RateLimiter(...))``: the command is delayed (transport,
    computation), then the rate-limited actuator tracks the delayed command.  The state is
    :math:`z = (z_1, z_2)`; at rest under a constant command :math:`c` it is
    :math:`z_1 = s_1(c)`, :math:`z_2 = s_2(h_1(s_1(c), c))`.  The chain satisfies the contract of
    this module itself, so :class:`ActuatedLoop` takes it as one model (batched over leading axes).

    Parameters
    ----------
    first, second : object
        Actuator models (the module's contract), e.g. :class:`PadeDelay`, :class:`mmctl.ratelimit.RateLimiter`.
    """

    first: object
    second: object

    def __post_init__(self):
        for label, dyn in (("first", self.first), ("second", self.second)):
            for name in _CONTRACT:
                if not hasattr(dyn, name):
                    raise MmctlInputError(f"actuator.{label}", f"{type(dyn).__name__} lacks {name!r} (see mmctl.actuation)")

    @property
    def n_states(self) -> int:
        return int(self.first.n_states) + int(self.second.n_states)

    @property
    def state_names(self) -> tuple:
        return tuple(self.first.state_names) + tuple(self.second.state_names)

    @property
    def delay(self) -> float:
        """The pure delay in the chain (0 when none of its parts is a delay) [s]."""
        return float(getattr(self.first, "delay", 0.0)) + float(getattr(self.second, "delay", 0.0))

    @property
    def rate_max(self) -> tuple:
        """The rate limits of the part that has them (:class:`mmctl.ratelimit.RateLimiter`), inf: none."""
        for part in (self.first, self.second):
            if hasattr(part, "rate_max"):
                return tuple(part.rate_max)
        return (math.inf,) * 4

    @property
    def order(self) -> int | None:
        """The Padé order of the delay in the chain (None when it has no :class:`PadeDelay`)."""
        for part in (self.first, self.second):
            if isinstance(part, PadeDelay):
                return part.order
        return None

    def _split(self, z):
        n1 = int(self.first.n_states)
        z = np.asarray(z, dtype=float)
        return z[..., :n1], z[..., n1:]

    def rate(self, z, c) -> np.ndarray:
        """:math:`(\\dot z_1, \\dot z_2)`, ``z`` (..., n_states), ``c`` (..., 4)."""
        z1, z2 = self._split(z)
        a1 = self.first.output(z1, c)
        return np.concatenate([self.first.rate(z1, c), self.second.rate(z2, a1)], axis=-1)

    def output(self, z, c) -> np.ndarray:
        """:math:`a = h_2(z_2, h_1(z_1, c))`, shape (..., 4)."""
        z1, z2 = self._split(z)
        return self.second.output(z2, self.first.output(z1, c))

    def steady_state(self, c) -> np.ndarray:
        """:math:`(s_1(c), s_2(h_1(s_1(c), c)))`, shape (..., n_states)."""
        z1 = self.first.steady_state(c)
        return np.concatenate([z1, self.second.steady_state(self.first.output(z1, c))], axis=-1)


# ----------------------------------------------------------------------------- the wrapped loop


@dataclass(frozen=True)
class DynamicActuator:
    """What :attr:`ActuatedLoop.actuator` reports: the base loop's static actuator and the dynamics.

    ``static_identity`` and ``identity`` are False (the actuator has a state), which keeps the
    compiled kernels of the plain field away from the wrapped loop (its own compiled field:
    :class:`mmctl.engine.field.ActuatedField`).
    """

    static: Actuator
    dynamics: object
    point: str

    gain = property(lambda self: self.static.gain)
    u_max = property(lambda self: self.static.u_max)
    rate_max = property(lambda self: self.static.rate_max)
    delay = property(lambda self: float(getattr(self.dynamics, "delay", 0.0)))
    identity = property(lambda self: False)
    static_identity = property(lambda self: False)

    def apply(self, u):
        return self.static.apply(u)


@dataclass(frozen=True)
class ActuatedLoop:
    """A closed loop with actuator dynamics between the command and the plant (see the module).

    Parameters
    ----------
    loop : ClosedLoop
        The plain loop (plant, controller, sensor, static actuator).
    dynamics : object
        The actuator model (the module's contract), e.g. :class:`PadeDelay`.
    point : {"input", "linearized"}
        Insertion point: the physical generalized force :math:`u` (2.27) or the linearized
        input :math:`\\tau` (2.28).

    Notes
    -----
    State layout: ``X[..., :loop.n_states]`` is the plain loop's state :math:`(q, v, w)`,
    ``X[..., loop.n_states:]`` the actuator's :math:`z`.
    """

    loop: ClosedLoop
    dynamics: object
    point: str = "input"

    def __post_init__(self):
        if not isinstance(self.loop, ClosedLoop):
            raise MmctlInputError("loop", f"expected a mmctl.closedloop.ClosedLoop, got {type(self.loop).__name__}")
        if self.point not in INSERTION_POINTS:
            raise MmctlInputError("actuator.point", f"expected one of {', '.join(INSERTION_POINTS)}, got {self.point!r}")
        for name in ("n_states", "state_names", "rate", "output", "steady_state"):
            if not hasattr(self.dynamics, name):
                raise MmctlInputError("actuator.dynamics", f"{type(self.dynamics).__name__} lacks {name!r} (see mmctl.actuation)")
        if len(tuple(self.dynamics.state_names)) != int(self.dynamics.n_states):
            raise MmctlInputError("actuator.dynamics", "state_names must have n_states entries")
        if self.loop.adaptive:
            raise MmctlInputError("controller.kind", "actuator dynamics are supported for PF1/PF2 loops (known path)")
        lin = self.point == "linearized" and self.loop.plant == self.loop.controller.params and self.loop.actuator.static_identity
        object.__setattr__(self, "_exact_linear", lin)
        object.__setattr__(self, "_single_ok", self.loop.known_path and hasattr(self.loop.controller, "_decoupled_single"))

    # -- delegated description of the loop --------------------------------------------
    plant = property(lambda self: self.loop.plant)
    controller = property(lambda self: self.loop.controller)
    sensor = property(lambda self: self.loop.sensor)
    adaptive = property(lambda self: self.loop.adaptive)
    known_path = property(lambda self: self.loop.known_path)
    output_map = property(lambda self: self.loop.output_map)
    curve = property(lambda self: self.loop.curve)
    curve_centroid = property(lambda self: self.loop.curve_centroid)
    exosystem = property(lambda self: self.loop.exosystem)
    velocity_tracking = property(lambda self: self.loop.velocity_tracking)
    exact_timing = property(lambda self: self.loop.exact_timing)
    nominal_rate = property(lambda self: self.loop.nominal_rate)
    n_controller_states = property(lambda self: self.loop.n_controller_states)

    @property
    def actuator(self) -> DynamicActuator:
        """The base loop's static actuator with the dynamics (never a static identity)."""
        return DynamicActuator(self.loop.actuator, self.dynamics, self.point)

    @property
    def matched(self) -> bool:
        """False: with actuator dynamics the loop is not the exactly linearized (2.28) one."""
        return False

    @property
    def n_base_states(self) -> int:
        return self.loop.n_states

    @property
    def n_actuator_states(self) -> int:
        return int(self.dynamics.n_states)

    @property
    def n_states(self) -> int:
        """The plain loop's states + the actuator's."""
        return self.loop.n_states + self.n_actuator_states

    @property
    def state_names(self) -> tuple:
        return tuple(self.loop.state_names) + tuple(self.dynamics.state_names)

    def with_dynamics(self, dynamics) -> "ActuatedLoop":
        """The same loop and insertion point with other actuator dynamics (e.g. another delay)."""
        return ActuatedLoop(self.loop, dynamics, self.point)

    def split(self, x):
        """``(q, v, w)`` views of the plain loop's part of ``x`` (..., n)."""
        nb = self.loop.n_states
        return x[..., :5], x[..., 5:9], x[..., 9:nb]

    def split_actuator(self, x):
        """``(x_plain, z)`` views of ``x`` (..., n)."""
        nb = self.loop.n_states
        return x[..., :nb], x[..., nb:]

    def command(self, x) -> np.ndarray:
        """The command :math:`c(x)` at plain-loop states ``x`` (..., n_base): :math:`u` (2.27) or :math:`v` (3.22)."""
        x = np.asarray(x, dtype=float)
        q, v, w = x[..., :5], x[..., 5:9], x[..., 9:]
        if self.point == "linearized":
            if x.ndim == 1 and self._single_ok:
                return np.array(self.loop.controller._decoupled_single(q.tolist(), v.tolist(), w.tolist())[0])
            return self.loop.controller.evaluate(q, v, w).v_aux
        if x.ndim == 1 and self.loop.known_path:
            tau = np.array(self.loop.controller._tau_single(q.tolist(), v.tolist(), w.tolist()))
        else:
            tau = self.loop.controller.tau(q, v, w)
        return model.preliminary_feedback(q, v, tau, self.loop.controller.params)

    def initial_state(self, q0, v0=None, z0=None) -> np.ndarray:
        """The plain loop's :meth:`~mmctl.closedloop.ClosedLoop.initial_state` and the actuator at rest
        under the initial command (``z0``, shape (..., n_actuator_states), overrides it)."""
        xb = self.loop.initial_state(q0, v0)
        z = self.dynamics.steady_state(self.command(xb)) if z0 is None else np.asarray(z0, dtype=float)
        return np.concatenate([xb, np.broadcast_to(z, xb.shape[:-1] + (self.n_actuator_states,))], axis=-1)

    def augment(self, x_plain) -> np.ndarray:
        """A full state from plain-loop state(s): the actuator at rest under their command."""
        x_plain = np.asarray(x_plain, dtype=float)
        return np.concatenate([x_plain, self.dynamics.steady_state(self.command(x_plain))], axis=-1)

    # -- dynamics -------------------------------------------------------------------
    def applied_tau(self, x, applied) -> np.ndarray:
        """``"linearized"``: :math:`\\tau_a = A_{PF}^{-1}(a - b_{PF}) = \\tau + A_{PF}^{-1}(a - v)` (Eq. (3.10)) at
        plain-loop states ``x`` (..., n_base) for applied subsystem inputs ``applied`` (..., 4)."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 1 and self._single_ok:
            a = np.asarray(applied, dtype=float).tolist()
            return np.array(self.loop.controller._decoupled_single(x[:5].tolist(), x[5:9].tolist(), x[9:].tolist(), a)[1])
        sig = self.loop.controller.evaluate(x[..., :5], x[..., 5:9], x[..., 9:])
        return sig.tau + np.linalg.solve(sig.decoupling, (np.asarray(applied, dtype=float) - sig.v_aux)[..., None])[..., 0]

    def plant_acceleration(self, x, applied) -> np.ndarray:
        """:math:`\\dot v` at plain-loop states ``x`` (..., n_base) for the applied signal ``applied`` (..., 4)
        (a force at ``"input"``, the subsystems' inputs at ``"linearized"``)."""
        base = self.loop
        x = np.asarray(x, dtype=float)
        q, v = x[..., :5], x[..., 5:9]
        if self.point == "linearized":
            tau_a = self.applied_tau(x, applied)
            if self._exact_linear:
                return tau_a  # (2.27) with exact knowledge: vdot = tau_a (2.28)
            u = model.preliminary_feedback(q, v, tau_a, base.controller.params)
        else:
            u = np.asarray(applied, dtype=float)
        if not base.actuator.static_identity:
            u = base.actuator.apply(u)
        return model.forward_dynamics(q, v, u, base.plant)

    def _rhs(self, t, x):
        """Fast path without checks, ``x`` (..., n)."""
        nb = self.loop.n_states
        xb, z = x[..., :nb], x[..., nb:]
        q, v, w = xb[..., :5], xb[..., 5:9], xb[..., 9:]
        c = self.command(xb)
        zdot = self.dynamics.rate(z, c)
        a = self.dynamics.output(z, c)
        vdot = self.plant_acceleration(xb, a)
        if x.ndim == 1 and self.loop.known_path:
            thh, vb = float(q[4]), float(v[2])
            qdot = np.array([v[0], v[1], math.cos(thh) * vb, math.sin(thh) * vb, v[3]])
            wdot = np.array(self.loop.controller.timing._exosystem_rate_single(w.tolist()))
        else:
            qdot = np.einsum("...ij,...j->...i", model.kinematic_matrix(q), v)
            wdot = self.loop.controller.state_rate(q, v, w)
        return np.concatenate([qdot, vdot, wdot, zdot], axis=-1)

    def vector_field(self, t, x) -> np.ndarray:
        """:math:`\\dot X` of the actuated loop, ``x`` shape (..., n) -> (..., n)."""
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (self.n_states,):
            raise MmctlInputError("x", f"expected shape (..., {self.n_states}), got {x.shape}")
        return self._rhs(t, x)

    # -- signals ------------------------------------------------------------------
    def _domain_single(self, x) -> tuple:
        return self.loop._domain_single(x)

    def controller_signals(self, x, t=None):
        """The controller's signals at the plain part of ``x`` (its ``tau`` is the command, not what is applied)."""
        x = np.asarray(x, dtype=float)
        return self.loop.controller_signals(x[..., : self.loop.n_states], t)

    def applied_force(self, x) -> np.ndarray:
        """The generalized force the plant receives, (..., 4)."""
        x = np.asarray(x, dtype=float)
        nb = self.loop.n_states
        xb, z = x[..., :nb], x[..., nb:]
        c = self.command(xb)
        a = self.dynamics.output(z, c)
        if self.point == "linearized":
            a = model.preliminary_feedback(xb[..., :5], xb[..., 5:9], self.applied_tau(xb, a), self.loop.controller.params)
        if not self.loop.actuator.static_identity:
            a = self.loop.actuator.apply(a)
        return a

    def signals(self, t, x) -> dict:
        """The plain loop's named signals (``u1..u4``: the force the plant receives) and the actuator states."""
        x = np.asarray(x, dtype=float)
        nb = self.loop.n_states
        out = self.loop.signals(t, x[..., :nb])
        u = self.applied_force(x)
        for i in range(4):
            out[f"u{i + 1}"] = u[..., i]
        for i, name in enumerate(self.dynamics.state_names):
            out[name] = x[..., nb + i]
        return out

    def to_nlsys(self, *args, **kwargs):
        raise MmctlInputError("loop", "the python-control export covers the plain closed loop (ClosedLoop.to_nlsys)")
