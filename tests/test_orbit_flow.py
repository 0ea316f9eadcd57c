"""The compiled DOP853 orbit flow (mmctl.engine.flow) against SciPy's route (``solve_ivp(method="DOP853")``).

``integrate_orbit`` takes the compiled flow when the phase-space field offers one
(:class:`mmctl.analysis.orbits.PhaseField` of a loop with compiled kernels); SciPy's
``solve_ivp`` on the same field one call at a time is the reference (``engine="numpy"``).
The two run the same algorithm (SciPy's step-size control and initial step), so they take the
same accepted steps and agree to far below the tolerance; they are not bitwise equal: DOP853's
error estimate at rtol = atol = 1e-12 is a sum that cancels to ~1e-12 of its terms, so the
summation order (BLAS ``dot`` in SciPy, a loop in the kernel) moves the step sizes by ~1e-6
relative, and the states by the integration error's variation (~1e-13); on the Padé loop (its
actuator states' error estimates are rounding-dominated at these tolerances) the first step
already differs by 4e-4 relative, and over 1 s the accepted steps differ by one.  With SciPy's
sums patched to the kernel's order (a loop over the stages, and over the components in the
initial step's norm), SciPy's ``solve_ivp`` and the kernel agree to the bit: steps,
evaluations, end state and dense output, on both loops.

The dense output (:class:`mmctl.engine.flow.DenseOrbit`) is checked against SciPy's own
``OdeSolution`` of ``Dop853DenseOutput`` built from the SAME coefficients: equal to the bit, at
interior times, step boundaries, the ends, in any order, scalar and array shapes.
"""

import hashlib
import math

import numpy as np
import pytest
from scipy.integrate import OdeSolution
from scipy.integrate._ivp import common as scipy_common
from scipy.integrate._ivp import dop853_coefficients as scipy_dop853
from scipy.integrate._ivp import rk as scipy_rk
from scipy.integrate._ivp.rk import Dop853DenseOutput

from mmctl.actuation import ActuatedLoop, PadeDelay
from mmctl.analysis.floquet import integrate_orbit
from mmctl.analysis.orbits import OrbitSpace, analyze_orbit
from mmctl.engine import kernels as K
from mmctl.engine.field import CompiledField, fast_field
from mmctl.engine.flow import DenseOrbit, flow_dop853, orbit_flow
from mmctl.errors import MmctlInputError
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario


