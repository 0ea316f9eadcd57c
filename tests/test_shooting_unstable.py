"""The shooting and continuation correctors on a strongly unstable cycle: the Newton step rule.

The normal form: phase :math:`\\theta' = 1` (section :math:`\\sin\\theta = 0`, one turn per lap), a transverse
:math:`z' = a z - z^3` (the cycle :math:`z = 0`, multiplier :math:`e^{2\\pi a}`: 152 at a = 0.8) carried by
:math:`w = z + \\sin\\theta` (so the unstable coordinate moves along the orbit), and a unit circle
:math:`(c, s)` forced to :math:`(\\cos\\theta, \\sin\\theta)` (multipliers :math:`e^{-2\\pi}`; it keeps the
integrator's steps shorter than a lap).  The orbit on the section is exactly :math:`(0, 0, 1, 0)`, period
:math:`2\\pi`.

Why the field is evaluated to a tolerance ``delta`` (rounded to a grid): a SMOOTH integration error does not
floor the residual, Newton converges to the numerical orbit (measured: rtol = atol = 1e-7, so
:math:`|\\mu|\\,\\text{rtol} = 1.5 \\cdot 10^{-5}`, still reaches 6.9e-10 <= tol).  The floor comes from the part
of the flow's error that does not depend smoothly on :math:`x_0` (a field computed by an inner solve to a
tolerance, rounding accumulated over many steps), amplified along the unstable direction by :math:`|\\mu|`.
On the robot (orbit-circle-l0.5, Padé order 8, d = 0.065 s, |mu| ~ 1000, a state of size 60) the floor
(median 1.0e-7 .. 1.7e-7 over 7 iterations) does not move with the integration tolerance (rtol = atol = 1e-10 ..
1e-13, 5,560 .. 17,658 steps per lap): an error of ~1e-10 per lap that is not the integrator's, amplified by
|mu|; the field rounded to ``delta`` stands in for it.
"""

import math

import numpy as np
import pytest

import mmctl.analysis.orbits as orbits
from mmctl.analysis.continuation import (ContinuationOptions, ContinuationStatus, PeriodicProblem, _correct_arclength, _Family,
                                         continue_orbit)
from mmctl.analysis.orbits import FLOOR_FACTOR, FLOOR_MAX_TOL, shoot_periodic_orbit, step_acceptance
from mmctl.errors import MmctlInputError

SHIFT = np.array([2 * math.pi, 0.0, 0.0, 0.0])
ORBIT = np.array([0.0, 0.0, 1.0, 0.0])  # the cycle z = 0 on the section, exactly
START = np.array([1e-3, 1e-4, 1.0, 0.0])
TOL = 1e-9


def _field(a, delta=0.0, transverse=None):
    """The normal form's field; ``transverse(z)`` replaces :math:`a z - z^3`; the w-equation rounded to ``delta``."""

    def field(t, X):
        X = np.asarray(X, dtype=float)
        th, w, c, s = X[..., 0], X[..., 1], X[..., 2], X[..., 3]
        z = w - np.sin(th)
        out = np.empty_like(X)
        out[..., 0] = 1.0
        v = (a * z - z ** 3 if transverse is None else transverse(z)) + np.cos(th)
        out[..., 1] = np.round(v / delta) * delta if delta > 0 else v
        out[..., 2] = -s + (np.cos(th) - c)
        out[..., 3] = c + (np.sin(th) - s)
        return out

    return field


def _section(X):
    return np.sin(np.asarray(X)[..., 0])


def _shoot(field, *, old_rule=False, monkeypatch=None, **kw):
    kw = {"shift": SHIFT, "tol": TOL, "max_iter": 15, **kw}
    if old_rule:
        monkeypatch.setattr(orbits, "FLOOR_MAX_TOL", 0.0)  # no residual is ever within the floor: the residual rule only
    return shoot_periodic_orbit(field, START, 2 * math.pi + 1e-3, _section, **kw)


