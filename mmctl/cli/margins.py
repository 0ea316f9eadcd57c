"""``mmctl margins``: nonlinear margins of the closed loop about its periodic orbit.

::

    mmctl margins SCENARIO --out DIR [--set KEY=VALUE] [--channels all] [--gain-range 0.05,5]
                  [--mismatch mb,m1,m2,Iz,l1,l2|all|none] [--mismatch-range 0.2,5]
                  [--offsets auto|on|off] [--offset-distance 1] [--offset-heading 3.14159] [--offset-tolerance 1e-3]

For each input-gain margin (the plant input scaled by k: all channels together, and each
channel alone; k relative to the scenario's own ``[actuators] gain`` k0, the plant receiving
sat(k k0 u)) the orbit is continued from k = 1 down and up to the first place where it stops
being orbitally asymptotically stable or stops existing, and the margin is verified by
simulation at 0.95x and 1.05x (the Poincaré returns contract inside, not outside).  With
``--mismatch`` each named plant parameter is varied in the plant alone (the controller's model
fixed) the same way, from its nominal value p0 down to 0.2 p0 and up to 5 p0 (``--mismatch-range``),
and the residual distance of the true end effector to the path on the orbit is reported (at p0
and the largest over the stable interval).  Writes
``margins.csv`` (one row per margin: the interval, the boundary types, verified), ``verification.csv``
(every verification run with its evidence), ``verification_returns.csv`` (every distance each run judged, lap by
lap) and the figure ``verification.svg`` / ``.png`` of them, ``nominal_floquet.csv`` (the exponents at k = 1:
those of ``mmctl orbit``), ``saturation.csv`` (per input the peak force on the orbit, the
``[actuators]`` limit and the margin u_max / peak), ``continuation_<channel>_<lower|upper>.csv`` (``continuation_mismatch_<parameter>_...`` for the mismatch) and ``report.txt``.
With ``--offsets on`` (``auto``, the default: when the scenario's ``[actuators] u_max`` or ``rate_max`` is finite)
the largest initial offsets from which the loop, saturation included, reaches the path
(:func:`mmctl.analysis.margins.offset_margins`: the end effector moved along the path normal,
both sides, up to ``--offset-distance`` m; the robot turned about its end effector, both ways,
up to ``--offset-heading`` rad), each verified at 0.95x / 1.05x: ``offset_margins.csv`` and
``offset_runs.csv`` (every simulation of the search).  A run reaches the path when it completes
``sim.t_final`` and the true end effector's distance stays <= ``--offset-tolerance`` m over the
last quarter of it.
With ``--delay`` (default both insertion points) the input delay margins: ``delay_margins.csv`` (the margin at the
physical force u and at the linear subsystems' inputs v, each beside the smallest linear-subsystem delay margin,
with why they differ), ``delay_convergence_<point>.csv`` (the margin per Padé order) and ``delay_scan_<point>.csv``.
Exit code 0 whatever was found; 2 on bad input (including no orbit at the nominal loop when a
gain or mismatch margin is asked for).  An error in an option names the option (``--gain-range``).
"""

from __future__ import annotations

import math

from mmctl.cli._common import Console, add_out_options, add_subcommand, output_folder, parse_float, parse_floats
from mmctl.errors import MmctlInputError

__all__ = ["register", "run", "OFFSET_MODES"]

#: ``--offsets``: ``auto`` runs the offset margins when the scenario's ``[actuators] u_max`` or ``rate_max`` is finite.
OFFSET_MODES = ("auto", "on", "off")

#: The option the user typed for each options field (a bad value names the option, not the field).
_OPTION_FLAGS = {
    "margins.gain_range": "--gain-range",
    "margins.mismatch_range": "--mismatch-range",
    "margins.channels": "--channels",
    "offsets.distance_max": "--offset-distance",
    "offsets.heading_max": "--offset-heading",
    "offsets.tolerance": "--offset-tolerance",
    "margins.laps": "--verify-laps", "margins.laps_max": "--verify-laps", "delay.laps": "--verify-laps",
    "delay.laps_max": "--verify-laps",
}


