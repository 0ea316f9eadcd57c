"""Gain synthesis (mmctl.synthesis): reference gains, closed forms, LMI certificates."""

from __future__ import annotations

import doctest
import importlib
import math
import pkgutil
import tomllib
from pathlib import Path

import control
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
import scipy.integrate
import scipy.optimize

from mmctl import synthesis
from mmctl.control.linear import Gains, subsystem_matrices, zeta_gain_matrix
from mmctl.errors import MmctlInputError
from mmctl.synthesis import (
    analyze_gain,
    check_gains,
    design_from_spec,
    designs_to_dataframe,
    gains_to_toml,
    lmi_design,
    loop_margins,
    loop_transfer,
    lqr_design,
    place_poles,
    poles_from_damping,
    subsystem,
)

ROOT = Path(__file__).resolve().parents[1]


def assert_same_poles(actual, desired, atol):
    """Equal as multisets (order-free: optimal matching)."""
    actual, desired = np.asarray(actual, complex), np.asarray(desired, complex)
    assert actual.shape == desired.shape
    cost = np.abs(actual[:, None] - desired[None, :])
    rows, cols = scipy.optimize.linear_sum_assignment(cost)
    assert cost[rows, cols].max() <= atol, f"{actual} != {desired}"


# ----------------------------------------------------------------------------- pole placement
# The thesis's gains (ERRATA: printed without their minus signs).
REFERENCE_GAINS = [
    ("xi", [-5, -5], [[-25, -10]]),
    ("xi", [-9, -9], [[-81, -18]]),
    ("tangential", [-3, -4], [[-12, -7]]),
    ("zeta", [-3, -3], zeta_gain_matrix([-9, -6])),
    ("zeta", [-3, -3, -3, -3], zeta_gain_matrix([-9, -6])),
    ("tangential-velocity", [-28], [[-28]]),
]


@pytest.fixture(params=REFERENCE_GAINS, ids=lambda r: f"{r[0]}{r[1]}")
def reference(request):
    return request.param


def test_reference_gains(reference):
    name, poles, K = reference
    d = place_poles(name, poles)
    np.testing.assert_allclose(d.K, K, atol=1e-9)
    assert d.method == "poles"
    assert_same_poles(d.poles, d.extra["requested_poles"], atol=1e-6)


def _charpoly_error(name, K, poles):
    A, B = subsystem_matrices(name)
    want = np.real(np.poly(poles))
    return np.max(np.abs(np.real(np.poly(A + B @ K)) - want)) / np.max(np.abs(want))


@pytest.mark.parametrize(
    "name, poles",
    [
        ("xi", ["-1+2j", "-1-2j"]),
        ("xi", [-0.5, -20]),
        ("tangential", [-7, -7]),
        ("zeta", [-1, -2, -3, -4]),
        ("zeta", [-1, -1, -1, -2]),        # triple pole > rank(B) = 2: Luenberger chains
        ("zeta", [-2, -2, -2, -2]),
        ("zeta", ["-1+2j", "-1-2j", -3, -3]),
        ("zeta", ["-1+2j", "-1-2j", "-1+3j", "-1-3j"]),
        ("zeta", ["-1+1j", "-1-1j"]),
    ],
)
def test_closed_loop_poles_are_placed(name, poles):
    d = place_poles(name, poles)
    requested = d.extra["requested_poles"]
    assert _charpoly_error(name, d.K, requested) < 1e-10
    # Eigenvalues of a repeated pole are accurate to ~sqrt(eps) only.
    assert_same_poles(d.poles, requested, atol=1e-6)
    A, B = subsystem_matrices(name)
    assert_same_poles(np.linalg.eigvals(A + B @ d.K), d.poles, atol=1e-6)


def test_zeta_repeated_pole_has_no_jordan_block():
    # Four poles at -2 spread over the two chains: A + BK is diagonalizable (rank(A+BK+2I) = 2).
    d = place_poles("zeta", [-2, -2, -2, -2])
    A, B = subsystem_matrices("zeta")
    assert np.linalg.matrix_rank(A + B @ d.K + 2 * np.eye(4), tol=1e-8) == 2
    np.testing.assert_allclose(d.K, zeta_gain_matrix([-4, -4]), atol=1e-12)


