"""Tests of mmctl.paths: closed curves, curvature (3.34)-(3.37) and the projection (3.7)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq
from scipy.special import ellipe

from mmctl.errors import MmctlInputError
from mmctl.paths import (
    TWO_PI,
    Circle,
    ClosedCurve,
    Ellipse,
    FourierCurve,
    ParametricCurve,
    Projection,
    SplineCurve,
    wrap_to_period,
)

WAYPOINTS = [[0.0, 0.0], [2.0, -0.3], [3.0, 1.0], [2.5, 2.5], [1.0, 2.0], [-0.5, 1.2]]


def _stack(*cols):
    return np.stack(cols, axis=-1)


def _rotated_ellipse_callables(a=1.5, b=0.7, phi=0.4, c=(0.3, -0.2)):
    R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    A = R @ np.diag([a, b])

    def f(k):
        def fn(lam):
            lam = np.asarray(lam, float)
            cs = [np.cos(lam), np.sin(lam), -np.cos(lam), -np.sin(lam)]
            u = _stack(cs[-k % 4], cs[(1 - k) % 4])  # k-th derivative of (cos, sin)
            return u @ A.T + (np.asarray(c) if k == 0 else 0.0)

        return fn

    return f(0), f(1), f(2), f(3)


CURVES = {
    "circle": lambda: Circle(radius=1.3, center=(0.5, -1.0)),
    "ellipse": lambda: Ellipse(a=2.0, b=1.0, center=(1.0, 1.0)),
    "ellipse-rotated": lambda: Ellipse(a=1.5, b=0.6, center=(-0.5, 0.2), angle=0.7),
    "fourier-limacon": lambda: FourierCurve(x_cos=[0.15, 1.0, 0.15], x_sin=[0, 0, 0], y_cos=[0, 0, 0], y_sin=[0, 1.0, 0.15]),
    "fourier-kidney": lambda: FourierCurve(x_cos=[0.4, 1.0, 0.4], x_sin=[0, 0, 0], y_cos=[0, 0, 0], y_sin=[0, 1.0, 0.4]),
    "fourier-cw": lambda: FourierCurve(x_cos=[0, 1.2, 0.1], x_sin=[0, 0.1, 0], y_cos=[0.3, 0, 0], y_sin=[0, -0.9, 0.05]),
    "spline": lambda: SplineCurve(waypoints=WAYPOINTS),
    "spline-cw": lambda: SplineCurve(waypoints=WAYPOINTS[::-1]),
    "parametric": lambda: ParametricCurve(*_rotated_ellipse_callables()),
}


@pytest.fixture(scope="module", params=sorted(CURVES))
def curve(request) -> ClosedCurve:
    return CURVES[request.param]()


def _knot_safe(curve, lam, h):
    """Parameters farther than 2h from a spline knot (sigma''' jumps there)."""
    if isinstance(curve, SplineCurve):
        knots = curve._knots
        dist = np.min(np.abs(wrap_to_period(lam[:, None] - knots[None, :] + math.pi) - math.pi), axis=1)
        return lam[dist > 2 * h]
    return lam


# ----------------------------------------------------------------------------- derivatives
def test_derivatives_match_central_differences(curve):
    h = 1e-5
    lam = _knot_safe(curve, np.linspace(0.01, TWO_PI, 97), h)
    d = curve.derivatives(lam)
    plus, minus = curve.derivatives(lam + h), curve.derivatives(lam - h)
    for k in range(3):
        fd = (plus[k] - minus[k]) / (2 * h)
        scale = 1.0 + np.max(np.abs(d[k + 1]))
        np.testing.assert_allclose(d[k + 1], fd, atol=1e-7 * scale, err_msg=f"derivative {k + 1}")
    for arr in d:
        assert arr.shape == lam.shape + (2,)


def test_periodic_and_shapes(curve):
    lam = np.linspace(-3.0, 3.0, 12).reshape(3, 4)
    a, b = curve.derivatives(lam), curve.derivatives(lam + TWO_PI)
    for x, y in zip(a, b):
        assert x.shape == (3, 4, 2)
        np.testing.assert_allclose(x, y, atol=1e-11)
    assert curve.sigma(0.3).shape == (2,)
    assert curve.curvature(lam).shape == (3, 4)
    r, c = curve.osculating_circle(lam)
    assert r.shape == (3, 4) and c.shape == (3, 4, 2)
    assert curve.outward_normal(lam).shape == (3, 4, 2)


# ----------------------------------------------------------------------------- curvature
def test_circle_curvature_and_center():
    c = Circle(radius=1.7, center=(0.3, -2.0))
    lam = np.linspace(0, TWO_PI, 13)
    np.testing.assert_allclose(c.curvature(lam), 1 / 1.7, rtol=1e-14)
    np.testing.assert_allclose(c.curvature_center(lam), np.broadcast_to([0.3, -2.0], (13, 2)), atol=1e-14)
    assert c.orientation == 1


def test_clockwise_circle_negative_curvature_same_center():
    cw = FourierCurve(x_cos=[0.3, 1.7], x_sin=[0, 0], y_cos=[-2.0, 0], y_sin=[0, -1.7])
    lam = np.linspace(0, TWO_PI, 13)
    assert cw.orientation == -1
    np.testing.assert_allclose(cw.curvature(lam), -1 / 1.7, rtol=1e-13)
    np.testing.assert_allclose(cw.curvature_center(lam), np.broadcast_to([0.3, -2.0], (13, 2)), atol=1e-13)
    assert cw.is_strictly_convex()


def test_ellipse_vertex_curvature():
    a, b = 2.0, 1.0
    e = Ellipse(a=a, b=b, center=(1.0, 1.0))
    k = e.curvature([0.0, math.pi / 2, math.pi, 3 * math.pi / 2])
    np.testing.assert_allclose(k, [a / b**2, b / a**2, a / b**2, b / a**2], rtol=1e-14)
    # Centre of curvature of the vertex (a, 0) + c lies at (a - b^2/a, 0) + c.
    np.testing.assert_allclose(e.curvature_center(0.0), [1.0 + a - b**2 / a, 1.0], atol=1e-14)
    # Rotation does not change curvature.
    er = Ellipse(a=a, b=b, center=(1.0, 1.0), angle=1.1)
    np.testing.assert_allclose(er.curvature([0.0, math.pi / 2]), [a / b**2, b / a**2], rtol=1e-13)


def test_osculating_circle_has_second_order_contact(curve):
    lam = np.linspace(0.05, TWO_PI, 17)
    radius, center = curve.osculating_circle(lam)
    s0, s1, _, _ = curve.derivatives(lam)
    # Touches the curve ...
    np.testing.assert_allclose(np.linalg.norm(s0 - center, axis=-1), radius, rtol=1e-11)
    # ... with the same tangent ...
    np.testing.assert_allclose(np.sum((s0 - center) * s1, axis=-1) / (radius * np.linalg.norm(s1, axis=-1)), 0, atol=1e-11)
    # ... and the same curvature: the gap to the curve is O(delta^3), not O(delta^2).
    def gap(delta):
        return np.abs(np.linalg.norm(curve.sigma(lam + delta) - center, axis=-1) - radius)

    if isinstance(curve, SplineCurve):  # sigma''' jumps at the knots: compare away from them
        keep = np.isin(lam, _knot_safe(curve, lam, 2e-2))
    else:
        keep = np.ones(lam.shape, bool)
    g1, g2 = gap(1e-2)[keep], gap(5e-3)[keep]
    big = g1 > 1e-12
    assert np.all(g2[big] / g1[big] < 0.2)  # ratio 1/8 for a cubic gap, 1/4 for a quadratic one


def test_osculating_radius_is_inverse_abs_curvature(curve):
    lam = np.linspace(0, TWO_PI, 11)
    r, _ = curve.osculating_circle(lam)
    np.testing.assert_allclose(r, 1 / np.abs(curve.curvature(lam)), rtol=1e-14)


# ----------------------------------------------------------------------------- Fourier = closed forms
def test_fourier_equals_circle_and_ellipse():
    lam = np.linspace(0, TWO_PI, 23)
    pairs = [
        (Circle(radius=1.5, center=(0.2, 0.4)), FourierCurve([0.2, 1.5], [0, 0], [0.4, 0], [0, 1.5])),
        (Ellipse(a=2.0, b=1.0, center=(1.0, 1.0)), FourierCurve([1.0, 2.0], [0, 0], [1.0, 0], [0, 1.0])),
    ]
    pts = np.random.default_rng(3).normal(size=(50, 2)) * 2 + 0.7
    for closed, fourier in pairs:
        for x, y in zip(closed.derivatives(lam), fourier.derivatives(lam)):
            np.testing.assert_allclose(x, y, atol=1e-14)
        np.testing.assert_allclose(closed.length, fourier.length, rtol=1e-13)
        a, b = closed.project(pts), fourier.project(pts)
        np.testing.assert_allclose(a.distance, b.distance, atol=1e-12)
        dl = wrap_to_period(a.lam - b.lam + math.pi) - math.pi
        np.testing.assert_allclose(dl, 0, atol=1e-11)


def test_lengths():
    assert Circle(radius=1.3).length == pytest.approx(TWO_PI * 1.3, rel=1e-14)
    a, b = 2.0, 1.0
    assert Ellipse(a=a, b=b, angle=0.3).length == pytest.approx(4 * a * ellipe(1 - b**2 / a**2), rel=1e-13)
    square = SplineCurve([[0, 0], [1, 0], [1, 1], [0, 1]])
    lam = np.linspace(0, TWO_PI, 200001)
    s = square.sigma(lam)
    assert square.length == pytest.approx(np.sum(np.linalg.norm(np.diff(s, axis=0), axis=1)), rel=1e-8)


# ----------------------------------------------------------------------------- signed distance, normal
def test_circle_signed_distance_closed_form():
    c = Circle(radius=1.2, center=(0.5, -0.5))
    p = np.random.default_rng(0).normal(size=(200, 2)) * 2
    expected = np.linalg.norm(p - [0.5, -0.5], axis=-1) - 1.2
    np.testing.assert_allclose(c.signed_distance(p), expected, atol=1e-14)
    # The generic algorithm on the same circle agrees.
    f = FourierCurve([0.5, 1.2], [0, 0], [-0.5, 0], [0, 1.2])
    np.testing.assert_allclose(f.signed_distance(p), expected, atol=1e-12)


def test_outward_normal_points_outside(curve):
    lam = np.linspace(0, TWO_PI, 41, endpoint=False)
    n = curve.outward_normal(lam)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, rtol=1e-14)
    s = curve.sigma(lam)
    np.testing.assert_allclose(np.sum(n * curve.derivatives(lam)[1], axis=-1), 0, atol=1e-12)
    eps = 1e-3
    assert np.all(curve.signed_distance(s + eps * n) > 0)
    assert np.all(curve.signed_distance(s - eps * n) < 0)
    np.testing.assert_allclose(curve.signed_distance(s + eps * n), eps, rtol=1e-6)


