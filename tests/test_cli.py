"""The mmctl command line: listing, printing, simulating, and bad input (exit 2, one line)."""

import subprocess
import sys
import tomllib

import pandas as pd
import pytest

from mmctl.cli import main
from mmctl.scenario import load_scenario, scenario_to_toml

REQUIRED_TS = "t theta1 theta2 xb yb thetah dtheta1 dtheta2 v dthetah y1 y2 y3 y4 xi1 xi2 eta1 eta2 lambda_star dist u1 u2 u3 u4".split()
REQUIRED_METRICS = "e_pf final_dist max_abs_u winding min_abs_det status".split()


def test_scenarios_lists_bundled(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "fig-3.2-known-circle" in out and "table-3.1-ic5-pf2" in out


def test_scenario_prints_full_toml_that_loads_back(capsys, tmp_path):
    assert main(["scenario", "fig-3.4-known-ellipse-pf1", "--set", "robot.l1=0.7"]) == 0
    text = capsys.readouterr().out
    data = tomllib.loads(text)
    assert data["robot"]["l1"] == 0.7 and "rtol" in data["sim"]
    f = tmp_path / "copy.toml"
    f.write_text(text)
    assert load_scenario(f).robot.l1 == 0.7


def test_simulate_writes_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "fig-3.2-known-circle", "--set", "sim.t_final=4.0", "--out", str(out)])
    assert rc == 0
    ts = pd.read_csv(out / "timeseries.csv")
    assert set(REQUIRED_TS) <= set(ts.columns)
    assert ts["t"].iloc[-1] == pytest.approx(4.0)
    metrics = pd.read_csv(out / "metrics.csv")
    assert set(REQUIRED_METRICS) <= set(metrics.columns) and len(metrics) == 1
    svg = (out / "trajectory.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    assert "final dist" in capsys.readouterr().out


def _bad(tmp_path, text):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    return str(f)


BASE = load_scenario("fig-3.2-known-circle")


def _base_text():
    return scenario_to_toml(BASE)


MALFORMED = {
    "malformed-toml": (lambda: "name = \n[robot", "bad.toml"),
    "unknown-top-level": (lambda: _base_text() + "\nbogus = 1\n", "bogus"),
    "unknown-robot-key": (lambda: _base_text().replace("[robot]\n", "[robot]\nlength = 2.0\n"), "robot.length"),
    "negative-l1": (lambda: _base_text().replace("l1 = 1.0", "l1 = -1.0", 1), "robot.l1"),
    "nan-in-q": (lambda: _base_text().replace("q = [0.0,", "q = [nan,", 1), "initial.q"),
    "short-q": (lambda: _base_text().replace("q = [0.0, ", "q = [", 1), "initial.q"),
    "bool-radius": (lambda: _base_text().replace("radius = 1.9", "radius = true"), "path.radius"),
    "unknown-path-kind": (lambda: _base_text().replace('kind = "circle"', 'kind = "hexagon"'), "path.kind"),
    "bad-rtol": (lambda: _base_text().replace("rtol = 1e-09", "rtol = 0.0"), "sim.rtol"),
    "unstable-gains": (lambda: _base_text().replace("F_t = [-25.0, -10.0]", "F_t = [25.0, 10.0]"), "gains.F_t"),
    "literal-zeta-matrix": (lambda: _base_text().replace("F_zeta = [-9.0, -6.0]", "F_zeta = [[-9.0, -6.0, 0.0, 0.0], [0.0, 0.0, -9.0, -6.0]]"), "gains.F_zeta"),
    "negative-mass-controller": (lambda: _base_text().replace("[controller_robot]\n", "[controller_robot]\nmb_unused = 1\n"), "controller_robot"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_scenario_exit_2_names_field(case, tmp_path, capsys):
    make, field = MALFORMED[case]
    text = make()
    assert text != _base_text() or case == "malformed-toml", "the mutation did not apply"
    rc = main(["simulate", _bad(tmp_path, text), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert field in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "o" / "timeseries.csv").exists()


@pytest.mark.parametrize(
    "argv,field",
    [
        (["simulate", "no-such-scenario", "--out", "x"], "no-such-scenario"),
        (["simulate", "fig-3.2-known-circle", "--set", "robot.l9=1", "--out", "x"], "robot.l9"),
        (["simulate", "fig-3.2-known-circle", "--set", "robotl1", "--out", "x"], "robotl1"),
        (["simulate", "fig-3.2-known-circle", "--set", "initial.q=[0,0,-2,0,0]", "--out", "x"], "initial"),
        (["simulate", "fig-3.2-known-circle", "--set", "sim.t_final=1e6", "--out", "x"], "sim.dt_output"),
    ],
)
def test_bad_cli_input_exit_2(argv, field, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and field in err and "Traceback" not in err


def test_console_script_bad_input_has_no_traceback(tmp_path):
    bad = _bad(tmp_path, _base_text().replace("radius = 1.9", "radius = -1.9"))
    proc = subprocess.run([sys.executable, "-m", "mmctl.cli", "simulate", bad, "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "path.radius" in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0
