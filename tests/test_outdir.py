"""Output folders (issue 13): atomic files, manifest last, reruns, symlinks, verify."""

import json
import os

import pytest

from mmctl.errors import MmctlInputError
from mmctl.outdir import MANIFEST, OutputFolder, read_manifest, verify_folder


def _manifest(folder):
    return json.loads((folder / MANIFEST).read_text())


def test_files_listed_with_size_and_hash(tmp_path):
    import hashlib

    out = tmp_path / "o"
    with OutputFolder(out, command="mmctl test") as f:
        f.write_text("a.txt", "hello\n")
        f.write_bytes("sub/b.bin", b"\x00\x01")
        assert _manifest(out)["status"] == "incomplete"
    m = _manifest(out)
    assert m["status"] == "complete" and m["command"] == "mmctl test"
    entries = {e["name"]: e for e in m["files"]}
    assert set(entries) == {"a.txt", "sub/b.bin"}
    assert entries["a.txt"]["size"] == 6
    assert entries["a.txt"]["sha256"] == hashlib.sha256(b"hello\n").hexdigest()
    assert verify_folder(out) == []
    assert sorted(os.listdir(out)) == ["a.txt", MANIFEST, "sub"]  # no temporaries left


def test_verify_names_each_problem(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(out, command="x") as f:
        f.write_text("a.txt", "1")
        f.write_text("b.txt", "2")
    (out / "a.txt").write_text("changed")
    (out / "b.txt").unlink()
    (out / "extra.txt").write_text("?")
    problems = verify_folder(out)
    assert len(problems) == 3
    assert any("a.txt" in p and "size" in p for p in problems)
    assert any("b.txt" in p and "missing" in p for p in problems)
    assert any("extra.txt" in p and "not listed" in p for p in problems)


def test_rerun_removes_only_the_previous_runs_files(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(out, command="x") as f:
        f.write_text("keep.csv", "1")
        f.write_text("stale.csv", "2")
        f.write_text("deep/stale.csv", "3")
    (out / "users_note.txt").write_text("mine")  # not ours: must survive
    with OutputFolder(out, command="y") as f:
        f.write_text("keep.csv", "new")
    assert sorted(os.listdir(out)) == ["keep.csv", MANIFEST, "users_note.txt"]
    assert (out / "keep.csv").read_text() == "new"
    assert [e["name"] for e in _manifest(out)["files"]] == ["keep.csv"]


def test_foreign_folder_refused_without_force(tmp_path):
    (tmp_path / "theirs.txt").write_text("x")
    with pytest.raises(MmctlInputError, match="--out.*not empty.*--force"):
        with OutputFolder(tmp_path, command="x"):
            pass
    with OutputFolder(tmp_path, force=True, command="x") as f:
        f.write_text("a.csv", "1")
    with OutputFolder(tmp_path, command="x") as f:  # ours now: the rerun removes a.csv, nothing else
        f.write_text("b.csv", "1")
    assert sorted(os.listdir(tmp_path)) == ["b.csv", MANIFEST, "theirs.txt"]


def test_symlinks_refused(tmp_path):
    target = tmp_path / "outside.txt"
    target.write_text("precious")
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to(real)
    with pytest.raises(MmctlInputError, match="--out.*symlink"):
        OutputFolder(tmp_path / "link")
    with OutputFolder(real, command="x") as f:
        f.write_text("metrics.csv", "1")
    (real / "metrics.csv").unlink()
    (real / "metrics.csv").symlink_to(target)
    with pytest.raises(MmctlInputError, match="symlink.*metrics.csv"):
        with OutputFolder(real, command="x") as f:
            f.write_text("metrics.csv", "overwritten")
    assert target.read_text() == "precious"


@pytest.mark.parametrize("bad", ["", "   "])
def test_empty_out_refused(bad):
    with pytest.raises(MmctlInputError, match="--out"):
        OutputFolder(bad)


def test_names_stay_inside(tmp_path):
    with OutputFolder(tmp_path / "o", command="x") as f:
        for bad in ("../x", "/etc/x", "a/../../x", MANIFEST):
            with pytest.raises(ValueError):
                f.write_text(bad, "x")
        f.write_text("ok", "1")
    assert not (tmp_path / "x").exists()


def test_error_before_any_file_leaves_nothing(tmp_path):
    out = tmp_path / "fresh"
    with pytest.raises(MmctlInputError):
        with OutputFolder(out, command="x"):
            raise MmctlInputError("robot.l1", "bad")
    assert not out.exists()
    used = tmp_path / "used"
    with OutputFolder(used, command="first") as f:
        f.write_text("a.csv", "1")
    before = (used / MANIFEST).read_text()
    with pytest.raises(KeyboardInterrupt):
        with OutputFolder(used, command="second"):
            raise KeyboardInterrupt
    assert (used / MANIFEST).read_text() == before and verify_folder(used) == []


def test_error_after_files_marks_partial_and_interrupt_marks_interrupted(tmp_path):
    with pytest.raises(RuntimeError):
        with OutputFolder(tmp_path / "p", command="x") as f:
            f.write_text("a.csv", "1")
            raise RuntimeError("solver\nbroke")
    m = _manifest(tmp_path / "p")
    assert m["status"] == "partial" and "\n" not in m["error"]
    with pytest.raises(KeyboardInterrupt):
        with OutputFolder(tmp_path / "i", command="x") as f:
            f.write_text("a.csv", "1")
            raise KeyboardInterrupt
    m = _manifest(tmp_path / "i")
    assert m["status"] == "interrupted" and m["interrupted_by"] == "SIGINT"
    assert [e["name"] for e in m["files"]] == ["a.csv"]
    assert any("status is 'interrupted'" in p for p in verify_folder(tmp_path / "i"))


def test_failed_write_is_not_listed(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(out, command="x") as f:
        with pytest.raises(ZeroDivisionError):
            with f.open("half.csv") as fh:
                fh.write("a,b\n1,")
                1 / 0
        f.write_text("ok.csv", "1")
    assert [e["name"] for e in _manifest(out)["files"]] == ["ok.csv"]
    assert sorted(os.listdir(out)) == [MANIFEST, "ok.csv"]


def test_killed_run_is_cleaned_by_the_next(tmp_path):
    """A writer that died (manifest incomplete, a temporary left) is cleaned up by the next run."""
    out = tmp_path / "o"
    with OutputFolder(out, command="x") as f:
        f.write_text("old.csv", "1")
    f = OutputFolder(out, command="killed").__enter__()
    f.write_text("new.csv", "2")
    key, target, tmp = f._begin("half.csv")
    tmp.write_text("a,b\n1,")  # the process dies here
    m = read_manifest(out)
    assert m["status"] == "incomplete" and "old.csv" in m["previous"] and tmp.name in m["pending"]
    with OutputFolder(out, command="x") as g:
        g.write_text("final.csv", "3")
    assert sorted(os.listdir(out)) == ["final.csv", MANIFEST]
    assert verify_folder(out) == []


def test_subfolders(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(out, command="x") as top:
        with OutputFolder(out / "fig1", command="x") as sub:
            sub.write_text("a.csv", "1")
        top.add_subfolder("fig1")
        top.write_text("index.html", "<html></html>")
    assert verify_folder(out) == []
    (out / "fig1" / "a.csv").write_text("2")
    assert any("fig1/a.csv" in p for p in verify_folder(out))
    with OutputFolder(out, command="x") as top:  # rerun without fig1: its files go
        top.write_text("index.html", "<html></html>")
    assert sorted(os.listdir(out)) == ["index.html", MANIFEST]


def test_scenario_round_trip_and_provenance(tmp_path):
    from mmctl.scenario import load_scenario, scenario_hash

    scenario = load_scenario("fig-3.2-known-circle", ["robot.l1=0.7", "sim.t_final=3"])
    with OutputFolder(tmp_path / "o", command="mmctl x") as f:
        f.write_scenario(scenario)
        f.write_provenance(scenario=scenario)
    again = load_scenario(tmp_path / "o" / "scenario.toml")
    assert scenario_hash(again) == scenario_hash(scenario) == _manifest(tmp_path / "o")["scenario_hash"]
    prov = json.loads((tmp_path / "o" / "provenance.json").read_text())
    assert prov["scenario_hash"] == scenario_hash(scenario) and prov["command"] == "mmctl x"
    assert prov["libraries"]["numpy"] and prov["mmctl_version"]


def test_expected_subfolders_of_an_interrupted_run_are_cleaned_by_the_next(tmp_path):
    out = tmp_path / "o"
    with pytest.raises(KeyboardInterrupt):
        with OutputFolder(out, command="x") as top:
            top.expect_subfolder("a")
            top.expect_subfolder("b")
            sub = OutputFolder(out / "a", command="worker").__enter__()  # a worker, killed mid-way
            sub.write_text("half_done.csv", "1")
            raise KeyboardInterrupt
    m = read_manifest(out)
    assert m["status"] == "interrupted" and m["expected"] == ["a/manifest.json", "b/manifest.json"]
    assert any("announced in the manifest and never finished" in p for p in verify_folder(out))
    with OutputFolder(out, command="x") as top:  # the rerun writes only "b"
        with OutputFolder(out / "b", command="w") as sub:
            sub.write_text("x.csv", "1")
        top.add_subfolder("b")
    assert sorted(os.listdir(out)) == ["b", MANIFEST] and verify_folder(out) == []
