"""The Robustness section of ``mmctl report`` and the ``min_gain_margin`` requirement (issue 12)."""

import math

import numpy as np
import pandas as pd
import pytest

from mmctl.cli import main
from mmctl.errors import MmctlInputError
from mmctl.report.requirements import Measurements, evaluate_requirements
from mmctl.report.review import ReviewOptions, gain_margin_measurement, review
from mmctl.report.verify import parse_report
from mmctl.scenario import RequirementsSection, load_scenario


def _measurements(**kw):
    t = np.linspace(0, 5, 51)
    base = dict(status="completed", reason="", t_end=5.0, t_final=5.0, time=t, dist=np.exp(-3 * t),
                max_abs_u=(1.0, 2.0, 3.0, 4.0), min_singular_distance=1.0, disk_margins={"xi": 1.4},
                orbit_stable=None, why={"orbit": "n/a", "gain_margin": "robustness analysis not applicable: switched off"})
    base.update(kw)
    return Measurements(**base)


def _gm(lower=0.3, upper=5.0, lower_bounded=True, upper_bounded=False, verified=True):
    return {"lower": lower, "upper": upper, "lower_bounded": lower_bounded, "upper_bounded": upper_bounded,
            "verified": verified, "lower_type": "fold" if lower_bounded else "none in range",
            "upper_type": "torus" if upper_bounded else "none in range"}


def test_min_gain_margin_rule():
    def row(x, gm):
        table = evaluate_requirements(RequirementsSection(min_gain_margin=x), _measurements(gain_margin=gm))
        return table.set_index("requirement").loc["min_gain_margin"]

    # interval (0.3, > 5): g = min(5, 1/0.3) = 3.33: [1/2, 2] inside, [1/4, 4] not (1/4 < 0.3)
    r = row(2.0, _gm())
    assert r["status"] == "pass" and r["value"] == pytest.approx(1 / 0.3) and r["limit"] == 2.0
    assert row(4.0, _gm())["status"] == "fail"
    # the upper end limits: (0.1, 1.5 torus) -> g = 1.5
    r = row(2.0, _gm(lower=0.1, upper=1.5, upper_bounded=True))
    assert r["status"] == "fail" and r["value"] == pytest.approx(1.5)
    # strict containment: a loss exactly at 1/x fails
    assert row(2.0, _gm(lower=0.5))["status"] == "fail"
    # a margin whose verification runs disagree cannot be shown: fails, says why
    r = row(2.0, _gm(verified=False))
    assert r["status"] == "fail" and "verification" in r["note"]
    # not measured: fails with the reason
    r = row(2.0, None)
    assert r["status"] == "fail" and r["measured"] == "not available" and "switched off" in r["note"]
    # not required and not measured: no row (the table is unchanged for scenarios that do not ask)
    assert "min_gain_margin" not in set(evaluate_requirements(None, _measurements())["requirement"])
    # measured but not required: shown for information
    table = evaluate_requirements(None, _measurements(gain_margin=_gm())).set_index("requirement")
    assert table.loc["min_gain_margin", "status"] == "not required"


def test_min_delay_margin_rule():
    def row(x, dm):
        table = evaluate_requirements(RequirementsSection(min_delay_margin=x), _measurements(delay_margin=dm))
        return table.set_index("requirement").loc["min_delay_margin"]

    dm = {"margin": 0.05, "bounded": True, "type": "torus", "verified": True, "linear": 0.0561}
    r = row(0.04, dm)
    assert r["status"] == "pass" and r["value"] == pytest.approx(0.05) and r["unit"] == "s"
    assert row(0.06, dm)["status"] == "fail"
    assert row(0.05, dm)["status"] == "fail"  # strict
    r = row(0.04, {**dm, "verified": False})
    assert r["status"] == "fail" and "delay-differential" in r["note"]
    r = row(0.04, None)
    assert r["status"] == "fail" and r["measured"] == "not available"
    assert row(0.04, {**dm, "margin": float("nan"), "bounded": False})["status"] == "pass"  # no loss in range
    assert "min_delay_margin" not in set(evaluate_requirements(None, _measurements())["requirement"])
    assert load_scenario("orbit-circle-l0.5", ["requirements.min_delay_margin=0.03"]).requirements.min_delay_margin == 0.03
    for bad in ("0", "-0.1", "nan"):
        with pytest.raises(MmctlInputError, match="requirements.min_delay_margin"):
            load_scenario("orbit-circle-l0.5", [f"requirements.min_delay_margin={bad}"])