def test_signed_distance_independent_of_orientation():
    ccw, cw = SplineCurve(WAYPOINTS), SplineCurve(WAYPOINTS[::-1])
    assert ccw.orientation == 1 and cw.orientation == -1
    p = np.random.default_rng(1).uniform(-2, 4, size=(300, 2))
    np.testing.assert_allclose(ccw.signed_distance(p), cw.signed_distance(p), atol=1e-11)
    assert cw.signed_distance([10.0, 10.0]) > 0
    assert cw.signed_distance([1.5, 1.0]) < 0
    assert cw.length == pytest.approx(ccw.length, rel=1e-12)


# ----------------------------------------------------------------------------- projection accuracy
def _brute_force(curve_sigma, curve_dsigma, p, n=200_000):
    """Dense search, then bisection (brentq) on g = <sigma', p - sigma> around the minimum."""
    lam = np.arange(n) * (TWO_PI / n)
    j = int(np.argmin(np.sum((p - curve_sigma(lam)) ** 2, axis=-1)))
    h = TWO_PI / n

    def g(x):
        return float(np.dot(curve_dsigma(np.array([x]))[0], p - curve_sigma(np.array([x]))[0]))

    root = brentq(g, lam[j] - 2 * h, lam[j] + 2 * h, xtol=1e-15, rtol=8.9e-16, maxiter=200)
    return root % TWO_PI


