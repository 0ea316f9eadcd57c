"""``mmctl scenarios``: list the bundled scenarios with their descriptions."""

from __future__ import annotations

from mmctl.cli._common import Console, add_subcommand

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``scenarios`` subcommand."""
    p = add_subcommand(
        subparsers, "scenarios", help="list the bundled scenarios",
        description="List the scenarios bundled with mmctl (one per thesis figure or table, and a few more), "
                    "with their one-line descriptions. Any command that takes SCENARIO accepts these names "
                    "or the path of a TOML file.",
        examples=("mmctl scenarios", "mmctl scenarios --json", "mmctl scenario fig-3.2-known-circle > mine.toml"),
    )
    p.set_defaults(func=run)


def run(args) -> int:
    """Print one line per bundled scenario: name and description."""
    from mmctl.scenario import bundled_scenarios, load_scenario

    console = Console(args)
    rows = [{"name": name, "description": load_scenario(name).description} for name in bundled_scenarios()]
    for row in rows:
        console.result(f"{row['name']:40s} {row['description']}")
    console.emit_json({"scenarios": rows})
    return 0