@pytest.fixture(scope="module")
def compiled_engine():
    """The compiled engine whatever numba's cache holds (``engine="auto"`` takes numpy on a cold cache)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MMCTL_ENGINE", "compiled")
        yield


@pytest.fixture(scope="module")
def circle(compiled_engine):
    """The orbit-circle-l0.5 orbit: its phase space (plain compiled loop), start and period."""
    run = run_scenario(load_scenario("orbit-circle-l0.5"))
    res = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, name=run.name)
    assert res.shooting is not None and res.shooting.converged
    assert isinstance(res.space.field.fast, CompiledField)  # built under MMCTL_ENGINE=compiled, kept
    return res.space, res.x0, res.period


@pytest.fixture(scope="module")
def pade(circle):
    """The same loop with a Padé-8 input delay d = 0.05 s (an ActuatedLoop), from the plain orbit, actuator at rest."""
    space, x0, T = circle
    loop = ActuatedLoop(space.loop, PadeDelay(0.05, 8), "input")
    x_full = loop.augment(space.full(x0))
    aspace = OrbitSpace.from_loop(loop, x_full)
    assert type(aspace.field.fast).__name__ == "ActuatedField"
    return aspace, aspace.reduce(x_full), 1.0  # 1 s of the delayed loop (a period costs SciPy ~4 s)


def _compare(space, x0, T, max_step_difference=0):
    compiled, n_c = integrate_orbit(space.field, T, x0)
    scipy_sol, n_s = integrate_orbit(space.field, T, x0, engine="numpy")
    assert isinstance(compiled, DenseOrbit) and isinstance(scipy_sol, OdeSolution)
    xc, xs = compiled(T), scipy_sol(T)
    assert xc.shape == xs.shape == (space.n,)
    assert np.max(np.abs(xc - xs)) <= 1e-11 * np.max(np.abs(xs))
    # 50 interior times, not sorted
    tt = np.random.default_rng(1).uniform(0.0, T, 50)
    yc, ys = compiled(tt), scipy_sol(tt)
    assert yc.shape == ys.shape == (space.n, 50)
    assert np.max(np.abs(yc - ys)) <= 1e-10 * np.max(np.abs(ys))
    # the accepted steps: their times differ by the error estimate's rounding (module docstring;
    # test_kernel_is_scipys_dop853_with_the_kernels_summation_order: equal to the bit), so over
    # thousands of steps the last one (cut at T) may fall on the other side: one step more or less
    assert abs(compiled.n_steps - scipy_sol.n_segments) <= max_step_difference
    # SciPy's count: 2 + 12 per attempted step + 3 per accepted step
    assert (n_c - 2 - 15 * compiled.n_steps) % 12 == 0 and (n_s - 2 - 15 * scipy_sol.n_segments) % 12 == 0
    assert abs(n_c - n_s) <= 1e-3 * n_s + 15 * max_step_difference
    return compiled, scipy_sol


def test_compiled_flow_equals_scipy_on_the_plain_circle_orbit(circle):
    space, x0, T = circle
    assert isinstance(space.field.fast, CompiledField)
    compiled, _ = _compare(space, x0, T)
    # the orbit closes (the shooting's residual, 1e-9) up to the whole turns of the angles
    assert np.max(np.abs(compiled(T) - x0 - space.lap_shift(compiled(T) - x0))) < 1e-8


def test_compiled_flow_equals_scipy_on_a_pade_delay_loop(pade):
    space, x0, T = pade
    assert type(space.field.fast).__name__ == "ActuatedField"
    _compare(space, x0, T, max_step_difference=1)  # measured: 2189 vs 2188 accepted steps


def _in_order(rows, coef):
    """``sum_q rows[q] * coef[q]``, q = 0, 1, ... in turn (the kernel's order; SciPy's ``np.dot`` is BLAS's)."""
    acc = np.zeros(rows.shape[1])
    for q in range(len(coef)):
        acc = acc + rows[q] * coef[q]
    return acc


def _norm(x):  # scipy.integrate._ivp.common.norm (the initial step's), squares summed in turn
    s = 0.0
    for v in np.asarray(x).ravel():
        s += v * v
    return math.sqrt(s) / x.size**0.5


def _rk_step(fun, t, y, f, h, A, B, C, K):  # scipy.integrate._ivp.rk.rk_step, sums in turn
    K[0] = f
    for s in range(1, len(C)):
        K[s] = fun(t + C[s] * h, y + _in_order(K[:s], A[s, :s]) * h)
    y_new = y + h * _in_order(K[:-1], B)
    f_new = fun(t + h, y_new)
    K[-1] = f_new
    return y_new, f_new


def _error_norm(self, K, h, scale):  # DOP853._estimate_error_norm, sums in turn
    e5, e3 = _in_order(K, self.E5) / scale, _in_order(K, self.E3) / scale
    n5 = n3 = 0.0
    for j in range(scale.size):
        n5 += e5[j] * e5[j]
        n3 += e3[j] * e3[j]
    if n5 == 0 and n3 == 0:
        return 0.0
    return abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * scale.size)


def _dense_output(self):  # DOP853._dense_output_impl, sums in turn
    K, h = self.K_extended, self.h_previous
    for s, (a, c) in enumerate(zip(self.A_EXTRA, self.C_EXTRA), start=self.n_stages + 1):
        K[s] = self.fun(self.t_old + c * h, self.y_old + _in_order(K[:s], a[:s]) * h)
    F = np.empty((7, self.n))
    f_old, dy = K[0], self.y - self.y_old
    F[0], F[1], F[2] = dy, h * f_old - dy, 2 * dy - h * (self.f + f_old)
    for r in range(4):
        F[3 + r] = h * _in_order(K, scipy_dop853.D[r])
    return Dop853DenseOutput(self.t_old, self.t, self.y_old, F)


