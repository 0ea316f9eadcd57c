"""``mmctl sweep``: a sweep or Monte Carlo study of a scenario (issue 11).

::

    mmctl sweep SPEC --out DIR [--executor local|dask] [--workers N] [--scheduler ADDR] [--resume] [--quiet]

SPEC is a sweep file or a bundled sweep's name (``mmctl/sweeps/``).  Writes ``DIR/members.parquet``,
``DIR/members.csv`` (one row per member), ``DIR/summary.csv`` and the charts (SVG and PNG); the
finished chunks are kept in ``DIR/chunks`` so that ``--resume`` continues an interrupted sweep.
The progress bar goes to stderr (``--quiet``: none); stdout has the final summary only.
``DIR/index.html`` is the design-review page (the verdict of the sweep's ``[requirements]`` over
every member, the summary, the charts).  Exit code 0; 3 when the ``[requirements]`` verdict fails
(a CI gate, as ``mmctl report``); 2 on a bad sweep file or option (one line naming the field);
130 when interrupted.
"""

from __future__ import annotations

import sys

from mmctl.cli._common import Console, add_subcommand
from mmctl.errors import MmctlInputError

__all__ = ["register", "run", "run_report"]


def register(subparsers) -> None:
    """Add the ``sweep`` subcommand."""
    p = add_subcommand(
        subparsers,
        "sweep",
        help="sweep or Monte Carlo over scenario fields: members.parquet/csv, summary.csv, charts",
        description=(
            "Run every member of a sweep file (base scenario + [set] + the members' values on [[axis]]: grid, "
            "random or Latin hypercube) in chunks on this machine's processes or a Dask cluster, keep each finished "
            "chunk (resumable), and write one row per member, a summary per metric and charts."
        ),
        examples=("mmctl sweep mass-mismatch-mc --out runs/mc --workers 2",
                  "mmctl sweep my-sweep.toml --out runs/sweep --executor dask --scheduler tcp://10.0.0.5:8786",
                  "mmctl sweep mass-mismatch-mc --out runs/mc --resume",
                  "mmctl report mass-mismatch-mc --out runs/mc-review"),
    )
    p.add_argument("spec", help="sweep file (TOML) or bundled sweep name")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--executor", default="local", help="local (processes on this machine, default) or dask")
    p.add_argument("--workers", default=None, help="worker processes (local: default the CPUs; dask LocalCluster: default 2)")
    p.add_argument("--scheduler", default=None, metavar="ADDR", help="Dask scheduler address (default: a LocalCluster)")
    p.add_argument("--resume", action="store_true", help="keep the finished chunks in --out and compute the rest")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run the sweep; print the final summary."""
    from mmctl.outdir import check_out_path
    from mmctl.sweep import run_sweep, summary_text

    check_out_path(args.out, inside=True)  # not empty, not a symlink, no symlink inside (issue 13)
    console = Console(args)
    workers = None
    if args.workers is not None:
        try:
            workers = int(args.workers)
        except ValueError:
            raise MmctlInputError("--workers", f"expected a positive integer, got {args.workers!r}") from None
        if workers < 1:
            raise MmctlInputError("--workers", f"must be a positive integer, got {args.workers!r}")
    try:
        frame = run_sweep(args.spec, out=args.out, executor=args.executor, workers=workers, scheduler=args.scheduler,
                          resume=args.resume, progress=console.show_progress)
    except KeyboardInterrupt:
        print(f"mmctl sweep: interrupted; the finished chunks are kept: continue with --resume --out {args.out}", file=sys.stderr)
        return 130
    text = summary_text(frame)
    console.result(text)
    console.wrote(args.out, frame.attrs["files"])
    console.emit_json({"spec": args.spec, "members": len(frame), "passed": frame.attrs.get("passed"),
                       "summary": text.splitlines(), "out": str(args.out), "files": list(frame.attrs["files"])})
    return 3 if frame.attrs.get("passed") is False else 0


def run_report(args) -> int:
    """``mmctl report SWEEP --out DIR``: the sweep with the local executor and its review page (``DIR/index.html``)."""
    import argparse

    if args.set:
        raise MmctlInputError("--set", "a sweep's overrides go in its [set] table")
    if args.orbit != "auto":
        raise MmctlInputError("--orbit", 'a sweep asks for the orbit analysis in its file: analyses = ["orbit"]')
    return run(argparse.Namespace(spec=args.scenario, out=args.out, executor="local", workers=None, scheduler=None,
                                  resume=False, quiet=args.quiet, verbose=getattr(args, "verbose", 0),
                                  json=getattr(args, "json", False)))
