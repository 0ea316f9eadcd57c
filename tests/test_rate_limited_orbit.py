"""The bundled rate-limited scenario with a periodic orbit, and the Floquet refusal of a stiff loop (issue 12)."""

import math

import numpy as np
import pytest
from scipy import linalg

from mmctl import model
from mmctl.actuation import ActuatedLoop
from mmctl.analysis.floquet import FloquetOptions, StiffVariationalEquation, monodromy_factors
from mmctl.assemble import build_closed_loop, initial_state
from mmctl.errors import MmctlInputError
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario

NAME = "orbit-circle-l0.5-rate-limit"


def test_the_scenario_is_rate_limited_and_starts_on_the_path():
    sc = load_scenario(NAME)
    assert sc.actuators.u_max == (20.0,) * 4 and sc.actuators.rate_max == (200.0,) * 4
    loop = build_closed_loop(sc)
    assert isinstance(loop, ActuatedLoop)
    x0 = initial_state(sc, loop)
    # the end effector on the circle r = 1.9 (closed form |p - c| - r), the arm straight along the heading
    p = model.end_effector(x0[:5], loop.plant)
    assert abs(math.hypot(*p) - 1.9) < 1e-12
    assert x0[1] == 0.0 and x0[0] == x0[4]
    # the actuator starts at rest under the command at the start, below u_max
    nb = loop.n_base_states
    np.testing.assert_allclose(x0[nb:], loop.command(x0[:nb]), rtol=1e-12)
    assert np.max(np.abs(x0[nb:])) < 20.0


@pytest.mark.slow
def test_the_rate_limited_loop_is_on_its_orbit():
    # two laps (T = 2 pi s: eta2_ref = 1 on r = 1.9 with velocity tracking), numpy field (~15 s)
    T = 2 * math.pi
    run = run_scenario(load_scenario(NAME, [f"sim.t_final={2 * T!r}", f"sim.dt_output={T / 2000!r}"]))
    assert run.result.status == "completed"
    ts = run.result.timeseries
    # on the path all along, and periodic: the state (arm angle, velocities, actuator) returns after each lap
    assert np.max(np.abs(ts["dist"])) < 1e-9
    X, t = run.result.states, run.result.t
    i1, i2 = (int(np.argmin(np.abs(t - k * T))) for k in (1, 2))
    assert t[i1] == pytest.approx(T) and t[i2] == pytest.approx(2 * T)
    nb = run.loop.n_base_states
    periodic = [1, 5, 6, 7, 8] + list(range(nb, X.shape[1]))
    assert np.max(np.abs(X[i1, periodic] - X[0, periodic])) < 1e-9
    assert np.max(np.abs(X[i2, periodic] - X[i1, periodic])) < 1e-9
    # on the circle's orbit the command is constant: the limiter is at rest (no slew), far below rate_max
    z = X[:, nb:]
    assert np.max(np.abs(np.diff(z, axis=0))) < 1e-8
    assert 2.0 < np.max(np.abs(ts["u1"])) < 3.0  # the orbit needs at most ~2.4 N m: no saturation


