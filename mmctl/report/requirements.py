"""Design-review requirements: the scenario's ``[requirements]`` checked against what was measured.

A requirement is *required* (its threshold comes from the scenario, or from a default that
is on) or *not required* (shown for information, e.g. ``orbit_stable`` and ``max_abs_u`` by
default).  Its status is ``"pass"``, ``"fail"`` or ``"not required"``; a required check whose
measurement is not available (an analysis that does not apply, is missing or failed) FAILS,
and its note says why: a property that could not be shown is not met.  Nothing is ever
filled in: an unavailable measurement is ``NaN`` in the CSV and "not available" in the text.

Defaults (:class:`mmctl.scenario.RequirementsSection`): the run completes (stays in the
controller's domain to ``t_final``), the distance settles into a 1 cm band within the run,
:math:`(y_3, y_4)` stays 0.05 rad away from the singular set of the decoupling matrix
(ERRATA 4), every linear subsystem has a balanced disk margin of at least 0.5 (gain
margins [0.6, 1.67], phase ±28°).

``min_gain_margin = x`` (not required by default): the nonlinear input gain margin of the
orbit (all channels together, :func:`mmctl.analysis.margins.gain_margins`, computed by the
report's robustness section) must contain :math:`[1/x, x]`: with :math:`(k_-, k_+)` the interval
of :math:`k` around 1 with an orbitally asymptotically stable orbit, the measured factor
:math:`g = \\min(k_+, 1/k_-)` must be :math:`> x`, and every verification run must agree with
the margin.  An end with no loss in the searched range (which covers :math:`[1/(2x), 2x]`)
counts as beyond it; the measured factor is then a lower bound.

``min_offset_distance = x`` [m] and ``min_offset_heading = x`` [rad] (not required by default):
the largest initial offsets from which the loop, with its actuator limits, reaches the path
(:func:`mmctl.analysis.margins.offset_margins`, computed by the report's robustness section)
must be at least :math:`x` on BOTH sides: ``lower <= -x`` (inside the curve / clockwise) and
``upper >= x`` (outside / counter-clockwise).  A side with a loss counts only with its
verification runs agreeing (0.95x reaches, 1.05x does not); a side "not lost within" the
searched range passes when that range reaches :math:`x` (the report searches at least that
far) and is otherwise not available (fails); nothing beyond the searched range is claimed.

``min_delay_margin = x`` [s] (not required by default): the input delay margin of the orbit,
a pure delay on the physical generalized force (Eq. (2.27), all channels,
:func:`mmctl.analysis.margins.delay_margins` with ``point="input"``), must exceed :math:`x`,
its delay-differential verification runs agreeing.  No loss up to the searched delay (at least
:math:`2x`) counts as beyond it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from mmctl.scenario import PE_PARAMETERS, RequirementsSection

__all__ = ["REQUIREMENT_COLUMNS", "Measurements", "settling_time", "evaluate_requirements", "failed_requirements"]

#: Columns of ``requirements.csv``.
REQUIREMENT_COLUMNS = ("requirement", "description", "required", "threshold", "measured", "status",
                       "limit", "value", "unit", "note")


def settling_time(t, dist, band: float) -> float:
    """First time from which :math:`|d(t)| \\le` ``band`` until the end of the run (``inf`` if the last sample is outside).

    Parameters
    ----------
    t, dist : array_like, shape (T,)
    band : float
    """
    t = np.asarray(t, dtype=float)
    outside = np.abs(np.asarray(dist, dtype=float)) > band
    if t.size == 0 or outside[-1]:
        return math.inf
    idx = np.flatnonzero(outside)
    return float(t[0] if idx.size == 0 else t[idx[-1] + 1])


@dataclass(frozen=True)
class Measurements:
    """What the requirements are checked against (``None``: not available, with ``why``).

    Attributes
    ----------
    status, reason : str
        The run's status (``"completed"`` or ``"stopped"``) and why it stopped.
    t_end, t_final : float
    time, dist : ndarray
        The run's output grid and signed distance to the path.
    max_abs_u : tuple of float, shape (4,)
    min_singular_distance : float or None
    disk_margins : dict of str -> float or None
        Balanced disk margin per linear subsystem.
    orbit_stable : bool or None
        Orbital asymptotic stability of the periodic orbit, when the orbit analysis ran.
    pe : dict of str -> (bool, float) or None
        Per parameter: persistently excited, and :math:`\\min e_i/\\lambda_{max}`.
    pe_threshold : float or None
    gain_margin : dict or None
        The all-channel input gain margin (:func:`mmctl.report.review.gain_margin_measurement`):
        ``lower, upper, lower_bounded, upper_bounded, verified, lower_type, upper_type``.
    why : dict of str -> str
        Why a measurement is not available (keys ``singular``, ``gains``, ``orbit``, ``pe``,
        ``gain_margin``, ``offsets``, ``delay_margin``).
    offsets : dict of str -> dict, or None
        The initial-offset margins (:func:`mmctl.report.review.offset_margin_measurement`), keyed
        ``"distance"`` / ``"heading"``: ``lower, upper, lower_bounded, upper_bounded, lower_type,
        upper_type, searched_low, searched_high, lower_verified, upper_verified, verified``
        (each side is gated by its own verification flag).
    delay_margin : dict or None
        The physical-input delay margin (:func:`mmctl.report.review.delay_margin_measurement`):
        ``margin`` [s] (NaN: no loss in the searched range), ``bounded``, ``type``, ``verified``, ``linear``.
    """

    status: str
    reason: str
    t_end: float
    t_final: float
    time: np.ndarray
    dist: np.ndarray
    max_abs_u: tuple
    min_singular_distance: float | None = None
    disk_margins: dict | None = None
    orbit_stable: bool | None = None
    orbit_verdict: str = ""
    pe: dict | None = None
    pe_threshold: float | None = None
    adaptive: bool = False
    gain_margin: dict | None = None
    delay_margin: dict | None = None
    why: dict | None = None
    offsets: dict | None = None


def _fmt(x: float, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "not available"
    if math.isinf(x):
        return "never" if unit == "s" else ("inf" if x > 0 else "-inf")
    return f"{x:.6g}" + (f" {unit}" if unit else "")


def _row(requirement, description, required, threshold, measured, ok, *, limit=math.nan, value=math.nan, unit="", note=""):
    if not required:
        status = "not required"
    elif ok is None:
        status = "fail"
        note = ("not available: " + note) if note else "not available"
    else:
        status = "pass" if ok else "fail"
    return {
        "requirement": requirement, "description": description, "required": bool(required), "threshold": threshold,
        "measured": measured, "status": status, "limit": float(limit), "value": float(value), "unit": unit, "note": note,
    }


def evaluate_requirements(requirements: RequirementsSection | None, m: Measurements) -> pd.DataFrame:
    """The requirements table: one row per requirement, columns :data:`REQUIREMENT_COLUMNS`.

    Parameters
    ----------
    requirements : RequirementsSection or None
        ``None``: every default.
    m : Measurements
    """
    req = requirements or RequirementsSection()
    why = m.why or {}
    rows = []
    # the run stays in the controller's domain (no stop event) up to t_final
    rows.append(_row(
        "completed", "run stays in the controller's domain up to t_final", req.completed,
        f"completed to t_final = {m.t_final:g} s" if req.completed else "—",
        f"{m.status} at t = {m.t_end:g} s", m.status == "completed",
        limit=m.t_final, value=m.t_end, unit="s", note=m.reason,
    ))
    # settling time of the distance into the band
    ts = settling_time(m.time, m.dist, req.distance_band)
    if req.settling_time is None:
        limit, threshold = m.t_end, f"≤ t_end = {m.t_end:g} s (settles within the run)"
    else:
        limit, threshold = req.settling_time, f"≤ {req.settling_time:g} s"
    rows.append(_row(
        "settling_time", f"settling time of the distance into |dist| ≤ {req.distance_band:g} m", True,
        threshold, _fmt(ts, "s"), bool(ts <= limit), limit=limit, value=ts, unit="s",
        note="" if math.isfinite(ts) else f"final |dist| = {abs(float(m.dist[-1])) if len(m.dist) else math.nan:.3g} m is outside the band",
    ))
    # max |u_i|
    # u = (tau1, tau2, a, alpha): joint torques [N m], the base's forward force [N], its turning torque [N m]
    units = ("N m", "N m", "N", "N m")
    if req.max_abs_u is None:
        peak = float(max(m.max_abs_u))
        which = int(max(range(len(m.max_abs_u)), key=lambda i: m.max_abs_u[i]))
        rows.append(_row("max_abs_u", "max |u_i| over the run and the inputs", False, "—",
                         f"{_fmt(peak, units[which])} (u{which + 1})", None, value=peak, unit=units[which],
                         note="set [requirements] max_abs_u to require a bound"))
    else:
        bounds = req.max_abs_u * 4 if len(req.max_abs_u) == 1 else req.max_abs_u
        for i, (bound, peak) in enumerate(zip(bounds, m.max_abs_u)):
            rows.append(_row(f"max_abs_u{i + 1}", f"max |u{i + 1}| over the run", True, f"≤ {bound:g} {units[i]}",
                             _fmt(peak, units[i]), bool(peak <= bound), limit=bound, value=peak, unit=units[i]))
    # decoupling singularity (ERRATA 4)
    dsing = m.min_singular_distance
    rows.append(_row(
        "min_singular_distance", "min distance of (y3, y4) to the decoupling singular set l1 cos y4 + l2 cos(y3+y4) = 0",
        req.min_singular_distance > 0, f"≥ {req.min_singular_distance:g} rad" if req.min_singular_distance > 0 else "—",
        _fmt(dsing, "rad"), None if dsing is None else bool(dsing >= req.min_singular_distance),
        limit=req.min_singular_distance, value=math.nan if dsing is None else dsing, unit="rad",
        note="" if dsing is not None else why.get("singular", ""),
    ))
    # disk margins of the linear subsystems
    if m.disk_margins:
        worst_name = min(m.disk_margins, key=lambda k: (m.disk_margins[k] if m.disk_margins[k] == m.disk_margins[k] else -1))
        worst = m.disk_margins[worst_name]
        ok = None if worst != worst else bool(worst >= req.min_disk_margin)
        measured = f"{worst:.6g} ({worst_name})" if worst == worst else f"not available ({worst_name}: the loop is not stable)"
        note = "" if ok is not None else "margins of an unstable loop are undefined"
    else:
        worst, ok, measured, note = math.nan, None, "not available", why.get("gains", "")
    rows.append(_row(
        "min_disk_margin", "min balanced disk margin of the linear subsystems (xi, tangential, zeta)",
        req.min_disk_margin > 0, f"≥ {req.min_disk_margin:g}" if req.min_disk_margin > 0 else "—", measured, ok,
        limit=req.min_disk_margin, value=worst, note=note,
    ))
    # orbital stability (Floquet)
    if m.orbit_stable is None:
        measured = "not available"
        note = why.get("orbit", "")
    else:
        # the verdict's first clause ("no periodic orbit", "orbitally asymptotically stable periodic orbit (T = ...)")
        measured = m.orbit_verdict.split(";")[0].split(": ")[0] if m.orbit_verdict else (
            "orbitally asymptotically stable" if m.orbit_stable else "not orbitally asymptotically stable")
        note = m.orbit_verdict
    rows.append(_row(
        "orbit_stable", "the periodic orbit is orbitally asymptotically stable (Floquet multipliers inside the unit circle)",
        req.orbit_stable, "stable" if req.orbit_stable else "—", measured, m.orbit_stable,
        value=math.nan if m.orbit_stable is None else float(m.orbit_stable), note=note,
    ))
    # nonlinear input gain margin of the orbit (robustness section)
    x = req.min_gain_margin
    gm = m.gain_margin
    if gm is None:
        g, ok, measured, note = math.nan, None, "not available", why.get("gain_margin", "")
    else:
        g = min(gm["upper"], 1.0 / gm["lower"])
        lo = f"{gm['lower']:.6g} ({gm['lower_type']})" if gm["lower_bounded"] else f"< {gm['lower']:.6g}"
        up = f"{gm['upper']:.6g} ({gm['upper_type']})" if gm["upper_bounded"] else f"> {gm['upper']:.6g}"
        measured = f"k in ({lo}, {up}): g = {'≥ ' if not (gm['lower_bounded'] and gm['upper_bounded']) else ''}{g:.6g}"
        needs_check = gm["lower_bounded"] or gm["upper_bounded"]
        if needs_check and not gm["verified"]:
            ok, note = None, "a verification run at 0.95x/1.05x of the margin disagrees with it (robustness_verification.csv)"
        else:
            ok = None if x is None else bool(g > x)
            note = "verified by simulation at 0.95x and 1.05x" if needs_check else "no loss in the searched range"
    if x is not None or gm is not None:  # shown when required or measured
        rows.append(_row(
            "min_gain_margin", "the stable input-gain interval of the orbit (all channels, nonlinear loop) contains [1/x, x]",
            x is not None, f"[1/{x:g}, {x:g}] inside (g > {x:g})" if x is not None else "—", measured,
            ok, limit=math.nan if x is None else x, value=g, note=note,
        ))
    rows.extend(_offset_rows(req, m, why))
    # nonlinear input delay margin of the orbit (physical input; robustness section)
    xd = req.min_delay_margin
    dm = m.delay_margin
    if dm is None:
        dval, ok, measured, note = math.nan, None, "not available", why.get("delay_margin", "")
    else:
        dval = dm["margin"]
        if dm["bounded"]:
            measured = f"{dval:.6g} s ({dm['type']}; linear subsystems {dm['linear']:.6g} s)"
            if not dm["verified"]:
                ok, note = None, "a delay-differential run at 0.95x/1.05x of the margin disagrees with it (robustness_verification.csv)"
            else:
                ok = None if xd is None else bool(dval > xd)
                note = "verified by delay-differential simulation at 0.95x and 1.05x"
        else:
            measured, ok, note = "no loss in the searched range", (None if xd is None else True), "no loss in the searched range"
    if xd is not None or dm is not None:
        rows.append(_row(
            "min_delay_margin", "the orbit stays stable under a pure delay on the physical input u (all channels, nonlinear loop)",
            xd is not None, f"> {xd:g} s" if xd is not None else "—", measured, ok,
            limit=math.nan if xd is None else xd, value=dval, unit="s", note=note,
        ))
    # persistence of excitation (adaptive only)
    if m.adaptive:
        for p in PE_PARAMETERS:
            required = p in req.persistently_excited
            if m.pe is None or p not in m.pe:
                rows.append(_row(f"persistently_excited_{p}", f"regressor persistently exciting in the direction of {p}",
                                 required, "excited" if required else "—", "not available", None,
                                 note=why.get("pe", "")))
                continue
            excited, rel = m.pe[p]
            rows.append(_row(
                f"persistently_excited_{p}", f"regressor persistently exciting in the direction of {p} (Eq. (4.6))",
                required, f"e/λmax ≥ δ = {m.pe_threshold:g} in every window" if required else "—",
                ("excited" if excited else "not excited") + f" (min e/λmax = {rel:.3g})", bool(excited),
                limit=m.pe_threshold if m.pe_threshold is not None else math.nan, value=rel,
            ))
    return pd.DataFrame(rows, columns=list(REQUIREMENT_COLUMNS))


_OFFSET_REQUIREMENTS = (
    # (key, quantity, unit, (negative side, positive side), description)
    ("min_offset_distance", "distance", "m", ("inside", "outside"),
     "the loop (actuator limits included) reaches the path from every initial offset |d| <= x along the path normal, both sides"),
    ("min_offset_heading", "heading", "rad", ("clockwise", "counter-clockwise"),
     "the loop (actuator limits included) reaches the path from every initial heading offset |delta| <= x, both directions"),
)


def _offset_side(side: dict, x: float) -> tuple:
    """One side of an offset margin against the requirement ``x``: ``(ok, note)``, ``ok`` None when it cannot be shown.

    ``side``: ``margin`` (the offset's magnitude, >= 0), ``bounded`` (a loss was found),
    ``searched`` (the searched range's magnitude on that side), ``verified``.  A bounded margin
    passes when it is at least ``x`` and its verification runs agree; an unbounded one (no loss
    within the searched range) when the range reaches ``x``.
    """
    if side["bounded"]:
        if side["margin"] > 0.0 and not side["verified"]:
            return None, "a verification run at 0.95x/1.05x of the margin disagrees with it"
        return bool(side["margin"] >= x), ""
    if side["searched"] >= x:
        return True, ""
    return None, f"no loss within the searched {side['searched']:g}, which does not reach {x:g}"


def _offset_rows(req, m: Measurements, why: dict) -> list:
    """The ``min_offset_distance`` / ``min_offset_heading`` rows (when required or measured)."""
    rows = []
    for key, quantity, unit, (negative, positive), description in _OFFSET_REQUIREMENTS:
        x = getattr(req, key)
        om = (m.offsets or {}).get(quantity)
        if x is None and om is None:
            continue
        if om is None:
            value, ok, measured, note = math.nan, None, "not available", why.get("offsets", "")
        else:
            sides = {
                "lower": {"margin": -om["lower"], "bounded": om["lower_bounded"], "searched": -om["searched_low"],
                          "verified": om["lower_verified"], "type": om["lower_type"]},
                "upper": {"margin": om["upper"], "bounded": om["upper_bounded"], "searched": om["searched_high"],
                          "verified": om["upper_verified"], "type": om["upper_type"]},
            }
            value = min(s["margin"] for s in sides.values())

            def show(s, sign):
                v = f"{sign * s['margin']:.6g} {unit}"
                return f"{v} ({s['type']})" if s["bounded"] else f"not lost within {v}"

            measured = f"{negative} {show(sides['lower'], -1)}; {positive} {show(sides['upper'], 1)}"
            if x is None:
                ok, note = None, ""
            else:
                verdicts = {b: _offset_side(s, x) for b, s in sides.items()}
                if any(v[0] is False for v in verdicts.values()):
                    ok = False  # a computed margin below x on one side
                elif any(v[0] is None for v in verdicts.values()):
                    ok = None
                else:
                    ok = True
                names = {"lower": negative, "upper": positive}
                notes = [f"{names[b]}: {v[1]}" for b, v in verdicts.items() if v[1]]
                note = "; ".join(notes) if notes else ("verified by simulation at 0.95x and 1.05x"
                                                       if any(s["bounded"] for s in sides.values()) else "")
        rows.append(_row(
            key, description, x is not None, f"≥ {x:g} {unit} on both sides" if x is not None else "—", measured, ok,
            limit=math.nan if x is None else x, value=value, unit=unit, note=note,
        ))
    return rows


def failed_requirements(table: pd.DataFrame) -> list[str]:
    """Names of the requirements whose status is ``"fail"``."""
    return list(table.loc[table["status"] == "fail", "requirement"])
