"""The HTTP side of the ``sparql`` backend: every request with a timeout, bounded retries,
and a failure told in one line that names the endpoint and what went wrong.

rdflib's ``SPARQLUpdateStore`` sends its requests with ``urllib`` and no timeout, so a
stalled server blocks forever; it also hides a refused connection behind "You did
something wrong formulating either the URI or your SPARQL query", and lets a broken
answer (HTML, the wrong JSON) escape as a parser's traceback. :class:`RemoteStore` keeps
rdflib's query rewriting and result parsing and sends the requests itself, through one
``urllib3`` connection pool (kept-alive connections, a ``Retry`` policy):

- a read (a query) is retried after a refused or reset connection, a timeout, or an
  answer of 429, 502, 503 or 504;
- a write (an update) is retried only when the server cannot have applied it: the
  connection was refused, or it answered 429 or 503. After a timeout or a reset the
  update may have been applied, and an update is not always safe to apply twice.

Retries wait 0, 2b, 4b, ... seconds (``b`` = :data:`BACKOFF`, at most
:data:`BACKOFF_MAX` each); a server's ``Retry-After`` is not followed, so the budget
stays bounded: at most ``(retries + 1)`` times the timeout plus the waits.
"""

from __future__ import annotations

import errno
from io import BytesIO
from typing import Any
from urllib.parse import urlencode

import urllib3
from rdflib.plugin import PluginException
from rdflib.plugins.stores.sparqlstore import SPARQLUpdateStore
from rdflib.query import Result
from urllib3.exceptions import (
    MaxRetryError,
    NewConnectionError,
    ProtocolError,
    ReadTimeoutError,
)
from urllib3.exceptions import TimeoutError as Urllib3Timeout

from emdb_kg.errors import EndpointError

__all__ = ["BACKOFF", "BACKOFF_MAX", "DEFAULT_RETRIES", "DEFAULT_TIMEOUT", "RemoteStore"]

DEFAULT_TIMEOUT = 30.0
"""Seconds a request may wait to connect, and then between two reads of the answer."""
DEFAULT_RETRIES = 3
"""How many times a failed request is tried again (see the module's rules)."""
BACKOFF = 0.25
"""The retries' backoff factor: they wait 0, 2x, 4x, ... this many seconds."""
BACKOFF_MAX = 4.0
"""The longest wait between two tries."""
_READ_AGAIN = frozenset({429, 502, 503, 504})
_WRITE_AGAIN = frozenset({429, 503})
_SHOWN = 200
"""Characters of a server's error text kept in the message."""


def _retry(retries: int, *, write: bool) -> urllib3.Retry:
    """The retry policy of a query (``write=False``) or an update."""
    return urllib3.Retry(
        total=None,
        connect=retries,
        read=0 if write else retries,
        status=retries,
        other=0,
        redirect=0,
        allowed_methods=None,  # what may be retried is decided here, not by the verb
        status_forcelist=_WRITE_AGAIN if write else _READ_AGAIN,
        backoff_factor=BACKOFF,
        backoff_max=BACKOFF_MAX,
        raise_on_status=False,  # the last answer is reported with its status
        respect_retry_after_header=False,
    )


def _cause(error: BaseException, timeout: float) -> str:
    """What went wrong with a request, in a few words: "connection refused", "timed out"."""
    if isinstance(error, MaxRetryError) and error.reason is not None:
        error = error.reason
    if isinstance(error, (ReadTimeoutError, Urllib3Timeout)) and not isinstance(
        error, NewConnectionError
    ):
        return f"no answer within {timeout:g} s"
    seen: BaseException | None = error
    while seen is not None:  # the operating system's reason ("connection refused")
        for found in (seen, *seen.args):
            if isinstance(found, OSError) and found.errno is not None:
                return (found.strerror or errno.errorcode.get(found.errno, str(found))).lower()
        seen = seen.__cause__ or seen.__context__
    if isinstance(error, ProtocolError):  # ("Connection aborted.", RemoteDisconnected(...))
        return f"the connection broke: {error.args[-1] if error.args else error}"
    return str(error) or type(error).__name__


class RemoteStore(SPARQLUpdateStore):
    """rdflib's ``SPARQLUpdateStore`` whose requests time out, retry, and fail in one line.

    Args:
        query_endpoint, update_endpoint: the URLs of the SPARQL query and update services.
        timeout: seconds a request may wait to connect, and then for each read of the answer.
        retries: how many times a failed request is tried again.
    """

    def __init__(
        self,
        query_endpoint: str,
        update_endpoint: str,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        retries: int = DEFAULT_RETRIES,
    ) -> None:
        super().__init__(
            query_endpoint=query_endpoint, update_endpoint=update_endpoint, autocommit=False
        )
        self.timeout, self.retries = timeout, retries
        self._pool = urllib3.PoolManager(
            num_pools=2, timeout=urllib3.Timeout(connect=timeout, read=timeout)
        )

    def _query(self, query: str, default_graph: str | None = None, **_: Any) -> Result:
        """Send a query (GET, as rdflib does) and parse its answer."""
        self._queries += 1
        params = {"query": query}
        if default_graph is not None:
            params["default-graph-uri"] = default_graph
        url = str(self.query_endpoint)
        answer = self._request(
            "GET",
            f"{url}?{urlencode(params)}",
            url,
            headers={"Accept": self.response_mime_types()},
            write=False,
        )
        kind = (answer.headers.get("Content-Type") or "").split(";")[0].strip()
        said = f"the SPARQL endpoint {url} answered HTTP {answer.status} with {kind or 'no type'}"
        try:
            return Result.parse(BytesIO(answer.data), content_type=kind)
        except PluginException as exc:  # no parser for that type: HTML, plain text...
            raise EndpointError(f"{said}, not SPARQL results") from exc
        except Exception as exc:  # a parser's KeyError, SAX error...
            detail = (str(exc).strip().splitlines() or [""])[0][:_SHOWN]
            raise EndpointError(
                f"{said} that does not parse as SPARQL results ({type(exc).__name__}: {detail})"
            ) from exc

    def _update(self, update: str) -> None:
        """Send an update (POST, as rdflib does)."""
        self._updates += 1
        url = str(self.update_endpoint)
        self._request(
            "POST",
            url,
            url,
            headers={
                "Accept": self.response_mime_types(),
                "Content-Type": "application/sparql-update; charset=UTF-8",
            },
            body=update.encode("utf-8"),
            write=True,
        )

    def _request(
        self,
        method: str,
        target: str,
        url: str,
        *,
        headers: dict[str, str],
        write: bool,
        body: bytes | None = None,
    ) -> urllib3.BaseHTTPResponse:
        """One request under the timeout and retry policy; a failure is one EndpointError."""
        try:
            answer = self._pool.request(
                method,
                target,
                body=body,
                headers=headers,
                retries=_retry(self.retries, write=write),
            )
        except urllib3.exceptions.HTTPError as exc:
            raise EndpointError(
                f"cannot reach the SPARQL endpoint {url}: {_cause(exc, self.timeout)}"
            ) from exc
        if answer.status >= 300:
            text = answer.data.decode("utf-8", "replace").strip()
            first = text.splitlines()[0][:_SHOWN] if text else ""
            raise EndpointError(
                f"the SPARQL endpoint {url} answered HTTP {answer.status}"
                f"{' ' + answer.reason if answer.reason else ''}{': ' + first if first else ''}"
            )
        return answer

    def close(self, commit_pending_transaction: bool = False) -> None:
        """Drop the pool's connections."""
        self._pool.clear()