def _dlam(a, b):
    return np.abs(wrap_to_period(np.asarray(a) - np.asarray(b) + math.pi) - math.pi)


def test_projection_matches_circle_closed_form():
    # The generic numeric projection, on a circle written as a Fourier curve, against Eq. (3.26).
    c = Circle(radius=1.4, center=(0.3, 0.1))
    f = FourierCurve([0.3, 1.4], [0, 0], [0.1, 0], [0, 1.4])
    p = np.random.default_rng(5).normal(size=(400, 2)) * 3
    exact = wrap_to_period(np.arctan2(p[:, 1] - 0.1, p[:, 0] - 0.3))
    np.testing.assert_allclose(c.project(p).lam, exact, atol=0)
    assert np.max(_dlam(f.project(p).lam, exact)) < 1e-12
    for q in p[:20]:
        assert _dlam(f.project(q).lam, c.project(q).lam) < 1e-12


def test_projection_matches_brute_force_ellipse():
    e = Ellipse(a=2.0, b=1.0, center=(1.0, 1.0), angle=0.3)
    rng = np.random.default_rng(7)
    pts = np.concatenate([rng.normal(size=(12, 2)) * 2 + 1, [[4.0, 1.0], [1.0, 2.5], [1.2, 1.6]]])
    pr = e.project(pts)
    for p, lam, uniq in zip(pts, pr.lam, pr.unique):
        assert uniq
        ref = _brute_force(e.sigma, lambda x: e.derivatives(x)[1], p)
        assert _dlam(lam, ref) < 1e-12


