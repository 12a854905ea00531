"""The graph a memory lives in: opened by backend name, written in versioned changes.

Writes are queued and reach the store together: at once outside a batch, and
at the end of a :meth:`MemoryBase.batch` (or before the next read, or every
:data:`FLUSH_AT` triples) inside one. On an Oxigraph store they go in as loads
of N-Triples text by Oxigraph's own parser, past oxrdflib's term-by-term
conversion; on a SPARQL endpoint as updates.
"""

from __future__ import annotations

import http.client
import os
import re
import urllib.error
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any, Self

import pyoxigraph as ox
from oxrdflib import OxigraphStore
from rdflib import Graph, URIRef
from rdflib.plugins.sparql.sparql import Query
from rdflib.plugins.stores.sparqlstore import SPARQLStore
from rdflib.term import Node

from emdb_kg.errors import ConfigError, EndpointError, StoreError
from emdb_kg.memory.backends import StoreOptions, opener_of
from emdb_kg.memory.oxterms import graph_name, matching, to_ntriples, to_ox, to_quads
from emdb_kg.memory.remote import DEFAULT_RETRIES, DEFAULT_TIMEOUT
from emdb_kg.memory.terms import Pattern, Statement, Triple, as_term, normal
from emdb_kg.memory.vocab import EMDB_IRI, RDF_TYPE, memory_namespace

__all__ = ["MemoryBase", "check_run_id", "guard"]

_LOCAL = re.compile(r"^[A-Za-z0-9_.\-]+$")
RUN_ID = re.compile(r"^[A-Za-z0-9_.\-]+$")
FLUSH_AT = 1_000
"""Queued triples that make a batch go to the store early. A longer queue gains nothing:
Oxigraph loads 1,000 triples at a time about as fast as 20,000 (0.85 s against 0.78 s
for 340k), while the queue's tuples, alive until sent, are what Python's garbage
collector traverses (at 20,000, four full collections in a 10k-goal insert; at 1,000,
none)."""

STORE_ERRORS: tuple[type[BaseException], ...] = (
    urllib.error.URLError,
    ConnectionError,
    http.client.HTTPException,
    TimeoutError,
)
"""What a store that went away raises (a remote endpoint down, a refused connection)."""


def check_run_id(run_id: str) -> None:
    """Refuse a run id that cannot name a memory's namespace."""
    if not RUN_ID.match(run_id):
        raise ConfigError(f"run id {run_id!r} may only hold letters, digits, '_', '.', '-'")


class guard:  # noqa: N801 (used as a function: ``with guard(remote, what):``)
    """Turn a failing store (an endpoint gone, a refused request) into one StoreError."""

    __slots__ = ("remote", "what")

    def __init__(self, remote: bool, what: str) -> None:
        self.remote, self.what = remote, what

    def __enter__(self) -> None:
        return None

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, _: object
    ) -> None:
        if isinstance(exc, EndpointError):  # says why, not what it was doing: say that too
            raise StoreError(f"{self.what}: {exc}") from exc
        if exc is None or isinstance(exc, StoreError):
            return
        if isinstance(exc, STORE_ERRORS):
            raise StoreError(f"{self.what}: {exc}") from exc
        if isinstance(exc, ValueError) and self.remote:  # how rdflib's SPARQL connector
            raise StoreError(  # reports HTTP failures
                f"{self.what}: the SPARQL store refused the request ({exc})"
            ) from exc


