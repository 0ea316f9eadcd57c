"""Faults with real signals and processes (issue 13): interrupts, kill -9, orphans, reruns.

* SIGINT / SIGTERM during ``mmctl simulate``: one line on stderr, exit 130 / 143, and the
  folder holds the run up to the stop, every file listed in a manifest marked
  ``interrupted``;
* ``kill -9`` at random (seeded) moments of ``simulate``, ``report`` and ``reproduce``:
  afterwards every listed file matches its manifest (no truncated file is listed), a
  complete manifest lists exactly the folder's files, and a rerun into the same folder
  leaves nothing the new manifest does not list;
* ``reproduce``'s workers die with their parent.
"""

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mmctl.outdir import MANIFEST, read_manifest, verify_folder

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
SIMULATE = ["simulate", "fig-3.2-known-circle", "--set", "sim.t_final=100", "--set", "sim.max_step=1e-4"]
REPRODUCE = ("from mmctl.report.reproduce import reproduce; import sys; "
             "print(reproduce(sys.argv[1], jobs=2, names=['table-3.1-ic1-pf2', 'table-3.1-ic2-pf2', "
             "'table-3.1-ic3-pf2', 'fig-3.2-known-circle']))")


def _start(argv, cwd, *, code=None):
    cmd = [sys.executable, "-c", code, *argv] if code else [sys.executable, "-m", "mmctl.cli", *argv]
    return subprocess.Popen(cmd, cwd=cwd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(path: Path, proc, timeout=120.0):
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None or path.exists(), f"process ended early: {proc.communicate()}"
        assert time.monotonic() < end, f"{path} did not appear"
        time.sleep(0.02)


def _listed_files_intact(folder: Path) -> None:
    """The kill -9 property: a listed file is never truncated; a complete manifest lists exactly the folder."""
    manifest = read_manifest(folder)
    if manifest is None:
        assert not (folder / MANIFEST).exists(), "a manifest.json that is not valid JSON of ours (half-written?)"
        return
    if manifest["status"] == "complete":
        assert verify_folder(folder) == []
        return
    for entry in manifest["files"]:
        name = entry["name"]
        if entry.get("folder"):
            _listed_files_intact(folder / Path(name).parent)
        problems = [p for p in verify_folder(folder) if p.startswith(str(folder / name) + ":")]
        assert not problems, problems


@pytest.mark.parametrize("sig, code", [
    (signal.SIGINT, 130),
    pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow),
], ids=["SIGINT", "SIGTERM"])
def test_interrupt_keeps_the_run_up_to_the_stop(tmp_path, sig, code):
    out = tmp_path / "o"
    proc = _start([*SIMULATE, "--out", str(out)], tmp_path)
    _wait_for(out / MANIFEST, proc)
    time.sleep(1.0)  # inside the integration
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    assert len(stderr.splitlines()) == 1 and "Traceback" not in stderr
    assert f"interrupted by {signal.Signals(sig).name}" in stderr
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "interrupted" and manifest["interrupted_by"] == signal.Signals(sig).name
    names = {e["name"] for e in manifest["files"]}
    assert {"timeseries.csv", "metrics.csv", "scenario.toml"} <= names
    # every listed file is intact; the only problem verify reports is the status
    assert [p for p in verify_folder(out) if "status is 'interrupted'" not in p] == []
    import pandas as pd

    metrics = pd.read_csv(out / "metrics.csv")
    assert metrics["status"][0] == "stopped" and metrics["reason"][0].startswith("interrupted at t = ")
    ts = pd.read_csv(out / "timeseries.csv")
    assert 0 < ts["t"].iloc[-1] < 100 and abs(ts["t"].iloc[-1] - metrics["t_end"][0]) < 0.02


