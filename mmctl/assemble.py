"""From a validated scenario (data) to the objects that compute: path, controller, closed loop.

This is the only place that knows how scenario sections map onto library objects;
:func:`mmctl.run.run_scenario` calls :func:`build_closed_loop` and simulates the loop once.
"""

from __future__ import annotations

import math

from dataclasses import asdict

from mmctl import paths
from mmctl.closedloop import Actuator, ClosedLoop
from mmctl.control.linear import Gains
from mmctl.control.pathfollowing import PathFollowingController
from mmctl.control.timing import PositionTiming, VelocityTiming
from mmctl.errors import MmctlInputError
from mmctl.model import RobotParams
from mmctl.outputs import CircleOutput, CurveOutput, OsculatingOutput
from mmctl.simulate import SimOptions

__all__ = ["build_path", "build_controller", "build_estimator", "build_adaptive_controller", "build_sensor", "build_closed_loop", "pade_loop", "DELAY_MODELS", "sim_options", "initial_state"]


def _robot(section, prefix) -> RobotParams:
    try:
        return RobotParams(**asdict(section))
    except MmctlInputError as exc:
        raise MmctlInputError(exc.field.replace("robot", prefix, 1), exc.message) from None


def build_path(section):
    """The :class:`mmctl.paths.ClosedCurve` described by a scenario's ``[path]`` table."""
    kind = section.kind
    if kind == "circle":
        return paths.Circle(radius=section.radius, center=tuple(section.center))
    if kind == "ellipse":
        return paths.Ellipse(a=section.a, b=section.b, center=tuple(section.center), angle=section.angle or 0.0)
    if kind == "spline":
        if section.waypoints is not None:
            return paths.SplineCurve(waypoints=section.waypoints)
        return paths.SplineCurve.from_csv(section.file)
    if kind == "fourier":
        return paths.FourierCurve(x_cos=section.x_cos, x_sin=section.x_sin, y_cos=section.y_cos, y_sin=section.y_sin)
    raise MmctlInputError("path.kind", f"unknown path kind {kind!r}")


def build_timing(section):
    """The timing law of a scenario's ``[timing]`` table, Eqs. (3.6)/(3.21)."""
    cls = PositionTiming if section.kind == "position" else VelocityTiming
    return cls(S=section.S, Q=section.Q, w0=section.w0)


def build_controller(scenario) -> PathFollowingController:
    """PF1 or PF2 with the controller's nominal robot model, gains and timing law.

    PF1 on a circle with ``variant = "exact"`` uses the closed form (3.25)/(3.26); on any
    other curve, or with ``variant = "thesis-3.30"``, the projection-based output.
    """
    curve = build_path(scenario.path)
    ctrl = scenario.controller
    if ctrl.kind == "pf2":
        output_map = OsculatingOutput(curve)
    elif ctrl.kind in ("adaptive-circle", "adaptive-convex"):
        return build_adaptive_controller(scenario)
    elif ctrl.kind == "pf1":
        variant = ctrl.variant or "exact"
        level = ctrl.level or ("implicit" if curve.has_implicit else "distance")
        if isinstance(curve, paths.Circle) and variant == "exact":
            # level implicit and distance coincide for a circle (s = ||p - c|| - r)
            output_map = CircleOutput(radius=curve.radius, center=tuple(curve.center))
        else:
            output_map = CurveOutput(curve, variant=variant, level=level)
    else:
        raise MmctlInputError("controller.kind", f"unknown controller kind {ctrl.kind!r}; expected pf1 or pf2")
    g = scenario.gains
    gains = Gains(F_t=g.F_t, F_k=g.F_k, F_zeta=g.F_zeta, allow_unstable=g.allow_unstable)
    return PathFollowingController(
        output_map=output_map,
        gains=gains,
        timing=build_timing(scenario.timing),
        params=_robot(scenario.controller_robot, "controller_robot"),
    )