@pytest.mark.parametrize("which", ["circle", "pade"])
def test_kernel_is_scipys_dop853_with_the_kernels_summation_order(which, request, monkeypatch):
    """SciPy's solve_ivp with its dot products summed in turn: the kernel's flow to the bit (plain and actuated)."""
    space, x0, T = request.getfixturevalue(which)
    monkeypatch.setattr(scipy_common, "norm", _norm)
    monkeypatch.setattr(scipy_rk, "rk_step", _rk_step)
    monkeypatch.setattr(scipy_rk.DOP853, "_estimate_error_norm", _error_norm)
    monkeypatch.setattr(scipy_rk.DOP853, "_dense_output_impl", _dense_output)
    scipy_sol, n_s = integrate_orbit(space.field, T, x0, engine="numpy")
    compiled, n_c = integrate_orbit(space.field, T, x0)
    assert n_c == n_s
    assert np.array_equal(compiled.ts, scipy_sol.ts)
    assert np.array_equal(compiled(T), scipy_sol(T))
    tt = np.linspace(0.0, T, 77)
    assert np.array_equal(compiled(tt), scipy_sol(tt))


def test_dense_orbit_is_scipys_odesolution_to_the_bit(circle):
    space, x0, T = circle
    sol, _ = integrate_orbit(space.field, T, x0)
    ref = OdeSolution(sol.ts, [Dop853DenseOutput(sol.ts[i], sol.ts[i + 1], sol.ys[i], sol.F[i]) for i in range(sol.n_steps)])
    rng = np.random.default_rng(2)
    tt = np.concatenate([rng.uniform(0.0, T, 200), sol.ts[::7], [0.0, T, T + 0.01, -0.01]])
    rng.shuffle(tt)
    assert np.array_equal(sol(tt), ref(tt))
    for t in (0.0, float(sol.ts[5]), 0.5 * (sol.ts[5] + sol.ts[6]), T):
        assert sol(t).shape == (space.n,)
        assert np.array_equal(sol(t), ref(t))
    # the dense output passes through the step states
    assert np.max(np.abs(sol(sol.ts) - sol.ys.T)) <= 1e-14 * np.max(np.abs(sol.ys))
    with pytest.raises(ValueError):
        sol(np.zeros((2, 2)))


def test_numpy_engine_takes_scipys_route(circle, monkeypatch):
    space, x0, _ = circle
    monkeypatch.setenv("MMCTL_ENGINE", "numpy")
    fresh = OrbitSpace.from_loop(space.loop, space.template)
    assert fresh.field.orbit_flow(0.1, x0, rtol=1e-10, atol=1e-10) is None
    sol, _ = integrate_orbit(fresh.field, 0.1, x0)
    assert isinstance(sol, OdeSolution)
    sol, _ = integrate_orbit(space.field, 0.1, x0, engine="numpy")
    assert isinstance(sol, OdeSolution)
    # a plain callable (no orbit_flow) takes SciPy's route too
    sol, _ = integrate_orbit(lambda t, x: space.field(t, x), 0.1, x0)
    assert isinstance(sol, OdeSolution)


@pytest.mark.parametrize("T, field", [(0.0, "period"), (-1.0, "period"), (float("nan"), "period"), (float("inf"), "period")])
def test_bad_period_is_an_input_error(circle, T, field):
    space, x0, _ = circle
    with pytest.raises(MmctlInputError) as exc:
        integrate_orbit(space.field, T, x0)
    assert exc.value.field == field


def test_non_finite_start_is_an_input_error(circle):
    space, x0, T = circle
    x = x0.copy()
    x[3] = np.nan
    for engine in ("auto", "numpy"):
        with pytest.raises(MmctlInputError) as exc:
            integrate_orbit(space.field, T, x, engine=engine)
        assert exc.value.field == "x0"
    with pytest.raises(MmctlInputError) as exc:
        integrate_orbit(space.field, T, x0, engine="fast")
    assert exc.value.field == "engine"


def test_singular_plant_solve_raises_linalgerror(circle):
    """Plant masses and inertia zero (past the model's validation, in the compiled parameters): M(q) = 0."""
    space, x0, _ = circle
    c = fast_field(space.loop, engine="compiled").compiled
    flags, prm = c.flags.copy(), c.params.copy()
    flags[K.F_MATCHED] = 0
    prm[K.P_PLANT + 2 : K.P_PLANT + 6] = 0.0
    ok, _ = K.rhs_one(0.0, space.full(x0), flags, prm, np.zeros(8))
    assert not ok  # the field itself reports the singular solve
    with pytest.raises(np.linalg.LinAlgError):
        orbit_flow(flags, prm, False, np.zeros(8), space.dynamic, space.template, 0.1, x0, rtol=1e-10, atol=1e-10)