def _worker_pids(parent: int) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == parent:
                pids.append(int(entry.name))
    return pids


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the workers")
def test_reproduce_workers_die_with_their_parent(tmp_path):
    out = tmp_path / "r"
    proc = _start([str(out)], tmp_path, code=REPRODUCE)
    deadline = time.monotonic() + 120
    workers = []
    while len(workers) < 2:
        assert time.monotonic() < deadline and proc.poll() is None
        workers = _worker_pids(proc.pid)
        time.sleep(0.05)
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    end = time.monotonic() + 5
    while any(_alive(w) for w in workers) and time.monotonic() < end:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers), "a worker outlived its parent"
    # nobody writes any more: the folder does not change
    before = sorted((p, p.stat().st_size) for p in out.rglob("*") if p.is_file())
    time.sleep(2.0)
    assert sorted((p, p.stat().st_size) for p in out.rglob("*") if p.is_file()) == before


@pytest.mark.slow
@pytest.mark.parametrize("kind, repeats, window", [
    ("simulate", 6, 2.0),
    ("report", 4, 6.0),
    ("reproduce", 3, 20.0),
])
def test_kill_9_at_random_moments(tmp_path, kind, repeats, window):
    rng = random.Random(13)
    out = tmp_path / "o"
    argv = {
        "simulate": ["simulate", "fig-3.2-known-circle", "--set", "sim.t_final=20", "--out", str(out)],
        "report": ["report", "fig-3.2-known-circle", "--orbit", "off", "--set", "sim.t_final=10", "--out", str(out)],
        "reproduce": [str(out)],
    }[kind]
    code = REPRODUCE if kind == "reproduce" else None
    for _ in range(repeats):
        proc = _start(argv, tmp_path, code=code)
        _wait_for(out / MANIFEST, proc)
        time.sleep(rng.uniform(0.0, window))
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=60)
        time.sleep(0.3)  # orphaned workers (if any) would go on writing; they must not
        _listed_files_intact(out)
    # a rerun into the used folder leaves no file the new manifest does not list
    proc = _start(argv, tmp_path, code=code)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode in (0, 3), stderr
    assert verify_folder(out) == []


def test_rerun_into_a_used_folder_keeps_only_the_new_runs_files(tmp_path, capsys):
    from mmctl.cli import main

    out = tmp_path / "o"
    assert main(["simulate", "fig-4.2-unknown-circle", "--set", "sim.t_final=2", "--out", str(out)]) == 0
    assert main(["pe", "fig-4.2-unknown-circle", "--set", "sim.t_final=2", "--window", "1", "--out", str(out)]) == 0
    first = {e["name"] for e in read_manifest(out)["files"]}
    assert {"pe.csv", "estimates.csv", "timeseries.csv"} <= first
    assert main(["simulate", "fig-3.2-known-circle", "--set", "sim.t_final=1", "--out", str(out)]) == 0
    second = {e["name"] for e in read_manifest(out)["files"]}
    on_disk = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} - {MANIFEST}
    assert on_disk == second and "pe.csv" not in on_disk and "estimates.csv" not in on_disk
    assert verify_folder(out) == []
    assert main(["verify", str(out)]) == 0
    (out / "metrics.csv").write_text("tampered\n")
    capsys.readouterr()
    assert main(["verify", str(out)]) == 1
    assert "metrics.csv" in capsys.readouterr().out


@pytest.mark.slow
def test_report_orbit_on_then_off_leaves_no_orbit_file(tmp_path, capsys):
    """The issue's case: report --orbit on, then --orbit off into the same folder."""
    from mmctl.cli import main

    out = tmp_path / "rep"
    main(["report", "orbit-circle-l0.5", "--orbit", "on", "--quiet", "--out", str(out)])
    with_orbit = {e["name"] for e in read_manifest(out)["files"]}
    main(["report", "orbit-circle-l0.5", "--orbit", "off", "--quiet", "--out", str(out)])
    without = {e["name"] for e in read_manifest(out)["files"]}
    assert with_orbit - without, "the orbit analysis wrote no extra file"
    on_disk = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} - {MANIFEST}
    assert on_disk == without and verify_folder(out) == []
    html = (out / "index.html").read_text()
    assert 'href="floquet.csv"' not in html and "switched off (--orbit off)" in html
