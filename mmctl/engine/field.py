"""The compiled closed-loop vector field as a Python callable ``f(t, x)`` for SciPy-driven callers.

:func:`fast_field` is what the orbit transient, the shooting and the variational equations
call instead of ``ClosedLoop._rhs``: the compiled kernel (:func:`mmctl.engine.kernels.rhs_one`,
batches by :func:`~mmctl.engine.kernels.rhs_many`; for an :class:`mmctl.actuation.ActuatedLoop`
:func:`~mmctl.engine.kernels.rhs_actuated_one` / ``rhs_actuated_many``) when the loop has one
and the engine is enabled (:func:`engine_enabled`), else the loop's own numpy fast path.
"""

from __future__ import annotations

import os

import numpy as np

from mmctl.engine import kernels as K
from mmctl.engine.compile import compile_actuator, compile_loop, supports
from mmctl.errors import MmctlInputError

__all__ = ["CompiledField", "ActuatedField", "fast_field", "why_no_compiled_field", "compiled_nlsys", "engine_enabled",
           "ENGINES"]

#: Values of ``engine`` (and of the environment variable ``MMCTL_ENGINE``).
ENGINES = ("auto", "compiled", "numpy")


def engine_enabled(engine: str = "auto") -> bool:
    """Whether to take the compiled route.

    ``"compiled"``: yes (compiling in this process if numba's cache is cold);
    ``"numpy"``: no; ``"auto"`` (default, overridden by ``MMCTL_ENGINE``): yes when numba's
    on-disk cache holds the kernels, else no, and the compilation starts in a detached
    background process (``python -m mmctl.engine``), so that a first run on a fresh install
    costs no JIT time.
    """
    if engine not in ENGINES:
        raise MmctlInputError("engine", f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
    if engine == "auto":
        engine = os.environ.get("MMCTL_ENGINE", "auto") or "auto"
        if engine not in ENGINES:
            raise MmctlInputError("MMCTL_ENGINE", f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
    if engine != "auto":
        return engine == "compiled"
    from mmctl.engine.cache import cache_is_warm, warm_up_in_background

    if cache_is_warm():
        return True
    warm_up_in_background()
    return False


class CompiledField:
    """``f(t, x)`` of a closed loop by the compiled kernels.

    One state ``x`` (n,) goes through :func:`~mmctl.engine.kernels.rhs_one` with the previous
    :math:`\\lambda^*` as the projection's warm start; a batch (..., n) through
    :func:`~mmctl.engine.kernels.rhs_many` (``t`` a scalar or an array broadcasting to the batch).  A singular plant solve (model mismatch) raises
    ``numpy.linalg.LinAlgError``, as the numpy field does.
    """

    def __init__(self, loop):
        sensor = getattr(loop, "sensor", None)
        if sensor is not None and sensor.hold > 0:
            # the field of a sampled-data loop depends on the state at the last hold instant
            raise MmctlInputError("sensor.hold", "a sample-and-hold sensor makes the loop a sampled-data system: it has "
                                  "no vector field f(t, x) (simulate it with mmctl.simulate.simulate)")
        self.loop = loop
        self.compiled = compile_loop(loop)
        self._ws = np.zeros(8)

    def flow_args(self) -> tuple:
        """The compiled loop as the kernels' orbit flow takes it: ``(flags, params, actuated, ws)``.

        The first four arguments of :func:`mmctl.engine.flow.orbit_flow` (and of
        :func:`~mmctl.engine.flow.flow_dop853`): ``flags`` (int64) and ``params`` (float) the compiled
        loop's (``compiled.flags`` / ``compiled.params``; for an :class:`ActuatedField` the plain
        loop's followed by the actuator stages'), ``actuated`` False here (True for an
        :class:`ActuatedField`: its kernel is :func:`~mmctl.engine.kernels.rhs_actuated`), and ``ws``
        the field's workspace, shape (8,): ``ws[0:2]`` the projection's warm start (the previous
        :math:`\\lambda^*` and its flag), carried from call to call (the flow updates it in place, as
        a call of the field does), ``ws[2:4]`` a held sample's slot (unused: a held sensor has no
        field), ``ws[4:8]`` the disturbance :math:`u_d` (zero between calls).  The arrays are the
        field's own, not copies.
        """
        c = self.compiled
        return c.flags, c.params, False, self._ws

    # _one / _many: the kernels (ActuatedField overrides them).  The extra method call costs ~20-40 ns of a
    # ~2.6 us single-state call (timeit against binding the kernel in __init__, orbit-circle-l0.5): kept.
    def _one(self, t, x, ws):
        c = self.compiled
        return K.rhs_one(t, x, c.flags, c.params, ws)

    def _many(self, times, X, UD):
        c = self.compiled
        return K.rhs_many(times, X, c.flags, c.params, UD)

    def __call__(self, t, x, u_d=None):
        """:math:`f(t, x)`, or with a generalized-force disturbance ``u_d`` (..., 4) added to the plant
        input (as ``ClosedLoop._rhs(t, x, u_d)``)."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 1 and (u_d is None or np.ndim(u_d) == 1):
            ws = self._ws
            if u_d is not None:
                ws[4:8] = u_d
            try:
                ok, out = self._one(float(t), np.ascontiguousarray(x), ws)
            finally:
                ws[4:8] = 0.0
            if not ok:
                raise np.linalg.LinAlgError("Singular matrix")
            return out
        batch = np.broadcast_shapes(x.shape[:-1], np.shape(u_d)[:-1]) if u_d is not None else x.shape[:-1]
        flat = np.ascontiguousarray(np.broadcast_to(x, batch + x.shape[-1:]).reshape(-1, x.shape[-1]))
        times = np.ascontiguousarray(np.broadcast_to(np.asarray(t, dtype=float), batch).reshape(-1))
        ud = np.zeros((flat.shape[0], 4)) if u_d is None else np.ascontiguousarray(
            np.broadcast_to(np.asarray(u_d, dtype=float), batch + (4,)).reshape(-1, 4))
        x = flat.reshape(batch + x.shape[-1:])
        ok, out = self._many(times, flat, ud)
        if not ok.all():
            raise np.linalg.LinAlgError("Singular matrix")
        return out.reshape(x.shape)


class ActuatedField(CompiledField):
    """``f(t, x)`` of an :class:`mmctl.actuation.ActuatedLoop` (point ``"input"``) by the compiled kernels.

    The plain loop's parameters (:func:`~mmctl.engine.compile.compile_loop` of ``loop.loop``: its
    controller, plant, static actuator) and the actuator stages
    (:func:`~mmctl.engine.compile.compile_actuator`: :class:`~mmctl.actuation.PadeDelay`,
    :class:`~mmctl.ratelimit.RateLimiter`, their :class:`~mmctl.actuation.ActuatorChain`) go to
    :func:`mmctl.engine.kernels.rhs_actuated` (one state: ``rhs_actuated_one``, a batch:
    ``rhs_actuated_many``), the twin of ``ActuatedLoop._rhs``.  A disturbance ``u_d`` is added
    to the force the plant receives (after the static actuator), as for :class:`CompiledField`.

    Raises
    ------
    MmctlInputError
        ``actuator.point`` for the ``"linearized"`` point (its field stays numpy), ``actuators``
        for another actuator model, ``sensor.hold`` for a held sensor.
    """

    def __init__(self, loop):
        from mmctl.actuation import ActuatedLoop

        if not isinstance(loop, ActuatedLoop):
            raise MmctlInputError("loop", f"expected an mmctl.actuation.ActuatedLoop, got {type(loop).__name__}")
        if loop.point != "input":
            raise MmctlInputError("actuator.point", f"the compiled actuated field covers the point 'input', not {loop.point!r}")
        super().__init__(loop.loop)
        self.loop = loop
        c = self.compiled
        aflags, aprm = compile_actuator(loop.dynamics, offset=c.params.size)
        # the actuator's flags and parameters after the plain loop's (fewer arguments: a cheaper call)
        self.flags = np.ascontiguousarray(np.concatenate([c.flags, aflags]))
        self.params = np.ascontiguousarray(np.concatenate([c.params, aprm]))

    def flow_args(self) -> tuple:
        """``(flags, params, True, ws)``: the actuated loop's arrays (:meth:`CompiledField.flow_args`)."""
        return self.flags, self.params, True, self._ws

    def _one(self, t, x, ws):
        return K.rhs_actuated_one(t, x, self.flags, self.params, ws)

    def _many(self, times, X, UD):
        return K.rhs_actuated_many(times, X, self.flags, self.params, UD)


def _compiled_actuated(loop):
    """An :class:`ActuatedField` of ``loop`` when it has one, else None (no engine switch here)."""
    from mmctl.actuation import ActuatedLoop

    if not isinstance(loop, ActuatedLoop) or loop.point != "input" or not supports(loop.loop):
        return None
    try:
        return ActuatedField(loop)
    except MmctlInputError:  # another actuator model, a held sensor
        return None


def why_no_compiled_field(loop) -> str | None:
    """Why :func:`fast_field` gives ``loop`` no compiled field whatever the engine: one line
    ``"<field>: <reason>"`` (the :class:`~mmctl.errors.MmctlInputError` that building
    :class:`CompiledField` / :class:`ActuatedField` raises: no kernel for the controller or path, a
    held or noisy sensor, an actuator point or model without one), else None (the engine decides)."""
    from mmctl.actuation import ActuatedLoop

    try:
        (ActuatedField if isinstance(loop, ActuatedLoop) else CompiledField)(loop)
    except MmctlInputError as exc:
        return str(exc)
    return None


def fast_field(loop, engine: str = "auto"):
    """The fastest available ``f(t, x)`` of ``loop``: :class:`CompiledField`, :class:`ActuatedField`
    (an :class:`~mmctl.actuation.ActuatedLoop` at the point ``"input"`` with Padé delays and rate
    limiters) or ``loop._rhs``.  ``engine`` as :func:`engine_enabled` (``"numpy"``: ``loop._rhs``)."""
    from mmctl.actuation import ActuatedLoop

    if isinstance(loop, ActuatedLoop):
        if loop.point == "input" and supports(loop.loop) and engine_enabled(engine):
            field = _compiled_actuated(loop)
            if field is not None:
                return field
        return loop._rhs
    if supports(loop) and engine_enabled(engine):
        try:
            return CompiledField(loop)
        except MmctlInputError:  # a noisy sensor (its noise is pre-drawn over a run's horizon), a held one
            pass
    return loop._rhs


def compiled_nlsys(loop, name: str = "mmctl_closed_loop", *, params: dict | None = None, engine: str = "auto"):
    """:meth:`ClosedLoop.to_nlsys` with its update function on the compiled field (:func:`fast_field`).

    The same python-control ``NonlinearIOSystem`` (inputs ``ud1..ud4``, the same outputs, states and
    parameters, each parameter value checked as there); ``updfcn`` evaluates the compiled kernel with
    the disturbance :math:`u_d` as the kernel's input, one compiled field per parameter set.

    Parameters
    ----------
    loop : ClosedLoop
    name : str
    params : dict, optional
        As :meth:`ClosedLoop.to_nlsys`.
    engine : {"auto", "compiled", "numpy"}
        As :func:`engine_enabled`; without the compiled route the loops' numpy ``_rhs``.

    Returns
    -------
    control.NonlinearIOSystem
    """
    import dataclasses

    from mmctl import model

    sys = loop.to_nlsys(name, params=params)
    checked_updfcn = sys.updfcn
    fields = [f.name for f in dataclasses.fields(model.RobotParams)]
    cache: dict = {}

    def updfcn(t, x, u, values):
        values = dict(sys.params, **(values or {}))
        key = tuple(sorted(values.items()))
        field = cache.get(key)
        if field is None:
            checked_updfcn(t, x, u, values)  # the export's own check of the parameter values
            plant = dataclasses.replace(loop.plant, **{k: float(values[k]) for k in fields})
            nominal = dataclasses.replace(loop.controller.params, **{k: float(values[f"nominal_{k}"]) for k in fields})
            variant = dataclasses.replace(loop, plant=plant, controller=dataclasses.replace(loop.controller, params=nominal))
            field = fast_field(variant, engine=engine)
            cache[key] = field
        return field(t, np.asarray(x, dtype=float), np.asarray(u, dtype=float))

    sys.updfcn = updfcn
    return sys
