"""Command-line interface: a thin layer that parses, calls the library and writes files.

Bad input (a scenario field, an option) gives one line on stderr naming the field and
exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mmctl.errors import MmctlInputError
from mmctl.report.runfiles import write_run

__all__ = ["main", "build_parser"]


#: Modules that add subcommands (gains synthesis, orbit analysis, excitation, reports).
_PLUGINS = ("mmctl.cli_gains", "mmctl.cli_orbit", "mmctl.cli_pe", "mmctl.cli_report")


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def _cmd_scenarios(args) -> int:
    from mmctl.scenario import bundled_scenarios, load_scenario

    for name in bundled_scenarios():
        print(f"{name:40s} {load_scenario(name).description}")
    return 0


def _cmd_scenario(args) -> int:
    from mmctl.scenario import load_scenario, scenario_to_toml

    sys.stdout.write(scenario_to_toml(load_scenario(args.name, args.set or ())))
    return 0


def _summary(scenario, result) -> str:
    m = result.metrics
    lines = [
        f"scenario   {scenario.name}",
        f"status     {m['status']}" + (f" ({m['reason']})" if m["reason"] else ""),
        f"t_end      {m['t_end']:.6g} s   ({m['n_rhs']} vector-field evaluations, {result.wall_time:.2f} s)",
        f"e_pf       {m['e_pf']:.6g} m s   (Eq. (3.42))",
        f"final dist {m['final_dist']:.3e} m",
        f"max |u|    {m['max_abs_u']:.6g}",
        f"winding    {m['winding']:.4f} turns   laps of lambda* {m['laps']:.4f}",
        f"min |det|  {m['min_abs_det']:.6g}",
    ]
    return "\n".join(lines)


def _cmd_simulate(args) -> int:
    from mmctl.assemble import run_scenario
    from mmctl.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.set or ())
    loop, result = run_scenario(scenario)
    out = Path(args.out)
    write_run(out, scenario, loop, result)
    print(_summary(scenario, result))
    print(f"wrote      {out}/timeseries.csv, metrics.csv, trajectory.svg")
    return 0


def _cmd_reproduce(args) -> int:
    from mmctl.reproduce import reproduce

    if args.findings is not None:  # the published findings only (mmctl.report.findings)
        from mmctl.report.findings import write_findings

        print("wrote " + ", ".join(str(p) for p in write_findings(args.findings)))
        return 0
    out = Path(args.out)
    summary = reproduce(out, jobs=args.jobs, echo=print)
    print(summary)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``mmctl`` argument parser."""
    from mmctl import __version__

    parser = _Parser(prog="mmctl", description="Path-following control analysis for a SCARA mobile manipulator.")
    parser.add_argument("--version", action="version", version=f"mmctl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("scenarios", help="list the bundled scenarios")
    p.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser("scenario", help="print a scenario's full TOML (every field explicit)")
    p.add_argument("name", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field with a TOML value")
    p.set_defaults(func=_cmd_scenario)

    p = sub.add_parser("simulate", help="simulate a scenario and write timeseries.csv, metrics.csv, trajectory.svg")
    p.add_argument("scenario", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field with a TOML value, e.g. robot.l1=0.7")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("reproduce", help="reproduce the thesis's figures and Table 3.1")
    p.add_argument("--out", default="reports/thesis", help="output directory (default: reports/thesis)")
    p.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    p.add_argument("--findings", nargs="?", const="reports", default=None, metavar="DIR",
                   help="instead: regenerate the published findings (small CSVs and README) in DIR (default: reports)")
    p.set_defaults(func=_cmd_reproduce)

    # Subcommands living in their own modules: each has register(subparsers) and run(args).
    import importlib

    for module_name in _PLUGINS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:  # pragma: no cover - a plugin not written yet
            if exc.name != module_name:
                raise
            continue
        before = set(sub.choices)
        module.register(sub)
        for command in set(sub.choices) - before:
            if sub.choices[command].get_default("func") is None:
                sub.choices[command].set_defaults(func=module.run)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``mmctl`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except MmctlInputError as exc:
        print(f"mmctl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"mmctl {args.command}: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