def build_estimator(section):
    """The adaptive law of a scenario's ``[estimator]`` table (Sec. 4.1 and its variants)."""
    from mmctl.control.adaptive import GradientLaw, LeastSquaresLaw, ProjectionLaw

    if section.kind == "gradient":
        return GradientLaw(gamma=section.gamma, beta=section.beta, omega0=section.omega0)
    if section.kind == "projection":
        return ProjectionLaw(gamma=section.gamma, beta=section.beta, omega0=section.omega0, r_min=section.r_min)
    if section.kind == "least-squares":
        return LeastSquaresLaw(beta=section.beta, omega0=section.omega0, p0=section.p0,
                               forgetting=section.forgetting, p_max=section.p_max)
    raise MmctlInputError("estimator.kind", f"unknown estimator kind {section.kind!r}")


def build_adaptive_controller(scenario):
    """The adaptive controller of Sec. 4.2 (``adaptive-circle``) or Sec. 4.3 (``adaptive-convex``)."""
    from mmctl.control.adaptive import AdaptiveCircleController, AdaptiveConvexController

    cls = AdaptiveConvexController if scenario.controller.kind == "adaptive-convex" else AdaptiveCircleController
    g = scenario.gains
    return cls(
        estimator=build_estimator(scenario.estimator),
        gains=Gains(F_t=g.F_t, F_k=g.F_k, F_zeta=g.F_zeta, allow_unstable=g.allow_unstable),
        timing=build_timing(scenario.timing),
        params=_robot(scenario.controller_robot, "controller_robot"),
        radius=scenario.estimator.radius,
    )


def build_sensor(scenario, curve=None):
    """The path sensor (Assumptions 4.1/4.2) on the TRUE path of a scenario, or None for PF1/PF2."""
    if scenario.sensor is None:
        return None
    from mmctl.sensors import PathSensor, SampleTable

    s = scenario.sensor
    curve = build_path(scenario.path) if curve is None else curve
    if scenario.controller.kind == "adaptive-convex":
        curve.require_strictly_convex("path")
    return PathSensor(
        curve=curve, noise_std=s.noise_std, rate_noise_std=s.rate_noise_std, hold=s.hold, noise_dt=s.noise_dt,
        seed=s.seed, table=SampleTable(s.hold) if s.hold > 0 else None,
    )


#: What :func:`build_closed_loop` may do with an ``[actuators] delay``.
DELAY_MODELS = (None, "pade", "history")