@pytest.mark.parametrize("delta, rtol", [(1e-10, 1e-12), (1e-9, 1e-12)])
def test_the_residual_stalls_on_the_floor_and_the_newton_step_converges(delta, rtol, monkeypatch):
    """|mu| = 152: the residual stalls at 1e-9 .. 7e-8 for 15 iterations (the old rule fails) while the Newton
    step is 1e-11 .. 5e-10; the step rule accepts a point within 1e-9 of the exact orbit."""
    f = _field(0.8, delta)
    with monkeypatch.context() as mp:
        old = _shoot(f, old_rule=True, monkeypatch=mp, rtol=rtol, atol=rtol)
    assert not old.converged and "no convergence in 15" in old.message
    assert min(old.history[6:]) > TOL  # a floor, not a slow convergence
    assert max(old.steps[6:]) <= TOL  # ... while the step is below tol
    # the old rule's last iterate is nonetheless close: the step measured the distance, the residual could not
    assert np.max(np.abs(old.x0 - ORBIT)) <= 1e-9

    new = _shoot(f, rtol=rtol, atol=rtol)
    assert new.converged and new.converged_on == "step"
    assert new.message.startswith("converged on the Newton step")
    assert TOL < new.residual <= FLOOR_MAX_TOL * TOL
    assert max(new.steps[-2:]) <= TOL
    assert np.max(np.abs(new.x0 - ORBIT)) <= 1e-9
    assert abs(new.period - 2 * math.pi) <= 1e-9
    assert new.iterations < 15


def test_a_smooth_integration_error_converges_on_the_residual():
    """No field tolerance, loose integration (|mu| rtol = 1.5e-5 > tol): Newton finds the numerical orbit; the
    residual rule accepts it and the point is off by about the integration error, not |mu| times it."""
    sh = _shoot(_field(0.8), rtol=1e-7, atol=1e-7)
    assert sh.converged and sh.converged_on == "residual" and sh.residual <= TOL
    assert np.max(np.abs(sh.x0 - ORBIT)) <= 1e-6


def test_a_stable_orbit_converges_on_the_residual_as_before(monkeypatch):
    """a = -0.5: the same iterates, residuals and result with and without the step rule."""
    f = _field(-0.5, 1e-10)
    new = _shoot(f)
    with monkeypatch.context() as mp:
        old = _shoot(f, old_rule=True, monkeypatch=mp)
    assert new.converged and new.converged_on == "residual" and new.iterations == 2
    assert new.message == old.message == "converged in 2 Newton iteration(s)"
    assert new.history == old.history and new.iterations == old.iterations
    assert np.array_equal(new.x0, old.x0) and new.period == old.period
    assert np.max(np.abs(new.x0 - ORBIT)) <= 1e-9


def test_no_orbit_is_never_accepted():
    """z' = 1 grows every lap (residual 2 pi); z' = z^2 + 1e-9 is just past a fold of cycles: its residual
    comes down to 6e-9 (within the floor window) but the Newton steps stay ~ sqrt(g): refused."""
    grows = _shoot(_field(0.0, transverse=lambda z: np.ones_like(z)))
    assert not grows.converged and grows.converged_on == ""
    past_fold = _shoot(_field(0.0, transverse=lambda z: z ** 2 + 1e-9))
    assert not past_fold.converged and past_fold.converged_on == ""
    assert min(past_fold.history) <= FLOOR_MAX_TOL * TOL  # the residual alone would not have refused it
    assert min(past_fold.steps) > 10 * TOL


