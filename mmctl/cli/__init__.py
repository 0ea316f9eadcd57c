"""Command-line interface: a thin layer that parses, calls the library and writes files.

One module per subcommand, each with ``register(subparsers)`` (which sets the
subcommand's ``func``)::

    scenarios      list the bundled scenarios            (mmctl.cli.scenarios)
    scenario       print a scenario's full TOML          (mmctl.cli.scenario)
    simulate       simulate and write the run's files    (mmctl.cli.simulate)
    reproduce      the thesis's figures and Table 3.1    (mmctl.cli.reproduce)
    gains          design / check the linear gains       (mmctl.cli.gains)
    orbit          periodic orbit and Floquet exponents  (mmctl.cli.orbit)
    continue       continuation of the orbit, boundaries (mmctl.cli.continue_)
    margins        nonlinear margins of the orbit        (mmctl.cli.margins)
    zero-dynamics  Z, Z*, the internal return map        (mmctl.cli.zero_dynamics)
    pe             persistence of excitation             (mmctl.cli.pe)
    report         design-review report (HTML + CSV)     (mmctl.cli.report)
    verify         check an output folder's manifest     (mmctl.cli.verify)
    sweep          sweeps and Monte Carlo                (mmctl.cli.sweep)

Bad input (a scenario field, an option) gives one line on stderr naming the field and
exit code 2, never a traceback (:mod:`mmctl.cli._common`).  SIGINT / SIGTERM stop with one
line and exit 130 / 143 (:mod:`mmctl.interrupt`); output folders are written through
:class:`mmctl.outdir.OutputFolder` (atomic files, ``manifest.json`` last).
"""

from __future__ import annotations

import argparse
import importlib
import os

# Small-matrix linear algebra (4x4 solves, the batched 9x9 expm of the Floquet factors) is fastest
# on ONE BLAS thread: multithreaded OpenBLAS on the shared 2-core machine made that expm 60-90x
# slower and `mmctl orbit` erratic (issue 10).  Set before numpy loads (the console script imports
# this module first); threadpoolctl in main() covers a numpy loaded earlier.  MMCTL_BLAS_THREADS
# overrides the limit; an explicit OPENBLAS/OMP/MKL_NUM_THREADS is kept.
BLAS_THREADS = max(1, int(os.environ.get("MMCTL_BLAS_THREADS", "1") or 1))
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, str(BLAS_THREADS))

from mmctl.errors import MmctlInputError  # noqa: E402

__all__ = ["main", "build_parser"]

#: The subcommand modules, in the order ``mmctl --help`` lists them.
SUBCOMMAND_MODULES = ("scenarios", "scenario", "simulate", "reproduce", "gains", "orbit", "continue_", "margins", "zero_dynamics",
                      "pe", "report", "sweep", "verify")


def build_parser() -> argparse.ArgumentParser:
    """The ``mmctl`` argument parser."""
    from mmctl import __version__
    from mmctl.cli._common import Parser

    parser = Parser(prog="mmctl", description="Path-following control analysis for a SCARA mobile manipulator.")
    parser.add_argument("--version", action="version", version=f"mmctl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(f"mmctl.cli.{name}").register(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``mmctl`` console script."""
    import shlex
    import sys

    from mmctl import interrupt

    interrupt.install()
    command = "mmctl"
    try:
        from threadpoolctl import threadpool_limits

        from mmctl.cli._common import report_error, report_interrupt

        argv = list(sys.argv[1:] if argv is None else argv)
        parser = build_parser()
        args = parser.parse_args(argv)
        command = f"mmctl {args.command}"
        args.command_line = " ".join(shlex.quote(a) for a in ["mmctl", *argv])
        try:
            with threadpool_limits(limits=BLAS_THREADS):
                return int(args.func(args) or 0)
        except (MmctlInputError, OSError) as exc:
            return report_error(args.command, exc)
    except (KeyboardInterrupt, interrupt.Terminated) as exc:
        return report_interrupt(command, exc)
