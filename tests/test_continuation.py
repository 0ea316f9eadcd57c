"""Continuation of periodic orbits with bifurcation detection (mmctl.analysis.continuation, issue 12).

Normal forms with known answers:

* the Bautin (generalized Hopf) normal form in polar form, r' = r (mu + 2 r^2 - r^4),
  theta' = 1 + 0.2 r^2: cycles rho = r^2 = 1 +- sqrt(1 + mu), the outer stable (radial
  exponent 4 rho (1 - rho)), a fold of cycles at mu = -1 exactly;
* a 3-D cycle r = 1 whose transverse plane turns half a turn per lap: multipliers
  -e^{2 pi mu}, -e^{-2 pi}: period doubling at mu = 0;
* the same with a constant transverse rotation beta: multipliers e^{(mu +- i beta) 2 pi}:
  a torus (Neimark-Sacker) at mu = 0.
"""

import math

import numpy as np
import pytest

from mmctl.analysis.continuation import (BoundaryType, ContinuationOptions, ContinuationStatus, PeriodicProblem,
                                        classify_crossing, continue_orbit)
from mmctl.errors import MmctlInputError

TWO_PI = 2.0 * math.pi


def bautin(mu):
    def f(t, X):
        X = np.asarray(X, dtype=float)
        x, y = X[..., 0], X[..., 1]
        rho = x * x + y * y
        g = mu + 2.0 * rho - rho * rho
        w = 1.0 + 0.2 * rho
        return np.stack([x * g - w * y, y * g + w * x], axis=-1)
    return PeriodicProblem(field=f, section=lambda X: np.asarray(X)[..., 1])


def transverse_turning(mu, kind):
    """Cycle r = 1 in the (x, y) plane; transverse (u = r - 1, z) linear: half-turn (PD) or rotation (torus)."""
    beta = 0.3

    def f(t, X):
        X = np.asarray(X, dtype=float)
        x, y, z = X[..., 0], X[..., 1], X[..., 2]
        r = np.sqrt(x * x + y * y)
        c, s = x / r, y / r
        u = r - 1.0
        if kind == "pd":
            # R(theta/2) diag(mu, -1) R(-theta/2) + J/2, written with cos(theta), sin(theta)
            a, b = 0.5 * (mu - 1.0), 0.5 * (mu + 1.0)
            du = (a + b * c) * u + b * s * z - 0.5 * z
            dz = b * s * u + (a - b * c) * z + 0.5 * u
        else:
            du = mu * u - beta * z
            dz = beta * u + mu * z
        return np.stack([du * c - r * s, du * s + r * c, dz], axis=-1)
    return PeriodicProblem(field=f, section=lambda X: np.asarray(X)[..., 1])


def test_classify_crossing():
    assert classify_crossing(0.01 + 0j) == "+1"
    assert classify_crossing(0.01 + 1j * math.pi) == "-1"
    assert classify_crossing(-0.01 - 1j * math.pi) == "-1"
    assert classify_crossing(1j * 1.2) == "complex"


@pytest.fixture(scope="module")
def bautin_branch():
    mu0 = -0.5
    rho = 1.0 + math.sqrt(1.0 + mu0)
    return continue_orbit(bautin, [math.sqrt(rho), 0.0], TWO_PI / (1 + 0.2 * rho), mu0, -1.5, parameter_name="mu",
                          options=ContinuationOptions(step=0.05, step_max=0.1))


def test_bautin_fold_of_cycles(bautin_branch):
    res = bautin_branch
    folds = [b for b in res.boundaries if b.type is BoundaryType.FOLD]
    assert len(folds) == 1, res.report_lines()
    fold = folds[0]
    assert fold.parameter == pytest.approx(-1.0, abs=1e-6)
    assert res.status is ContinuationStatus.FOLD
    # evidence: stable before, unstable after, and no orbit past the fold
    assert fold.side_before.stability == "stable" and fold.side_after.stability == "unstable"
    assert fold.side_before.gates.hold and fold.side_after.gates.hold
    # at the fold itself the two multipliers 1 merge (a Jordan block): the gates say so, the verdict is undecided
    assert fold.before.stability == "undecided" and "trivial" in fold.before.gates.failed
    assert fold.beyond_parameter < -1.0
    assert fold.beyond_verdict.startswith("no periodic orbit")
    assert classify_crossing(np.log(fold.multiplier)) == "+1"
    # the branch turned: p decreases to the fold, then increases on the unstable branch
    assert res.points[-1].max_transverse_real > 0