def test_projection_matches_brute_force_spline():
    s = SplineCurve(WAYPOINTS)
    # Independent reference: scipy's CubicSpline on the chord-length knots, evaluated by scipy.
    W = np.array(WAYPOINTS)
    chord = np.linalg.norm(np.roll(W, -1, axis=0) - W, axis=1)
    knots = np.concatenate([[0], np.cumsum(chord)]) * TWO_PI / chord.sum()
    ref = CubicSpline(knots, np.vstack([W, W[:1]]), bc_type="periodic")
    lam = np.linspace(0, TWO_PI, 101)
    np.testing.assert_allclose(s.sigma(lam), ref(lam), atol=1e-13)
    np.testing.assert_allclose(s.derivatives(lam)[2], ref(lam, 2), atol=1e-11)
    rng = np.random.default_rng(11)
    pts = np.concatenate([rng.uniform(-1.5, 4.0, size=(12, 2)), [[1.5, 1.0], [4.0, 3.0]]])
    pr = s.project(pts)
    for p, lam_p, uniq in zip(pts, pr.lam, pr.unique):
        if not uniq:
            continue
        r = _brute_force(lambda x: ref(x % TWO_PI), lambda x: ref(x % TWO_PI, 1), p)
        assert _dlam(lam_p, r) < 1e-12


def test_projection_fields(curve):
    p = np.random.default_rng(2).normal(size=(40, 2)) * 1.5 + curve.sigma(np.linspace(0, TWO_PI, 40))
    pr = curve.project(p)
    assert isinstance(pr, Projection)
    assert np.all((pr.lam >= 0) & (pr.lam < TWO_PI))
    np.testing.assert_allclose(pr.point, curve.sigma(pr.lam), atol=1e-14)
    np.testing.assert_allclose(np.abs(pr.distance), np.linalg.norm(p - pr.point, axis=-1), atol=1e-14)
    # First-order condition g = <sigma', p - sigma> = 0 and margin = D / ||sigma'||^2.
    _, s1, s2, _ = curve.derivatives(pr.lam)
    r = p - pr.point
    np.testing.assert_allclose(np.sum(s1 * r, axis=-1) / np.linalg.norm(s1, axis=-1), 0, atol=1e-12)
    a = np.sum(s1 * s1, axis=-1)
    np.testing.assert_allclose(pr.margin, (a - np.sum(s2 * r, axis=-1)) / a, rtol=1e-12)
    # Global: no dense sample is closer.
    dense = curve.sigma(np.linspace(0, TWO_PI, 4000, endpoint=False))
    dmin = np.min(np.linalg.norm(p[:, None, :] - dense[None], axis=-1), axis=1)
    assert np.all(np.abs(pr.distance) <= dmin + 1e-12)


def test_margin_circle_and_center_of_curvature():
    c = Circle(radius=2.0, center=(1.0, 0.0))
    np.testing.assert_allclose(c.project([[1.5, 0.0], [4.0, 0.0], [1.0, 1.0]]).margin, [0.25, 1.5, 0.5], rtol=1e-14)
    # Ellipse: margin vanishes at the centre of curvature of a vertex.
    # At p = eps(0) + (delta, 0), eps(0) = (a - b^2/a, 0): D = ||s'||^2 - <s'', p - s> = a delta, margin a delta / b^2.
    e = Ellipse(a=2.0, b=1.0)
    eps = e.curvature_center(0.0)
    np.testing.assert_allclose(eps, [1.5, 0.0], atol=1e-15)
    for delta in (1e-2, 1e-3):
        pr = e.project(eps + [delta, 0.0])
        assert _dlam(pr.lam, 0.0) < 1e-10 and pr.unique
        assert pr.margin == pytest.approx(2 * delta, rel=1e-8)


# ----------------------------------------------------------------------------- batching / warm start
def test_batch_equals_stacked_singles(curve):
    rng = np.random.default_rng(4)
    p = rng.normal(size=(3, 4, 2)) * 1.5 + 0.5
    pr = curve.project(p)
    assert pr.lam.shape == (3, 4) and pr.point.shape == (3, 4, 2) and pr.unique.shape == (3, 4)
    for idx in np.ndindex(3, 4):
        single = curve.project(p[idx])
        assert np.shape(single.lam) == () and single.point.shape == (2,)
        assert _dlam(single.lam, pr.lam[idx]) < 1e-13
        assert single.distance == pytest.approx(pr.distance[idx], abs=1e-13)
        assert bool(single.unique) == bool(pr.unique[idx])
        assert single.margin == pytest.approx(pr.margin[idx], rel=1e-11, abs=1e-12)
        if np.isfinite(pr.second_gap[idx]):
            assert single.second_gap == pytest.approx(pr.second_gap[idx], abs=1e-12)
        else:
            assert single.second_gap == np.inf


