"""``mmctl report``: the HTML parses, every figure and table is there, its numbers are its CSVs',
it renders in a real browser, user strings are escaped, a failing requirement gives exit 3."""

import csv
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mmctl.cli import main
import browser  # tests/browser.py: the headless-Chromium client of these tests
from mmctl.report.figures import inline_svg
from mmctl.report.html import csv_text, html_table
from mmctl.report.requirements import Measurements, evaluate_requirements, settling_time
from mmctl.errors import MmctlInputError
from mmctl.report.review import ReviewOptions, review, run_bounded
from mmctl.report.verify import check_report, parse_report
from mmctl.scenario import RequirementsSection, load_scenario, scenario_to_toml

# A velocity-tracking PF1 loop on the circle with a short arm (L = 1 < R = 1.9): it settles on a
# periodic orbit, so the report has every Chapter 3 part (Floquet included).
ORBIT_OVERRIDES = ['timing={kind="velocity", eta2_ref=1.0}', "gains.F_k=[-28.0]", "robot.l1=0.5", "robot.l2=0.5",
                   "sim.t_final=10"]
PF_FIGURES = {"fig-trajectory", "fig-outputs", "fig-zeta", "fig-inputs", "fig-domain", "fig-floquet"}
PF_TABLES = {"table-requirements", "table-robot", "table-scenario-path", "table-scenario-controller", "table-scenario-timing",
             "table-scenario-gains", "table-scenario-initial", "table-scenario-sim", "table-metrics", "table-gains",
             "table-orbit", "table-floquet", "table-internal-modes", "table-floquet-checks", "table-zero-dynamics",
             "table-zero-dynamics-spectrum", "table-internal", "table-domain", "table-provenance"}
ADAPTIVE_FIGURES = {"fig-trajectory", "fig-outputs", "fig-zeta", "fig-inputs", "fig-domain", "fig-estimates", "fig-pe"}
ADAPTIVE_TABLES = {"table-requirements", "table-robot", "table-metrics", "table-gains", "table-domain", "table-pe",
                   "table-estimates", "table-provenance", "table-scenario-estimator", "table-scenario-sensor"}
XSS = "<script>alert(1)</script>"


def _report(tmp, name, scenario, overrides=(), extra=()):
    out = tmp / name
    args = ["report", scenario, "--out", str(out), "--quiet", *extra]
    for o in overrides:
        args += ["--set", o]
    start = time.perf_counter()
    rc = main(args)
    return out, rc, time.perf_counter() - start


@pytest.fixture(scope="module")
def pf_report(tmp_path_factory):
    return _report(tmp_path_factory.mktemp("report"), "pf", "fig-3.2-known-circle", ORBIT_OVERRIDES)


@pytest.fixture(scope="module")
def adaptive_report(tmp_path_factory):
    return _report(tmp_path_factory.mktemp("report"), "adaptive", "fig-4.2-unknown-circle", ["sim.t_final=30"])


@pytest.fixture(scope="module")
def xss_report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    s = load_scenario("fig-3.2-known-circle", ["sim.t_final=2"])
    text = scenario_to_toml(s)
    text = text.replace(f'name = "{s.name}"', f'name = "{XSS}"', 1)
    text = text.replace('description = "', 'description = "<img src=x onerror=alert(2)> & ', 1)
    text = text.replace('notes = """', 'notes = """\n</pre><script>alert(3)</script><!-- ', 1)
    f = tmp / "xss.toml"
    f.write_text(text, encoding="utf-8")
    return _report(tmp, "xss", str(f), extra=["--orbit", "off"])


@pytest.fixture(scope="module")
def failing_report(tmp_path_factory):
    return _report(tmp_path_factory.mktemp("report"), "failing", "fig-3.2-known-circle",
                   ["sim.t_final=3", "requirements.max_abs_u=[1000, 1000, 50, 1000]", "requirements.settling_time=0.5"],
                   extra=["--orbit", "off"])


# ----------------------------------------------------------------------------- structure and numbers