@st.composite
def pole_sets(draw):
    """Self-conjugate sets of 4 stable poles, repeats likely (drawn from a small pool)."""
    pool = [-1.0, -2.0, -3.5, complex(-1, 2), complex(-0.5, 3)]
    poles = []
    while len(poles) < 4:
        p = draw(st.sampled_from(pool))
        if isinstance(p, complex):
            if len(poles) <= 2:
                poles += [p, p.conjugate()]
        else:
            poles.append(p)
    return np.array(poles, dtype=complex)


@settings(max_examples=40, deadline=None)
@given(pole_sets())
def test_multi_input_placement_property(poles):
    A, B = subsystem_matrices("zeta")
    K, algorithm = synthesis.poles._place(A, B, poles)
    assert _charpoly_error("zeta", K, poles) < 1e-8, algorithm


def test_cyclic_fallback():
    A, B = subsystem_matrices("zeta")
    poles = np.array([-1, -2, -3, -4], dtype=complex)
    assert _charpoly_error("zeta", synthesis.poles._place_cyclic(A, B, poles), poles) < 1e-8


def test_poles_from_damping():
    np.testing.assert_allclose(poles_from_damping("xi", 1.0, 5.0), [-5, -5])
    p = poles_from_damping("xi", 0.9, 6.0)
    np.testing.assert_allclose(p, [complex(-5.4, -6 * math.sqrt(0.19)), complex(-5.4, 6 * math.sqrt(0.19))])
    d = place_poles("xi", p)
    np.testing.assert_allclose(d.K, [[-36.0, -10.8]], atol=1e-9)
    np.testing.assert_allclose(d.damping, [0.9, 0.9])
    np.testing.assert_allclose(d.wn, [6.0, 6.0])
    dz = place_poles("zeta", poles_from_damping("zeta", 1.0, 3.0))
    np.testing.assert_allclose(dz.K, zeta_gain_matrix([-9, -6]), atol=1e-9)
    assert poles_from_damping("zeta", 0.5, 2.0).shape == (4,)
    with pytest.raises(MmctlInputError, match="first order"):
        poles_from_damping("tangential-velocity", 1.0, 28.0)
    with pytest.raises(MmctlInputError, match="> 0"):
        poles_from_damping("xi", 1.0, -1.0)


def test_unstable_poles_refused_unless_allowed():
    with pytest.raises(MmctlInputError, match="open left half-plane") as exc:
        place_poles("xi", [5, -5])
    assert exc.value.field == "poles"
    with pytest.raises(MmctlInputError, match="open left half-plane"):
        place_poles("tangential-velocity", [0])
    d = place_poles("xi", [5, -5], allow_unstable=True)
    np.testing.assert_allclose(d.K, [[25, 0]], atol=1e-9)
    assert not d.stable
    assert math.isinf(d.settling_time) and math.isnan(d.pm) and math.isnan(d.disk_margin)


@pytest.mark.parametrize(
    "poles, match",
    [([-1, -2, -3], "expected 2 poles"), (["-1+2j", -1], "self-conjugate"), (["x", -1], "numbers"),
     ([float("nan"), -1], "finite")],
)
def test_bad_pole_sets(poles, match):
    with pytest.raises(MmctlInputError, match=match):
        place_poles("xi", poles)


# ----------------------------------------------------------------------------- LQR
@pytest.mark.parametrize(
    "name, Q, R",
    [
        ("xi", [1, 1], [1]),
        ("tangential", [[4, 1], [1, 2]], [[0.5]]),
        ("tangential-velocity", [784], [1]),
        ("zeta", [1, 2, 3, 4], [1, 2]),
        ("zeta", np.diag([1, 2, 3, 4]) + 0.1, [[1, 0.2], [0.2, 2]]),
    ],
)
def test_lqr_equals_control_lqr(name, Q, R):
    d = lqr_design(name, Q, R)
    A, B = subsystem_matrices(name)
    Qm = np.diag(Q) if np.ndim(Q) == 1 else np.asarray(Q, float)
    Rm = np.diag(R) if np.ndim(R) == 1 else np.asarray(R, float)
    K, S, E = control.lqr(A, B, Qm, Rm)
    np.testing.assert_allclose(d.K, -K, rtol=1e-12, atol=1e-12)
    assert_same_poles(d.poles, E, atol=1e-8)


