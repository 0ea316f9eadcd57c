"""Figures in the thesis's style, rendered to SVG strings with matplotlib (Agg backend unless pyplot was already imported).

Every figure is drawn from a DataFrame that a report also writes as CSV (the timeseries,
``path.csv``, ``estimates.csv``, ``pe.csv``, ``floquet.csv``, ``domain.csv``), so what a
reader sees is what the CSV holds.  :func:`inline_svg` makes an SVG safe to embed in an
HTML page next to others: no XML prolog, no comments, and every ``id`` prefixed.

Figures: :func:`trajectory_figure` (Fig. 3.2), :func:`outputs_figure` (Fig. 3.3:
:math:`\\xi_1`, :math:`\\eta_1`, :math:`\\eta_2`), :func:`zeta_figure` (:math:`\\zeta`),
:func:`inputs_figure` (:math:`u`), :func:`estimates_figure` (Fig. 4.4),
:func:`excitation_figure` (eigenvalues of the PE Gram matrix), :func:`floquet_figure`
(Floquet exponents against the designed poles), :func:`domain_figure` (distance to the
decoupling singularity, ERRATA 4).
"""

from __future__ import annotations

import io
import re
import sys

import matplotlib

if "matplotlib.pyplot" not in sys.modules:
    # headless by default (the CLI, the workers); a notebook that already chose its backend
    # (``%matplotlib inline``) keeps it, so these figures show there
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = [
    "trajectory_figure",
    "figure_to_svg",
    "trajectory_svg",
    "outputs_figure",
    "zeta_figure",
    "inputs_figure",
    "estimates_figure",
    "excitation_figure",
    "floquet_figure",
    "internal_map_figure",
    "INPUT_UNITS",
    "domain_figure",
    "table_3_1_figure",
    "path_points",
    "inline_svg",
]

# deterministic SVG ids (matplotlib hashes them with this salt)
matplotlib.rcParams["svg.hashsalt"] = "mmctl"

_WIDTH = 6.4  # inches

#: Units of the inputs u1..u4 (generalized forces paired with (dtheta1, dtheta2, v, dthetah)).
INPUT_UNITS = ("N m", "N m", "N", "N m")


def path_points(curve, n: int = 721):
    """``(lam, points)``: the curve sampled at ``n`` parameters over one turn, points shape (n, 2)."""
    lam = np.linspace(0.0, 2.0 * np.pi, n)
    return lam, curve.derivatives(lam)[0]


def trajectory_figure(timeseries, curve, *, title: str = "", path=None, circles=()):
    """End-effector and base paths over the target curve, as in Fig. 3.2.

    Parameters
    ----------
    timeseries : pandas.DataFrame
        With columns ``y1, y2, xb, yb``.
    curve : mmctl.paths.ClosedCurve or None
        The target curve (drawn dashed); ignored when ``path`` is given.
    path : pandas.DataFrame, optional
        The curve as points, columns ``x, y`` (e.g. ``path.csv`` of a report).
    circles : sequence of (label, radius, (cx, cy))
        Extra circles drawn dotted (e.g. the final estimated circle of Ch. 4).
    """
    fig, ax = plt.subplots(figsize=(6, 5))
    if path is not None:
        px, py = np.asarray(path["x"], dtype=float), np.asarray(path["y"], dtype=float)
    else:
        pts = path_points(curve)[1]
        px, py = pts[:, 0], pts[:, 1]
    # the converged end-effector trace lies on the path: draw it wide and light, and the path
    # on top of it, thin, dashed and dark, so both stay visible where they coincide
    ax.plot(timeseries["y1"], timeseries["y2"], color="C0", lw=3.0, alpha=0.45, solid_capstyle="butt", label="end effector",
            zorder=2)
    ax.plot(timeseries["xb"], timeseries["yb"], "C1", lw=1.2, label="mobile base", zorder=2)
    ax.plot(px, py, color="k", ls=(0, (4, 3)), lw=1.0, label="path", zorder=3)
    ax.plot(timeseries["y1"].iloc[0], timeseries["y2"].iloc[0], "C0o", ms=5)
    ax.plot(timeseries["xb"].iloc[0], timeseries["yb"].iloc[0], "C1s", ms=5)
    th = np.linspace(0.0, 2.0 * np.pi, 361)
    for i, (label, radius, center) in enumerate(circles):
        if np.isfinite(radius) and radius > 0:
            ax.plot(center[0] + radius * np.cos(th), center[1] + radius * np.sin(th), ":", color=f"C{i + 2}", lw=1.2, label=label)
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
    """Render a figure to an SVG string (no date in its metadata) and close it."""
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None})
    plt.close(fig)
    return buf.getvalue()


