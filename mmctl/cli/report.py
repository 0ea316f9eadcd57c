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

from mmctl.cli._common import add_out_options, output_folder, parse_float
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
    p = subparsers.add_parser(
        "report",
        help="design-review report of a scenario: index.html + CSVs; exit 3 when a requirement fails",
        description="Simulate a scenario, run the analyses that apply, check its [requirements] and write a "
                    "self-contained DIR/index.html with every CSV it was built from. Exit 0: all required checks "
                    "pass; 3: one fails; 2: bad input.",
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
                        "simulation; MINUTES. auto (default): only when [requirements] min_gain_margin asks; on; off")
    p.add_argument("--robustness-mismatch", dest="robustness_mismatch", default="", metavar="NAMES",
                   help="plant parameters (mb,m1,m2,Iz,l1,l2) whose mismatch margin the Robustness section adds "
                        "(controller's model fixed; 0.5-3 min each)")
    p.add_argument("--robustness-timeout", dest="robustness_timeout", default="1800", metavar="S",
                   help="wall-clock limit of the Robustness section in seconds (default 1800)")
    p.add_argument("--quiet", action="store_true", help="print only the verdict and where the report is")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``mmctl report``; returns 0 (all pass) or 3 (a requirement fails)."""
    from mmctl.sweep.spec import is_sweep

    if is_sweep(args.scenario):  # a sweep's review page: the verdict of its [requirements] over every member
        from mmctl.cli.sweep import run_report

        return run_report(args)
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
    scenario = load_scenario(args.scenario, args.set or ())
    echo = None if args.quiet else print
    if echo:
        echo(f"report     {scenario.name}")
    parts = ["mmctl", "report", args.scenario]
    for item in args.set or ():
        parts += ["--set", item]
    parts += ["--out", str(args.out), "--orbit", args.orbit, "--orbit-timeout", f"{orbit_timeout:g}"]
    if args.robustness != "auto" or mismatch:
        parts += ["--robustness", args.robustness] + (["--robustness-mismatch", ",".join(mismatch)] if mismatch else [])
    command = " ".join(shlex.quote(p) for p in parts)
    with output_folder(args) as folder:
        rv = review(scenario, options=options, echo=echo, command=command)
        path = write_report(rv, folder)
        folder.write_provenance(scenario=scenario)
    req = rv.requirements
    for _, row in req.iterrows():
        if args.quiet and row["status"] != "fail":
            continue
        print(f"  {row['status'].upper():12s} {row['requirement']:28s} {row['threshold']:34s} measured {row['measured']}")
    if rv.failed:
        print(f"verdict    FAIL: {', '.join(rv.failed)}")
    else:
        print(f"verdict    PASS ({int(req['required'].sum())} required checks)")
    print(f"wrote      {path} (and {len(rv.frames)} CSV files beside it)")
    return EXIT_FAILED_REQUIREMENT if rv.failed else 0
