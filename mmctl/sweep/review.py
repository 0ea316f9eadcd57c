"""The design-review page of a sweep: the verdict of ``[requirements]`` over every member, the
summary and the charts, in one self-contained ``index.html`` (inline SVG, no script, no network).

Each member meets a requirement or not (:func:`member_checks`); the verdict
(:func:`verdict_frame`, ``verdict.csv``) gives, per requirement and for all of them together,
the members that meet it and their share against the required ``fraction``: "95 % of members
end within 0.01 m of the path" is ``fraction = 0.95`` with ``[requirements.max] final_dist = 0.01``.
"""

from __future__ import annotations

import datetime
import html
import re
from pathlib import Path

import numpy as np
import pandas as pd

from mmctl.sweep.store import atomic_write_bytes

__all__ = ["member_checks", "verdict_frame", "write_review", "VERDICT_COLUMNS", "VERIFIED_BY"]

VERDICT_COLUMNS = ("requirement", "threshold", "members", "meeting", "share", "required_share", "passed")


#: The verification flag a bound on each nonlinear margin needs (``analyses = ["margins"]``).
VERIFIED_BY = {"margin_gain_lower": "margin_gain_verified", "margin_gain_upper": "margin_gain_verified",
               "margin_delay": "margin_delay_verified"}


def member_checks(members: pd.DataFrame, requirements) -> pd.DataFrame:
    """One boolean column per requirement (True: the member meets it), in the members' order.

    A member without the metric (NaN: an invalid member, no orbit) does not meet a bound on it; a
    bound on a nonlinear margin (``margin_gain_lower``, ``margin_gain_upper``, ``margin_delay``) also needs
    that margin verified by its simulations (:data:`VERIFIED_BY`), as the report's requirements do.
    """
    checks = {}

    def verified(metric):
        flag = VERIFIED_BY.get(metric)
        if flag is None:
            return np.ones(len(members), dtype=bool)
        return members[flag].to_numpy(dtype=bool) if flag in members.columns else np.zeros(len(members), dtype=bool)

    if requirements.completed:
        checks["completed"] = (members["status"] == "completed").to_numpy()
    if requirements.orbit_stable:
        checks["orbit_stable"] = members["orbit_stable"].to_numpy(dtype=bool)
    for metric, bound in requirements.max:
        v = members[metric].to_numpy(dtype=float) if metric in members.columns else np.full(len(members), np.nan)
        checks[f"{metric} <= {bound:g}"] = np.isfinite(v) & (v <= bound) & verified(metric)
    for metric, bound in requirements.min:
        v = members[metric].to_numpy(dtype=float) if metric in members.columns else np.full(len(members), np.nan)
        checks[f"{metric} >= {bound:g}"] = np.isfinite(v) & (v >= bound) & verified(metric)
    return pd.DataFrame(checks, index=members.index)


def verdict_frame(members: pd.DataFrame, requirements) -> pd.DataFrame:
    """Per requirement and for every requirement together: members meeting it, their share, pass/fail."""
    checks = member_checks(members, requirements)
    n = len(members)
    rows = []
    for name in checks.columns:
        ok = int(checks[name].sum())
        rows.append({"requirement": name, "threshold": name.split(" ", 1)[1] if " " in name else "true", "members": n,
                     "meeting": ok, "share": ok / n if n else float("nan"), "required_share": requirements.fraction,
                     "passed": bool(n and ok / n >= requirements.fraction)})
    every = checks.all(axis=1) if len(checks.columns) else pd.Series(True, index=members.index)
    ok = int(every.sum())
    rows.append({"requirement": "every requirement", "threshold": "", "members": n, "meeting": ok,
                 "share": ok / n if n else float("nan"), "required_share": requirements.fraction,
                 "passed": bool(n and ok / n >= requirements.fraction)})
    return pd.DataFrame(rows, columns=list(VERDICT_COLUMNS))


