"""Estimation laws of Sec. 4.1 and the variants, checked against independent routes.

* the parametric model (4.5)-(4.7) holds exactly on any trajectory (closed form);
* on a synthetic regressor with known Omega*, the gradient law's eps -> 0, and Omega -> Omega*
  exactly when phi is persistently exciting (and only the excited part converges otherwise);
* more gain is not always faster (rotating regressor, closed-form rates);
* projection keeps r_hat >= r_min; least squares converges and its covariance stays bounded;
* the algebraic radius is exact when c_hat is;
* batching; error paths; the sensor's rate is the derivative of its distance.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mmctl import paths
from mmctl.control.adaptive import (
    GradientLaw,
    LeastSquaresLaw,
    ProjectionLaw,
    algebraic_radius,
    circle_regressor,
    gradient_rate,
    least_squares_rate,
    normalized_error,
    projected_gradient_rate,
)
from mmctl.errors import MmctlInputError
from mmctl.sensors import PathSensor, SampleTable

OMEGA_STAR = np.array([1.9, 1.0, 1.0])
RNG = np.random.default_rng(20240601)


def circle_signals(p, pdot, r=1.9, c=(1.0, 1.0)):
    d = p - np.asarray(c)
    rho = np.linalg.norm(d, axis=-1)
    return rho - r, np.einsum("...i,...i->...", d, pdot) / rho  # (4.1), (4.2)


def test_parametric_model_holds_exactly():
    p = RNG.normal(size=(50, 2)) * 3
    pdot = RNG.normal(size=(50, 2))
    xi1, xi2 = circle_signals(p, pdot)
    mu, phi = circle_regressor(p, pdot, xi1, xi2)
    # Eq. (4.7): mu = Omega*^T phi, to round-off
    assert np.allclose(mu, phi @ OMEGA_STAR, atol=1e-12)
    assert phi.shape == (50, 3)
    assert np.allclose(normalized_error(mu, phi, OMEGA_STAR, 0.8), 0.0, atol=1e-12)


def test_normalized_error_sign_and_scale():
    phi = np.array([0.3, -1.0, 2.0])
    omega = OMEGA_STAR + np.array([0.1, 0.0, 0.0])
    mu = phi @ OMEGA_STAR
    eps = normalized_error(mu, phi, omega, 0.5)
    # Eq. (4.9): (mu - Omega^T phi) / (1 + beta |phi|^2)
    assert eps == pytest.approx(-0.1 * 0.3 / (1 + 0.5 * phi @ phi))


def synthetic(law_rate, phi_fn, omega0, t_final, n_extra=0, z_extra=()):
    """Integrate a law on mu = Omega*^T phi(t)."""

    def rhs(t, z):
        phi = phi_fn(t)
        return law_rate(z, phi @ OMEGA_STAR, phi)

    z0 = np.concatenate([omega0, z_extra])
    return solve_ivp(rhs, (0.0, t_final), z0, rtol=1e-10, atol=1e-12, dense_output=True)


PE_PHI = lambda t: np.array([np.sin(t), np.cos(t), np.sin(2.0 * t) + 0.5])  # noqa: E731
NOT_PE_PHI = lambda t: np.array([0.0, np.cos(0.5 * t), np.sin(0.5 * t)])  # noqa: E731  (xi2 = 0: the converged orbit)


def test_gradient_law_converges_exactly_under_pe():
    law = GradientLaw(gamma=5.0, beta=0.8, omega0=[1.0, 0.2, 0.0])
    sol = synthetic(law.rate, PE_PHI, law.initial_state, 60.0)
    omega = sol.y[:, -1]
    assert np.allclose(omega, OMEGA_STAR, atol=1e-6)
    eps = [normalized_error(PE_PHI(t) @ OMEGA_STAR, PE_PHI(t), sol.sol(t), 0.8) for t in np.linspace(50, 60, 50)]
    assert np.max(np.abs(eps)) < 1e-6


def test_gradient_law_without_excitation_of_r():
    """phi = (0, pdot): eps -> 0 and c_hat -> c, but r_hat never moves (Fig. 4.4's observation)."""
    law = GradientLaw(gamma=2.0, beta=0.8, omega0=[1.0, 0.2, 0.0])
    sol = synthetic(law.rate, NOT_PE_PHI, law.initial_state, 80.0)
    omega = sol.y[:, -1]
    assert omega[0] == 1.0  # Gamma diagonal and phi_1 = 0: r_hat' = 0 exactly
    assert np.allclose(omega[1:], OMEGA_STAR[1:], atol=1e-6)
    phi = NOT_PE_PHI(80.0)
    assert abs(normalized_error(phi @ OMEGA_STAR, phi, omega, 0.8)) < 1e-6


def rotating_rate(gamma, beta=0.8, omega=0.5, speed=0.95):
    """Measured decay rate of |c_hat - c| for phi = (0, speed * (-sin wt, cos wt))."""
    phi_fn = lambda t: np.array([0.0, -speed * np.sin(omega * t), speed * np.cos(omega * t)])  # noqa: E731
    law = GradientLaw(gamma=gamma, beta=beta, omega0=[1.9, 0.5, 0.5])
    sol = synthetic(law.rate, phi_fn, law.initial_state, 80.0)
    err = lambda t: np.linalg.norm(sol.sol(t)[1:] - OMEGA_STAR[1:])  # noqa: E731
    return np.log(err(40.0) / err(80.0)) / 40.0


def test_more_gain_is_not_always_faster():
    """Rotating regressor: with a = gamma |pdot|^2 / m^2 the c-error decays at Re of the roots of
    s^2 + a s + omega^2 = 0 (rotating frame): a/2 for a < 2 omega, ~omega^2/a for a >> 2 omega.
    """
    omega, speed, beta = 0.5, 0.95, 0.8
    m2 = 1 + beta * speed**2
    rates = {}
    for gamma in (0.5, 2.0, 20.0):
        a = gamma * speed**2 / m2
        predicted = -max(np.roots([1.0, a, omega**2]).real)
        rates[gamma] = rotating_rate(gamma)
        # averaging of the time-varying rank-one gain: agreement to ~20 % (exact only in the rotating mean)
        assert rates[gamma] == pytest.approx(predicted, rel=0.25), gamma
    assert rates[2.0] > rates[0.5] and rates[2.0] > 10 * rates[20.0]
    # the thesis's Gamma = 20 I: ~ omega^2 m^2 / (gamma speed^2) = 0.024 1/s (what the closed loop shows)
    assert rates[20.0] == pytest.approx(omega**2 * m2 / (20.0 * speed**2), rel=0.2)


def test_projection_keeps_radius_bounded():
    """r < r_min: the unconstrained law converges below r_min, the projected one stops at r_min."""
    omega0 = [0.5, 0.2, 0.0]
    star = np.array([0.05, 1.0, 1.0])

    def run(rate):
        def rhs(t, z):
            phi = PE_PHI(t)
            return rate(z, phi @ star, phi)
        return solve_ivp(rhs, (0.0, 8.0), omega0, rtol=1e-8, atol=1e-12, max_step=0.02, dense_output=True)

    free = GradientLaw(gamma=50.0, beta=0.8, omega0=omega0)
    proj = ProjectionLaw(gamma=50.0, beta=0.8, omega0=omega0, r_min=0.1)
    t = np.linspace(0, 8, 801)
    r_free = run(free.rate).sol(t)[0]
    r_proj = run(proj.rate).sol(t)[0]
    assert r_free.min() < 0.07  # the unconstrained law leaves the set
    assert r_proj.min() >= 0.1 - 1e-6
    # inside the set the projection is inactive: same field
    z = np.array([1.0, 0.2, 0.0])
    phi = PE_PHI(0.3)
    assert np.array_equal(proj.rate(z, 0.7, phi), free.rate(z, 0.7, phi))


def test_projection_operator_closed_form():
    gamma = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 1.0]])
    omega = np.array([0.1, 0.0, 0.0])  # on the boundary r = r_min
    phi = np.array([1.0, 0.0, 0.0])
    mu = -1.0  # eps < 0: the law pushes r down
    y = gradient_rate(mu, phi, omega, gamma, 0.8)
    assert y[0] < 0
    out = projected_gradient_rate(mu, phi, omega, gamma, 0.8, r_min=0.1)
    assert out[0] == pytest.approx(0.0, abs=1e-15)
    assert np.allclose(out, y - gamma[:, 0] * y[0] / gamma[0, 0])


