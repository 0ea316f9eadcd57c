"""The thesis reproduction's index: a report per figure, Table 3.1 side by side, where we differ.

:func:`figure_report` is the job :func:`mmctl.report.reproduce.reproduce` runs for every figure
scenario (a full design-review report in ``DIR/<name>/index.html``); :func:`write_index`
writes ``DIR/index.html`` from what the jobs wrote to disk:

* ``figures.csv``: one row per figure report (verdict, failed requirements, link);
* ``table_3_1_side_by_side.csv``: per initial condition the thesis's e_PF beside ours
  times the one common scale per controller (ERRATA 10) and the ratio;
* ``differences.csv``: where our findings differ from the thesis's text and why, every
  number computed from the runs' CSVs (Table 3.1's scale and rows, PF2's exact ξ1 decay,
  Chapter 4's estimates and their persistence of excitation, the internal dynamics and
  Floquet analysis of the velocity-tracking loops), plus the ERRATA that change a result.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np
import pandas as pd

from markupsafe import Markup

from mmctl.report.html import IndexEntry, csv_text, html_table, render_index

__all__ = ["figure_report", "side_by_side", "differences", "write_index", "DIFFERENCE_COLUMNS"]

#: Columns of ``differences.csv``.
DIFFERENCE_COLUMNS = ("topic", "thesis", "finding", "why", "source")


def figure_report(name: str, out_dir: str, *, orbit_timeout: float = 120.0, force: bool = False,
                  command: str | None = None) -> dict:
    """Review bundled scenario ``name`` and write its report to ``out_dir/name/``; returns its ``runs.csv`` row.

    Besides the report's files, writes ``trajectory.svg`` (as ``mmctl simulate`` does) and
    ``provenance.json``; the folder is an :class:`mmctl.outdir.OutputFolder` with its own
    ``manifest.json``.
    """
    from mmctl.outdir import OutputFolder
    from mmctl.report.figures import trajectory_svg
    from mmctl.report.html import write_report
    from mmctl.report.review import ReviewOptions, review
    from mmctl.scenario import load_scenario

    scenario = load_scenario(name)
    command = command or f"mmctl reproduce ({name})"
    with OutputFolder(Path(out_dir) / name, force=force, command=command) as folder:
        rv = review(scenario, options=ReviewOptions(orbit_timeout=orbit_timeout), command=command)
        write_report(rv, folder)
        folder.write_text("trajectory.svg", trajectory_svg(rv.result.timeseries, rv.curve))
        folder.write_provenance(scenario=scenario)
    extra = {}
    if rv.sections["excitation"].ok:
        extra = {f"pe_{p}": v.excited for p, v in rv.sections["excitation"].data[0].verdicts.items()}
    return {
        "name": name, **rv.result.metrics, "wall_time": rv.result.wall_time, **extra,
        "report": f"{name}/index.html", "verdict": "pass" if rv.passed else "fail", "failed": ";".join(rv.failed),
        "report_time": sum(s.wall_time for s in rv.sections.values()),
    }


def side_by_side(table: pd.DataFrame) -> pd.DataFrame:
    """Table 3.1 as the thesis prints it (one row per initial condition), ours beside it.

    ``table`` is :func:`mmctl.report.reproduce.table_3_1` (columns ``ic, controller, e_pf,
    e_pf_thesis, scale, ratio``).  Columns: ``ic``, and per controller ``<c>_thesis``,
    ``<c>_ours`` (the integral (3.42)), ``<c>_scaled`` (times the common scale), ``<c>_ratio``
    (thesis / scaled), with ``<c>`` one of ``pf1_literal`` (variant thesis-3.30), ``pf1_exact``,
    ``pf2``.
    """
    labels = {"pf1-thesis-3.30": "pf1_literal", "pf1-exact": "pf1_exact", "pf2": "pf2"}
    out = pd.DataFrame({"ic": sorted(set(table["ic"]))})
    for ctrl, label in labels.items():
        part = table[table["controller"] == ctrl].set_index("ic")
        if part.empty:
            continue
        out[f"{label}_thesis"] = out["ic"].map(part["e_pf_thesis"])
        out[f"{label}_ours"] = out["ic"].map(part["e_pf"])
        out[f"{label}_scaled"] = out["ic"].map(part["e_pf"] * part["scale"])
        out[f"{label}_ratio"] = out["ic"].map(part["ratio"])
    return out


def _read(path: Path) -> pd.DataFrame | None:
    return pd.read_csv(path) if path.is_file() else None


def _pct(x: float) -> str:
    return f"{100 * x:.2g} %"


def _designed_xi_integral(out_dir: Path, name: str) -> float | None:
    """:math:`\\int |\\xi_1|` of the DESIGNED linear ξ response (F_t of the scenario) from the run's ξ(0)."""
    from mmctl.scenario import load_scenario
    from mmctl.synthesis import free_response

    ts = _read(out_dir / name / "timeseries.csv")
    if ts is None:
        return None
    scenario = load_scenario(name)
    t = ts["t"].to_numpy()
    x, _ = free_response("xi", np.asarray(scenario.gains.F_t, dtype=float)[None, :], [ts["xi1"].iloc[0], ts["xi2"].iloc[0]], t)
    return float(np.trapezoid(np.abs(x[:, 0]), t))


