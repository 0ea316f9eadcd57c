"""``mmctl reproduce [--out DIR] [--jobs N]``: the thesis's figures and Table 3.1."""

from __future__ import annotations

from pathlib import Path

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``reproduce`` subcommand."""
    p = subparsers.add_parser("reproduce", help="reproduce the thesis's figures and Table 3.1")
    p.add_argument("--out", default="reports/thesis", help="output directory (default: reports/thesis)")
    p.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    p.add_argument("--findings", nargs="?", const="reports", default=None, metavar="DIR",
                   help="instead: regenerate the published findings (small CSVs and README) in DIR (default: reports)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Reproduce every figure and the table into ``--out`` and print the summary."""
    from mmctl.report.reproduce import reproduce

    if args.findings is not None:  # the published findings only (mmctl.report.findings)
        from mmctl.report.findings import write_findings

        print("wrote " + ", ".join(str(p) for p in write_findings(args.findings)))
        return 0
    out = Path(args.out)
    summary = reproduce(out, jobs=args.jobs, echo=print)
    print(summary)
    return 0
