"""Ctrl-C while Numba compiles or loads a kernel: held back until it has finished, then raised.

A KeyboardInterrupt that arrives while Numba compiles is raised inside one of llvmlite's
destructors, where Python only prints "Exception ignored in ..." and goes on: the run
would then ignore the user's Ctrl-C entirely (a 5000-s run at rtol 1e-10 kept going for
minutes). :func:`deferred_interrupt` holds SIGINT back for the duration of a block and
raises KeyboardInterrupt at its end, where the engines' own handling (keep the rows
computed so far, status ``interrupted``) takes over.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def deferred_interrupt() -> Iterator[None]:
    """Run the block with SIGINT held back; raise KeyboardInterrupt after it if one arrived.

    Only in the main thread (signal handlers can be set nowhere else); elsewhere, and where
    SIGINT is not Python's default handler (a caller of labc's own), the block runs as is.
    """
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    arrived: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda number, frame: arrived.append(number))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if arrived:
        raise KeyboardInterrupt