def trajectory_svg(timeseries, curve, *, title: str = "") -> str:
    """:func:`trajectory_figure` as an SVG string."""
    return figure_to_svg(trajectory_figure(timeseries, curve, title=title))


def _panels(n: int, height: float = 1.7):
    fig, axes = plt.subplots(n, 1, figsize=(_WIDTH, 0.6 + height * n), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
    axes[-1].set_xlabel("t [s]")
    return fig, axes


def _finish(fig, axes):
    for ax in axes:
        # a signal that is zero up to rounding is drawn as zero, not as magnified noise
        ys = [np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines() if len(line.get_ydata()) > 2]
        if ys:
            y = np.concatenate(ys)
            y = y[np.isfinite(y)]
            if y.size and np.ptp(y) < 1e-9 * max(1.0, float(np.max(np.abs(y)))):
                c = float(np.mean(y))
                span = max(1e-3, 1e-3 * abs(c))
                ax.set_ylim(c - span, c + span)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    return fig


def outputs_figure(timeseries, *, velocity_tracking: bool = True):
    """:math:`\\xi_1`, :math:`\\eta_1` and :math:`\\eta_2` against time, as Fig. 3.3.

    With position timing :math:`\\eta_1` is drawn with :math:`\\lambda^{ref}`; with velocity
    timing :math:`\\eta_2` with :math:`\\eta_2^{ref}` (times :math:`\\kappa` for PF2).
    :math:`\\eta_1` is unwrapped (continuous turns).
    """
    t = timeseries["t"]
    fig, axes = _panels(3)
    axes[0].plot(t, timeseries["xi1"], "k", lw=1.2, label="ξ1")
    axes[0].axhline(0.0, color="0.5", lw=0.6)
    axes[0].set_ylabel("ξ1 [m]", fontsize=9)
    eta1 = np.unwrap(np.asarray(timeseries["eta1"], dtype=float))
    axes[1].plot(t, eta1, "k", lw=1.2, label="η1")
    if not velocity_tracking:
        # both unwrapped; the reference shifted by the whole turns that bring it closest to eta1
        ref = np.unwrap(np.asarray(timeseries["reference"], dtype=float))
        ref = ref + 2 * np.pi * np.round(np.mean(eta1 - ref) / (2 * np.pi))
        axes[1].plot(t, ref, "C3--", lw=1.0, label="λ_ref")
    axes[1].set_ylabel("η1 [rad]", fontsize=9)
    axes[2].plot(t, timeseries["eta2"], "k", lw=1.2, label="η2")
    if velocity_tracking:
        axes[2].plot(t, timeseries["reference"], "C3--", lw=1.0, label="η2_ref")
    axes[2].set_ylabel("η2 [rad/s]", fontsize=9)
    return _finish(fig, axes)


def zeta_figure(timeseries):
    """:math:`\\zeta = (y_3, y_4)` (arm angle and link-1 angle relative to the base) against time."""
    t = timeseries["t"]
    fig, axes = _panels(2)
    axes[0].plot(t, timeseries["y3"], "k", lw=1.2, label="ζ1 = y3")
    axes[0].set_ylabel("y3 [rad]", fontsize=9)
    axes[1].plot(t, timeseries["y4"], "k", lw=1.2, label="ζ2 = y4")
    axes[1].set_ylabel("y4 [rad]", fontsize=9)
    for ax in axes:
        ax.axhline(0.0, color="0.5", lw=0.6)
    return _finish(fig, axes)


def inputs_figure(timeseries):
    """The inputs :math:`u = (\\tau_1, \\tau_2, a, \\alpha)` against time, one panel each.

    Units (generalized forces of the reduced model, Eq. (2.16)): :math:`u_1, u_2` joint
    torques [N m], :math:`u_3` the base's forward force [N], :math:`u_4` its turning torque [N m].
    """
    t = timeseries["t"]
    fig, axes = _panels(4, height=1.3)
    for i, ax in enumerate(axes):
        ax.plot(t, timeseries[f"u{i + 1}"], "k", lw=1.0)
        ax.set_ylabel(f"u{i + 1} [{INPUT_UNITS[i]}]", fontsize=9)
    return _finish(fig, axes)


def estimates_figure(estimates):
    """Estimates :math:`\\hat r, \\hat c_1, \\hat c_2` against the true values, as Fig. 4.4.

    ``estimates`` has columns ``t, r_hat, c1_hat, c2_hat, r_true, c1_true, c2_true`` (for a
    curve the true values are those of the osculating circle at the closest point).
    """
    t = estimates["t"]
    fig, axes = _panels(3)
    for ax, name, label in zip(axes, ("r", "c1", "c2"), ("r", "c1", "c2")):
        ax.plot(t, estimates[f"{name}_hat"], "k", lw=1.2, label=f"{label} estimate")
        ax.plot(t, estimates[f"{name}_true"], "C3--", lw=1.0, label=f"{label} true")
        ax.set_ylabel(f"{label} [m]", fontsize=9)
    return _finish(fig, axes)


def excitation_figure(pe, *, threshold: float | None = None):
    """Eigenvalues of the sliding-window Gram matrix and the per-parameter excitation.

    ``pe`` has columns ``t, lambda_min, lambda_mid, lambda_max, rel_r, rel_c1, rel_c2``
    (``pe.csv`` of :mod:`mmctl.analysis.excitation`).
    """
    t = pe["t"]
    fig, axes = _panels(2, height=2.0)
    floor = 1e-300
    for col, style in (("lambda_max", "k"), ("lambda_mid", "C0"), ("lambda_min", "C3")):
        if col in pe:
            axes[0].semilogy(t, np.maximum(np.asarray(pe[col], dtype=float), floor), style, lw=1.1, label=col.replace("lambda_", "λ_"))
    axes[0].set_ylabel("eig G", fontsize=9)
    for col, style in (("rel_r", "C3"), ("rel_c1", "C0"), ("rel_c2", "C2")):
        if col in pe:
            axes[1].semilogy(t, np.maximum(np.asarray(pe[col], dtype=float), floor), style, lw=1.1, label=col.replace("rel_", "e/λmax: "))
    if threshold is not None:
        axes[1].axhline(threshold, color="0.3", ls="--", lw=0.9, label=f"δ = {threshold:g}")
    axes[1].set_ylabel("e_i / λ_max", fontsize=9)
    for ax in axes:
        lo, hi = ax.get_ylim()
        ax.set_ylim(max(lo, 1e-18), hi)
    return _finish(fig, axes)


def floquet_figure(floquet, designed=None):
    """Floquet exponents per mode on a symmetric-log real axis, with the designed poles.

    One row per mode family (phase, internal, each designed subsystem), the exponent's real
    part on a symlog axis (linear within +-1 1/s, so -1...-5 is not squashed against -28),
    a cross at each designed pole of that family, and the imaginary part written beside a
    mode only when it is resolved (not rounding of a defective block).

    ``floquet`` has columns ``exponent_real, exponent_imag`` and optionally ``attribution``,
    ``designed_pole_real``, ``designed_pole_imag`` (``floquet.csv``); ``designed`` (optional)
    is a sequence of complex designed poles, drawn in their own row when the table does not
    attribute them.
    """
    re_ = np.asarray(floquet["exponent_real"], dtype=float)
    im_ = np.asarray(floquet["exponent_imag"], dtype=float)
    if "attribution" in floquet:
        labels = [str(a).split("  [")[0].split(" (")[0] if isinstance(a, str) else "mode" for a in floquet["attribution"]]
    else:
        labels = ["Floquet exponents"] * len(re_)
    rows = list(dict.fromkeys(labels))
    if designed is not None and len(designed) and "designed_pole_real" not in floquet:
        rows.append("designed poles")
    fig, ax = plt.subplots(figsize=(_WIDTH, 0.9 + 0.45 * max(len(rows), 2)))
    y_of = {r: len(rows) - 1 - i for i, r in enumerate(rows)}
    ys = np.array([y_of[lab] for lab in labels], dtype=float)
    ax.plot(re_, ys, "ko", ms=6, mfc="none", label="Floquet exponent (real part)", zorder=3)
    if "designed_pole_real" in floquet:
        d_re = np.asarray(floquet["designed_pole_real"], dtype=float)
        ok = np.isfinite(d_re)
        if ok.any():
            ax.plot(d_re[ok], ys[ok], "C3x", ms=8, mew=1.5, label="designed pole", zorder=4)
    elif designed is not None and len(designed):
        d = np.asarray(designed, dtype=complex)
        ax.plot(d.real, np.full(d.shape, y_of["designed poles"], dtype=float), "C3x", ms=8, mew=1.5, label="designed pole")
    # imaginary parts at rounding level (defective blocks: ~sqrt(eps) of the real part) are not shown
    resolved = np.abs(im_) > 1e-3 * np.maximum(1.0, np.abs(re_))
    done = set()
    for x, y, w in zip(re_[resolved], ys[resolved], np.abs(im_[resolved])):
        key = (round(x, 6), y, round(w, 6))
        if key not in done:
            done.add(key)
            ax.annotate(f"±{w:.3g}j rad/s", (x, y), textcoords="offset points", xytext=(4, 6), fontsize=7)
    ax.set_xscale("symlog", linthresh=1.0, linscale=1.0)
    ax.axvline(0.0, color="0.5", lw=0.6)
    ax.set_yticks(list(y_of.values()), list(y_of.keys()), fontsize=8)
    ax.set_ylim(-0.7, len(rows) - 0.3)
    finite = re_[np.isfinite(re_)]
    lo = float(np.min(finite, initial=-1.0))
    left = min(-2.0, 3.0 * lo)
    ax.set_xlim(left, 1.0)
    ticks = [t for t in (-1000, -300, -100, -30, -10, -3, -1, 0, 1) if left <= t <= 1.0]
    ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    ax.set_xlabel("Re(exponent) [1/s]  (symmetric log scale, linear within ±1)")
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, fontsize=7, frameon=False)
    fig.tight_layout()
    return fig


