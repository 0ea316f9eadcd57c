"""The published findings: small CSVs in ``reports/`` and a design-review summary beside them.

:func:`write_findings` (``mmctl reproduce --findings [DIR]``) computes every finding the
README states and writes, under ``DIR`` (default ``reports/``):

* ``table_3_1.csv``: Table 3.1 as the thesis prints it, ours beside it (the integral (3.42),
  times the common scale, and the ratio), per PF1 variant and PF2 (ERRATA 5, 10);
* ``table_3_1_scale.csv``: the one common scale per controller and the range of the ratios;
* ``differences.csv``: where our findings differ from the thesis's text, and why
  (:func:`mmctl.report.reproduction_index.differences`);
* ``orbits.csv``: per velocity-tracking scenario (the bundled ``orbit-*`` ones and the
  Ch. 3 figures) the periodic orbit's verdict, period, slowest transverse exponent, the
  internal (zero-dynamics) exponent from Floquet, from the internal return map and, on a
  circle, from the closed form, and the self-checks;
* ``floquet_exponents.csv``: the Floquet exponents per orbit, one row per block of the
  periodic Schur form (the block mean: repeated designed poles split by ~1e-5 in the
  individual eigenvalues, their mean is accurate to ~1e-10), with the attribution;
* ``pe.csv``: the persistence-of-excitation verdict per parameter of the Ch. 4 scenarios;
* ``estimates.csv``: the Ch. 4 estimates at the end of the run beside the true values;
* ``README.md``: the summary, rendered from these CSVs only (:func:`render_readme`), so every
  number it states is a number in a CSV.

:func:`compare_findings` compares a published directory with a fresh one within the
per-column tolerances of :data:`TOLERANCES` (stated in the README too).

Each computation goes through one small adapter (``_simulate``, ``_orbit``, ``_excitation``)
and each scenario is simulated once: the orbit analysis' transient is the run.
"""

from __future__ import annotations

import io
import math
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = [
    "Tolerance",
    "TOLERANCES",
    "KEYS",
    "FINDINGS_FILES",
    "ORBIT_SCENARIOS",
    "FIGURE_ORBIT_SCENARIOS",
    "PE_SCENARIOS",
    "table_3_1_findings",
    "orbit_findings",
    "excitation_findings",
    "difference_findings",
    "compute_findings",
    "render_readme",
    "write_findings",
    "compare_frame",
    "compare_findings",
]

#: Bundled velocity/position-tracking orbit scenarios (``orbit-*.toml``).
ORBIT_SCENARIOS = (
    "orbit-circle-l0.5", "orbit-circle-l0.7", "orbit-circle-l1.0", "orbit-circle-position-l0.5",
    "orbit-ellipse-l0.5", "orbit-ellipse-l0.7", "orbit-ellipse-l1.0",
)
#: The Ch. 3 figure scenarios with velocity tracking (their orbit verdict enters differences.csv).
FIGURE_ORBIT_SCENARIOS = ("fig-3.2-known-circle", "fig-3.4-known-ellipse-pf1", "fig-3.7-ellipse-pf2")
#: The Ch. 4 (adaptive) scenarios.
PE_SCENARIOS = ("fig-4.2-unknown-circle", "fig-4.2-unknown-circle-algebraic", "fig-4.6-unknown-ellipse")

#: The files :func:`write_findings` writes (CSVs in this order, then the README).
FINDINGS_FILES = ("table_3_1.csv", "table_3_1_scale.csv", "differences.csv", "orbits.csv", "floquet_exponents.csv",
                  "pe.csv", "estimates.csv")

#: Row keys of each CSV (rows are matched on them).
KEYS = {
    "table_3_1.csv": ("ic",),
    "table_3_1_scale.csv": ("controller",),
    "differences.csv": ("topic",),
    "orbits.csv": ("scenario",),
    "floquet_exponents.csv": ("scenario", "block"),
    "pe.csv": ("scenario", "parameter"),
    "estimates.csv": ("scenario",),
}


@dataclass(frozen=True)
class Tolerance:
    """How a column is compared: ``|a - b| <= atol + rtol * max(|a|, |b|)``.

    ``text`` columns are compared as text; with ``numbers_in_text`` the numbers inside the
    text are compared to one unit of their last printed digit (at least ``atol``) and the
    rest exactly.  Two NaN are equal; NaN and a number are not.
    """

    rtol: float = 0.0
    atol: float = 0.0
    text: bool = False
    numbers_in_text: bool = False
    why: str = ""


_EXACT = Tolerance(why="data, not computed")
_TEXT = Tolerance(text=True, why="a verdict or a label: must be the same words")
_WORDS = Tolerance(text=True, numbers_in_text=True, atol=1e-6,
                   why="words exactly; each number to one unit of its last printed digit (numbers below 1e-6 are noise floors)")
