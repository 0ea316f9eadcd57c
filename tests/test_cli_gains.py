"""`mmctl gains` (mmctl.cli.gains): designs, outputs, error paths (exit 2, one line)."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import control
import numpy as np
import pandas as pd
import pytest

from mmctl.cli import gains as cli_gains
from mmctl.control.linear import Gains, subsystem_matrices, zeta_gain_matrix


def run(capsys, *argv):
    code = cli_gains.main(["gains", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def gains_table(out: str) -> dict:
    return tomllib.loads(out[out.index("[gains]"):])["gains"]


def assert_one_error_line(err: str, start: str):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"mmctl gains: error: {start}"), err


@pytest.mark.parametrize(
    "argv, key, expected",
    [
        (["--subsystem", "xi", "--method", "poles", "--poles=-5,-5"], "F_t", [-25.0, -10.0]),
        (["--subsystem", "xi", "--method", "poles", "--poles", "-9,-9"], "F_t", [-81.0, -18.0]),
        (["--subsystem", "tangential", "--method", "poles", "--poles=-3,-4"], "F_k", [-12.0, -7.0]),
        (["--subsystem", "tangential-velocity", "--method", "poles", "--poles=-28"], "F_k", [-28.0]),
        (["--subsystem", "zeta", "--method", "poles", "--poles=-3,-3"], "F_zeta", [-9.0, -6.0]),
        (["--subsystem", "zeta", "--method", "poles", "--zeta-wn", "1,3"], "F_zeta", [-9.0, -6.0]),
        (["--subsystem", "xi", "--method", "poles", "--poles=-1+1j,-1-1j"], "F_t", [-2.0, -2.0]),
    ],
)
def test_pole_placement(capsys, argv, key, expected):
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    assert gains_table(out) == {key: expected}
    assert "poles:" in out and "PM" in out and "disk" in out and "delay" in out


def test_output_shows_thesis_layout_and_margins(capsys):
    code, out, _ = run(capsys, "--subsystem", "xi", "--method", "poles", "--poles=-5,-5")
    assert code == 0
    assert "F_t = [-25  -10]" in out
    assert "poles: -5, -5" in out
    assert "PM 76.35 deg at 10.29 rad/s" in out and "delay 0.1295 s" in out and "disk 1.414" in out
    assert "2 % settling time: 1.545 s" in out and "peak |v|: 35" in out


def test_lqr(capsys):
    code, out, err = run(capsys, "--subsystem", "tangential", "--method", "lqr", "--Q", "144,25", "--R", "1")
    assert code == 0, err
    K, _, E = control.lqr(*subsystem_matrices("tangential"), np.diag([144.0, 25.0]), np.eye(1))
    np.testing.assert_allclose(gains_table(out)["F_k"], -K[0], rtol=1e-10)
    assert "poles:" in out and "Q = " in out


def test_lmi(capsys):
    code, out, err = run(capsys, "--subsystem", "tangential-velocity", "--method", "lmi", "--vmax", "5", "--box", "2")
    assert code == 0, err
    assert "solver CLARABEL, status optimal" in out and "alpha = 2.5" in out and "certificate P" in out
    assert gains_table(out)["F_k"][0] == pytest.approx(-2.5, rel=1e-3)


def test_lmi_infeasible_exit_2(capsys):
    code, out, err = run(capsys, "--subsystem", "xi", "--method", "lmi", "--vmax", "1", "--box", "1,1", "--alpha-min", "5")
    assert code == 2
    assert_one_error_line(err, "vmax: ")
    assert "input bound" in err and "cannot be met" in err and "0.357" in err


def test_unstable_refused_unless_allowed(capsys):
    code, _, err = run(capsys, "--subsystem", "xi", "--method", "poles", "--poles=5,-5")
    assert code == 2
    assert_one_error_line(err, "poles: ")
    assert "--allow-unstable" in err
    code, out, err = run(capsys, "--subsystem", "xi", "--method", "poles", "--poles=5,-5", "--allow-unstable")
    assert code == 0, err
    table = gains_table(out)
    assert table["F_t"] == [25.0, 0.0] and table["allow_unstable"] is True
    assert "not asymptotically stable" in out


@pytest.mark.parametrize(
    "argv, start",
    [
        (["--subsystem", "xi", "--method", "poles", "--poles=a,b"], "--poles: "),
        (["--subsystem", "xi", "--method", "poles", "--poles=-1,-2,-3"], "poles: "),
        (["--subsystem", "xi", "--method", "poles", "--poles=-1+1j,-1"], "poles: "),
        (["--subsystem", "xi", "--method", "poles", "--poles=-5,-5", "--Q", "1,1"], "--Q: "),
        (["--subsystem", "xi", "--poles=-5,-5"], "--method: "),
        (["--subsystem", "xi", "--method", "poles"], "--poles: "),
        (["--subsystem", "xi", "--method", "lqr", "--Q", "1,1"], "--R: "),
        (["--subsystem", "xi", "--method", "lqr", "--Q", "1,-1", "--R", "1"], "Q: "),
        (["--subsystem", "xi", "--method", "lmi", "--box", "1,1"], "--vmax: "),
        (["--subsystem", "xi", "--method", "poles", "--poles=-5,-5", "--out", "gains.toml"], "--out: "),
        (["--subsystem", "xi", "--method", "poles", "--poles=-5,-5", "--csv", "gains.csv"], "--csv: "),
        (["--subsystem", "xi", "--method", "lmi", "--vmax", "-1", "--box", "1,1"], "vmax: "),
        (["--subsystem", "xi", "--method", "lmi", "--vmax", "1", "--box", "1,1", "--solver", "nope"], "solver: "),
        (["--subsystem", "tangential-velocity", "--method", "poles", "--zeta-wn", "1,3"], "zeta_wn: "),
        (["--subsystem", "xi", "--method", "poles", "--poles=-5,-5", "--box", "1"], "box: "),
        (["--spec", "missing.toml"], "--spec: "),
        (["--subsystem", "xi", "--spec", "x.toml"], ""),
        ([], ""),
        (["--spec", "x.toml", "--poles=-1,-1"], "--poles: "),
        (["--subsystem", "xi", "--method", "poles", "--poles=-5,-5", "--set", "a=1"], "--set: "),
    ],
)
def test_malformed_exit_2(capsys, argv, start):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert_one_error_line(err, start)
    assert out == ""


def test_argparse_errors_exit_2(capsys):
    code, _, err = run(capsys, "--subsystem", "eta")
    assert code == 2 and "invalid choice" in err
    assert cli_gains.main(["gains", "--help"]) == 0


SPEC = """
[xi]
method = "poles"
poles = [-9, -9]