@pytest.mark.parametrize("which, figures, tables", [("pf", PF_FIGURES, PF_TABLES), ("adaptive", ADAPTIVE_FIGURES, ADAPTIVE_TABLES)])
def test_report_parses_and_has_every_figure_and_table(which, figures, tables, pf_report, adaptive_report):
    out, rc, _ = pf_report if which == "pf" else adaptive_report
    assert rc == 0
    rep = parse_report(out / "index.html")
    assert rep.errors == []
    drawn = {fid for fid, f in rep.figures.items() if f["svg"]}
    assert figures <= drawn, f"missing figures: {figures - drawn}"
    assert tables <= set(rep.tables), f"missing tables: {tables - set(rep.tables)}"
    # in the order: verdict, scenario, figures, tables, provenance
    html = (out / "index.html").read_text()
    positions = [html.index(f'<section id="{s}">') for s in ("verdict", "scenario", "figures", "tables", "provenance")]
    assert positions == sorted(positions)
    assert html.index('id="table-requirements"') < html.index('id="table-robot"') < html.index('id="fig-trajectory"')


@pytest.mark.parametrize("which", ["pf", "adaptive", "xss", "failing"])
def test_numbers_in_the_html_equal_its_csvs(which, pf_report, adaptive_report, xss_report, failing_report):
    out = {"pf": pf_report, "adaptive": adaptive_report, "xss": xss_report, "failing": failing_report}[which][0]
    assert check_report(out / "index.html") == []
    rep = parse_report(out / "index.html")
    # every table is built from a CSV that is in the folder, and every cell was compared
    for t in rep.tables.values():
        assert (out / t.csv).is_file()
        assert t.rows and all(value is not None for _, cells in t.rows for _, value, _ in cells)


def test_metrics_and_requirements_are_the_run(pf_report):
    out = pf_report[0]
    rep = parse_report(out / "index.html")
    metrics = pd.read_csv(out / "metrics.csv")
    ts = pd.read_csv(out / "timeseries.csv")
    # the metrics row shows e_pf of Eq. (3.42) of the timeseries written beside it
    cells = {c: (v, text) for c, v, text in rep.tables["table-metrics"].rows[0][1]}
    e_pf = float(np.trapezoid(np.abs(ts["dist"]), ts["t"]))
    assert float(cells["e_pf"][0]) == pytest.approx(e_pf, rel=1e-9)
    assert float(cells["e_pf"][1]) == pytest.approx(metrics["e_pf"].iloc[0], rel=1e-5)
    req = pd.read_csv(out / "requirements.csv").set_index("requirement")
    assert req.loc["settling_time", "value"] == pytest.approx(settling_time(ts["t"], ts["dist"], 0.01))
    assert req.loc["settling_time", "status"] == "pass"
    assert req.loc["orbit_stable", "status"] == "not required"
    assert "orbitally asymptotically stable" in req.loc["orbit_stable", "measured"]
    # poles and margins per subsystem are the gains' (double pole -5, tangential -28, zeta -3)
    gains = pd.read_csv(out / "gains.csv").set_index("subsystem")
    assert gains.loc["xi", "poles"] == "[-5, -5]" and gains.loc["tangential-velocity", "poles"] == "[-28]"
    # Floquet: the designed exponents and the trivial one, within the orbit analysis's tolerance
    fl = pd.read_csv(out / "floquet.csv")
    assert fl["exponent_real"].abs().min() < 1e-6
    assert np.min(np.abs(fl["exponent_real"] + 28.0)) < 1e-3
    prov = pd.read_csv(out / "provenance.csv").set_index("key")["value"]
    from mmctl import __version__
    from mmctl.scenario import scenario_hash

    assert prov["mmctl_version"] == __version__
    from mmctl.outdir import git_commit

    assert prov["git_commit"] == (git_commit() or "not a git checkout")
    assert prov["scenario_hash"] == scenario_hash(load_scenario("fig-3.2-known-circle", ORBIT_OVERRIDES))
    assert prov["integrator"] == "DOP853" and float(prov["rtol"]) == 1e-9 and prov["date_utc"].endswith("+00:00")


