"""Every CLI example of docs/robustness.md runs (exit 0) and writes its folder (issue 12)."""

import re
import shlex
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "robustness.md"


def _examples() -> list[str]:
    text = DOC.read_text(encoding="utf-8")
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    return [line.strip() for block in blocks for line in block.splitlines() if line.strip().startswith("mmctl ")]


def test_the_page_has_examples_and_is_linked_from_the_readme():
    examples = _examples()
    assert len(examples) >= 8
    commands = {shlex.split(e)[1] for e in examples}
    assert {"orbit", "continue", "margins", "report"} <= commands
    readme = (DOC.parents[1] / "README.md").read_text(encoding="utf-8")
    assert "docs/robustness.md" in readme


@pytest.mark.slow
@pytest.mark.parametrize("example", _examples())
def test_example_runs(example, tmp_path, monkeypatch):
    from mmctl.cli import main

    monkeypatch.chdir(tmp_path)
    argv = shlex.split(example)[1:]
    rc = main(argv + ["--quiet"])
    # a report exits 3 when a requirement fails (its own scenario's run stops under u_max = 20): not an error
    assert rc == 0 or (argv[0] == "report" and rc == 3), example
    out = Path(argv[argv.index("--out") + 1])
    assert (tmp_path / out / "manifest.json").is_file()
