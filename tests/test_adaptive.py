"""Adaptive path following (Ch. 4) in closed loop: the bundled Fig. 4.2 and Fig. 4.6 scenarios.

* unknown circle: the end effector converges to the TRUE circle and traverses it (winding grows
  steadily), c_hat is within 1e-2 of c at the end of the bundled horizon, r_hat does not
  converge (Fig. 4.4), and ``mmctl pe`` says why (r not excited, c excited);
* a beyond-thesis variant (least squares + algebraic radius) recovers r within 1e-2;
* unknown ellipse (4.27): converges to the ellipse and traverses it; the estimates do not
  converge to the osculating circle (Fig. 4.8);
* the scalar fast path equals the batched evaluation; PF1/PF2 need no sensor; errors.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from mmctl import model, paths
from mmctl.assemble import build_closed_loop
from mmctl.run import run_scenario
from mmctl.cli import main
from mmctl.closedloop import ClosedLoop
from mmctl.control.adaptive import AdaptiveCircleController, AdaptiveConvexController, GradientLaw, LeastSquaresLaw, ProjectionLaw
from mmctl.control.linear import Gains
from mmctl.control.timing import VelocityTiming
from mmctl.errors import MmctlInputError
from mmctl.scenario import load_scenario
from mmctl.sensors import PathSensor

C_TRUE, R_TRUE = np.array([1.0, 1.0]), 1.9


@pytest.fixture(scope="module")
def circle_run():
    scenario = load_scenario("fig-4.2-unknown-circle")
    run = run_scenario(scenario)
    loop, result = run.loop, run.result
    return scenario, loop, result


@pytest.fixture(scope="module")
def ellipse_run():
    scenario = load_scenario("fig-4.6-unknown-ellipse")
    run = run_scenario(scenario)
    loop, result = run.loop, run.result
    return scenario, loop, result


def winding_about(ts, center):
    ang = np.unwrap(np.arctan2(ts["y2"].to_numpy() - center[1], ts["y1"].to_numpy() - center[0]))
    return (ang - ang[0]) / (2 * np.pi)


@pytest.mark.slow
def test_unknown_circle_converges_and_traverses(circle_run):
    scenario, loop, result = circle_run
    ts = result.timeseries
    assert result.status == "completed" and ts["t"].iloc[-1] == pytest.approx(scenario.sim.t_final)
    t = ts["t"].to_numpy()
    # distance to the TRUE circle (sensor, noise-free): converges
    d_true = np.hypot(ts["y1"] - C_TRUE[0], ts["y2"] - C_TRUE[1]) - R_TRUE
    assert np.allclose(ts["dist"], d_true, atol=1e-12)
    late = t > 0.75 * t[-1]
    assert np.max(np.abs(d_true[late])) < 1e-4
    assert abs(d_true.iloc[-1]) < 2e-5
    # traverses: the winding about the true centre grows steadily, at the reference 0.5 rad/s
    w = winding_about(ts, C_TRUE)
    # (eta2 = 0.5 rad/s is the rate about c_hat; about the true centre it wobbles while c_hat is off)
    rates = []
    for a, b in [(20, 60), (60, 100), (100, 140), (140, 180)]:
        ia, ib = np.searchsorted(t, [a, b])
        rates.append((w[ib] - w[ia]) * 2 * np.pi / (t[ib] - t[ia]))
    assert all(0.4 < rate < 0.6 for rate in rates), rates
    assert rates[-1] == pytest.approx(0.5, rel=1e-2)
    assert w[-1] > 15.0
    # c_hat within 1e-2 of c at the end of the bundled horizon; r_hat does not converge (Fig. 4.4)
    c_err = np.hypot(ts["c1_hat"] - C_TRUE[0], ts["c2_hat"] - C_TRUE[1]).to_numpy()
    assert c_err[-1] < 1e-2
    assert c_err[-1] < 0.02 * c_err[np.searchsorted(t, 5.0)]
    r = ts["r_hat"].to_numpy()
    assert abs(r[-1] - R_TRUE) > 5e-2
    assert abs(r[-1] - r[np.searchsorted(t, 20.0)]) < 1e-3  # frozen after the transient
    # the normalized error of (4.9) goes to zero although r_hat is wrong (4.13: eps -> 0, not Omega -> Omega*)
    assert np.max(np.abs(ts["eps_est"][late])) < 1e-3


@pytest.mark.slow
def test_pe_verdicts_agree_with_the_estimates(circle_run, tmp_path):
    scenario, loop, result = circle_run
    ts_file = tmp_path / "timeseries.csv"
    result.timeseries.to_csv(ts_file, index=False, float_format="%.12g")
    out = tmp_path / "pe"
    assert main(["pe", "fig-4.2-unknown-circle", "--timeseries", str(ts_file), "--stride", "1.0", "--out", str(out)]) == 0
    pe = pd.read_csv(out / "pe.csv")
    for col in ("t", "lambda_min", "lambda_max", "cond", "exc_r", "exc_c1", "exc_c2"):
        assert col in pe
    # window = one turn of the reference (2 pi / 0.5)
    assert pe["t"].iloc[0] == pytest.approx(4 * np.pi, abs=0.06)
    # r: not excited (its excitation is ~1e-13 of the largest eigenvalue); c: excited in every window
    last = pe.iloc[-1]
    assert last["exc_r"] / last["lambda_max"] < 1e-8
    assert (pe["exc_c1"] / pe["lambda_max"]).min() > 0.1 and (pe["exc_c2"] / pe["lambda_max"]).min() > 0.1
    # the least-excited direction is r
    assert abs(last["vmin_r"]) > 0.999
    est = pd.read_csv(out / "estimates.csv")
    assert est["c_err"].iloc[-1] < 1e-2 and abs(est["r_err"].iloc[-1]) > 5e-2


def test_least_squares_with_algebraic_radius_recovers_r():
    """Variant (b) + (c) on the same scenario: c_hat and r_hat within 1e-2 in seconds."""
    scenario = load_scenario(
        "fig-4.2-unknown-circle",
        ["estimator={kind='least-squares', beta=0.8, omega0=[1.0, 0.2, 0.0], p0=100.0, forgetting=0.2, radius='algebraic'}",
         "sim.t_final=15"],
    )
    run = run_scenario(scenario)
    loop, result = run.loop, run.result
    ts = result.timeseries
    assert result.status == "completed"
    t = ts["t"].to_numpy()
    after = t >= 8.0
    assert np.max(np.abs(ts["r_hat"][after] - R_TRUE)) < 1e-2
    assert np.max(np.hypot(ts["c1_hat"][after] - 1.0, ts["c2_hat"][after] - 1.0)) < 1e-2
    # the law's own radius stays off: r is still not excited, the algebraic formula does not need it
    assert abs(ts["r_law"].iloc[-1] - R_TRUE) > 1e-2
    assert abs(ts["dist"].iloc[-1]) < 1e-5


@pytest.mark.slow
def test_unknown_ellipse_converges_and_traverses(ellipse_run):
    scenario, loop, result = ellipse_run
    ts = result.timeseries
    assert result.status == "completed"
    t = ts["t"].to_numpy()
    after = t > 10.0
    ellipse = paths.Ellipse(a=3.0, b=1.0)
    d = ellipse.project(ts[["y1", "y2"]].to_numpy()).distance
    assert np.allclose(ts["dist"], d, atol=1e-9)
    assert np.max(np.abs(d[after])) < 2e-3  # converged (a small offset: the estimated circle's decoupling)
    # traverses it: more than one lap, steadily counter-clockwise
    lam = np.unwrap(ts["lambda_star"].to_numpy())
    assert (lam[-1] - lam[0]) / (2 * np.pi) > 1.0
    assert np.all(np.diff(lam[after]) > 0)
    assert winding_about(ts, (0.0, 0.0))[-1] > 1.0
    # Fig. 4.8: the estimates do not converge to the osculating circle of the closest point
    r_osc, c_osc = ellipse.osculating_circle(ts["lambda_star"].to_numpy())
    c_err = np.hypot(ts["c1_hat"] - c_osc[:, 0], ts["c2_hat"] - c_osc[:, 1])
    assert np.median(c_err[after]) > 0.5 and np.median(np.abs(ts["r_hat"][after] - r_osc[after])) > 0.5
    # eta2 tracks c_k kappa_hat = 0.5 / r_hat (4.26)
    assert np.allclose(ts["reference"][after], 0.5 / ts["r_hat"][after])
    assert np.max(np.abs(ts["eta2"][after] - ts["reference"][after])) < 1e-3


# --------------------------------------------------------------------------- structure


def adaptive_loop(cls=AdaptiveCircleController, law=None, radius="estimated", curve=None):
    params = model.RobotParams()
    law = law or GradientLaw(gamma=20.0, beta=0.8, omega0=[1.0, 0.2, 0.0])
    ctrl = cls(estimator=law, gains=Gains(F_t=[-81, -18], F_k=[-28], F_zeta=[-9, -6]),
               timing=VelocityTiming(S=[[0.0]], Q=[1.0], w0=[0.5]), params=params, radius=radius)
    return ClosedLoop(params, ctrl, sensor=PathSensor(curve or paths.Circle(1.9, (1.0, 1.0))))


@pytest.mark.parametrize("cls, law, radius, curve", [
    (AdaptiveCircleController, None, "estimated", None),
    (AdaptiveCircleController, LeastSquaresLaw(beta=0.8, omega0=[1.0, 0.2, 0.0]), "algebraic", None),
    (AdaptiveConvexController, ProjectionLaw(gamma=700.0, beta=0.8, omega0=[1.0, 0.0, 0.0]), "estimated", paths.Ellipse(a=3.0, b=1.0)),
])
def test_scalar_fast_path_equals_batched(cls, law, radius, curve):
    loop = adaptive_loop(cls, law, radius, curve)
    rng = np.random.default_rng(7)
    x = loop.initial_state([0.0, np.pi / 4, 3.0, 3.0, 0.0])
    X = x + 0.2 * rng.normal(size=(6, x.size)) * np.r_[np.ones(9), np.zeros(x.size - 9)]
    batched = loop.vector_field(0.0, X)
    single = np.stack([loop.vector_field(0.0, xi) for xi in X])
    assert np.allclose(batched, single, rtol=1e-11, atol=1e-11)
    sig = loop.controller_signals(X)
    assert sig.tau.shape == (6, 4) and sig.extra["eps_est"].shape == (6,)
    names = loop.state_names
    assert names[-law.n_states if law else -3:][:1] == (("r_law",) if radius == "algebraic" else ("r_hat",))


def test_tangential_reference_and_measured_xi():
    """v_t uses the measured (s, sdot) (ERRATA 14); the convex reference is c_k / r_hat (4.26)."""
    loop = adaptive_loop(AdaptiveConvexController, curve=paths.Ellipse(a=3.0, b=1.0))
    x = loop.initial_state([0.0, np.pi / 4, 3.0, 0.0, 0.0])
    sig = loop.controller_signals(x)
    reading = loop._measure(None, x[:5], x[5:9])
    assert sig.xi[0] == pytest.approx(float(reading.distance)) and sig.xi[1] == pytest.approx(float(reading.rate))
    assert sig.v_aux[0] == pytest.approx(-81 * sig.xi[0] - 18 * sig.xi[1])
    assert sig.reference == pytest.approx(0.5 / 1.0)  # r_hat(0) = 1


def test_adaptive_controller_needs_a_sensor():
    loop = adaptive_loop()
    with pytest.raises(MmctlInputError, match="needs a path sensor") as info:
        ClosedLoop(loop.plant, loop.controller)
    assert info.value.field == "sensor"
    # PF1/PF2 scenarios build without a sensor, as before
    assert build_closed_loop(load_scenario("fig-3.2-known-circle")).sensor is None


def test_noisy_sensor_is_deterministic_and_sampled_hold_runs():
    base = ["sim.t_final=2", "sim.dt_output=0.1"]
    noisy = base + ["sensor.noise_std=0.001", "sensor.rate_noise_std=0.001", "sensor.seed=5", "sensor.noise_dt=0.05",
                    "sim.max_step=0.05", "sim.rtol=1e-6", "sim.atol=1e-8"]
    a = run_scenario(load_scenario("fig-4.2-unknown-circle", noisy)).result.timeseries
    b = run_scenario(load_scenario("fig-4.2-unknown-circle", noisy)).result.timeseries
    assert a.equals(b)
    assert np.max(np.abs(a["s_meas"] - a["dist"])) > 1e-4  # the controller saw the noise
    held = run_scenario(load_scenario("fig-4.2-unknown-circle", base + ["sensor.hold=0.02"])).result
    ts = held.timeseries
    assert held.status == "completed" and ts["t"].iloc[-1] == pytest.approx(2.0)
    # the measurement is constant on each hold interval and equals the true value at its start
    k = np.floor(ts["t"] / 0.02 + 1e-9)
    exact = ts["t"] == k * 0.02
    assert np.allclose(ts["s_meas"][exact], ts["dist"][exact], atol=1e-6)  # (dense-output interpolation)
    assert ts["dist"].iloc[-1] < 0.1
    # between samples the controller sees the held value, not the current distance
    assert np.all(np.abs(ts["s_meas"][ts["t"] < 0.5] - ts["dist"][ts["t"] < 0.5]) < 0.2)