def _adder(rows: list):
    """``add(topic, thesis, finding, why, source)`` appending one row of ``differences.csv`` to ``rows``."""

    def add(topic, thesis, finding, why, source):
        rows.append({"topic": topic, "thesis": thesis, "finding": finding, "why": why, "source": source})

    return add


def _table_3_1_differences(out_dir: Path, table: pd.DataFrame) -> list[dict]:
    """Table 3.1: the common scale, the PF1 variants and PF2's rows 1-4."""
    rows = []
    add = _adder(rows)
    sbs = side_by_side(table) if len(table) else pd.DataFrame()
    if "pf1_literal_ratio" in sbs:
        scale = float(table.loc[table["controller"] == "pf1-thesis-3.30", "scale"].iloc[0])
        dev = float(np.max(np.abs(sbs["pf1_literal_ratio"] - 1)))
        add("Table 3.1: scale of e_PF",
            "e_PF of Eq. (3.42), Table 3.1",
            f"the thesis's values are {scale:.4g} times our integral (3.42), one common scale for all rows (least squares); "
            f"after it the literal-(3.30) PF1 column matches the thesis to within {_pct(dev)}",
            "ERRATA 10: likely a trapezoid sum over a 0.06 s output grid without the time step; we compute (3.42) as written",
            "table_3_1.csv")
    if "pf1_exact_ratio" in sbs:
        dev = np.abs(sbs["pf1_exact_ratio"] - 1)
        worst = sbs["ic"].iloc[int(np.argmax(dev))]
        scale = float(table.loc[table["controller"] == "pf1-exact", "scale"].iloc[0])
        add("Table 3.1: PF1 with the exact derivative",
            "PF1 column of Table 3.1",
            f"our default PF1 (exact derivative of the closest-point parameter) differs from the thesis's column by up to "
            f"{_pct(float(dev.max()))} (row {worst}) after its own common scale {scale:.4g}; the literal (3.30) reproduces it",
            "ERRATA 5: η2 = ⟨σ′(λ), ẏ⟩ of Eq. (3.30) is not dλ*/dt, so the thesis's tangential channel is not linearized; "
            "the table was computed with the literal formula",
            "table_3_1.csv")
    if "pf2_ours" in sbs and len(sbs) >= 4:
        first4 = sbs[sbs["ic"] <= 4]
        ours = first4["pf2_ours"].to_numpy()
        thesis = first4["pf2_thesis"].to_numpy()
        designed = [_designed_xi_integral(out_dir, f"table-3.1-ic{ic}-pf2") for ic in first4["ic"]]
        design_text = ""
        if all(d is not None for d in designed):
            rel = float(np.max(np.abs(ours / np.asarray(designed) - 1)))
            design_text = (f"; it equals ∫|ξ1| of the designed linear response from ξ1(0) (double pole of F_t) to within "
                           f"{rel:.1e}")
        pf2_scale = float(table.loc[table["controller"] == "pf2", "scale"].iloc[0])
        add("Table 3.1: PF2 rows 1-4",
            "PF2 column of Table 3.1 (rows 1-4 differ)",
            f"our PF2 e_PF is {ours.min():.4f} .. {ours.max():.4f} for rows 1-4 (spread {_pct(ours.max() / ours.min() - 1)})"
            f"{design_text}, whereas the thesis's PF2 column spreads by {_pct(thesis.max() / thesis.min() - 1)} over rows 1-4; "
            f"PF2's common scale is {pf2_scale:.4g}, not the PF1 column's",
            "for PF2 the distance to the osculating circle equals the distance to the ellipse on the normal line, and the "
            "frozen-κ differential is exact for ξ1, so ξ1 decays exactly as designed from the same ξ1(0) = 0.1 m in every "
            "row; the thesis's row-to-row differences are not explained by the controller as printed",
            "table_3_1.csv, table-3.1-ic*-pf2/timeseries.csv")
    return rows