def _verdict(v) -> str:
    """A verification run's outcome in words."""
    return "converges" if v.converged else ("does not converge" if v.decided else "undecided")


def _verify_laps(text) -> tuple:
    """``--verify-laps MIN,MAX``: the laps a verification run watches at least and at most (integers)."""
    values = parse_floats(text, "--verify-laps")
    if len(values) != 2 or any(v != int(v) for v in values):
        raise MmctlInputError("--verify-laps", f"expected two integers MIN,MAX, got {text!r}")
    return int(values[0]), int(values[1])


def _build(cls, **kwargs):
    """``cls(**kwargs)``, its :class:`MmctlInputError` re-raised naming the CLI option (``--gain-range``)."""
    try:
        return cls(**kwargs)
    except MmctlInputError as exc:
        flag = _OPTION_FLAGS.get(exc.field)
        if flag is None:
            raise
        raise MmctlInputError(flag, exc.message) from None


def register(subparsers) -> None:
    """Add the ``margins`` subcommand."""
    p = add_subcommand(
        subparsers,
        "margins",
        help="nonlinear margins of the periodic orbit (input gain, plant-parameter mismatch, input delay), verified by simulation",
        description=("Continue the closed loop's periodic orbit in the input gain (all channels, each channel) and, with "
                     "--mismatch, in plant parameters with the controller's model fixed, to where it is lost, and verify "
                     "each margin by simulation at 0.95x and 1.05x; the input delay margins (Padé-augmented Floquet, "
                     "delay-differential verification); the orbit's margin to the [actuators] saturation; the "
                     "largest initial offsets (distance, heading) from which the saturated loop reaches the path. "
                     "Minutes: each margin is two continuations."),
        examples=("mmctl margins orbit-circle-l0.5 --out runs/margins",
                  "mmctl margins orbit-circle-l0.5 --channels none --mismatch l1,l2 --out runs/mismatch",
                  "mmctl margins orbit-circle-l0.5 --set actuators.u_max=20 --channels none --out runs/offsets",
                  "mmctl margins orbit-circle-l0.5 --channels none --delay input --delay-order 4 --out runs/delay"),
    )
    p.add_argument("scenario", help="bundled name or path to a TOML file")
    add_out_options(p)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field, e.g. robot.l1=0.7")
    p.add_argument("--channels", default="all", help="'all' and/or input channels 1..4, e.g. all,1,2, or 'none' (default all; each channel is one more pair of continuations, minutes each)")
    p.add_argument("--gain-range", default="0.05,5", help="gains searched below and above 1, relative to the scenario's [actuators] gain (default 0.05,5)")
    p.add_argument("--mismatch", default="none",
                   help="plant parameters varied with the controller's model fixed: a list of mb,m1,m2,Iz,l1,l2, 'all' or "
                        "'none' (default none; each parameter is one more pair of continuations, about 0.5-3 min on the "
                        "bundled circle)")
    p.add_argument("--mismatch-range", default="0.2,5",
                   help="plant-parameter values searched relative to the nominal value, LOW,HIGH (default 0.2,5)")
    p.add_argument("--offsets", default="auto",
                   help="the largest initial offsets (distance, heading) from which the saturated loop reaches the path: "
                        "auto (default: when [actuators] u_max or rate_max is finite), on, off; a minute or more")
    p.add_argument("--offset-distance", default="1", metavar="M",
                   help="largest offset of the end effector from the path searched, each side [m] (default 1)")
    p.add_argument("--offset-heading", default=repr(math.pi), metavar="RAD",
                   help="largest heading error searched, each way [rad], at most pi (default pi)")
    p.add_argument("--offset-tolerance", default="1e-3", metavar="M",
                   help="reaches the path: |distance| <= this over the last quarter of sim.t_final [m] (default 1e-3)")
    p.add_argument("--delay", default=None,
                   help="input delay margins: 'input' (the physical force u, Eq. (2.27): what the plant receives), "
                        "'linearized' (the linear subsystems' inputs v, Eq. (3.22)), 'both' (default; on a rate-limited loop "
                        "the default is 'input' alone, before the limiter, on the compiled field, else skipped with a note) or "
                        "'none'; Padé-augmented Floquet, verified by delay-differential simulation (measured with the compiled "
                        "field and order 8: 1.5-3 min per point on the bundled loops)")
    p.add_argument("--delay-order", type=int, default=8, help="Padé order n of the delay's Floquet side (default 8; "
                   "the margin is first located with n = 2, then refined with 4, ..., n: the convergence table)")
    p.add_argument("--delay-max", type=float, default=1.0, help="largest delay searched [s] (default 1)")
    p.add_argument("--verify-laps", default="8,64", metavar="MIN,MAX",
                   help="Poincare returns each verification run watches: at least MIN (and two windows of one oscillation "
                        "of the leading multiplier), doubled while the trend is undecided, at most MAX (default 8,64)")
    p.set_defaults(func=run)


