"""The margins' verification by simulation on an eccentric, slowly decaying complex mode (issue 12).

A planar normal form with a closed-form Poincaré map: phase :math:`\\theta' = 1` (section
:math:`\\sin\\theta = 0` upwards, shift :math:`2\\pi`), radius :math:`r' = -(r - 1)` and a transverse
pair :math:`y' = (aI + bJ_s) y`, :math:`J_s = [[0, s], [-1/s, 0]]` (eigenvalues :math:`a \\pm ib`,
eigenvectors of eccentricity :math:`s`).  One lap multiplies :math:`y` by
:math:`\\Phi = e^{2\\pi a} R_s(2\\pi b)`, so :math:`|\\mu| = e^{2\\pi a}` per lap, while the distance
between consecutive returns oscillates by up to the eccentricity: single returns over a few laps
read a decaying mode as growing (the rate-limited loop's 1.05x run, docs/robustness.md).
"""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from mmctl.analysis.continuation import PeriodicProblem
from mmctl.analysis.margins import (FROM_ORBIT, FROM_RETURNS, DelayOptions, MarginOptions, Verification,
                                    oscillation_window, reference_distances, reference_orbit, return_trend,
                                    verify_orbit_convergence)
from mmctl.errors import MmctlInputError

B = 0.3813  # the rate-limited loop's leading pair's frequency at k = 0.1397 [1/s]
A = 0.0106  # its decay rate there [1/s]
PHASES = np.linspace(0.26, 1.6, 5)


def _generator(a, s):
    return a * np.eye(2) + B * np.array([[0.0, s], [-1.0 / s, 0.0]])


def _problem(a, s):
    gen = _generator(a, s)

    def field(t, X):
        X = np.asarray(X, dtype=float)
        out = np.empty_like(X)
        out[..., 0] = 1.0
        out[..., 1] = -(X[..., 1] - 1.0)
        out[..., 2:] = X[..., 2:] @ gen.T
        return out

    return PeriodicProblem(field=field, section=lambda X: np.sin(np.asarray(X)[..., 0]),
                           shift=np.array([2 * math.pi, 0.0, 0.0, 0.0]))


def _start(s, phase, eps=1e-3):
    return np.array([0.0, 1.0, eps * s * math.cos(phase), eps * math.sin(phase) / s])


def _closed_form_distances(a, s, phase, laps):
    """d_j = |(Phi - I) Phi^j y0|_inf, j = 0..laps-1, from the lap map alone."""
    phi = expm(2 * math.pi * _generator(a, s))
    y, out = _start(s, phase)[2:], []
    for _ in range(laps):
        y_next = phi @ y
        out.append(float(np.max(np.abs(y_next - y))))
        y = y_next
    return np.array(out)


def test_oscillation_window_closed_forms():
    """P = 2 pi / dist(2 theta, 2 pi Z) laps, rounded up; real multipliers need no window; slow rotations the cap."""
    assert oscillation_window(0.9) == 1 and oscillation_window(-0.9) == 1 and oscillation_window(complex("nan")) == 1
    assert oscillation_window(0.9j) == 2  # theta = pi/2: the norm repeats every other lap
    assert oscillation_window(np.exp(2.596j)) == 6  # the rate-limited loop: P = 5.76 laps (observed ~5.8)
    assert oscillation_window(np.exp(2j * math.pi / 3)) == 3
    assert oscillation_window(np.exp(0.01j)) == 16 and oscillation_window(np.exp(0.01j), cap=9) == 9
    # a rotation too slow to matter over the watch (2 theta laps_max < 0.5 rad): none (the linearized delay's torus)
    assert oscillation_window(np.exp(0.003j)) == 1 and oscillation_window(np.exp(0.003j), laps_max=128) == 16


def test_the_normal_form_defeats_single_return_ratios():
    """The trap is real: over 8 laps the first-to-last single-return ratio reads growth for a decaying mode."""
    mu = math.exp(2 * math.pi * -A)
    old = [(_closed_form_distances(-A, s, ph, 8)[-1] / _closed_form_distances(-A, s, ph, 8)[0]) ** (1 / 7)
           for s in (4, 8) for ph in PHASES]
    assert mu < 0.94 and max(old) > 1.0


