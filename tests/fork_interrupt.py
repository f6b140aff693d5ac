"""A Ctrl-C that lands inside os.fork's at-fork hooks, on demand: the window in which Python
drops a KeyboardInterrupt ("Exception ignored"), for tests of orientflow.lifetime.ctrl_c_held."""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Iterator

_ARMED: list[bool] = []


def _interrupt_once_after_fork() -> None:
    if _ARMED:
        _ARMED.clear()
        signal.raise_signal(signal.SIGINT)


# A fork hook cannot be removed: this one does nothing until a test arms it.
os.register_at_fork(after_in_parent=_interrupt_once_after_fork)


@contextlib.contextmanager
def interrupt_at_next_fork() -> Iterator[None]:
    """Raise SIGINT in the parent's at-fork hook of the next fork made in the body (with
    Python's default handler, which raises KeyboardInterrupt there)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    _ARMED.append(True)
    try:
        yield
    finally:
        _ARMED.clear()
        signal.signal(signal.SIGINT, previous)
