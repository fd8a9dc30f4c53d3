"""Ctrl-C held back while code that must not be unwound half-way runs.

scipy's ``cKDTree.query(..., workers=-1)`` runs its queries in Python threads and joins
them from the main thread. A ``KeyboardInterrupt`` raised during that join unwinds the
main thread, which frees the query's arrays while the worker threads still write into
them: the process dies of SIGSEGV instead of ending with "interrupted" (found from the
core dump of an interrupted ``strep compile``, the workers inside
``query_single_point``). Such calls run inside :func:`interrupts_deferred`.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Run the body with SIGINT recorded instead of handled; once it is done, the
    handler that was installed (e.g. Python's, raising ``KeyboardInterrupt``) gets it.

    A no-op outside the main thread (Python runs signal handlers there only) and where
    SIGINT is ignored or left to the operating system's default (no unwinding).
    """
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or not callable(previous):
        yield
        return
    received: list[FrameType | None] = []

    def record(_signum: int, frame: FrameType | None) -> None:
        received.append(frame)

    signal.signal(signal.SIGINT, record)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        previous(signal.SIGINT, received[0])
