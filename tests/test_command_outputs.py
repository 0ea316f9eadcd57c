"""Each analysis command's output folder: its figures (non-empty SVG and PNG), ``scenario.toml``
that reloads to the same scenario hash (every --set applied), ``provenance.json``, and a
"wrote" line that lists every file in the folder."""

from __future__ import annotations

import json

import pytest

from mmctl.cli import main
from mmctl.scenario import load_scenario, scenario_hash

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

#: command line (without --out), the figures it promises
COMMANDS = {
    "simulate": (["simulate", "fig-3.2-known-circle", "--set", "sim.t_final=3"], ["trajectory"]),
    "orbit": (["orbit", "orbit-circle-l0.7", "--set", "sim.t_final=10"], ["floquet", "orbit"]),
    "zero-dynamics": (["zero-dynamics", "orbit-circle-l0.7", "--set", "sim.t_final=5"], ["internal_map", "domain"]),
    "pe": (["pe", "fig-4.2-unknown-circle", "--set", "sim.t_final=12", "--window", "4"], ["pe", "estimates", "trajectory"]),
}


def _check_figure(folder, stem):
    svg = (folder / f"{stem}.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg and len(svg) > 2000, stem
    png = (folder / f"{stem}.png").read_bytes()
    assert png.startswith(PNG_MAGIC) and len(png) > 5000, stem


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_output_folder_holds_figures_scenario_and_provenance(command, tmp_path, capsys):
    argv, figures = COMMANDS[command]
    out = tmp_path / command
    assert main([*argv, "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    for stem in figures:
        _check_figure(out, stem)
    # scenario.toml is the resolved scenario: it reloads to the hash of the scenario with the overrides
    name, overrides = argv[1], [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
    expected = scenario_hash(load_scenario(name, overrides))
    assert scenario_hash(load_scenario(out / "scenario.toml")) == expected
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["scenario_hash"] == expected
    assert prov["mmctl_version"] and "git_commit" in prov and prov["command"].startswith(f"mmctl {command} ")
    wrote = [line for line in stdout.splitlines() if line.startswith("wrote ")][-1]
    listed = {f.strip() for f in wrote.split(f"{out}/", 1)[1].split(",")}
    assert listed == {p.name for p in out.iterdir()}, "the wrote line is not the folder's contents"
    _check_columns(out)


def _check_columns(out):
    """columns.csv lists every column of every CSV in the folder, each with a registered unit."""
    import csv

    from mmctl.columns import UNKNOWN

    documented = {(r["file"], r["column"]): r for r in csv.DictReader((out / "columns.csv").open())}
    for path in sorted(out.glob("*.csv")):
        if path.name == "columns.csv":
            continue
        header = next(csv.reader(path.open()))
        for column in header:
            row = documented.get((path.name, column))
            assert row is not None, f"{path.name}: column {column!r} missing from columns.csv"
            assert row["unit"] and row["unit"] != UNKNOWN, f"{path.name}: column {column!r} has no unit"
            assert row["meaning"], f"{path.name}: column {column!r} has no meaning"


def test_gains_folder_documents_its_columns(tmp_path, capsys):
    out = tmp_path / "gains"
    assert main(["gains", "--subsystem", "zeta", "--method", "poles", "--zeta-wn", "0.9,6", "--out", str(out)]) == 0
    _check_columns(out)
    assert json.loads((out / "provenance.json").read_text())["command"].startswith("mmctl gains ")
