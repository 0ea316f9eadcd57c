"""The ``min_offset_distance`` / ``min_offset_heading`` requirements of ``mmctl report`` (issue 12)."""

import math

import numpy as np
import pandas as pd
import pytest

from mmctl.errors import MmctlInputError
from mmctl.report.requirements import Measurements, evaluate_requirements
from mmctl.report.review import ReviewOptions, offset_margin_measurement, review
from mmctl.scenario import RequirementsSection, load_scenario


def _measurements(**kw):
    t = np.linspace(0, 5, 51)
    base = dict(status="completed", reason="", t_end=5.0, t_final=5.0, time=t, dist=np.exp(-3 * t),
                max_abs_u=(1.0, 2.0, 3.0, 4.0), min_singular_distance=1.0, disk_margins={"xi": 1.4},
                orbit_stable=None, why={"orbit": "n/a", "offsets": "offset margins not applicable: switched off"})
    base.update(kw)
    return Measurements(**base)


def _side(lower=-1.0, upper=0.9, lower_bounded=False, upper_bounded=True, verified=True, search=1.0,
          lower_verified=None, upper_verified=None):
    # each end's flag: as asked, else `verified` on a bounded end (an unbounded end has no verification run)
    lv = (verified and lower_bounded) if lower_verified is None else lower_verified
    uv = (verified and upper_bounded) if upper_verified is None else upper_verified
    return {"lower": lower, "upper": upper, "lower_bounded": lower_bounded, "upper_bounded": upper_bounded,
            "lower_type": "stopped: det" if lower_bounded else f"not lost within [{-search:g}, 0] m",
            "upper_type": "stopped: det" if upper_bounded else f"not lost within [0, {search:g}] m",
            "searched_low": -search, "searched_high": search, "lower_verified": lv, "upper_verified": uv,
            "verified": lv and uv}


def _row(offsets, **req):
    table = evaluate_requirements(RequirementsSection(**req), _measurements(offsets=offsets))
    return table.set_index("requirement")


def test_offset_requirement_rule():
    # inward not lost within 1 m, outward 0.9 m (verified): 0.5 passes, 0.95 fails on the outward side
    r = _row({"distance": _side()}, min_offset_distance=0.5).loc["min_offset_distance"]
    assert r["status"] == "pass" and r["value"] == pytest.approx(0.9) and r["limit"] == 0.5 and r["unit"] == "m"
    assert "inside not lost within -1 m" in r["measured"] and "outside 0.9 m (stopped: det)" in r["measured"]
    assert _row({"distance": _side()}, min_offset_distance=0.95).loc["min_offset_distance", "status"] == "fail"
    # "at least x": a margin equal to x passes
    assert _row({"distance": _side(upper=0.5)}, min_offset_distance=0.5).loc["min_offset_distance", "status"] == "pass"
    # an unbounded side passes only when the searched range reaches x; otherwise not available (fails)
    r = _row({"distance": _side(search=1.0, upper_bounded=False, upper=1.0)}, min_offset_distance=1.5).loc["min_offset_distance"]
    assert r["status"] == "fail" and "does not reach 1.5" in r["note"]
    r = _row({"distance": _side(search=2.0, lower=-2.0, upper=2.0, upper_bounded=False)}, min_offset_distance=1.5)
    assert r.loc["min_offset_distance", "status"] == "pass"
    # a computed margin below x fails even when the other side cannot be decided
    r = _row({"distance": _side(upper=0.2, search=1.0)}, min_offset_distance=1.5).loc["min_offset_distance"]
    assert r["status"] == "fail" and r["value"] == pytest.approx(0.2)
    # a bounded margin whose verification runs disagree is not shown: fails, says why
    r = _row({"distance": _side(verified=False)}, min_offset_distance=0.5).loc["min_offset_distance"]
    assert r["status"] == "fail" and "verification" in r["note"]
    # each side is gated by its OWN verification: a verified inward margin and a disagreeing outward one
    # fail on the outward side only (the note names it); the other way round, the inward side
    both = dict(lower=-0.8, upper=0.9, lower_bounded=True, upper_bounded=True)
    r = _row({"distance": _side(**both, lower_verified=True, upper_verified=False)}, min_offset_distance=0.5).loc["min_offset_distance"]
    assert r["status"] == "fail" and "outside: a verification run" in r["note"] and "inside:" not in r["note"]
    r = _row({"distance": _side(**both, lower_verified=False, upper_verified=True)}, min_offset_distance=0.5).loc["min_offset_distance"]
    assert r["status"] == "fail" and "inside: a verification run" in r["note"] and "outside:" not in r["note"]
    assert _row({"distance": _side(**both)}, min_offset_distance=0.5).loc["min_offset_distance", "status"] == "pass"
    # the reference start does not reach: margin 0 on both sides (no verification run): fails
    zero = _side(lower=0.0, upper=0.0, lower_bounded=True, upper_bounded=True, verified=False)
    assert _row({"distance": zero}, min_offset_distance=0.01).loc["min_offset_distance", "status"] == "fail"
    # the heading is gated in both directions, in rad
    head = {"heading": _side(lower=-0.342, upper=math.pi, lower_bounded=True, upper_bounded=False, search=math.pi)}
    r = _row(head, min_offset_heading=0.3).loc["min_offset_heading"]
    assert r["status"] == "pass" and r["unit"] == "rad" and "clockwise -0.342 rad" in r["measured"]
    assert _row(head, min_offset_heading=0.5).loc["min_offset_heading", "status"] == "fail"
    # not measured: fails with the reason
    r = _row(None, min_offset_heading=0.5).loc["min_offset_heading"]
    assert r["status"] == "fail" and r["measured"] == "not available" and "switched off" in r["note"]
    # neither required nor measured: no rows; measured, not required: shown for information
    assert not {"min_offset_distance", "min_offset_heading"} & set(evaluate_requirements(None, _measurements())["requirement"])
    t = evaluate_requirements(None, _measurements(offsets={"distance": _side()})).set_index("requirement")
    assert t.loc["min_offset_distance", "status"] == "not required" and "min_offset_heading" not in t.index


