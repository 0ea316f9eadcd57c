"""``mmctl reproduce [--out DIR] [--jobs N]``: the thesis's figures and Table 3.1."""

from __future__ import annotations

from pathlib import Path

from mmctl.cli._common import Console, add_subcommand

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``reproduce`` subcommand."""
    p = add_subcommand(
        subparsers, "reproduce", help="reproduce the thesis's figures and Table 3.1",
        description="Run every scenario behind the thesis's Figs. 3.2-3.8, Table 3.1 and Figs. 4.2-4.8, write a "
                    "design-review report per figure, the Table 3.1 comparison (ratios after one common scale "
                    "per controller, ERRATA 10) and DIR/index.html linking everything. The runs are "
                    "independent and run in --jobs processes; each result is printed as it completes.",
        examples=("mmctl reproduce", "mmctl reproduce --out reports/thesis --jobs 4", "mmctl reproduce -q --json"),
    )
    p.add_argument("--out", default="reports/thesis", metavar="DIR", help="output directory (default: reports/thesis)")
    p.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Reproduce every figure and the table into ``--out`` and print the summary."""
    from mmctl.report.reproduce import reproduce

    console = Console(args)
    out = Path(args.out)
    summary = reproduce(out, jobs=args.jobs, echo=console.result)
    console.result(summary)
    console.emit_json({"out": str(out), "summary": summary.splitlines()})
    return 0