_EPF = Tolerance(rtol=1e-6, why="integral (3.42) of a DOP853 run at rtol 1e-9 (its reproducibility is ~1e-8)")
_PERIOD = Tolerance(atol=1e-8, why="shooting tolerance 1e-9 on the closing residual")
_EXPONENT = Tolerance(atol=1e-7, why="block means agree with the designed poles to ~1e-10; 1e-7 leaves room for platforms")
_CLOSED = Tolerance(rtol=1e-10, why="a closed form: no integration (written with 12 digits)")
_NOISE = Tolerance(atol=1e-8, why="a residual at round-off / integration-error level: both must stay below 1e-8")
_PE = Tolerance(rtol=1e-3, atol=1e-9, why="ratio of Gram-matrix quantities; below 1e-9 it is the numerical floor")
_ESTIMATE = Tolerance(rtol=1e-5, atol=1e-8, why="an adaptive run at rtol 1e-9 (the gradient law with large gains amplifies errors)")

#: Per file, per column: how the published value is compared with a fresh one.
TOLERANCES = {
    "table_3_1.csv": {
        "ic": _EXACT,
        **{f"{c}_thesis": _EXACT for c in ("pf1_literal", "pf1_exact", "pf2")},
        **{f"{c}_{k}": _EPF for c in ("pf1_literal", "pf1_exact", "pf2") for k in ("ours", "scaled", "ratio")},
    },
    "table_3_1_scale.csv": {
        "controller": _TEXT, "thesis_column": _TEXT, "rows": _EXACT,
        "scale": _EPF, "ratio_min": _EPF, "ratio_max": _EPF, "max_deviation": Tolerance(atol=1e-6, why="1 - ratio, ratios to 1e-6"),
    },
    "differences.csv": {c: _WORDS for c in ("topic", "thesis", "finding", "why", "source")},
    "orbits.csv": {
        "scenario": _TEXT, "arm_length": _EXACT, "radius": _EXACT, "status": _TEXT, "stable": _TEXT,
        "period": _PERIOD, "period_reference": _CLOSED,
        "slowest_transverse_exponent": _EXPONENT,
        "internal_exponent_floquet": _EXPONENT, "internal_exponent_map": _EXPONENT, "internal_exponent_closed_form": _CLOSED,
        "internal_floquet_vs_map": _NOISE, "internal_floquet_vs_closed_form": _NOISE,
        "relative_rotation_turns_per_lap": Tolerance(atol=1e-6, why="the internal return map on a 256-point grid, root-found"),
        "designed_max_error": _NOISE, "liouville_relative": _NOISE, "trivial_multiplier_error": _NOISE,
        "closing_residual": _NOISE, "verdict": _WORDS,
    },
    "floquet_exponents.csv": {
        "scenario": _TEXT, "block": _EXACT, "block_size": _EXACT, "attribution": _TEXT,
        "exponent_real": _EXPONENT, "log_multiplier_per_lap": Tolerance(atol=1e-5, why="exponent times the period (up to 28 x 6.28)"),
        "designed_pole_real": _EXACT,
    },
    "pe.csv": {
        "scenario": _TEXT, "parameter": _TEXT, "excited": _TEXT, "min_relative": _PE, "final_relative": _PE,
        "final_level": _PE, "threshold": _EXACT, "window": _CLOSED, "windows": _EXACT,
    },
    "estimates.csv": {
        "scenario": _TEXT, "status": _TEXT, "t_end": _EXACT, "final_dist": Tolerance(atol=1e-9, why="converged distance"),
        **{c: _ESTIMATE for c in ("r_hat", "r_true", "r_err", "c1_hat", "c1_true", "c2_hat", "c2_true", "c_err",
                                  "tail_max_abs_r_err", "tail_max_c_err")},
    },
}


# ----------------------------------------------------------------------------- adapters
# The only call sites of the library's run and analysis functions (their signatures move).


def _simulate(name: str):
    """``(scenario, loop, result)`` of bundled scenario ``name``, simulated once."""
    from mmctl.run import run_scenario
    from mmctl.scenario import load_scenario

    run = run_scenario(load_scenario(name))
    return run.scenario, run.loop, run.result


def _orbit(name: str):
    """``(scenario, OrbitAnalysis)``; the analysis' transient is the scenario's run (simulated once)."""
    from mmctl.analysis.orbits import OrbitOptions, analyze_orbit
    from mmctl.run import run_scenario
    from mmctl.scenario import load_scenario

    run = run_scenario(load_scenario(name))
    return run.scenario, analyze_orbit(run.loop, run.x0, transient=run.result, sim_options=run.options,
                                       options=OrbitOptions(), name=run.name)


