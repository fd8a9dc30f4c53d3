"""Ctrl-C held back while code that must not be unwound half-way runs, and never lost.

scipy's ``cKDTree.query(..., workers=-1)`` runs its queries in Python threads and joins
them from the main thread. A ``KeyboardInterrupt`` raised during that join unwinds the
main thread, which frees the query's arrays while the worker threads still write into
them: the process dies of SIGSEGV instead of ending with "interrupted" (found from the
core dump of an interrupted ``strep compile``, the workers inside
``query_single_point``). Such calls run inside :func:`interrupts_deferred`.

A ``KeyboardInterrupt`` can also be swallowed: raised inside a finaliser or a callback
where Python only prints "Exception ignored in ...", it lets the command run on (seen:
pydantic building a validator when the Ctrl-C came, and the compile then published its
plan). The CLI's handler (:func:`note_interrupts`) therefore also records the interrupt,
and :func:`raise_if_interrupted` raises it again where a command can stop cleanly (each
compile stage's start, before an output is published).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any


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


_INTERRUPTED = [False]


def _note_and_raise(_signum: int, _frame: FrameType | None) -> None:
    _INTERRUPTED[0] = True
    raise KeyboardInterrupt


def note_interrupts() -> Callable[[int, FrameType | None], Any] | int | None:
    """Make SIGINT raise ``KeyboardInterrupt`` as Python's handler does and also record
    it (:func:`raise_if_interrupted`); only where Python's own handler is installed and in
    the main thread (an ignored SIGINT, e.g. of a background job, stays ignored).
    Returns the handler it replaced."""
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is threading.main_thread() and (
        previous is signal.default_int_handler
    ):
        _INTERRUPTED[0] = False
        signal.signal(signal.SIGINT, _note_and_raise)
    return previous


def raise_if_interrupted() -> None:
    """``KeyboardInterrupt`` if a SIGINT was recorded: one that was raised where Python
    ignored it is raised again here."""
    if _INTERRUPTED[0]:
        raise KeyboardInterrupt


def restore_interrupts(previous: Callable[[int, FrameType | None], Any] | int | None) -> None:
    """Undo :func:`note_interrupts` (``previous``: what it returned), so a command run
    in-process leaves the caller's SIGINT handler as it was."""
    if (
        threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGINT) is _note_and_raise
        and previous is not None
    ):
        signal.signal(signal.SIGINT, previous)
