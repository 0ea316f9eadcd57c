"""Charts of a sweep, each written as SVG and PNG (matplotlib's object API, no pyplot state).

* one varying dimension (grid): each metric against the parameter; members that did not
  complete marked with a red cross at their value;
* two varying dimensions (grid): a heat map per metric with the boundary of the members that
  completed (and, when the orbit analysis ran, whose orbit is orbitally stable) drawn as a
  contour at 1/2 of that indicator; the failed members marked by their stop code;
* Monte Carlo (random / LHS, or a grid of more dimensions): a histogram and the empirical
  CDF of ``e_pf`` and ``final_dist`` over the completed members.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mmctl.sweep.sampling import axis_groups

__all__ = ["write_charts", "ok_indicator"]

_FAILED_MARKERS = {"det": "x", "margin": "+", "gap": "1", "non-finite": "*", "initial-domain": "s", "invalid": "D", "error": "X"}


def _figure(width=6.4, height=4.2):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, out: Path, stem: str) -> list[str]:
    names = []
    for ext in ("svg", "png"):
        fig.savefig(out / f"{stem}.{ext}", dpi=120)
        names.append(f"{stem}.{ext}")
    return names


def ok_indicator(members: pd.DataFrame) -> np.ndarray:
    """1 where a member completed (and, with the orbit analysis, has an orbitally stable orbit), else 0."""
    ok = (members["status"] == "completed").to_numpy()
    if "orbit_stable" in members.columns:
        ok = ok & members["orbit_stable"].to_numpy(dtype=bool)
    return ok.astype(float)


def _metrics_to_plot(members: pd.DataFrame) -> list[str]:
    cols = [c for c in ("e_pf", "final_dist", "c_hat_error", "c_hat_rate", "orbit_max_transverse_real", "margin_gain_lower",
                        "margin_gain_upper", "margin_delay") if c in members.columns]
    return [c for c in cols if np.isfinite(members[c].to_numpy(dtype=float)).any()]


_LABELS = {"e_pf": "e_PF [m s] (Eq. (3.42))", "final_dist": "final distance [m]", "c_hat_error": "|c_hat - c| at t_final [m]",
           "c_hat_rate": "decay rate of |c_hat - c| [1/s]", "orbit_max_transverse_real": "slowest transverse Floquet exponent [1/s]",
           "margin_gain_lower": "input gain margin, lower end (relative)", "margin_gain_upper": "input gain margin, upper end (relative)",
           "margin_delay": "input delay margin [s]"}


def _positive(v: np.ndarray) -> bool:
    f = v[np.isfinite(v)]
    return f.size > 0 and bool(np.all(f > 0)) and f.max() / max(f.min(), 1e-300) > 20


def _line_chart(members, spec, axis, out) -> list[str]:
    names = []
    x = members[axis.name].to_numpy(dtype=float)
    order = np.argsort(x, kind="stable")
    failed = (members["status"] != "completed").to_numpy()
    for metric in _metrics_to_plot(members):
        y = members[metric].to_numpy(dtype=float)
        fig = _figure()
        ax = fig.add_subplot()
        ax.plot(x[order], y[order], "o-", color="C0", label="completed" if failed.any() else None)
        if failed.any():
            yf = np.where(np.isfinite(y[failed]), y[failed], np.nanmin(y) if np.isfinite(y).any() else 0.0)
            ax.plot(x[failed], yf, "x", color="red", markersize=9, label="left the domain / invalid")
            ax.legend()
        if _positive(y):
            ax.set_yscale("log")
        ax.set_xlabel(axis.name)
        ax.set_ylabel(_LABELS.get(metric, metric))
        ax.set_title(f"{spec.name}: {metric} against {axis.name}")
        ax.grid(True, alpha=0.3)
        names += _save(fig, out, f"{metric}_vs_{axis.name}")
    return names


def _heat_maps(members, spec, ay, ax_, out) -> list[str]:
    from matplotlib.colors import LogNorm

    names = []
    xs = np.unique(members[ax_.name].to_numpy(dtype=float))
    ys = np.unique(members[ay.name].to_numpy(dtype=float))
    ix = np.searchsorted(xs, members[ax_.name].to_numpy(dtype=float))
    iy = np.searchsorted(ys, members[ay.name].to_numpy(dtype=float))
    ok = np.full((ys.size, xs.size), np.nan)
    ok[iy, ix] = ok_indicator(members)
    boundary = "completed" + (" with an orbitally stable orbit" if "orbit_stable" in members.columns else "")
    for metric in _metrics_to_plot(members):
        z = np.full((ys.size, xs.size), np.nan)
        # a member that did not complete has a partial metric: not coloured (grey), marked by its stop code
        z[iy, ix] = np.where(members["status"].to_numpy() == "completed", members[metric].to_numpy(dtype=float), np.nan)
        fig = _figure(6.8, 5.4)
        axes = fig.add_subplot()
        axes.set_facecolor("0.8")
        norm = LogNorm() if _positive(z.ravel()) else None
        mesh = axes.pcolormesh(xs, ys, np.ma.masked_invalid(z), shading="nearest", cmap="viridis", norm=norm)
        fig.colorbar(mesh, ax=axes, label=_LABELS.get(metric, metric) + " (completed members)")
        if xs.size > 1 and ys.size > 1 and np.nanmin(ok) < 0.5 < np.nanmax(ok):
            axes.contour(xs, ys, np.nan_to_num(ok, nan=0.0), levels=[0.5], colors="red", linewidths=2)
            axes.plot([], [], color="red", linewidth=2, label=f"boundary of {boundary}")
        for code, marker in _FAILED_MARKERS.items():
            sel = (members["stop_code"] == code).to_numpy()
            if sel.any():
                axes.plot(members[ax_.name].to_numpy()[sel], members[ay.name].to_numpy()[sel], marker, color="white",
                          markeredgecolor="black", markersize=7, linestyle="none", label=f"stopped: {code}")
        if spec.identity_line:
            lo, hi = max(xs.min(), ys.min()), min(xs.max(), ys.max())
            axes.plot([lo, hi], [lo, hi], "--", color="white", linewidth=1.5, label=f"{ax_.name} = {ay.name}")
        if axes.get_legend_handles_labels()[0]:
            fig.legend(loc="outside lower center", fontsize=8, ncol=3)
        axes.set_xlabel(ax_.name)
        axes.set_ylabel(ay.name)
        axes.set_title(f"{spec.name}: {metric}")
        names += _save(fig, out, f"heatmap_{metric}")
    return names


def _monte_carlo(members, spec, out) -> list[str]:
    names = []
    done = members[members["status"] == "completed"]
    n_failed = len(members) - len(done)
    for metric in ("e_pf", "final_dist"):
        if metric not in members.columns:
            continue
        v = np.sort(done[metric].to_numpy(dtype=float))
        v = v[np.isfinite(v)]
        if v.size == 0:
            continue
        fig = _figure(9.0, 3.8)
        h, c = fig.subplots(1, 2)
        h.hist(v, bins=max(5, min(50, int(np.sqrt(v.size)) * 2)), color="C0", edgecolor="white")
        h.set_xlabel(_LABELS[metric])
        h.set_ylabel("members")
        c.step(v, np.arange(1, v.size + 1) / len(members), where="post", color="C1")
        c.set_xlabel(_LABELS[metric])
        c.set_ylabel("empirical CDF (of all members)")
        c.set_ylim(0, 1)
        c.grid(True, alpha=0.3)
        fig.suptitle(f"{spec.name}: {metric}, {v.size} completed members" + (f", {n_failed} failed" if n_failed else ""))
        names += _save(fig, out, f"mc_{metric}")
    return names


def write_charts(out: Path, members: pd.DataFrame, spec) -> list[str]:
    """Write the charts that fit the sweep into ``out``; returns the file names."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    groups = [g for g in axis_groups(spec) if members[spec.axes[g[0]].name].nunique() > 1]
    if spec.mode == "grid" and len(groups) == 1:
        return _line_chart(members, spec, spec.axes[groups[0][0]], out)
    if spec.mode == "grid" and len(groups) == 2:
        return _heat_maps(members, spec, spec.axes[groups[0][0]], spec.axes[groups[1][0]], out)
    return _monte_carlo(members, spec, out)
