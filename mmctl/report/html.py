"""Self-contained HTML design-review reports and the thesis reproduction index.

:func:`write_report` writes ``DIR/index.html`` (one file: inline CSS and SVG, no script, no
network access, opens from disk) and every CSV it was built from.  The HTML and the CSVs
come from the same DataFrames: each table says which CSV it shows (``data-csv``), each row
which CSV row (``data-row``), each cell which column (``data-column``) and the CSV's exact
text (``data-value``); the cell's visible text is the value rounded to 6 significant
digits.  Every string from a user (scenario name, description, notes, file names) goes
through Jinja2's autoescaping; figures are matplotlib SVGs made inert by
:func:`mmctl.report.figures.inline_svg`.

Contents, in order (issue 6): 1. the verdict (requirements with pass/fail, threshold and
measured value), 2. the scenario (robot: plant and controller model, path, controller,
timing law, gains), 3. figures (Fig. 3.2, Fig. 3.3, ζ, u, Fig. 4.4, PE eigenvalues, Floquet
exponents, distance to the decoupling singularity), 4. tables (metrics, poles and margins
per subsystem, Floquet exponents with attribution, zero-dynamics findings, PE verdicts),
5. provenance (mmctl version, scenario hash, solver settings, date).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from markupsafe import Markup

from mmctl.scenario import scenario_to_toml
from mmctl.scenario.describe import describe_scenario

__all__ = [
    "CSV_FLOAT_FORMAT",
    "csv_text",
    "Cell",
    "Table",
    "Figure",
    "html_table",
    "build_figures",
    "describe_scenario",
    "render_report",
    "write_report",
    "IndexEntry",
    "render_index",
]

#: How every report CSV writes floats (and what ``data-value`` holds).
CSV_FLOAT_FORMAT = "%.12g"


def csv_text(frame: pd.DataFrame) -> str:
    """The CSV text of ``frame`` exactly as a report writes it."""
    return frame.to_csv(index=False, float_format=CSV_FLOAT_FORMAT, lineterminator="\n")


def _display(value) -> str:
    """A value as shown in a table: floats to 6 significant digits."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        x = float(value)
        if math.isnan(x):
            return "n/a"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return f"{x:.6g}"
    return str(value)


def _with_unit(column: str) -> str:
    """A column's header: its name, and its unit from :mod:`mmctl.columns` when it has one."""
    from mmctl.columns import describe

    unit = describe(column)[0]
    return column if unit in ("text", "bool", "count", "1", "?", "mixed") else f"{column} [{unit}]"


def _column_format(values):
    """One number format for a whole column, so its cells read evenly (None: not a float column).

    Integral columns print as integers; otherwise fixed decimals giving the column's smallest
    magnitude 6 significant digits, or scientific notation with 6 significant digits when
    the column spans more than 6 decades or holds magnitudes below 1e-3 or above 1e6.
    """
    if not pd.api.types.is_float_dtype(values):
        return None
    x = np.asarray(values, dtype=float)
    finite = np.abs(x[np.isfinite(x)])

    def special(v):
        return _display(v) if not math.isfinite(float(v)) else None

    if finite.size == 0:
        return None
    if np.all(finite == np.round(finite)) and finite.max() < 1e15:
        return lambda v: special(v) or f"{float(v):.0f}"
    nonzero = finite[finite > 0]
    lo, hi = float(nonzero.min()), float(nonzero.max())
    if hi >= 1e6 or lo < 1e-3 or hi / lo >= 1e6:
        return lambda v: special(v) or (f"{float(v):.5e}" if float(v) != 0 else "0")
    decimals = int(min(max(5 - math.floor(math.log10(lo)), 0), 9))
    return lambda v: special(v) or f"{float(v):.{decimals}f}"


@dataclass(frozen=True)
class Cell:
    """One table cell: visible ``text``, the CSV's exact ``value``, its ``column`` and a CSS class."""

    text: str
    value: str
    column: str
    cls: str = ""


@dataclass(frozen=True)
class Table:
    """An HTML table built from (some rows and columns of) one CSV."""

    id: str
    caption: str
    csv: str
    columns: list
    rows: list
    note: str = ""