def test_adaptive_report_shows_estimates_and_pe(adaptive_report):
    out = adaptive_report[0]
    est = pd.read_csv(out / "estimates.csv")
    assert {"r_hat", "c1_hat", "c2_hat", "r_true", "c1_true", "c2_true"} <= set(est.columns)
    pe = pd.read_csv(out / "pe_verdicts.csv").set_index("parameter")
    # Fig. 4.4: r is not excited on the converged orbit, c is (mmctl pe agrees with the estimates)
    assert not pe.loc["r", "excited"] and pe.loc["c1", "excited"] and pe.loc["c2", "excited"]
    req = pd.read_csv(out / "requirements.csv").set_index("requirement")
    assert req.loc["persistently_excited_r", "status"] == "not required"
    assert req.loc["persistently_excited_r", "value"] == pytest.approx(pe.loc["r", "min_relative"])
    rep = parse_report(out / "index.html")
    assert "not applicable" in rep.text  # zero dynamics / orbit sections say why they did not run


def test_report_is_self_contained(pf_report):
    out = pf_report[0]
    html = (out / "index.html").read_text()
    rep = parse_report(out / "index.html")
    assert rep.scripts == 0 and rep.handlers == []
    for tag, attr, value in rep.references:
        assert value.startswith("#") or ":" not in value, (tag, attr, value)
    assert "<link" not in html and "@import" not in html and "url(http" not in html


# ----------------------------------------------------------------------------- escaping, exit codes


def test_user_strings_are_shown_as_text(xss_report):
    out, rc, _ = xss_report
    assert rc == 0
    html = (out / "index.html").read_text()
    rep = parse_report(out / "index.html")
    assert rep.scripts == 0 and rep.handlers == [] and rep.errors == []
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert XSS in rep.title and XSS in rep.text
    assert "<img src=x onerror=alert(2)> &" in rep.text
    assert "</pre><script>alert(3)</script><!--" in rep.text
    assert "<img" not in html.replace("&lt;img", "")


def test_failing_requirement_exits_3_and_says_which(failing_report, capsys):
    out, rc, _ = failing_report
    assert rc == 3
    req = pd.read_csv(out / "requirements.csv").set_index("requirement")
    assert req.loc["max_abs_u3", "status"] == "fail" and req.loc["max_abs_u3", "limit"] == 50
    assert req.loc["max_abs_u1", "status"] == "pass"
    assert req.loc["settling_time", "status"] == "fail"
    rep = parse_report(out / "index.html")
    rows = {cells[0][1]: {c: text for c, _, text in cells} for _, cells in rep.tables["table-requirements"].rows}
    assert rows["max_abs_u3"]["status"] == "fail" and rows["max_abs_u1"]["status"] == "pass"
    assert rows["max_abs_u3"]["threshold"] == "≤ 50 N"  # u3 is the base's forward force
    assert rows["max_abs_u3"]["measured"].endswith(" N") and rows["max_abs_u1"]["measured"].endswith(" N m")
    assert float(rows["max_abs_u3"]["measured"].split()[0]) == pytest.approx(pd.read_csv(out / "metrics.csv")["max_abs_u3"].iloc[0], rel=1e-5)
    html = (out / "index.html").read_text()
    assert 'data-verdict="fail"' in html and "max_abs_u3" in html.split('id="verdict-banner"')[1].split("</p>")[0]