def test_least_squares_converges_and_covariance_stays_bounded():
    law = LeastSquaresLaw(beta=0.8, omega0=[1.0, 0.2, 0.0], p0=10.0, forgetting=1.0, p_max=1e3)
    sol = synthetic(law.rate, PE_PHI, law.initial_state[:3], 30.0, z_extra=law.initial_state[3:])
    assert np.allclose(sol.y[:3, -1], OMEGA_STAR, atol=1e-6)
    # without excitation of r: P_rr winds up to p_max and no further (forgetting bounded)
    sol = synthetic(law.rate, NOT_PE_PHI, law.initial_state[:3], 30.0, z_extra=law.initial_state[3:])
    P = law.covariance(sol.y[:, -1])
    assert np.allclose(P, P.T)
    eig = np.linalg.eigvalsh(P)
    assert eig.max() <= 1e3 * (1 + 1e-6) and eig.max() > 0.99e3
    assert eig.min() > 0
    assert np.allclose(sol.y[1:3, -1], OMEGA_STAR[1:], atol=1e-6)
    assert sol.y[0, -1] == 1.0


def test_algebraic_radius():
    p = RNG.normal(size=(20, 2)) * 3
    xi1, _ = circle_signals(p, np.zeros_like(p))
    assert np.allclose(algebraic_radius(p, np.array([1.0, 1.0]), xi1), 1.9, atol=1e-12)
    c_hat = np.array([1.05, 0.97])
    err = np.abs(algebraic_radius(p, c_hat, xi1) - 1.9)
    assert np.all(err <= np.linalg.norm(c_hat - 1.0) + 1e-12)  # triangle inequality


