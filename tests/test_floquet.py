"""Generic Floquet machinery (mmctl.analysis.floquet): closed forms the robot's analysis rests on.

* LTI: the monodromy is expm(A T) and the exponents are eig(A), also where e^{λT} underflows
  against 1 in the monodromy matrix (periodic Schur), with defective blocks reported as blocks;
* the Hopf normal form's limit cycle: multipliers 1 and e^{-4π}, found by the generic shooting;
* the batched central-difference Jacobian; the self-checks (trivial multiplier, Liouville).
"""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from mmctl.analysis.floquet import (
    FloquetOptions,
    central_difference_jacobian,
    floquet_analysis,
    monodromy_factors,
    monodromy_matrix,
    periodic_schur,
)
from mmctl.analysis.orbits import shoot_periodic_orbit
from mmctl.errors import MmctlInputError

TWO_PI = 2.0 * math.pi


def linear(A):
    A = np.asarray(A, dtype=float)
    return lambda t, x: np.asarray(x) @ A.T


def hopf(t, x):
    # Hopf normal form: x' = x - y - x r^2, y' = x + y - y r^2; limit cycle r = 1, period 2π,
    # radial exponent d/dr (r - r^3) = -2 at r = 1 -> multipliers 1 and e^{-4π}
    x1, x2 = x[..., 0], x[..., 1]
    r2 = x1**2 + x2**2
    return np.stack([x1 - x2 - x1 * r2, x1 + x2 - x2 * r2], axis=-1)


def designed_like_A():
    """The robot's designed spectrum: -28, a defective -5 pair, two defective -3 pairs, plus -0.5 and 0-ish."""
    J5 = np.array([[0.0, 1.0], [-25.0, -10.0]])  # s^2 + 10 s + 25: double pole -5, one Jordan block
    J3 = np.array([[0.0, 1.0], [-9.0, -6.0]])  # double pole -3
    A = np.zeros((8, 8))
    A[0, 0] = -28.0
    A[1:3, 1:3] = J5
    A[3:5, 3:5] = J3
    A[5:7, 5:7] = J3
    A[7, 7] = -0.5
    A[7, 0] = 1.0  # couplings keep it non-normal
    A[3, 1] = 0.7
    rng = np.random.default_rng(1)
    Q, _ = np.linalg.qr(rng.normal(size=(8, 8)))
    return Q @ A @ Q.T


@pytest.fixture(params=[
    np.array([[0.0, 1.0], [-2.0, -0.3]]),
    np.array([[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.5], [0.0, 0.0, -0.2]]),
    np.array([[0.1, 1.0], [0.0, 0.1]]),  # unstable, defective
], ids=["oscillator", "complex-pair", "jordan-unstable"])
def lti(request):
    return request.param


def test_lti_monodromy_is_expm(lti):
    T = 1.3
    M = monodromy_matrix(linear(lti), T, np.zeros(lti.shape[0]), options=FloquetOptions(magnus_steps=64))
    np.testing.assert_allclose(M, expm(lti * T), rtol=1e-12, atol=1e-12)


def test_lti_exponents_are_eigenvalues(lti):
    T = 1.0  # imaginary parts below pi/T: no aliasing
    res = floquet_analysis(linear(lti), T, np.zeros(lti.shape[0]))
    ev = np.linalg.eigvals(lti)
    for e in ev:
        assert np.min(np.abs(res.exponents - e)) < 1e-6, (res.exponents, ev)
    assert res.trivial_index is None and math.isnan(res.trivial_residual)  # an equilibrium has no phase direction
    assert res.liouville_residual == pytest.approx(0.0, abs=1e-9)


