"""``mmctl scenario NAME [--set KEY=VALUE]``: print a scenario's full TOML (every field explicit)."""

from __future__ import annotations

from mmctl.cli._common import Console, add_subcommand

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``scenario`` subcommand."""
    p = add_subcommand(
        subparsers, "scenario", help="print a scenario's full TOML (every field explicit)",
        description="Print a scenario as TOML with every field explicit (defaults filled in, every --set override "
                    "applied): a starting point for your own scenario file, and the exact input of a run. "
                    "With --json the same scenario as a JSON object.",
        examples=("mmctl scenario fig-3.2-known-circle", "mmctl scenario fig-3.2-known-circle --set robot.l1=0.7 > mine.toml",
                  "mmctl simulate mine.toml --out runs/mine"),
    )
    p.add_argument("name", help="bundled name or path to a TOML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field with a TOML value")
    p.set_defaults(func=run)


def run(args) -> int:
    """Write the scenario, overrides applied, as TOML on stdout."""
    import tomllib

    from mmctl.scenario import load_scenario, scenario_to_toml

    console = Console(args)
    text = scenario_to_toml(load_scenario(args.name, args.set or ()))
    if not console.json:
        import sys

        sys.stdout.write(text)
    console.emit_json(tomllib.loads(text))
    return 0
