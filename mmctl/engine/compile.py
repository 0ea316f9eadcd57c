"""From a :class:`~mmctl.closedloop.ClosedLoop` to the flat arrays the compiled kernels take.

:func:`compile_loop` returns a :class:`CompiledLoop`: integer ``flags`` (the structure: path,
output, variant, level, timing law, matched, offsets) and float ``params`` (robot parameters of
plant and controller model, gains, exosystem, curve coefficients, projection grid).  Two loops
with equal ``flags`` can be integrated in one ensemble call with their ``params`` stacked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mmctl import paths
from mmctl.control.adaptive import AdaptiveCircleController, AdaptiveConvexController, LeastSquaresLaw, ProjectionLaw
from mmctl.closedloop import ClosedLoop
from mmctl.control.pathfollowing import PathFollowingController
from mmctl.engine import kernels as K
from mmctl.errors import MmctlInputError
from mmctl.outputs import CircleOutput, CurveOutput, OsculatingOutput

__all__ = ["CompiledLoop", "compile_loop", "compile_actuator", "curve_reach", "supports"]

#: Safety factor applied to a sampled (Federer) reach estimate.
_REACH_SAFETY = 0.8


@dataclass(frozen=True, eq=False)
class CompiledLoop:
    """A closed loop as the compiled kernels see it.

    Attributes
    ----------
    flags : ndarray of int64, shape (16,)
        Structure (``mmctl.engine.kernels.F_*``).
    params : ndarray of float64, shape (P,)
        Parameters (``mmctl.engine.kernels.P_*`` and the offsets in ``flags``).
    n_states : int
        9 + r.
    """

    flags: np.ndarray
    params: np.ndarray
    n_states: int

    @property
    def structure(self) -> tuple:
        """Hashable structure key: loops with equal keys share one compiled ensemble call."""
        return tuple(int(v) for v in self.flags) + (self.params.size,)


_CURVES = (paths.Circle, paths.Ellipse, paths.FourierCurve, paths.SplineCurve)


def _why_not(loop) -> tuple[str, str] | None:
    """``(field, reason)`` when :func:`compile_loop` cannot compile ``loop`` (so its runs are not
    compiled), else None."""
    if not isinstance(loop, ClosedLoop):
        # an ActuatedLoop (rate limit, Padé delay): the run kernels (integrate_ensemble) do not carry
        # actuator states; its vector field has its own kernel (rhs_actuated, mmctl.engine.field.ActuatedField)
        return "actuators", (f"runs of an {type(loop).__name__} (actuator dynamics: rate limit or delay) are not "
                             "compiled (its vector field at the point 'input' is: ActuatedField)")
    ctrl = loop.controller
    if loop.adaptive:
        if not isinstance(ctrl, AdaptiveCircleController):
            return "controller.kind", f"controller {ctrl.name!r} has no compiled kernel"
        sensor = loop.sensor
        if not isinstance(sensor.curve, _CURVES):
            return "path.kind", f"path {type(sensor.curve).__name__} has no compiled kernel (circle, ellipse, fourier, spline have)"
        return None
    if not isinstance(ctrl, PathFollowingController):
        return "controller.kind", f"controller {ctrl.name!r} has no compiled kernel"
    out = ctrl.output_map
    if not isinstance(out, (CircleOutput, CurveOutput, OsculatingOutput)):
        return "controller.kind", f"output map {type(out).__name__} has no compiled kernel"
    if not isinstance(out, CircleOutput) and not isinstance(out.curve, _CURVES):
        return "path.kind", f"path {type(out.curve).__name__} has no compiled kernel (circle, ellipse, fourier, spline have)"
    return None


def supports(loop) -> bool:
    """True when :func:`compile_loop` can compile ``loop``."""
    return _why_not(loop) is None


def _federer_reach(curve, m: int) -> float:
    """Reach of a closed curve by Federer's formula on ``m`` samples, times a safety factor.

    .. math:: \\operatorname{reach} = \\inf_{x \\ne y} \\frac{\\|y - x\\|^2}{2\\,|\\langle \\nu(x), y - x\\rangle|}

    (Federer 1959, Thm. 4.18), together with the smallest radius of curvature on a 4x finer grid.
    """
    lam = np.arange(m) * (2.0 * np.pi / m)
    s0, s1 = curve.derivatives(lam)[:2]
    speed = np.hypot(s1[:, 0], s1[:, 1])
    nu = np.stack([s1[:, 1], -s1[:, 0]], axis=-1) / speed[:, None]
    best = math.inf
    block = 256
    for i0 in range(0, m, block):
        d = s0[None, :, :] - s0[i0 : i0 + block, None, :]  # (b, m, 2)
        num = np.einsum("bmi,bmi->bm", d, d)
        den = 2.0 * np.abs(np.einsum("bi,bmi->bm", nu[i0 : i0 + block], d))
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where((num > 0.0) & (den > 0.0), num / den, np.inf)
        best = min(best, float(ratio.min()))
    fine = np.arange(4 * m) * (2.0 * np.pi / (4 * m))
    kappa = np.abs(curve.curvature(fine))
    best = min(best, 1.0 / float(kappa.max()))
    return _REACH_SAFETY * best


_REACH_CACHE: dict = {}


def curve_reach(curve) -> float:
    """A lower bound of the reach of ``curve`` (distance from the curve to its medial axis closure).

    Circle: r.  Ellipse: :math:`\\min(a,b)^2/\\max(a,b)` (the smallest radius of curvature;
    half the smallest double-normal, b, is larger).  Fourier and spline curves: Federer's
    formula on samples, times 0.8 (cached per curve object).
    """
    if isinstance(curve, paths.Circle):
        return float(curve.radius)
    if isinstance(curve, paths.Ellipse):
        a, b = curve.a, curve.b
        return min(a, b) ** 2 / max(a, b)
    key = id(curve)
    hit = _REACH_CACHE.get(key)
    if hit is not None and hit[0] is curve:
        return hit[1]
    m = max(1024, 4 * curve._grid.lam.size)
    value = _federer_reach(curve, min(m, 4096))
    _REACH_CACHE[key] = (curve, value)
    return value


def _curve_block(curve):
    """``(kind, n, coefficients)`` of a curve for :func:`mmctl.engine.kernels.curve_d0123`."""
    if isinstance(curve, paths.Circle):
        return K.CURVE_CIRCLE, 0, [curve.radius, curve.center[0], curve.center[1]]
    if isinstance(curve, paths.Ellipse):
        co, si = math.cos(curve.angle), math.sin(curve.angle)
        return K.CURVE_ELLIPSE, 0, list(curve._Af) + [curve.center[0], curve.center[1], curve.a, curve.b, co, si]
    if isinstance(curve, paths.FourierCurve):
        n = len(curve.x_cos)
        return K.CURVE_FOURIER, n, list(curve.x_cos) + list(curve.x_sin) + list(curve.y_cos) + list(curve.y_sin)
    if isinstance(curve, paths.SplineCurve):
        n = len(curve.waypoints)
        seg = np.asarray(curve._coef).transpose(1, 0, 2).reshape(n, 8)
        return K.CURVE_SPLINE, n, list(np.asarray(curve._knots, dtype=float)) + list(seg.ravel())
    raise MmctlInputError("path.kind", f"no compiled kernel for {type(curve).__name__}")


def _grid_block(curve):
    G = curve._grid
    wrap = np.append(np.arange(G.lam.size), 0)
    s, ds = G.sigma[wrap], G.dsigma[wrap]
    return G.lam.size, np.concatenate([s[:, 0], s[:, 1], ds[:, 0], ds[:, 1], G.sq[wrap], G.sd[wrap]])


def _robot(p):
    return [p.l1, p.l2, p.mb, p.m1, p.m2, p.Iz]


def _estimator_block(est) -> np.ndarray:
    """``gamma (9), beta, r_min, forgetting, p_max`` of an adaptive law (Sec. 4.1 and variants)."""
    block = np.zeros(13)
    if isinstance(est, LeastSquaresLaw):
        block[9], block[11], block[12] = est.beta, est.forgetting, est.p_max
    else:
        block[:9] = np.asarray(est.gamma, dtype=float).ravel()
        block[9] = est.beta
        if isinstance(est, ProjectionLaw):
            block[10] = est.r_min
    return block


def _noise_block(sensor, horizon) -> tuple[int, np.ndarray]:
    """``(K, [period, n_0, ..., n_{K-1}])`` of the sensor's seeded noise up to ``horizon``."""
    if not sensor.noisy:
        return 0, np.zeros(1)
    if horizon is None:
        raise MmctlInputError("sim.t_final", "a noisy sensor needs the horizon of the run to pre-draw its noise")
    K = int(math.ceil(float(horizon) / sensor.period)) + 3
    samples = sensor.noise_samples(np.arange(K))
    return K, np.concatenate([[sensor.period], samples.ravel()])


