"""The CLI's shell: fast start (no numerical library for --version/--help/scenarios), help
text for every subcommand, sorted commands, usage on bare ``mmctl``, ``--json``, and the
stdout/stderr split (results only on stdout)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("control", "cvxpy", "scipy", "pandas", "matplotlib")

_PROBE = """
import sys
from mmctl.cli import main
try:
    rc = main(sys.argv[1:])
except SystemExit as exc:
    rc = exc.code
print("MODULES", ",".join(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)
"""


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _imported(*argv):
    proc = subprocess.run([sys.executable, "-c", _PROBE.format(heavy=HEAVY), *argv], capture_output=True, text=True,
                          env=_env(), cwd=ROOT)
    line = [x for x in proc.stderr.splitlines() if x.startswith("MODULES")][-1]
    return proc, set(filter(None, line.split(" ", 1)[1].split(",")))


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["scenarios"], ["gains", "--help"], ["orbit", "--help"]])
def test_shell_commands_import_no_numerical_library(argv):
    proc, modules = _imported(*argv)
    assert "control" not in modules and "cvxpy" not in modules, modules
    assert not modules, f"mmctl {' '.join(argv)} imported {sorted(modules)}"
    if argv == ["--version"]:
        assert proc.stdout.startswith("mmctl ")


def test_gains_choices_match_the_library():
    from mmctl.cli.gains import SUBSYSTEM_CHOICES
    from mmctl.control.linear import SUBSYSTEMS

    assert SUBSYSTEM_CHOICES == SUBSYSTEMS


def test_bare_mmctl_prints_usage_and_the_sorted_commands():
    proc = subprocess.run([sys.executable, "-m", "mmctl.cli"], capture_output=True, text=True, env=_env(), cwd=ROOT)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith("usage: mmctl")
    listed = [line.split()[0] for line in proc.stderr.split("commands:")[1].split("examples:")[0].splitlines()[2:]
              if line.startswith("    ") and not line.startswith("     ")]
    assert listed == sorted(listed) and {"gains", "simulate", "zero-dynamics", "reproduce"} <= set(listed)


def _subcommands():
    from mmctl.cli import build_parser

    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices


@pytest.mark.parametrize("name", sorted(_subcommands()))
def test_every_subcommand_has_a_description_examples_and_the_output_options(name):
    sub = _subcommands()[name]
    text = sub.format_help()
    assert sub.description and len(sub.description) > 60
    assert "examples:" in text and f"mmctl {name}" in text.split("examples:")[1]
    for option in ("--quiet", "--verbose", "--json"):
        assert option in text
    if any(a.dest == "out" for a in sub._actions):
        out = next(a for a in sub._actions if a.dest == "out")
        assert out.metavar == "DIR", f"{name} --out is not a directory"


def test_json_summary_is_valid_json_and_nothing_else(capsys):
    from mmctl.cli import main

    assert main(["scenarios", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert any(row["name"] == "fig-3.2-known-circle" for row in data["scenarios"])
    assert main(["gains", "--subsystem", "xi", "--method", "poles", "--poles=-5,-5", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    (design,) = data["designs"]
    assert design["K"] == [[-25.0, -10.0]] and design["poles"] == [{"real": -5.0, "imag": 0.0}] * 2


def test_simulate_stdout_holds_results_only_when_piped(tmp_path):
    argv = [sys.executable, "-m", "mmctl.cli", "simulate", "fig-3.2-known-circle", "--set", "sim.t_final=1",
            "--out", str(tmp_path / "run")]
    proc = subprocess.run(argv, capture_output=True, text=True, env=_env(), cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # no status line, no progress bar: stderr is not a terminal
    assert proc.stdout.splitlines()[0].startswith("scenario   fig-3.2-known-circle")
    wrote = proc.stdout.splitlines()[-1]
    assert wrote.startswith("wrote ")
    for name in sorted(p.name for p in (tmp_path / "run").iterdir()):
        assert name in wrote, f"{name} written but not listed"
    verbose = subprocess.run(argv + ["-v"], capture_output=True, text=True, env=_env(), cwd=ROOT)
    assert "simulating fig-3.2-known-circle" in verbose.stderr and "simulating" not in verbose.stdout
    data = json.loads(subprocess.run(argv + ["--json"], capture_output=True, text=True, env=_env(), cwd=ROOT).stdout)
    assert data["metrics"]["status"] and set(data["files"]) == {p.name for p in (tmp_path / "run").iterdir()}