[tangential-velocity]
method = "lqr"
Q = [[784.0]]
R = [[1.0]]

[zeta]
method = "lmi"
vmax = 15
box = [1, 1]
"""


def test_lmi_without_box_uses_the_documented_default_of_ones(capsys):
    code, out, err = run(capsys, "--subsystem", "xi", "--method", "lmi", "--vmax", "5")
    assert code == 0, err
    assert "worst vertex of the box [1, 1]" in out
    code2, out2, _ = run(capsys, "--subsystem", "xi", "--method", "lmi", "--vmax", "5", "--box", "1,1")
    assert gains_table(out) == gains_table(out2)


def test_old_out_file_form_is_refused_with_the_new_form(capsys, tmp_path):
    code, out, err = run(capsys, "--subsystem", "xi", "--method", "poles", "--poles=-5,-5", "--out", str(tmp_path / "g.toml"))
    assert code == 2 and "--out: is a directory now" in err and "gains.toml and gains.csv" in err
    assert not (tmp_path / "g.toml").exists()


def test_solver_warning_becomes_a_stated_caveat():
    # vmax = 0.01 on a unit box makes CLARABEL warn "Solution may be inaccurate" (cvxpy 1.x)
    proc = subprocess.run([sys.executable, "-m", "mmctl.cli", "gains", "--subsystem", "xi", "--method", "lmi",
                           "--vmax", "0.01", "-v"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "UserWarning" not in proc.stderr.replace("warning raised: UserWarning", "")  # only the -v detail line
    if "warning raised: UserWarning: Solution may be inaccurate" not in proc.stderr:
        pytest.skip("this solver version does not warn on this problem")
    assert "caveat: the SDP solver reported 'Solution may be inaccurate'" in proc.stdout
    assert "checked decay rate alpha" in proc.stdout
    quiet = subprocess.run([sys.executable, "-m", "mmctl.cli", "gains", "--subsystem", "xi", "--method", "lmi",
                            "--vmax", "0.01"], capture_output=True, text=True)
    assert quiet.stderr == "" and "caveat:" in quiet.stdout


def test_spec_out_dir(capsys, tmp_path):
    spec = tmp_path / "design.toml"
    spec.write_text(SPEC)
    out_dir = tmp_path / "gains"
    out_toml, out_csv = out_dir / "gains.toml", out_dir / "gains.csv"
    code, out, err = run(capsys, "--spec", str(spec), "--out", str(out_dir))
    assert code == 0, err
    table = tomllib.loads(out_toml.read_text())["gains"]
    assert table["F_t"] == [-81.0, -18.0]
    assert table["F_k"] == [-28.0]
    assert len(table["F_zeta"]) == 2  # per-pair LMI design
    gains = Gains(**table)
    assert gains.tangential_subsystem == "tangential-velocity"
    df = pd.read_csv(out_csv)
    # numeric columns, one per vector entry
    assert list(df.columns[:5]) == ["subsystem", "method", "gains", "F_t_0", "F_t_1"]
    assert all(pd.api.types.is_float_dtype(df[c]) for c in df.columns if c not in ("subsystem", "method", "gains"))
    assert list(df["method"]) == ["poles", "lqr", "lmi"]
    assert df.loc[0, "gains"] == "F_t = [-81  -18]"
    assert df.loc[0, ["F_t_0", "F_t_1"]].tolist() == [-81.0, -18.0] and df.loc[1, "F_k_0"] == pytest.approx(-28.0)
    assert df.loc[0, ["pole_0_real", "pole_1_real"]].tolist() == pytest.approx([-9.0, -9.0])
    np.testing.assert_allclose(df.loc[2, [f"F_zeta_{i}_{j}" for i in range(2) for j in range(4)]].to_numpy(dtype=float),
                               zeta_gain_matrix(table["F_zeta"]).reshape(-1), rtol=1e-10)
    assert f"wrote      {out_dir}/gains.toml, gains.csv, columns.csv, provenance.json, manifest.json" in out
    # The table plugs into a scenario.
    from mmctl import scenario
    sc = scenario.load_scenario("fig-3.7-ellipse-pf2", [f"gains.{k}={v}" for k, v in table.items()])
    np.testing.assert_allclose(sc.gains.F_t, [-81, -18])
    np.testing.assert_allclose(zeta_gain_matrix(sc.gains.F_zeta), zeta_gain_matrix(table["F_zeta"]))


@pytest.mark.parametrize(
    "text, start",
    [
        ("[xi]\nmethod = 'poles'\npoles = [-5, -5]\nR = [1]\n", "xi.R: "),
        ("[xi\n", "--spec: "),
        ("[xi]\nmethod = 'poles'\npoles = [5, -5]\n", "xi.poles: "),
        ("[zeta]\nmethod = 'lmi'\nvmax = 1\nbox = [1, 1]\nalpha_min = 50\n", "zeta.vmax: "),
        ("answer = 42\n", "answer: "),
    ],
)
def test_malformed_spec_exit_2(capsys, tmp_path, text, start):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    code, out, err = run(capsys, "--spec", str(spec))
    assert code == 2
    assert_one_error_line(err, start)


def test_spec_allow_unstable(capsys, tmp_path):
    spec = tmp_path / "u.toml"
    spec.write_text("allow_unstable = true\n[xi]\nmethod = 'poles'\npoles = [1, -1]\n")
    code, out, err = run(capsys, "--spec", str(spec))
    assert code == 0, err
    assert gains_table(out)["allow_unstable"] is True


def test_check_scenario(capsys):
    code, out, err = run(capsys, "--check", "fig-3.7-ellipse-pf2")
    assert code == 0, err
    assert "gains of scenario fig-3.7-ellipse-pf2" in out
    assert "F_t = [-25  -10]" in out and "F_k = -28" in out
    assert "F_zeta = [-9  -6  0  0; 0  0  -9  -6] on (y3, y3_dot, y4, y4_dot)" in out
    assert out.count("PM ") == 3 and "PM 90 deg at 28 rad/s" in out
    assert gains_table(out) == {"F_t": [-25.0, -10.0], "F_k": [-28.0], "F_zeta": [-9.0, -6.0]}
    code, out, err = run(capsys, "--check", "fig-3.2-known-circle", "--set", "gains.F_t=[-81,-18]")
    assert code == 0, err
    assert "F_t = [-81  -18]" in out and "F_k = [-12  -7]" in out
    # The thesis's printed (unsigned) gains are unstable: refused with one line.
    code, out, err = run(capsys, "--check", "fig-3.2-known-circle", "--set", "gains.F_t=[25,10]")
    assert code == 2
    assert_one_error_line(err, "gains.F_t: ")
    code, out, err = run(capsys, "--check", "no-such-scenario")
    assert code == 2
    assert_one_error_line(err, "")


def test_main_cli_dispatches_to_gains(capsys):
    from mmctl import cli
    code = cli.main(["gains", "--subsystem", "xi", "--method", "poles", "--poles=-5,-5"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert gains_table(out) == {"F_t": [-25.0, -10.0]}
    code = cli.main(["gains", "--subsystem", "xi", "--method", "poles", "--poles=5,-5"])
    out, err = capsys.readouterr()
    assert code == 2
    assert_one_error_line(err, "poles: ")