def test_step_budget_stops_the_flow(circle):
    space, x0, T = circle
    c = space.field.fast.compiled
    with pytest.raises(RuntimeError, match="orbit integration failed: more than 5 attempted steps"):
        orbit_flow(c.flags, c.params, False, np.zeros(8), space.dynamic, space.template, T, x0, rtol=1e-12, atol=1e-12,
                   max_steps=5)


def test_non_finite_field_fails_like_scipy(circle):
    """A field that is NaN past some state: SciPy's step control rejects until the step is too small; the kernel the same."""
    space, x0, _ = circle
    c = space.field.fast.compiled
    prm = c.params.copy()
    prm[K.P_FT] = np.nan  # a NaN gain: the field is NaN everywhere
    with pytest.raises(RuntimeError, match="orbit integration failed"):
        orbit_flow(c.flags, prm, False, np.zeros(8), space.dynamic, space.template, 1.0, x0, rtol=1e-10, atol=1e-10)


def test_cached_flow_is_tied_to_the_kernels_source():
    """numba checks only flow.py's source for the cached flow; the stamp adds kernels.py and the coefficients."""
    stamp = flow_dop853._cache._cache_file._source_stamp
    with open(K.__file__, "rb") as fh:
        assert stamp[1] == hashlib.sha256(fh.read()).digest()


@pytest.mark.parametrize("which", ["circle", "pade"])
def test_flow_args_are_the_fields_own_loop_and_workspace(which, request, monkeypatch):
    """``CompiledField.flow_args()``: the kernel's arrays and the workspace the field's own calls pass to it."""
    space, x0, _ = request.getfixturevalue(which)
    fast = space.field.fast
    flags, prm, actuated, ws = fast.flow_args()
    assert actuated == (which == "pade")
    if actuated:
        assert flags is fast.flags and prm is fast.params
        assert flags.size > fast.compiled.flags.size and prm.size > fast.compiled.params.size
    else:
        assert flags is fast.compiled.flags and prm is fast.compiled.params
    assert ws.shape == (8,) and fast.flow_args()[3] is ws
    seen = []
    one = fast._one
    monkeypatch.setattr(fast, "_one", lambda t, x, w: (seen.append((w, w[4:8].copy())), one(t, x, w))[1])
    u_d = np.array([0.1, -0.2, 0.3, -0.4])
    fast(0.0, space.full(x0), u_d)  # one state: the kernel gets the workspace, the disturbance in ws[4:8]
    assert seen[0][0] is ws and np.array_equal(seen[0][1], u_d)
    assert np.all(ws[4:] == 0.0)  # the disturbance slot is cleared after the call
    monkeypatch.undo()
    # the flow from these arguments is the phase field's flow
    a = orbit_flow(*fast.flow_args(), space.dynamic, space.template, 0.1, x0, rtol=1e-10, atol=1e-10)
    b = space.field.orbit_flow(0.1, x0, rtol=1e-10, atol=1e-10)
    assert np.max(np.abs(a(0.1) - b(0.1))) <= 1e-12 * np.max(np.abs(b(0.1)))


def test_compiled_engine_without_a_flow_is_an_input_error(circle, monkeypatch):
    """``engine="compiled"`` takes the compiled flow or refuses, naming ``engine`` and why (as ``simulate`` does)."""
    from mmctl.engine.field import why_no_compiled_field

    space, x0, _ = circle
    sol, _ = integrate_orbit(space.field, 0.1, x0, engine="compiled")
    assert isinstance(sol, DenseOrbit)
    assert space.field.no_flow_reason is None and why_no_compiled_field(space.loop) is None
    cases = [
        # a plain callable: no orbit_flow
        ((lambda t, x: space.field(t, x)), {}, "offers no compiled flow"),
        # t_eval: SciPy's route only
        (space.field, {"t_eval": [0.0, 0.05]}, "t_eval"),
    ]
    # a linearized actuator point: the loop has no compiled field whatever the engine
    lin = ActuatedLoop(space.loop, PadeDelay(0.05, 2), "linearized")
    lin_x = lin.augment(space.full(x0))
    lin_space = OrbitSpace.from_loop(lin, lin_x)
    assert why_no_compiled_field(lin).startswith("actuator.point:")
    cases.append((lin_space.field, {}, "actuator.point"))
    monkeypatch.setenv("MMCTL_ENGINE", "numpy")
    numpy_space = OrbitSpace.from_loop(space.loop, space.template)  # a loop with kernels, its field on numpy
    cases.append((numpy_space.field, {}, "numpy route"))
    for f, kw, why in cases:
        start = lin_space.reduce(lin_x) if f is lin_space.field else x0
        with pytest.raises(MmctlInputError) as exc:
            integrate_orbit(f, 0.1, start, engine="compiled", **kw)
        assert exc.value.field == "engine"
        assert exc.value.message.startswith("engine 'compiled' unavailable: ") and why in exc.value.message
        assert "\n" not in exc.value.message
        # "auto" falls back to SciPy's route on the same field
        sol, _ = integrate_orbit(f, 0.1, start, engine="auto", **kw)
        assert isinstance(sol, OdeSolution)