def test_strongly_stable_modes_are_resolved_where_the_monodromy_matrix_fails():
    A = designed_like_A()
    T = TWO_PI
    res = floquet_analysis(linear(A), T, np.zeros(8))
    want = np.sort(np.linalg.eigvals(A).real)[::-1]
    got = np.sort(res.exponents.real)[::-1]
    # block means exact; individual exponents of a defective block split by ~sqrt(error)
    np.testing.assert_allclose(np.sort(res.block_mean)[::-1], [-0.5, -3, -3, -3, -3, -5, -5, -28], atol=1e-8)
    np.testing.assert_allclose(got, want, atol=1e-4)
    assert [b - a for a, b in res.blocks] == [1, 4, 2, 1]  # -3 x4 and -5 x2 kept as blocks
    assert res.log_multipliers[-1].real == pytest.approx(-28 * T, rel=1e-10)  # e^{-176}: far below 1e-16 * |M|
    # the explicit monodromy loses it: its eigenvalues below ~1e-16 are rounding noise
    M = res.factors.matrix()
    lost = np.sort(np.abs(np.linalg.eigvals(M)))[0]
    assert abs(math.log(lost) / T + 28.0) > 1.0


def test_complex_pair_imaginary_part():
    A = np.array([[-1.0, -2.0], [2.0, -1.0]])
    res = floquet_analysis(linear(A), 1.0, np.zeros(2))
    assert res.blocks == ((0, 2),)
    np.testing.assert_allclose(sorted(res.exponents.imag), [-2.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(res.exponents.real, [-1.0, -1.0], atol=1e-9)


def test_hopf_multipliers():
    res = floquet_analysis(hopf, TWO_PI, np.array([1.0, 0.0]))
    assert res.trivial_index == 0
    assert abs(res.trivial_exponent) < 1e-9
    assert res.trivial_residual < 1e-8
    assert res.multipliers_abs[1] == pytest.approx(math.exp(-4 * math.pi), rel=1e-7)
    assert res.exponents[1].real == pytest.approx(-2.0, abs=1e-8)
    # Liouville: tr Df = 2 - 4 r^2 = -2 on the cycle
    assert res.mean_trace == pytest.approx(-2.0, abs=1e-9)
    assert abs(res.liouville_residual) < 1e-9
    assert res.orbitally_stable
    # eigenvectors: the phase direction is the tangent (0, 1), the other the radius (1, 0)
    assert abs(res.eigenvectors[1, 0]) == pytest.approx(1.0, abs=1e-6)
    assert abs(res.eigenvectors[0, 1]) == pytest.approx(1.0, abs=1e-6)
    B = res.transverse_monodromy()
    assert B.shape == (1, 1) and B[0, 0] == pytest.approx(math.exp(-4 * math.pi), rel=1e-6)


def test_hopf_orbit_found_by_shooting():
    res = shoot_periodic_orbit(hopf, np.array([1.3, 0.0]), 5.5, lambda X: np.asarray(X)[..., 1], tol=1e-10)
    assert res.converged, res.message
    assert res.period == pytest.approx(TWO_PI, abs=1e-9)
    assert np.hypot(*res.x0) == pytest.approx(1.0, abs=1e-9)


def test_shooting_reports_failure_without_orbit():
    # x' = 1 (no periodic orbit at all): the residual cannot vanish
    res = shoot_periodic_orbit(lambda t, x: np.ones_like(np.asarray(x)), np.array([0.0]), 1.0,
                               lambda X: np.asarray(X)[..., 0] - 0.5, max_iter=4)
    assert not res.converged and res.message


def test_jacobian_batched_and_exact():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(4, 3, 2))
    J = central_difference_jacobian(hopf, 0.0, X, order=4)
    assert J.shape == (4, 3, 2, 2)
    for idx in np.ndindex(4, 3):
        np.testing.assert_allclose(J[idx], central_difference_jacobian(hopf, 0.0, X[idx], order=4), rtol=0, atol=1e-12)
    x1, x2 = X[..., 0], X[..., 1]
    exact = np.stack([np.stack([1 - 3 * x1**2 - x2**2, -1 - 2 * x1 * x2], -1),
                      np.stack([1 - 2 * x1 * x2, 1 - x1**2 - 3 * x2**2], -1)], -2)
    np.testing.assert_allclose(J, exact, atol=1e-9)
    np.testing.assert_allclose(central_difference_jacobian(hopf, 0.0, X), exact, atol=1e-8)


def test_periodic_schur_of_a_random_product():
    rng = np.random.default_rng(5)
    factors = np.array([np.eye(4) + 0.3 * rng.normal(size=(4, 4)) for _ in range(6)])
    schur = periodic_schur(factors)
    M = np.eye(4)
    for F in factors:
        M = F @ M
    ev = np.linalg.eigvals(M)
    got = np.exp(schur.log_multipliers)
    for e in ev:
        assert np.min(np.abs(got - e)) < 1e-8 * max(1.0, abs(e))
    # Q0^T M Q0 is block upper triangular
    Tm = schur.Q0.T @ M @ schur.Q0
    for a, b in schur.blocks:
        assert np.max(np.abs(Tm[b:, a:b]), initial=0.0) < 1e-10


def test_factors_apply_without_forming_the_matrix():
    fac = monodromy_factors(hopf, TWO_PI, np.array([1.0, 0.0]))
    v = np.array([0.3, -0.7])
    np.testing.assert_allclose(fac.apply(v), fac.matrix() @ v, atol=1e-14)
    assert fac.boundaries[0] == 0.0 and fac.boundaries[-1] == TWO_PI


@pytest.mark.parametrize("kwargs, field", [
    ({"rtol": -1.0}, "floquet.rtol"),
    ({"magnus_steps": 0}, "floquet.magnus_steps"),
    ({"min_periods": 5, "max_periods": 2}, "floquet.min_periods"),
])
def test_bad_options(kwargs, field):
    with pytest.raises(MmctlInputError, match=field.replace(".", r"\.")):
        FloquetOptions(**kwargs)


def test_bad_period():
    with pytest.raises(MmctlInputError, match="period"):
        floquet_analysis(hopf, -1.0, np.array([1.0, 0.0]))


def _identical_pade_channels(order: int, d: float = 0.03):
    """A slow rotating plant driving four IDENTICAL Padé-delay channels that feed back weakly (the shape of
    a loop with an input delay on four channels: equal multipliers, factors spanning e^{-50} .. 1)."""
    from mmctl.actuation import PadeDelay

    Ap, Bp, Cp, _ = PadeDelay(d, order).matrices()
    m = Ap.shape[0]
    A = np.zeros((2 + 4 * m, 2 + 4 * m))
    A[:2, :2] = [[-0.3, 1.0], [-1.0, -0.3]]
    for c in range(4):
        s = 2 + c * m
        A[s:s + m, s:s + m] = Ap
        A[s:s + m, 0] = Bp
        A[1, s:s + m] += 0.05 * Cp
    return A


def test_periodic_schur_stops_when_couplings_stall_at_the_rounding_floor(monkeypatch):
    # Four identical Padé-4 channels: some couplings below block_tol stop decaying near 1e-10 (rounding), so the
    # old rule (below 1e-4 block_tol, or a block above block_tol) never held and the iteration ran max_periods
    # (a Padé-8 robot loop: 4000 passes, 247 s); the floor rule stops it with the exponents = eig(A).
    from mmctl.analysis import floquet

    A = _identical_pade_channels(4)
    T, K = 2 * math.pi, 64
    factors = np.repeat(expm(A * T / K)[None], K, axis=0)
    opts = FloquetOptions(max_periods=200)
    s = periodic_schur(factors, options=opts)
    assert s.passes < opts.max_periods
    stalled = s.coupling[(s.coupling < opts.block_tol) & (s.coupling > opts.block_tol * 1e-4)]
    assert stalled.size >= 1  # the case exercises the rule
    lam = np.linalg.eigvals(A)
    ex = s.log_multipliers / T
    # every exponent (the fastest near -190 1/s) matched one to one with an eigenvalue of A
    assert floquet._match_spread(ex, lam, T) < 1e-6 * np.max(np.abs(lam))
    slow = np.sort(ex.real)[-2:]
    np.testing.assert_allclose(slow, np.sort(lam.real)[-2:], rtol=1e-10)
    # without the floor rule the same product runs to max_periods
    monkeypatch.setattr(floquet, "_FLOOR_WINDOW", 10**9)
    assert periodic_schur(factors, options=opts).passes == opts.max_periods