def test_step_acceptance_needs_every_condition():
    """Stalled twice in a row, two steps <= tol, the residual within FLOOR_FACTOR x the floor and the absolute cap."""
    M = np.diag([1.0, 152.0, 0.002, 0.002])
    kw = {"n_steps": 40, "x": ORBIT, "tol": TOL, "rtol": 1e-12, "atol": 1e-12}
    floor = (152.0 + 1.0) * 40 * 2e-12
    ok = step_acceptance([1e-6, 2e-8, 1.6e-8, 1.5e-8], [1e-8, 1e-10, 2e-10], M, **kw)
    assert ok and ok.startswith("converged on the Newton step")
    assert step_acceptance([1e-6, 2e-8, 1.6e-8, 4e-9], [1e-8, 1e-10, 2e-10], M, **kw) is None  # still decreasing
    assert step_acceptance([1e-6, 1e-7, 2e-8, 1.5e-8], [1e-8, 1e-10, 2e-10], M, **kw) is None  # one stall only
    assert step_acceptance([1e-6, 2e-8, 1.6e-8, 1.5e-8], [1e-8, 2e-9, 2e-10], M, **kw) is None  # the step before was large
    assert step_acceptance([1e-6, 2e-8, 1.6e-8, 1.5e-8], [1e-8, 1e-10, 2e-9], M, **kw) is None  # the step here is large
    above = 1.01 * FLOOR_FACTOR * floor
    assert step_acceptance([1e-6, above, above, above], [1e-8, 1e-10, 2e-10], M, **kw) is None  # above the floor bound
    big = {**kw, "rtol": 1e-6, "atol": 1e-6}  # a floor bound above the absolute cap
    assert step_acceptance([1e-5, 2e-6, 2e-6, 2e-6], [1e-8, 1e-10, 2e-10], M, **big) is None
    assert step_acceptance([1e-5, 9e-7, 9e-7, 9e-7], [1e-8, 1e-10, 2e-10], M, **big)
    assert step_acceptance([2e-8], [1e-10], M, **kw) is None  # one iterate: no stall to see
    assert step_acceptance([2e-8, 1.9e-8], [1e-10, 1e-10], M, **kw) is None  # two: one stall at most


def _family(delta):
    def problem(a):
        return PeriodicProblem(field=_field(a, delta), section=_section, shift=SHIFT)

    return problem


def test_the_continuation_follows_a_strongly_unstable_cycle(monkeypatch):
    """a from 0.75 to 0.85 (|mu| 111 .. 209, field to 1e-9): the correctors accept on the step where the
    residual stalls and the continuation reaches the end; every point within 1e-9 of the exact cycle.  With the
    residual rule alone no orbit is found even at the start."""
    opts = ContinuationOptions(step=0.02, step_max=0.02, max_points=20)
    start = ORBIT + np.array([0.0, 1e-6, 0.0, 0.0])
    res = continue_orbit(_family(1e-9), start, 2 * math.pi, 0.75, 0.85, parameter_name="a", options=opts)
    assert res.status is ContinuationStatus.REACHED, res.message
    assert abs(res.points[-1].parameter - 0.85) <= 1e-12
    assert any(pt.converged_on == "step" for pt in res.points[1:-1])  # interior points: the arclength corrector
    for pt in res.points:
        assert np.max(np.abs(pt.x0 - ORBIT)) <= 1e-9 and abs(pt.period - 2 * math.pi) <= 1e-9
        assert np.exp(pt.max_transverse_real * pt.period) >= 100.0
    assert set(res.frame()["converged_on"]) <= {"residual", "step"}
    with monkeypatch.context() as mp:
        mp.setattr(orbits, "FLOOR_MAX_TOL", 0.0)  # both correctors read it: the residual rule only
        with pytest.raises(MmctlInputError) as err:
            continue_orbit(_family(1e-9), start, 2 * math.pi, 0.75, 0.85, parameter_name="a", options=opts)
    assert err.value.field == "continuation.start" and "no convergence" in err.value.message


def test_the_arclength_corrector_accepts_on_the_step(monkeypatch):
    """One corrector call from a prediction 1e-4 off the cycle at a = 0.8 (field to 1e-9): the step rule
    accepts within 1e-9 of the exact cycle; the residual rule alone does not converge."""
    opts = ContinuationOptions()
    fam = _Family(_family(1e-9), opts)
    y_pred = np.r_[ORBIT + np.array([0.0, 1e-4, 0.0, 0.0]), 2 * math.pi + 1e-4, 0.8]
    d = np.r_[np.zeros(5), 1.0]  # the hyperplane a = 0.8
    out, msg = _correct_arclength(fam, y_pred, d, opts)
    assert out is not None and out[5] == "step" and msg.startswith("converged on the Newton step"), msg
    y = out[0]
    assert np.max(np.abs(y[:4] - ORBIT)) <= 1e-9 and abs(y[4] - 2 * math.pi) <= 1e-9 and y[5] == 0.8
    with monkeypatch.context() as mp:
        mp.setattr(orbits, "FLOOR_MAX_TOL", 0.0)
        old, old_msg = _correct_arclength(fam, y_pred, d, opts)
    assert old is None and old_msg.startswith("no convergence in 10 Newton iterations"), old_msg