@dataclass(frozen=True)
class Figure:
    """An inline SVG figure (``svg`` None: not drawn, ``reason`` says why)."""

    id: str
    title: str
    caption: str
    csv: tuple
    svg: Markup | None = None
    reason: str = ""


def html_table(frame: pd.DataFrame, csv_name: str, *, id: str, caption: str, columns=None, rows=None, note: str = "",
               classes=None) -> Table:
    """A :class:`Table` of ``frame`` (written as ``csv_name``).

    Parameters
    ----------
    columns : sequence of str or (str, str), optional
        Columns to show (optionally with a header label); default all.
    rows : sequence of int, optional
        Row positions to show; default all.
    classes : callable, optional
        ``classes(column, value) -> str``: a CSS class for a cell.
    """
    parsed = list(csv.reader(io.StringIO(csv_text(frame))))
    header, body = parsed[0], parsed[1:]
    cols = []
    for c in (columns if columns is not None else list(frame.columns)):
        key, label = (c, _with_unit(c)) if isinstance(c, str) else c
        if key not in header:
            raise KeyError(f"{csv_name} has no column {key!r}")
        cols.append((key, label))
    shown = list(rows if rows is not None else range(len(frame)))
    formats = {key: _column_format(frame[key].iloc[shown]) for key, _ in cols}
    out_rows = []
    for i in shown:
        cells = []
        for key, _ in cols:
            raw = frame[key].iloc[i]
            text = body[i][header.index(key)]
            fmt = formats[key]
            cls = classes(key, raw) if classes else ""
            if fmt is not None:
                cls = f"{cls} num".strip()
            cells.append(Cell(text=fmt(raw) if fmt is not None else _display(raw), value=text, column=key, cls=cls))
        out_rows.append((int(i), cells))
    return Table(id=id, caption=caption, csv=csv_name, columns=cols, rows=out_rows, note=note)


# ----------------------------------------------------------------------------- figures


def _svg(fig, prefix: str) -> Markup:
    return _render(fig, prefix, None)


def _render(fig, prefix: str, files: dict | None) -> Markup:
    """The figure inlined as SVG markup; with ``files``, also its SVG text and PNG bytes."""
    from mmctl.report.figures import figure_to_svg, inline_svg

    png = None
    if files is not None:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=150, metadata={"Software": None})
        png = buf.getvalue()
    svg = figure_to_svg(fig)
    if files is not None:
        files[prefix] = (svg, png)
    # inline_svg removed comments, prolog and metadata and refuses scripts: the markup is inert
    return Markup(inline_svg(svg, prefix))  # noqa: S704


def _designed_poles(loop) -> list:
    try:
        return [complex(p) for poles in loop.controller.gains.closed_loop_poles().values() for p in np.asarray(poles)]
    except Exception:  # noqa: BLE001 - the figure is drawn without them
        return []


#: Figures whose id starts so are shown in the Robustness section (the others under Figures).
ROBUSTNESS_FIGURE_PREFIX = "fig-robustness"