def compile_loop(loop, horizon: float | None = None) -> CompiledLoop:
    """Pack ``loop`` into the flags and parameter array of the compiled kernels.

    Parameters
    ----------
    loop : ClosedLoop
        PF1 (circle closed form or any curve, both variants, both levels) or PF2, position
        or velocity timing, plant equal to or different from the controller's model; or an
        adaptive controller of Ch. 4 (circle / convex, gradient / projection / least-squares
        law, estimated or algebraic radius) with a continuous or sample-and-hold sensor (noise-free
        or noisy); a static actuator (gain, saturation) on any of them.
    horizon : float, optional
        End of the run [s]: a noisy sensor's samples are pre-drawn up to it (required then).

    Returns
    -------
    CompiledLoop

    Raises
    ------
    MmctlInputError
        Naming the field that has no compiled kernel (``controller.kind``, ``path.kind``), or
        ``sim.t_final`` for a noisy sensor without ``horizon``.
    """
    why = _why_not(loop)
    if why is not None:
        raise MmctlInputError(*why)
    ctrl = loop.controller
    timing = ctrl.timing
    flags = np.zeros(K.F_LEN, dtype=np.int64)
    head = np.zeros(K.P_HEAD)
    head[K.P_PLANT : K.P_PLANT + 6] = _robot(loop.plant)
    head[K.P_CTRL : K.P_CTRL + 6] = _robot(ctrl.params)
    head[K.P_FT : K.P_FT + 2] = ctrl.gains.F_t
    fk = list(ctrl.gains.F_k)
    head[K.P_FK : K.P_FK + len(fk)] = fk
    head[K.P_FZ : K.P_FZ + 8] = np.asarray(ctrl.gains.F_zeta, dtype=float).ravel()
    head[K.P_CENTROID : K.P_CENTROID + 2] = loop.curve_centroid
    actuator = loop.actuator
    if not actuator.static_identity:
        # Actuator.apply after (2.27); the loop is then not matched (ClosedLoop._matched)
        flags[K.F_ACTUATED] = 1
        head[K.P_ACT_GAIN : K.P_ACT_GAIN + 4] = actuator.gain
        head[K.P_ACT_UMAX : K.P_ACT_UMAX + 4] = actuator.u_max
    if loop.sensor is not None and loop.sensor.hold > 0:
        flags[K.F_HOLD] = 1
        head[K.P_HOLD] = loop.sensor.hold
    flags[K.F_TIMING] = K.TIMING_VELOCITY if loop.velocity_tracking else K.TIMING_POSITION
    flags[K.F_MATCHED] = 1 if loop.matched else 0
    r = timing.dim
    flags[K.F_R] = r
    flags[K.F_NSTATE] = 9 + r
    exo = np.concatenate([timing.S.ravel(), timing.Q, timing.Q @ timing.S, timing.Q @ timing.S @ timing.S])
    blocks = [head]
    offset = K.P_HEAD
    flags[K.F_OFF_EXO] = offset
    blocks.append(exo)
    offset += exo.size
    if loop.adaptive:
        flags[K.F_CTRL] = K.CTRL_ADAPTIVE_CONVEX if isinstance(ctrl, AdaptiveConvexController) else K.CTRL_ADAPTIVE_CIRCLE
        est = ctrl.estimator
        flags[K.F_EST] = (K.EST_LEAST_SQUARES if isinstance(est, LeastSquaresLaw)
                          else K.EST_PROJECTION if isinstance(est, ProjectionLaw) else K.EST_GRADIENT)
        flags[K.F_RADIUS] = 1 if ctrl.radius == "algebraic" else 0
        flags[K.F_OFF_EST] = offset
        blocks.append(_estimator_block(est))
        offset += 13
        n_noise, noise = _noise_block(loop.sensor, horizon)
        flags[K.F_NNOISE] = n_noise
        flags[K.F_OFF_NOISE] = offset
        blocks.append(noise)
        offset += noise.size
        out = None
        curve = loop.sensor.curve  # the TRUE path: the sensors project on it
    else:
        out = ctrl.output_map
        curve = None if isinstance(out, CircleOutput) else out.curve
    if curve is None:
        flags[K.F_OUT] = K.OUT_CIRCLE
        flags[K.F_CURVE] = K.CURVE_NONE
        head[K.P_CIRC_R] = out.radius
        head[K.P_CIRC_R + 1 : K.P_CIRC_R + 3] = out.center
        head[K.P_ORIENT] = 1.0
    else:
        flags[K.F_OUT] = K.OUT_OSCULATING if isinstance(out, OsculatingOutput) else K.OUT_CURVE
        if isinstance(out, CurveOutput):
            flags[K.F_VARIANT] = 1 if out.thesis_330 else 0
            flags[K.F_LEVEL] = 0 if out.level == "implicit" else 1
        kind, n, coef = _curve_block(curve)
        flags[K.F_CURVE] = kind
        flags[K.F_NC] = n
        flags[K.F_OFF_CURVE] = offset
        blocks.append(np.asarray(coef, dtype=float))
        offset += len(coef)
        ngrid, grid = _grid_block(curve)
        flags[K.F_NGRID] = ngrid
        flags[K.F_OFF_GRID] = offset
        blocks.append(grid)
        offset += grid.size
        flags[K.F_CONVEX] = 1 if curve.is_strictly_convex() else 0
        geom = curve._geom
        head[K.P_ORIENT] = float(geom.orientation)
        head[K.P_REACH] = curve_reach(curve)
        head[K.P_GAPTOL] = 1e-9 * geom.scale
        head[K.P_SEP] = 1e-6 * geom.scale
    params = np.ascontiguousarray(np.concatenate(blocks), dtype=np.float64)
    n = 9 + r + (ctrl.estimator.n_states if loop.adaptive else 0)
    flags[K.F_NSTATE] = n
    return CompiledLoop(flags=flags, params=params, n_states=n)