def test_bautin_exponents_and_periods_along_branch(bautin_branch):
    for pt in bautin_branch.points:
        rho = pt.x0[0] ** 2 + pt.x0[1] ** 2
        # on a cycle: mu + 2 rho - rho^2 = 0
        assert pt.parameter + 2 * rho - rho**2 == pytest.approx(0.0, abs=1e-8)
        assert pt.period == pytest.approx(TWO_PI / (1 + 0.2 * rho), rel=1e-9)
        assert pt.exponents[1].real == pytest.approx(4 * rho * (1 - rho), abs=1e-7)
        assert abs(pt.exponents[0]) < 1e-7  # the trivial one first
        assert pt.gates.hold, pt.gates.line()
    df = bautin_branch.frame()
    for col in ("parameter", "period", "stability", "exponent_real_1", "attribution_1", "gate_trivial_distance",
                "gate_liouville_relative", "gate_doubling_spread", "gates_hold"):
        assert col in df.columns
    assert len(bautin_branch.boundaries_frame()) == len(bautin_branch.boundaries)


def test_natural_parameter_cannot_pass_the_fold():
    mu0 = -0.9
    rho = 1.0 + math.sqrt(1.0 + mu0)
    res = continue_orbit(bautin, [math.sqrt(rho), 0.0], TWO_PI / (1 + 0.2 * rho), mu0, -1.5, parameter_name="mu",
                         options=ContinuationOptions(method="natural", step=0.02, step_min=1e-3))
    assert res.status is ContinuationStatus.LOST
    (b,) = [b for b in res.boundaries if b.type is BoundaryType.LOST]
    # the last orbit found lies just before the fold (within the smallest step), none beyond
    assert -1.0 < b.parameter < -1.0 + 2e-3
    assert b.bracket[1] < -1.0 or b.beyond_verdict.startswith("no periodic orbit")
    assert all(pt.stability == "stable" for pt in res.points)


def test_period_doubling_3d():
    res = continue_orbit(lambda mu: transverse_turning(mu, "pd"), [1.0, 0.0, 0.0], TWO_PI, -0.3, 0.3, parameter_name="mu",
                         options=ContinuationOptions(step=0.1, step_max=0.3))
    assert res.status is ContinuationStatus.REACHED
    (b,) = res.boundaries
    assert b.type is BoundaryType.PERIOD_DOUBLING
    assert b.parameter == pytest.approx(0.0, abs=1e-6)
    assert b.side_before.stability == "stable" and b.side_after.stability == "unstable"
    for pt in res.points:
        # transverse exponents mu + i/2 and -1 + i/2 (multipliers -e^{2 pi mu}, -e^{-2 pi})
        tr = sorted(pt.exponents[1:], key=lambda e: -e.real)
        assert tr[0].real == pytest.approx(pt.parameter, abs=1e-7)
        assert abs(abs(tr[0].imag) - 0.5) < 1e-7
        assert tr[1].real == pytest.approx(-1.0, abs=1e-7)


def test_torus_3d():
    res = continue_orbit(lambda mu: transverse_turning(mu, "torus"), [1.0, 0.0, 0.0], TWO_PI, 0.2, -0.25, parameter_name="mu",
                         options=ContinuationOptions(step=0.1, step_max=0.3))
    assert res.status == "reached"
    (b,) = res.boundaries
    assert b.type is BoundaryType.TORUS
    assert b.parameter == pytest.approx(0.0, abs=1e-6)
    assert b.side_before.stability == "unstable" and b.side_after.stability == "stable"  # continued downwards
    assert abs(b.multiplier) == pytest.approx(1.0, abs=1e-5)
    assert abs(np.angle(b.multiplier)) == pytest.approx(0.3 * TWO_PI - TWO_PI * 0 if 0.3 * TWO_PI < math.pi else TWO_PI - 0.3 * TWO_PI, abs=1e-6)


def test_no_orbit_at_start_is_an_input_error():
    with pytest.raises(MmctlInputError, match="continuation.start"):
        continue_orbit(bautin, [0.1, 0.0], TWO_PI, -1.2, -0.5)  # no cycle at mu = -1.2


def test_bad_options():
    with pytest.raises(MmctlInputError, match="continuation.method"):
        ContinuationOptions(method="pseudo")
    with pytest.raises(MmctlInputError, match="continuation.step"):
        ContinuationOptions(step=1.0, step_max=0.5)


def test_boundary_types_are_str_enums_the_csvs_write_as_before(bautin_branch, tmp_path):
    import pandas as pd

    # the members ARE their strings: comparisons with the old text and the CSVs are unchanged
    assert BoundaryType.FOLD == "fold" and str(BoundaryType.PERIOD_DOUBLING) == "period doubling"
    assert f"{BoundaryType.NONE_IN_RANGE}" == "none in range" and ContinuationStatus.MAX_POINTS == "max-points"
    assert BoundaryType("branch point") is BoundaryType.BRANCH_POINT
    path = tmp_path / "b.csv"
    bautin_branch.boundaries_frame().to_csv(path, index=False)
    assert pd.read_csv(path)["type"].tolist() == ["fold"]
    # a Boundary built with a plain string holds the member; an unknown type is refused
    from dataclasses import replace

    (fold,) = bautin_branch.boundaries
    assert replace(fold, type="torus").type is BoundaryType.TORUS
    with pytest.raises(ValueError):
        replace(fold, type="cusp")
    assert replace(bautin_branch, status="reached").status is ContinuationStatus.REACHED
