"""The curated bad-input corpus (tests/bad_inputs/cases.toml, issue 13).

Every case: exit code 2, exactly one line on stderr, that line names the case's field,
no traceback, and nothing written (an ``--out`` folder of the case is not created, a
prepared one is left as it was).  The default run goes through ``mmctl.cli.main`` in
process (fast); a slow test runs every case as a real ``python -m mmctl.cli`` process.
"""

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from mmctl.cli import main

CORPUS = Path(__file__).parent / "bad_inputs" / "cases.toml"
CASES = tomllib.loads(CORPUS.read_text(encoding="utf-8"))["case"]
ROOT = Path(__file__).resolve().parents[1]
_REP = re.compile(r"\{rep:(\d+):(.*?)\}")


def _expand(text: str) -> str:
    return _REP.sub(lambda m: m.group(2) * int(m.group(1)), text)


def _prepare(case: dict, tmp: Path) -> tuple[list[str], dict]:
    """Write the case's files; return its argv and a snapshot of what must stay unchanged."""
    from mmctl.scenario import bundled_scenario_path

    file = tmp / "s.toml"
    csv = tmp / "w.csv"
    if "file" in case:
        file.write_text(case["file"], encoding="utf-8")
    elif "base" in case:
        text = bundled_scenario_path(case["base"]).read_text(encoding="utf-8")
        for old, new in case.get("replace", []):
            assert old in text, (case["id"], old)
            text = text.replace(old, _expand(new), 1)
        file.write_text(text, encoding="utf-8")
    if "csv" in case:
        csv.write_text(case["csv"], encoding="utf-8")
    out = tmp / "o"
    setup = case.get("setup")
    if setup == "symlink-out":
        (tmp / "real").mkdir()
        out.symlink_to(tmp / "real")
    elif setup == "symlink-inside":
        out.mkdir()
        (tmp / "outside.txt").write_text("precious")
        (out / "metrics.csv").symlink_to(tmp / "outside.txt")
    elif setup == "foreign-folder":
        out.mkdir()
        (out / "mine.txt").write_text("mine")
    elif setup == "foreign-manifest":
        out.mkdir()
        (out / "manifest.json").write_text("{}")
    subst = {"{tmp}": str(tmp), "{file}": str(file), "{csv}": str(csv)}
    argv = []
    for a in case["args"]:
        for k, v in subst.items():
            a = a.replace(k, v)
        argv.append(a)
    return argv, _snapshot(tmp)


def _snapshot(tmp: Path) -> dict:
    snap = {}
    for dirpath, dirnames, filenames in os.walk(tmp, followlinks=False):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            snap[str(p.relative_to(tmp))] = (p.is_symlink(), None if p.is_dir() else (p.read_bytes() if not p.is_symlink() else os.readlink(p)))
    return snap


def _check(case, rc, err, tmp, before):
    lines = err.splitlines()
    assert rc == 2, f"{case['id']}: exit {rc}, stderr {err!r}"
    assert len(lines) == 1, f"{case['id']}: {len(lines)} lines on stderr: {err!r}"
    assert case["field"] in lines[0], f"{case['id']}: {case['field']!r} not named in {lines[0]!r}"
    assert "Traceback" not in err
    assert _snapshot(tmp) == before, f"{case['id']}: the case wrote something"


def test_corpus_is_large_and_covers_every_subcommand():
    from mmctl.cli import SUBCOMMAND_MODULES

    ids = [c["id"] for c in CASES]
    assert len(ids) == len(set(ids)) and len(ids) >= 100
    commands = {c["args"][0] for c in CASES}
    for module in SUBCOMMAND_MODULES:
        assert module.rstrip("_").replace("_", "-") in commands, module


@pytest.mark.parametrize("case", CASES, ids=[c["id"] for c in CASES])
def test_bad_input(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv, before = _prepare(case, tmp_path)
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    err = capsys.readouterr().err
    _check(case, rc, err, tmp_path, before)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c["id"] for c in CASES])
def test_bad_input_in_a_process(case, tmp_path):
    argv, before = _prepare(case, tmp_path)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "mmctl.cli", *argv], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    _check(case, proc.returncode, proc.stderr, tmp_path, before)
