"""``mmctl scenario NAME [--set KEY=VALUE]``: print a scenario's full TOML (every field explicit)."""

from __future__ import annotations

import sys

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``scenario`` subcommand."""
    p = subparsers.add_parser("scenario", help="print a scenario's full TOML (every field explicit)")
    p.add_argument("name", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field with a TOML value")
    p.set_defaults(func=run)


def run(args) -> int:
    """Write the scenario, overrides applied, as TOML on stdout."""
    from mmctl.scenario import load_scenario, scenario_to_toml

    sys.stdout.write(scenario_to_toml(load_scenario(args.name, args.set or ())))
    return 0