def test_bad_input_exit_2(tmp_path, capsys):
    assert main(["report", "fig-3.2-known-circle", "--set", "requirements.max_abs_u=[1, 2]", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "requirements.max_abs_u" in err and len(err.strip().splitlines()) == 1
    assert main(["report", "fig-3.2-known-circle", "--orbit-timeout", "-1", "--out", str(tmp_path)]) == 2


def test_cli_subprocess_exit_code(tmp_path):
    import subprocess

    proc = subprocess.run([sys.executable, "-m", "mmctl.cli", "report", "fig-3.2-known-circle", "--set", "sim.t_final=1",
                           "--set", "requirements.max_abs_u=1", "--orbit", "off", "--quiet", "--out", str(tmp_path / "r")],
                          capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    assert "FAIL" in proc.stdout and str(tmp_path / "r" / "index.html") in proc.stdout


# ----------------------------------------------------------------------------- in a real browser


def _chromium():
    exe = browser.find_chromium()
    if exe is None:
        reason = ("!!! HEADLESS-BROWSER CHECK SKIPPED: no chromium executable. Install Debian's chromium "
                  "(apt-get install -y chromium; .ci/run does this) or set MMCTL_CHROMIUM !!!")
        warnings.warn(reason)
        pytest.skip(reason)
    return exe


@pytest.mark.parametrize("which", ["pf", "adaptive", "xss"])
def test_renders_in_headless_chromium(which, pf_report, adaptive_report, xss_report):
    exe = _chromium()
    out = {"pf": pf_report, "adaptive": adaptive_report, "xss": xss_report}[which][0]
    seen = browser.check_in_browser(out / "index.html", chromium=exe)
    assert seen.errors == [], seen.errors
    assert seen.external_requests == [] and seen.requests == [seen.url]
    rep = parse_report(out / "index.html")
    drawn = [fid for fid, f in rep.figures.items() if f["svg"]]
    assert [f["id"] for f in seen.figures] == drawn
    for f in seen.figures:
        assert f["width"] > 100 and f["height"] > 100, f
    assert set(seen.tables) == set(rep.tables)
    if which == "xss":
        assert XSS in seen.title and XSS in seen.text


def test_browser_check_sees_console_errors_and_requests(tmp_path):
    exe = _chromium()
    page = tmp_path / "bad.html"
    page.write_text('<!DOCTYPE html><html><body><figure id="f"><svg width="10" height="0"></svg></figure>'
                    '<img src="missing.png"><script>console.error("boom")</script></body></html>')
    seen = browser.check_in_browser(page, chromium=exe)
    assert any("boom" in e for e in seen.errors)
    assert any("missing.png" in u for u in seen.requests)
    assert seen.figures == [{"id": "f", "width": 10, "height": 0}]


# ----------------------------------------------------------------------------- units


def test_settling_time_closed_forms():
    t = np.linspace(0, 10, 1001)
    d = 2.0 * np.exp(-t)
    # |d| <= 0.01 from t = ln(200) on, to the grid
    assert settling_time(t, d, 0.01) == pytest.approx(np.log(200.0), abs=0.01)
    assert settling_time(t, np.zeros_like(t), 0.01) == 0.0
    assert settling_time(t, np.ones_like(t), 0.01) == math.inf
    bump = d.copy()
    bump[800] = 0.5  # leaves the band at t = 8 and comes back
    assert settling_time(t, bump, 0.01) == pytest.approx(8.01)


def _measurements(**kw):
    t = np.linspace(0, 5, 51)
    base = dict(status="completed", reason="", t_end=5.0, t_final=5.0, time=t, dist=np.exp(-3 * t),
                max_abs_u=(1.0, 2.0, 3.0, 4.0), min_singular_distance=1.0, disk_margins={"xi": 1.4, "zeta": 0.3},
                orbit_stable=None, why={"orbit": "orbit analysis not available"})
    base.update(kw)
    return Measurements(**base)


def test_requirements_defaults_and_unavailable_measurements():
    table = evaluate_requirements(None, _measurements()).set_index("requirement")
    assert table.loc["completed", "status"] == "pass"
    assert table.loc["min_disk_margin", "status"] == "fail" and table.loc["min_disk_margin", "value"] == 0.3
    assert "zeta" in table.loc["min_disk_margin", "measured"]
    assert table.loc["orbit_stable", "status"] == "not required"
    assert table.loc["max_abs_u", "status"] == "not required" and table.loc["max_abs_u", "value"] == 4.0
    # required but not measurable: fails and says why, with no number
    req = RequirementsSection(orbit_stable=True, min_disk_margin=0.2)
    table = evaluate_requirements(req, _measurements(min_singular_distance=None, why={"singular": "domain analysis failed"}))
    table = table.set_index("requirement")
    assert table.loc["orbit_stable", "status"] == "fail" and table.loc["orbit_stable", "measured"] == "not available"
    assert "not available" in table.loc["orbit_stable", "note"]
    assert table.loc["min_singular_distance", "status"] == "fail" and math.isnan(table.loc["min_singular_distance", "value"])
    assert table.loc["min_disk_margin", "status"] == "pass"
    stopped = evaluate_requirements(None, _measurements(status="stopped", reason="det at t = 2", t_end=2.0)).set_index("requirement")
    assert stopped.loc["completed", "status"] == "fail" and stopped.loc["completed", "note"] == "det at t = 2"


def test_requirements_pe_rows_only_for_adaptive():
    m = _measurements(adaptive=True, pe={"r": (False, 1e-10), "c1": (True, 0.3), "c2": (True, 0.2)}, pe_threshold=1e-4)
    table = evaluate_requirements(RequirementsSection(persistently_excited=("r", "c1")), m).set_index("requirement")
    assert table.loc["persistently_excited_r", "status"] == "fail"
    assert table.loc["persistently_excited_c1", "status"] == "pass"
    assert table.loc["persistently_excited_c2", "status"] == "not required"
    assert "persistently_excited_r" not in evaluate_requirements(None, _measurements()).set_index("requirement").index


def test_inline_svg_is_inert_and_prefixed():
    svg = ('<?xml version="1.0"?>\n<!DOCTYPE svg>\n<svg width="10pt" height="10pt"><metadata>x</metadata>'
           '<!-- --><script>alert(1)</script> --><defs><path id="m1"/></defs><use xlink:href="#m1"/>'
           '<g clip-path="url(#p1)"/></svg>')
    with pytest.raises(ValueError, match="script"):
        inline_svg(svg, "fig-a")
    clean = inline_svg(svg.replace("<script>alert(1)</script>", ""), "fig-a")
    assert clean.startswith('<svg role="img"') and "<!--" not in clean and "metadata" not in clean
    assert 'id="fig-a-m1"' in clean and 'href="#fig-a-m1"' in clean and "url(#fig-a-p1)" in clean


def test_html_table_values_are_the_csv_text():
    frame = pd.DataFrame({"x": [0.1 + 0.2, np.nan, np.inf, 1e-300], "s": ["<b>", "a&b", "", "ok"], "k": [1, 2, 3, 4],
                          "b": [True, False, True, False]})
    table = html_table(frame, "t.csv", id="t", caption="c")
    rows = list(csv.reader(csv_text(frame).splitlines()))[1:]
    for (i, cells), row in zip(table.rows, rows):
        assert [c.value for c in cells] == row
    # one format per column: 0.3 beside 1e-300 spans 300 decades, so both are scientific (6 significant digits)
    assert [c.text for c in table.rows[0][1]] == ["3.00000e-01", "<b>", "1", "true"]
    assert table.rows[1][1][0].text == "n/a" and table.rows[2][1][0].text == "inf"
    assert table.rows[3][1][0].text == "1.00000e-300"


def test_html_table_numbers_read_evenly_per_column():
    frame = pd.DataFrame({"e_pf": [0.5, 0.682512, 7.5958], "n": [1.0, 2.0, 30.0], "name": ["a", "b", "c"]})
    table = html_table(frame, "t.csv", id="t", caption="c")
    assert [cells[0].text for _, cells in table.rows] == ["0.500000", "0.682512", "7.595800"]
    assert [cells[1].text for _, cells in table.rows] == ["1", "2", "30"]
    assert all("num" in cells[0].cls.split() for _, cells in table.rows) and table.rows[0][1][2].cls == ""
    # units from mmctl.columns in the header of a column that has one
    assert dict(table.columns) == {"e_pf": "e_pf [m s]", "n": "n", "name": "name"}


def test_check_report_catches_a_wrong_number(pf_report, tmp_path):
    import shutil

    src = pf_report[0]
    dst = tmp_path / "copy"
    shutil.copytree(src, dst)
    metrics = (dst / "metrics.csv").read_text().splitlines()
    values = metrics[1].split(",")
    values[0] = repr(float(values[0]) * 1.001)
    (dst / "metrics.csv").write_text(metrics[0] + "\n" + ",".join(values) + "\n")
    problems = check_report(dst / "index.html")
    assert any("table-metrics" in p and "e_pf" in p for p in problems)


def test_run_bounded():
    assert run_bounded(lambda: 6 * 7, 30) == 42
    with pytest.raises(TimeoutError):
        run_bounded(lambda: time.sleep(30), 0.5)
    with pytest.raises(RuntimeError, match="ZeroDivisionError"):
        run_bounded(lambda: 1 / 0, 30)

    def refuse():
        raise MmctlInputError("delay.point", "not here")

    with pytest.raises(MmctlInputError) as err:  # the child's input error comes back with its own field
        run_bounded(refuse, 30)
    assert err.value.field == "delay.point" and err.value.message == "not here"


def test_orbit_section_when_the_module_is_missing(monkeypatch):
    """Before (or without) the orbit analysis the report says "not available" and a required check fails."""
    monkeypatch.setitem(sys.modules, "mmctl.analysis.orbits", None)
    s = load_scenario("fig-3.2-known-circle", ORBIT_OVERRIDES[:4] + ["sim.t_final=2", "requirements.orbit_stable=true"])
    rv = review(s, options=ReviewOptions(zero_dynamics=False))
    assert rv.sections["orbit"].status == "not available" and rv.sections["orbit"].data is None
    req = rv.requirements.set_index("requirement")
    assert req.loc["orbit_stable", "status"] == "fail" and req.loc["orbit_stable", "measured"] == "not available"
    assert "floquet.csv" not in rv.frames
    from mmctl.report.html import render_report

    html = render_report(rv)
    assert "not part of this mmctl version" in html


def test_orbit_timeout_is_reported(tmp_path):
    s = load_scenario("fig-3.2-known-circle", ORBIT_OVERRIDES[:4] + ["sim.t_final=5"])
    rv = review(s, options=ReviewOptions(orbit_timeout=0.05, zero_dynamics=False))
    assert rv.sections["orbit"].status == "timed out"
    assert "not available" in rv.requirements.set_index("requirement").loc["orbit_stable", "measured"]


def test_a_run_that_leaves_the_domain_fails_completed(tmp_path):
    out, rc, _ = _report(tmp_path, "stopped", "fig-3.4-known-ellipse-pf1",
                         ["gains.F_zeta=[1.0, 0.5]", "gains.allow_unstable=true", "initial.q=[0.1, 0.2, 2.0, 2.0, 0.0]",
                          "sim.t_final=10"], extra=["--orbit", "off"])
    assert rc == 3
    req = pd.read_csv(out / "requirements.csv").set_index("requirement")
    assert req.loc["completed", "status"] == "fail" and "det" in req.loc["completed", "note"]
    assert req.loc["min_singular_distance", "status"] == "fail"
    # the unstable zeta loop has no margins: the check fails without a number
    assert req.loc["min_disk_margin", "status"] == "fail" and "not stable" in req.loc["min_disk_margin", "measured"]
    assert check_report(out / "index.html") == []
    prov = pd.read_csv(out / "provenance.csv").set_index("key")["value"]
    assert prov["command"].startswith("mmctl report fig-3.4-known-ellipse-pf1 --set")


def test_report_writes_its_figures_as_files(adaptive_report):
    out, rc, _ = adaptive_report
    for fig_id in ADAPTIVE_FIGURES:
        svg = (out / f"{fig_id}.svg").read_text()
        assert "<svg" in svg and len(svg) > 2000, fig_id
        assert (out / f"{fig_id}.png").read_bytes().startswith(b"\x89PNG"), fig_id


def test_report_documents_the_units_of_its_columns(pf_report):
    from mmctl.columns import UNKNOWN

    out, rc, _ = pf_report
    rows = pd.read_csv(out / "columns.csv", keep_default_na=False)
    files = {p.name for p in out.glob("*.csv")} - {"columns.csv"}
    assert set(rows["file"]) == files
    assert not rows.loc[rows["unit"] == UNKNOWN, ["file", "column"]].values.tolist()