def test_a_stiff_variational_equation_is_refused_and_a_larger_cap_computes_it():
    # x' = A x with ||A|| = 1e4: T ||A|| / step_norm = 2e4 steps
    A = np.diag([-1.0e4, -1.0, 0.5])

    def f(t, X):
        return np.einsum("ij,...j->...i", A, X)

    opts = FloquetOptions(max_magnus_steps=5000, method="magnus")
    with pytest.raises(StiffVariationalEquation, match="too stiff") as info:
        monodromy_factors(f, 1.0, np.ones(3), orbit=lambda t: np.zeros((3, np.size(t))),
                          jacobian=lambda t, X: np.broadcast_to(A, (len(t), 3, 3)), options=opts)
    assert info.value.field == "floquet.max_magnus_steps" and info.value.steps >= 20_000
    assert info.value.max_jacobian_norm == pytest.approx(1.0e4)
    fac = monodromy_factors(f, 1.0, np.ones(3), orbit=lambda t: np.zeros((3, np.size(t))),
                            jacobian=lambda t, X: np.broadcast_to(A, (len(t), 3, 3)), options=FloquetOptions())
    assert fac.magnus_steps >= 20_000
    # the product of the factors is expm(A T) (the slow modes; the fast one underflows to 0)
    M = fac.matrix()
    np.testing.assert_allclose(np.diag(M)[1:], np.exp([-1.0, 0.5]), rtol=1e-12)
    assert abs(M[0, 0]) <= 1e-300 and linalg.expm(A)[0, 0] == 0.0
    # with the default method ("auto") the same cap does not refuse: the doubling step rule (a Magnus step is exact
    # for a constant A, so 512 -> 1024 steps agree; tests/test_floquet_doubling_rule.py) ...
    dbl = monodromy_factors(f, 1.0, np.ones(3), orbit=lambda t: np.zeros((3, np.size(t))),
                            jacobian=lambda t, X: np.broadcast_to(A, (len(t), 3, 3)), options=FloquetOptions(max_magnus_steps=5000))
    assert dbl.method == "magnus-doubling" and dbl.doubling_steps == (512, 1024) and dbl.magnus_steps == 1024
    np.testing.assert_allclose(np.diag(dbl.matrix())[1:], np.exp([-1.0, 0.5]), rtol=1e-12)
    # ... and with the doubling rule off (its cap below 2 x its start) the implicit route, as before the rule
    imp = monodromy_factors(f, 1.0, np.ones(3), orbit=lambda t: np.zeros((3, np.size(t))),
                            jacobian=lambda t, X: np.broadcast_to(A, (len(t), 3, 3)),
                            options=FloquetOptions(max_magnus_steps=5000, max_doubling_magnus_steps=512))
    assert imp.method == "implicit" and imp.magnus_steps == 0 and imp.doubling_steps == ()
    np.testing.assert_allclose(np.diag(imp.matrix())[1:], np.exp([-1.0, 0.5]), rtol=1e-10)


def test_max_magnus_steps_is_validated():
    for bad in (0, -3, 1.5, True):
        with pytest.raises(MmctlInputError, match="floquet.max_magnus_steps"):
            FloquetOptions(max_magnus_steps=bad)


@pytest.mark.slow
def test_the_rate_limited_orbit_is_refused_by_name_only_when_magnus_is_forced():
    # the rate limiter's 5 ms lag makes the variational equation stiff (max ||A|| ~ 4.8e4 1/s: ~6e5 Magnus steps);
    # the default (floquet.method = "auto") takes the implicit route (tests/test_floquet_implicit.py); forcing the
    # Magnus product keeps the refusal naming the scenario field
    from dataclasses import replace

    from mmctl.analysis.orbits import OrbitOptions, analyze_orbit

    run = run_scenario(load_scenario(NAME, ["sim.t_final=4"]))
    opts = OrbitOptions()
    opts = replace(opts, floquet=replace(opts.floquet, method="magnus"))
    with pytest.raises(StiffVariationalEquation, match="stiff") as info:
        analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, options=opts, name=run.name)
    assert info.value.field == "actuators.rate_bandwidth" and "floquet.max_magnus_steps" in info.value.message


@pytest.mark.slow
def test_the_actuator_modes_of_the_rate_limited_orbit_are_attributed_to_it():
    # the limiter adds four modes near -K = -200 1/s (its lag, the plant barely moving): attributed to the actuator,
    # not counted as internal; the internal (zero-dynamics) mode stays the one expected.  A fixed Magnus product
    # (512 steps, the delay margins' choice: on this orbit it agrees with the implicit route to 2.4e-8 1/s,
    # benchmarks/floquet_stiff.py) keeps the test short.
    from dataclasses import replace

    from mmctl.analysis.orbits import OrbitOptions, analyze_orbit

    run = run_scenario(load_scenario(NAME, ["sim.t_final=4"]))
    opts = OrbitOptions()
    opts = replace(opts, floquet=replace(opts.floquet, magnus_steps=512))
    res = analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options, options=opts, name=run.name)
    assert res.has_orbit and res.floquet.gates.hold
    modes = res.modes
    actuator = modes[modes["attribution"].str.startswith("actuator")]
    assert len(actuator) == run.loop.n_actuator_states == 4
    assert np.all(actuator["exponent_real"] < -150.0)  # near -K: the limiter's lag
    assert np.all(modes.loc[~modes.index.isin(actuator.index), "exponent_real"] > -60.0)  # the rest are the plant's
    assert res.checks["n_internal"] == res.checks["n_internal_expected"] == 1
