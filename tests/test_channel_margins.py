"""Per-channel input gain margins (mmctl.analysis.margins.gain_margins, one channel scaled; issue 12).

The independent check: on orbit-circle-l0.5 the base's turning torque u4 is zero on the orbit
(the arm straight, the base towed like a trailer: saturation.csv's peak |u4| is ~3e-11), so
scaling u4 by k leaves the ORBIT unchanged for every k (it stays a solution, period 2 pi) and
only its stability depends on k.  The monodromy matrix is then computed on the nominal orbit by
central finite differences of the flow (not the variational equations the continuation uses)
and its multipliers checked against the margin: a complex pair outside the unit circle below
the lower margin (a torus), inside above it.
"""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp

from mmctl.analysis.margins import MarginOptions, gain_margins, orbit_input_peaks
from mmctl.analysis.orbits import OrbitSpace, analyze_orbit
from mmctl.cli import main
from mmctl.closedloop import Actuator
from mmctl.run import run_scenario
from mmctl.scenario import load_scenario


@pytest.fixture(scope="module")
def nominal():
    run = run_scenario(load_scenario("orbit-circle-l0.5"))
    return run, analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options)


def _loop_u4(loop, k):
    return replace(loop, actuator=Actuator(gain=(1.0, 1.0, 1.0, k)))


def _flow(space, x, period):
    sol = solve_ivp(lambda t, y: space.field(t, y), (0.0, period), x, method="DOP853", rtol=1e-11, atol=1e-11)
    return sol.y[:, -1]


def _fd_multipliers(loop, nominal, h=1e-6):
    """Multipliers of the nominal orbit under ``loop``: eigenvalues of the central-difference Jacobian of the flow."""
    space = OrbitSpace.from_loop(loop, nominal.space.template)
    x0, T = nominal.x0, nominal.period
    n = x0.size
    M = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        M[:, j] = (_flow(space, x0 + e, T) - _flow(space, x0 - e, T)) / (2 * h)
    mu = np.linalg.eigvals(M)
    transverse = np.delete(mu, np.argmin(np.abs(mu - 1.0)))  # drop the trivial multiplier
    return space, transverse


def test_u4_vanishes_on_the_orbit_so_the_orbit_does_not_depend_on_its_gain(nominal):
    run, orbit = nominal
    peaks = orbit_input_peaks(run.loop, orbit, samples=256)
    assert peaks[3] < 1e-8 < peaks[:3].min()
    for k in (0.3, 3.0):
        space = OrbitSpace.from_loop(_loop_u4(run.loop, k), orbit.space.template)
        xT = _flow(space, orbit.x0, orbit.period)
        turns = np.round((xT - orbit.x0) / np.where(space.angle_period > 0, space.angle_period, 1.0))
        np.testing.assert_allclose(xT - turns * space.angle_period, orbit.x0, atol=1e-9)


def test_cli_per_channel_margin_small_range(tmp_path, capsys):
    # --channels 4: the u4 margin alone, reachable from the CLI; in [0.9, 1.1] the orbit is not lost
    out = tmp_path / "o"
    assert main(["margins", "orbit-circle-l0.5", "--channels", "4", "--gain-range", "0.9,1.1", "--offsets", "off", "--delay", "none",
                 "--out", str(out)]) == 0
    m = pd.read_csv(out / "margins.csv")
    assert m["channel"].tolist() == ["u4"] and m["quantity"].tolist() == ["input gain"]
    assert not m["lower_bounded"].iloc[0] and not m["upper_bounded"].iloc[0]
    assert m["lower"].iloc[0] == 0.9 and m["upper"].iloc[0] == 1.1 and m["lower_type"].iloc[0] == "none in range"
    for bound in ("lower", "upper"):
        c = pd.read_csv(out / f"continuation_u4_{bound}.csv")
        # the orbit does not change with the u4 gain: period 2 pi all along
        np.testing.assert_allclose(c["period"], 2 * np.pi, rtol=1e-9)
        assert (c["stability"] == "stable").all()
    assert "input gain [u4]" in capsys.readouterr().out


@pytest.mark.slow
def test_u4_gain_margin_matches_finite_difference_monodromy(nominal):
    run, orbit = nominal
    (m,) = gain_margins(run.loop, run.x0, sim_options=run.options, start=orbit,
                        options=MarginOptions(channels=(3,), gain_range=(0.08, 1.5)))
    assert m.channel == "u4" and m.lower_bounded and 0.08 < m.lower < 1.0 and m.lower_type == "torus"
    assert not m.upper_bounded and m.upper == 1.5
    assert m.verified, [v.evidence for v in m.verification]
    # the branch: the same orbit (period 2 pi) at every k
    for res in m.continuation:
        assert all(abs(pt.period - orbit.period) < 1e-8 for pt in res.points)
    # independent route: finite-difference monodromy on the nominal orbit
    _, below = _fd_multipliers(_loop_u4(run.loop, 0.95 * m.lower), orbit)
    _, above = _fd_multipliers(_loop_u4(run.loop, 1.05 * m.lower), orbit)
    lead_below = below[np.argmax(np.abs(below))]
    lead_above = above[np.argmax(np.abs(above))]
    assert abs(lead_below) > 1.0 and abs(lead_above) < 1.0
    assert abs(lead_below.imag) > 1e-3 and abs(lead_above.imag) > 1e-3  # a complex pair: a torus
    # and the exponents of a stable continuation point: largest transverse real part = log|mu| / T
    pt = m.continuation[0].points[1]
    _, mu = _fd_multipliers(_loop_u4(run.loop, pt.parameter), orbit)
    assert np.log(np.max(np.abs(mu))) / orbit.period == pytest.approx(pt.max_transverse_real, rel=1e-4)