@pytest.mark.parametrize("s", [4, 8])
def test_windowed_verification_reads_the_envelope(s):
    """Windows of one oscillation (from the multiplier): decaying -> converges, growing -> does not, both
    decided, the ratio per lap |mu| = exp(+-2 pi a) to the windows' sampling bound; the returns equal the lap map's."""
    window = oscillation_window(np.exp(2 * math.pi * complex(-A, B)))
    assert window == 5
    for sign, expected in ((-1, True), (+1, False)):
        mu = math.exp(2 * math.pi * sign * A)
        for ph in PHASES:
            chk = verify_orbit_convergence(_problem(sign * A, s), _start(s, ph), 2 * math.pi, window=window,
                                           rtol=1e-11, atol=1e-13)
            assert chk.decided and chk.converged is expected, chk.evidence
            assert chk.window == window and chk.laps <= 64
            # window maxima miss the envelope by at most sqrt(2) (return_trend): the ratio per lap by its (n - w)-th root
            bound = (math.log(math.sqrt(2)) + (window - 1) * abs(math.log(mu))) / (chk.laps - window)
            assert abs(math.log(chk.ratio / mu)) <= bound, chk.evidence
            d = _closed_form_distances(sign * A, s, ph, chk.laps)
            assert chk.first == pytest.approx(d[:window].max(), rel=1e-6)
            assert chk.last == pytest.approx(d[-window:].max(), rel=1e-6)


def test_undecided_at_laps_max_is_not_agreement():
    """A neutral pair (a = 0) never reaches the decisive factor: undecided at laps_max, which agrees with
    neither side (a verification that cannot decide does not verify)."""
    chk = verify_orbit_convergence(_problem(0.0, 4), _start(4, 0.6), 2 * math.pi, window=5, laps_max=24)
    assert not chk.decided and not chk.converged and chk.laps == 24 and "undecided" in chk.evidence
    v = Verification(margin="input gain", channel="all", bound="lower", value=1.0, factor=1.05, side="outside",
                     expected=False, converged=chk.converged, ratio=chk.ratio, first_return_distance=chk.first,
                     last_return_distance=chk.last, laps=chk.laps, evidence=chk.evidence, decided=chk.decided,
                     window=chk.window)
    assert not v.agrees and v.row()["decided"] is False and v.row()["window"] == 5


def test_return_trend_rules():
    """Contracts / grows need the decisive factor AND the last window beyond the previous one."""
    decay = 0.8 ** np.arange(20)
    assert return_trend(decay, 2)[0] == "contracts"
    assert return_trend(decay[::-1], 2)[0] == "grows"
    assert return_trend(np.ones(20), 2)[0] == "undecided"
    # a fast mode that died out, then a slow one growing: contracted overall, but the last windows grow
    mixed = np.concatenate([10.0 * 0.3 ** np.arange(8), 1e-3 * 1.05 ** np.arange(12)])
    assert return_trend(mixed, 2)[0] == "undecided"
    with pytest.raises(MmctlInputError):
        return_trend(np.ones(3), 2)


@pytest.mark.parametrize("cls, prefix", [(MarginOptions, "margins"), (DelayOptions, "delay")])
@pytest.mark.parametrize("kw, field", [({"laps_max": 4}, "laps_max"), ({"laps_max": 10 ** 6}, "laps_max"),
                                       ({"decisive": 1.0}, "decisive"), ({"decisive": 1.4}, "decisive"), ({"decisive": float("inf")}, "decisive"),
                                       ({"laps": True}, "laps")])
def test_verification_options_are_validated(cls, prefix, kw, field):
    with pytest.raises(MmctlInputError) as err:
        cls(**kw)
    assert err.value.field == f"{prefix}.{field}"