def _delay_points(text):
    text = str(text).strip()
    table = {"none": (), "both": ("linearized", "input"), "input": ("input",), "linearized": ("linearized",)}
    if text not in table:
        raise MmctlInputError("--delay", f"expected 'input', 'linearized', 'both' or 'none', got {text!r}")
    return table[text]


def _mismatch(text):
    from mmctl.analysis.margins import MISMATCH_PARAMETERS

    text = str(text).strip()
    if text == "none":
        return ()
    if text == "all":
        return MISMATCH_PARAMETERS
    out = []
    for item in text.split(","):
        item = item.strip()
        if item not in MISMATCH_PARAMETERS:
            raise MmctlInputError("--mismatch", f"expected 'all', 'none' or plant parameters among {','.join(MISMATCH_PARAMETERS)}, got {item!r}")
        if item not in out:
            out.append(item)
    return tuple(out)


def _channels(text):
    if str(text).strip() == "none":
        return ()
    out = []
    for item in str(text).split(","):
        item = item.strip()
        if item == "all":
            out.append("all")
        elif item in ("1", "2", "3", "4"):
            out.append(int(item) - 1)
        else:
            raise MmctlInputError("--channels", f"expected 'all' or 1..4, got {item!r}")
    if not out:
        raise MmctlInputError("--channels", "no channel given")
    return tuple(out)


def offset_lines(offsets) -> list[str]:
    """The ``report.txt`` lines of the offset margins (:class:`mmctl.analysis.margins.OffsetMargin`)."""
    lines = []
    for m in offsets:
        def end(value, typ, bounded):
            return f"{value:.6g} {m.unit} (beyond: {typ})" if bounded else typ

        limits = f"u_max {','.join(f'{u:g}' for u in m.u_max)}" + (
            f", rate_max {','.join(f'{r:g}' for r in m.rate_max)}" if any(math.isfinite(r) for r in m.rate_max) else "")
        def verdict(bound):  # each end by its own verification runs
            if not any(v.bound == bound for v in m.verification):
                return "no bound to verify"
            return "verified by simulation" if m.side_verified(bound) else "NOT verified"

        lines.append(f"offset     initial {m.quantity} [{limits}]: reaches the path down to "
                     f"{end(m.lower, m.lower_type, m.lower_bounded)}, up to {end(m.upper, m.upper_type, m.upper_bounded)}; "
                     f"lower end {verdict('lower')}, upper end {verdict('upper')}"
                     + f" ({len(m.runs)} runs of {m.horizon:g} s, tolerance {m.tolerance:g} m over the last {m.tail:g} s)")
        for v in m.verification:
            lines.append(f"  verify   {m.quantity} = {v.value:.6g} {m.unit} ({v.factor:g} x the {v.bound} margin, {v.side}): "
                         f"{v.outcome} ({'agrees' if v.agrees else 'DISAGREES'}): {v.evidence}")
    return lines


