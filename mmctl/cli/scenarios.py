"""``mmctl scenarios``: list the bundled scenarios with their descriptions."""

from __future__ import annotations

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``scenarios`` subcommand."""
    p = subparsers.add_parser("scenarios", help="list the bundled scenarios")
    p.set_defaults(func=run)


def run(args) -> int:
    """Print one line per bundled scenario: name and description."""
    from mmctl.scenario import bundled_scenarios, load_scenario

    for name in bundled_scenarios():
        print(f"{name:40s} {load_scenario(name).description}")
    return 0