def test_window_maxima_miss_the_envelope_by_at_most_sqrt2():
    """The bound behind ``decisive > sqrt(2)``: for random eccentric planar lap maps |mu| V R(theta) V^-1 and
    windows of oscillation_window(mu), the window-max ratio per lap is |mu| within (sqrt(2) |mu|^+-(w-1))^(1/(n - w)), so a
    decaying mode never reads 'grows' and a growing one never 'contracts' (closed-form returns, 600 draws)."""
    rng = np.random.default_rng(12)
    for _ in range(600):
        theta = rng.uniform(0.05, math.pi - 0.05)
        modulus = math.exp(rng.uniform(-0.08, 0.08))
        V = rng.normal(size=(2, 2)) @ np.diag([1.0, 10.0 ** rng.uniform(-1.5, 1.5)])
        if abs(np.linalg.det(V)) < 1e-3:
            continue
        c, s_ = math.cos(theta), math.sin(theta)
        M = modulus * V @ np.array([[c, -s_], [s_, c]]) @ np.linalg.inv(V)
        mu = modulus * complex(c, s_)
        w = oscillation_window(mu, cap=10 ** 6, laps_max=10 ** 6)
        n = max(4 * w, 24)
        y, d = rng.normal(size=2), []
        for _ in range(n):
            y_next = M @ y
            d.append(float(np.max(np.abs(y_next - y))))
            y = y_next
        verdict, ratio, *_ = return_trend(d, w, decisive=math.sqrt(2) * 1.0001)
        # the peak sample can sit anywhere in its window: (w - 1) laps of |mu| on top of sqrt(2)
        assert abs(math.log(ratio / modulus)) <= (math.log(math.sqrt(2)) + (w - 1) * abs(math.log(modulus))) / (n - w) + 1e-12
        assert verdict != ("grows" if modulus < 1 else "contracts")


def _pitchfork_problem(a):
    """Phase theta' = 1 and a transverse z' = a z - z^3: for a > 0 the cycle z = 0 is unstable (multiplier
    e^{2 pi a}) and the cycles z = +-sqrt(a) are stable (e^{-4 pi a}).  A unit circle (c, s) turning with the
    phase keeps the integrator's steps shorter than a lap (the section is found between step ends)."""

    def field(t, X):
        X = np.asarray(X, dtype=float)
        out = np.empty_like(X)
        out[..., 0] = 1.0
        out[..., 1] = a * X[..., 1] - X[..., 1] ** 3
        out[..., 2] = -X[..., 3]
        out[..., 3] = X[..., 2]
        return out

    return PeriodicProblem(field=field, section=lambda X: np.sin(np.asarray(X)[..., 0]),
                           shift=np.array([2 * math.pi, 0.0, 0.0, 0.0]))


def test_a_run_that_settles_on_another_cycle_does_not_converge():
    """Started 1e-6 off the unstable cycle z = 0 (a = 0.3), the run leaves it (6.6 per lap) and settles on
    z = sqrt(a) within the first window: the consecutive-return distances grow to ~0.3, then contract.  With a long window (8, as a
    slowly rotating pair gives) the window trend alone reads "contracts"; the departure test says why not."""
    from mmctl.analysis import margins

    x = np.array([0.0, 1e-6, 1.0, 0.0])
    chk = verify_orbit_convergence(_pitchfork_problem(0.3), x, 2 * math.pi, window=8, laps=16)
    assert chk.decided and not chk.converged and "left the orbit's neighbourhood" in chk.evidence
    # without the departure test the trend alone cannot call it "does not converge" (the consecutive returns of the
    # settled run contract to the integration noise: once the trend read "converges")
    import pytest as _pytest

    with _pytest.MonkeyPatch.context() as mp:
        mp.setattr(margins, "DEPARTURE", math.inf)
        trapped = verify_orbit_convergence(_pitchfork_problem(0.3), x, 2 * math.pi, window=8, laps=16)
    assert not (trapped.decided and not trapped.converged) and "left the orbit" not in trapped.evidence
    # the stable side (a < 0) converges, the departure test silent
    ok = verify_orbit_convergence(_pitchfork_problem(-0.1), np.array([0.0, 1e-3, 1.0, 0.0]), 2 * math.pi, window=1)
    assert ok.decided and ok.converged


def test_falling_window_maxima_far_above_the_first_distance_do_not_converge():
    """A run that jumps away in its first laps (0.05 -> 13) and then wanders lower (6.6) has falling window
    maxima but returns no nearer each other than at the start: not 'converges' (the rate-limited 1.05x delay run)."""
    from mmctl.analysis.margins import _judge

    d = np.array([0.05, 13.0, 12.5, 11.0, 10.2, 9.0, 8.1, 7.5, 7.0, 6.6])
    chk = _judge(d, 10, 10, 2, 2.0, "run")
    assert not chk.converged and not chk.decided and "undecided" in chk.evidence
    # a geometric fall from a start that was the largest distance converges (it goes on over the second half)
    d0 = 13.5 * 0.7 ** np.arange(10)
    assert _judge(d0, 10, 10, 2, 2.0, "run").converged
    # the same start falling once and then flat does not (a plateau: the second half does not fall)
    flat = np.concatenate([[13.5, 9.0, 6.0], np.full(7, 5.9) - 0.01 * np.arange(7)])
    assert not _judge(flat, 10, 10, 2, 2.0, "run").converged


