"""``mmctl reproduce [--out DIR] [--jobs N]``: the thesis's figures and Table 3.1."""

from __future__ import annotations

from pathlib import Path

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``reproduce`` subcommand."""
    p = subparsers.add_parser("reproduce", help="reproduce the thesis's figures and Table 3.1")
    p.add_argument("--out", default="reports/thesis", help="output directory (default: reports/thesis)")
    p.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Reproduce every figure and the table into ``--out`` and print the summary."""
    from mmctl.report.reproduce import reproduce

    out = Path(args.out)
    summary = reproduce(out, jobs=args.jobs, echo=print)
    print(summary)
    return 0
