"""``mmctl continue`` (issue 12): files, boundary, errors."""

import pandas as pd
import pytest

from mmctl.cli import main


@pytest.mark.slow
def test_continue_circle_writes_the_files(tmp_path, capsys):
    out = tmp_path / "c"
    rc = main(["continue", "orbit-circle-l0.5", "--param", "robot.l1,robot.l2", "--from", "0.9", "--to", "1.0",
               "--out", str(out), "--step", "0.03"])
    assert rc == 0
    for name in ("continuation.csv", "boundaries.csv", "stability.svg", "stability.png", "report.txt"):
        assert (out / name).stat().st_size > 0, name
    b = pd.read_csv(out / "boundaries.csv")
    assert b["type"].tolist() == ["fold"]
    assert 2 * b["parameter"].iloc[0] == pytest.approx(1.9, abs=1e-3)
    assert b["stability_before"].iloc[0] == "stable" and b["stability_after"].iloc[0] == "unstable"
    assert "no fixed point" in b["beyond_verdict"].iloc[0]
    c = pd.read_csv(out / "continuation.csv")
    assert c["parameter"].iloc[0] == 0.9
    assert {"period", "stability", "gates_hold", "exponent_real_1", "attribution_1"} <= set(c.columns)
    assert c["gates_hold"].all()
    assert (out / "stability.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "fold" in capsys.readouterr().out


@pytest.mark.parametrize("argv, field", [
    (["--param", "l1", "--from", "0.5", "--to", "0.6"], "--param"),
    (["--param", "robot.l1,robot.l2", "--from", "0.5", "--to", "0.5"], "--to"),
    (["--param", "robot.l1,robot.l2", "--from", "x", "--to", "0.6"], "--from"),
    (["--param", "robot.l1,robot.l2", "--from", "0.5", "--to", "-1"], "robot.l1"),
    (["--param", "robot.l1,robot.l2", "--from", "1.0", "--to", "0.5"], "--from"),  # L = 2 > r: no orbit to start from
])
def test_continue_bad_input(tmp_path, capsys, argv, field):
    rc = main(["continue", "orbit-circle-l0.5", "--out", str(tmp_path / "x")] + argv)
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0], err
