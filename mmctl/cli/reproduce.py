"""``mmctl reproduce [--out DIR] [--jobs N]``: the thesis's figures and Table 3.1."""

from __future__ import annotations

from mmctl.cli._common import add_out_options, parse_int
from mmctl.errors import MmctlInputError

__all__ = ["register", "run", "MAX_JOBS"]

#: Most worker processes ``--jobs`` may ask for (there are 27 runs).
MAX_JOBS = 64


def register(subparsers) -> None:
    """Add the ``reproduce`` subcommand."""
    p = subparsers.add_parser("reproduce", help="reproduce the thesis's figures and Table 3.1")
    add_out_options(p, required=False, default="reports/thesis")
    p.add_argument("--jobs", default="2", help="parallel processes, >= 1 (default 2)")
    p.add_argument("--findings", nargs="?", const="reports", default=None, metavar="DIR",
                   help="instead: regenerate the published findings (small CSVs and README) in DIR (default: reports)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Reproduce every figure and the table into ``--out`` and print the summary."""
    from mmctl.report.reproduce import reproduce

    jobs = parse_int(args.jobs, "--jobs", ge=1)
    if jobs > MAX_JOBS:
        raise MmctlInputError("--jobs", f"must be <= {MAX_JOBS}, got {jobs}")
    if args.findings is not None:  # the published findings only (mmctl.report.findings)
        from mmctl.report.findings import write_findings

        print("wrote " + ", ".join(str(p) for p in write_findings(args.findings)))
        return 0
    summary = reproduce(args.out, jobs=jobs, echo=print, force=args.force, command=getattr(args, "command_line", None))
    print(summary)
    return 0
