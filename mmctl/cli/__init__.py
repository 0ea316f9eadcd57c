"""Command-line interface: a thin layer that parses, calls the library and writes files.

One module per subcommand, each with ``register(subparsers)`` (which sets the
subcommand's ``func``)::

    gains          design / check the linear gains       (mmctl.cli.gains)
    orbit          periodic orbit and Floquet exponents  (mmctl.cli.orbit)
    continue       continuation of the orbit, boundaries (mmctl.cli.continue_)
    margins        nonlinear margins of the orbit        (mmctl.cli.margins)
    pe             persistence of excitation             (mmctl.cli.pe)
    report         design-review report (HTML + CSV)     (mmctl.cli.report)
    reproduce      the thesis's figures and Table 3.1    (mmctl.cli.reproduce)
    scenario       print a scenario's full TOML          (mmctl.cli.scenario)
    scenarios      list the bundled scenarios            (mmctl.cli.scenarios)
    simulate       simulate and write the run's files    (mmctl.cli.simulate)
    sweep          sweeps and Monte Carlo                (mmctl.cli.sweep)
    verify         check an output folder's manifest     (mmctl.cli.verify)
    zero-dynamics  Z, Z*, the internal return map        (mmctl.cli.zero_dynamics)

Building the parser imports nothing heavy: every subcommand module imports the library
(numpy, python-control, cvxpy, ...) inside its handler, so ``mmctl --version``,
``mmctl --help`` and ``mmctl scenarios`` stay fast (``tests/test_cli_fast.py``).

Output convention (:class:`mmctl.cli._common.Console`): results on stdout, status lines
and progress bars on stderr; ``--quiet``, ``-v`` and ``--json`` on every subcommand.
Bad input (a scenario field, an option) gives one line on stderr naming the field and
exit code 2, never a traceback (:mod:`mmctl.cli._common`).  SIGINT / SIGTERM stop with one
line and exit 130 / 143 (:mod:`mmctl.interrupt`); output folders are written through
:class:`mmctl.outdir.OutputFolder` (atomic files, ``manifest.json`` last).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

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

#: The subcommand modules; ``mmctl --help`` lists the commands sorted by name.
SUBCOMMAND_MODULES = ("continue_", "gains", "margins", "orbit", "pe", "report", "reproduce", "scenario", "scenarios",
                      "simulate", "sweep", "verify", "zero_dynamics")

_EPILOG = """examples:
  mmctl scenarios                                   list the bundled scenarios
  mmctl simulate fig-3.2-known-circle --out runs/circle
  mmctl orbit orbit-circle-l0.7 --out runs/orbit
  mmctl report table-3.1-ic5-pf2 --out reports/ic5
  mmctl reproduce --out reports/thesis
  mmctl sweep mass-mismatch-mc --out runs/mc --workers 2
  mmctl continue orbit-circle-l0.5 --param robot.l1,robot.l2 --from 0.5 --to 1.0 --out runs/cont
  mmctl verify runs/circle

'mmctl COMMAND --help' describes a command and its options."""


def build_parser() -> argparse.ArgumentParser:
    """The ``mmctl`` argument parser (cheap: imports no numerical library)."""
    from mmctl import __version__
    from mmctl.cli._common import Parser

    parser = Parser(prog="mmctl", description="Path-following control analysis for a SCARA mobile manipulator "
                                              "(a 2-link arm on a differential-drive base).",
                    epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"mmctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser, title="commands")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(f"mmctl.cli.{name}").register(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``mmctl`` console script.

    Bare ``mmctl`` prints the usage and the list of commands on stderr and returns 2.
    """
    import shlex

    from mmctl import interrupt

    interrupt.install()
    command = "mmctl"
    try:
        from mmctl.cli._common import EXIT_BAD_INPUT, report_error, report_interrupt

        argv = list(sys.argv[1:] if argv is None else argv)
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return EXIT_BAD_INPUT
        command = f"mmctl {args.command}"
        args.command_line = " ".join(shlex.quote(a) for a in ["mmctl", *argv])
        from threadpoolctl import threadpool_limits

        try:
            with threadpool_limits(limits=BLAS_THREADS):
                return int(args.func(args) or 0)
        except BrokenPipeError:  # e.g. `mmctl scenarios | head`: the reader left; not an error of ours
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        except (MmctlInputError, OSError) as exc:
            return report_error(args.command, exc)
    except (KeyboardInterrupt, interrupt.Terminated) as exc:
        return report_interrupt(command, exc)