@pytest.mark.parametrize("window", [0, -3, 2.5, True])
def test_a_bad_window_names_the_field(window):
    with pytest.raises(MmctlInputError) as err:
        verify_orbit_convergence(_problem(-A, 4), _start(4, 0.6), 2 * math.pi, window=window)
    assert err.value.field == "window"


# ----------------------------------------------------------------------------- against the orbit at the value

ORBIT = np.array([0.0, 1.0, 0.0, 0.0])  # the normal form's orbit on the section sin(theta) = 0, exactly


def test_reference_distances_take_the_turning_coordinates_modulo_their_turns():
    """Whole turns (the shift) do not count; a coordinate that does not turn is compared as it is."""
    shift = np.array([2 * math.pi, 0.0, 0.0, 0.0])
    pts = np.array([[0.0, 1.0, 0.0, 0.0], [6 * math.pi + 1e-3, 1.0, 0.0, 0.0], [-4 * math.pi, 1.0, 0.0, 2e-3],
                    [0.0, 1.0 + 2 * math.pi, 0.0, 0.0]])
    np.testing.assert_allclose(reference_distances(pts, ORBIT, shift), [0.0, 1e-3, 2e-3, 2 * math.pi], atol=1e-12)


def test_reference_orbit_is_found_by_shooting_on_both_sides():
    """From a guess off the orbit (and off the period) the branch is followed from a = -A to +A (through the
    neutral a = 0): the normal form's orbit, stable or not."""
    x0, period, note = reference_orbit(lambda a: _problem(a, 4), -A, ORBIT + np.array([0.01, 0.02, 1e-3, -1e-3]),
                                       2 * math.pi + 0.05, +A)
    assert x0 is not None and "4 natural steps" in note
    np.testing.assert_allclose(x0, ORBIT, atol=1e-8)
    assert period == pytest.approx(2 * math.pi, abs=1e-8)


def _fold_problem(mu):
    """r' = r (mu + 2 r^2 - r^4), theta' = 1 in the plane (x, y): cycles at r^2 = 1 +- sqrt(1 + mu) for
    -1 < mu < 0 (the outer one stable), none below the fold mu = -1; the origin an equilibrium ON the section y = 0."""
    def field(t, X):
        X = np.asarray(X, dtype=float)
        r2 = X[..., 0] ** 2 + X[..., 1] ** 2
        g = mu + 2 * r2 - r2 ** 2
        out = np.empty_like(X)
        out[..., 0] = X[..., 0] * g - X[..., 1]
        out[..., 1] = X[..., 1] * g + X[..., 0]
        return out

    return PeriodicProblem(field=field, section=lambda X: np.asarray(X)[..., 1])


def test_reference_orbit_follows_the_branch_and_says_when_there_is_none():
    """Inside the fold the outer cycle is found to its closed form; beyond it (mu = -1.05) no orbit: None, and the
    note says what is judged instead (a step fails, or the shooting closes on the equilibrium, which is refused)."""
    r_of = lambda mu: math.sqrt(1 + math.sqrt(1 + mu))  # noqa: E731
    x0, period, note = reference_orbit(_fold_problem, -0.9, np.array([r_of(-0.9), 0.0]), 2 * math.pi, -0.95)
    assert x0 is not None
    np.testing.assert_allclose(x0, [r_of(-0.95), 0.0], atol=1e-8)
    assert period == pytest.approx(2 * math.pi, abs=1e-8)
    x0, period, note = reference_orbit(_fold_problem, -0.9, np.array([r_of(-0.9), 0.0]), 2 * math.pi, -1.05)
    assert x0 is None and math.isnan(period) and "consecutive returns" in note, note