def test_warm_start_same_as_cold(curve):
    # Along a trajectory that crosses the curve and, for some curves, the medial axis.
    t = np.linspace(0, 1, 120)
    centre = curve.sigma(np.linspace(0, TWO_PI, 64, endpoint=False)).mean(axis=0)
    start = curve.sigma(0.3) * 1.8 - 0.8 * centre
    path = start + t[:, None] * (2 * centre - 2 * start + [0.1, 0.05])
    cold = curve.project(path)
    lam_prev, lams = float(cold.lam[0]), []
    for q in path:
        lam_prev = float(curve.project(q, lam0=lam_prev).lam)
        lams.append(lam_prev)
    assert np.max(_dlam(lams, cold.lam)[cold.unique]) < 1e-12
    # Batch warm start, deliberately off (and far off for some rows).
    lam0 = cold.lam + np.where(np.arange(t.size) % 3 == 0, 2.5, 0.02)
    warm = curve.project(path, lam0=lam0)
    assert np.max(_dlam(warm.lam, cold.lam)[cold.unique]) < 1e-12
    assert np.array_equal(warm.unique, cold.unique)


def test_warm_start_shape_errors():
    e = Ellipse(a=2.0, b=1.0)
    with pytest.raises(MmctlInputError, match="lam0"):
        e.project(np.zeros((3, 2)), lam0=np.zeros(4))
    with pytest.raises(MmctlInputError, match="^p: "):
        e.project([1.0, 2.0, 3.0])
    with pytest.raises(MmctlInputError, match="^p: .*finite"):
        e.project([np.nan, 0.0])


# ----------------------------------------------------------------------------- uniqueness
def test_circle_center_not_unique():
    c = Circle(radius=1.0, center=(2.0, 3.0))
    pr = c.project([2.0, 3.0])
    assert not pr.unique and pr.second_gap == 0.0 and pr.margin == 0.0
    others = c.project([[2.1, 3.0], [5.0, 3.0], [2.0, 3.5]])
    assert np.all(others.unique) and np.all(np.isinf(others.second_gap))
    # The generic algorithm agrees at the centre of a Fourier circle.
    f = FourierCurve([2.0, 1.0], [0, 0], [3.0, 0], [0, 1.0])
    assert not f.project([2.0, 3.0]).unique


def test_ellipse_major_axis_not_unique():
    a, b = 2.0, 1.0
    for angle, center in [(0.0, (1.0, 1.0)), (0.6, (-0.3, 0.2))]:
        e = Ellipse(a=a, b=b, center=center, angle=angle)
        R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        on_axis = np.array([[x, 0.0] for x in (-1.2, -0.5, 0.0, 0.4, 1.3)]) @ R.T + center
        pr = e.project(on_axis)
        assert not np.any(pr.unique)
        assert np.all(pr.second_gap < 1e-12)
        # Off the medial axis segment |x| < a - b^2/a = 1.5: unique.
        rng = np.random.default_rng(9)
        local = rng.uniform(-3, 3, size=(300, 2))
        local = local[(np.abs(local[:, 1]) > 1e-3) | (np.abs(local[:, 0]) > a - b**2 / a + 1e-3)]
        pr = e.project(local @ R.T + center)
        assert np.all(pr.unique)
        # Single-point path and warm start agree.
        for q in on_axis[:2]:
            assert not e.project(q).unique
            assert not e.project(q, lam0=1.0).unique


# ----------------------------------------------------------------------------- convexity
def test_strict_convexity():
    assert Circle(radius=1.0).is_strictly_convex()
    assert Ellipse(a=3.0, b=0.5, angle=0.2).is_strictly_convex()
    assert CURVES["fourier-limacon"]().is_strictly_convex()
    kidney = CURVES["fourier-kidney"]()
    assert not kidney.is_strictly_convex()
    with pytest.raises(MmctlInputError, match=r"^path: curvature changes sign near λ = .*strictly convex"):
        kidney.require_strictly_convex("path")
    Ellipse(a=2.0, b=1.0).require_strictly_convex("path")
    assert not SplineCurve(WAYPOINTS + [[-1.0, 0.5], [0.5, 0.4]]).is_strictly_convex()