def build_figures(rv, *, files: dict | None = None) -> list[Figure]:
    """The report's figures, each from the CSVs it names (a figure that does not apply says why).

    ``files``, when given, receives ``{id: (svg text, png bytes)}`` of every figure drawn, so
    that :func:`write_report` can write them beside the CSVs (``fig-trajectory.svg`` ...).
    """
    def _svg(fig, prefix):
        return _render(fig, prefix, files)
    from mmctl.report import figures as F

    f = rv.frames
    ts = f["timeseries.csv"]
    s = rv.scenario
    out = []
    circles = []
    if "estimates.csv" in f and len(f["estimates.csv"]):
        last = f["estimates.csv"].iloc[-1]
        circles.append(("estimated circle at t_end", float(last["r_hat"]), (float(last["c1_hat"]), float(last["c2_hat"]))))
    out.append(Figure(
        "fig-trajectory", "End effector and mobile base over the path (as Fig. 3.2)",
        "The path (dashed), the end effector and the base; circle and square mark the start."
        + (" Dotted: the estimated circle at the end of the run (Ch. 4)." if circles else ""),
        ("timeseries.csv", "path.csv") + (("estimates.csv",) if circles else ()),
        _svg(F.trajectory_figure(ts, None, path=f["path.csv"], circles=circles), "fig-trajectory"),
    ))
    out.append(Figure(
        "fig-outputs", "ξ1, η1 and η2 against time (as Fig. 3.3)",
        "ξ1: the transversal output (distance-like, Eq. (3.8)); η1: the path parameter λ* (unwrapped); η2: its rate. "
        + ("The dashed line is the position reference λ_ref (Eq. (3.6))." if not rv.loop.velocity_tracking
           else "The dashed line is the speed reference η2_ref (Eq. (3.21); times κ for PF2, Eq. (3.39))."),
        ("timeseries.csv",), _svg(F.outputs_figure(ts, velocity_tracking=rv.loop.velocity_tracking), "fig-outputs"),
    ))
    out.append(Figure(
        "fig-zeta", "ζ = (y3, y4) against time",
        "y3 = θ2 (elbow) and y4 = θ1 − θh (link 1 relative to the base), driven to 0 by F_ζ (Eq. (3.22c)).",
        ("timeseries.csv",), _svg(F.zeta_figure(ts), "fig-zeta"),
    ))
    out.append(Figure(
        "fig-inputs", "Inputs u against time",
        "u = (τ1, τ2, a, α): the generalized forces of the plant (Sec. 2.2).",
        ("timeseries.csv",), _svg(F.inputs_figure(ts), "fig-inputs"),
    ))
    if "domain.csv" in f:
        thr = rv.scenario.requirements.min_singular_distance if rv.scenario.requirements else None
        if thr is None:
            from mmctl.scenario import RequirementsSection

            thr = RequirementsSection().min_singular_distance
        out.append(Figure(
            "fig-domain", "Distance to the decoupling singularity",
            "Distance of (y3, y4) to the singular set l1 cos y4 + l2 cos(y3 + y4) = 0 of det dh_q G (ERRATA 4), and the determinant.",
            ("domain.csv",), _svg(F.domain_figure(f["domain.csv"], threshold=thr if thr > 0 else None), "fig-domain"),
        ))
    else:
        out.append(Figure("fig-domain", "Distance to the decoupling singularity", "", ("domain.csv",),
                          reason=_why(rv, "domain")))
    if rv.adaptive:
        if "estimates.csv" in f:
            out.append(Figure(
                "fig-estimates", "Estimates against the true values (as Fig. 4.4)",
                "r̂, ĉ1, ĉ2 of the adaptive law and the true r, c (for a curve: of the osculating circle at the closest point).",
                ("estimates.csv",), _svg(F.estimates_figure(f["estimates.csv"]), "fig-estimates"),
            ))
            thr = float(f["pe_verdicts.csv"]["threshold"].iloc[0])
            out.append(Figure(
                "fig-pe", "Persistence of excitation: eigenvalues of the Gram matrix",
                "Eigenvalues of G(t) = ∫ φφᵀ over sliding windows of T0 (Eq. (4.6)), and per parameter e_i/λ_max with the threshold δ.",
                ("pe.csv",), _svg(F.excitation_figure(f["pe.csv"], threshold=thr), "fig-pe"),
            ))
        else:
            for fid, title in (("fig-estimates", "Estimates against the true values (as Fig. 4.4)"),
                               ("fig-pe", "Persistence of excitation: eigenvalues of the Gram matrix")):
                out.append(Figure(fid, title, "", ("estimates.csv",) if fid == "fig-estimates" else ("pe.csv",),
                                  reason=_why(rv, "excitation")))
    if "floquet.csv" in f:
        out.append(Figure(
            "fig-floquet", "Floquet exponents of the periodic orbit",
            "Exponents log|μ|/T (with imaginary parts) of the monodromy matrix, and the designed poles of the linear subsystems.",
            ("floquet.csv",), _svg(F.floquet_figure(f["floquet.csv"], _designed_poles(rv.loop)), "fig-floquet"),
        ))
    else:
        out.append(Figure("fig-floquet", "Floquet exponents of the periodic orbit", "", ("floquet.csv",), reason=_why(rv, "orbit")))
    if "robustness_continuation.csv" in f:
        bounds = f.get("robustness_boundaries.csv")
        out.append(Figure(
            "fig-robustness-stability", "Stability chart: the orbit continued in the input gain k (all channels)",
            "Transverse Floquet exponents along the continuation from k = 1 down and up (both branches), the boundaries "
            "marked (dashed): where the orbit stops being orbitally asymptotically stable or stops existing.",
            ("robustness_continuation.csv",) + (("robustness_boundaries.csv",) if bounds is not None and len(bounds) else ()),
            _svg(F.stability_chart(f["robustness_continuation.csv"], bounds if bounds is not None and len(bounds) else None,
                                   parameter_name="input gain k (all channels)"), "fig-robustness-stability"),
        ))
    if "robustness_verification_returns.csv" in f and len(f["robustness_verification_returns.csv"]):
        out.append(Figure(
            "fig-robustness-verification", "Verification runs: distance lap by lap",
            "Each margin end's runs at 0.95x and 1.05x: the distance of every Poincaré return from the orbit at the run's "
            "value (lap 0: the start), or between consecutive returns where no orbit was found (the panel's title says "
            "which); inside runs must converge, outside runs must not.",
            ("robustness_verification_returns.csv",),
            _svg(F.verification_figure(f["robustness_verification_returns.csv"]), "fig-robustness-verification"),
        ))
    return out


