"""The compiled field of an ActuatedLoop (mmctl.engine.field.ActuatedField) against ``ActuatedLoop._rhs``.

``ActuatedLoop._rhs`` (numpy: the command (2.27), the actuator model's ``rate`` / ``output``, the
static actuator, the plant's forward dynamics (2.17)) is the definition; the compiled twin
(:func:`mmctl.engine.kernels.rhs_actuated`) must equal it to rounding at states near the
orbit-circle-l0.5 orbit, for a Padé delay (orders 2 and 8), a rate limiter (its slew clip
active) and their chain, with a static gain / saturation, with model mismatch, one state and a
batch.  A second route: the plain loop's compiled field with the disturbance
:math:`u_d = \\operatorname{sat}(k a) - \\operatorname{sat}(k c)` gives the same plant part.
"""

import dataclasses

import numpy as np
import pytest

from mmctl import model
from mmctl.actuation import ActuatedLoop, ActuatorChain, PadeDelay
from mmctl.assemble import build_closed_loop, initial_state
from mmctl.engine.field import ActuatedField, CompiledField, fast_field
from mmctl.errors import MmctlInputError
from mmctl.ratelimit import RateLimiter
from mmctl.scenario import load_scenario

BASE = "orbit-circle-l0.5"
MISMATCHED = dict(l1=1.05, l2=0.93, mb=6.5, m1=1.3, m2=0.7, Iz=1.4)


def _base(overrides=(), plant=None):
    sc = load_scenario(BASE, list(overrides))
    loop = build_closed_loop(sc)
    if plant is not None:
        loop = dataclasses.replace(loop, plant=dataclasses.replace(loop.plant, **plant))
    return loop, initial_state(sc, loop)


def _dynamics(kind):
    if kind == "pade2":
        return PadeDelay(0.03, 2)
    if kind == "pade8":
        return PadeDelay(0.03, 8)
    if kind == "rate":
        return RateLimiter(rate_max=(200.0, 200.0, 150.0, float("inf")), u_max=(20.0,) * 4)
    return ActuatorChain(PadeDelay(0.03, 4), RateLimiter(rate_max=200.0, u_max=(20.0,) * 4))


def _states(loop, x0, rng, n):
    """``n`` states near the orbit's start: the plain state perturbed, the actuator off its rest by ~1 N."""
    xb = x0[: loop.n_base_states] + 1e-2 * rng.standard_normal((n, loop.n_base_states))
    X = loop.augment(xb)
    X[:, loop.n_base_states :] += rng.standard_normal((n, loop.n_actuator_states))
    return X


def _term_sizes(dynamics, z, c):
    """``(rate, output)``: the size of the terms summed in the actuator's rate and output at states
    ``z`` (..., n), commands ``c`` (..., 4), the scale of their rounding (a Padé realization's states
    are larger than its output: :math:`\\dot z = A z + B c` cancels at rest)."""
    z, c = np.abs(z), np.abs(c)
    if isinstance(dynamics, ActuatorChain):
        n1 = dynamics.first.n_states
        r1, o1 = _term_sizes(dynamics.first, z[..., :n1], c)
        r2, o2 = _term_sizes(dynamics.second, z[..., n1:], np.full_like(c, o1))
        return max(r1, r2), o2
    if isinstance(dynamics, PadeDelay):
        A, B, C, D = dynamics.matrices()
        Z = z.reshape(z.shape[:-1] + (4, dynamics.order))
        rate = Z @ np.abs(A).T + c[..., None] * np.abs(B)
        return float(rate.max()), float((Z @ np.abs(C) + abs(D) * c).max())
    return float(dynamics.bandwidth * (c + z).max()), float(np.maximum(z, c).max())


def _assert_equal(loop, X, reference, compiled):
    """Equal to rounding: each plain-state entry within 1e-12 of the largest; each actuator rate
    within 1e-14 of its terms' size (:func:`_term_sizes`)."""
    nb = loop.n_base_states
    a, b = reference[..., :nb], compiled[..., :nb]
    scale = np.max(np.abs(a), axis=-1, keepdims=True)
    assert np.all(np.abs(a - b) <= 1e-12 * scale), np.max(np.abs(a - b) / scale)
    rate, _ = _term_sizes(loop.dynamics, X[..., nb:], loop.command(X[..., :nb]))
    err = np.max(np.abs(reference[..., nb:] - compiled[..., nb:]))
    assert err <= 1e-14 * rate, (err, rate)


CASES = [
    ("pade2", ()),
    ("pade8", ()),
    ("rate", ()),
    ("chain", ()),
    ("pade2", ("actuators.u_max=3.0", "actuators.gain=[1.1, 0.9, 1.0, 1.2]")),
    ("chain", ("actuators.u_max=2.0",)),
]