def _returns_by_solve_ivp_events(space, x_start, T_est, direction, section, laps, rtol, atol):
    """The Poincaré returns as ``_returns`` computed them before: ``solve_ivp`` with a section event."""
    from scipy import integrate

    from mmctl import model

    s = space.section_function(section)

    def event(t, x):
        return float(s(x[None])[0])

    event.direction = direction
    sol = integrate.solve_ivp(space.field, (0.0, (laps + 1.5) * T_est), x_start, method="DOP853", rtol=rtol, atol=atol,
                              events=event)
    te, ye = sol.t_events[0], sol.y_events[0]
    keep = [i for i in range(len(te)) if te[i] > 1e-9
            and abs(float(model.wrap_angle(space.lam_star(ye[i][None])[0] - section))) < 1e-3]
    return te[keep][:laps + 1], ye[keep][:laps + 1]


def test_poincare_returns_by_the_orbit_flow_equal_solve_ivps_events(circle, monkeypatch):
    """``orbits._returns`` (integrate_orbit + located crossings) against solve_ivp's events, from off the orbit."""
    from mmctl.analysis import orbits

    space, x0, T = circle
    orbit, _ = integrate_orbit(space.field, T, x0)
    x_start = orbit(T / 3) + 1e-3 * np.sign(np.arange(space.n) % 2 - 0.5)  # off the orbit, off the section
    section, laps, rtol, atol = 0.0, 2, 1e-10, 1e-12  # OrbitOptions' defaults
    direction = 1.0 if float(space.lam_star(orbit(0.01)[None])[0] - space.lam_star(x0[None])[0]) > 0 else -1.0
    te_ref, ye_ref = _returns_by_solve_ivp_events(space, x_start, T, direction, section, laps, rtol, atol)
    assert te_ref.size == laps + 1
    calls = []
    monkeypatch.setattr(orbits, "integrate_orbit", lambda *a, **k: calls.append(1) or integrate_orbit(*a, **k))
    te, ye, note = orbits._returns(space, x_start, T, direction, section, laps, rtol, atol)
    assert calls and note == ""
    assert te.shape == (laps + 1,) and ye.shape == (laps + 1, space.n)
    assert np.max(np.abs(te - te_ref)) <= 1e-10 * T
    assert np.max(np.abs(ye - ye_ref)) <= 1e-10 * np.max(np.abs(ye_ref))
    # on the section, one lap apart
    assert np.max(np.abs(space.section_function(section)(ye))) < 1e-12
    assert np.all(np.abs(np.diff(te) / T - 1.0) < 1e-2)
    # on SciPy's route (the same steps, the same Brent search on the same dense output): solve_ivp's events to the bit
    monkeypatch.setattr(orbits, "integrate_orbit", lambda *a, **k: integrate_orbit(*a, **{**k, "engine": "numpy"}))
    te_s, ye_s, _ = orbits._returns(space, x_start, T, direction, section, laps, rtol, atol)
    assert np.array_equal(te_s, te_ref) and np.array_equal(ye_s, ye_ref)


def test_poincare_returns_of_a_failed_run_say_why(circle, monkeypatch):
    from mmctl.analysis import orbits

    space, x0, T = circle

    def fail(*a, **k):
        raise RuntimeError("orbit integration failed: more than 5 attempted steps")

    monkeypatch.setattr(orbits, "integrate_orbit", fail)
    te, ye, note = orbits._returns(space, x0, T, 1.0, 0.0, 2, 1e-10, 1e-12)
    assert te.shape == (0,) and ye.shape == (0, space.n)
    assert note == "the run failed: orbit integration failed: more than 5 attempted steps"
