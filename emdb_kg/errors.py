"""The exceptions a user of emdb-kg can meet.

Everything the toolkit raises on purpose derives from :class:`EmdbError`, so the
CLI can turn any of them into one clear line on stderr and exit code 2, and a
library user can catch them all in one ``except``.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "EmdbError",
    "EndpointError",
    "InputError",
    "QueryError",
    "StoreError",
]


class EmdbError(Exception):
    """Base class of every error emdb-kg raises deliberately."""


class InputError(EmdbError):
    """A file the user gave is missing, unreadable or malformed."""


class QueryError(EmdbError):
    """A SPARQL query is unknown, malformed, or got bad bindings."""


class StoreError(EmdbError):
    """The triple store cannot be opened, reached or written."""


class EndpointError(StoreError):
    """A SPARQL endpoint failed a request: unreachable, silent past the timeout, an error
    status, or an answer that is not SPARQL results (the message names the endpoint)."""


class ConfigError(EmdbError):
    """A configuration value has the wrong type, range or name."""