@pytest.mark.parametrize("law", [
    GradientLaw(gamma=[1.0, 2.0, 3.0], beta=0.8, omega0=[1.0, 0.2, 0.0]),
    ProjectionLaw(gamma=20.0, beta=0.8, omega0=[1.0, 0.2, 0.0], r_min=0.5),
    LeastSquaresLaw(beta=0.8, omega0=[1.0, 0.2, 0.0]),
])
def test_batching(law):
    n = law.n_states
    z = law.initial_state + 0.1 * RNG.normal(size=(4, 3, n)) * np.r_[np.ones(3), np.zeros(n - 3)]
    phi = RNG.normal(size=(4, 3, 3))
    mu = RNG.normal(size=(4, 3))
    batched = law.rate(z, mu, phi)
    assert batched.shape == (4, 3, n)
    for i in range(4):
        for j in range(3):
            assert np.allclose(batched[i, j], law.rate(z[i, j], mu[i, j], phi[i, j]), atol=1e-14)
    assert len(law.state_names) == n


def test_least_squares_rate_shape_and_symmetry():
    P = np.eye(3) * 5.0
    od, Pd = least_squares_rate(0.3, np.array([1.0, 2.0, 0.5]), np.zeros(3), P, 0.8, 0.1, 100.0)
    assert od.shape == (3,) and Pd.shape == (3, 3) and np.allclose(Pd, Pd.T)


@pytest.mark.parametrize("kwargs, field, match", [
    ({"gamma": [[1, 2, 0], [0, 1, 0], [0, 0, 1]]}, "estimator.gamma", "symmetric"),
    ({"gamma": -1.0}, "estimator.gamma", "positive definite"),
    ({"beta": 0.0}, "estimator.beta", "> 0"),
    ({"omega0": [1.0, 0.0]}, "estimator.omega0", "3 finite entries"),
])
def test_law_errors(kwargs, field, match):
    base = {"gamma": 20.0, "beta": 0.8, "omega0": [1.0, 0.2, 0.0]} | kwargs
    with pytest.raises(MmctlInputError, match=match) as info:
        GradientLaw(**base)
    assert info.value.field == field
    with pytest.raises(MmctlInputError, match="below r_min"):
        ProjectionLaw(gamma=1.0, beta=1.0, omega0=[0.05, 0, 0], r_min=0.1)
    with pytest.raises(MmctlInputError, match="p_max"):
        LeastSquaresLaw(beta=1.0, omega0=[1, 0, 0], p0=10.0, p_max=1.0)