def _excitation(loop, result):
    """``(ExcitationAnalysis, estimates frame)`` of an adaptive run, with the analysis' defaults."""
    from mmctl.analysis.excitation import excitation_tables

    return excitation_tables(loop, result.timeseries)


# ----------------------------------------------------------------------------- findings


def table_3_1_findings() -> tuple[dict, pd.DataFrame, dict]:
    """Table 3.1 from its 15 runs.

    Returns
    -------
    frames : dict
        ``table_3_1.csv`` (:func:`mmctl.report.reproduction_index.side_by_side`) and ``table_3_1_scale.csv``.
    table : DataFrame
        The long table of :func:`mmctl.report.reproduce.table_3_1` (input of :func:`difference_findings`).
    pf2_runs : dict
        ``{name: timeseries}`` of the PF2 runs (``t, xi1, xi2``), which ``differences`` reads.
    """
    from mmctl.outputs import OsculatingOutput
    from mmctl.report.reproduction_index import side_by_side
    from mmctl.report.reproduce import table_3_1, table_3_1_scenarios

    e_pf, pf2_runs = {}, {}
    for ic, ctrl, name in table_3_1_scenarios():
        _, loop, result = _simulate(name)
        e_pf[(ic, ctrl)] = float(result.metrics["e_pf"])
        if isinstance(loop.output_map, OsculatingOutput):  # PF2's runs: differences() reads their exact xi1 decay
            pf2_runs[name] = result.timeseries[["t", "xi1", "xi2"]]
    table = table_3_1(e_pf)
    column = {"pf1-thesis-3.30": "PF1", "pf1-exact": "PF1", "pf2": "PF2"}
    rows = []
    for ctrl, grp in table.groupby("controller", sort=False):
        rows.append({"controller": ctrl, "thesis_column": column[ctrl], "rows": len(grp), "scale": float(grp["scale"].iloc[0]),
                     "ratio_min": float(grp["ratio"].min()), "ratio_max": float(grp["ratio"].max()),
                     "max_deviation": float(np.max(np.abs(grp["ratio"] - 1.0)))})
    frames = {"table_3_1.csv": side_by_side(table), "table_3_1_scale.csv": pd.DataFrame(rows)}
    return frames, table, pf2_runs


def _orbit_summary_row(name, scenario, res) -> dict:
    c = res.checks
    nan = float("nan")
    radius = getattr(scenario.path, "radius", None)
    imap = res.internal_map
    fl = res.floquet
    row = {
        "scenario": name,
        "arm_length": float(scenario.robot.l1 + scenario.robot.l2),
        "radius": float(radius) if radius is not None else nan,
        "status": res.status,
        "stable": bool(fl.orbitally_stable) if res.has_orbit else False,
        "period": float(res.period),
        "period_reference": float(c.get("period_reference", nan)),
        "slowest_transverse_exponent": float(fl.max_transverse_real) if res.has_orbit else nan,
        "internal_exponent_floquet": float(c.get("internal_floquet_exponent", nan)),
        "internal_exponent_map": float(c.get("internal_map_exponent", nan)),
        "internal_exponent_closed_form": float(c.get("closed_form_exponent", nan)),
        "internal_floquet_vs_map": float(c.get("internal_map_difference", nan)),
        "internal_floquet_vs_closed_form": (abs(c["internal_floquet_exponent"] - c["closed_form_exponent"])
                                            if "closed_form_exponent" in c and "internal_floquet_exponent" in c else nan),
        "relative_rotation_turns_per_lap": float(imap.relative_rotation) if imap is not None else nan,
        "designed_max_error": float(c.get("designed_max_error", nan)),
        "liouville_relative": float(c.get("liouville_relative", nan)),
        "trivial_multiplier_error": float(c.get("trivial_multiplier_error", nan)),
        "closing_residual": float(c.get("closing_residual", nan)),
        "verdict": res.verdict,
    }
    return row


def _exponent_rows(name, res) -> list[dict]:
    if not res.has_orbit:
        return []
    rows = []
    for block, grp in res.modes.groupby("block", sort=True):
        designed = grp["designed_pole_real"].dropna()
        rows.append({
            "scenario": name, "block": int(block), "block_size": int(grp["block_size"].iloc[0]),
            "attribution": "+".join(sorted(set(grp["attribution"]))),
            "exponent_real": float(grp["block_mean_real"].iloc[0]),
            "log_multiplier_per_lap": float(grp["log_multiplier_abs"].mean()),
            "designed_pole_real": float(designed.iloc[0]) if len(designed) else float("nan"),
        })
    return rows


