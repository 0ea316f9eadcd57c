"""``mmctl reproduce [--out DIR] [--jobs N]``: the thesis's figures and Table 3.1."""

from __future__ import annotations

import sys

from mmctl.cli._common import Console, add_out_options, add_subcommand, parse_int
from mmctl.errors import MmctlInputError

__all__ = ["register", "run", "MAX_JOBS"]

#: Most worker processes ``--jobs`` may ask for (there are 27 runs).
MAX_JOBS = 64


def register(subparsers) -> None:
    """Add the ``reproduce`` subcommand."""
    p = add_subcommand(
        subparsers, "reproduce", help="reproduce the thesis's figures and Table 3.1",
        description="Run every scenario behind the thesis's Figs. 3.2-3.8, Table 3.1 and Figs. 4.2-4.8, write a "
                    "design-review report per figure, the Table 3.1 comparison (ratios after one common scale "
                    "per controller, ERRATA 10) and DIR/index.html linking everything. The runs are "
                    "independent and run in --jobs processes; each result is printed as it completes. "
                    "With --findings, regenerate only the published findings (small CSVs and their README).",
        examples=("mmctl reproduce", "mmctl reproduce --out reports/thesis --jobs 4", "mmctl reproduce -q --json",
                  "mmctl reproduce --findings reports"),
    )
    add_out_options(p, required=False, default="reports/thesis")
    p.add_argument("--jobs", default="2", help="parallel processes, >= 1 (default 2)")
    p.add_argument("--findings", nargs="?", const="reports", default=None, metavar="DIR",
                   help="instead: regenerate the published findings (small CSVs and README) in DIR (default: reports)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Reproduce every figure and the table into ``--out`` and print the summary."""
    from mmctl.report.reproduce import reproduce

    console = Console(args)
    if args.findings is not None:  # the published findings only (mmctl.report.findings)
        from mmctl.report.findings import write_findings

        with console.task("findings"):
            written = [str(p) for p in write_findings(args.findings)]
        console.result("wrote " + ", ".join(written))
        console.emit_json({"out": str(args.findings), "files": written})
        return 0
    jobs = parse_int(args.jobs, "--jobs", ge=1)
    if jobs > MAX_JOBS:
        raise MmctlInputError("--jobs", f"must be <= {MAX_JOBS}, got {jobs}")
    with console.progress(total=None, desc="reproduce", unit="run") as bar:
        def progress(done, total, name):
            bar.total = total
            bar.set_postfix_str(name, refresh=False)
            bar.update(1)

        def echo(line):
            if console.json:
                return
            if console.show_progress:
                bar.write(line, file=sys.stdout)
            else:
                console.result(line)

        summary = reproduce(args.out, jobs=jobs, echo=echo, force=args.force,
                            command=getattr(args, "command_line", None), progress=progress)
    console.result(summary)
    console.emit_json({"out": str(args.out), "summary": summary.splitlines()})
    return 0