# ----------------------------------------------------------------------------- implicit functions
def test_implicit_functions():
    c = Circle(radius=1.5, center=(0.5, 0.5))
    e = Ellipse(a=2.0, b=0.8, center=(1.0, -1.0), angle=0.5)
    p = np.random.default_rng(6).normal(size=(30, 2)) + [0.7, -0.3]
    np.testing.assert_allclose(c.implicit(p), np.linalg.norm(p - [0.5, 0.5], axis=-1) - 1.5, atol=1e-15)
    h = 1e-6
    for curve in (c, e):
        assert curve.has_implicit
        lam = np.linspace(0, TWO_PI, 17)
        np.testing.assert_allclose(curve.implicit(curve.sigma(lam)), 0, atol=1e-14)
        # Gradient on the curve is an outward normal (Assumption 3.1: ds != 0).
        grad = curve.implicit_gradient(curve.sigma(lam))
        cosang = np.sum(grad * curve.outward_normal(lam), axis=-1) / np.linalg.norm(grad, axis=-1)
        np.testing.assert_allclose(cosang, 1.0, atol=1e-12)
        G, H = curve.implicit_gradient(p), curve.implicit_hessian(p)
        assert G.shape == (30, 2) and H.shape == (30, 2, 2)
        for i in range(2):
            dp = np.zeros(2)
            dp[i] = h
            fd_g = (curve.implicit(p + dp) - curve.implicit(p - dp)) / (2 * h)
            np.testing.assert_allclose(G[:, i], fd_g, atol=1e-8)
            fd_h = (curve.implicit_gradient(p + dp) - curve.implicit_gradient(p - dp)) / (2 * h)
            np.testing.assert_allclose(H[:, :, i], fd_h, atol=1e-7)
    for curve in (SplineCurve(WAYPOINTS), CURVES["fourier-limacon"]()):
        assert not curve.has_implicit
        with pytest.raises(MmctlInputError, match="no closed-form implicit"):
            curve.implicit([0.0, 0.0])


# ----------------------------------------------------------------------------- spline specifics
def test_spline_closing_repeat_dropped_and_csv(tmp_path):
    s = SplineCurve(WAYPOINTS + [WAYPOINTS[0]])
    assert len(s.waypoints) == len(WAYPOINTS)
    np.testing.assert_allclose(s.sigma(0.0), WAYPOINTS[0], atol=1e-15)
    f = tmp_path / "wp.csv"
    f.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in WAYPOINTS) + "\n")
    t = SplineCurve.from_csv(f)
    assert t == SplineCurve(WAYPOINTS)
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n0,0\n1,0\n1,1\n0,1\n")
    with pytest.raises(MmctlInputError, match=r"^path\.file: .*header 'x,y'"):
        SplineCurve.from_csv(bad)
    short = tmp_path / "short.csv"
    short.write_text("x,y\n0,0\n1,0\n1,1\n")
    with pytest.raises(MmctlInputError, match=r"^path\.file: .*need at least 4 waypoints, got 3"):
        SplineCurve.from_csv(short)


def test_spline_third_derivative_piecewise_constant():
    s = SplineCurve(WAYPOINTS)
    k = s._knots
    mids = 0.5 * (k[1:] + k[:-1])
    for a, b, m in zip(k[:-1], k[1:], mids):
        lam = np.linspace(a + 1e-9, b - 1e-9, 7)
        d3 = s.derivatives(lam)[3]
        np.testing.assert_allclose(d3, np.broadcast_to(s.derivatives(m)[3], d3.shape), atol=1e-12)


# ----------------------------------------------------------------------------- validation
def _circle_callables():
    return (
        lambda l: _stack(np.cos(l), np.sin(l)),
        lambda l: _stack(-np.sin(l), np.cos(l)),
        lambda l: _stack(-np.cos(l), -np.sin(l)),
        lambda l: _stack(np.sin(l), -np.cos(l)),
    )


