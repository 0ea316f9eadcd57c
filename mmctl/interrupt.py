"""SIGINT / SIGTERM: stop cleanly, keep what was computed, one line, exit 130 / 143.

:func:`install` (called by the CLI's ``main``) makes SIGTERM raise :class:`Terminated`
the way SIGINT raises ``KeyboardInterrupt``, so ``with`` blocks (an
:class:`mmctl.outdir.OutputFolder`) finish their manifest on either signal.

Long loops that can stop *between* steps with their data (the simulator) run inside
:func:`polling`: there the first signal only sets a flag, :func:`requested` returns the
signal's name, and the loop stops with that reason and returns what it has; a second
signal raises at once.  :func:`shielded` defers signals while a manifest is finished.

Exit codes: :data:`EXIT_SIGINT` (130) and :data:`EXIT_SIGTERM` (143), i.e. 128 + signal.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["Terminated", "install", "polling", "requested", "shielded", "exit_code", "signal_name",
           "EXIT_SIGINT", "EXIT_SIGTERM"]

EXIT_SIGINT = 128 + signal.SIGINT
EXIT_SIGTERM = 128 + signal.SIGTERM


class Terminated(BaseException):
    """Raised in the main thread on SIGTERM (like ``KeyboardInterrupt`` on SIGINT)."""

    def __init__(self, signum: int = signal.SIGTERM):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


_state = {"polling": 0, "shielded": 0, "requested": None, "deferred": None}


def signal_name(signum: int) -> str:
    return signal.Signals(signum).name


def _raise_for(signum: int):
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


def _handler(signum, frame):
    if _state["shielded"]:
        _state["deferred"] = signum
        return
    if _state["polling"] and _state["requested"] is None:
        _state["requested"] = signum
        return
    _raise_for(signum)


def install() -> None:
    """Route SIGINT and SIGTERM through this module (main thread only; a no-op elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        return
    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)


def requested() -> str | None:
    """The name of the signal received inside :func:`polling` (``"SIGINT"``, ``"SIGTERM"``), or ``None``."""
    signum = _state["requested"]
    return None if signum is None else signal_name(signum)


@contextmanager
def polling():
    """Inside: the first SIGINT/SIGTERM sets :func:`requested` instead of raising.

    On leaving the block a pending request is raised (``KeyboardInterrupt`` or
    :class:`Terminated`) unless :func:`consume` took it; so code that polls returns its
    partial result *and* the command still ends as interrupted.
    """
    _state["polling"] += 1
    try:
        yield
    finally:
        _state["polling"] -= 1


def pending_signal() -> int | None:
    """The signal number received while polling, not yet raised."""
    return _state["requested"]


def raise_pending() -> None:
    """Raise the signal received while polling (call after saving the partial result)."""
    signum = _state["requested"]
    if signum is not None and not _state["polling"]:
        _state["requested"] = None
        _raise_for(signum)


@contextmanager
def shielded():
    """Defer SIGINT/SIGTERM for a short critical section (e.g. writing a manifest); re-raise after."""
    _state["shielded"] += 1
    try:
        yield
    finally:
        _state["shielded"] -= 1
        signum = _state["deferred"]
        if not _state["shielded"] and signum is not None:
            _state["deferred"] = None
            _raise_for(signum)


def exit_code(exc: BaseException) -> int:
    """130 for ``KeyboardInterrupt``, 128 + signum for :class:`Terminated`."""
    if isinstance(exc, Terminated):
        return 128 + exc.signum
    return EXIT_SIGINT