def test_lqr_closed_form_and_per_pair():
    # Double integrator, Q = I, R = 1: K = [1, sqrt(3)] (u = -Kx).
    d = lqr_design("xi", [1, 1], [1])
    np.testing.assert_allclose(d.K, [[-1, -math.sqrt(3)]], rtol=1e-12)
    # Velocity tracking: K = -sqrt(Q/R): Q = 784 gives the thesis's F_k = -28.
    np.testing.assert_allclose(lqr_design("tangential-velocity", [784], [1]).K, [[-28]], rtol=1e-12)
    # Per-pair zeta == the 4-state LQR with block-diagonal weights.
    dz = lqr_design("zeta", [9, 1], [1])
    A, B = subsystem_matrices("zeta")
    K, _, _ = control.lqr(A, B, np.diag([9, 9, 1, 1]), np.eye(2))
    np.testing.assert_allclose(dz.K, -K, atol=1e-10)
    assert dz.extra["structure"] == "per-pair"


@pytest.mark.parametrize(
    "Q, R, field, match",
    [([1, -1], [1], "Q", "semidefinite"), ([0, 1], [1], "Q", "detectab"), ([1, 1], [0], "R", "definite"),
     ([[1, 2], [0, 1]], [1], "Q", "symmetric"), ([1, 1, 1], [1], "Q", "2 entries")],
)
def test_lqr_bad_weights(Q, R, field, match):
    with pytest.raises(MmctlInputError, match=match) as exc:
        lqr_design("xi", Q, R)
    assert exc.value.field == field


# ----------------------------------------------------------------------------- margins
@pytest.mark.parametrize("k0, k1", [(25, 10), (81, 18), (12, 7), (1, math.sqrt(3)), (5, 2)])
def test_margins_double_integrator_closed_form(k0, k1):
    # L(s) = (k1 s + k0) / s^2: |L(j wc)| = 1 at wc^2 = (k1^2 + sqrt(k1^4 + 4 k0^2)) / 2,
    # PM = atan(k1 wc / k0), no phase crossover (GM = inf), delay margin PM / wc.
    # Balanced disk margin 2 / ||S - T||_inf with |S - T|^2 = 1 + 4 k0 w^2 / ((k0 - w^2)^2 + k1^2 w^2),
    # largest at w^2 = k0: alpha = 2 k1 / sqrt(k1^2 + 4 k0).
    m = loop_margins("xi", [-k0, -k1])
    wc = math.sqrt((k1**2 + math.sqrt(k1**4 + 4 * k0**2)) / 2)
    pm = math.degrees(math.atan(k1 * wc / k0))
    assert math.isinf(m["gm"])
    assert m["wc"] == pytest.approx(wc, rel=1e-9)
    assert m["pm"] == pytest.approx(pm, rel=1e-9)
    assert m["delay_margin"] == pytest.approx(math.radians(pm) / wc, rel=1e-9)
    alpha = 2 * k1 / math.sqrt(k1**2 + 4 * k0)
    assert m["disk_margin"] == pytest.approx(alpha, rel=1e-7)
    assert m["disk_phase_margin"] == pytest.approx(math.degrees(2 * math.atan(alpha / 2)), rel=1e-6)
    assert m["disk_gain_margin"] == pytest.approx((1 + alpha / 2) / (1 - alpha / 2), rel=1e-6)


def test_disk_margin_against_brute_force():
    # Independent of control.disk_margins: 1 / max |S - 1/2| on a dense grid, lightly damped loop.
    K = place_poles("xi", ["-0.1+3j", "-0.1-3j"]).K
    w = np.linspace(1e-3, 20, 400001)
    L = (-K[0, 0] - K[0, 1] * 1j * w) / (1j * w) ** 2
    alpha = 1 / np.max(np.abs(1 / (1 + L) - 0.5))
    assert loop_margins("xi", K)["disk_margin"] == pytest.approx(alpha, rel=1e-6)


