"""What every subcommand shares: the argument parser, option parsing and the one-line error.

Bad input (a scenario field, an option) gives one line on stderr naming the field and
exit code 2, never a traceback: :func:`report_error` is that line.
"""

from __future__ import annotations

import argparse
import math
import sys

from mmctl.errors import MmctlInputError

__all__ = ["Parser", "EXIT_BAD_INPUT", "parse_float", "parse_floats", "report_error"]

#: Exit code of every subcommand on bad input.
EXIT_BAD_INPUT = 2


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def parse_float(text: str, field: str) -> float:
    """One finite number from an option's text; :class:`MmctlInputError` naming ``field`` otherwise."""
    try:
        value = float(text)
    except ValueError:
        raise MmctlInputError(field, f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise MmctlInputError(field, f"must be finite, got {text!r}")
    return value


def parse_floats(text: str, field: str) -> list[float]:
    """A comma-separated list of finite numbers (at least one)."""
    items = [t for t in text.replace(" ", "").split(",") if t]
    if not items:
        raise MmctlInputError(field, f"expected a comma-separated list of numbers, got {text!r}")
    return [parse_float(t, field) for t in items]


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
        print(f"mmctl {command}: error: {exc}", file=sys.stderr)
    else:
        print(f"mmctl {command}: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
    return EXIT_BAD_INPUT
