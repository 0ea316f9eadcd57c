"""The compiled periodic QR pass (mmctl.engine.periodic_qr) against the numpy loop (mmctl.analysis.floquet._qr_pass_numpy).

One pass of the periodic QR iteration (Bojanczyk, Golub, Van Dooren 1992): F_k Q_k = Q_{k+1} R_k, R_k upper
triangular with a non-negative diagonal (unique for full rank).  Checked: the two routes agree on random
factors and on strongly graded ones (rows scaled 1e-200 .. 1, the well-posed ordering); on column-graded
factors, where the trailing columns of Q are ill-determined, each route's backward error is at rounding;
``periodic_schur`` gives the same multipliers by both routes on the rotating frame with a fast lag
(closed-form exponents, factors spanning e^{-500 h} .. 1); MMCTL_ENGINE, a cold cache and a missing numba take
the numpy loop.
"""

import math
import sys

import numpy as np
import pytest

from periodic_systems import TWO_PI, rotating_lag_system  # tests/periodic_systems.py

from mmctl.analysis import floquet
from mmctl.analysis.floquet import FloquetOptions, monodromy_factors, periodic_schur

pqr = pytest.importorskip("mmctl.engine.periodic_qr")


def _orthogonal(rng, n):
    q, r = np.linalg.qr(rng.normal(size=(n, n)))
    return q * np.sign(np.diag(r))


def _relative(a, b):
    """Largest ||a_k - b_k||_F / ||b_k||_F over the leading axis (or the one matrix)."""
    a, b = np.atleast_3d(a), np.atleast_3d(b)
    return float(np.max(np.linalg.norm(a - b, axis=(-2, -1)) / np.linalg.norm(b, axis=(-2, -1))))


def _check_pass(factors, Q0, Q, Rs, backward_tol=1e-13):
    """R_k upper triangular with diag >= 0, Q orthogonal, and F_k Q_k = Q_{k+1} R_k to rounding (re-run step by step)."""
    n = Q0.shape[0]
    assert Rs.shape == factors.shape
    assert np.all(np.tril(Rs, -1) == 0.0)
    assert np.all(np.diagonal(Rs, axis1=1, axis2=2) >= 0.0)
    assert np.max(np.abs(Q.T @ Q - np.eye(n))) < 1e-13
    # the Q_k of the pass: Q_{k+1} = F_k Q_k R_k^{-1} is unstable for graded R, so re-run the pass one factor at a time
    Qk = Q0
    for k, F in enumerate(factors):
        Qn, R = pqr.periodic_qr_pass(F[None], Qk)
        np.testing.assert_array_equal(R[0], Rs[k])  # one factor at a time = the whole pass
        assert np.linalg.norm(F @ Qk - Qn @ R[0]) <= backward_tol * np.linalg.norm(F)
        Qk = Qn
    np.testing.assert_array_equal(Qk, Q)


def test_compiled_pass_equals_the_numpy_pass_on_random_factors():
    rng = np.random.default_rng(11)
    n, K = 41, 64
    factors = rng.normal(size=(K, n, n)) / math.sqrt(n)
    Q0 = _orthogonal(rng, n)
    Qc, Rc = pqr.periodic_qr_pass(factors, Q0)
    Qn, Rn = floquet._qr_pass_numpy(factors, Q0)
    assert _relative(Qc, Qn) < 1e-12
    assert _relative(Rc, Rn) < 1e-12
    _check_pass(factors, Q0, Qc, Rc)


def test_compiled_pass_equals_the_numpy_pass_on_row_graded_factors():
    # F_k = diag(1 .. 1e-200) U_k: rows graded, largest first (Householder is row-wise stable in that order, and
    # the QR is well determined by the rows' relative accuracy: two Householder codes agree here)
    rng = np.random.default_rng(12)
    n, K = 41, 48
    d = 10.0 ** (-200.0 * np.arange(n) / (n - 1))
    factors = np.array([d[:, None] * _orthogonal(rng, n) for _ in range(K)])
    Q0 = _orthogonal(rng, n)
    Qc, Rc = pqr.periodic_qr_pass(factors, Q0)
    Qn, Rn = floquet._qr_pass_numpy(factors, Q0)
    assert _relative(Qc, Qn) < 1e-12
    assert _relative(Rc, Rn) < 1e-12
    assert np.min(np.abs(np.diagonal(Rc, axis1=1, axis2=2))) < 1e-190  # the grading is carried, not flushed
    _check_pass(factors, Q0, Qc, Rc)


