"""The exceptions a user of emdb-kg can meet.

Everything the toolkit raises on purpose derives from :class:`EmdbError`, so the
CLI can turn any of them into one clear line on stderr and exit code 2, and a
library user can catch them all in one ``except``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "BusyError",
    "ConfigError",
    "EmdbError",
    "EndpointError",
    "InputError",
    "OutputError",
    "QueryError",
    "StoreError",
    "WorldError",
    "one_line",
]


class EmdbError(Exception):
    """Base class of every error emdb-kg raises deliberately."""


class InputError(EmdbError):
    """A file the user gave is missing, unreadable or malformed."""


class OutputError(EmdbError):
    """A file or folder cannot be written: a full disk, a read-only one, no permission."""


class QueryError(EmdbError):
    """A SPARQL query is unknown, malformed, or got bad bindings."""


class StoreError(EmdbError):
    """The triple store cannot be opened, reached or written."""


class EndpointError(StoreError):
    """A SPARQL endpoint failed a request: unreachable, silent past the timeout, an error
    status, or an answer that is not SPARQL results (the message names the endpoint)."""


class ConfigError(EmdbError):
    """A configuration value has the wrong type, range or name."""


class BusyError(EmdbError):
    """A run folder or a store's graph is held by another live run."""


class WorldError(EmdbError):
    """A world gave the loop what it must not (a value out of range, a wrong length) or raised.

    The message names the world, the trial and the iteration; what the world raised is
    the ``__cause__``, whose traceback the CLI writes to the run folder (then :attr:`log`).
    """

    log: Path | None = None
    """The file that holds the traceback of what the world raised, once written."""

    def __str__(self) -> str:
        text = super().__str__()
        return text if self.log is None else f"{text} (its traceback: {self.log})"


def one_line(exc: BaseException) -> str:
    """An exception that was not raised on purpose, in one line: its type and its
    message's first line."""
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__