class MemoryBase:
    """A memory's graph, its run id, its ``version`` and its ``structure_version`` (see
    :class:`LongTermMemory`)."""

    def __init__(
        self,
        backend: str = "oxigraph",
        *,
        path: str | os.PathLike[str] | None = None,
        endpoint: str | None = None,
        run_id: str = "run",
        graph: str | None = None,
        timeout: float = DEFAULT_TIMEOUT,
        retries: int = DEFAULT_RETRIES,
    ) -> None:
        self._setup(
            backend,
            run_id,
            path=path,
            endpoint=endpoint,
            graph=graph,
            timeout=timeout,
            retries=retries,
        )

    def _setup(
        self,
        backend: str,
        run_id: str,
        *,
        path: str | os.PathLike[str] | None = None,
        endpoint: str | None = None,
        preloaded: ox.Store | None = None,
        graph: str | None = None,
        timeout: float = DEFAULT_TIMEOUT,
        retries: int = DEFAULT_RETRIES,
    ) -> None:
        """Open the store of ``backend`` for the run ``run_id`` (see :class:`StoreOptions`),
        its graph named after ``graph`` (by default ``run_id``)."""
        opener = opener_of(backend)
        check_run_id(run_id)
        if graph is not None:
            check_run_id(graph)
        self.backend = backend
        self.run_id = run_id
        self.ns = memory_namespace(run_id)
        self._prefix = str(self.ns)
        self.version = 0
        self.structure_version = 0
        self._prepared: dict[str, Query] = {}  # parsed once for rdflib's own engine
        self._answer_terms: dict[Any, Node] = {}
        """The rdflib term of each pyoxigraph term that answers have held (see ``_select``)."""
        name = URIRef(str(self.ns if graph is None else memory_namespace(graph)))
        self._graph = opener(
            StoreOptions(
                name,
                path=path,
                endpoint=endpoint,
                preloaded=preloaded,
                timeout=timeout,
                retries=retries,
            )
        )
        self._graph.bind("emdb", EMDB_IRI)
        self._graph.bind("mem", str(self.ns))
        self._remote = isinstance(self._graph.store, SPARQLStore)
        """The store is a SPARQL endpoint: its failures are StoreErrors, reads go over HTTP."""
        self._ox: ox.Store | None = None
        """The pyoxigraph store under the graph, if it is on Oxigraph: its engine does the work."""
        if isinstance(self._graph.store, OxigraphStore):
            self._ox = self._graph.store._inner  # oxrdflib's handle on its pyoxigraph store
            self._ox_graph = graph_name(self._graph)
        self._queued: list[Statement | None] = []
        """Triples written but not yet in the store, in order (None: removed meanwhile)."""
        self._queued_by_subject: dict[Node, list[int]] = {}
        self._batches = 0

    @property
    def graph(self) -> Graph:
        """The rdflib graph of this memory, with every write so far in it."""
        self._flush()
        return self._graph

    @graph.setter
    def graph(self, value: Graph) -> None:
        # ``ltm.graph += other`` adds in place, then assigns the same graph back
        if value is not self._graph:
            raise AttributeError("a memory's graph cannot be replaced; use replace_with")

    def close(self) -> None:
        """Flush pending writes and release the store (needed for on-disk stores)."""
        self._flush()
        self._ox = None  # the last reference to an on-disk store: dropping it unlocks it
        self._graph.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __len__(self) -> int:
        with guard(self._remote, "cannot read the store"):
            return len(self.graph)

    @contextmanager
    def batch(self) -> Iterator[Self]:
        """Send the writes made inside to the store together, as one batch.

        ``with ltm.batch(): ...`` queues every write (``add_goal``,
        ``set_confidence``, ...) and sends the queue at the end: on Oxigraph as
        a bulk load, on a SPARQL endpoint as an update, of at most :data:`FLUSH_AT`
        triples each (a longer batch goes in parts). Reads inside the batch see its
        writes (a query sends the queue first), ``version`` counts each write as
        outside a batch, and batches nest (the outermost one sends). A batch is
        not a transaction: if its body raises, the writes made so far still
        reach the store.
        """
        self._batches += 1
        try:
            yield self
        finally:
            self._batches -= 1
            if self._batches == 0:
                self._flush()

    def exists(self, node: URIRef) -> bool:
        """Whether ``node`` is typed in this memory (it was added)."""
        return self._has(node, RDF_TYPE)

    def iri(self, kind: str, name: str) -> URIRef:
        """The IRI of the instance ``<kind>/<name>`` of this memory."""
        if not _LOCAL.match(name):
            raise ConfigError(f"node name {name!r} may only hold letters, digits, '_', '.', '-'")
        return URIRef(f"{self._prefix}{kind}/{name}")  # as ``self.ns[...]``, one call less

    # ------------------------------------------------------------ writing

    def _write(
        self,
        add: Iterable[Statement] = (),
        remove: Iterable[Pattern] = (),
        *,
        structural: bool = True,
    ) -> None:
        """Apply one change and bump ``version`` (and, unless it only annotates existing
        nodes, ``structure_version``)."""
        with guard(self._remote, "cannot write to the store"):
            for pattern in remove:
                self._remove(pattern)
            for triple in add:
                self._queued_by_subject.setdefault(triple[0], []).append(len(self._queued))
                self._queued.append(triple)
            if not self._batches or len(self._queued) >= FLUSH_AT:
                self._flush()
        self._changed(structural=structural)

    def _changed(self, *, structural: bool = True) -> None:
        """Count one write in ``version`` and, if it may change which nodes exist or how
        they link, in ``structure_version``."""
        self.version += 1
        if structural:
            self.structure_version += 1

    def _flush(self) -> None:
        """Send the queued triples to the store (one extend, or one update), and commit."""
        with guard(self._remote, "cannot write to the store"):
            if self._queued:
                triples = [t for t in self._queued if t is not None]
                self._queued, self._queued_by_subject = [], {}
                if self._ox is not None:
                    self._send(triples)
                else:
                    self._graph.addN((s, p, as_term(o), self._graph) for s, p, o in triples)
            self._commit()

    def _send(self, triples: list[Statement]) -> None:
        """Put ``triples`` into the Oxigraph store in one call.

        As N-Triples text for Oxigraph's own parser, which is faster than building a
        pyoxigraph quad per triple; as quads when a blank node is among them.
        """
        assert self._ox is not None
        text = to_ntriples(triples)
        if text is None:
            self._ox.extend(to_quads(triples, self._ox_graph))
            return
        try:  # lenient: the text's IRIs and language tags were checked as it was written
            self._ox.load(
                text, format=ox.RdfFormat.N_TRIPLES, to_graph=self._ox_graph, lenient=True
            )
        except SyntaxError as exc:
            raise ValueError(f"cannot store these triples: {exc}") from exc

    def _commit(self) -> None:
        if self._remote:
            self._graph.store.commit()

    def _remove(self, pattern: Pattern) -> None:
        """Remove the triples matching ``pattern`` from the queue and from the store."""
        subject = pattern[0]
        places = (
            self._queued_by_subject.get(subject, [])
            if subject is not None
            else range(len(self._queued))
        )
        s, p, o = pattern
        for i in places:
            queued = self._queued[i]
            if (
                queued is not None
                and (s is None or s == queued[0])
                and (p is None or p == queued[1])
                and (o is None or o == as_term(queued[2]))
            ):
                self._queued[i] = None
        if self._ox is not None:
            for quad in list(matching(self._ox, pattern, self._ox_graph)):
                self._ox.remove(quad)
        else:
            self._graph.remove(pattern)

    def _has(self, subject: Node, predicate: Node) -> bool:
        """Whether ``subject`` has some ``predicate``, queued or stored."""
        for i in self._queued_by_subject.get(subject, ()):
            queued = self._queued[i]
            if queued is not None and queued[1] == predicate:
                return True
        with guard(self._remote, "cannot read the store"):
            if self._ox is not None:
                try:
                    s, p = to_ox(subject), to_ox(predicate)
                except ValueError:  # a term no quad can hold is in none
                    return False
                found = self._ox.quads_for_pattern(s, p, None, self._ox_graph)  # type: ignore[arg-type]
                return next(iter(found), None) is not None
            return (subject, predicate, None) in self._graph

    def _referenced(self, predicate: Node, obj: Node) -> bool:
        """Whether some node has ``obj`` as its ``predicate``, queued or stored."""
        for queued in self._queued:
            if queued is not None and queued[1] == predicate and as_term(queued[2]) == obj:
                return True
        with guard(self._remote, "cannot read the store"):
            if self._ox is not None:
                try:
                    p, o = to_ox(predicate), to_ox(obj)
                except ValueError:
                    return False
                found = self._ox.quads_for_pattern(None, p, o, self._ox_graph)  # type: ignore[arg-type]
                return next(iter(found), None) is not None
            return (None, predicate, obj) in self._graph

    def replace_with(self, triples: Iterable[Triple]) -> None:
        """Empty this memory's graph and fill it with ``triples`` (one structural change)."""
        self._flush()
        with guard(self._remote, "cannot write to the store"):
            self._graph.remove((None, None, None))
            self._graph.addN((s, p, normal(o), self._graph) for s, p, o in triples)
            self._commit()
        self._changed()
