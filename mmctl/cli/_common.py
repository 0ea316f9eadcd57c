"""What every subcommand shares: the argument parser, option parsing and the one-line error.

Bad input (a scenario field, an option) gives one line on stderr naming the field and
exit code 2, never a traceback: :func:`report_error` is that line.
"""

from __future__ import annotations

import argparse
import math
import sys
from contextlib import contextmanager

from mmctl.errors import MmctlInputError

__all__ = ["Parser", "EXIT_BAD_INPUT", "parse_float", "parse_floats", "parse_int", "report_error", "report_interrupt",
           "one_line", "add_out_options", "output_folder", "add_common_options", "Console", "add_subcommand"]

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
        p.add_argument("--out", required=True, metavar="DIR",
                       help="output directory (created if missing; files written atomically, manifest.json last)")
    else:
        p.add_argument("--out", default=default, metavar="DIR",
                       help=f"output directory (default: {default}; files written atomically, manifest.json last)")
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


# --------------------------------------------------------------------------- output
# Every subcommand shares one convention for what goes where:
#   stdout  results only (the summary, the "wrote" line; with --json one JSON object);
#   stderr  progress bars and status lines ("simulating ..."), errors, -v details.
# Progress bars and status lines are for a person watching: drawn only when stderr is a
# terminal (status lines also with -v), never with --quiet.  -v adds detail (solver
# warnings as raised, timings).  An error is always one line on stderr.

def add_common_options(parser) -> None:
    """Add ``-q/--quiet``, ``-v/--verbose`` and ``--json`` to a subcommand's parser."""
    group = parser.add_argument_group("output options")
    group.add_argument("-q", "--quiet", action="store_true",
                       help="no progress bars or status lines; print only the results")
    group.add_argument("-v", "--verbose", action="count", default=0,
                       help="more detail on stderr (solver warnings as raised, timings); repeatable")
    group.add_argument("--json", action="store_true",
                       help="print the command's summary as one JSON object on stdout (instead of text)")