def internal_map_figure(internal_map, *, title: str = ""):
    """The zero dynamics' return map (one lap along the path, Remark 3.2.2) as a circle map.

    ``internal_map`` has columns ``theta0, advance, lap_time`` (``internal_map.csv``): the
    base heading at the section and how much it advances over one lap.  The upper panel is
    the map :math:`\\theta_h \\mapsto \\theta_h + \\Delta\\theta_h \\pmod{2\\pi}` with the
    diagonal: its fixed points are where it crosses the diagonal, stable where its slope is
    below 1 (the internal exponent is ``log(slope) / lap time``); the lower panel the lap time.
    """
    th = np.asarray(internal_map["theta0"], dtype=float)
    adv = np.asarray(internal_map["advance"], dtype=float)
    after = np.mod(th + adv, 2.0 * np.pi)
    # break the line where the heading wraps, so the map is not drawn across the jump
    jumps = np.flatnonzero(np.abs(np.diff(after)) > np.pi) + 1
    x, y = np.insert(th, jumps, np.nan), np.insert(after, jumps, np.nan)
    fig, axes = _panels(2, height=1.9)
    axes[0].plot(x, y, "k", lw=1.2, label="θh after one lap (mod 2π)")
    axes[0].plot([0.0, 2.0 * np.pi], [0.0, 2.0 * np.pi], color="C3", ls="--", lw=0.9, label="fixed points: on the diagonal")
    axes[0].set_ylabel("θh after a lap [rad]", fontsize=9)
    axes[1].plot(th, internal_map["lap_time"], "k", lw=1.2, label="lap time")
    axes[1].set_ylabel("lap time [s]", fontsize=9)
    axes[1].set_xlabel("θh at the section [rad]")
    if title:
        axes[0].set_title(title, fontsize=10)
    return _finish(fig, axes)


