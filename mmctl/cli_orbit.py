"""``mmctl orbit`` and ``mmctl zero-dynamics``: periodic orbits, Floquet exponents, zero dynamics.

::

    mmctl orbit SCENARIO --out DIR [--set robot.l1=0.7] [--section LAMBDA] [--transient T]
    mmctl zero-dynamics SCENARIO --out DIR [--set ...] [--lam0 LAMBDA] [--arm-lengths 1.0,1.2,1.4]

``orbit`` writes ``floquet.csv`` (``mode, exponent_real, exponent_imag, multiplier_abs,
attribution``, then block and designed-pole columns), ``orbit.csv`` (one period, the
timeseries columns), ``returns.csv`` (Poincaré returns after the transient),
``internal_modes.csv`` (eigenvectors of the internal modes), ``transverse_monodromy.csv``
(the linearized Poincaré map in an orthonormal basis of :math:`f(x_0)^\\perp`; its tiny
eigenvalues are not resolved in floating point, the exponents in ``floquet.csv`` are),
``internal_map.csv`` (the zero dynamics' return map) and ``report.txt``, and prints the verdict and the
self-checks.  Without a periodic orbit the verdict says why; ``floquet.csv`` and
``orbit.csv`` are then written with their header only.  Exit code 0 either way.

``zero-dynamics`` writes ``zstar.csv`` (sampled points of :math:`Z^*` with the ranks of
the zero-dynamics algorithm), ``spectrum.csv`` (closed-loop Jacobian on :math:`Z^*`),
``domain.csv`` (decoupling determinant, distance to its singular set and membership of
W along the scenario's run), ``internal_map.csv``, optionally ``internal_sweep.csv``
(internal exponent vs total arm length) and ``report.txt``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pandas as pd

from mmctl.errors import MmctlInputError

__all__ = ["register", "run"]


def _float(text: str, field: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise MmctlInputError(field, f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise MmctlInputError(field, f"must be finite, got {text!r}")
    return value


def _floats(text: str, field: str) -> list[float]:
    items = [t for t in text.replace(" ", "").split(",") if t]
    if not items:
        raise MmctlInputError(field, f"expected a comma-separated list of numbers, got {text!r}")
    return [_float(t, field) for t in items]


def register(subparsers) -> None:
    """Add the ``orbit`` and ``zero-dynamics`` subcommands."""
    p = subparsers.add_parser(
        "orbit",
        help="find the periodic orbit, its Floquet exponents and what each mode is",
        description=(
            "Integrate through the transient, solve the periodic boundary-value problem by shooting on the "
            "section lambda* = SECTION, and report Floquet multipliers/exponents (periodic Schur), the "
            "self-checks (trivial multiplier, Liouville), the attribution of each exponent to the designed "
            "poles, and the internal (zero-dynamics) mode. Without an orbit, a verdict with the evidence."
        ),
    )
    p.add_argument("scenario", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field, e.g. robot.l1=0.7")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--section", default="0", help="lambda* of the Poincare section (default 0)")
    p.add_argument("--transient", default=None, help="transient length [s] (default: the scenario's sim.t_final)")
    p.add_argument("--laps", default="3", help="Poincare returns recorded after the transient (default 3)")
    p.add_argument("--tol", default="1e-9", help="shooting tolerance (default 1e-9)")
    p.add_argument("--always-shoot", action="store_true",
                   help="attempt the shooting even when the zero dynamics prove there is no orbit")
    p.set_defaults(func=_cmd_orbit)

    p = subparsers.add_parser(
        "zero-dynamics",
        help="Z, Z* (Lemma 3.2.1), the internal return map, and the decoupling determinant along the run",
        description=(
            "Numerically: the output-zeroing set Z and the zero-dynamics manifold Z* near the path (dimensions, "
            "equilibria, spectrum of the closed-loop Jacobian on Z*); the zero dynamics while moving along the "
            "path (one lap as a circle map of the base heading); and, along the scenario's run, the decoupling "
            "determinant (ERRATA 4), the distance to its singular set and whether the run stayed in W (Prop. 3.2.1)."
        ),
    )
    p.add_argument("scenario", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field, e.g. robot.l1=0.7")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--lam0", default="0", help="path parameter of Z (y_PF = (0, lam0, 0, 0); default 0)")
    p.add_argument("--section", default="0", help="lambda* of the internal return map's section (default 0)")
    p.add_argument("--arm-lengths", dest="arm_lengths", default=None, metavar="L1,L2,...",
                   help="also tabulate the internal exponent for these total arm lengths l1 + l2 (ratio kept)")
    p.set_defaults(func=_cmd_zero_dynamics)


def run(args) -> int:
    """Dispatch (the main CLI's default handler for these subcommands)."""
    return args.func(args)


def _cmd_orbit(args) -> int:
    from mmctl.analysis.orbits import FLOQUET_COLUMNS, OrbitOptions, analyze_orbit
    from mmctl.scenario import load_scenario
    from mmctl.simulate import TIMESERIES_COLUMNS

    scenario = load_scenario(args.scenario, args.set or ())
    laps = _float(args.laps, "--laps")
    if laps != int(laps) or laps < 1:
        raise MmctlInputError("--laps", f"must be a positive integer, got {args.laps!r}")
    options = OrbitOptions(
        section=_float(args.section, "--section"),
        t_transient=None if args.transient is None else _float(args.transient, "--transient"),
        laps=int(laps),
        tol=_float(args.tol, "--tol"),
        use_internal_map=not args.always_shoot,
    )
    result = analyze_orbit(scenario, options=options)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fmt = "%.12g"
    if result.has_orbit:
        result.modes.to_csv(out / "floquet.csv", index=False, float_format=fmt)
        result.orbit_frame(scenario.sim.dt_output).to_csv(out / "orbit.csv", index=False, float_format=fmt)
        rows = []
        for im in result.internal_modes:
            row = {"mode": im.index, "exponent_real": im.exponent.real, "exponent_imag": im.exponent.imag,
                   "multiplier_abs": im.multiplier_abs, "words": im.words}
            row.update({f"d_{k}": v for k, v in im.eigenvector.items()})
            row.update({f"reading_{k}": v for k, v in im.reading.items()})
            rows.append(row)
        pd.DataFrame(rows).to_csv(out / "internal_modes.csv", index=False, float_format=fmt)
        B = result.floquet.transverse_monodromy()
        pd.DataFrame(B, columns=[f"c{i}" for i in range(B.shape[1])]).to_csv(out / "transverse_monodromy.csv", index=False, float_format="%.17g")
    else:
        pd.DataFrame(columns=list(FLOQUET_COLUMNS)).to_csv(out / "floquet.csv", index=False)
        pd.DataFrame(columns=list(TIMESERIES_COLUMNS)).to_csv(out / "orbit.csv", index=False)
    if result.returns is not None:
        result.returns.to_csv(out / "returns.csv", index=False, float_format=fmt)
    if result.internal_map is not None:
        result.internal_map.frame().to_csv(out / "internal_map.csv", index=False, float_format=fmt)
    lines = result.report_lines()
    (out / "report.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    written = "floquet.csv, orbit.csv" + ("" if result.has_orbit else " (header only: no orbit)")
    print(f"wrote      {out}/{written}, report.txt")
    return 0


def _cmd_zero_dynamics(args) -> int:
    import numpy as np

    from mmctl.analysis.orbits import OrbitSpace
    from mmctl.analysis.zerodynamics import domain_along_run, internal_exponent_sweep, internal_return_map, zero_dynamics
    from mmctl.assemble import run_scenario
    from mmctl.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.set or ())
    lam0 = _float(args.lam0, "--lam0")
    section = _float(args.section, "--section")
    arms = None if args.arm_lengths is None else _floats(args.arm_lengths, "--arm-lengths")
    if arms is not None and any(a <= 0 for a in arms):
        raise MmctlInputError("--arm-lengths", f"arm lengths must be positive, got {args.arm_lengths!r}")
    loop, result = run_scenario(scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fmt = "%.12g"
    lines = [f"scenario   {scenario.name}"]
    try:
        zd = zero_dynamics(loop, lam0=lam0)
    except MmctlInputError as exc:
        known = False
        lines.append(f"Lemma 3.2.1 (Z, Z*): not applicable ({exc.message})")
    else:
        known = True
        zd.points.to_csv(out / "zstar.csv", index=False, float_format=fmt)
        zd.spectrum.to_csv(out / "spectrum.csv", index=False, float_format=fmt)
        lines += ["Lemma 3.2.1 (Z, Z*):"] + [f"  {f}" for f in zd.findings]
    dom = domain_along_run(loop, result)
    dom.timeseries.to_csv(out / "domain.csv", index=False, float_format=fmt)
    lines += ["along the run (ERRATA 4, Prop. 3.2.1):"] + [f"  {x}" for x in dom.lines()]
    try:
        if not known:
            raise MmctlInputError("controller.kind", "the internal return map is for PF1/PF2 on a known path")
        OrbitSpace.from_loop(loop, loop.initial_state(scenario.initial.q, scenario.initial.v))  # supported timing laws
        imap = internal_return_map(loop.controller, section=section)
    except (MmctlInputError, RuntimeError, np.linalg.LinAlgError) as exc:
        lines.append(f"internal return map: not available ({exc})")
        if arms is not None:
            lines.append("internal exponent vs arm length: not available (needs the internal return map)")
            arms = None
    else:
        imap.frame().to_csv(out / "internal_map.csv", index=False, float_format=fmt)
        lines += ["zero dynamics moving along the path (Remarks 3.2.1, 3.2.2):",
                  f"  L = l1 + l2 = {imap.arm_length:g} m: {imap.classification}; {imap.explanation}"]
    if arms is not None:
        sweep = internal_exponent_sweep(scenario, arms, section=section)
        sweep.to_csv(out / "internal_sweep.csv", index=False, float_format=fmt)
        lines.append("internal exponent vs total arm length (ratio l1/l2 kept; only L matters on the path):")
        lines.append("  L [m]    classification   stable exp [1/s]   unstable exp   rel. rotation [turns/lap]   closed form")
        for _, r in sweep.iterrows():
            lines.append(f"  {r['L']:6.3f}   {r['classification']:<14s}   {r['stable_exponent']:+14.9f}   "
                         f"{r['unstable_exponent']:+12.6f}   {r['relative_rotation']:+12.6f}   {r['closed_form_stable']:+.9f}")
    (out / "report.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    print(f"wrote      {out}/" + ("zstar.csv, spectrum.csv, " if known else "") + "domain.csv, report.txt")
    return 0


def main(argv=None) -> int:  # pragma: no cover - convenience entry
    """Standalone entry with only these subcommands."""
    parser = argparse.ArgumentParser(prog="mmctl")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return run(args)