def build_closed_loop(scenario, *, delay_model: str | None = None):
    """The closed loop of a scenario: plant ``[robot]`` + controller (nominal ``[controller_robot]``) [+ sensor]
    [+ the ``[actuators]`` gain and saturation, :class:`mmctl.closedloop.Actuator`].

    The static actuator delivers :math:`u_a = \\operatorname{sat}_{u_{max}}(k \\odot u)` in place of the
    preliminary feedback's force :math:`u` (2.27) (:meth:`mmctl.closedloop.Actuator.apply`, used where the
    plant's forward dynamics (2.17) take the force): ``[actuators] gain`` is :math:`k`, ``u_max`` the
    saturation.

    With a finite ``[actuators] rate_max`` the loop is an :class:`mmctl.actuation.ActuatedLoop`: the
    rate limit is modelled as a first-order actuator of bandwidth ``rate_bandwidth`` whose slew is
    clipped, tracking the saturated command (:class:`mmctl.ratelimit.RateLimiter`, at the physical
    input u (2.27)), followed by the gain and saturation; its state holds the four delivered forces.

    Parameters
    ----------
    scenario : Scenario
    delay_model : {None, "pade", "history"}
        What to do with an ``[actuators] delay`` :math:`d > 0`, which the vector field (no history)
        cannot hold.  ``None``: refuse it (:class:`MmctlInputError` naming ``actuators.delay``; simulate
        the delay-differential loop with :func:`mmctl.delay.simulate_delay`, or ask for ``"pade"``);
        ``"pade"``: return ``ActuatedLoop(loop, PadeDelay(d, delay_order), point="input")``, the
        [n/n] Padé approximant of :math:`e^{-sd}` on each physical input (:class:`mmctl.actuation.PadeDelay`),
        followed by the gain and saturation; ``"history"``: the plain loop, the delay left to the
        caller's delay-differential simulation (:func:`mmctl.delay.simulate_delay_result`, as
        :func:`mmctl.run.run_scenario` does).  Without a delay all give the plain loop.

    Returns
    -------
    ClosedLoop or ActuatedLoop
    """
    if delay_model not in DELAY_MODELS:
        raise MmctlInputError("delay_model", f"expected None, 'pade' or 'history', got {delay_model!r}")
    act = getattr(scenario, "actuators", None)
    if act is None:
        actuator = Actuator()
    else:
        try:
            actuator = Actuator(u_max=act.u_max, gain=act.gains)
        except MmctlInputError as exc:
            raise MmctlInputError(exc.field.replace("actuator", "actuators", 1), exc.message) from None
    loop = ClosedLoop(plant=_robot(scenario.robot, "robot"), controller=build_controller(scenario), sensor=build_sensor(scenario),
                      actuator=actuator)
    delay = 0.0 if act is None else act.delay_value
    if delay > 0:
        if delay_model is None:
            raise MmctlInputError(
                "actuators.delay", f"an input delay of {delay:g} s is not part of the closed-loop vector field (it has no "
                "history): `mmctl simulate` runs the delay-differential loop (run_scenario(..., delay_model='history')), "
                "build_closed_loop(scenario, delay_model='pade') its Padé approximation; the delay margin: mmctl margins "
                "--delay input; continuation in it: mmctl continue --param actuators.delay")
    limiter = None
    if act is not None and any(math.isfinite(r) for r in act.rate_max):
        from mmctl.ratelimit import RateLimiter

        limiter = RateLimiter(rate_max=act.rate_max, bandwidth=act.rate_bandwidth, u_max=act.u_max)
    if delay > 0 and delay_model == "pade":
        return pade_loop(loop, delay, act.pade_order, after=limiter)
    if limiter is not None:
        from mmctl.actuation import ActuatedLoop

        return ActuatedLoop(loop, limiter, point="input")
    return loop


def pade_loop(loop: ClosedLoop, delay: float, order: int, *, after=None):
    """``ActuatedLoop(loop, PadeDelay(delay, order), point="input")``: the [n/n] Padé approximant of the
    input delay :math:`e^{-s d}` on the physical force :math:`u` (2.27), before the loop's static actuator.

    ``delay = 0`` gives inert filter states (:class:`mmctl.actuation.PadeDelay`): the same state layout
    as any other delay (a family in the delay keeps its dimension).
    """
    from mmctl.actuation import ActuatedLoop, PadeDelay

    try:
        dynamics = PadeDelay(float(delay), int(order))
    except MmctlInputError as exc:
        name = "actuators.delay_order" if "order" in exc.field else "actuators.delay"
        raise MmctlInputError(name, exc.message) from None
    if after is not None:  # the delayed command drives the rate limiter (mmctl.actuation.ActuatorChain)
        from mmctl.actuation import ActuatorChain

        dynamics = ActuatorChain(dynamics, after)
    return ActuatedLoop(loop, dynamics, point="input")


def sim_options(scenario) -> SimOptions:
    """:class:`SimOptions` from a scenario's ``[sim]`` table."""
    s = scenario.sim
    budgets = {}
    if getattr(s, "max_rhs_evals", None) is not None:
        budgets["max_rhs_evals"] = s.max_rhs_evals
    if getattr(s, "max_wall_time", None) is not None:
        budgets["max_wall_time"] = s.max_wall_time
    return SimOptions(
        t_final=s.t_final, method=s.method, rtol=s.rtol, atol=s.atol, max_step=s.max_step,
        dt_output=s.dt_output, det_min=s.det_min, margin_min=s.margin_min, **budgets,
    )


def initial_state(scenario, loop: ClosedLoop):
    """Closed-loop initial state :math:`(q_0, v_0, w_0)` of a scenario."""
    return loop.initial_state(scenario.initial.q, scenario.initial.v)
