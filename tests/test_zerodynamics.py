"""Zero dynamics (Lemma 3.2.1, Appendix B), the internal mode vs geometry, and the domain along a run.

* Z* has dimension 1 and consists of equilibria; the closed-loop Jacobian there has the
  designed poles and 0 (minimum phase, not strictly);
* moving along the path the zero dynamics are the towed base: on a circle the internal
  exponents are ±sqrt((R/L)^2 - 1) for L < R and there is no orbit for L > R;
* the decoupling determinant (ERRATA 4), its singular set and the domain W (ERRATA 8).
"""

import math

import numpy as np
import pandas as pd
import pytest

from mmctl.analysis.zerodynamics import (
    attribute_eigenvalues,
    domain_along_run,
    internal_exponent_sweep,
    internal_fixed_point,
    internal_return_map,
    on_path_state,
    singular_set_distance,
    trailer_circle_exponents,
    zero_dynamics,
)
from mmctl.assemble import build_closed_loop
from mmctl.run import run_scenario
from mmctl.cli import main
from mmctl.scenario import load_scenario

R = 1.9


def controller(name, *overrides):
    return build_closed_loop(load_scenario(name, overrides)).controller


@pytest.mark.parametrize("name", ["orbit-circle-l0.5", "orbit-ellipse-l1.0", "fig-3.2-known-circle"])
def test_zstar_is_one_dimensional_and_made_of_equilibria(name):
    loop = build_closed_loop(load_scenario(name))
    zd = zero_dynamics(loop, n_points=8)
    assert zd.dim_Z == 5 and zd.dim_Zstar == 1
    assert (zd.points["dim_Zstar"] == 1).all() and (zd.points["rank_decoupling"] == 4).all()
    assert zd.equilibria and zd.points["f_star_norm"].max() < 1e-9
    assert zd.closed_curve  # diffeomorphic to S^1: theta_h runs round, the base circles sigma(lam0)
    assert zd.points["output_residual"].max() < 1e-12
    # the arm is straight and aligned on Z*: theta2 = 0, theta1 = theta_h
    np.testing.assert_allclose(zd.points["theta2"], 0.0, atol=1e-10)
    assert abs(zd.restricted_spectrum[0]) < 1e-8
    # the closed-loop Jacobian at Z*: the designed poles and zeros
    spec = zd.spectrum
    for pole, sub in ((-5.0, "xi"), (-3.0, "zeta")):
        rows = spec[spec["attribution"] == sub]
        assert np.allclose(rows["real"], pole, atol=1e-4)
    assert (spec["attribution"] == "zero dynamics (along Z*)").sum() == 1
    assert "unattributed" not in set(spec["attribution"])


def test_internal_exponents_on_a_circle_match_the_towed_base():
    for l in (0.5, 0.7):
        imap = internal_return_map(controller("orbit-circle-l0.5", f"robot.l1={l}", f"robot.l2={l}"))
        assert imap.classification == "hyperbolic" and len(imap.fixed_points) == 2
        stable, unstable = trailer_circle_exponents(R, 2 * l, 1.0)
        got = sorted(fp.exponent for fp in imap.fixed_points)
        assert got[0] == pytest.approx(stable, abs=1e-7) and got[1] == pytest.approx(unstable, abs=1e-7)
        # the stable hitch angle: sin(phi) = -L / R (the base trails the end effector)
        fp = imap.stable_fixed_point
        assert math.sin(fp.hitch) == pytest.approx(-2 * l / R, abs=1e-7) and math.cos(fp.hitch) > 0
        assert imap.relative_rotation == 0.0 and imap.winding == 1


def test_no_internal_orbit_when_the_arm_is_longer_than_the_radius():
    imap = internal_return_map(controller("orbit-circle-l1.0"))
    assert imap.classification == "elliptic" and not imap.fixed_points
    assert imap.stable_fixed_point is None
    # the hitch angle rotates: T / T_phi = sqrt(1 - (R/L)^2) turns per lap, backwards
    assert imap.relative_rotation == pytest.approx(-math.sqrt(1.0 - (R / 2.0) ** 2), abs=1e-5)
    assert "no periodic orbit" in imap.explanation and "quasi-periodic" in imap.explanation
    assert trailer_circle_exponents(R, 2.0, 1.0) is None