BAD = [
    (lambda: Circle(radius=-1.0), r"^path\.radius: must be a positive finite number"),
    (lambda: Circle(radius=float("inf")), r"^path\.radius: "),
    (lambda: Circle(radius=1.0, center=(0.0,)), r"^path\.center: must be 2 finite numbers"),
    (lambda: Circle(radius=1.0, center=(0.0, float("nan"))), r"^path\.center: "),
    (lambda: Ellipse(a=0.0, b=1.0), r"^path\.a: "),
    (lambda: Ellipse(a=1.0, b=-2.0), r"^path\.b: "),
    (lambda: Ellipse(a=1.0, b=1.0, angle=float("nan")), r"^path\.angle: "),
    (lambda: Ellipse(a=1.0, b=1.0, grid_size=3), r"^path\.grid_size: "),
    (lambda: SplineCurve([[0, 0], [1, 0], [1, 1]]), r"^path\.waypoints: need at least 4 waypoints, got 3$"),
    (lambda: SplineCurve([[0, 0], [1, 0], [1, 1], [0, 0]]), r"^path\.waypoints: need at least 4 waypoints, got 3"),
    (lambda: SplineCurve([[0, 0], [1, 0], [float("nan"), 1], [0, 1]]), r"^path\.waypoints: waypoints\[2\] .* not finite"),
    (lambda: SplineCurve([[0, 0], [1, 0], [1, 0], [1, 1], [0, 1]]), r"^path\.waypoints: waypoints\[1\] and waypoints\[2\] coincide"),
    (lambda: SplineCurve([[0, 0], [1, 1], [1, 0], [0, 1]]), r"^path\.waypoints: the waypoint polygon crosses itself: segment waypoints\[0\]→waypoints\[1\] meets waypoints\[2\]→waypoints\[3\]"),
    (lambda: SplineCurve([(0, 0), (2, 0), (2, 2), (1.9, 0.1), (1.8, 2), (0, 2)]), r"^path\.waypoints: the periodic spline .* crosses itself"),
    (lambda: SplineCurve([[0, 0], [1, 0]]), r"^path\.waypoints: need at least 4"),
    (lambda: SplineCurve([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]), r"^path\.waypoints: must be a list of \[x, y\] pairs"),
    # Figure-eight (x, y) = (cos, sin 2 lam): regular but crosses itself at the origin.
    (lambda: FourierCurve([0, 1], [0, 0], [0, 0], [0, 0, 1]), r"^path: the curve crosses itself near λ = 1\.57 and λ = 4\.71"),
    # The unit circle traversed twice.
    (lambda: FourierCurve([0, 0, 1], [0, 0, 0], [0, 0, 0], [0, 0, 1]), r"^path: the curve crosses itself"),
    # Astroid: cusps, sigma' = 0 at lam = k pi/2.
    (lambda: FourierCurve([0, 0.75, 0, 0.25], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0.75, 0, -0.25]), r"^path: singular parametrization"),
    (lambda: FourierCurve([1.0], [0], [0], [0]), r"^path\.x_cos: need at least the k = 1 harmonic"),
    (lambda: FourierCurve([0, 1], [1, 0], [0, 0], [0, 1]), r"^path\.x_sin: x_sin\[0\] .* must be 0, got 1\.0"),
    (lambda: FourierCurve([0, 1], [0, 0], [0, float("inf")], [0, 1]), r"^path\.y_cos: coefficients must be finite"),
    (lambda: FourierCurve([0, 1], [0, 0], [0, 0], [0, 0]), r"^path: singular parametrization|^path: the curve is a single point|crosses itself"),
    (
        lambda: ParametricCurve(
            lambda l: _stack(np.cos(l) + l / 10, np.sin(l)),
            lambda l: _stack(-np.sin(l) + 0.1, np.cos(l)),
            lambda l: _stack(-np.cos(l), -np.sin(l)),
            lambda l: _stack(np.sin(l), -np.cos(l)),
        ),
        r"^path\.sigma: the curve is not closed: σ\(0\) ≠ σ\(2π\)",
    ),
    (
        # sigma(0) = sigma(2 pi) but sigma'(0) != sigma'(2 pi): a corner at lam = 0.
        lambda: ParametricCurve(
            lambda l: _stack(np.cos(l) + 0.02 * l * (TWO_PI - l), np.sin(l)),
            lambda l: _stack(-np.sin(l) + 0.02 * (TWO_PI - 2 * l), np.cos(l)),
            lambda l: _stack(-np.cos(l) - 0.04 + 0 * l, -np.sin(l)),
            lambda l: _stack(np.sin(l), -np.cos(l)),
        ),
        r"^path\.dsigma: the curve is not closed: σ′\(0\) ≠ σ′\(2π\)",
    ),
    (lambda: ParametricCurve(_circle_callables()[0], lambda l: _stack(np.sin(l), np.cos(l)), *_circle_callables()[2:]),
     r"^path\.dsigma: does not match the central finite difference of sigma"),
    (lambda: ParametricCurve(*_circle_callables()[:3], lambda l: _stack(-np.sin(l), np.cos(l))),
     r"^path\.d3sigma: does not match the central finite difference of d2sigma"),
    (lambda: ParametricCurve(lambda l: np.array([np.cos(l), np.sin(l)]), *_circle_callables()[1:]),
     r"^path\.sigma: must map λ of shape \(n,\) to shape \(n, 2\)"),
    (lambda: ParametricCurve(*_circle_callables()[:3], 3.0), r"^path\.d3sigma: must be a callable"),
]


@pytest.mark.parametrize("make, match", BAD)
def test_bad_curves_are_rejected(make, match):
    with pytest.raises(MmctlInputError, match=match) as info:
        make()
    assert info.value.field.startswith("path")