def orbit_findings(names=ORBIT_SCENARIOS + FIGURE_ORBIT_SCENARIOS) -> tuple[dict, dict]:
    """``orbits.csv`` and ``floquet_exponents.csv`` of ``names``, and each one's ``orbit_summary.csv`` frame."""
    summary, exponents, orbit_summaries = [], [], {}
    for name in names:
        scenario, res = _orbit(name)
        summary.append(_orbit_summary_row(name, scenario, res))
        exponents += _exponent_rows(name, res)
        orbit_summaries[name] = pd.DataFrame([{  # as the figure reports write it (mmctl.report.orbit_adapter)
            "status": res.status, "stable": summary[-1]["stable"], "verdict": res.verdict, "period": res.period,
            "explanation": " | ".join(res.explanation)}])
    frames = {"orbits.csv": pd.DataFrame(summary, columns=list(TOLERANCES["orbits.csv"])),
              "floquet_exponents.csv": pd.DataFrame(exponents, columns=list(TOLERANCES["floquet_exponents.csv"]))}
    return frames, orbit_summaries


def excitation_findings(names=PE_SCENARIOS) -> tuple[dict, dict]:
    """``pe.csv`` and ``estimates.csv`` of the Ch. 4 scenarios, and the per-scenario files ``differences`` reads."""
    pe_rows, est_rows, files = [], [], {}
    for name in names:
        scenario, loop, result = _simulate(name)
        pe, est = _excitation(loop, result)
        verdicts = pd.DataFrame([
            {"parameter": v.parameter, "excited": v.excited, "min_relative": v.min_relative, "final_relative": v.final_relative,
             "final_level": v.final_level, "threshold": pe.threshold, "window": pe.window} for v in pe.verdicts.values()])
        for row in verdicts.to_dict("records"):
            pe_rows.append({"scenario": name, **row, "windows": len(pe.frame)})
        last = est.iloc[-1]
        tail = est[est["t"] >= est["t"].iloc[-1] - 0.25 * est["t"].iloc[-1]]
        est_rows.append({
            "scenario": name, "status": result.metrics["status"], "t_end": float(result.metrics["t_end"]),
            "final_dist": float(result.metrics["final_dist"]),
            **{c: float(last[c]) for c in ("r_hat", "r_true", "r_err", "c1_hat", "c1_true", "c2_hat", "c2_true", "c_err")},
            "tail_max_abs_r_err": float(np.max(np.abs(tail["r_err"]))), "tail_max_c_err": float(np.max(tail["c_err"])),
        })
        files[name] = {"estimates.csv": est, "pe_verdicts.csv": verdicts, "metrics.csv": result.metrics_frame()}
    frames = {"pe.csv": pd.DataFrame(pe_rows, columns=list(TOLERANCES["pe.csv"])),
              "estimates.csv": pd.DataFrame(est_rows, columns=list(TOLERANCES["estimates.csv"]))}
    return frames, files


def difference_findings(table: pd.DataFrame, pf2_runs: dict, orbit_summaries: dict, excitation_files: dict) -> pd.DataFrame:
    """``differences.csv``: :func:`mmctl.report.reproduction_index.differences` on the files it reads, from the runs above.

    ``differences`` reads a reproduction directory; the few files it needs are written to a
    temporary one (the PF2 runs' ξ, the Ch. 4 estimates and PE verdicts, the figures' orbit
    summaries), so that the published list is exactly what ``mmctl reproduce`` lists.
    """
    from mmctl.report.reproduction_index import differences

    with tempfile.TemporaryDirectory(prefix="mmctl-findings-") as tmp:
        root = Path(tmp)

        def put(folder, name, frame):
            (root / folder).mkdir(exist_ok=True)
            frame.to_csv(root / folder / name, index=False, float_format="%.12g")

        for name, ts in pf2_runs.items():
            put(name, "timeseries.csv", ts)
        for name, frame in orbit_summaries.items():
            if name in FIGURE_ORBIT_SCENARIOS:
                put(name, "orbit_summary.csv", frame)
        for name, files in excitation_files.items():
            for fname, frame in files.items():
                put(name, fname, frame)
        return differences(root, table)


def compute_findings() -> dict:
    """Every findings CSV as a DataFrame, keyed by file name (:data:`FINDINGS_FILES`)."""
    frames, table, pf2_runs = table_3_1_findings()
    orbit_frames, orbit_summaries = orbit_findings()
    pe_frames, pe_files = excitation_findings()
    frames["differences.csv"] = difference_findings(table, pf2_runs, orbit_summaries, pe_files)
    frames.update(orbit_frames)
    frames.update(pe_frames)
    return {name: frames[name] for name in FINDINGS_FILES}


# ----------------------------------------------------------------------------- files