def test_only_the_total_arm_length_matters():
    a = internal_fixed_point(controller("orbit-circle-l0.5"), 1.0165)
    b = internal_fixed_point(controller("orbit-circle-l0.5", "robot.l1=0.3", "robot.l2=0.7"), 1.0165)
    assert a.exponent == pytest.approx(b.exponent, abs=1e-9)
    assert a.theta_h == pytest.approx(b.theta_h, abs=1e-9)


def test_internal_exponent_scales_with_the_rate():
    a = internal_fixed_point(controller("orbit-circle-l0.5"), 1.0165)
    b = internal_fixed_point(controller("orbit-circle-l0.5", "timing.eta2_ref=0.5"), 1.0165)
    assert b.exponent == pytest.approx(0.5 * a.exponent, abs=1e-8)  # the hitch dynamics scale with the speed
    assert b.lap_time == pytest.approx(2 * a.lap_time, rel=1e-9)
    assert b.multiplier == pytest.approx(a.multiplier, rel=1e-7)  # per lap: geometric (path and L only)


def test_sweep_over_arm_lengths():
    df = internal_exponent_sweep(build_closed_loop(load_scenario("orbit-circle-l0.5")), [0.8, 2.0])
    assert list(df["classification"]) == ["hyperbolic", "elliptic"]
    assert df["stable_exponent"].iloc[0] == pytest.approx(df["closed_form_stable"].iloc[0], abs=1e-7)
    assert math.isnan(df["stable_exponent"].iloc[1])
    assert df["relative_rotation"].iloc[1] == pytest.approx(-math.sqrt(1 - (R / 2.0) ** 2), abs=1e-5)


def test_on_path_state_is_on_the_orbit_manifold():
    ctrl = controller("orbit-ellipse-l0.5")
    x = on_path_state(ctrl, np.array([0.0, 1.0, 2.5]), np.array([0.3, 1.2, -2.0]), ctrl.initial_state)
    assert x.shape == (3, 10)
    sig = ctrl.evaluate(x[..., :5], x[..., 5:9], x[..., 9:])
    np.testing.assert_allclose(sig.xi, 0.0, atol=1e-12)
    np.testing.assert_allclose(sig.zeta, 0.0, atol=1e-12)
    np.testing.assert_allclose(sig.eta[..., 1], 1.0, atol=1e-12)  # eta2 = eta2_ref
    np.testing.assert_allclose(sig.eta[..., 0], [0.0, 1.0, 2.5], atol=1e-12)


def test_singular_set_distance():
    # l1 = l2: cos y4 + cos(y3 + y4) = 0 is the union of y3 = ±pi and y3 + 2 y4 = ±pi
    d = singular_set_distance([0.0, 0.0, math.pi, 1.0], [0.0, math.pi / 2, 0.3, 1.0], 1.0, 1.0)
    np.testing.assert_allclose(d, [math.pi / math.sqrt(5), 0.0, 0.0, abs(1.0 + 2.0 - math.pi) / math.sqrt(5)], atol=1e-6)
    # a point on the set for unequal links
    l1, l2, y4 = 0.3, 0.7, 0.4
    y3 = math.acos(-l1 * math.cos(y4) / l2) - y4
    assert singular_set_distance(y3, y4, l1, l2) < 1e-6  # documented accuracy
    assert singular_set_distance(np.zeros((2, 3)), np.zeros((2, 3)), l1, l2).shape == (2, 3)


def test_domain_along_a_run():
    run = run_scenario(load_scenario("orbit-circle-l0.5", ["sim.t_final=4.0"]))
    loop, res = run.loop, run.result
    dom = domain_along_run(loop, res)
    s = dom.summary
    assert s["stayed_in_W"] and s["fraction_in_W"] == 1.0 and math.isnan(s["first_exit_W"])
    assert s["min_abs_det_task"] == pytest.approx(np.abs(res.timeseries["det_task"]).min())
    assert s["min_dist_singular"] > 0.5
    ts = dom.timeseries
    assert list(ts.columns[:3]) == ["t", "det_task", "det_decoupling"] and len(ts) == len(res.timeseries)
    # on the path det dh_q G = -(l1 + l2) (ERRATA 4)
    assert ts["det_task"].iloc[-1] == pytest.approx(-1.0, abs=1e-9)
    assert any("W" in line for line in dom.lines())


