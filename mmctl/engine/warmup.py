"""Compile the engine's kernels (numba, ``cache=True``) once per machine, and know whether that happened.

:func:`warm_up` runs one tiny compiled run of a PF1 ellipse loop and one field evaluation (plain and
with actuator dynamics), which compiles (or loads from the cache) the entry points
:func:`mmctl.engine.kernels.integrate_ensemble`, :func:`~mmctl.engine.kernels.rhs_one`,
:func:`~mmctl.engine.kernels.rhs_many`, :func:`~mmctl.engine.kernels.rhs_actuated_one`,
:func:`~mmctl.engine.kernels.rhs_actuated_many`, :func:`mmctl.engine.flow.flow_dop853` and
:func:`mmctl.engine.periodic_qr.qr_pass_kernel` (one periodic QR pass of two 3 x 3 factors).
(:mod:`mmctl.engine.cache` tells whether that happened and starts it in the background.)
"""

from __future__ import annotations

__all__ = ["warm_up"]


def warm_up() -> None:
    """Compile (or load) the kernels by one 0.01 s run of a PF1 ellipse loop (and one 0.01 s orbit flow, plain and
    actuated, and one periodic QR pass)."""
    import numpy as np

    from mmctl import model, paths
    from mmctl.closedloop import ClosedLoop
    from mmctl.control.linear import Gains
    from mmctl.control.pathfollowing import PathFollowingController
    from mmctl.control.timing import constant_speed_timing
    from mmctl.engine.ensemble import integrate_compiled
    from mmctl.engine.field import CompiledField
    from mmctl.outputs import CurveOutput
    from mmctl.simulate import SimOptions

    params = model.RobotParams()
    ctrl = PathFollowingController(
        CurveOutput(paths.Ellipse(a=2.0, b=1.0, center=(1.0, 1.0))),
        Gains(F_t=[-25, -10], F_k=[-28], F_zeta=[-9, -6]), constant_speed_timing(1.0), params,
    )
    loop = ClosedLoop(plant=params, controller=ctrl)
    x0 = loop.initial_state([0.0, 0.785, 2.0, 2.0, 0.0])
    integrate_compiled(loop, x0, options=SimOptions(t_final=0.01))
    field = CompiledField(loop)
    field(0.0, x0)
    field(0.0, x0[None, :])
    from mmctl.engine.flow import orbit_flow

    orbit_flow(*field.flow_args(), np.arange(x0.size), x0, 0.01, x0, rtol=1e-6, atol=1e-6)
    from mmctl.actuation import ActuatedLoop, ActuatorChain, PadeDelay
    from mmctl.engine.field import ActuatedField
    from mmctl.ratelimit import RateLimiter

    actuated = ActuatedLoop(loop, ActuatorChain(PadeDelay(0.01, 2), RateLimiter(rate_max=100.0)))
    xa = actuated.augment(x0)
    field = ActuatedField(actuated)
    field(0.0, xa)
    field(0.0, xa[None, :])
    orbit_flow(*field.flow_args(), np.arange(xa.size), xa, 0.01, xa, rtol=1e-6, atol=1e-6)
    from mmctl.engine.periodic_qr import periodic_qr_pass

    periodic_qr_pass(np.stack([np.eye(3), 2.0 * np.eye(3)]), np.eye(3))