@pytest.mark.parametrize("s", [4, 8])
def test_verification_against_the_orbit_reads_the_envelope(s):
    """Measured from the orbit: decaying -> converges, growing -> does not, decided; the start's distance is
    the start's; the window maxima are those of |Phi^j y0|_inf (the closed form)."""
    window = oscillation_window(np.exp(2 * math.pi * complex(-A, B)))
    phi = expm(2 * math.pi * _generator(-A, s))
    for sign, expected in ((-1, True), (+1, False)):
        for ph in PHASES:
            x = _start(s, ph)
            chk = verify_orbit_convergence(_problem(sign * A, s), x, 2 * math.pi, window=window, rtol=1e-11, atol=1e-13,
                                           reference=ORBIT)
            assert chk.decided and chk.converged is expected, chk.evidence
            assert chk.measured_from == FROM_ORBIT and chk.start == pytest.approx(np.max(np.abs(x[2:])), rel=1e-12)
            assert "from the orbit at the value" in chk.evidence
            if sign < 0:
                y, r = x[2:], [np.max(np.abs(x[2:]))]
                for _ in range(chk.laps):
                    y = phi @ y
                    r.append(np.max(np.abs(y)))
                assert chk.first == pytest.approx(max(r[:window]), rel=1e-6)
                assert chk.last == pytest.approx(max(r[-window:]), rel=1e-6)


def test_against_the_orbit_a_run_on_another_cycle_does_not_converge_even_without_the_departure_test():
    """The pitchfork: measured from z = 0, the run that settles on z = sqrt(a) stays 0.55 away: never converges;
    the departure test names it; without it the run is undecided (the consecutive-return trend read 'converges')."""
    from mmctl.analysis import margins

    x, ref = np.array([0.0, 1e-6, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 0.0])
    chk = verify_orbit_convergence(_pitchfork_problem(0.3), x, 2 * math.pi, window=8, laps=16, reference=ref)
    assert chk.decided and not chk.converged and "left the orbit's neighbourhood" in chk.evidence
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(margins, "DEPARTURE", math.inf)
        wide = verify_orbit_convergence(_pitchfork_problem(0.3), x, 2 * math.pi, window=8, laps=16, laps_max=32,
                                        reference=ref)
    assert not wide.converged and wide.last == pytest.approx(math.sqrt(0.3), rel=1e-6)
    ok = verify_orbit_convergence(_pitchfork_problem(-0.1), np.array([0.0, 1e-3, 1.0, 0.0]), 2 * math.pi, reference=ref)
    assert ok.decided and ok.converged and ok.measured_from == FROM_ORBIT


def test_against_the_orbit_a_jump_and_wander_does_not_converge():
    """The rate-limited loop's 1.05x delay run (d = 0.0569861 s), measured: it starts 1e-4 from the Padé-8 orbit at
    d, is 0.716 away at the first return and wanders 0.9-13 away.  Between consecutive returns it is undecided
    (13.4 -> 6.6 over the first 16 laps; 64 laps did not settle it either); from the orbit it left the
    neighbourhood (decided, does not converge)."""
    from mmctl.analysis.margins import _judge

    from_orbit = np.array([1e-4, 0.716, 6.901, 6.482, 5.604, 5.351, 4.567, 4.218, 3.53, 3.084, 2.494, 1.95, 1.458, 0.9,
                           0.962, 1.061, 1.104])
    consecutive = np.array([0.716, 7.617, 13.383, 12.086, 10.955, 9.918, 8.785, 7.748, 6.614, 5.578, 4.444, 3.408,
                            2.274, 1.862, 2.023, 2.165])
    old = _judge(consecutive, 16, 16, 8, 2.0, "run")
    assert not old.decided and old.measured_from == FROM_RETURNS
    chk = _judge(from_orbit, 16, 16, 8, 2.0, "run", reference=True, floor=1e-7)
    assert chk.decided and not chk.converged and chk.measured_from == FROM_ORBIT and chk.start == 1e-4
    assert "left the orbit's neighbourhood" in chk.evidence and "return 2" in chk.evidence


def test_at_the_floor_the_noise_does_not_hold_the_verdict():
    """Measured: the 0.95x delay run reaches the Padé orbit in 5 laps and then sits at 1e-11..8e-9 (integration noise):
    windows at or below the floor count as contracted; with a floor below the noise the same run stays undecided."""
    from mmctl.analysis.margins import _judge

    r = np.concatenate([[1e-4, 1.36e-4, 2.9e-7, 9.9e-8], np.tile([4e-11, 7.97e-9, 5e-10, 1.2e-9], 4)])
    assert r[-8:].max() >= r[-16:-8].max()  # the last window is not below the previous one
    chk = _judge(r, 16, 16, 8, 2.0, "run", reference=True, floor=1e-7)
    assert chk.decided and chk.converged and "accuracy" in chk.evidence
    assert not _judge(r, 16, 16, 8, 2.0, "run", reference=True, floor=1e-12).decided
    # a floor does not make a run that never came near converge
    assert not _judge(np.full(17, 5e-8), 16, 16, 8, 2.0, "run", reference=True, floor=1e-7).converged