@pytest.mark.parametrize("shape", ["U D", "U D V"])
def test_compiled_pass_on_column_graded_factors_is_backward_stable(shape):
    # F_k = U_k diag(1 .. 1e-200) (V_k): Q's trailing columns are ill determined (cond ~ 1e200: a different
    # rounding order moves them by O(1)), so the property is the backward error of each step, by both routes
    rng = np.random.default_rng(13)
    n, K = 41, 24
    d = 10.0 ** (-200.0 * np.arange(n) / (n - 1))
    factors = np.array([(_orthogonal(rng, n) * d[None, :]) @ (_orthogonal(rng, n) if shape == "U D V" else np.eye(n))
                        for _ in range(K)])
    Q0 = _orthogonal(rng, n)
    Qc, Rc = pqr.periodic_qr_pass(factors, Q0)
    _check_pass(factors, Q0, Qc, Rc)
    Qn, Rn = floquet._qr_pass_numpy(factors, Q0)
    assert np.all(np.diagonal(Rn, axis1=1, axis2=2) >= 0.0)
    # R_k's well-determined part: its diagonal's leading entries are the factors' scale, by both routes
    np.testing.assert_allclose(Rc[:, 0, 0], Rn[:, 0, 0], rtol=1e-12)


def test_non_finite_factors_take_the_numpy_loop():
    rng = np.random.default_rng(14)
    factors = rng.normal(size=(3, 4, 4))
    factors[1, 2, 3] = np.nan
    with pytest.raises(np.linalg.LinAlgError):
        pqr.periodic_qr_pass(factors, np.eye(4))
    Q, Rs = floquet._qr_pass(factors, np.eye(4), "compiled")
    Qn, Rn = floquet._qr_pass_numpy(factors, np.eye(4))
    np.testing.assert_array_equal(Rs, Rn)  # NaNs where numpy's QR gives them
    assert np.isnan(Q).any()


def _spy_routes(monkeypatch):
    calls = []
    numpy_pass, compiled_pass = floquet._qr_pass_numpy, pqr.periodic_qr_pass
    monkeypatch.setattr(floquet, "_qr_pass_numpy", lambda *a: (calls.append("numpy"), numpy_pass(*a))[1])
    monkeypatch.setattr(pqr, "periodic_qr_pass", lambda *a: (calls.append("compiled"), compiled_pass(*a))[1])
    return calls


def test_the_engine_decides_the_route(monkeypatch):
    from mmctl.engine import cache

    factors = np.random.default_rng(15).normal(size=(4, 3, 3))
    calls = _spy_routes(monkeypatch)
    for env, route in (("numpy", "numpy"), ("compiled", "compiled")):
        monkeypatch.setenv("MMCTL_ENGINE", env)
        calls.clear()
        periodic_schur(factors, options=FloquetOptions(max_periods=3, min_periods=3))
        assert set(calls) == {route}
    # auto with a cold cache: the numpy loop (and the kernels compile in the background)
    monkeypatch.delenv("MMCTL_ENGINE")
    started = []
    monkeypatch.setattr(cache, "cache_is_warm", lambda: False)
    monkeypatch.setattr(cache, "warm_up_in_background", lambda: started.append(True))
    calls.clear()
    periodic_schur(factors, options=FloquetOptions(max_periods=3, min_periods=3))
    assert set(calls) == {"numpy"} and started
    # no numba (mmctl.engine.field cannot be imported): the numpy loop
    monkeypatch.setitem(sys.modules, "mmctl.engine.field", None)
    calls.clear()
    periodic_schur(factors, options=FloquetOptions(max_periods=3, min_periods=3), engine="compiled")
    assert set(calls) == {"numpy"}


def test_periodic_schur_multipliers_are_the_same_by_both_routes(monkeypatch):
    # the rotating frame with a fast lag (tests/periodic_systems.py): exponents eig(A0 - omega J) and `fast`,
    # factors spanning e^{-500 h} .. 1 (the shape of a Padé-delay loop's)
    fast = -500.0
    f, A_of, slow = rotating_lag_system(fast)
    T = 1.0  # 2 pi / omega
    fac = monodromy_factors(f, T, np.zeros(3), orbit=lambda t: np.zeros((3, np.size(t))),
                            jacobian=lambda t, X: A_of(t), options=FloquetOptions(magnus_steps=256))
    results = {}
    for env in ("numpy", "compiled"):
        monkeypatch.setenv("MMCTL_ENGINE", env)
        results[env] = periodic_schur(fac.factors)
    a, b = results["numpy"], results["compiled"]
    assert a.passes == b.passes
    assert np.max(np.abs(a.log_multipliers - b.log_multipliers)) <= 1e-12 * np.max(np.abs(a.log_multipliers))
    np.testing.assert_allclose(a.R, b.R, rtol=0, atol=1e-12 * np.max(np.abs(a.R)))
    # and they are the closed form's
    exact = np.sort(np.concatenate([slow.real, [fast]]))[::-1]
    got = np.sort(b.log_multipliers.real / T)[::-1]
    np.testing.assert_allclose(got, exact, rtol=1e-6)
    # the engine keyword forces the route as the environment does
    monkeypatch.delenv("MMCTL_ENGINE")
    c = periodic_schur(fac.factors, engine="numpy")
    np.testing.assert_array_equal(c.log_multipliers, a.log_multipliers)