def _chapter4_differences(out_dir: Path) -> list[dict]:
    """Chapter 4: the unknown circle's estimates, the algebraic radius, the ellipse's osculating estimates."""
    rows = []
    add = _adder(rows)
    est = _read(out_dir / "fig-4.2-unknown-circle" / "estimates.csv")
    pe = _read(out_dir / "fig-4.2-unknown-circle" / "pe_verdicts.csv")
    if est is not None and pe is not None and len(est):
        last = est.iloc[-1]
        pr = pe.set_index("parameter")
        add("Fig. 4.4: r̂ does not converge",
            "ĉ converges but r̂ does not (Sec. 4.2.2)",
            f"the same: at t = {last['t']:g} s |ĉ − c| = {last['c_err']:.3g} m while r̂ = {last['r_hat']:.4g} m (true "
            f"{last['r_true']:g} m); the regressor is {'not ' if not pr.loc['r', 'excited'] else ''}persistently exciting in "
            f"r (min e_r/λ_max = {pr.loc['r', 'min_relative']:.2g}, threshold {pr.loc['r', 'threshold']:g}) and is in c1, c2 "
            f"(min e/λ_max {pr.loc['c1', 'min_relative']:.2g}, {pr.loc['c2', 'min_relative']:.2g})",
            "on the converged orbit ξ2 = 0, so the regressor's first entry vanishes and r is not excited; v_t uses the "
            "measured ξ, so r̂ does not enter the distance channel and the objective is met anyway (ERRATA 14)",
            "fig-4.2-unknown-circle/estimates.csv, pe_verdicts.csv")
    alg = _read(out_dir / "fig-4.2-unknown-circle-algebraic" / "estimates.csv")
    if alg is not None and len(alg):
        last = alg.iloc[-1]
        add("Beyond the thesis: the algebraic radius",
            "(none: the thesis has only the gradient law)",
            f"with r̂ = ‖p − ĉ‖ − ξ1 the radius is recovered: |r̂ − r| = {abs(last['r_err']):.2g} m at t = {last['t']:g} s",
            "r̂ is exact whenever ĉ is, and ĉ is persistently excited",
            "fig-4.2-unknown-circle-algebraic/estimates.csv")
    ell = _read(out_dir / "fig-4.6-unknown-ellipse" / "estimates.csv")
    ell_m = _read(out_dir / "fig-4.6-unknown-ellipse" / "metrics.csv")
    if ell is not None and ell_m is not None and len(ell):
        tail = ell[ell["t"] >= ell["t"].iloc[-1] - 0.25 * ell["t"].iloc[-1]]
        add("Fig. 4.8: osculating estimates",
            "the osculating estimates do not converge while the objective is met (Sec. 4.3.2)",
            f"the same: final distance {float(ell_m['final_dist'].iloc[0]):.2g} m, while over the last quarter of the run "
            f"|r̂ − r_osc| reaches {float(np.max(np.abs(tail['r_err']))):.3g} m and |ĉ − c_osc| {float(np.max(tail['c_err'])):.3g} m",
            "the osculating circle moves along the ellipse; a law for constant parameters lags it (and r is not excited on "
            "the path, as for the circle)",
            "fig-4.6-unknown-ellipse/estimates.csv, metrics.csv")
    return rows