@pytest.mark.parametrize("kind, overrides", CASES)
def test_compiled_actuated_field_equals_the_numpy_field(kind, overrides):
    base, x0 = _base(overrides)
    loop = ActuatedLoop(base, _dynamics(kind), "input")
    field = fast_field(loop, engine="compiled")
    assert isinstance(field, ActuatedField)
    rng = np.random.default_rng(len(kind) + 7 * len(overrides))
    X = _states(loop, x0, rng, 6)
    for x in X:  # one state: the numpy single-state fast path
        _assert_equal(loop, x, loop._rhs(0.3, x), field(0.3, x))
    # a batch: the numpy batched path
    _assert_equal(loop, X, loop.vector_field(0.3, X), field(0.3, X))
    X4 = X[:4].reshape(2, 2, -1)
    _assert_equal(loop, X4, loop.vector_field(0.3, X4), field(0.3, X4))
    if overrides:
        # the static actuator acts: some channel saturates at these states
        u_max = base.actuator.u_max[0]
        assert np.any(np.abs(loop.applied_force(X)) >= u_max - 1e-12)
    if kind in ("rate", "chain"):
        # the slew clip acts at some state (|zdot| = r on a limited channel)
        zdot = field(0.3, X)[:, -4:]
        assert np.any(np.isclose(np.abs(zdot[:, :3]), 200.0, rtol=0, atol=1e-9) | np.isclose(np.abs(zdot[:, :3]), 150.0, rtol=0, atol=1e-9))


@pytest.mark.parametrize("kind", ["pade8", "chain"])
def test_compiled_actuated_field_with_model_mismatch(kind):
    base, x0 = _base(("actuators.u_max=5.0",), plant=MISMATCHED)
    assert base.plant != base.controller.params
    loop = ActuatedLoop(base, _dynamics(kind), "input")
    field = fast_field(loop, engine="compiled")
    X = _states(loop, x0, np.random.default_rng(3), 5)
    for x in X:
        _assert_equal(loop, x, loop._rhs(0.0, x), field(0.0, x))
    _assert_equal(loop, X, loop.vector_field(0.0, X), field(0.0, X))


def test_plant_part_is_the_plain_field_with_the_actuator_as_a_disturbance():
    # second route: u_d = apply(a) - apply(c) into the plain loop's compiled field (ClosedLoop._plant_acceleration)
    base, x0 = _base(("actuators.u_max=3.0", "actuators.gain=0.8"), plant=MISMATCHED)
    loop = ActuatedLoop(base, _dynamics("chain"), "input")
    field, plain = ActuatedField(loop), CompiledField(base)
    nb = loop.n_base_states
    for x in _states(loop, x0, np.random.default_rng(5), 4):
        xb, z = x[:nb], x[nb:]
        c = loop.command(xb)
        a = loop.dynamics.output(z, c)
        u_d = base.actuator.apply(a) - base.actuator.apply(c)
        ref = plain(0.0, xb, u_d)
        np.testing.assert_allclose(field(0.0, x)[:nb], ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))
        np.testing.assert_allclose(field(0.0, x)[nb:], loop.dynamics.rate(z, c), rtol=1e-12, atol=1e-12)


def test_a_disturbance_adds_to_the_force_the_plant_receives():
    base, x0 = _base()
    loop = ActuatedLoop(base, _dynamics("pade2"), "input")
    field = ActuatedField(loop)
    x = _states(loop, x0, np.random.default_rng(1), 1)[0]
    u_d = np.array([0.3, -0.2, 0.5, 0.1])
    dv = field(0.0, x, u_d)[5:9] - field(0.0, x)[5:9]
    # vdot = M(q)^{-1}(u + u_d - m): the difference is M(q)^{-1} u_d (Eq. (2.17))
    np.testing.assert_allclose(dv, np.linalg.solve(model.reduced_inertia_matrix(x[:5], base.plant), u_d), rtol=1e-10, atol=1e-13)
    nb = loop.n_base_states
    np.testing.assert_array_equal(field(0.0, x, u_d)[nb:], field(0.0, x)[nb:])  # the actuator does not see u_d


def test_the_numpy_engine_and_the_linearized_point_keep_the_numpy_field():
    base, _x0 = _base()
    loop = ActuatedLoop(base, _dynamics("pade2"), "input")
    assert fast_field(loop, engine="numpy") == loop._rhs
    lin = ActuatedLoop(base, _dynamics("pade2"), "linearized")
    assert fast_field(lin, engine="compiled") == lin._rhs
    with pytest.raises(MmctlInputError, match="actuator.point"):
        ActuatedField(lin)

    @dataclasses.dataclass(frozen=True)
    class Lag:  # another actuator model (the contract of mmctl.actuation): no kernel
        n_states = 4
        state_names = ("l1", "l2", "l3", "l4")

        def rate(self, z, c):
            return np.asarray(c) - np.asarray(z)

        def output(self, z, c):
            return np.asarray(z)

        def steady_state(self, c):
            return np.asarray(c, dtype=float)

    other = ActuatedLoop(base, Lag(), "input")
    assert fast_field(other, engine="compiled") == other._rhs


def test_an_adaptive_loop_never_reaches_the_actuated_kernel():
    """``rhs_actuated`` has no estimator rate (``rhs`` has: ``_estimator_rate``), so it is for known-path
    loops only: an ActuatedLoop refuses an adaptive loop (``controller.kind``), the scenario layer too
    (tests/test_actuators_scenario.py).  Lifting the refusal needs the estimator rate in ``rhs_actuated``."""
    from mmctl.engine.compile import supports

    sc = load_scenario("fig-4.2-unknown-circle")
    adaptive = build_closed_loop(sc)
    assert adaptive.adaptive and supports(adaptive)  # the plain adaptive loop is compiled (rhs, with its estimator)
    with pytest.raises(MmctlInputError, match="controller.kind"):
        ActuatedLoop(adaptive, PadeDelay(0.03, 2), "input")
    with pytest.raises(MmctlInputError, match="controller.kind"):
        ActuatedLoop(adaptive, RateLimiter(rate_max=200.0, u_max=(20.0,) * 4), "input")
