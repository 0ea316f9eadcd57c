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


class _LaggedChannels:
    """A duck-typed actuated loop (what :func:`mmctl.analysis.orbits._actuator_share` reads of an
    :class:`~mmctl.actuation.ActuatedLoop`): four scalar plants :math:`\\dot x_i = a_i x_i + b_i a_i^{app}`
    commanding :math:`c = x` through the rate limiter (a first-order lag of bandwidth K in its linear
    range), :math:`a^{app} = z`."""

    n_base_states = 4
    n_states = 8
    state_names = tuple(f"x{i + 1}" for i in range(4)) + tuple(f"rate_z{i + 1}" for i in range(4))

    def __init__(self, a, b, dynamics):
        self.a, self.b, self.dynamics = np.asarray(a, dtype=float), np.asarray(b, dtype=float), dynamics

    def command(self, x):
        return np.asarray(x, dtype=float)[..., :4]

    def field(self, t, X):
        X = np.asarray(X, dtype=float)
        x, z = X[..., :4], X[..., 4:]
        c = self.command(x)
        return np.concatenate([self.a * x + self.b * self.dynamics.output(z, c), self.dynamics.rate(z, c)], axis=-1)


def test_the_actuator_share_of_a_first_order_lag_is_its_closed_form():
    # channel i: A_i = [[a, b], [K, -K]].  An eigenvector (dx, dz) of exponent mu has K dx - (K + mu) dz = 0, so
    # dz = K dx / (K + mu), while at rest under the command dz_rest = dx: the lag dz - dz_rest = -mu dx / (K + mu) and
    # the share |mu| / (|mu| + |K + mu|), for any a, b (= |mu| / K for a real mu in (-K, 0): the docstring's "about
    # |lambda| / K"; near 1 for mu near -K, the actuator's own mode).  The eigenvalues from each channel's
    # characteristic polynomial mu^2 + (K - a) mu - K (a + b); the eigenvectors from the Floquet route on the LTI loop.
    from mmctl.analysis.floquet import floquet_analysis
    from mmctl.analysis.orbits import OrbitSpace, _actuator_share
    from mmctl.ratelimit import RateLimiter

    K = 20.0
    a = [-1.0, -3.0, 0.5, -2.0]  # a cascade (b = 0), a feedback, an unstable plant, a complex pair
    b = [0.0, 2.0, -1.5, -20.0]
    loop = _LaggedChannels(a, b, RateLimiter(rate_max=1.0e3, bandwidth=K))
    space = OrbitSpace(loop=loop, dynamic=np.arange(8), template=np.zeros(8), angle_period=np.zeros(8), names=loop.state_names)
    T = 0.1  # 2 pi / T = 63 1/s above the pair's |Im mu| = 17.9: no aliasing of the exponents
    fl = floquet_analysis(loop.field, T, np.zeros(8), orbit=lambda t: np.zeros((8, np.size(t))))
    assert fl.trivial_index is None and np.all(np.isfinite(fl.eigenvectors))  # the eigenvector branch, every mode
    share = _actuator_share(space, fl, np.zeros(8))
    mus = np.concatenate([np.roots([1.0, K - ai, -K * (ai + bi)]) for ai, bi in zip(a, b)])
    for i in range(fl.n):
        j = int(np.argmin(np.abs(mus - fl.exponents[i])))
        mu = mus[j]
        assert abs(fl.exponents[i] - mu) < 1e-8 * K
        assert share[i] == pytest.approx(abs(mu) / (abs(mu) + abs(K + mu)), rel=1e-6, abs=1e-9)
        if abs(mu.imag) == 0.0 and -K < mu.real < 0.0:
            assert share[i] == pytest.approx(-mu.real / K, rel=1e-6)  # |mu| / K (small for a plant mode the lag follows)
        if abs(mu.imag) == 0.0 and abs(mu.real + K) < 0.15 * K:
            assert share[i] > 0.9  # an actuator mode (near -K): attributed to the actuator (share > 1/2)
    # the cascade's actuator mode (mu = -K exactly: the plant does not move) is all lag
    assert share[int(np.argmin(np.abs(fl.exponents + K)))] == pytest.approx(1.0, abs=1e-9)


def test_no_more_modes_are_the_actuators_than_it_has_states():
    # a slow lag mixes with the loop: more modes than the actuator's states pass a share of 1/2 (measured at
    # rate_bandwidth = 20 1/s: eight modes for a four-state limiter); the largest shares are its own
    from types import SimpleNamespace

    from mmctl.analysis.orbits import _attribute

    n = 8
    fl = SimpleNamespace(n=n, trivial_index=0, exponents=-np.arange(n, dtype=float))
    labels = [None] * n
    labels[1] = "designed"
    share = np.zeros(n)  # every mode moves the designed coordinates: none internal
    a_share = np.array([0.0, 0.99, 0.6, 0.95, 0.7, 0.9, 0.2, 0.8])
    got = _attribute(fl, labels, share, 0, a_share, "actuator (X)", n_actuator=3)
    assert got[0].startswith("phase") and got[1] == "designed"  # the designed label wins over the share
    assert [i for i, a in enumerate(got) if a == "actuator (X)"] == [3, 5, 7]  # the three largest unlabelled
    assert got[2] == got[4] == got[6] == "unattributed"
    uncapped = _attribute(fl, labels, share, 0, a_share, "actuator (X)")
    assert sum(a == "actuator (X)" for a in uncapped) == 5