# --------------------------------------------------------------------------- sensors


@pytest.mark.parametrize("curve", [paths.Circle(1.9, (1.0, 1.0)), paths.Ellipse(a=3.0, b=1.0)])
def test_sensor_rate_is_the_derivative_of_the_distance(curve):
    sensor = PathSensor(curve)
    p = RNG.normal(size=(30, 2)) * 2 + np.array([0.5, 0.5])
    pdot = RNG.normal(size=(30, 2))
    h = 1e-6
    reading = sensor.measure(None, p, pdot)
    fd = (sensor.measure(None, p + h * pdot, pdot).true_distance - sensor.measure(None, p - h * pdot, pdot).true_distance) / (2 * h)
    ok = reading.margin > 0.05  # away from the centres of curvature, where the distance is not smooth
    assert np.allclose(fd[ok], reading.rate[ok], atol=1e-6)
    single = [sensor.measure(0.0, p[i], pdot[i]) for i in range(5)]
    assert np.allclose([s.rate for s in single], reading.rate[:5], atol=1e-12)
    if isinstance(curve, paths.Circle):
        xi1, xi2 = circle_signals(p, pdot)
        assert np.allclose(reading.distance, xi1) and np.allclose(reading.rate, xi2)  # (4.1), (4.2)


def test_sensor_noise_is_seeded_and_a_function_of_time():
    mk = lambda seed, **kw: PathSensor(paths.Circle(1.0), noise_std=0.01, rate_noise_std=0.02, noise_dt=0.1, seed=seed, **kw)  # noqa: E731
    s1, s2 = mk(3), mk(3)
    k = np.arange(20000)
    n = s1.noise(k * 0.1)
    assert np.array_equal(n, s2.noise(k * 0.1))  # deterministic
    assert np.allclose(n, s1.noise_samples(k))  # the samples on the grid ...
    mid = s1.noise(0.15)
    assert np.allclose(mid, 0.5 * (s1.noise_samples(1) + s1.noise_samples(2)))  # ... linearly interpolated
    assert np.std(n[:, 0]) == pytest.approx(0.01, rel=0.05) and np.std(n[:, 1]) == pytest.approx(0.02, rel=0.05)
    assert not np.array_equal(n, mk(4).noise(k * 0.1))
    # with a hold the noise is constant over each hold interval (it is held with the sample)
    held = mk(3, hold=0.1, table=SampleTable(0.1))
    assert np.array_equal(held.noise(0.05), held.noise(0.0999)) and not np.array_equal(held.noise(0.05), held.noise(0.15))
    clean = PathSensor(paths.Circle(1.0))
    p, v = np.array([2.0, 0.0]), np.array([0.0, 1.0])
    assert s1.measure(0.05, p, v).distance == pytest.approx(clean.measure(0.05, p, v).distance + s1.noise(0.05)[0])
    assert s1.measure(None, p, v).distance == clean.measure(None, p, v).distance


def test_sensor_hold_reads_its_table():
    table = SampleTable(0.1)
    sensor = PathSensor(paths.Circle(1.0), hold=0.1, table=table)
    table.values.extend([(1.0, 2.0), (3.0, 4.0)])
    r = sensor.measure(np.array([0.0, 0.099, 0.1, 0.15]), np.zeros((4, 2)) + 2.0, np.zeros((4, 2)))
    assert np.array_equal(r.distance, [1.0, 1.0, 3.0, 3.0]) and np.array_equal(r.rate, [2.0, 2.0, 4.0, 4.0])
    assert np.allclose(r.true_distance, 2 * np.sqrt(2) - 1)  # the noise-free value is kept for the metrics
    with pytest.raises(MmctlInputError, match="sample table"):
        PathSensor(paths.Circle(1.0), hold=0.1).measure(0.0, np.array([2.0, 0.0]), np.zeros(2))