def table_3_1_figure(table):
    """Table 3.1 at a glance: thesis / (scale x ours) per initial condition and controller.

    ``table`` has columns ``ic, controller, e_pf, e_pf_thesis, scale, ratio``
    (``table_3_1.csv`` of :mod:`mmctl.report.reproduce`).  A ratio of 1 is a row that agrees
    with the thesis after the controller's one common scale (ERRATA 10); the legend gives the scale.
    """
    fig, ax = plt.subplots(figsize=(_WIDTH, 3.4))
    controllers = list(dict.fromkeys(table["controller"]))
    width = 0.8 / max(len(controllers), 1)
    markers = ("o", "s", "^", "D")
    for k, ctrl in enumerate(controllers):
        part = table[table["controller"] == ctrl]
        x = np.asarray(part["ic"], dtype=float) + (k - (len(controllers) - 1) / 2) * width
        ax.plot(x, part["ratio"], markers[k % len(markers)], color=f"C{k}", ms=6,
                label=f"{ctrl} (scale {float(part['scale'].iloc[0]):.4g})")
    ax.axhline(1.0, color="0.3", lw=0.9)
    ax.axhspan(0.95, 1.05, color="0.85", alpha=0.5, lw=0, label="±5 %")
    ax.set_xticks(sorted(set(int(i) for i in table["ic"])))
    ax.set_xlabel("initial condition (Table 3.1 row)")
    ax.set_ylabel("thesis / (scale × ours) [1]")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    return fig