def _orbit_differences(out_dir: Path) -> list[dict]:
    """What the orbit analysis shows per report folder (the thesis proves no stability: "future work")."""
    rows = []
    add = _adder(rows)
    for folder in sorted(p for p in out_dir.iterdir() if p.is_dir()):
        internal = _read(folder / "internal_summary.csv")
        orbit = _read(folder / "orbit_summary.csv")
        if orbit is not None and len(orbit):
            o = orbit.iloc[0]
            evidence = [e.strip() for e in str(o.get("explanation", "") or "").split(" | ") if e.strip()]
            key = [e for e in evidence if "return map" in e] or evidence[:1]
            has_floquet = (folder / "floquet.csv").is_file()
            add(f"{folder.name}: periodic orbit",
                "no stability statement (the thesis leaves stability proofs to future work)",
                str(o.get("verdict", "")),
                "Floquet analysis of the orbit found by shooting (mmctl.analysis.orbits)" if has_floquet and not key
                else "; ".join(key) + " (all evidence in orbit_summary.csv)",
                f"{folder.name}/orbit_summary.csv" + (", floquet.csv" if has_floquet else ""))
        elif internal is not None and len(internal):
            i = internal.iloc[0]
            add(f"{folder.name}: internal dynamics",
                "no stability statement; the figures show the end effector converging",
                f"internal return map of the base heading: {i['classification']}; {i['explanation']}",
                "on the path the arm is a rigid stick towed like a trailer; whether the base settles on a periodic motion "
                "depends on the geometry (arm length against curvature radius), not on the gains",
                f"{folder.name}/internal_summary.csv")
    return rows


def _errata_differences() -> list[dict]:
    """ERRATA that change a result (not only a sign in the text)."""
    rows = []
    add = _adder(rows)
    add("Gains F_ζ", "F_ζ = [9 6 0 0; 0 0 9 6] on ζ = (y3, y4, ẏ3, ẏ4)",
        "read literally the printed matrix is not stable (eigenvalues −3, −3, 0, 0); we apply [−9, −6] to each pair (y3, ẏ3), (y4, ẏ4)",
        "ERRATA: printed gains lost their signs and the pair ordering", "docs/errata.md")
    add("Decoupling singularity", "det(dh_q G) is a product ℓ1ℓ2 (Lemma 3.2.3)",
        "det dh_q G = −(ℓ1 cos y4 + ℓ2 cos(y3 + y4)), a sum; the reports measure the distance to its zero set",
        "ERRATA 4; Lemma 3.2.3's condition is sufficient, not necessary", "docs/errata.md, */domain_summary.csv")
    return rows


def differences(out_dir, table: pd.DataFrame) -> pd.DataFrame:
    """Where our findings differ from the thesis's text and why (columns :data:`DIFFERENCE_COLUMNS`).

    Every number is computed here from ``table`` (Table 3.1) and the CSVs the per-figure
    reports wrote under ``out_dir``; a finding whose inputs are missing is left out (and
    says so).
    """
    out_dir = Path(out_dir)
    rows = (_table_3_1_differences(out_dir, table) + _chapter4_differences(out_dir) + _orbit_differences(out_dir)
            + _errata_differences())
    return pd.DataFrame(rows, columns=list(DIFFERENCE_COLUMNS))


def write_index(out_dir, *, runs: pd.DataFrame, table: pd.DataFrame, figure_names, table_names=()) -> Path:
    """Write ``index.html`` (and ``figures.csv``, ``table_3_1_side_by_side.csv``, ``differences.csv``, ``provenance.csv``).

    ``out_dir`` is an open :class:`mmctl.outdir.OutputFolder` (the files are written
    atomically and listed in its manifest; ``index.html`` last) or a folder path.
    """
    from contextlib import nullcontext

    from mmctl.outdir import OutputFolder

    opened = isinstance(out_dir, OutputFolder)
    with (nullcontext(out_dir) if opened else OutputFolder(out_dir, command="mmctl reproduce")) as folder:
        return _write_index(folder, runs=runs, table=table, figure_names=figure_names, table_names=table_names)