class Console:
    """Where a subcommand's text goes: results on stdout, status and progress on stderr.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments; ``quiet``, ``verbose`` and ``json`` are read if present.
    """

    def __init__(self, args=None):
        self.quiet = bool(getattr(args, "quiet", False))
        self.verbose = int(getattr(args, "verbose", 0) or 0)
        self.json = bool(getattr(args, "json", False))

    def result(self, text: str = "") -> None:
        """A result line on stdout (suppressed with ``--json``: the JSON summary replaces it).

        While a progress bar is drawn the line goes through it (the bar is cleared, the line
        printed, the bar redrawn), so results and the bar never share a terminal line.
        """
        if self.json:
            return
        bar = getattr(self, "_bar", None)
        if bar is not None:
            bar.write(text, file=sys.stdout)
        else:
            print(text, file=sys.stdout, flush=True)

    def status(self, text: str) -> None:
        """A status line on stderr: when stderr is a terminal or with ``-v``; never with ``--quiet``."""
        if not self.quiet and (self.verbose or _isatty(sys.stderr)):
            print(text, file=sys.stderr, flush=True)

    def detail(self, text: str) -> None:
        """A line on stderr only with ``-v``."""
        if self.verbose and not self.quiet:
            print(text, file=sys.stderr, flush=True)

    @property
    def show_progress(self) -> bool:
        """True when progress bars are drawn: not ``--quiet`` and stderr is a terminal."""
        return not self.quiet and _isatty(sys.stderr)

    def progress(self, *, total=None, desc: str = "", unit: str = "it"):
        """A tqdm bar on stderr (a no-op object when :attr:`show_progress` is false).

        The returned object has ``update(n)``, ``set_postfix_str(s)``, ``write(s)``
        and ``close()`` and is a context manager.
        """
        if not self.show_progress:
            return _NoProgress()
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False, **_bar_width())

    @contextmanager
    def task(self, desc: str):
        """A progress bar on stderr for one long command, fed by :mod:`mmctl.progress` events.

        The bar names the current stage (``"orbit: floquet"``), its fraction and the elapsed
        time, refreshed twice a second even between events.  A no-op when
        :attr:`show_progress` is false (``--quiet``, or stderr not a terminal).
        """
        if not self.show_progress:
            yield _NoProgress()
            return
        import os
        import threading

        from tqdm import tqdm

        from mmctl import progress

        bar = tqdm(total=1000, desc=desc, file=sys.stderr, leave=False, **_bar_width(),
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {postfix} [{elapsed}]")
        lock = threading.Lock()
        owner = os.getpid()

        def listen(event):
            if os.getpid() != owner:
                # a forked worker (the report's bounded orbit step): its copy of the bar and of
                # the lock belong to the parent; never touch them (the lock may be held forever)
                return
            with lock:
                bar.set_description_str(f"{desc}: {event.stage}", refresh=False)
                unit = f" {event.unit}" if event.unit else ""
                if event.total:
                    bar.n = int(1000 * min(max(event.done / event.total, 0.0), 1.0))
                    bar.set_postfix_str(f"{event.done:.4g}/{event.total:.4g}{unit}", refresh=False)
                else:
                    bar.n = 0
                    bar.set_postfix_str(f"{event.done:.4g}{unit}" if event.done else "", refresh=False)

        stop = threading.Event()

        def tick():
            while not stop.wait(0.5):
                with lock:
                    bar.refresh()

        ticker = threading.Thread(target=tick, name="mmctl-progress", daemon=True)
        ticker.start()
        self._bar = bar
        try:
            with progress.listening(listen):
                yield bar
        finally:
            self._bar = None
            stop.set()
            ticker.join()
            bar.close()

    def wrote(self, out, files) -> None:
        """The ``wrote`` line: every file written, relative to the output directory ``out``."""
        self.result(f"wrote      {out}/" + ", ".join(str(f) for f in files))

    def wrote_folder(self, folder) -> list[str]:
        """The ``wrote`` line of a closed :class:`mmctl.outdir.OutputFolder`: every file, the manifest last.

        Returns the names listed.
        """
        from mmctl.outdir import MANIFEST

        files = [name for name in folder.files if name != MANIFEST] + [MANIFEST]
        self.wrote(folder.root, files)
        return files

    def emit_json(self, summary: dict) -> None:
        """Print ``summary`` as JSON on stdout when ``--json`` was given."""
        if self.json:
            import json

            print(json.dumps(_jsonable(summary), indent=2, allow_nan=False, sort_keys=False), file=sys.stdout, flush=True)


class _NoProgress:
    def update(self, n=1):
        pass

    def set_postfix_str(self, s="", refresh=True):
        pass

    def set_description_str(self, s="", refresh=True):
        pass

    def write(self, s, file=None):
        pass

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _bar_width() -> dict:
    """tqdm's size options: follow the terminal, or 100 x 24 when it reports no size (a bare pty,
    where tqdm would otherwise draw nothing)."""
    import os

    try:
        size = os.get_terminal_size(sys.stderr.fileno())
    except (OSError, ValueError, AttributeError):
        size = os.terminal_size((0, 0))
    return {"dynamic_ncols": True} if size.columns > 0 and size.lines > 0 else {"ncols": 100, "nrows": 24}


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _jsonable(value):
    """``value`` with numpy scalars/arrays, paths and non-finite floats made JSON-safe.

    Non-finite floats become ``None`` (JSON has no NaN); numpy arrays become lists.
    """
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):  # numpy scalar or array
        return _jsonable(value.tolist())
    if isinstance(value, complex):
        return {"real": _jsonable(value.real), "imag": _jsonable(value.imag)}
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    return str(value)


def add_subcommand(subparsers, name: str, *, help: str, description: str, examples: tuple[str, ...]):
    """Add subcommand ``name`` with its one-line ``help``, a ``description``, an epilog of
    ``examples`` and the shared output options (:func:`add_common_options`); returns the parser."""
    import textwrap

    text = "\n\n".join(textwrap.fill(par, 88) for par in description.split("\n\n"))
    parser = subparsers.add_parser(name, help=help, description=text, epilog=_examples(*examples),
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_options(parser)
    return parser


def _examples(*lines: str) -> str:
    """An ``epilog`` of examples for a subcommand's help (one command per line)."""
    return "examples:\n" + "\n".join(f"  {line}" for line in lines)
