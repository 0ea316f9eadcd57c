"""What every subcommand shares: the argument parser, option parsing and the one-line error.

Bad input (a scenario field, an option) gives one line on stderr naming the field and
exit code 2, never a traceback: :func:`report_error` is that line.
"""

from __future__ import annotations

import argparse
import math
import sys

from mmctl.errors import MmctlInputError

__all__ = ["Parser", "EXIT_BAD_INPUT", "parse_float", "parse_floats", "parse_int", "report_error", "report_interrupt",
           "one_line", "add_out_options", "output_folder"]

#: Exit code of every subcommand on bad input.
EXIT_BAD_INPUT = 2


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {one_line(message)}\n")


#: Largest magnitude of a number given as an option (as for a scenario's numbers).
MAX_MAGNITUDE = 1e6


def parse_float(text: str, field: str, *, gt: float | None = None, ge: float | None = None,
                lt: float | None = None, le: float | None = None, bound: float = MAX_MAGNITUDE) -> float:
    """One finite number from an option's text, ``|x| <= bound`` and within the given limits;
    :class:`MmctlInputError` naming ``field`` otherwise."""
    try:
        value = float(text)
    except (ValueError, TypeError):
        raise MmctlInputError(field, f"expected a number, got {one_line(repr(text))}") from None
    if not math.isfinite(value):
        raise MmctlInputError(field, f"must be finite, got {one_line(repr(text))}")
    if abs(value) > bound:
        raise MmctlInputError(field, f"magnitude must be <= {bound:g}, got {value:g}")
    if gt is not None and not value > gt:
        raise MmctlInputError(field, f"must be > {gt:g}, got {value:g}")
    if ge is not None and not value >= ge:
        raise MmctlInputError(field, f"must be >= {ge:g}, got {value:g}")
    if lt is not None and not value < lt:
        raise MmctlInputError(field, f"must be < {lt:g}, got {value:g}")
    if le is not None and not value <= le:
        raise MmctlInputError(field, f"must be <= {le:g}, got {value:g}")
    return value


def parse_floats(text: str, field: str) -> list[float]:
    """A comma-separated list of finite numbers (at least one)."""
    items = [t for t in text.replace(" ", "").split(",") if t]
    if not items:
        raise MmctlInputError(field, f"expected a comma-separated list of numbers, got {text!r}")
    return [parse_float(t, field) for t in items]


def one_line(text: str) -> str:
    """``text`` with newlines and other control characters escaped, so a message stays one line."""
    if not any(ord(c) < 32 or ord(c) == 127 for c in text):
        return text
    return "".join(c.encode("unicode_escape").decode("ascii") if (ord(c) < 32 or ord(c) == 127) else c for c in text)


def parse_int(text, field: str, *, ge: int | None = None, gt: int | None = None) -> int:
    """An integer option (``--jobs``), bounded below; :class:`MmctlInputError` naming ``field`` otherwise."""
    if isinstance(text, int) and not isinstance(text, bool):
        value = text
    else:
        s = str(text).strip()
        if not s or len(s) > 19 or not (s.lstrip("+-").isdigit()):
            raise MmctlInputError(field, f"expected an integer, got {one_line(repr(text))}")
        value = int(s)
    if ge is not None and value < ge:
        raise MmctlInputError(field, f"must be >= {ge}, got {value}")
    if gt is not None and value <= gt:
        raise MmctlInputError(field, f"must be > {gt}, got {value}")
    return value


def add_out_options(p, *, required: bool = True, default=None) -> None:
    """``--out DIR`` and ``--force`` (write into a non-empty folder that mmctl did not write)."""
    if required:
        p.add_argument("--out", required=True, help="output directory (written atomically; manifest.json last)")
    else:
        p.add_argument("--out", default=default, help=f"output directory (default: {default}; manifest.json last)")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty folder that holds no mmctl manifest (nothing of its own is removed)")


def output_folder(args, **kwargs):
    """The :class:`mmctl.outdir.OutputFolder` of ``args.out`` (with ``--force`` and the command line)."""
    from mmctl.outdir import OutputFolder

    return OutputFolder(args.out, force=getattr(args, "force", False),
                        command=getattr(args, "command_line", None), **kwargs)


def report_interrupt(command: str, exc: BaseException) -> int:
    """Print ``mmctl COMMAND: interrupted by SIGINT ...`` (one line); return 130 or 143."""
    from mmctl import interrupt

    name = "SIGTERM" if isinstance(exc, interrupt.Terminated) else "SIGINT"
    print(f"{command}: interrupted by {name}; an output folder keeps what was finished "
          "(manifest status 'interrupted'), or nothing", file=sys.stderr)
    return interrupt.exit_code(exc)


def report_error(command: str, exc: Exception) -> int:
    """Print ``mmctl COMMAND: error: ...`` (one line) for bad input or a file error; return 2.

    Parameters
    ----------
    command : str
        The subcommand's name, e.g. ``"simulate"``.
    exc : MmctlInputError or OSError
        The error; an :class:`MmctlInputError` prints ``field: message``, an ``OSError``
        ``filename: strerror``.
    """
    if isinstance(exc, MmctlInputError):
        print(one_line(f"mmctl {command}: error: {exc}"), file=sys.stderr)
    else:
        print(one_line(f"mmctl {command}: error: {exc.filename or ''}: {exc.strerror or exc}"), file=sys.stderr)
    return EXIT_BAD_INPUT
