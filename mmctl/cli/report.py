"""``mmctl report``: a design-review report of one scenario (HTML + CSV).

::

    mmctl report SCENARIO [--set KEY=VALUE ...] --out DIR [--orbit auto|on|off] [--orbit-timeout S]
                 [--robustness auto|on|off] [--robustness-mismatch l1,l2] [--robustness-timeout S]
    mmctl report SWEEP --out DIR          (a sweep file or bundled sweep: as ``mmctl sweep SWEEP --out DIR``)

Runs what applies to the scenario (simulation, gains check, domain and zero-dynamics
checks, the periodic-orbit / Floquet analysis, persistence of excitation for adaptive
controllers), writes ``DIR/index.html`` and every CSV it was built from, and prints the
verdict.  Exit codes: 0 when every required check passes, 3 when one fails (so a design
review can gate CI), 2 on bad input (one line on stderr, from :mod:`mmctl.cli._common`).
"""

from __future__ import annotations

import shlex
import sys

from mmctl.cli._common import Console, add_out_options, add_subcommand, output_folder, parse_float
from mmctl.errors import MmctlInputError

__all__ = ["register", "run", "EXIT_FAILED_REQUIREMENT"]

#: Exit code of ``mmctl report`` when a requirement fails.
EXIT_FAILED_REQUIREMENT = 3
#: Largest ``--orbit-timeout`` [s] accepted (one day).
MAX_ORBIT_TIMEOUT = 86400.0
#: Largest accepted --robustness-timeout [s] (one day).
MAX_ROBUSTNESS_TIMEOUT = 86400.0


def register(subparsers) -> None:
    """Add the ``report`` subcommand (its ``func`` is :func:`run`)."""
    p = add_subcommand(
        subparsers,
        "report",
        help="design-review report of a scenario: index.html + CSVs; exit 3 when a requirement fails",
        description="Simulate a scenario, run the analyses that apply, check its [requirements] and write a "
                    "self-contained DIR/index.html with every CSV it was built from. Exit 0: all required checks "
                    "pass; 3: one fails; 2: bad input.",
        examples=("mmctl report fig-3.2-known-circle --out reports/circle",
                  "mmctl report table-3.1-ic5-pf2 --set requirements.max_abs_u=50 --out reports/ic5",
                  "mmctl report orbit-circle-l0.7 --orbit on --orbit-timeout 300 --out reports/orbit -q"),
    )
    p.add_argument("scenario", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a field with a TOML value, e.g. requirements.max_abs_u=50")
    add_out_options(p)
    p.add_argument("--orbit", choices=("auto", "on", "off"), default="auto",
                   help="periodic-orbit / Floquet analysis: auto (velocity-tracking PF1/PF2, or when "
                        "[requirements] orbit_stable asks), on, off")
    p.add_argument("--orbit-timeout", dest="orbit_timeout", default="120", metavar="S",
                   help="wall-clock limit of the orbit analysis in seconds (default 120)")
    p.add_argument("--robustness", choices=("auto", "on", "off"), default="auto",
                   help="Robustness section: the orbit's input gain margin (all channels) by continuation, verified by "
                        "simulation, the input delay margins (Padé-augmented Floquet, delay-differential verification), and "
                        "the initial-offset margins under actuator limits; MINUTES. auto (default): the margins when "
                        "[requirements] min_gain_margin or min_delay_margin asks, the offsets when "
                        "min_offset_distance/min_offset_heading ask (or with the gain margin on a limited scenario); on; off")
    p.add_argument("--robustness-mismatch", dest="robustness_mismatch", default="", metavar="NAMES",
                   help="plant parameters (mb,m1,m2,Iz,l1,l2) whose mismatch margin the Robustness section adds "
                        "(controller's model fixed; 0.5-3 min each)")
    p.add_argument("--robustness-timeout", dest="robustness_timeout", default="1800", metavar="S",
                   help="wall-clock limit of the Robustness section in seconds (default 1800)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``mmctl report``; returns 0 (all pass) or 3 (a requirement fails)."""
    from mmctl.sweep.spec import is_sweep

    if is_sweep(args.scenario):  # a sweep's review page: the verdict of its [requirements] over every member
        from mmctl.cli.sweep import run_report

        return run_report(args)
    from mmctl.columns import write_columns
    from mmctl.report.html import write_report
    from mmctl.report.review import ReviewOptions, review
    from mmctl.scenario import load_scenario

    orbit_timeout = parse_float(args.orbit_timeout, "--orbit-timeout")
    if not 0 < orbit_timeout <= MAX_ORBIT_TIMEOUT:
        raise MmctlInputError("--orbit-timeout", f"must be > 0 and <= {MAX_ORBIT_TIMEOUT:g} s, got {orbit_timeout:g}")
    robustness_timeout = parse_float(args.robustness_timeout, "--robustness-timeout")
    if not 0 < robustness_timeout <= MAX_ROBUSTNESS_TIMEOUT:
        raise MmctlInputError("--robustness-timeout",
                              f"must be > 0 and <= {MAX_ROBUSTNESS_TIMEOUT:g} s, got {robustness_timeout:g}")
    mismatch = tuple(x.strip() for x in str(args.robustness_mismatch).split(",") if x.strip())
    options = ReviewOptions(orbit=args.orbit, orbit_timeout=orbit_timeout, robustness=args.robustness,
                            robustness_mismatch=mismatch, robustness_timeout=robustness_timeout)
    console = Console(args)
    scenario = load_scenario(args.scenario, args.set or ())
    echo = None if console.quiet else console.status
    console.status(f"report     {scenario.name}")
    parts = ["mmctl", "report", args.scenario]
    for item in args.set or ():
        parts += ["--set", item]
    parts += ["--out", str(args.out), "--orbit", args.orbit, "--orbit-timeout", f"{orbit_timeout:g}"]
    if args.robustness != "auto" or mismatch:
        parts += ["--robustness", args.robustness] + (["--robustness-mismatch", ",".join(mismatch)] if mismatch else [])
    command = " ".join(shlex.quote(p) for p in parts)
    with output_folder(args) as folder, console.task("report") as bar:
        if echo is not None and console.show_progress:
            def echo(line):
                bar.write(line, file=sys.stderr)
        rv = review(scenario, options=options, echo=echo, command=command)
        path = write_report(rv, folder)
        write_columns(folder)
        folder.write_provenance(scenario=scenario)
    req = rv.requirements
    for _, row in req.iterrows():
        if console.quiet and row["status"] != "fail":
            continue
        console.result(f"  {row['status'].upper():12s} {row['requirement']:28s} {row['threshold']:34s} measured {row['measured']}")
    if rv.failed:
        console.result(f"verdict    FAIL: {', '.join(rv.failed)}")
    else:
        console.result(f"verdict    PASS ({int(req['required'].sum())} required checks)")
    console.result(f"report     {path}")
    files = console.wrote_folder(folder)
    console.emit_json({"scenario": scenario.name, "passed": not rv.failed, "failed": list(rv.failed),
                       "requirements": req.to_dict(orient="records"), "out": str(folder.root), "files": files})
    return EXIT_FAILED_REQUIREMENT if rv.failed else 0
