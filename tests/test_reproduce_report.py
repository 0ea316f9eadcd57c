"""``mmctl reproduce`` on a fresh install: no arguments, every per-figure report and the index.

One run of the whole job (module-scoped, ``slow``: a few minutes on two cores) is shared by
the tests below; it is the command a user types, in an empty directory.
"""

import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import browser  # tests/browser.py: the headless-Chromium client of these tests
from mmctl.report.verify import check_report, parse_report
from mmctl.report.reproduce import CHAPTER3_FIGURES, CHAPTER4_FIGURES, THESIS_TABLE_3_1

FIGURES = list(CHAPTER3_FIGURES) + list(CHAPTER4_FIGURES)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("fresh")
    exe = shutil.which("mmctl")
    cmd = [exe, "reproduce"] if exe else [sys.executable, "-m", "mmctl.cli", "reproduce"]
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - start
    assert proc.returncode == 0, proc.stderr[-3000:]
    return cwd / "reports" / "thesis", proc.stdout, wall


def test_says_where_it_wrote(reproduction):
    out, stdout, wall = reproduction
    index = out / "index.html"
    assert index.is_file()
    assert f"wrote {index.absolute()}" in stdout
    print(f"mmctl reproduce took {wall:.0f} s")


def test_index_links_a_report_per_figure(reproduction):
    out, _, _ = reproduction
    rep = parse_report(out / "index.html")
    assert rep.errors == [] and rep.scripts == 0
    links = {v for tag, attr, v in rep.references if tag == "a" and v.endswith("/index.html")}
    assert links == {f"{name}/index.html" for name in FIGURES}
    figures = pd.read_csv(out / "figures.csv")
    assert list(figures["name"]) == FIGURES
    assert set(figures["report"]) == {f"{name}/index.html" for name in FIGURES}
    for name in FIGURES:
        report = out / name / "index.html"
        assert report.is_file(), name
        assert check_report(report) == [], name
        r = parse_report(report)
        drawn = {fid for fid, f in r.figures.items() if f["svg"]}
        assert {"fig-trajectory", "fig-outputs", "fig-zeta", "fig-inputs", "fig-domain"} <= drawn, name
        if name in CHAPTER4_FIGURES:
            assert {"fig-estimates", "fig-pe"} <= drawn, name
        for f in ("requirements.csv", "timeseries.csv", "metrics.csv", "gains.csv", "scenario.toml", "trajectory.svg"):
            assert (out / name / f).is_file(), (name, f)
    # every Table 3.1 run has its files
    runs = pd.read_csv(out / "runs.csv")
    assert (runs["status"] == "completed").all()
    for name in runs["name"]:
        assert (out / name / "timeseries.csv").is_file() and (out / name / "trajectory.svg").is_file()


def test_index_numbers_equal_its_csvs(reproduction):
    out, _, _ = reproduction
    assert check_report(out / "index.html") == []
    rep = parse_report(out / "index.html")
    assert {"table-3-1", "table-differences", "table-runs", "table-provenance"} <= set(rep.tables)


def test_table_3_1_side_by_side_with_the_common_scale(reproduction):
    out, _, _ = reproduction
    long = pd.read_csv(out / "table_3_1.csv")
    sbs = pd.read_csv(out / "table_3_1_side_by_side.csv").set_index("ic")
    assert list(sbs.index) == sorted(THESIS_TABLE_3_1)
    for ic, (pf1, pf2) in THESIS_TABLE_3_1.items():
        assert sbs.loc[ic, "pf1_literal_thesis"] == pf1 and sbs.loc[ic, "pf2_thesis"] == pf2
    for ctrl, label in (("pf1-thesis-3.30", "pf1_literal"), ("pf1-exact", "pf1_exact"), ("pf2", "pf2")):
        part = long[long["controller"] == ctrl].set_index("ic")
        np.testing.assert_allclose(sbs[f"{label}_ours"], part["e_pf"], rtol=1e-11)
        np.testing.assert_allclose(sbs[f"{label}_scaled"], part["e_pf"] * part["scale"], rtol=1e-11)
        np.testing.assert_allclose(sbs[f"{label}_ratio"], part["ratio"], rtol=1e-11)
    # ERRATA 10: one common scale ~16.7 makes the literal-(3.30) PF1 column match
    scale = long.loc[long["controller"] == "pf1-thesis-3.30", "scale"].iloc[0]
    assert 16.0 < scale < 17.5
    assert np.all(np.abs(sbs["pf1_literal_ratio"] - 1) < 0.01)
    # PF2: xi1 decays exactly as designed in rows 1-4 (0.1 m x 0.4 s)
    np.testing.assert_allclose(sbs.loc[[1, 2, 3, 4], "pf2_ours"], 0.04, rtol=1e-6)


def test_differences_are_computed_from_the_runs(reproduction):
    out, _, _ = reproduction
    diffs = pd.read_csv(out / "differences.csv").set_index("topic")
    long = pd.read_csv(out / "table_3_1.csv")
    scale = long.loc[long["controller"] == "pf1-thesis-3.30", "scale"].iloc[0]
    assert f"{scale:.4g} times" in diffs.loc["Table 3.1: scale of e_PF", "finding"]
    assert "ERRATA 10" in diffs.loc["Table 3.1: scale of e_PF", "why"]
    exact = long[long["controller"] == "pf1-exact"]
    worst = float(np.max(np.abs(exact["ratio"] - 1)))
    assert f"{100 * worst:.2g} %" in diffs.loc["Table 3.1: PF1 with the exact derivative", "finding"]
    est = pd.read_csv(out / "fig-4.2-unknown-circle" / "estimates.csv").iloc[-1]
    finding = diffs.loc["Fig. 4.4: r̂ does not converge", "finding"]
    assert f"|ĉ − c| = {est['c_err']:.3g} m" in finding and "not persistently exciting in r" in finding
    # the orbit analysis of the velocity-tracking Chapter 3 figures
    assert any("periodic orbit" in t or "internal dynamics" in t for t in diffs.index)


def test_index_and_a_report_render_in_headless_chromium(reproduction):
    exe = browser.find_chromium()
    if exe is None:
        pytest.skip("!!! HEADLESS-BROWSER CHECK SKIPPED: no chromium (apt-get install -y chromium; .ci/run does this) !!!")
    out, _, _ = reproduction
    for page in (out / "index.html", out / "fig-4.2-unknown-circle" / "index.html"):
        seen = browser.check_in_browser(page, chromium=exe)
        assert seen.errors == [] and seen.external_requests == [], (page, seen.errors)
        for f in seen.figures:
            assert f["width"] > 100 and f["height"] > 100, (page, f)