def test_a_run_outside_W_with_a_regular_decoupling_matrix():
    # |theta2 + theta1 - theta_h| = 1.9 > pi/2: outside W (a sufficient condition, Lemma 3.2.3), yet det != 0
    run = run_scenario(load_scenario("orbit-circle-l0.5", ["initial.q=[0.3, 1.6, 1.0, 3.0, 0.0]", "sim.t_final=3.0"]))
    loop, res = run.loop, run.result
    assert res.status == "completed"
    dom = domain_along_run(loop, res)
    s = dom.summary
    assert not s["stayed_in_W"] and s["first_exit_W"] == 0.0 and s["fraction_in_W"] < 1.0
    assert s["min_abs_det_task"] > 0.1 and s["min_dist_singular"] > 0.1
    assert dom.timeseries["in_W"].iloc[-1]  # the run converges into W
    assert any("sufficient" in line for line in dom.lines())


def test_a_run_into_the_singular_set():
    # y4 = theta1 - theta_h = 2 with y3 = 0: the zeta channel drives y4 to 0 THROUGH y4 = pi/2,
    # where det dh_q G = -(l1 + l2) cos y4 vanishes: the run stops there
    run = run_scenario(load_scenario("orbit-circle-l0.5", ["initial.q=[2.0, 0.0, 1.0, 3.0, 0.0]", "sim.t_final=3.0"]))
    loop, res = run.loop, run.result
    dom = domain_along_run(loop, res)
    s = dom.summary
    assert s["run_status"] == "stopped" and "det" in s["run_reason"]
    assert s["min_abs_det_task"] == pytest.approx(1e-3, rel=1e-6)  # sim.det_min
    assert s["min_dist_singular"] < 2e-3 and not s["stayed_in_W"]


def test_attribution_respects_multiplicities():
    designed = [(-5.0 + 0j, "xi"), (-5.0 + 0j, "xi"), (-3.0 + 0j, "zeta"), (-3.0 + 0j, "tangential")]
    values = np.array([0.0, -1.2, -3.0 + 1e-5j, -3.0 - 1e-5j, -5.0001, -4.9999])
    labels, matched, unmatched = attribute_eigenvalues(values, designed, exclude=(0,))
    assert labels == [None, None, "zeta+tangential", "zeta+tangential", "xi", "xi"]
    assert not unmatched
    labels, _, unmatched = attribute_eigenvalues(np.array([-1.0, -2.0]), [(-7.0 + 0j, "xi")])
    assert labels == [None, None] and unmatched == [(-7.0 + 0j, ("xi",))]


def test_cli_zero_dynamics(tmp_path, capsys):
    out = tmp_path / "zd"
    assert main(["zero-dynamics", "orbit-circle-l1.0", "--set", "sim.t_final=3.0", "--out", str(out), "--arm-lengths", "1.0,2.0"]) == 0
    text = capsys.readouterr().out
    assert "dim Z* = 1" in text and "equilibria: True" in text and "stayed in W" in text
    for f in ("zstar.csv", "spectrum.csv", "domain.csv", "internal_map.csv", "internal_sweep.csv", "report.txt"):
        assert (out / f).exists(), f
    sweep = pd.read_csv(out / "internal_sweep.csv")
    assert list(sweep["classification"]) == ["hyperbolic", "elliptic"]
    assert main(["zero-dynamics", "orbit-circle-l1.0", "--out", str(out), "--arm-lengths", "1,-2"]) == 2
    assert "--arm-lengths" in capsys.readouterr().err


def test_adaptive_controllers_are_refused_with_a_reason():
    from mmctl.analysis.orbits import OrbitSpace
    from mmctl.errors import MmctlInputError

    loop = build_closed_loop(load_scenario("fig-4.2-unknown-circle"))
    with pytest.raises(MmctlInputError, match="known path"):
        zero_dynamics(loop)
    with pytest.raises(MmctlInputError, match="controller.kind"):
        OrbitSpace.from_loop(loop, np.zeros(loop.n_states))
