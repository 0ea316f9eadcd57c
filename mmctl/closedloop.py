"""The closed loop as one system: plant + preliminary feedback + path-following controller.

State :math:`x = (q, v, w)` with :math:`q \\in \\mathbb{R}^5` (2.29's configuration),
:math:`v \\in \\mathbb{R}^4` (pseudo-velocities) and the controller's own state
:math:`w` (for PF1/PF2 the timing law's exosystem state, (3.6a)).  A controller
subclasses :class:`mmctl.control.protocol.Controller` (its numbered contract says what it
provides).  The vector field is

.. math::
    \\dot q = G(q) v, \\qquad
    \\dot v = M(q)^{-1}\\big(u + u_d - m(q, v)\\big), \\qquad
    \\dot w = S w,

    u = \\hat m(q, v) + \\hat M(q)\\,\\tau(q, v, w) \\qquad \\text{(2.27), (3.10)}

where :math:`M, m` use the PLANT's parameters and :math:`\\hat M, \\hat m, \\tau` the
CONTROLLER's nominal ones (model mismatch), and :math:`u_d` is an optional
generalized-force disturbance input (zero in simulations; it gives the python-control
export an input channel for linearization).

Two evaluations of the same field: :meth:`ClosedLoop.vector_field` (public; checks the
state's shape, broadcasts over batches) and :meth:`ClosedLoop._rhs` (private fast path
for integrators: no checks; with matched parameters it uses :math:`\\dot v = \\tau`,
which is what (2.27) makes of the plant, instead of solving with :math:`M`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mmctl import model
from mmctl.control.pathfollowing import ControlSignals, PathFollowingController
from mmctl.control.protocol import Controller, KnownPathController, SensedController
from mmctl.errors import MmctlInputError
from mmctl.outputs import CircleOutput, KnownPathOutput

__all__ = ["ClosedLoop", "Actuator", "STATE_NAMES_QV"]

#: Names of the robot part of the state, in order (timeseries column names).
STATE_NAMES_QV = ("theta1", "theta2", "xb", "yb", "thetah", "dtheta1", "dtheta2", "v", "dthetah")


@dataclass(frozen=True)
class Actuator:
    """What stands between the preliminary feedback's force :math:`u` (2.27) and the plant.

    The applied force is :math:`u_a = \\operatorname{sat}_{u_{max}}(k \\odot u)` (per channel);
    the identity default changes nothing.  A pure input delay and a rate limit are not part of
    the vector field (they need a history or a state: see :mod:`mmctl.analysis.margins`); the
    fields are here so that one object describes the actuator.

    Parameters
    ----------
    gain : tuple of 4 float
        Per-channel input gain :math:`k` (1: nominal).
    delay : float
        Pure input delay [s] (0: none).
    u_max : tuple of 4 float
        Per-channel saturation (inf: none).
    rate_max : tuple of 4 float
        Per-channel rate limit [force/s] (inf: none).
    """

    gain: tuple = (1.0, 1.0, 1.0, 1.0)
    delay: float = 0.0
    u_max: tuple = (math.inf, math.inf, math.inf, math.inf)
    rate_max: tuple = (math.inf, math.inf, math.inf, math.inf)

    def __post_init__(self):
        for name in ("gain", "u_max", "rate_max"):
            value = getattr(self, name)
            vals = (float(value),) * 4 if isinstance(value, (int, float)) else tuple(float(v) for v in value)
            if len(vals) != 4 or any(math.isnan(v) for v in vals):
                raise MmctlInputError(f"actuator.{name}", f"expected 4 numbers (one per input), got {value!r}")
            if name != "gain" and any(v <= 0 for v in vals):
                raise MmctlInputError(f"actuator.{name}", f"must be positive (inf: no limit), got {value!r}")
            if name == "gain" and any(not math.isfinite(v) for v in vals):
                raise MmctlInputError("actuator.gain", f"must be finite, got {value!r}")
            object.__setattr__(self, name, vals)
        if not (self.delay >= 0 and math.isfinite(self.delay)):
            raise MmctlInputError("actuator.delay", f"must be >= 0 and finite, got {self.delay!r}")

    @property
    def identity(self) -> bool:
        """True when the actuator changes nothing."""
        return (self.gain == (1.0,) * 4 and self.delay == 0.0 and all(math.isinf(v) for v in self.u_max)
                and all(math.isinf(v) for v in self.rate_max))

    @property
    def static_identity(self) -> bool:
        """True when the static part (gain, saturation) changes nothing."""
        return self.gain == (1.0,) * 4 and all(math.isinf(v) for v in self.u_max)

    def apply(self, u) -> np.ndarray:
        """:math:`\\operatorname{sat}_{u_{max}}(k \\odot u)`, ``u`` shape (..., 4)."""
        ua = np.asarray(u, dtype=float) * np.asarray(self.gain)
        if not all(math.isinf(v) for v in self.u_max):
            lim = np.asarray(self.u_max)
            ua = np.clip(ua, -lim, lim)
        return ua


@dataclass(frozen=True)
class ClosedLoop:
    """Plant, preliminary feedback and controller as one autonomous system.

    Parameters
    ----------
    plant : RobotParams
        The robot being controlled.
    controller : mmctl.control.protocol.Controller
        PF1/PF2 (:class:`~mmctl.control.protocol.KnownPathController`) or an adaptive controller
        (:class:`~mmctl.control.protocol.SensedController`); carries its own nominal RobotParams
        (``controller.params``).
    sensor : mmctl.sensors.PathSensor, optional
        Path sensors of Assumptions 4.1/4.2, required by (and only used for) the sensed
        controllers (the adaptive controllers of Ch. 4): the field
        then measures the TRUE end effector (plant parameters) against the true path and
        passes the reading as a fourth argument to ``controller.tau``/``state_rate``/``evaluate``.
    """

    plant: model.RobotParams
    controller: PathFollowingController
    sensor: Any = None
    actuator: Actuator = Actuator()

    def __post_init__(self):
        if not isinstance(self.controller, Controller):
            raise MmctlInputError("controller", f"expected a mmctl.control.protocol.Controller, got {type(self.controller).__name__}")
        if not isinstance(self.actuator, Actuator):
            raise MmctlInputError("actuator", f"expected a mmctl.closedloop.Actuator, got {type(self.actuator).__name__}")
        if self.actuator.delay != 0.0 or not all(math.isinf(v) for v in self.actuator.rate_max):
            # not silently ignored: the vector field has no history and no actuator state
            raise MmctlInputError("actuator", "an input delay or a rate limit is not modelled by the closed-loop "
                                  "vector field (gain and saturation are)")
        # exactly linearized: the model is the plant and the actuator applies what (2.27) asks
        object.__setattr__(self, "_actuated", not self.actuator.static_identity)
        object.__setattr__(self, "_matched", self.plant == self.controller.params and not self._actuated)
        sensed = isinstance(self.controller, SensedController)
        if sensed and self.sensor is None:
            raise MmctlInputError("sensor", f"controller {self.controller.name!r} needs a path sensor (Assumption 4.1/4.2)")
        object.__setattr__(self, "_sensed", sensed)
        object.__setattr__(
            self,
            "_scalar_ok",
            isinstance(self.controller, KnownPathController) and isinstance(self.controller.output_map, KnownPathOutput),
        )

    # -- what the loop is -----------------------------------------------------------
    @property
    def adaptive(self) -> bool:
        """True when the controller estimates the path from a sensor (Ch. 4), False for PF1/PF2."""
        return bool(self.controller.adaptive)

    @property
    def known_path(self) -> bool:
        """True when the controller follows a known path with the scalar fast path (PF1/PF2)."""
        return self._scalar_ok

    @property
    def output_map(self):
        """The controller's output map (:class:`mmctl.outputs.OutputMap`; for the adaptive
        controllers the map of the initial estimate)."""
        return self.controller.output_map

    @property
    def curve(self):
        """The TRUE path (:class:`mmctl.paths.ClosedCurve`).

        The sensor's curve for the adaptive loops (their controller does not know the path),
        else the controller's (a :class:`mmctl.paths.Circle` for the closed-form circle output).
        """
        if self.sensor is not None:
            return self.sensor.curve
        return self.controller.output_map.curve

    @property
    def curve_centroid(self) -> np.ndarray:
        """A point inside the true path (for the winding number), shape (2,).

        The exact centre for the closed-form circle output, else the area centroid of the
        true curve sampled at 720 points.
        """
        if self.sensor is None and isinstance(self.controller.output_map, CircleOutput):
            return np.asarray(self.controller.output_map.center, dtype=float)
        lam = np.linspace(0.0, 2.0 * np.pi, 721)[:-1]
        pts = self.curve.derivatives(lam)[0]
        x, y = pts[:, 0], pts[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        cross = x * yn - xn * y
        area = cross.sum() / 2.0
        return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)

    @property
    def exosystem(self):
        """The timing law (:class:`~mmctl.control.timing.PositionTiming` or
        :class:`~mmctl.control.timing.VelocityTiming`): the exosystem (3.6a) and what it tracks."""
        return self.controller.timing

    @property
    def velocity_tracking(self) -> bool:
        """True when the timing law tracks a speed :math:`\\eta_2^{ref}` (3.21), False for position (3.6)."""
        return bool(self.controller.timing.tracks_velocity)

    @property
    def exact_timing(self) -> bool:
        """True when :math:`\\eta_2 = \\dot\\lambda^*` exactly (the closed-form circle, the exact projection):
        on the path :math:`\\lambda^*` then advances at the commanded rate."""
        return bool(self.controller.output_map.exact_timing) if self.known_path else False

    @property
    def nominal_rate(self) -> float | None:
        """:math:`\\dot\\lambda^*` the timing law asks for when it is a constant and tracked exactly, else None.

        :math:`Qw_0` for velocity tracking (3.21), :math:`QSw_0` for position tracking.
        """
        if not self.exact_timing:
            return None
        timing = self.controller.timing
        if timing.tracks_velocity:
            return float(timing.Q @ timing.w0)
        return float(timing.Q @ timing.S @ timing.w0)

    def with_robot(self, **params) -> "ClosedLoop":
        """The same loop with other robot parameters (e.g. ``l1=..., l2=...``) in the plant AND the
        controller's nominal model (the gains, timing law, path and sensor are kept)."""
        from dataclasses import replace

        plant = replace(self.plant, **params)
        controller = replace(self.controller, params=replace(self.controller.params, **params))
        return replace(self, plant=plant, controller=controller)

    def _domain_single(self, x) -> tuple:
        """``(det, margin, second_gap)`` at one state ``x`` (n,), plain floats (known-path loops only)."""
        return self.controller._domain_single(x[:5].tolist())

    def _measure(self, t, q, v):
        """Sensor reading of the TRUE end effector (plant parameters) at time ``t`` (None: noise-free)."""
        p = model.end_effector(q, self.plant)
        pdot = model.end_effector_velocity(q, v, self.plant)
        return self.sensor.measure(t, p, pdot)

    # -- layout -------------------------------------------------------------------
    @property
    def n_controller_states(self) -> int:
        """Dimension of the controller's own state (the exosystem's r for PF1/PF2)."""
        return self.controller.n_states

    @property
    def n_states(self) -> int:
        """9 + the controller's states."""
        return 9 + self.n_controller_states

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the state components (``w1..wr`` for the exosystem)."""
        return STATE_NAMES_QV + tuple(self.controller.state_names)

    @property
    def matched(self) -> bool:
        """True when the controller's nominal model equals the plant and the actuator's static part
        (gain, saturation) is the identity: the loop is exactly linearized (2.28)."""
        return self._matched

    def initial_state(self, q0, v0=None) -> np.ndarray:
        """Stack :math:`(q_0, v_0, w_0)` with the timing law's :math:`w_0`."""
        q0 = np.asarray(q0, dtype=float)
        v0 = np.zeros(q0.shape[:-1] + (4,)) if v0 is None else np.asarray(v0, dtype=float)
        w0 = np.broadcast_to(self.controller.initial_state, q0.shape[:-1] + (self.n_controller_states,))
        return np.concatenate([q0, v0, w0], axis=-1)

    def split(self, x):
        """``(q, v, w)`` views of a state array (..., 9 + r)."""
        return x[..., :5], x[..., 5:9], x[..., 9:]

    # -- dynamics -----------------------------------------------------------------
    def _plant_acceleration(self, q, v, tau, u_d=None):
        if self._matched and u_d is None:
            # (2.27) with exact knowledge turns the plant into vdot = tau (2.28)
            return tau
        u = model.preliminary_feedback(q, v, tau, self.controller.params)
        if self._actuated:
            u = self.actuator.apply(u)
        if u_d is not None:
            u = u + u_d
        return model.forward_dynamics(q, v, u, self.plant)

    def _rhs(self, t, x, u_d=None):
        """Fast path: the vector field without checks, ``x`` shape (..., n).

        One state (the integrators' case) goes through the controller's scalar kernel
        ``_tau_single`` (plain floats, no array overhead); under model mismatch the plant's
        acceleration is then solved with :math:`M(q)`.
        """
        if x.ndim == 1 and self._scalar_ok and (u_d is None or u_d.ndim == 1):
            q, v, w = x[:5].tolist(), x[5:9].tolist(), x[9:].tolist()
            tau = self.controller._tau_single(q, v, w)
            thh, vb = q[4], v[2]
            out = [v[0], v[1], math.cos(thh) * vb, math.sin(thh) * vb, v[3]]
            if u_d is not None and not u_d.any():
                u_d = None
            if self._matched and u_d is None:
                out.extend(tau)
            else:
                out.extend(self._plant_acceleration(x[:5], x[5:9], np.array(tau), u_d).tolist())
            out.extend(self.controller.timing._exosystem_rate_single(w))
            return np.array(out)
        q, v, w = x[..., :5], x[..., 5:9], x[..., 9:]
        if self._sensed:
            sensed = self._measure(t, q, v)
            tau, wdot = self.controller.tau_and_state_rate(q, v, w, sensed)
        else:
            tau = self.controller.tau(q, v, w)
            wdot = self.controller.state_rate(q, v, w)
        qdot = np.einsum("...ij,...j->...i", model.kinematic_matrix(q), v)
        vdot = self._plant_acceleration(q, v, tau, u_d)
        return np.concatenate([qdot, vdot, wdot], axis=-1)

    def vector_field(self, t, x, u_d=None) -> np.ndarray:
        """:math:`f(t, x)` of the closed loop, batched over leading axes.

        Parameters
        ----------
        t : float
            Time (the field is autonomous; kept for ODE-solver signatures).
        x : array_like, shape (..., 9 + r)
        u_d : array_like, shape (..., 4), optional
            Generalized-force disturbance added to the plant input.

        Returns
        -------
        ndarray, shape (..., 9 + r)
        """
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (self.n_states,):
            raise MmctlInputError("x", f"expected shape (..., {self.n_states}), got {x.shape}")
        if u_d is not None:
            u_d = np.asarray(u_d, dtype=float)
            if u_d.shape[-1:] != (4,):
                raise MmctlInputError("u_d", f"expected shape (..., 4), got {u_d.shape}")
        return self._rhs(t, x, u_d)

    # -- signals ------------------------------------------------------------------
    def controller_signals(self, x, t=None) -> ControlSignals:
        """The controller's signals (ξ, η, ζ, τ, λ*, distance, ...) at states ``x``.

        ``t`` matters only with a noisy or held sensor; ``None`` gives the noise-free reading
        (what the domain checks use: they do not depend on the measurement).
        """
        q, v, w = self.split(np.asarray(x, dtype=float))
        if self._sensed:
            return self.controller.evaluate(q, v, w, self._measure(t, q, v))
        return self.controller.evaluate(q, v, w)

    def signals(self, t, x) -> dict[str, np.ndarray]:
        """Named signals at states ``x`` (..., n): the columns of a timeseries.

        Keys: the state names, ``y1..y4``, ``xi1, xi2, eta1, eta2``, ``e1, e2``,
        ``reference``, ``lambda_star``, ``dist``, ``margin``, ``second_gap``,
        ``det_task``, ``tau1..tau4``, ``u1..u4`` (generalized forces applied to the plant).
        """
        x = np.asarray(x, dtype=float)
        q, v, _ = self.split(x)
        sig = self.controller_signals(x, t)
        u = model.preliminary_feedback(q, v, sig.tau, self.controller.params)
        if self._actuated:
            u = self.actuator.apply(u)  # the force the plant receives
        out = {"t": np.broadcast_to(np.asarray(t, dtype=float), x.shape[:-1])}
        for i, name in enumerate(self.state_names):
            out[name] = x[..., i]
        for i in range(4):
            out[f"y{i + 1}"] = sig.y[..., i]
        out["xi1"], out["xi2"] = sig.xi[..., 0], sig.xi[..., 1]
        out["eta1"], out["eta2"] = sig.eta[..., 0], sig.eta[..., 1]
        out["e1"], out["e2"] = sig.tracking_error[..., 0], sig.tracking_error[..., 1]
        out["reference"] = sig.reference
        out["lambda_star"] = sig.lam_star
        out["dist"] = sig.distance
        out["margin"] = sig.margin
        out["second_gap"] = sig.second_gap
        out["det_task"] = sig.det_task
        for i in range(4):
            out[f"tau{i + 1}"] = sig.tau[..., i]
        for i in range(4):
            out[f"u{i + 1}"] = u[..., i]
        for key, value in sig.extra.items():
            out[key] = np.broadcast_to(value, x.shape[:-1])
        return out

    # -- python-control export ----------------------------------------------------
    def to_nlsys(self, name: str = "mmctl_closed_loop", *, params: dict | None = None):
        """Export as a python-control ``NonlinearIOSystem`` (``ct.nlsys``), with robot parameters.

        Inputs ``ud1..ud4``: generalized-force disturbance :math:`u_d` (zero reproduces the
        nominal closed loop).  Outputs: ``y1..y4`` (2.29), ``xi1``, ``eta1`` and ``dist``.
        States: :attr:`state_names`.

        Parameters
        ----------
        name : str
        params : dict, optional
            Default values of the system's parameters, python-control style (they can be
            changed per simulation: ``ct.input_output_response(sys, T, U, x0, params={"mb": 7.0})``).
            The parameters are the robot's, :class:`mmctl.model.RobotParams` field names:
            ``l1, l2, mb, m1, m2, Iz`` are the PLANT's (the controller keeps its nominal
            model: a robustness sweep), ``nominal_l1 .. nominal_Iz`` the controller's model
            (sweep both for a matched loop).  Default: this loop's values.

        Returns
        -------
        control.NonlinearIOSystem
            Its ``params`` hold every parameter's default.

        Raises
        ------
        MmctlInputError
            For an unknown parameter name or a non-positive / non-finite value (field ``params``).

        Examples
        --------
        A parameter sweep of the base mass (the controller's model fixed)::

            sys = loop.to_nlsys()
            for mb in (4.0, 5.0, 7.0):
                resp = ct.input_output_response(sys, T, 0, x0, params={"mb": mb})
        """
        import dataclasses
        import math

        import control as ct

        fields = [f.name for f in dataclasses.fields(model.RobotParams)]
        names = fields + [f"nominal_{k}" for k in fields]
        defaults = {k: float(getattr(self.plant, k)) for k in fields}
        defaults.update({f"nominal_{k}": float(getattr(self.controller.params, k)) for k in fields})

        def checked(values) -> dict:
            values = dict(values or {})
            unknown = sorted(set(values) - set(names))
            if unknown:
                raise MmctlInputError("params", f"unknown parameter(s) {', '.join(map(repr, unknown))}; expected {', '.join(names)}")
            for k, v in values.items():
                if not isinstance(v, (int, float, np.floating, np.integer)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                    raise MmctlInputError("params", f"{k} must be a positive finite number, got {v!r}")
            return {k: float(v) for k, v in values.items()}

        defaults.update(checked(params))
        loops: dict = {}

        def loop_for(values):
            # python-control hands the merged parameters to every call: build each variant once
            merged = {**defaults, **checked(values)} if values else defaults
            key = tuple(merged[k] for k in names)
            loop = loops.get(key)
            if loop is None:
                if all(merged[k] == defaults[k] for k in names) and not params:
                    loop = self
                else:
                    plant = dataclasses.replace(self.plant, **{k: merged[k] for k in fields})
                    nominal = dataclasses.replace(self.controller.params, **{k: merged[f"nominal_{k}"] for k in fields})
                    loop = dataclasses.replace(self, plant=plant, controller=dataclasses.replace(self.controller, params=nominal))
                loops[key] = loop
            return loop

        def updfcn(t, x, u, params):
            return loop_for(params)._rhs(t, np.asarray(x, dtype=float), np.asarray(u, dtype=float))

        def outfcn(t, x, u, params):
            sig = loop_for(params).controller_signals(np.asarray(x, dtype=float))
            return np.concatenate([sig.y, [sig.xi[0], sig.eta[0], sig.distance]])

        return ct.nlsys(
            updfcn,
            outfcn,
            inputs=[f"ud{i + 1}" for i in range(4)],
            outputs=["y1", "y2", "y3", "y4", "xi1", "eta1", "dist"],
            states=list(self.state_names),
            name=name,
            params=dict(defaults),
        )
