"""Work the command line can walk away from: on Ctrl-C, or past a time limit.

Oxigraph evaluates a query (and parses a file) in native code. A thread inside it
cannot be stopped, and while the main thread is inside it Python never runs its
SIGINT handler, so Ctrl-C does nothing until the query ends, which for a runaway
query is never. :func:`abandonable` does the work in a daemon thread while the
calling thread waits for it in slices of :data:`SLICE` seconds, so that it returns to
Python often: Ctrl-C then raises ``KeyboardInterrupt`` within a slice, and a time
limit is kept. (One wait without slices is not enough: the kernel may deliver the
signal to the busy thread, which leaves the waiting one asleep.) The abandoned thread goes
on until the process exits; that is why this is for the command line, whose
process ends right after, by :func:`leave`: at once, past the interpreter's teardown
(which a thread still busy in native code slows down), if work was abandoned.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable
from typing import NoReturn, TypeVar

from emdb_kg.errors import QueryError

__all__ = ["SLICE", "abandonable", "leave"]

SLICE = 0.1
"""Seconds between two looks for a signal while the work goes on."""

_LEFT: list[threading.Thread] = []
"""The workers walked away from, maybe still busy."""

T = TypeVar("T")


def abandonable(call: Callable[[], T], *, seconds: float | None = None, what: str = "it") -> T:
    """``call()``'s value (or its exception), computed in a daemon thread.

    Raises :class:`~emdb_kg.errors.QueryError` naming ``what`` if it takes more than
    ``seconds`` (``None``: no limit), and ``KeyboardInterrupt`` on Ctrl-C, both without
    waiting for the thread.
    """
    outcome: list[T] = []
    failure: list[BaseException] = []

    def work() -> None:
        try:
            outcome.append(call())
        except BaseException as exc:  # handed to the waiting thread, which raises it
            failure.append(exc)

    worker = threading.Thread(target=work, name="emdb-kg-work", daemon=True)
    _LEFT.append(worker)  # until it is done; before it starts, so that a Ctrl-C that lands
    worker.start()  # while it starts still leaves at once (see leave)
    deadline = None if seconds is None else time.monotonic() + seconds
    while worker.is_alive():
        left = SLICE if deadline is None else min(SLICE, deadline - time.monotonic())
        if left <= 0:
            raise QueryError(f"{what} did not finish within {seconds:g} s")
        worker.join(left)
    _LEFT.remove(worker)
    if failure:
        raise failure[0]
    return outcome[0]


def leave(code: int) -> NoReturn:
    """End the process with exit status ``code``: as usual, or, if an abandoned worker is
    still busy, at once, after flushing stdout and stderr (nothing else is left to do)."""
    if any(worker.is_alive() or not worker.ident for worker in _LEFT):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