def _table(frame: pd.DataFrame, caption: str) -> str:
    def cell(v):
        if isinstance(v, (bool, np.bool_)):
            return "pass" if v else "FAIL"
        if isinstance(v, (float, np.floating)):
            return "n/a" if not np.isfinite(v) else f"{float(v):.6g}"
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(c)}</th>" for c in frame.columns)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in row) + "</tr>" for row in frame.itertuples(index=False))
    return f"<table><caption>{html.escape(caption)}</caption><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _inline_svg(path: Path) -> str:
    text = path.read_text(encoding="utf-8")
    text = re.sub(r"^<\?xml[^>]*>\s*", "", text)
    return re.sub(r"^<!DOCTYPE[^>]*>\s*", "", text)


def write_review(out: Path, members: pd.DataFrame, spec, chart_files: list[str], *, route: str) -> tuple[Path, bool | None]:
    """Write ``verdict.csv`` (with requirements) and ``index.html``; returns the page and the verdict
    (True / False, or None without ``[requirements]``)."""
    from mmctl import __version__

    out = Path(out)
    summary = members.attrs.get("summary")
    parts = [f"<h1>Sweep {html.escape(spec.name)}</h1>", f"<p>{html.escape(spec.description)}</p>"]
    passed = None
    if spec.requirements is not None:
        verdict = verdict_frame(members, spec.requirements)
        atomic_write_bytes(out / "verdict.csv", verdict.to_csv(index=False, float_format="%.12g").encode())
        passed = bool(verdict["passed"].iloc[-1])
        word = "PASS" if passed else "FAIL"
        parts.append(f'<h2 class="{word.lower()}">Verdict: {word}</h2>')
        parts.append(_table(verdict, f"requirements over {len(members)} members (verdict.csv); "
                                     f"at least {spec.requirements.fraction:.0%} of the members must meet each"))
    status = members["status"].value_counts()
    parts.append("<h2>Members</h2><p>" + html.escape(", ".join(f"{int(v)} {k}" for k, v in status.items()))
                 + f" (members.csv, members.parquet; route: {html.escape(route)})</p>")
    failed = members[members["status"] != "completed"]
    if len(failed):
        codes = failed["stop_code"].value_counts()
        parts.append("<p>failures: " + html.escape(", ".join(f"{k} {int(v)}" for k, v in codes.items())) + "</p>")
    if summary is not None:
        parts.append(_table(summary, "summary per metric (summary.csv)"))
    svgs = [f for f in chart_files if f.endswith(".svg")]
    if svgs:
        parts.append("<h2>Charts</h2>")
        for name in svgs:
            parts.append(f"<figure>{_inline_svg(out / name)}<figcaption>{html.escape(name)} (and .png)</figcaption></figure>")
    axes = pd.DataFrame([{"axis": a.name, "fields": ", ".join(a.fields),
                          "values": (f"{len(a.values)} values {min(a.values):g} .. {max(a.values):g}" if a.values is not None
                                     else f"{a.distribution}({', '.join(f'{p:g}' for p in a.params)})")} for a in spec.axes])
    parts.append("<h2>Sweep</h2>" + _table(axes, f"base {spec.base}, mode {spec.mode}"
                                                 + (f", n = {spec.n}, seed = {spec.seed}" if spec.n else "")
                                                 + (f"; [set] {'; '.join(spec.overrides)}" if spec.overrides else "")))
    parts.append(f"<p class='prov'>mmctl {html.escape(__version__)}, sweep fingerprint {spec.fingerprint()}, "
                 f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M UTC}</p>")
    css = ("body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}table{border-collapse:collapse;margin:1em 0;"
           "font-size:90%}td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}caption{text-align:left;font-style:italic}"
           "h2.pass{color:#176617}h2.fail{color:#a01010}figure{margin:1em 0}svg{max-width:100%;height:auto}.prov{color:#777}")
    page = (f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><title>Sweep {html.escape(spec.name)}</title>"
            f"<style>{css}</style></head><body>\n" + "\n".join(parts) + "\n</body></html>\n")
    path = out / "index.html"
    atomic_write_bytes(path, page.encode("utf-8"))
    return path, passed