def test_margins_single_integrator_and_zeta_channels():
    # L = k/s: wc = k, PM = 90 deg, delay pi/(2k); |S - T| = 1 so alpha = 2 (gain margin infinite).
    m = loop_margins("tangential-velocity", [[-28]])
    assert m["wc"] == pytest.approx(28) and m["pm"] == pytest.approx(90)
    assert m["delay_margin"] == pytest.approx(math.pi / 56)
    assert m["disk_margin"] == pytest.approx(2, rel=1e-9)
    assert math.isinf(m["gm"]) and math.isinf(m["disk_gain_margin"])
    # zeta, per-pair gains: loop-at-a-time is each pair's double integrator.
    mz = loop_margins("zeta", zeta_gain_matrix([-9, -6]))
    m2 = loop_margins("xi", [-9, -6])
    assert len(mz["channels"]) == 2
    for key in ("pm", "wc", "delay_margin", "disk_margin"):
        assert mz[key] == pytest.approx(m2[key], rel=1e-9)


def test_loop_transfer_sign_convention():
    # v = K x, broken at the input: L = -K (sI - A)^{-1} B; closing it with unit negative
    # feedback gives back A + B K.
    K = np.array([[-25.0, -10.0]])
    L = loop_transfer("xi", K)
    s = 2.0 + 1.0j
    assert complex(L(s)) == pytest.approx((10 * s + 25) / s**2)
    cl = control.feedback(L, 1)
    assert_same_poles(cl.poles(), [-5, -5], atol=1e-6)
    # Loop-at-a-time on zeta: channel 0 with channel 1 closed.
    Kz = place_poles("zeta", [-1, -2, -3, -4]).K
    L0 = loop_transfer("zeta", Kz, channel=0)
    assert L0.ninputs == 1 and L0.nstates == 4
    assert_same_poles(control.feedback(L0, 1).poles(), [-4, -3, -2, -1], atol=1e-8)


def test_subsystem_statespace():
    for name in ("xi", "tangential", "tangential-velocity", "zeta"):
        sys = subsystem(name)
        A, B = subsystem_matrices(name)
        np.testing.assert_array_equal(sys.A, A)
        np.testing.assert_array_equal(sys.B, B)
        np.testing.assert_array_equal(sys.C, np.eye(A.shape[0]))
    # State feedback v = K x through python-control: positive feedback of the static gain.
    Kz = zeta_gain_matrix([-9, -6])
    cl = control.feedback(subsystem("zeta"), control.ss([], [], [], Kz), sign=1)
    np.testing.assert_allclose(cl.poles().real, -3, atol=1e-6)
    assert subsystem("zeta").state_labels == ["y3", "y4", "y3_dot", "y4_dot"]


# ----------------------------------------------------------------------------- time domain
def test_settling_time_closed_forms():
    # First order, x(t) = e^{-28 t}: |x| = 2 % at t = ln(50)/28.
    d = place_poles("tangential-velocity", [-28], box=[1])
    assert d.settling_time == pytest.approx(math.log(50) / 28, rel=1e-9)
    assert d.peak_input == pytest.approx(28)
    # Double pole at -p: x1 = e^{-pt}((1 + pt) x10 + t x20), x2 = e^{-pt}(-p^2 t x10 + (1 - pt) x20).
    p = 5.0
    d = place_poles("xi", [-p, -p], box=[1, 1])
    t = np.linspace(0, 5, 2_000_001)
    last = 0.0
    for x10, x20 in [(1, 1), (1, -1)]:
        e = np.exp(-p * t)
        x1 = e * ((1 + p * t) * x10 + t * x20)
        x2 = e * (-p * p * t * x10 + (1 - p * t) * x20)
        outside = np.nonzero(np.maximum(np.abs(x1), np.abs(x2)) > 0.02)[0]
        last = max(last, t[outside[-1]])
    assert d.settling_time == pytest.approx(last, abs=5e-6)
    assert d.peak_input == pytest.approx(35.0)  # |K x0| at the vertex (1, 1)


