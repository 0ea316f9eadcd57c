"""Continuation of the robot's orbit on the circle r = 1.9 in the arm length (issue 12).

On the circle the base is towed like a trailer by the end effector: the internal exponent is
-omega sqrt((r/L)^2 - 1) (zerodynamics.trailer_circle_exponents), the two trailer equilibria
merge at L = r and no orbit exists beyond: a fold of cycles at l1 = l2 = r/2 = 0.95.
"""

import math

import pytest

from mmctl.analysis.continuation import ContinuationOptions, continue_orbit, loop_family_orbits
from mmctl.analysis.zerodynamics import trailer_circle_exponents
from mmctl.errors import MmctlInputError
from mmctl.families import ScenarioFamily, parse_fields

R = 1.9


def test_parse_fields():
    assert parse_fields("robot.l1, robot.l2") == ("robot.l1", "robot.l2")
    with pytest.raises(MmctlInputError, match="--param"):
        parse_fields(" , ")
    with pytest.raises(MmctlInputError, match="--param"):
        parse_fields("l1")


def test_family_ties_the_fields_and_the_model():
    fam = ScenarioFamily("orbit-circle-l0.5", ("robot.l1", "robot.l2"))
    loop = fam.loop(0.7)
    assert loop.plant.l1 == loop.plant.l2 == 0.7
    assert loop.matched  # no [controller_robot]: the model follows the robot
    with pytest.raises(MmctlInputError, match="robot.l1"):
        fam.loop(-1.0)


@pytest.mark.slow
def test_circle_arm_length_fold_at_L_equal_r():
    fam = ScenarioFamily("orbit-circle-l0.5", ("robot.l1", "robot.l2"))
    problem_of, start, beyond = loop_family_orbits(fam.loop, 0.6, fam.initial_state(0.6), sim_options=fam.sim_options(0.6),
                                                   parameter_name=fam.name)
    res = continue_orbit(problem_of, start.x0, start.period, 0.6, 1.0, parameter_name=fam.name, beyond_evidence=beyond,
                         options=ContinuationOptions(step=0.1, step_max=0.2, easy_iterations=4))
    assert res.status == "fold", res.report_lines()
    (fold,) = [b for b in res.boundaries if b.type == "fold"]
    # the loss at L = l1 + l2 = r
    assert 2 * fold.parameter == pytest.approx(R, abs=1e-3)
    assert fold.leading_attribution.startswith("internal")
    assert fold.side_before.stability == "stable" and fold.side_after.stability == "unstable"
    assert "no fixed point" in fold.beyond_verdict and "no periodic orbit" in fold.beyond_verdict
    # along the branch: the internal exponent is the towed-base closed form (stable branch -, unstable +)
    checked = 0
    for pt in res.points:
        L = 2 * pt.parameter
        (i,) = [k for k, a in enumerate(pt.attribution) if a.startswith("internal")]
        stable, unstable = trailer_circle_exponents(R, L, 1.0)
        expected = stable if pt.tangent_parameter > 0 else unstable
        if abs(expected) > 0.05:  # relative accuracy near 0 is not meaningful
            assert pt.exponents[i].real == pytest.approx(expected, rel=1e-6), (pt.parameter, pt.exponents[i])
            checked += 1
        assert pt.gates.hold, pt.gates.line()
    assert checked >= 5
    df = res.frame()
    assert set(df["stability"]) >= {"stable", "unstable"}
    assert res.boundaries_frame()["type"].tolist() == ["fold"]
