"""Progress: bars on stderr when it is a terminal (never with --quiet, never on stdout), the
events of :mod:`mmctl.progress`, and ``reproduce`` printing each result as it completes."""

from __future__ import annotations

import os
import pty
import subprocess
import sys
from pathlib import Path

import pytest

from mmctl import progress

ROOT = Path(__file__).resolve().parents[1]


def test_events_reach_the_listener_and_cost_nothing_without_one():
    assert not progress.active()
    progress.report("nobody listens", 1, 2)  # no listener: a no-op
    seen = []
    with progress.listening(seen.append):
        assert progress.active()
        progress.report("simulate", 5, 20, "s")
        with progress.listening(lambda e: 1 / 0):  # a failing listener never breaks the computation
            progress.report("inner")
        progress.report("floquet")
    assert [(e.stage, e.done, e.total, e.unit) for e in seen] == [("simulate", 5.0, 20.0, "s"), ("floquet", 0.0, None, "")]
    assert not progress.active()


def _run_with_tty_stderr(argv):
    """Run the CLI with stderr on a pseudo-terminal and stdout on a pipe; (rc, stdout, stderr)."""
    master, slave = pty.openpty()
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), COLUMNS="120")
    proc = subprocess.Popen([sys.executable, "-m", "mmctl.cli", *argv], stdout=subprocess.PIPE, stderr=slave, env=env,
                            cwd=ROOT)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    stdout = proc.stdout.read().decode()
    rc = proc.wait()
    os.close(master)
    return rc, stdout, b"".join(chunks).decode(errors="replace")


def test_bar_on_a_terminal_stderr_and_results_only_on_stdout(tmp_path):
    argv = ["zero-dynamics", "orbit-circle-l0.7", "--set", "sim.t_final=5", "--out", str(tmp_path / "zd")]
    rc, stdout, stderr = _run_with_tty_stderr(argv)
    assert rc == 0, stderr
    assert "zero-dynamics:" in stderr and "%|" in stderr  # the bar, with its stage
    assert "internal return map" in stderr
    assert "%|" not in stdout and stdout.startswith("scenario   orbit-circle-l0.7")
    rc, stdout, stderr = _run_with_tty_stderr(argv[:-2] + ["--out", str(tmp_path / "zd-quiet"), "--quiet"])
    assert rc == 0 and stderr.strip() == "" and "wrote " in stdout


def test_reproduce_prints_results_as_they_complete(tmp_path):
    from mmctl.report.reproduce import reproduce

    lines, ticks = [], []
    # the figure report is submitted first and takes longer than the single Table 3.1 run
    reproduce(tmp_path / "r", jobs=2, names=["fig-3.2-known-circle", "table-3.1-ic1-pf2"], echo=lines.append,
              progress=lambda done, total, name: ticks.append((done, total, name)))
    names = [line.split()[0] for line in lines]
    assert names == ["table-3.1-ic1-pf2", "fig-3.2-known-circle"]
    assert ticks == [(1, 2, "table-3.1-ic1-pf2"), (2, 2, "fig-3.2-known-circle")]
