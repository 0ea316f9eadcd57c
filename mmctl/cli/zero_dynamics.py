"""``mmctl zero-dynamics``: Z, Z* (Lemma 3.2.1), the internal return map, the domain along the run.

::

    mmctl zero-dynamics SCENARIO --out DIR [--set ...] [--lam0 LAMBDA] [--arm-lengths 1.0,1.2,1.4]

``zero-dynamics`` writes ``zstar.csv`` (sampled points of :math:`Z^*` with the ranks of
the zero-dynamics algorithm), ``spectrum.csv`` (closed-loop Jacobian on :math:`Z^*`),
``domain.csv`` (decoupling determinant, distance to its singular set and membership of
W along the scenario's run), ``internal_map.csv``, optionally ``internal_sweep.csv``
(internal exponent vs total arm length) and ``report.txt``.
"""

from __future__ import annotations

from mmctl.cli._common import Console, add_out_options, add_subcommand, output_folder, parse_float, parse_floats
from mmctl.errors import MmctlInputError

__all__ = ["register", "run", "MAX_ARM_LENGTH"]

#: Longest total arm length ``--arm-lengths`` may ask for [m].
MAX_ARM_LENGTH = 1e3


def register(subparsers) -> None:
    """Add the ``zero-dynamics`` subcommand."""
    p = add_subcommand(
        subparsers,
        "zero-dynamics",
        help="Z, Z* (Lemma 3.2.1), the internal return map, and the decoupling determinant along the run",
        description=(
            "Numerically: the output-zeroing set Z and the zero-dynamics manifold Z* near the path (dimensions, "
            "equilibria, spectrum of the closed-loop Jacobian on Z*); the zero dynamics while moving along the "
            "path (one lap as a circle map of the base heading); and, along the scenario's run, the decoupling "
            "determinant (ERRATA 4), the distance to its singular set and whether the run stayed in W (Prop. 3.2.1)."
        ),
        examples=("mmctl zero-dynamics orbit-circle-l0.7 --out runs/zd",
                  "mmctl zero-dynamics orbit-circle-l0.7 --arm-lengths 1.0,1.2,1.4,1.6,2.0 --out runs/zd-sweep",
                  "mmctl zero-dynamics fig-3.2-known-circle --lam0 1.57 --out runs/zd-fig32"),
    )
    p.add_argument("scenario", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field, e.g. robot.l1=0.7")
    add_out_options(p)
    p.add_argument("--lam0", default="0", help="path parameter of Z (y_PF = (0, lam0, 0, 0); default 0)")
    p.add_argument("--section", default="0", help="lambda* of the internal return map's section (default 0)")
    p.add_argument("--arm-lengths", dest="arm_lengths", default=None, metavar="L1,L2,...",
                   help="also tabulate the internal exponent for these total arm lengths l1 + l2 (ratio kept)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``mmctl zero-dynamics``: Z, Z*, the internal return map and the domain along the run."""
    from mmctl.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.set or ())
    lam0 = parse_float(args.lam0, "--lam0")
    section = parse_float(args.section, "--section")
    arms = None if args.arm_lengths is None else parse_floats(args.arm_lengths, "--arm-lengths")
    if arms is not None and any(not 0 < a <= MAX_ARM_LENGTH for a in arms):
        raise MmctlInputError("--arm-lengths", f"arm lengths must be in (0, {MAX_ARM_LENGTH:g}] m, got {args.arm_lengths!r}")
    if arms is not None and len(arms) > 100:
        raise MmctlInputError("--arm-lengths", f"at most 100 arm lengths, got {len(arms)}")
    console = Console(args)
    console.status(f"zero-dynamics {scenario.name}: simulating, Z and Z*, the internal return map ...")
    with output_folder(args) as folder, console.task("zero-dynamics"):
        lines, known = _write(folder, scenario, lam0, section, arms)
    console.result("\n".join(lines))
    files = console.wrote_folder(folder)
    console.emit_json({"scenario": scenario.name, "report": lines, "out": str(folder.root), "files": files})
    return 0


def _write(folder, scenario, lam0, section, arms) -> tuple[list[str], bool]:
    """Compute and write the zero-dynamics files and figures into the open output folder; (report lines, Z* known)."""
    import numpy as np

    from mmctl import progress
    from mmctl.analysis.orbits import OrbitSpace
    from mmctl.analysis.zerodynamics import domain_along_run, internal_exponent_sweep, internal_return_map, zero_dynamics
    from mmctl.columns import write_columns
    from mmctl.report.figures import domain_figure, internal_map_figure
    from mmctl.report.runfiles import write_figure
    from mmctl.run import run_scenario

    progress.report("simulate")
    run = run_scenario(scenario)
    loop, result = run.loop, run.result
    progress.report("Z and Z* (Lemma 3.2.1)")
    fmt = "%.12g"
    lines = [f"scenario   {scenario.name}"]
    try:
        zd = zero_dynamics(loop, lam0=lam0)
    except MmctlInputError as exc:
        known = False
        lines.append(f"Lemma 3.2.1 (Z, Z*): not applicable ({exc.message})")
    else:
        known = True
        folder.write_csv("zstar.csv", zd.points, float_format=fmt)
        folder.write_csv("spectrum.csv", zd.spectrum, float_format=fmt)
        lines += ["Lemma 3.2.1 (Z, Z*):"] + [f"  {f}" for f in zd.findings]
    progress.report("domain along the run")
    dom = domain_along_run(loop, result)
    folder.write_csv("domain.csv", dom.timeseries, float_format=fmt)
    write_figure(domain_figure(dom.timeseries), folder, "domain")
    lines += ["along the run (ERRATA 4, Prop. 3.2.1):"] + [f"  {x}" for x in dom.lines()]
    try:
        if not known:
            raise MmctlInputError("controller.kind", "the internal return map is for PF1/PF2 on a known path")
        OrbitSpace.from_loop(loop, run.x0)  # supported timing laws
        progress.report("internal return map")
        imap = internal_return_map(loop, section=section)
    except (MmctlInputError, RuntimeError, np.linalg.LinAlgError) as exc:
        lines.append(f"internal return map: not available ({exc})")
        if arms is not None:
            lines.append("internal exponent vs arm length: not available (needs the internal return map)")
            arms = None
    else:
        folder.write_csv("internal_map.csv", imap.frame(), float_format=fmt)
        write_figure(internal_map_figure(imap.frame(), title=f"{scenario.name}: zero dynamics, one lap"), folder, "internal_map")
        lines += ["zero dynamics moving along the path (Remarks 3.2.1, 3.2.2):",
                  f"  L = l1 + l2 = {imap.arm_length:g} m: {imap.classification}; {imap.explanation}"]
    if arms is not None:
        progress.report("internal exponent vs arm length", 0, len(arms), "lengths")
        sweep = internal_exponent_sweep(loop, arms, section=section)
        folder.write_csv("internal_sweep.csv", sweep, float_format=fmt)
        lines.append("internal exponent vs total arm length (ratio l1/l2 kept; only L matters on the path):")
        lines.append("  L [m]    classification   stable exp [1/s]   unstable exp   rel. rotation [turns/lap]   closed form")
        for _, r in sweep.iterrows():
            lines.append(f"  {r['L']:6.3f}   {r['classification']:<14s}   {r['stable_exponent']:+14.9f}   "
                         f"{r['unstable_exponent']:+12.6f}   {r['relative_rotation']:+12.6f}   {r['closed_form_stable']:+.9f}")
    folder.write_text("report.txt", "\n".join(lines) + "\n")
    write_columns(folder)
    folder.write_scenario(scenario)
    folder.write_provenance(scenario=scenario)
    return lines, known