def test_delay_margin_measurement_reads_the_input_row():
    from mmctl.report.review import delay_margin_measurement

    frame = pd.DataFrame([{"insertion_point": "linearized", "delay_margin": 0.0561, "type": "torus", "verified": True, "linear_min_delay_margin": 0.0561},
                          {"insertion_point": "input", "delay_margin": 0.05, "type": "torus", "verified": False, "linear_min_delay_margin": 0.0561}])
    dm = delay_margin_measurement(frame)
    assert dm["margin"] == 0.05 and dm["bounded"] and not dm["verified"] and dm["linear"] == 0.0561
    assert delay_margin_measurement(frame.iloc[:1]) is None


def test_gain_margin_measurement_reads_the_all_channel_row():
    frame = pd.DataFrame([
        {"quantity": "input gain", "channel": "u1", "lower": 0.5, "upper": 2.0, "lower_bounded": True, "upper_bounded": True,
         "verified": True, "lower_type": "fold", "upper_type": "fold"},
        {"quantity": "input gain", "channel": "all", "lower": 0.25, "upper": 5.0, "lower_bounded": True,
         "upper_bounded": False, "verified": True, "lower_type": "torus", "upper_type": "none in range"},
    ])
    gm = gain_margin_measurement(frame)
    assert gm["lower"] == 0.25 and gm["upper"] == 5.0 and not gm["upper_bounded"]
    assert gain_margin_measurement(frame.iloc[:1]) is None


def test_min_gain_margin_is_validated():
    assert load_scenario("orbit-circle-l0.5", ["requirements.min_gain_margin=2"]).requirements.min_gain_margin == 2.0
    with pytest.raises(MmctlInputError, match="requirements.min_gain_margin"):
        load_scenario("orbit-circle-l0.5", ["requirements.min_gain_margin=1.0"])
    with pytest.raises(MmctlInputError, match="--robustness"):
        ReviewOptions(robustness="yes")
    with pytest.raises(MmctlInputError, match="--robustness-mismatch"):
        ReviewOptions(robustness_mismatch=("l3",))


def test_required_gain_margin_with_robustness_off_fails():
    s = load_scenario("orbit-circle-l0.5", ["requirements.min_gain_margin=2", "sim.t_final=2"])
    rv = review(s, options=ReviewOptions(orbit="off", zero_dynamics=False, robustness="off"))
    assert rv.sections["robustness"].status == "not applicable"
    row = rv.requirements.set_index("requirement").loc["min_gain_margin"]
    assert row["status"] == "fail" and row["measured"] == "not available" and "switched off" in row["note"]
    assert "min_gain_margin" in rv.failed
    assert "robustness_margins.csv" not in rv.frames