def test_a_bad_reference_or_floor_names_the_field():
    with pytest.raises(MmctlInputError) as err:
        verify_orbit_convergence(_problem(-A, 4), _start(4, 0.6), 2 * math.pi, reference=np.zeros(3))
    assert err.value.field == "reference"
    with pytest.raises(MmctlInputError) as err:
        verify_orbit_convergence(_problem(-A, 4), _start(4, 0.6), 2 * math.pi, reference=ORBIT, floor=0.0)
    assert err.value.field == "floor"
    with pytest.raises(MmctlInputError) as err:
        MarginOptions(perturbation=-1.0)
    assert err.value.field == "margins.perturbation"
    for steps in (0, 2.5, True):
        with pytest.raises(MmctlInputError) as err:
            reference_orbit(lambda a: _problem(a, 4), -A, ORBIT, 2 * math.pi, +A, steps=steps)
        assert err.value.field == "steps"
    assert verify_orbit_convergence(_problem(-A, 4), _start(4, 0.6), 2 * math.pi, window=5).measured_from == FROM_RETURNS


def _torus_problem(a, omega=0.9):
    """Phase theta' = 1 and z' = (a + i omega) z - |z|^2 z: for a > 0 the orbit z = 0 is unstable (|mu| = e^{2 pi a})
    and runs settle on the invariant torus |z| = sqrt(a) around it (past a torus boundary); for a < 0 they contract
    to z = 0 by e^{2 pi a} per lap.  (c, s) turns with the phase (steps shorter than a lap)."""
    def field(t, X):
        X = np.asarray(X, dtype=float)
        zr, zi = X[..., 1], X[..., 2]
        r2 = zr ** 2 + zi ** 2
        out = np.empty_like(X)
        out[..., 0] = 1.0
        out[..., 1] = (a - r2) * zr - omega * zi
        out[..., 2] = (a - r2) * zi + omega * zr
        out[..., 3] = -X[..., 4]
        out[..., 4] = X[..., 3]
        return out

    return PeriodicProblem(field=field, section=lambda X: np.sin(np.asarray(X)[..., 0]),
                           shift=np.array([2 * math.pi, 0.0, 0.0, 0.0, 0.0]))


def test_a_run_that_settles_on_an_invariant_torus_does_not_converge():
    """Outside a torus boundary the runs settle on the ring |z| = 0.1 around the unstable orbit: they fall once and
    then sit there; the fall must go on over the run's second half too, so none converges (undecided at laps_max);
    a genuine slow contraction (|mu| = 0.94 per lap) still converges.  (Found in review: the rule without the
    second-half condition called 34 of 36 such runs converging.)"""
    ref = np.array([0.0, 0.0, 0.0, 1.0, 0.0])
    window = oscillation_window(np.exp(2 * math.pi * complex(-0.01, 0.9)))
    for r0 in (0.3, 0.5, 1.0):
        for ph in np.linspace(0.0, 2 * math.pi, 4, endpoint=False):
            x = np.array([0.0, r0 * math.cos(ph), r0 * math.sin(ph), 1.0, 0.0])
            chk = verify_orbit_convergence(_torus_problem(0.01), x, 2 * math.pi, window=window, reference=ref)
            assert not chk.converged, chk.evidence
            assert chk.last == pytest.approx(0.1, rel=0.05)  # it sits on the ring
    ok = verify_orbit_convergence(_torus_problem(-0.01), np.array([0.0, 0.3, 0.0, 1.0, 0.0]), 2 * math.pi, window=window,
                                  reference=ref)
    assert ok.decided and ok.converged, ok.evidence


def test_off_branch_refuses_a_jump_to_another_cycle():
    """The secant rule of reference_orbit: a smooth branch passes, a jump (another cycle) does not."""
    from mmctl.analysis.margins import _off_branch

    shift = np.zeros(2)
    prev = [np.array([0.0, 1.0]), np.array([0.1, 1.0])]
    assert _off_branch(prev[:1], np.array([9.0, 9.0]), shift, 0.5, 1e-9) == ""  # no secant yet
    assert _off_branch(prev, np.array([0.21, 1.0]), shift, 0.5, 1e-9) == ""
    assert "another cycle" in _off_branch(prev, np.array([0.5, 1.0]), shift, 0.5, 1e-9)