def domain_figure(domain, *, threshold: float | None = None):
    """Distance of :math:`(y_3, y_4)` to the singular set of the decoupling matrix (ERRATA 4), and the determinant.

    ``domain`` has columns ``t, dist_singular, det_task`` (``domain.csv``).
    """
    t = domain["t"]
    fig, axes = _panels(2)
    axes[0].plot(t, domain["dist_singular"], "k", lw=1.2, label="distance to singular set")
    if threshold is not None:
        axes[0].axhline(threshold, color="C3", ls="--", lw=0.9, label=f"required ≥ {threshold:g}")
    axes[0].set_ylabel("[rad]", fontsize=9)
    axes[1].plot(t, domain["det_task"], "k", lw=1.2, label="det dh_q G")
    axes[1].axhline(0.0, color="0.5", lw=0.6)
    axes[1].set_ylabel("det [m]", fontsize=9)
    return _finish(fig, axes)


_COMMENT = re.compile(r"<!--.*?-->", re.S)
_PROLOG = re.compile(r"<\?xml.*?\?>|<!DOCTYPE[^>]*>", re.S)
_METADATA = re.compile(r"<metadata>.*?</metadata>", re.S)
_SCRIPTISH = re.compile(r"<\s*/?\s*(script|foreignObject|iframe)\b", re.I)


def inline_svg(svg: str, prefix: str) -> str:
    """An SVG document made safe to inline in HTML beside other SVGs.

    Removes the XML prolog, the DOCTYPE, comments and the metadata block, prefixes every
    ``id`` (and the ``#id`` references to it) with ``prefix`` so that figures do not share
    clip paths or glyphs, and refuses scripts.  The ``width``/``height`` attributes stay
    (a figure keeps its size) and ``role="img"`` is added.
    """
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_-]*", prefix):
        raise ValueError(f"prefix must be an identifier, got {prefix!r}")
    text = _PROLOG.sub("", svg)
    text = _COMMENT.sub("", text)
    text = _METADATA.sub("", text)
    if _SCRIPTISH.search(text):
        raise ValueError("refusing to inline an SVG with script-like content")
    text = re.sub(r'\bid="([^"]+)"', lambda m: f'id="{prefix}-{m.group(1)}"', text)
    text = re.sub(r'url\(#([^)]+)\)', lambda m: f"url(#{prefix}-{m.group(1)})", text)
    text = re.sub(r'href="#([^"]+)"', lambda m: f'href="#{prefix}-{m.group(1)}"', text)
    text = text.replace("<svg ", '<svg role="img" ', 1)
    return text.strip()