@pytest.mark.slow
def test_report_robustness_section(tmp_path, capsys):
    out = tmp_path / "r"
    rc = main(["report", "orbit-circle-l0.5", "--out", str(out), "--quiet", "--set", "requirements.min_gain_margin=1.5"])
    margins = pd.read_csv(out / "robustness_margins.csv")
    verification = pd.read_csv(out / "robustness_verification.csv")
    req = pd.read_csv(out / "requirements.csv").set_index("requirement")
    (gm,) = margins[(margins["quantity"] == "input gain") & (margins["channel"] == "all")].itertuples()
    # the requirement is evaluated from the margins table, by the documented rule
    g = min(gm.upper, 1.0 / gm.lower)
    assert req.loc["min_gain_margin", "value"] == pytest.approx(g, rel=1e-9)
    expected = "pass" if (g > 1.5 and gm.verified) else "fail"
    assert req.loc["min_gain_margin", "status"] == expected
    assert rc == (0 if not (req["status"] == "fail").any() else 3)
    # every bounded end has its two verification runs, and they agree with the margin
    n_bounded = int(gm.lower_bounded) + int(gm.upper_bounded)
    gain_runs = verification[verification["quantity"] == "input gain"]
    assert len(gain_runs) == 2 * n_bounded
    assert gain_runs["agrees"].all() == bool(gm.verified)
    # the input delay margins (both insertion points), each with its two delay-differential runs
    delays = pd.read_csv(out / "robustness_delay.csv").set_index("insertion_point")
    assert set(delays.index) == {"input", "linearized"}
    assert delays.loc["linearized", "ratio_to_linear"] == pytest.approx(1.0, rel=1e-2)
    assert len(verification[verification["quantity"] == "input delay"]) == 4
    assert req.loc["min_delay_margin", "status"] == "not required"
    report = parse_report(out / "index.html")
    html = (out / "index.html").read_text(encoding="utf-8")
    assert 'id="robustness"' in html and 'id="table-robustness-margins"' in html and 'id="table-robustness-verification"' in html
    # the stability chart (both branches of the all-channel gain) and the verification runs lap by lap, in that section
    branches = pd.read_csv(out / "robustness_continuation.csv")
    assert list(dict.fromkeys(branches["branch"])) == ["lower", "upper"]
    lower, upper = (branches[branches["branch"] == b] for b in ("lower", "upper"))
    # each continuation moved away from k = 1 (no fold on this orbit): the lower one reversed ends at 1, the upper starts there
    assert lower["point"].is_monotonic_decreasing and lower["parameter"].is_monotonic_increasing
    assert upper["point"].is_monotonic_increasing and upper["parameter"].is_monotonic_increasing
    assert lower["parameter"].iloc[-1] == upper["parameter"].iloc[0] == pytest.approx(1.0, abs=1e-12)
    assert lower["parameter"].iloc[0] <= gm.lower
    laps = pd.read_csv(out / "robustness_verification_returns.csv")
    assert len(laps.groupby(["quantity", "channel", "bound", "factor"])) == len(verification)
    section = html[html.index('<section id="robustness">'):html.index('<section id="provenance">')]
    for fid in ("fig-robustness-stability", "fig-robustness-verification"):
        assert f'<figure id="{fid}"' in section and report.figures[fid]["svg"]
        assert (out / f"{fid}.svg").is_file() and (out / f"{fid}.png").is_file()


def test_a_rate_limited_loop_takes_the_delay_at_the_input_only():
    """The report's delay margins on a loop with actuator dynamics: the physical input only (the linearized point is
    refused there, naming delay.point); on the plain loop both."""
    from mmctl.analysis.margins import delay_insertion_points, delay_margins
    from mmctl.run import run_scenario

    rl = run_scenario(load_scenario("orbit-circle-l0.5-rate-limit", ["sim.t_final=0.1"]))
    plain = run_scenario(load_scenario("orbit-circle-l0.5", ["sim.t_final=0.1"]))
    assert delay_insertion_points(rl.loop) == ("input",)
    assert delay_insertion_points(plain.loop) == ("input", "linearized")
    with pytest.raises(MmctlInputError) as err:
        delay_margins(rl.loop, rl.x0, point="linearized")
    assert err.value.field == "delay.point"


@pytest.mark.slow
def test_report_robustness_section_on_a_rate_limited_loop(monkeypatch):
    """The Robustness section runs on the rate-limited loop (it failed there, taking the linearized delay point):
    the all-channel gain margin and the input delay margin (before the limiter), each verified."""
    from mmctl.report.review import _robustness
    from mmctl.run import run_scenario

    monkeypatch.setenv("MMCTL_ENGINE", "compiled")
    run = run_scenario(load_scenario("orbit-circle-l0.5-rate-limit", ["requirements.min_delay_margin=0.01"]))
    margins, verification, delay, returns, branches, bounds = _robustness(run, ReviewOptions(robustness="on"))
    assert list(delay["insertion_point"]) == ["input"]
    # the limiter's lag adds to the delay: below the linear subsystems' margin (the plain loop's is above it), verified
    assert 0 < delay["delay_margin"].iloc[0] < delay["linear_min_delay_margin"].iloc[0] and delay["verified"].iloc[0]
    gain = margins[(margins["quantity"] == "input gain") & (margins["channel"] == "all")].iloc[0]
    assert 0 < gain["lower"] < 1 and gain["lower_type"] == "torus" and gain["verified"]
    assert verification["agrees"].all() and len(returns) and set(branches["branch"]) == {"lower", "upper"}
