"""The members table and its summary: ``members.parquet``, ``members.csv``, ``summary.csv``.

``members``: one row per member, in member-id order: ``member``, every swept value (one
column per axis, named by the axis), every kept metric of ``metrics.csv``
(:data:`mmctl.simulate.METRIC_COLUMNS`; ``status`` and ``reason``), ``stop_code`` (the
reason's category, :func:`~mmctl.sweep.evaluate.stop_code`), and the orbit columns
(:data:`~mmctl.sweep.evaluate.ORBIT_COLUMNS`) when asked, the adaptive estimate columns for
the adaptive circle.

``summary``: one row per numeric metric: ``count`` (members with a finite value),
``failures`` (members not completed) and ``failures_by_reason`` (``det=3; margin=1``),
``mean``, ``std``, ``min``, the 5/25/50/75/95 % quantiles and ``max`` over the finite values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mmctl.sweep.evaluate import ADAPTIVE_COLUMNS, GAINS_COLUMNS, MARGIN_COLUMNS, ORBIT_COLUMNS
from mmctl.sweep.store import atomic_write_bytes

__all__ = ["members_frame", "summary_frame", "write_tables", "SUMMARY_COLUMNS", "QUANTILES"]

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
SUMMARY_COLUMNS = ("metric", "count", "failures", "failures_by_reason", "mean", "std", "min",
                   *(f"q{int(round(q * 100)):02d}" for q in QUANTILES), "max")
_TEXT = ("status", "reason", "stop_code", "orbit_status", "orbit_verdict", "margin_gain_lower_type", "margin_gain_upper_type",
         "margin_delay_type", "margin_status")
_BOOL = ("orbit_stable", "meets_requirements", "margin_gain_verified", "margin_delay_verified")


def members_frame(rows: list[dict], spec) -> pd.DataFrame:
    """The members table from the rows of every chunk (any order), sorted by member id."""
    from mmctl.simulate import METRIC_COLUMNS

    metrics = list(spec.metrics or METRIC_COLUMNS)
    for k in ("status", "reason"):
        if k not in metrics:
            metrics.append(k)
    order = ["member", *(a.name for a in spec.axes), *(m for m in METRIC_COLUMNS if m in metrics), "stop_code"]
    if "orbit" in spec.analyses:
        order += list(ORBIT_COLUMNS)
    if "gains" in spec.analyses:
        order += list(GAINS_COLUMNS)
    if "margins" in spec.analyses:
        order += list(MARGIN_COLUMNS)
    present = set().union(*(r.keys() for r in rows)) if rows else set()
    order += [c for c in ADAPTIVE_COLUMNS if c in present]
    frame = pd.DataFrame(rows, columns=order).sort_values("member", kind="stable").reset_index(drop=True)
    frame["member"] = frame["member"].astype("int64")
    for col in frame.columns:
        if col in _TEXT:
            frame[col] = frame[col].fillna("").astype(str)
        elif col in _BOOL:
            frame[col] = frame[col].fillna(False).astype(bool)
        elif col != "member" and not any(a.name == col and a.integer for a in spec.axes):
            frame[col] = frame[col].astype("float64")
    return frame


def summary_frame(members: pd.DataFrame, spec) -> pd.DataFrame:
    """Per numeric metric: count, failures (by reason), mean, std, min, quantiles, max."""
    axis_names = {a.name for a in spec.axes}
    failed = members["status"] != "completed"
    codes = members.loc[failed, "stop_code"].value_counts().sort_index()
    by_reason = "; ".join(f"{k}={int(v)}" for k, v in codes.items())
    rows = []
    for col in members.columns:
        if col in axis_names or col == "member" or col in _TEXT or col in _BOOL:
            continue
        values = members[col].to_numpy(dtype=float)
        finite = values[np.isfinite(values)]
        row = {"metric": col, "count": int(finite.size), "failures": int(failed.sum()), "failures_by_reason": by_reason}
        if finite.size:
            qs = np.quantile(finite, QUANTILES)
            row.update(mean=float(finite.mean()), std=float(finite.std(ddof=1)) if finite.size > 1 else 0.0,
                       min=float(finite.min()), max=float(finite.max()),
                       **{f"q{int(round(q * 100)):02d}": float(v) for q, v in zip(QUANTILES, qs)})
        rows.append(row)
    if "orbit_stable" in members.columns:
        stable = members["orbit_stable"].to_numpy(dtype=float)
        rows.append({"metric": "orbit_stable", "count": int(stable.size), "failures": int(failed.sum()),
                     "failures_by_reason": by_reason, "mean": float(stable.mean()), "min": float(stable.min()),
                     "max": float(stable.max())})
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def write_tables(out: Path, members: pd.DataFrame, summary: pd.DataFrame) -> list[str]:
    """Write members.parquet, members.csv and summary.csv (each atomically); returns the file names."""
    import io

    out = Path(out)
    members = members.copy()
    members.attrs = {}  # run_sweep's attrs (the summary table, timings) are not data of the table
    buf = io.BytesIO()
    members.to_parquet(buf, index=False)
    atomic_write_bytes(out / "members.parquet", buf.getvalue())
    # CSV floats with 17 significant digits: the parquet's values round-trip through the CSV
    atomic_write_bytes(out / "members.csv", members.to_csv(index=False, float_format="%.17g").encode())
    atomic_write_bytes(out / "summary.csv", summary.to_csv(index=False, float_format="%.12g").encode())
    return ["members.parquet", "members.csv", "summary.csv"]