def _actuator_stages(dynamics) -> list:
    """The stages of an actuator model in series order: ``[(kind, params, n per channel, n states)]``."""
    from mmctl.actuation import ActuatorChain, PadeDelay
    from mmctl.ratelimit import RateLimiter

    if isinstance(dynamics, ActuatorChain):
        return _actuator_stages(dynamics.first) + _actuator_stages(dynamics.second)
    if isinstance(dynamics, PadeDelay):
        A, B, C, D = dynamics.matrices()
        n = dynamics.order
        return [(K.ACT_LTI, np.concatenate([np.asarray(A, dtype=float).ravel(), B, C, [D]]), n, 4 * n)]
    if isinstance(dynamics, RateLimiter):
        prm = np.concatenate([[dynamics.bandwidth], dynamics._r, dynamics._u, np.asarray(dynamics._limited, dtype=float)])
        return [(K.ACT_RATE, prm, 1, 4)]
    raise MmctlInputError("actuators", f"actuator dynamics {type(dynamics).__name__} have no compiled kernel "
                          "(PadeDelay, RateLimiter and their ActuatorChain have)")


def compile_actuator(dynamics, offset: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Pack actuator dynamics (:mod:`mmctl.actuation`) into the flags and parameters that
    :func:`mmctl.engine.kernels.rhs_actuated` reads after the plain loop's (``flags[F_LEN:]``,
    ``prm[offset:]``).

    Parameters
    ----------
    dynamics : PadeDelay, RateLimiter or ActuatorChain (of these, nested)
    offset : int
        Where ``aprm`` starts in the kernel's parameter array (the plain loop's ``params.size``).

    Returns
    -------
    aflags : ndarray of int64, shape (1 + 4 k,)
        ``k`` stages, then per stage its kind (``ACT_LTI``, ``ACT_RATE``), the offset of its
        parameters (``offset`` + its place in ``aprm``), the offset of its states in the actuator state, its states per channel.
    aprm : ndarray of float64
        The stages' parameters (see :func:`mmctl.engine.kernels.actuator_stage`).

    Raises
    ------
    MmctlInputError
        ``actuators``: another actuator model (it keeps the numpy field).
    """
    stages = _actuator_stages(dynamics)
    offset = int(offset)
    aflags = np.zeros(1 + K.A_STRIDE * len(stages), dtype=np.int64)
    aflags[0] = len(stages)
    blocks, z_offset = [], 0
    for s, (kind, prm, n, n_states) in enumerate(stages):
        b = 1 + K.A_STRIDE * s
        aflags[b : b + 4] = kind, offset, z_offset, n
        blocks.append(np.asarray(prm, dtype=float))
        offset += blocks[-1].size
        z_offset += n_states
    if z_offset != int(dynamics.n_states):
        raise MmctlInputError("actuators", f"the stages carry {z_offset} states, the model {dynamics.n_states}")
    aprm = np.ascontiguousarray(np.concatenate(blocks) if blocks else np.zeros(1), dtype=np.float64)
    return aflags, aprm
