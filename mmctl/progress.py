"""Progress of long computations, reported to whoever listens (a CLI progress bar), or to no one.

Library code calls :func:`report` at natural steps (a simulated-time milestone, a window,
a stage of the orbit analysis); it costs one context-variable lookup when nobody listens.
A listener installs itself with :func:`listening`::

    with listening(lambda event: print(event.stage, event.done, event.total)):
        run_scenario(scenario)

Events carry a ``stage`` (what is being done, e.g. ``"simulate"``), ``done`` and ``total``
(in the stage's ``unit``; ``total`` may be ``None``).  Nothing here imports anything: the
module sits at the bottom of the layering (``tests/test_layering.py``).
"""

from __future__ import annotations

import contextvars
from contextlib import contextmanager
from dataclasses import dataclass

__all__ = ["ProgressEvent", "report", "listening", "active"]


@dataclass(frozen=True)
class ProgressEvent:
    """One step of a long computation.

    Attributes
    ----------
    stage : str
        What is being done (``"simulate"``, ``"floquet"``, ``"pe windows"``, ...).
    done : float
        How far it is, in ``unit``.
    total : float or None
        Where it ends (``None`` when unknown).
    unit : str
        ``"s"`` for simulated time, ``"step"``, ``"window"``, ...
    """

    stage: str
    done: float = 0.0
    total: float | None = None
    unit: str = ""


_listener: contextvars.ContextVar = contextvars.ContextVar("mmctl_progress_listener", default=None)


def active() -> bool:
    """True when someone listens (so a caller may skip building expensive progress data)."""
    return _listener.get() is not None


def report(stage: str, done: float = 0.0, total: float | None = None, unit: str = "") -> None:
    """Tell the listener (if any) how far ``stage`` is; never raises because of the listener's failure."""
    listener = _listener.get()
    if listener is None:
        return
    try:
        listener(ProgressEvent(stage, float(done), None if total is None else float(total), unit))
    except Exception:  # a progress bar must never break a computation
        pass


@contextmanager
def listening(callback):
    """Route :func:`report` events to ``callback(event)`` inside the ``with`` block."""
    token = _listener.set(callback)
    try:
        yield
    finally:
        _listener.reset(token)
