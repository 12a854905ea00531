"""Store backends registered by name, as rdflib registers its store plugins.

A backend is one function, its *opener*: given the :class:`StoreOptions` of a
memory, it returns the rdflib :class:`~rdflib.Graph` that memory lives in.
:func:`register_backend` makes it the store behind ``LongTermMemory(name)``.
Three are built in:

``oxigraph`` (default)
    rdflib on the embedded Oxigraph store (oxrdflib), in memory or on disk
    with ``path=`` (RocksDB). Fast SPARQL, no server.
``memory``
    rdflib's pure-Python store: portable, and the reference engine in tests.
``sparql``
    any SPARQL 1.1 endpoint by URL (an Oxigraph server, Fuseki, GraphDB),
    through rdflib's ``SPARQLUpdateStore`` with timeouts and retries
    (:class:`~emdb_kg.memory.remote.RemoteStore`); the memory lives in one named graph.

How a memory then talks to the graph depends on its store, not on the name:
a graph on an Oxigraph store gets Oxigraph's SPARQL engine and fast paths, a
``SPARQLStore`` is treated as remote, any other store runs rdflib's engine.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import overload

import pyoxigraph
from oxrdflib import OxigraphStore
from rdflib import Graph, URIRef

from emdb_kg.errors import ConfigError, StoreError
from emdb_kg.memory.remote import DEFAULT_RETRIES, DEFAULT_TIMEOUT, RemoteStore

__all__ = ["BACKENDS", "Opener", "StoreOptions", "opener_of", "register_backend"]


@dataclass(frozen=True)
class StoreOptions:
    """What an opener is asked for: the graph's name and the options the user gave."""

    identifier: URIRef
    """The name of the memory's graph: its run namespace (``<MEMORY_BASE><run_id>/``), or
    ``<MEMORY_BASE><graph>/`` for a memory given a graph of its own (see ``LongTermMemory``)."""
    path: str | os.PathLike[str] | None = None
    """``path=``: where an embedded store keeps its files, if on disk."""
    endpoint: str | None = None
    """``endpoint=``: the URL of a remote store."""
    preloaded: pyoxigraph.Store | None = None
    """An in-memory Oxigraph store that already holds the memory's graph (read by
    ``LongTermMemory.load``): an Oxigraph backend may take it as its store, any other
    ignores it and the memory is copied in."""
    timeout: float = DEFAULT_TIMEOUT
    """Seconds a request to a remote store may wait to connect, and then for each read."""
    retries: int = DEFAULT_RETRIES
    """How many times a remote store's failed request is tried again (with backoff)."""


Opener = Callable[[StoreOptions], Graph]
"""A backend: opens (or connects to) the store and returns the memory's graph."""

_OPENERS: dict[str, Opener] = {}


def register_backend(name: str, opener: Opener) -> None:
    """Make ``opener`` the backend ``name`` (registering a name again replaces it).

    The opener raises :class:`~emdb_kg.errors.ConfigError` for options it does
    not take and :class:`~emdb_kg.errors.StoreError` for a store it cannot open.
    """
    if not name:
        raise ConfigError("a backend needs a name")
    _OPENERS[name] = opener


def opener_of(name: str) -> Opener:
    """The opener registered as ``name``."""
    try:
        return _OPENERS[name]
    except KeyError:
        known = ", ".join(_OPENERS)
        raise ConfigError(f"unknown backend {name!r}; choose one of {known}") from None


class _Names(Sequence[str]):
    """The registered backend names, in registration order, read live from the registry."""

    @overload
    def __getitem__(self, index: int) -> str: ...
    @overload
    def __getitem__(self, index: slice) -> Sequence[str]: ...
    def __getitem__(self, index: int | slice) -> str | Sequence[str]:
        return tuple(_OPENERS)[index]

    def __len__(self) -> int:
        return len(_OPENERS)

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(_OPENERS))

    def __contains__(self, name: object) -> bool:
        return name in _OPENERS

    def __repr__(self) -> str:
        return repr(tuple(_OPENERS))


BACKENDS: Sequence[str] = _Names()
"""The names of the registered backends (``oxigraph``, ``memory``, ``sparql``, ...)."""


# ---------------------------------------------------------------- built-in backends


def _check(options: StoreOptions, *, path: bool = False, endpoint: bool = False) -> None:
    """Refuse the options a built-in backend does not take (or lacks)."""
    if options.path is not None and not path:
        raise ConfigError("path= is only for the oxigraph backend")
    if (options.endpoint is not None) != endpoint:
        raise ConfigError("endpoint= is needed by, and only by, the sparql backend")


def open_oxigraph(options: StoreOptions) -> Graph:
    """The embedded Oxigraph store, in memory or (``path=``) on disk."""
    _check(options, path=True)
    store = OxigraphStore(store=options.preloaded if options.path is None else None)
    # A fixed graph name (the run's namespace) so a reopened on-disk store finds it.
    graph = Graph(store=store, identifier=options.identifier, bind_namespaces="core")
    if options.path is not None:
        where = os.fspath(options.path)
        try:
            graph.open(where, create=not Path(where).exists())
        except OSError as exc:
            raise StoreError(f"cannot open the store at {where}: {exc}") from exc
    return graph


def open_memory(options: StoreOptions) -> Graph:
    """rdflib's pure-Python store."""
    _check(options)
    return Graph(bind_namespaces="core")


def open_sparql(options: StoreOptions) -> Graph:
    """A SPARQL 1.1 endpoint; ``/query`` and ``/update`` are appended to its base URL
    unless the URL already names one of them."""
    _check(options, endpoint=True)
    if not options.timeout > 0:
        raise ConfigError(f"a store timeout must be more than 0 seconds, not {options.timeout}")
    if options.retries < 0:
        raise ConfigError(f"store retries must be 0 or more, not {options.retries}")
    base = str(options.endpoint).rstrip("/")
    for suffix in ("/query", "/update", "/sparql"):
        if base.endswith(suffix):
            base = base[: -len(suffix)]
    store = RemoteStore(
        f"{base}/query", f"{base}/update", timeout=options.timeout, retries=options.retries
    )
    graph = Graph(store=store, identifier=options.identifier, bind_namespaces="core")
    graph.query("ASK { ?s ?p ?o }")  # a StoreError naming the endpoint and the cause
    return graph


register_backend("oxigraph", open_oxigraph)
register_backend("memory", open_memory)
register_backend("sparql", open_sparql)
