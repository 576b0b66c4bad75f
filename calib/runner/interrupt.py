"""Ctrl-C, SIGTERM and SIGHUP: the first one interrupts the study, which cancels and kills its
LIGGGHTS runs; finished runs are kept, so the same command resumes."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from ..runs.liggghts import defer

RESUME_HINT = "finished runs are kept; run the same command again to resume"
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Terminated(KeyboardInterrupt):
    """The study was interrupted by a signal (which one is in ``RECEIVED``)."""


#: the signals received since ``interruptible`` was entered, in order
RECEIVED: list[int] = []


def on_signal(signum, frame) -> None:
    """The first signal interrupts; later ones are only noted, so that they cannot cut the clean-up
    short (and no signal is set to be ignored: a LIGGGHTS launched meanwhile would inherit that)."""
    RECEIVED.append(signum)
    if len(RECEIVED) == 1:
        exc = Terminated(signum)
        if not defer(exc):  # in the middle of forking a LIGGGHTS: raised once the child is known
            raise exc


@contextmanager
def interruptible() -> Iterator[list[int]]:
    """Handle ``SIGNALS`` with ``on_signal`` (in the main thread; a signal ignored when
    calib starts, as under ``nohup``, stays ignored); yields ``RECEIVED``."""
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in SIGNALS:
            if signal.getsignal(sig) is not signal.SIG_IGN:
                previous[sig] = signal.signal(sig, on_signal)
    RECEIVED.clear()
    try:
        yield RECEIVED
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def interrupted(signum: int) -> tuple[str, int]:
    """The line to print and the exit code (128 + the signal) of an interrupted command."""
    name = signal.Signals(signum).name
    return (
        f"calib: interrupted ({name}); the running LIGGGHTS processes were stopped; {RESUME_HINT}",
        128 + int(signum),
    )
