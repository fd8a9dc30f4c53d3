"""Ctrl-C during threaded library calls: held back until they finish, then delivered."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator

import numpy as np
import pytest
from scipy.spatial import cKDTree

from strep import interrupts
from strep.interrupts import interrupts_deferred, note_interrupts, raise_if_interrupted


@pytest.fixture(autouse=True)
def _python_sigint_handler() -> Iterator[None]:
    """Each test starts with Python's own SIGINT handler and leaves the one it found."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)
    interrupts._INTERRUPTED[0] = False


def test_an_interrupt_inside_is_raised_once_the_body_finished() -> None:
    done = []
    with pytest.raises(KeyboardInterrupt), interrupts_deferred():
        signal.raise_signal(signal.SIGINT)
        done.append("after the signal")
    assert done == ["after the signal"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_without_an_interrupt_the_body_runs_and_the_handler_is_restored() -> None:
    with interrupts_deferred():
        x = 1
    assert x == 1
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_an_error_of_the_body_propagates_and_the_handler_is_restored() -> None:
    with pytest.raises(ValueError, match="body"), interrupts_deferred():
        raise ValueError("body")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_threaded_kd_tree_query_interrupted_many_times_ends_by_keyboardinterrupt() -> None:
    """SIGINTs fired at a process looping over threaded queries: it ends by
    KeyboardInterrupt (exit 130), never by a signal (the unprotected query segfaulted)."""
    pts = np.random.default_rng(0).random((20000, 3))
    assert cKDTree(pts).query(pts[:5], k=3, workers=-1)[1].shape == (5, 3)
    code = textwrap.dedent(
        """
        import sys, numpy as np
        from scipy.spatial import cKDTree
        from strep.interrupts import interrupts_deferred
        pts = np.random.default_rng(0).random((20000, 3))
        tree = cKDTree(pts)
        print("ready", flush=True)
        try:
            while True:
                with interrupts_deferred():
                    tree.query(pts, k=17, workers=-1)
        except KeyboardInterrupt:
            sys.exit(130)
        """
    )
    for delay in (0.05, 0.2, 0.35):
        proc = subprocess.Popen(
            [sys.executable, "-c", code],
            stdout=subprocess.PIPE,
            env=dict(os.environ),
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        assert proc.stdout is not None and proc.stdout.readline() == b"ready\n"
        import time

        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 130


class _RaisesSigintWhenCollected:
    def __del__(self) -> None:
        signal.raise_signal(signal.SIGINT)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_an_interrupt_python_swallowed_is_raised_again_at_the_next_check() -> None:
    """A KeyboardInterrupt raised in a finaliser is only printed ("Exception ignored");
    the noted interrupt is raised again by raise_if_interrupted."""
    previous = note_interrupts()
    try:
        assert previous is signal.default_int_handler
        raise_if_interrupted()  # nothing noted yet
        obj = _RaisesSigintWhenCollected()
        del obj  # the handler raises inside __del__: swallowed
        with pytest.raises(KeyboardInterrupt):
            raise_if_interrupted()
    finally:
        interrupts.restore_interrupts(previous)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_an_ignored_sigint_stays_ignored() -> None:
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        note_interrupts()
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