def _write_index(folder, *, runs, table, figure_names, table_names) -> Path:
    from mmctl import __version__
    from mmctl.outdir import git_commit
    from mmctl.report.review import _key_value_frame

    out_dir = folder.root
    by_name = runs.set_index("name")
    entries, fig_rows = [], []
    from mmctl.scenario import load_scenario

    for name in figure_names:
        description = load_scenario(name).description
        if name not in by_name.index:
            continue
        r = by_name.loc[name]
        report = r.get("report", "")
        has_report = isinstance(report, str) and bool(report) and (out_dir / report).is_file()
        failed = tuple(x for x in str(r.get("failed", "") or "").split(";") if x and x != "nan")
        verdict = str(r.get("verdict", "")) if has_report else "no report"
        entries.append(IndexEntry(name=name, description=description, href=report if has_report else f"{name}/",
                                  status=str(r["status"]), verdict=verdict, failed=failed, notes=str(r.get("reason", "") or "")))
        fig_rows.append({"name": name, "description": description, "status": r["status"], "verdict": verdict,
                         "failed": ";".join(failed), "report": report if has_report else ""})
    figures = pd.DataFrame(fig_rows, columns=["name", "description", "status", "verdict", "failed", "report"])
    folder.write_text("figures.csv", csv_text(figures))
    sbs = side_by_side(table) if len(table) else pd.DataFrame()
    table_html = None
    ratio_svg = None
    note = ""
    if len(sbs):
        folder.write_text("table_3_1_side_by_side.csv", csv_text(sbs))
        scales = {c: float(g["scale"].iloc[0]) for c, g in table.groupby("controller", sort=False)}
        note = ("ours = the integral (3.42) as written; scaled = ours × the common scale of the controller "
                "(least squares over the rows, ERRATA 10): " + ", ".join(f"{c}: {s:.4g}" for c, s in scales.items())
                + "; ratio = thesis / scaled. The thesis's PF1 column is compared with both PF1 variants.")
        names = {"pf1_literal": "PF1 (3.30)", "pf1_exact": "PF1 exact", "pf2": "PF2"}
        parts = {"thesis": "thesis", "ours": "ours (3.42)", "scaled": "ours × scale", "ratio": "ratio"}
        labels = [("ic", "IC")] + [(c, f"{names[c.rsplit('_', 1)[0]]}: {parts[c.rsplit('_', 1)[1]]}") for c in sbs.columns if c != "ic"]
        table_html = html_table(sbs, "table_3_1_side_by_side.csv", id="table-3-1", caption="Table 3.1: e_PF, the thesis beside ours",
                                columns=labels)
        from mmctl.report.figures import figure_to_svg, inline_svg, table_3_1_figure
        from mmctl.report.runfiles import write_figure

        svg = figure_to_svg(table_3_1_figure(table))
        ratio_svg = Markup(inline_svg(svg, "fig-table-3-1"))  # noqa: S704 - inline_svg made it inert
        write_figure(table_3_1_figure(table), folder, "table_3_1")
    diffs = differences(out_dir, table)
    folder.write_text("differences.csv", csv_text(diffs))
    runs_html = None
    if len(table_names):
        rows = [i for i, n in enumerate(runs["name"]) if n in set(table_names)]
        cols = [c for c in ("name", "status", "e_pf", "final_dist", "max_abs_u", "min_abs_det", "t_end", "wall_time") if c in runs]
        runs_html = html_table(runs, "runs.csv", id="table-runs", caption="Table 3.1 runs (each folder has timeseries.csv, "
                               "metrics.csv, trajectory.svg)", columns=cols, rows=rows)
    provenance = {
        "mmctl_version": __version__,
        "git_commit": git_commit() or "not a git checkout",
        "date_utc": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
        "figures": len(entries),
        "reports_failing": sum(1 for e in entries if e.verdict == "fail"),
        "table_3_1_runs": len(table),
        "output_directory": str(out_dir.resolve()),
    }
    prov_frame = _key_value_frame(provenance)
    folder.write_text("provenance.csv", csv_text(prov_frame))
    html = render_index(
        entries=entries, table=table_html, table_note=note, runs=runs_html, ratio_figure=ratio_svg,
        differences=html_table(diffs, "differences.csv", id="table-differences", caption="Where our findings differ from the thesis's text, and why"),
        provenance=html_table(prov_frame, "provenance.csv", id="table-provenance", caption="Provenance"),
    )
    return folder.write_text("index.html", html)
