"""Figures in the thesis's style, rendered to SVG strings with matplotlib (Agg backend)."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["trajectory_figure", "figure_to_svg", "trajectory_svg"]


def trajectory_figure(timeseries, curve, *, title: str = ""):
    """End-effector and base paths over the target curve, as in Fig. 3.2.

    Parameters
    ----------
    timeseries : pandas.DataFrame
        With columns ``y1, y2, xb, yb``.
    curve : mmctl.paths.ClosedCurve
        The target curve (drawn dashed).
    """
    fig, ax = plt.subplots(figsize=(6, 5))
    lam = np.linspace(0.0, 2.0 * np.pi, 721)
    pts = curve.derivatives(lam)[0]
    ax.plot(pts[:, 0], pts[:, 1], "k--", lw=1.2, label="path")
    ax.plot(timeseries["y1"], timeseries["y2"], "C0", lw=1.5, label="end effector")
    ax.plot(timeseries["xb"], timeseries["yb"], "C1", lw=1.2, label="mobile base")
    ax.plot(timeseries["y1"].iloc[0], timeseries["y2"].iloc[0], "C0o", ms=5)
    ax.plot(timeseries["xb"].iloc[0], timeseries["yb"].iloc[0], "C1s", ms=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def figure_to_svg(fig) -> str:
    """Render a figure to an SVG string and close it."""
    buf = io.StringIO()
    fig.savefig(buf, format="svg")
    plt.close(fig)
    return buf.getvalue()


def trajectory_svg(timeseries, curve, *, title: str = "") -> str:
    """:func:`trajectory_figure` as an SVG string."""
    return figure_to_svg(trajectory_figure(timeseries, curve, title=title))