def test_parametric_curve_matches_ellipse():
    pc = ParametricCurve(*_rotated_ellipse_callables(1.5, 0.7, 0.4, (0.3, -0.2)))
    e = Ellipse(a=1.5, b=0.7, center=(0.3, -0.2), angle=0.4)
    lam = np.linspace(0, TWO_PI, 19)
    for x, y in zip(pc.derivatives(lam), e.derivatives(lam)):
        np.testing.assert_allclose(x, y, atol=1e-14)
    p = np.random.default_rng(8).normal(size=(30, 2))
    np.testing.assert_allclose(pc.project(p).distance, e.project(p).distance, atol=1e-12)


def test_frozen_and_comparable():
    c = Circle(radius=1.0, center=[1, 2])
    assert c.center == (1.0, 2.0) and c == Circle(1.0, (1.0, 2.0)) and hash(c) == hash(Circle(1.0, (1.0, 2.0)))
    with pytest.raises(AttributeError):
        c.radius = 2.0
    pr = c.project([0.0, 0.0])
    with pytest.raises(AttributeError):
        pr.lam = 0.0


# ----------------------------------------------------------------------------- property-based
@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-4, 4),
    y=st.floats(-4, 4),
    a=st.floats(0.3, 3.0),
    b=st.floats(0.3, 3.0),
    angle=st.floats(-3.2, 3.2),
)
def test_ellipse_projection_is_global_minimum(x, y, a, b, angle):
    e = Ellipse(a=a, b=b, angle=angle)
    p = np.array([x, y])
    pr = e.project(p)
    dense = e.sigma(np.linspace(0, TWO_PI, 3000, endpoint=False))
    assert abs(pr.distance) <= np.min(np.linalg.norm(dense - p, axis=-1)) + 1e-12
    # Sign: negative exactly inside (implicit function < 0).
    s = float(e.implicit(p))
    if abs(s) > 1e-9:
        assert (pr.distance < 0) == (s < 0)
    # Batch path agrees.
    batch = e.project(p[None, :])
    # Near a centre of curvature (margin -> 0) lambda* is ill-conditioned (d lambda*/dp ~ 1/margin):
    # found by hypothesis at p = (0, 2.4e-12) on a = b = 1, where the two paths differ by 7e-6.
    assert _dlam(batch.lam[0], pr.lam) < 1e-13 or not pr.unique or pr.margin < 1e-8


def test_empty_batch_and_scalar_warm_start_broadcast():
    for curve in (Ellipse(a=2.0, b=1.0), Circle(radius=1.0), SplineCurve(WAYPOINTS)):
        pr = curve.project(np.zeros((0, 3, 2)))
        assert pr.lam.shape == (0, 3) and pr.point.shape == (0, 3, 2)
        p = np.array([[1.0, 2.0], [3.0, 0.1], [-0.5, 0.2]])
        warm = curve.project(p, lam0=0.3)  # a scalar warm start broadcasts over the batch
        assert warm.lam.shape == (3,)
        np.testing.assert_allclose(warm.lam, curve.project(p).lam, atol=1e-12)


# --- scalar kernels used by the closed-loop fast path (mmctl.outputs) -----------------
def _scalar_curves():
    return [Circle(radius=1.3, center=(0.2, -0.4)), Ellipse(a=2.0, b=1.0, center=(1.0, 1.0), angle=0.4),
            SplineCurve(waypoints=[[0, 0], [2, 0.2], [2.5, 1.5], [1, 2.2], [-0.5, 1]])]


@pytest.mark.parametrize("curve", _scalar_curves(), ids=["circle", "ellipse", "spline"])
def test_scalar_derivative_kernels_match_batched(curve):
    for lam in np.linspace(0.05, 2 * np.pi - 0.05, 17):
        ref = np.concatenate([d for d in curve.derivatives(np.float64(lam))])
        np.testing.assert_allclose(curve._d0123(float(lam)), ref, atol=1e-12)


@pytest.mark.parametrize("curve", _scalar_curves()[:2], ids=["circle", "ellipse"])
def test_scalar_implicit_kernel_matches_batched(curve):
    rng = np.random.default_rng(4)
    for p in rng.uniform(-2, 3, size=(20, 2)):
        s, gx, gy, hxx, hxy, hyy = curve._implicit_single(float(p[0]), float(p[1]))
        assert s == pytest.approx(float(curve.implicit(p)), abs=1e-12)
        np.testing.assert_allclose([gx, gy], curve.implicit_gradient(p), atol=1e-12)
        np.testing.assert_allclose([[hxx, hxy], [hxy, hyy]], curve.implicit_hessian(p), atol=1e-12)