def _why(rv, name: str) -> str:
    sec = rv.sections.get(name)
    if sec is None:
        return "not run"
    if sec.ok:
        return sec.message
    return f"{sec.status}: {sec.message}" if sec.message else sec.status


# ----------------------------------------------------------------------------- scenario in words


def _num(x) -> str:
    return f"{x:.6g}"


def _vec(v) -> str:
    return "(" + ", ".join(_num(x) for x in v) + ")"


# ----------------------------------------------------------------------------- rendering


def _environment():
    import jinja2

    return jinja2.Environment(
        loader=jinja2.PackageLoader("mmctl.report", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )


def _css() -> Markup:
    from importlib import resources

    return Markup(resources.files("mmctl.report").joinpath("templates", "style.css").read_text(encoding="utf-8"))  # noqa: S704


def _status_class(column, value) -> str:
    if column == "status":
        return "status-" + str(value).replace(" ", "-")
    return ""


def _tables(rv) -> list[Table]:
    f = rv.frames
    out = [
        html_table(f["metrics.csv"], "metrics.csv", id="table-metrics", caption="Metrics of the run",
                   note="e_pf is Eq. (3.42) as written (trapezoid rule on the output grid); winding: turns of the end effector "
                        "about the curve's centroid; laps: progress of λ*/2π."),
    ]
    if "gains.csv" in f:
        out.append(html_table(f["gains.csv"], "gains.csv", id="table-gains", caption="Poles and margins per linear subsystem",
                              note="Margins at the plant input of each linear subsystem (loop-at-a-time for ζ, worst channel); "
                                   "gm is a factor, pm in degrees, delay margin and settling time in seconds, disk margin the "
                                   "balanced α_max. These are the margins of the feedback-linearized loop (exact cancellation)."))
    if "orbit_summary.csv" in f:
        out.append(html_table(f["orbit_summary.csv"], "orbit_summary.csv", id="table-orbit",
                              caption="Periodic orbit: verdict and evidence (mmctl.analysis.orbits)"))
    if "floquet.csv" in f:
        fl = f["floquet.csv"]
        cols = [c for c in ("mode", "exponent_real", "exponent_imag", "multiplier_abs", "attribution", "block_size",
                            "block_mean_real", "designed_pole_real", "designed_pole_imag") if c in fl]
        out.append(html_table(fl, "floquet.csv", id="table-floquet", caption="Floquet exponents with attribution",
                              columns=cols,
                              note="Exponents log|μ|/T from the periodic Schur decomposition; repeated designed poles are "
                                   "matched as blocks (block mean). What no designed pole explains is the internal "
                                   "(zero-dynamics) mode. All columns are in floquet.csv."))
    if "internal_modes.csv" in f and len(f["internal_modes.csv"]):
        im = f["internal_modes.csv"]
        out.append(html_table(im, "internal_modes.csv", id="table-internal-modes",
                              caption="Internal modes: what moves (eigenvector in internal_modes.csv)",
                              columns=[c for c in ("mode", "exponent_real", "exponent_imag", "multiplier_abs", "words") if c in im]))
    if "floquet_checks.csv" in f:
        out.append(html_table(f["floquet_checks.csv"], "floquet_checks.csv", id="table-floquet-checks",
                              caption="Floquet self-checks (trivial multiplier, Liouville identity) and numerics"))
    if "zero_dynamics.csv" in f:
        out.append(html_table(f["zero_dynamics.csv"], "zero_dynamics.csv", id="table-zero-dynamics",
                              caption="Zero-dynamics findings (Lemma 3.2.1, Appendix B)"))
        out.append(html_table(f["zero_dynamics_spectrum.csv"], "zero_dynamics_spectrum.csv", id="table-zero-dynamics-spectrum",
                              caption="Closed-loop Jacobian at a point of Z* (reference at rest): eigenvalues"))
    if "internal_summary.csv" in f:
        out.append(html_table(f["internal_summary.csv"], "internal_summary.csv", id="table-internal",
                              caption="Internal dynamics on the path: return map of the base heading over one lap (Remarks 3.2.1, 3.2.2)"))
        if len(f["internal_orbits.csv"]):
            out.append(html_table(f["internal_orbits.csv"], "internal_orbits.csv", id="table-internal-orbits",
                                  caption="Fixed points of the internal return map (periodic orbits of the closed loop)"))
    if "domain_summary.csv" in f:
        out.append(html_table(f["domain_summary.csv"], "domain_summary.csv", id="table-domain",
                              caption="Domain along the run: decoupling determinant (ERRATA 4) and the domain W of Prop. 3.2.1"))
    if "pe_verdicts.csv" in f:
        out.append(html_table(f["pe_verdicts.csv"], "pe_verdicts.csv", id="table-pe",
                              caption="Persistence of excitation per parameter (Eq. (4.6))",
                              note="Excited iff e_i = 1/(G⁻¹)_ii ≥ δ λ_max(G) in every window of length T0 "
                                   "(mmctl.analysis.excitation explains δ)."))
        est = f["estimates.csv"]
        cols = [c for c in ("t", "r_hat", "r_true", "c1_hat", "c1_true", "c2_hat", "c2_true", "r_err", "c_err") if c in est]
        out.append(html_table(est, "estimates.csv", id="table-estimates", caption="Estimates at the end of the run",
                              columns=cols, rows=[len(est) - 1]))
    return out


def _robustness_tables(rv) -> list[Table]:
    """The Robustness section's tables (empty when it did not run)."""
    f = rv.frames
    offsets = []
    if "robustness_offsets.csv" in f:
        ocols = [c for c in ("quantity", "unit", "lower", "lower_type", "lower_verified", "upper", "upper_type", "upper_verified",
                             "u_max", "tolerance", "horizon", "runs") if c in f["robustness_offsets.csv"]]
        runs = f["robustness_offset_runs.csv"]
        rcols = [c for c in ("quantity", "bound", "value", "factor", "side", "reaches", "agrees", "tail_max_distance", "outcome",
                             "evidence") if c in runs]
        ver = [i for i, role in enumerate(runs["role"]) if role == "verification"] if "role" in runs else None
        offsets.append(
            html_table(f["robustness_offsets.csv"], "robustness_offsets.csv", id="table-robustness-offsets",
                       caption="Largest initial offsets from which the saturated loop reaches the path (mmctl.analysis.margins.offset_margins)",
                       columns=ocols,
                       note="From the scenario's start moved onto the path: the end effector moved along the path normal (distance, "
                            "negative inside the curve) or the robot turned about its end effector (heading). Reaches: the run "
                            "completes and the true end effector's |distance| stays <= tolerance over the last quarter of the "
                            "horizon. A type 'not lost within [..]' is the searched range's end (no loss found there)."))
        if ver:
            offsets.append(html_table(
                runs, "robustness_offset_runs.csv", id="table-robustness-offset-verification",
                caption="Verification runs of the offset margins: 0.95x (must reach) and 1.05x (must not)", columns=rcols,
                rows=ver, note="robustness_offset_runs.csv holds every simulation of the search (reference, scan, bisection)."))
    if "robustness_margins.csv" not in f:
        return offsets
    mcols = [c for c in ("quantity", "channel", "nominal", "lower", "lower_type", "upper", "upper_type",
                         "residual_distance_nominal", "residual_distance_max", "verified") if c in f["robustness_margins.csv"]]
    vcols = [c for c in ("quantity", "channel", "bound", "value", "factor", "side", "converged", "decided", "agrees", "ratio",
                         "measured_from", "start_distance", "laps_watched", "window", "evidence")
             if c in f["robustness_verification.csv"]]
    return [
        html_table(f["robustness_margins.csv"], "robustness_margins.csv", id="table-robustness-margins",
                   caption="Nonlinear margins of the orbit (continuation + bracketing, mmctl.analysis.margins)", columns=mcols,
                   note="Input gain: the plant input scaled by k (all channels); plant mismatch: one plant parameter varied, the "
                        "controller's model fixed; the interval with an orbitally asymptotically stable orbit. An end whose type "
                        "is 'none in range' is the searched range's end (the margin is beyond it). Residual distance: max |dist| "
                        "of the true end effector on the orbit [m]."),
        html_table(f["robustness_verification.csv"], "robustness_verification.csv", id="table-robustness-verification",
                   caption="Verification runs: the loop at 0.95x and 1.05x of each margin, started on the orbit at the boundary",
                   columns=vcols,
                   note="Each run is measured from the orbit at its value (measured_from 'orbit at the value': found by "
                        "shooting from the boundary's orbit, the Padé orbit for the delay; the start's distance from it is "
                        "start_distance), else between consecutive Poincaré returns (no orbit found there). converged: the "
                        "largest distance over a window of one oscillation of the leading multiplier (window returns) falls "
                        "at least 2x from the first window to the last and below the start's (or to the runs' accuracy, "
                        "1e-7); does not converge: it grows 2x, a distance exceeds 1000x the first (the run left the "
                        "orbit), or the run leaves the domain; laps doubled while undecided "
                        "(decided = false after the most laps agrees with neither side); ratio: per lap, of the window maxima. "
                        "agrees: decided, converged inside the margin and not outside. The input delay's runs are "
                        "delay-differential (constant initial history)."),
    ] + ([html_table(f["robustness_delay.csv"], "robustness_delay.csv", id="table-robustness-delay",
                     caption="Input delay margins of the orbit beside the linear subsystems' smallest delay margin",
                     columns=[c for c in ("insertion_point", "delay_margin", "type", "pade_order", "change_last_doubling",
                                          "linear_min_delay_margin", "linear_subsystem", "ratio_to_linear", "verified",
                                          "explanation") if c in f["robustness_delay.csv"]],
                     note="A pure delay on all four channels: Floquet of the loop with the [n/n] Padé approximant of "
                          "exp(-s d) per channel (the margin located again with lower orders: change_last_doubling), "
                          "verified by simulating the delay-differential loop at 0.95x and 1.05x. Requirement "
                          "min_delay_margin gates the physical-input ('input') margin.")]
         if "robustness_delay.csv" in f else []) + offsets


def _unavailable(rv) -> list[tuple[str, str, str]]:
    """Analyses that did not run: (name, status, why)."""
    labels = {"gains": "Poles and margins", "domain": "Domain along the run", "zero_dynamics": "Zero dynamics (Z, Z*)",
              "internal_map": "Internal return map", "orbit": "Periodic orbit and Floquet exponents",
              "excitation": "Persistence of excitation", "robustness": "Robustness (nonlinear margins of the orbit)",
              "robustness_offsets": "Robustness (initial offsets under saturation)"}
    return [(labels.get(k, k), sec.status, sec.message) for k, sec in rv.sections.items() if not sec.ok]


def render_report(rv, *, figures=None) -> str:
    """The report's HTML text (see the module notes for its contents)."""
    figures = build_figures(rv) if figures is None else figures
    req = rv.frames["requirements.csv"]
    verdict_table = html_table(
        req, "requirements.csv", id="table-requirements", caption="Requirements",
        columns=[("requirement", "requirement"), ("description", "what"), ("threshold", "threshold"),
                 ("measured", "measured"), ("status", "status"), ("note", "note")],
        classes=_status_class,
    )
    scen = rv.frames["scenario.csv"]
    robot_table = html_table(rv.frames["robot.csv"], "robot.csv", id="table-robot",
                             caption="Robot: the plant and the controller's model")
    scenario_tables = []
    for section in [x for x in dict.fromkeys(scen["section"]) if x]:
        idx = [i for i, v in enumerate(scen["section"]) if v == section]
        scenario_tables.append(html_table(scen, "scenario.csv", id=f"table-scenario-{section}", caption=f"[{section}]",
                                          columns=["key", "value"], rows=idx))
    failed = rv.failed
    n_required = int(req["required"].sum())
    files = sorted(k for k in rv.frames) + ["scenario.toml"]
    env = _environment()
    return env.get_template("report.html.j2").render(
        css=_css(),
        scenario=rv.scenario,
        description=describe_scenario(rv.scenario),
        passed=not failed,
        failed=failed,
        n_required=n_required,
        verdict_table=verdict_table,
        robot_table=robot_table,
        scenario_tables=scenario_tables,
        toml=scenario_to_toml(rv.scenario),
        figures=[fig for fig in figures if not fig.id.startswith(ROBUSTNESS_FIGURE_PREFIX)],
        tables=_tables(rv),
        robustness_tables=_robustness_tables(rv),
        robustness_figures=[fig for fig in figures if fig.id.startswith(ROBUSTNESS_FIGURE_PREFIX)],
        unavailable=_unavailable(rv),
        orbit_message=rv.sections["orbit"].message,
        provenance=html_table(rv.frames["provenance.csv"], "provenance.csv", id="table-provenance", caption="Provenance"),
        files=files,
        status=rv.result.metrics["status"],
        reason=rv.result.metrics["reason"],
    )


def write_report(rv, out_dir) -> Path:
    """Write ``index.html``, every CSV it was built from, its figures (``fig-*.svg``, ``fig-*.png``) and
    ``scenario.toml``; returns the HTML's path.

    ``out_dir`` is an open :class:`mmctl.outdir.OutputFolder` (atomic files, listed in its
    manifest) or a folder path (then written as its own output folder).  The HTML is
    rendered before any file is written and written last, after the CSVs it names.
    """
    from contextlib import nullcontext

    from mmctl.outdir import OutputFolder

    figure_files: dict = {}
    html = render_report(rv, figures=build_figures(rv, files=figure_files))
    opened = isinstance(out_dir, OutputFolder)
    with (nullcontext(out_dir) if opened else OutputFolder(out_dir, command=getattr(rv, "command", None))) as folder:
        for name, frame in rv.frames.items():
            folder.write_text(name, csv_text(frame))
        # the figures as files too (SVG and PNG), to drop into a paper
        for prefix, (svg, png) in figure_files.items():
            folder.write_text(f"{prefix}.svg", svg)
            folder.write_bytes(f"{prefix}.png", png)
        folder.write_scenario(rv.scenario)
        path = folder.write_text("index.html", html)
    return path


# ----------------------------------------------------------------------------- reproduction index


@dataclass(frozen=True)
class IndexEntry:
    """One per-figure report in the reproduction index."""

    name: str
    description: str
    href: str
    status: str
    verdict: str
    failed: tuple = ()
    notes: str = ""


def render_index(*, entries, table: Table | None, table_note: str, runs: Table | None, differences, provenance: Table,
                 title: str = "mmctl: reproduction of the thesis", ratio_figure=None) -> str:
    """The reproduction's ``index.html``: the per-figure reports, Table 3.1 side by side, where we differ."""
    env = _environment()
    return env.get_template("index.html.j2").render(
        css=_css(), title=title, entries=entries, table=table, table_note=table_note, runs=runs,
        differences=differences, provenance=provenance, ratio_figure=ratio_figure,
    )