def stability_chart(points, boundaries=None, *, parameter_name: str = "p"):
    """Floquet exponents along a continuation against the parameter, the boundaries marked.

    Parameters
    ----------
    points : pandas.DataFrame
        ``continuation.csv`` (:meth:`mmctl.analysis.continuation.ContinuationResult.frame`):
        ``parameter, stability`` and ``exponent_real_i, attribution_i`` per mode (mode 0 the trivial one).
    boundaries : pandas.DataFrame, optional
        ``boundaries.csv``: ``type, parameter``.
    parameter_name : str

    Returns
    -------
    matplotlib.figure.Figure
        Top: every transverse exponent's real part (symmetric-log scale, the designed ones
        grey, the others coloured by attribution); bottom: the largest one (linear), marked
        stable / unstable / undecided.  Vertical lines: the boundaries.
    """
    fig, axes = plt.subplots(2, 1, figsize=(_WIDTH, 5.6), sharex=True)
    p = np.asarray(points["parameter"], dtype=float)
    modes = sorted(int(c.rsplit("_", 1)[1]) for c in points.columns if c.startswith("exponent_real_"))
    colours = {}
    ax = axes[0]
    for i in modes[1:]:
        re_ = np.asarray(points[f"exponent_real_{i}"], dtype=float)
        labels = points[f"attribution_{i}"].astype(str)
        label = labels.mode().iloc[0] if len(labels) else f"mode {i}"
        designed = not (label.startswith("internal") or label.startswith("unattributed") or label.startswith("mode"))
        if label not in colours:
            colours[label] = "0.6" if designed else f"C{len(colours) % 10}"
        ax.plot(p, re_, ".-", color=colours[label], lw=0.8, ms=3, label=label if label not in ax.get_legend_handles_labels()[1] else None)
    ax.set_yscale("symlog", linthresh=0.1)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("Re(exponent) [1/s]")
    ax.legend(loc="best", fontsize=7)
    ax = axes[1]
    lead = np.asarray(points["max_transverse_real"], dtype=float)
    ax.plot(p, lead, "k-", lw=0.8)
    for verdict, style in (("stable", "C2o"), ("unstable", "C3s"), ("undecided", "C1^"), ("neutral", "C0d")):
        sel = np.asarray(points["stability"] == verdict)
        if sel.any():
            ax.plot(p[sel], lead[sel], style, ms=4, mfc="none", label=verdict)
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_ylabel("largest transverse Re [1/s]")
    ax.set_xlabel(parameter_name)
    if boundaries is not None:
        for _, b in boundaries.iterrows():
            for a in axes:
                a.axvline(float(b["parameter"]), color="C3", lw=1.0, ls="--")
            axes[1].annotate(f"{b['type']} {float(b['parameter']):.6g}", (float(b["parameter"]), 0.0), xytext=(4, 6),
                             textcoords="offset points", fontsize=7, color="C3")
    for a in axes:
        a.grid(True, alpha=0.3)
        a.tick_params(labelsize=8)
    axes[1].legend(loc="best", fontsize=7)
    fig.tight_layout()
    return fig


def verification_figure(returns):
    """The verification runs' distances lap by lap: one panel per margin end, 0.95x and 1.05x beside each other.

    Parameters
    ----------
    returns : pandas.DataFrame
        ``verification_returns.csv`` (:func:`mmctl.analysis.margins.verification_returns_frame`):
        ``quantity, channel, bound, factor, side, measured_from, lap, run_distance``.

    Returns
    -------
    matplotlib.figure.Figure
        Log-scale distance against the lap; inside runs (must converge) green circles, outside
        runs (must not) red squares; the title names the margin end and what was measured.
    """
    keys = list(dict.fromkeys(zip(returns["quantity"], returns["channel"], returns["bound"])))
    fig, axes = plt.subplots(max(len(keys), 1), 1, figsize=(_WIDTH, 2.2 * max(len(keys), 1)), squeeze=False)
    for ax, (quantity, channel, bound) in zip(axes[:, 0], keys):
        sel = returns[(returns["quantity"] == quantity) & (returns["channel"] == channel) & (returns["bound"] == bound)]
        for (factor, side), run in sel.groupby(["factor", "side"], sort=True):
            d = np.asarray(run["run_distance"], dtype=float)
            shown = np.where(d > 0, d, np.nan)  # a zero distance has no place on a log axis
            style = "C2o-" if side == "inside" else "C3s-"
            ax.plot(np.asarray(run["lap"]), shown, style, ms=3, lw=0.8, mfc="none",
                    label=f"{factor:g}x ({side}: must {'converge' if side == 'inside' else 'not converge'})")
        ax.set_yscale("log")
        what = " / ".join("from the orbit at the value" if m == "orbit at the value" else "between consecutive returns"
                          for m in dict.fromkeys(sel["measured_from"].astype(str)))
        ax.set_title(f"{quantity} [{channel}], {bound} end: distance {what}", fontsize=8)
        ax.set_ylabel("max-norm distance", fontsize=8)
        ax.grid(True, alpha=0.3, which="both")
        ax.tick_params(labelsize=7)
        ax.legend(loc="best", fontsize=7)
    axes[-1, 0].set_xlabel("lap (Poincare return; 0: the start)", fontsize=8)
    from matplotlib.ticker import MaxNLocator

    for ax in axes[:, 0]:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    return fig