@pytest.mark.parametrize("override, message", [
    ("requirements.min_offset_distance=-0.1", "must be > 0"),
    ("requirements.min_offset_distance=0", "must be > 0"),
    ("requirements.min_offset_distance=nan", "finite|nan|NaN"),
    ("requirements.min_offset_distance='1'", "expected a number|str"),
    ("requirements.min_offset_heading=4.0", "must be <= 3.14159"),
    ("requirements.min_offset_heading=-1", "must be > 0"),
    ("requirements.min_offset_heading=true", "bool|number"),
])
def test_offset_requirements_are_validated(override, message):
    field = override.split("=")[0]
    with pytest.raises(MmctlInputError, match=message) as info:
        load_scenario("orbit-circle-l0.5", [override])
    assert info.value.field == field


def test_offset_requirements_round_trip():
    s = load_scenario("orbit-circle-l0.5", ["requirements.min_offset_distance=0.5", "requirements.min_offset_heading=1"])
    assert s.requirements.min_offset_distance == 0.5 and s.requirements.min_offset_heading == 1.0
    from mmctl.scenario import parse_scenario, scenario_to_toml
    import tomllib

    assert parse_scenario(tomllib.loads(scenario_to_toml(s))).requirements == s.requirements


def _report(*overrides, robustness="auto"):
    s = load_scenario("orbit-circle-l0.5", ["actuators.u_max=20", "sim.t_final=4", *overrides])
    return review(s, options=ReviewOptions(orbit="off", zero_dynamics=False, robustness=robustness))


def test_required_offsets_run_and_gate_on_computed_margins():
    # u_max = 20 on orbit-circle-l0.5 (4 s runs): outward lost at ~0.90 m (det), inward and heading not lost in range
    rv = _report("requirements.min_offset_distance=0.5", "requirements.min_offset_heading=0.5")
    assert rv.sections["robustness_offsets"].ok and rv.sections["robustness"].status == "not applicable"
    frame = rv.frames["robustness_offsets.csv"]
    om = offset_margin_measurement(frame)
    assert om["distance"]["upper_bounded"] and 0.85 < om["distance"]["upper"] < 0.95 and om["distance"]["upper_verified"]
    req = rv.requirements.set_index("requirement")
    assert req.loc["min_offset_distance", "status"] == "pass"
    assert req.loc["min_offset_distance", "value"] == pytest.approx(om["distance"]["upper"])
    assert req.loc["min_offset_heading", "status"] == "pass"
    # the verification runs the pass relies on are in the report's runs frame and agree
    runs = rv.frames["robustness_offset_runs.csv"]
    ver = runs[(runs["quantity"] == "distance") & (runs["role"] == "verification")]
    assert len(ver) == 2 and ver["agrees"].astype(bool).all()
    assert not rv.failed or set(rv.failed).isdisjoint({"min_offset_distance", "min_offset_heading"})


def test_required_offset_above_the_margin_fails_and_widens_the_search():
    # 1.5 m: the search is widened to 1.5 m on each side so that the gate decides on computed runs
    rv = _report("requirements.min_offset_distance=1.5")
    frame = rv.frames["robustness_offsets.csv"]
    dist = frame[frame["quantity"] == "initial distance"].iloc[0]
    assert dist["searched_low"] == -1.5 and dist["searched_high"] == 1.5
    row = rv.requirements.set_index("requirement").loc["min_offset_distance"]
    assert row["status"] == "fail" and "min_offset_distance" in rv.failed
    assert row["value"] == pytest.approx(min(-dist["lower"], dist["upper"]))


def test_required_offsets_without_limits_run_on_the_ideal_loop():
    # no [actuators]: the exactly linearized loop reaches the path from the whole searched range
    s = load_scenario("orbit-circle-l0.5", ["sim.t_final=3", "requirements.min_offset_distance=0.3"])
    rv = review(s, options=ReviewOptions(orbit="off", zero_dynamics=False))
    assert rv.sections["robustness_offsets"].ok
    row = rv.requirements.set_index("requirement").loc["min_offset_distance"]
    assert row["status"] == "pass" and "not lost within" in row["measured"]


def test_required_offsets_with_robustness_off_fail():
    rv = _report("requirements.min_offset_heading=0.5", robustness="off")
    assert rv.sections["robustness_offsets"].status == "not applicable"
    row = rv.requirements.set_index("requirement").loc["min_offset_heading"]
    assert row["status"] == "fail" and row["measured"] == "not available" and "min_offset_heading" in rv.failed


def test_cli_report_exit_code_follows_the_offset_requirement(tmp_path):
    from mmctl.cli import main

    common = ["report", "orbit-circle-l0.5", "--quiet", "--orbit", "off", "--set", "actuators.u_max=20", "--set", "sim.t_final=4"]
    # the scenario's own run (1.9 m outside) stops: other requirements fail too, so compare the offset rows
    main(common + ["--set", "requirements.min_offset_distance=0.95", "--out", str(tmp_path / "a")])
    req = pd.read_csv(tmp_path / "a" / "requirements.csv").set_index("requirement")
    assert req.loc["min_offset_distance", "status"] == "fail"
    html = (tmp_path / "a" / "index.html").read_text(encoding="utf-8")
    assert "min_offset_distance" in html and 'id="table-robustness-offsets"' in html