def test_free_response_matches_solve_ivp():
    K = place_poles("zeta", [-1, -2, -3, -4]).K
    A, B = subsystem_matrices("zeta")
    x0 = np.array([[1.0, -1.0, 0.5, 0.0], [0.0, 1.0, 0.0, 1.0]])
    t = np.linspace(0, 4, 81)
    x, v = synthesis.free_response("zeta", K, x0, t)
    assert x.shape == (2, 81, 4) and v.shape == (2, 81, 2)
    for j in range(2):
        sol = scipy.integrate.solve_ivp(lambda _, y: (A + B @ K) @ y, (0, 4), x0[j], t_eval=t, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(x[j], sol.y.T, atol=1e-8)
    # Batching: stacked initial states give the stacked responses; a nonuniform grid too.
    x1, _ = synthesis.free_response("zeta", K, x0[1], t)
    np.testing.assert_allclose(x1, x[1], atol=1e-12)
    tn = np.array([0.0, 0.3, 2.0])
    np.testing.assert_allclose(synthesis.free_response("zeta", K, x0, tn)[0][:, 2], x[:, 40], atol=1e-10)


# ----------------------------------------------------------------------------- LMI
def _simulate(name, K, x0, t_end):
    A, B = subsystem_matrices(name)
    t = np.linspace(0, t_end, 3001)
    sol = scipy.integrate.solve_ivp(lambda _, y: (A + B @ K) @ y, (0, t_end), x0, t_eval=t,
                                    rtol=1e-10, atol=1e-12, method="DOP853")
    return t, sol.y.T, sol.y.T @ K.T


@pytest.fixture(scope="module")
def lmi_designs():
    return {
        "xi": lmi_design("xi", 10.0, [1.0, 1.0]),
        "tangential-velocity": lmi_design("tangential-velocity", 5.0, [2.0]),
        "zeta": lmi_design("zeta", [10.0, 3.0], [1.0, 2.0, 1.0, 0.5]),
    }


@pytest.mark.parametrize("name", ["xi", "tangential-velocity", "zeta"])
def test_lmi_design_keeps_input_bound_and_decay_rate(lmi_designs, name):
    d = lmi_designs[name]
    alpha, P, vmax, box = d.extra["alpha"], d.extra["P"], d.extra["vmax"], d.extra["box"]
    assert d.extra["solver"] == "CLARABEL" and d.extra["status"] == "optimal"
    assert alpha > 0 and d.extra["alpha_upper"] <= alpha * (1 + 1e-3)
    assert np.max(d.poles.real) <= -alpha * (1 - 1e-9)
    # Every vertex of the box, simulated (scipy, independently of the design's own responses).
    blocks = [[0, 2], [1, 3]] if name == "zeta" else [list(range(len(box)))]
    for signs in np.array(np.meshgrid(*[[1, -1]] * len(box))).reshape(len(box), -1).T:
        x0 = signs * box
        t, x, v = _simulate(name, d.K, x0, 8 / alpha)
        assert np.all(np.abs(v) <= vmax[None, :] * (1 + 1e-9)), "the input bound is violated"
        for idx in blocks:  # zeta: one certificate block per pair
            Pb = P[np.ix_(idx, idx)]
            V = np.einsum("ti,ij,tj->t", x[:, idx], Pb, x[:, idx])
            assert V[0] <= 1 + 1e-9, "the vertex is outside the invariant ellipsoid"
            # sqrt(V(t)) <= e^{-alpha t} sqrt(V(0)): decay at rate alpha at least.
            assert np.all(np.sqrt(V) <= np.exp(-alpha * t) * np.sqrt(V[0]) * (1 + 1e-7) + 1e-12)
    assert d.peak_input <= np.max(vmax) * (1 + 1e-9)


def test_lmi_single_integrator_closed_form(lmi_designs):
    # x' = v, |x0| <= b, |v| <= vmax: v = -k x has |v| <= k b, so alpha* = vmax / b = 2.5.
    d = lmi_designs["tangential-velocity"]
    assert d.extra["alpha"] == pytest.approx(2.5, rel=2e-4)
    assert d.K[0, 0] == pytest.approx(-2.5, rel=2e-4)


def test_lmi_zeta_per_pair(lmi_designs):
    d = lmi_designs["zeta"]
    assert d.K[0, 1] == 0 and d.K[0, 3] == 0 and d.K[1, 0] == 0 and d.K[1, 2] == 0
    # Same pair spec as xi: the same gain (design one pair, replicate).
    same = lmi_design("zeta", 10.0, [1.0, 1.0])
    np.testing.assert_allclose(same.K, zeta_gain_matrix(lmi_designs["xi"].K[0]), rtol=1e-6)


def test_lmi_infeasible_says_which_constraint():
    with pytest.raises(MmctlInputError, match=r"input bound \|v\| <= \[1\] cannot be met") as exc:
        lmi_design("xi", 1.0, [1.0, 1.0], alpha_min=5.0)
    assert exc.value.field == "vmax"
    assert "largest guaranteed decay rate is 0.357" in exc.value.message
    with pytest.raises(MmctlInputError, match="positive"):
        lmi_design("xi", -1.0, [1.0, 1.0])
    with pytest.raises(MmctlInputError, match="not all 0"):
        lmi_design("xi", 1.0, [0.0, 0.0])
    with pytest.raises(MmctlInputError, match="solver"):
        lmi_design("xi", 1.0, [1.0, 1.0], solver="NOPE")


def test_lmi_scs_solver():
    d = lmi_design("tangential-velocity", 5.0, [2.0], solver="SCS")
    assert d.extra["solver"] == "SCS"
    assert d.extra["alpha"] == pytest.approx(2.5, rel=1e-2)
    assert d.peak_input <= 5.0 * (1 + 1e-9)


# ----------------------------------------------------------------------------- outputs
def test_gains_to_toml_round_trip():
    designs = [place_poles("xi", [-5, -5]), place_poles("tangential-velocity", [-28]),
               place_poles("zeta", [-3, -3])]
    text = gains_to_toml(designs)
    table = tomllib.loads(text)["gains"]
    assert table == {"F_t": [-25.0, -10.0], "F_k": [-28.0], "F_zeta": [-9.0, -6.0]}
    g = Gains(**table)
    assert g.tangential_subsystem == "tangential-velocity"
    # Not pair-symmetric: the 2x4 matrix on zeta = (y3, y4, y3_dot, y4_dot).
    dz = place_poles("zeta", [-1, -2, -3, -4])
    table = tomllib.loads(gains_to_toml([dz]))["gains"]
    assert np.shape(table["F_zeta"]) == (2, 4)
    np.testing.assert_allclose(zeta_gain_matrix(table["F_zeta"]), dz.K, rtol=1e-11)
    # Unstable designs carry allow_unstable.
    bad = place_poles("xi", [1, -1], allow_unstable=True)
    table = tomllib.loads(gains_to_toml([bad]))["gains"]
    assert table["allow_unstable"] is True
    with pytest.raises(MmctlInputError, match="two designs"):
        gains_to_toml([designs[0], designs[0]])


def test_gains_toml_plugs_into_a_scenario():
    from mmctl import scenario
    designs = [place_poles("xi", [-9, -9]), place_poles("tangential-velocity", [-28]), lqr_design("zeta", [9, 1], [1])]
    table = tomllib.loads(gains_to_toml(designs))["gains"]
    overrides = [f"gains.{k}={v}" for k, v in table.items()]
    sc = scenario.load_scenario("fig-3.7-ellipse-pf2", overrides)
    np.testing.assert_allclose(sc.gains.F_t, [-81, -18])
    np.testing.assert_allclose(zeta_gain_matrix(sc.gains.F_zeta), designs[2].K, rtol=1e-11)


def test_designs_to_dataframe():
    d = place_poles("zeta", [-3, -3])
    df = designs_to_dataframe([place_poles("xi", [-5, -5]), d])
    assert list(df.columns) == list(synthesis.DATAFRAME_COLUMNS)
    assert list(df.columns[:11]) == ["subsystem", "method", "gains", "poles", "damping", "wn", "settling_time",
                                     "gm", "pm", "delay_margin", "disk_margin"]
    assert df.loc[0, "gains"] == "F_t = [-25  -10]"
    assert df.loc[1, "gains"] == "F_zeta = [-9  -6  0  0; 0  0  -9  -6] on (y3, y3_dot, y4, y4_dot)"
    assert df.loc[0, "poles"] == "[-5, -5]"
    assert df.loc[0, "pm"] == pytest.approx(76.345415254, rel=1e-9)


def test_design_from_spec():
    spec = {
        "xi": {"method": "poles", "poles": [-5, -5]},
        "tangential": {"method": "lqr", "Q": [[144, 0], [0, 25]], "R": [[1]]},
        "zeta": {"method": "poles", "zeta_wn": [1.0, 3.0], "box": [0.5, 0.5]},
    }
    xi, tangential, zeta = design_from_spec(spec)
    np.testing.assert_allclose(xi.K, [[-25, -10]], atol=1e-9)
    K, _, _ = control.lqr(*subsystem_matrices("tangential"), np.diag([144.0, 25.0]), np.eye(1))
    np.testing.assert_allclose(tangential.K, -K)
    np.testing.assert_allclose(zeta.K, zeta_gain_matrix([-9, -6]), atol=1e-9)
    np.testing.assert_allclose(zeta.extra["box"], [0.5] * 4)
    d, = design_from_spec({"xi": {"method": "poles", "poles": ["-1+1j", "-1-1j"]}})
    np.testing.assert_allclose(d.K, [[-2, -2]], atol=1e-9)


@pytest.mark.parametrize(
    "spec, field",
    [
        ({"xi": {"method": "poles", "poles": [-5, -5], "Q": [1]}}, "xi.Q"),
        ({"xi": {"method": "magic"}}, "xi.method"),
        ({"xj": {"method": "poles", "poles": [-1, -1]}}, "xj"),
        ({"tangential": {"method": "poles", "poles": [-1, -1]},
          "tangential-velocity": {"method": "poles", "poles": [-1]}}, "tangential"),
        ({"xi": {"method": "poles", "poles": [1, -1]}}, "xi.poles"),
        ({"xi": {"method": "lqr", "Q": [1, 1]}}, "xi.R"),
        ({"xi": {"method": "lmi", "vmax": 1}}, "xi.box"),
        ({"xi": {"method": "poles"}}, "xi.poles"),
        ({}, "spec"),
        ({"xi": [1, 2]}, "xi"),
    ],
)
def test_design_from_spec_malformed(spec, field):
    with pytest.raises(MmctlInputError) as exc:
        design_from_spec(spec)
    assert exc.value.field == field


def test_check_thesis_gains():
    # Sec. 3.4 / Eq. (3.41) with signs: F_t = [-25, -10], F_k = -28, F_zeta = [-9, -6] per pair.
    xi, tan, zeta = check_gains(Gains([-25, -10], [-28], [-9, -6]), timing_kind="velocity")
    assert (xi.method, tan.subsystem, zeta.subsystem) == ("given", "tangential-velocity", "zeta")
    assert xi.pm == pytest.approx(76.3454, abs=1e-4) and xi.wc == pytest.approx(10.2909, abs=1e-4)
    assert xi.delay_margin == pytest.approx(0.12948, abs=1e-5)
    assert xi.disk_margin == pytest.approx(math.sqrt(2), rel=1e-7)
    assert tan.pm == pytest.approx(90) and tan.delay_margin == pytest.approx(0.05610, abs=1e-5)
    assert zeta.pm == pytest.approx(76.3454, abs=1e-4) and zeta.delay_margin == pytest.approx(0.21580, abs=1e-5)
    assert all(math.isinf(d.gm) for d in (xi, tan, zeta))
    with pytest.raises(MmctlInputError, match="velocity tracking needs 1"):
        check_gains(Gains([-25, -10], [-12, -7], [-9, -6]), timing_kind="velocity")


def test_analyze_gain_box_validation():
    with pytest.raises(MmctlInputError, match="2 states"):
        analyze_gain("xi", [-1, -2], box=[1, 1, 1])
    with pytest.raises(MmctlInputError, match="shape"):
        analyze_gain("xi", [-1, -2, -3])
    with pytest.raises(MmctlInputError, match="unknown subsystem"):
        subsystem("eta")


def test_doctests():
    failed = attempted = 0
    for info in pkgutil.iter_modules(synthesis.__path__):
        module = importlib.import_module(f"mmctl.synthesis.{info.name}")
        result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
        failed, attempted = failed + result.failed, attempted + result.attempted
    assert failed == 0 and attempted > 0


# ----------------------------------------------------------------------------- notebook
@pytest.mark.slow
def test_notebook_executes(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    path = ROOT / "analysis" / "stability_margins.ipynb"
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=120,
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "thesis" in text and "lmi" in text
    assert "e_pf" in text and "completed" in text  # the full closed-loop runs of each design