def run(args) -> int:
    """Run ``mmctl margins``."""
    from mmctl.analysis.margins import (MarginOptions, OffsetOptions, gain_margins, margins_frame, mismatch_margins,
                                        offset_margins, offset_margins_frame, offset_runs_frame, verification_frame,
                                        verification_returns_frame)
    from mmctl.analysis.orbits import analyze_orbit
    from mmctl.run import run_scenario
    from mmctl.scenario import load_scenario

    channels = _channels(args.channels)
    rng = parse_floats(args.gain_range, "--gain-range")
    if len(rng) != 2:
        raise MmctlInputError("--gain-range", f"expected two numbers LOW,HIGH, got {args.gain_range!r}")
    mismatch = _mismatch(args.mismatch)
    mrng = parse_floats(args.mismatch_range, "--mismatch-range")
    if len(mrng) != 2:
        raise MmctlInputError("--mismatch-range", f"expected two numbers LOW,HIGH, got {args.mismatch_range!r}")
    laps, laps_max = _verify_laps(args.verify_laps)
    options = _build(MarginOptions, gain_range=(rng[0], rng[1]), channels=channels, mismatch_range=(mrng[0], mrng[1]),
                     laps=laps, laps_max=laps_max)
    if args.offsets not in OFFSET_MODES:
        raise MmctlInputError("--offsets", f"expected one of {', '.join(OFFSET_MODES)}, got {args.offsets!r}")
    offset_options = _build(OffsetOptions, distance_max=parse_float(args.offset_distance, "--offset-distance"),
                            heading_max=parse_float(args.offset_heading, "--offset-heading"),
                            tolerance=parse_float(args.offset_tolerance, "--offset-tolerance"))
    from mmctl.analysis.margins import DelayOptions

    delay_points = _delay_points("both" if args.delay is None else args.delay)
    if not 1 <= args.delay_order <= 32:
        raise MmctlInputError("--delay-order", f"must be an integer in 1..32, got {args.delay_order}")
    orders = tuple(o for o in (2, 4, 8, 16) if o < args.delay_order) + (args.delay_order,)
    if not (args.delay_max > 0 and args.delay_max <= 100):
        raise MmctlInputError("--delay-max", f"must be in (0, 100] s, got {args.delay_max}")
    delay_options = _build(DelayOptions, orders=orders, delay_max=args.delay_max, laps=laps, laps_max=laps_max)
    scenario = load_scenario(args.scenario, args.set or ())
    run_ = run_scenario(scenario)
    from mmctl.actuation import ActuatedLoop

    delay_note = None
    if isinstance(run_.loop, ActuatedLoop) and delay_points:
        # the actuator dynamics act on the physical input: a delay before them is taken there (ActuatorChain)
        if args.delay == "linearized":
            raise MmctlInputError("--delay", "a loop with actuator dynamics ([actuators] rate_max) takes the delay at the "
                                  "physical input, before them: use --delay input")
        if args.delay is None:
            from mmctl.analysis.margins import why_no_compiled_delay_field

            why_slow = why_no_compiled_delay_field(run_.loop)
            if why_slow is None:
                # by default on the compiled field (measured on orbit-circle-l0.5-rate-limit: 2 min with verification)
                delay_points = ("input",)
                delay_note = ("input delay: at the physical input u only (the loop's rate limit acts there; the delay is "
                              "taken before the limiter)")
            else:
                # not on the numpy field: measured on orbit-circle-l0.5-rate-limit, Padé order 2 alone took 8 min 50 s
                delay_points = ()
                delay_note = (f"input delay: not computed by default on a rate-limited loop without the compiled field "
                              f"({why_slow}; minutes per Padé order): ask for it with --delay input, the delay taken "
                              f"before the limiter")
        else:
            delay_points = tuple(p for p in delay_points if p != "linearized")
            if args.delay == "both":
                delay_note = ("input delay on the linearized input v: not computed (the loop's rate limit acts on the "
                              "physical input u; the delay is taken there, before the limiter)")
    from mmctl.analysis.margins import rate_limits

    saturated = any(math.isfinite(u) for u in tuple(run_.loop.actuator.u_max) + rate_limits(run_.loop))
    want_offsets = args.offsets == "on" or (args.offsets == "auto" and saturated)
    want_orbit = bool(channels or mismatch or delay_points) or not want_offsets
    from mmctl.analysis.floquet import StiffVariationalEquation

    try:
        start = analyze_orbit(run_.loop, run_.x0, transient=run_.result, sim_options=run_.options, name=run_.name)
        orbit_line = start.verdict
    except StiffVariationalEquation as exc:
        if want_orbit:
            raise  # the gain / mismatch margins need the Floquet exponents: one line naming the field, exit 2
        start, orbit_line = None, f"not analysed ({exc})"
    if start is not None and not start.has_orbit and want_orbit:
        raise MmctlInputError("scenario", f"no periodic orbit of the nominal loop to take margins about: {start.verdict}")
    console = Console(args)
    fmt = "%.12g"
    from mmctl.analysis.margins import saturation_frame
    from mmctl.columns import write_columns

    with output_folder(args) as folder:
        lines = [f"scenario   {scenario.name}", f"orbit      {orbit_line}"]
        if delay_note:
            lines.append(delay_note)
        saturation = None
        has_orbit = start is not None and start.has_orbit
        if has_orbit:
            folder.write_csv("nominal_floquet.csv", start.modes, index=False, float_format=fmt)
            saturation = saturation_frame(run_.loop, start)
            folder.write_csv("saturation.csv", saturation, index=False, float_format=fmt)
            for r in saturation.itertuples():
                lines.append(f"saturation {r.input}: max |u| on the orbit {r.max_abs_u_on_orbit:.6g}, u_max {r.u_max:g}, "
                             f"margin {r.saturation_margin:.4g}" + (" (the orbit saturates)" if r.saturates else ""))
        offsets = []
        if want_offsets:
            offsets = offset_margins(run_.loop, run_.x0, sim_options=run_.options, options=offset_options,
                                     progress=lambda text: console.status(f"progress   {text}"))
            folder.write_csv("offset_margins.csv", offset_margins_frame(offsets), index=False, float_format=fmt)
            folder.write_csv("offset_runs.csv", offset_runs_frame(offsets), index=False, float_format=fmt)
            lines += offset_lines(offsets)
        margins = []
        if has_orbit:
            margins = gain_margins(run_.loop, run_.x0, sim_options=run_.options, options=options, start=start,
                                   progress=lambda text: console.status(f"progress   {text}"))
            margins += mismatch_margins(run_.loop, run_.x0, mismatch, sim_options=run_.options, options=options, start=start,
                                        progress=lambda text: console.status(f"progress   {text}"))
        delays, linear = [], {}
        if has_orbit:
            from mmctl.analysis.margins import delay_frame, delay_margins, linear_delay_margins

            delays = [delay_margins(run_.loop, run_.x0, point=pt, sim_options=run_.options, options=delay_options, start=start,
                                    progress=lambda text: console.status(f"progress   {text}")) for pt in delay_points]
            linear = linear_delay_margins(run_.loop)
            if delays:
                folder.write_csv("delay_margins.csv", delay_frame(delays, linear), index=False, float_format=fmt)
                for dm in delays:
                    folder.write_csv(f"delay_convergence_{dm.channel}.csv", dm.details["convergence"], index=False, float_format=fmt)
                    folder.write_csv(f"delay_scan_{dm.channel}.csv", dm.details["scan"], index=False, float_format=fmt)
            margins += delays
        folder.write_csv("margins.csv", margins_frame(margins), index=False, float_format=fmt)
        folder.write_csv("verification.csv", verification_frame(margins), index=False, float_format=fmt)
        returns = verification_returns_frame(margins)
        folder.write_csv("verification_returns.csv", returns, index=False, float_format=fmt)
        if len(returns):
            from mmctl.report.figures import verification_figure
            from mmctl.report.runfiles import write_figure

            write_figure(verification_figure(returns), folder, "verification")
        for m in margins:
            if m.margin == "input delay":
                lines.extend(_delay_lines(m, linear))
                continue
            for res, bound in zip(m.continuation, ("lower", "upper")):
                stem = m.channel if m.margin == "input gain" else f"mismatch_{m.channel}"
                folder.write_csv(f"continuation_{stem}_{bound}.csv", res.frame(), index=False, float_format=fmt)
            lo = f"{m.lower:.6g} ({m.lower_type})" if m.lower_bounded else f"< {m.lower:g} ({m.lower_type})"
            up = f"{m.upper:.6g} ({m.upper_type})" if m.upper_bounded else f"> {m.upper:g} ({m.upper_type})"
            what = "k" if m.margin == "input gain" else f"{m.channel} (nominal {m.nominal:g})"
            residual = (f"; residual distance on the orbit {m.residual_distance_nominal:.3g} m at nominal, up to "
                        f"{m.residual_distance_max:.3g} m inside" if m.margin != "input gain" else "")
            lines.append(f"margin     {m.margin} [{m.channel}]: stable orbit for {what} in ({lo}, {up}){residual}; "
                         + ("verified by simulation" if m.verified else ("NOT verified" if m.verification else "no bound to verify")))
            for v in m.verification:
                lines.append(f"  verify   {'k' if m.margin == 'input gain' else m.channel} = {v.value:.6g} ({v.factor:g} x the "
                             f"{v.bound} margin, {v.side}): {_verdict(v)} "
                             f"({'agrees' if v.agrees else 'DISAGREES'}): {v.evidence}")
        folder.write_text("report.txt", "\n".join(lines) + "\n")
        folder.write_scenario(scenario)
        write_columns(folder)
        folder.write_provenance(scenario=scenario)
    console.result("\n".join(lines))
    files = console.wrote_folder(folder)
    console.emit_json({"scenario": scenario.name, "margins": margins_frame(margins).to_dict("records"),
                       "saturation": saturation.to_dict("records") if saturation is not None else [],
                       "offset_margins": offset_margins_frame(offsets).to_dict("records"),
                       "delay_margins": delay_frame(delays, linear).to_dict("records") if delays else [],
                       "verification": verification_frame(margins).to_dict("records"),
                       "out": str(folder.root), "files": files})
    return 0


