"""Clean interrupts: the first Ctrl-C asks the running job to stop at its next safe point.

A handler that only sets an event never raises inside numba or optuna, so the job
finishes its current trial, generation or range, saves what finished and returns a
partial result (``"complete": False``). A second Ctrl-C raises ``KeyboardInterrupt``
at once (finished work is still in the study storage or the checkpoint).
"""

from __future__ import annotations

import os
import signal
import threading
from contextlib import contextmanager

__all__ = ["Interrupted", "SigintCancel", "ignore_sigint", "sigint_ignored", "pid_alive"]


class Interrupted(Exception):
    """A job stopped early on request.

    ``str(exc)`` says what was saved (one line); ``result`` is the partial result.
    """

    def __init__(self, saved: str, result=None):
        super().__init__(saved)
        self.result = result


class SigintCancel:
    """Context manager: SIGINT sets the event it returns; a second SIGINT raises
    ``KeyboardInterrupt``. Outside the main thread it installs nothing (the event is
    still returned, for a caller that sets it itself)."""

    def __init__(self):
        self.event = threading.Event()
        self._old = None

    def _handler(self, signum, frame):
        if self.event.is_set():
            raise KeyboardInterrupt
        self.event.set()

    def __enter__(self) -> threading.Event:
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self.event

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


def ignore_sigint():
    """Ignore SIGINT in this process (worker initialiser: the parent decides)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def sigint_ignored():
    """Ignore SIGINT while starting worker processes, so they inherit the ignored
    disposition from their first instruction (a terminal Ctrl-C reaches the whole
    process group); the parent's handler is restored afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists on this host (zombies count as dead)."""
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError):
        return False
    try:
        with open(f"/proc/{int(pid)}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True