def _csv(frame: pd.DataFrame) -> str:
    return frame.to_csv(index=False, float_format="%.12g", lineterminator="\n")


def _read_dir(directory) -> dict:
    directory = Path(directory)
    return {name: pd.read_csv(directory / name, keep_default_na=True) for name in FINDINGS_FILES if (directory / name).is_file()}


def write_findings(out_dir="reports") -> list[Path]:
    """Compute the findings and write :data:`FINDINGS_FILES` and ``README.md`` under ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        Created if missing (default ``reports``).

    Returns
    -------
    list of Path
        The files written, the CSVs first.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    frames = compute_findings()
    paths = []
    for name, frame in frames.items():
        path = out / name
        path.write_text(_csv(frame), encoding="utf-8")
        paths.append(path)
    readme = out / "README.md"
    readme.write_text(render_readme(_read_dir(out)), encoding="utf-8")
    paths.append(readme)
    return paths


# ----------------------------------------------------------------------------- comparison

_NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _last_digit_unit(token: str) -> float:
    mantissa, _, exp = token.lower().partition("e")
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    return 10.0 ** (-decimals + (int(exp) if exp else 0))


def _same_words(a: str, b: str, atol: float) -> str | None:
    """None when ``a`` and ``b`` have the same words and numbers within one unit of their last digit."""
    if _NUMBER.sub("#", a) != _NUMBER.sub("#", b):
        return f"text differs: {a!r} vs {b!r}"
    for x, y in zip(_NUMBER.findall(a), _NUMBER.findall(b)):
        tol = max(atol, _last_digit_unit(x), _last_digit_unit(y)) * (1 + 1e-9)
        if abs(float(x) - float(y)) > tol:
            return f"number {x} vs {y} (tolerance {tol:.2g}) in {a!r}"
    return None


def _is_nan(v) -> bool:
    return isinstance(v, float) and math.isnan(v)


def _compare_value(a, b, tol: Tolerance) -> str | None:
    if _is_nan(a) or _is_nan(b):
        return None if _is_nan(a) and _is_nan(b) else f"{a!r} vs {b!r}"
    if tol.text:
        a, b = str(a), str(b)
        if tol.numbers_in_text:
            return _same_words(a, b, tol.atol)
        return None if a == b else f"{a!r} vs {b!r}"
    try:
        x, y = float(a), float(b)
    except (TypeError, ValueError):
        return None if str(a) == str(b) else f"{a!r} vs {b!r}"
    bound = tol.atol + tol.rtol * max(abs(x), abs(y))
    return None if abs(x - y) <= bound else f"{x!r} vs {y!r} (|difference| {abs(x - y):.3g} > {bound:.3g})"


def compare_frame(name: str, published: pd.DataFrame, fresh: pd.DataFrame, *, keys_subset: bool = False) -> list[str]:
    """Differences between two versions of findings CSV ``name`` beyond :data:`TOLERANCES`.

    Parameters
    ----------
    name : str
        One of :data:`FINDINGS_FILES`.
    published, fresh : DataFrame
    keys_subset : bool
        Compare only the rows of ``fresh`` (a cheap partial recomputation); by default
        both must have the same rows.

    Returns
    -------
    list of str
        One line per difference (empty when they agree).
    """
    tolerances = TOLERANCES[name]
    # both as written to disk (12 significant digits), so that a frame in memory compares like its file
    published, fresh = (pd.read_csv(io.StringIO(_csv(f))) for f in (published, fresh))
    out = []
    if list(published.columns) != list(fresh.columns):
        return [f"{name}: columns {list(published.columns)} vs {list(fresh.columns)}"]
    unknown = [c for c in published.columns if c not in tolerances]
    if unknown:
        return [f"{name}: no tolerance stated for column(s) {unknown}"]
    keys = list(KEYS[name])
    key_of = lambda row: tuple(str(row[k]) for k in keys)  # noqa: E731
    pub = {key_of(r): r for r in published.to_dict("records")}
    new = {key_of(r): r for r in fresh.to_dict("records")}
    missing = [k for k in pub if k not in new] if not keys_subset else []
    extra = [k for k in new if k not in pub]
    out += [f"{name}: row {k} only in the published findings" for k in missing]
    out += [f"{name}: row {k} only in the fresh computation" for k in extra]
    for k, row in new.items():
        if k not in pub:
            continue
        for col in published.columns:
            msg = _compare_value(pub[k][col], row[col], tolerances[col])
            if msg:
                out.append(f"{name}: row {k}, {col}: {msg}")
    return out


def compare_findings(published_dir, fresh_dir) -> list[str]:
    """Differences between published findings and a fresh computation beyond the stated tolerances.

    Also checks that the published ``README.md`` is the rendering of the published CSVs.

    Parameters
    ----------
    published_dir, fresh_dir : path-like
        Directories written by :func:`write_findings`.

    Returns
    -------
    list of str
        One line per difference; empty when the findings agree.
    """
    published, fresh = _read_dir(published_dir), _read_dir(fresh_dir)
    out = []
    for name in FINDINGS_FILES:
        if name not in published or name not in fresh:
            out.append(f"{name}: missing from the {'published' if name not in published else 'fresh'} findings")
            continue
        out += compare_frame(name, published[name], fresh[name])
    readme = Path(published_dir) / "README.md"
    if len(published) == len(FINDINGS_FILES):
        if not readme.is_file():
            out.append("README.md: missing from the published findings")
        elif readme.read_text(encoding="utf-8") != render_readme(published):
            out.append("README.md: not the rendering of the published CSVs (regenerate with `mmctl reproduce --findings`)")
    return out


# ----------------------------------------------------------------------------- the summary


def _f(x, fmt=".4g") -> str:
    return format(float(x), fmt)


def _tolerance_lines() -> list[str]:
    lines = ["| file | column(s) | tolerance | why |", "|---|---|---|---|"]
    for name, cols in TOLERANCES.items():
        groups: dict = {}
        for col, tol in cols.items():
            groups.setdefault(tol, []).append(col)
        for tol, names in groups.items():
            if tol.text and tol.numbers_in_text:
                what = "same words; numbers ± 1 unit of the last printed digit"
            elif tol.text:
                what = "identical"
            elif tol.rtol == 0 and tol.atol == 0:
                what = "identical"
            else:
                what = " + ".join(p for p in ((f"abs {tol.atol:g}" if tol.atol else ""), (f"rel {tol.rtol:g}" if tol.rtol else "")) if p)
            lines.append(f"| `{name}` | {', '.join(f'`{n}`' for n in names)} | {what} | {tol.why} |")
    return lines


def render_readme(frames: dict) -> str:
    """The design-review summary of the findings, from the CSVs (as read back from disk) only."""
    t = frames["table_3_1.csv"]
    sc = frames["table_3_1_scale.csv"].set_index("controller")
    orb = frames["orbits.csv"].set_index("scenario")
    fe = frames["floquet_exponents.csv"]
    pe = frames["pe.csv"]
    est = frames["estimates.csv"].set_index("scenario")
    diffs = frames["differences.csv"]
    L: list[str] = []
    add = L.append
    add("# Findings of mmctl (published)")
    add("")
    add("Regenerate with `mmctl reproduce --findings` (writes this directory; one simulation per scenario, under a minute).")
    add("`tests/test_findings.py` checks these files against a fresh computation within the tolerances")
    add("stated at the end. This README is rendered from the CSVs beside it, so every number below is in")
    add("one of them. Corrections to the thesis cited as \"ERRATA N\" are in `docs/errata.md`.")
    add("")
    lit0, ex0 = sc.loc["pf1-thesis-3.30"], sc.loc["pf1-exact"]
    orbits0 = orb[orb["status"] == "orbit"]
    none0 = orb[orb["status"] != "orbit"]
    r_row = pe[(pe["scenario"] == "fig-4.2-unknown-circle") & (pe["parameter"] == "r")].iloc[0]
    add("## Summary")
    add("")
    add(f"- **Table 3.1 is reproduced, through one scale.** With the literal Eq. (3.30) our PF1 times one common")
    add(f"  scale {_f(lit0['scale'])} matches every row of the thesis's PF1 column within {_f(100 * lit0['max_deviation'], '.2g')} %; our default")
    add(f"  (exact) PF1 differs by up to {_f(100 * ex0['max_deviation'], '.2g')} %. The printed values are not the integral (3.42) they define.")
    lengths = lambda frame: ", ".join(_f(x, "g") for x in sorted(set(frame["arm_length"])))  # noqa: E731
    stable0 = orbits0[orbits0["stable"].astype(str) == "True"]
    add(f"- **No periodic orbit with the thesis's robot.** {len(none0)} of the {len(orb)} scenarios analysed (arm length "
        f"L = {lengths(none0)} m)")
    add("  have a quasi-periodic internal motion (the towed base's heading keeps rotating); "
        f"{len(stable0)} of the {len(orbits0)} with L = {lengths(orbits0)} m")
    add(f"  have orbitally asymptotically stable orbits, slowest transverse exponent between "
        f"{_f(orbits0['slowest_transverse_exponent'].min(), '+.4f')} and {_f(orbits0['slowest_transverse_exponent'].max(), '+.4f')} 1/s.")
    circle_pe = pe[pe["scenario"] == "fig-4.2-unknown-circle"]
    excited0 = [p for p, e in zip(circle_pe["parameter"], circle_pe["excited"].astype(str)) if e == "True"]
    add(f"- **r̂ of Fig. 4.4 is not excited.** Its relative excitation is {_f(r_row['min_relative'], '.1e')} (threshold "
        f"{_f(r_row['threshold'], 'g')}); excited: {', '.join(excited0) or 'none'}.")
    add("  The distance converges anyway, because v_t uses the measured distance (ERRATA 14).")
    add(f"- **{len(diffs)} differences from the thesis's text** are listed with the reason (`differences.csv`).")
    add("")
    add("## 1. Table 3.1 (Sec. 3.4.2): e_PF of Eq. (3.42), ours beside the thesis")
    add("")
    add("What was computed: the 15 runs (5 initial conditions × PF1 with the literal Eq. (3.30), PF1 with the")
    add("exact derivative of the closest-point parameter, PF2), 20 s each, DOP853 at rtol 1e-9; the integral")
    add("(3.42) as written; one common scale per controller fitted by least squares (ERRATA 10).")
    add("")
    add("| controller | compared with | common scale | ratio thesis / (scale × ours) |")
    add("|---|---|---|---|")
    for ctrl, r in sc.iterrows():
        add(f"| `{ctrl}` | thesis {r['thesis_column']} | {_f(r['scale'])} | {_f(r['ratio_min'], '.4f')} .. {_f(r['ratio_max'], '.4f')} |")
    add("")
    lit, ex, pf2 = sc.loc["pf1-thesis-3.30"], sc.loc["pf1-exact"], sc.loc["pf2"]
    add(f"What it means: the thesis's PF1 column was computed with the literal (3.30): after one scale")
    add(f"({_f(lit['scale'])}) every row agrees within {_f(100 * lit['max_deviation'], '.2g')} %, while our default (exact) PF1 is off by up")
    add(f"to {_f(100 * ex['max_deviation'], '.2g')} % (ERRATA 5). The scale itself (≈ {_f(lit['scale'], '.3g')}, the same for all rows) says the printed")
    lo, hi = (_f(t.loc[t["ic"] <= 4, "pf2_ours"].agg(k), ".4f") for k in ("min", "max"))
    add("numbers are not the integral they define. Our PF2 gives "
        f"{lo if lo == hi else lo + ' .. ' + hi} on each of rows 1-4 and "
        f"{_f(t.loc[t['ic'] == 5, 'pf2_ours'].iloc[0], '.4f')} on row 5:")
    add("the distance channel of PF2 is exactly the designed linear loop, so rows with the same initial")
    add(f"distance give the same e_PF; the thesis's PF2 column does not (ratios {_f(pf2['ratio_min'], '.4f')} .. {_f(pf2['ratio_max'], '.4f')}).")
    add("Files: `table_3_1.csv` (per row: thesis, ours, ours × scale, ratio), `table_3_1_scale.csv`.")
    add("")
    add("## 2. Periodic orbits and Floquet exponents (velocity tracking)")
    add("")
    add("What was computed: per scenario, a transient run, Poincaré returns, the periodic orbit by shooting")
    add("(closing residual ≤ 1e-9), its Floquet exponents by a periodic Schur decomposition of the monodromy,")
    add("each exponent attributed to a designed pole (ξ: −5 double, ζ: −3 four times, tangential: −28) or to")
    add("the internal (zero) dynamics; the internal exponent is cross-checked against the zero dynamics'")
    add("return map and, on a circle, against the closed form −|rate|·√((R/L)² − 1) of the towed base.")
    add("")
    add("| scenario | L [m] | verdict | period [s] | internal exponent: Floquet | return map | closed form |")
    add("|---|---|---|---|---|---|---|")
    for name, r in orb.iterrows():
        if r["status"] == "orbit":
            verdict = "stable orbit" if str(r["stable"]) == "True" else "orbit, not stable"
            cf = "—" if _is_nan(r["internal_exponent_closed_form"]) else _f(r["internal_exponent_closed_form"], "+.9f")
            add(f"| `{name}` | {_f(r['arm_length'], 'g')} | {verdict} | {_f(r['period'], '.9g')} | "
                f"{_f(r['internal_exponent_floquet'], '+.9f')} | {_f(r['internal_exponent_map'], '+.9f')} | {cf} |")
        else:
            add(f"| `{name}` | {_f(r['arm_length'], 'g')} | no orbit: heading rotates {_f(r['relative_rotation_turns_per_lap'], '+.4f')} "
                f"turns/lap | — | — | — | — |")
    add("")
    has = orb[orb["status"] == "orbit"]
    designed = fe[fe["designed_pole_real"].notna()]
    worst_designed = float(np.max(np.abs(designed["exponent_real"] - designed["designed_pole_real"]))) if len(designed) else float("nan")
    cf = has["internal_floquet_vs_closed_form"].dropna()
    add("What it means: with the thesis's arm (L = 2 m) there is no periodic orbit on the thesis's own paths")
    add("(the arm is longer than the circle's radius, 1.9 m): on the path the base is towed like a trailer and")
    add("its heading keeps rotating relative to the tangent, so the motion of Figs. 3.2-3.7 is quasi-periodic.")
    add("Shorter arms give orbitally asymptotically stable orbits whose slowest mode is the internal one.")
    add(f"Checks over the {len(has)} orbits: designed exponents found within {_f(worst_designed, '.1e')} (block means);")
    add(f"internal exponent, Floquet vs return map, within {_f(has['internal_floquet_vs_map'].max(), '.1e')}"
        + (f", Floquet vs closed form within {_f(cf.max(), '.1e')}" if len(cf) else "") + ";")
    add(f"Liouville (sum of exponents = mean trace) within {_f(has['liouville_relative'].max(), '.1e')} relative; trivial multiplier")
    add(f"within {_f(has['trivial_multiplier_error'].max(), '.1e')} of 1. Files: `orbits.csv`, `floquet_exponents.csv` (one row per")
    add("block of repeated exponents: the block mean is accurate, the individual eigenvalues of a repeated")
    add("designed pole split by ~1e-5).")
    add("")
    add("Exponents per orbit (block means of `floquet_exponents.csv`, 1/s; the phase exponent 0 left out):")
    add("")
    for name, grp in fe.groupby("scenario", sort=False):
        parts = [f"{r['attribution']} {_f(r['exponent_real'], '+.6f')}" + (f" (×{int(r['block_size'])})" if r["block_size"] > 1 else "")
                 for r in grp.to_dict("records") if not str(r["attribution"]).startswith("phase")]
        add(f"- `{name}`: " + ", ".join(parts))
    add("")
    add("## 3. Persistence of excitation (Ch. 4)")
    add("")
    windows = pe.groupby("scenario", sort=False)["window"].first()
    add("What was computed: each adaptive run once; the sliding-window Gram matrix of the regressor (4.6),")
    add("window T0 = " + ", ".join(f"{_f(w, '.4g')} s (`{n}`)" for n, w in windows.items()) + " (one turn of the reference on")
    add("the circle); per parameter the excitation e_i = 1/(G⁻¹)_ii relative to λ_max; excited iff it is at least")
    add("the threshold in every window. The last column is the estimate at the end of the run minus the true")
    add("value (on the ellipse: the osculating circle at the closest point, which the estimates cannot follow).")
    add("")
    add("| scenario | parameter | excited | min e_i/λ_max | threshold | final estimate − true |")
    add("|---|---|---|---|---|---|")
    for row in pe.to_dict("records"):
        e = est.loc[row["scenario"]]
        err = e["r_err"] if row["parameter"] == "r" else (e[f"{row['parameter']}_hat"] - e[f"{row['parameter']}_true"])
        add(f"| `{row['scenario']}` | {row['parameter']} | {'yes' if str(row['excited']) == 'True' else 'no'} | "
            f"{_f(row['min_relative'], '.2g')} | {_f(row['threshold'], 'g')} | {_f(err, '+.3g')} |")
    add("")
    circ = est.loc["fig-4.2-unknown-circle"]
    alg = est.loc["fig-4.2-unknown-circle-algebraic"]
    add("What it means: on the converged motion ξ2 ≡ 0, so the regressor's first entry vanishes and r is")
    add(f"not excited (its relative excitation is at the numerical floor): r̂ ends at {_f(circ['r_hat'])} m against")
    add(f"r = {_f(circ['r_true'], 'g')} m while |ĉ − c| = {_f(circ['c_err'], '.2g')} m. The objective is met anyway because v_t uses the measured")
    add(f"distance (ERRATA 14). The algebraic radius r̂ = ‖p − ĉ‖ − ξ1 recovers r (|r̂ − r| = {_f(abs(alg['r_err']), '.2g')} m).")
    add("Files: `pe.csv`, `estimates.csv`.")
    add("")
    add("## 4. Where we differ from the thesis's text")
    add("")
    add(f"`differences.csv` lists {len(diffs)} items (topic, what the thesis says, what we find, why, where the numbers are):")
    add("")
    for topic in diffs["topic"]:
        add(f"- {topic}")
    add("")
    add("## Tolerances of the check against a fresh computation")
    add("")
    add("`|published − fresh| ≤ abs + rel · max(|published|, |fresh|)`; NaN only matches NaN.")
    add("")
    L += _tolerance_lines()
    add("")
    return "\n".join(L)