def _delay_lines(m, linear) -> list:
    from mmctl.analysis.margins import delay_explanation

    sub, lin = min(linear.items(), key=lambda kv: kv[1])
    val = f"{m.upper:.6g} s ({m.upper_type})" if m.upper_bounded else f"> {m.upper:g} s (none in range)"
    change = m.details["change_last_doubling"]
    change = f"change at the last doubling {change:.2e} s" if change == change else "one order: no convergence check"
    lines = [f"margin     input delay [{m.channel}]: stable orbit for d < {val}, Padé order {m.details['order']} "
             f"({change}); linear subsystems' smallest delay "
             f"margin {lin:.6g} s ({sub}), ratio {m.upper / lin:.4f}; "
             + ("verified by delay-differential simulation" if m.verified else ("NOT verified" if m.verification else "no bound to verify")),
             f"  why      {delay_explanation(m)}"]
    for r in m.details["convergence"].itertuples():
        lines.append(f"  Padé     n = {r.pade_order}: margin {r.delay_margin:.8g} s, dominant exponent past the margin "
                     f"{r.exponent1_real:+.3e} {r.exponent1_imag:+.4f}j 1/s")
    for v in m.verification:
        lines.append(f"  verify   d = {v.value:.6g} s ({v.factor:g} x the margin, {v.side}): "
                     f"{_verdict(v)} ({'agrees' if v.agrees else 'DISAGREES'}): {v.evidence}")
    return lines
