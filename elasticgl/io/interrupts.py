"""Stopping cleanly: SIGINT, SIGTERM and SIGHUP unwind a command like Ctrl-C does.

The command line installs :func:`stop_signals_unwind` around every command. A stop signal
then raises :class:`Interrupted` (a ``KeyboardInterrupt``) in the main thread, so every
``atomic_output`` and video writer removes its temporary file on the way out. Later
signals are ignored, so a second Ctrl-C cannot cut that cleanup short.

A temporary file is made and recorded inside :func:`deferred_stop`: a signal that arrives
in between is held until the section ends (a signal mask would not do: the GL driver's
threads may take the signal, and Python runs its handler in the main thread anyway).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

STOP_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name)
)

_state = {"depth": 0, "pending": 0}


class Interrupted(KeyboardInterrupt):
    """A stop signal arrived; ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _on_stop_signal(signum: int, frame: object) -> None:
    for stop in STOP_SIGNALS:  # the process is on its way out: let the cleanup finish
        signal.signal(stop, signal.SIG_IGN)
    if _state["depth"]:
        _state["pending"] = signum
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def deferred_stop() -> Iterator[None]:
    """Hold a stop signal until the end of the block (where it is raised)."""
    _state["depth"] += 1
    try:
        yield
    finally:
        _state["depth"] -= 1
        signum = _state["pending"]
        if signum and not _state["depth"]:
            _state["pending"] = 0
            raise Interrupted(signum)


@contextlib.contextmanager
def stop_signals_unwind() -> Iterator[None]:
    """Within the block, SIGTERM and SIGHUP stop the main thread as SIGINT does."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {stop: signal.getsignal(stop) for stop in STOP_SIGNALS}
    for stop in STOP_SIGNALS:
        signal.signal(stop, _on_stop_signal)
    yield  # on Interrupted the signals stay ignored: the process is on its way out
    for stop, handler in previous.items():
        signal.signal(stop, handler)
