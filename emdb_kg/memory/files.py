"""A memory in a file: saved atomically as Turtle or N-Triples, loaded with every check."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Self

import pyoxigraph as ox
from rdflib import RDF

from emdb_kg import durable
from emdb_kg.errors import InputError
from emdb_kg.memory.base import RUN_ID, MemoryBase, check_run_id, guard
from emdb_kg.memory.limits import MAX_NESTING, too_deep
from emdb_kg.memory.oxterms import from_ox, to_quads
from emdb_kg.memory.remote import DEFAULT_RETRIES, DEFAULT_TIMEOUT
from emdb_kg.memory.vocab import MEMORY_BASE, memory_namespace

__all__ = ["FileMethods"]

_FORMATS = {".ttl": "turtle", ".nt": "nt"}
_OX_RDF = {"turtle": ox.RdfFormat.TURTLE, "nt": ox.RdfFormat.N_TRIPLES}
_RDF_TYPE = ox.NamedNode(str(RDF.type))


class FileMethods(MemoryBase):
    """``save`` and ``load``."""

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the graph as Turtle (``.ttl``) or N-Triples (``.nt``), atomically.

        Oxigraph's writer (exact for ``xsd:double``, where rdflib's rounds to 7
        digits) writes to a temporary file beside ``path``, which is then
        renamed over it (:func:`emdb_kg.durable.writing`), so an interrupted
        save never leaves a half-written file where the old one was; a disk
        error is an OutputError naming ``path``.
        """
        target = Path(path)
        fmt = _format_of(target)
        prefixes = {prefix: str(namespace) for prefix, namespace in self.graph.namespaces()}
        with guard(self._remote, "cannot read the store to save it"):
            if self._ox is not None:
                store, graph = self._ox, self._ox_graph
            else:  # a copy in an Oxigraph store, for its writer
                store, graph = ox.Store(), ox.DefaultGraph()
                store.extend(to_quads(list(self.graph), graph))
        with durable.writing(target) as handle:
            store.dump(handle, _OX_RDF[fmt], from_graph=graph, prefixes=prefixes)
        return target

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        *,
        backend: str = "oxigraph",
        run_id: str | None = None,
        endpoint: str | None = None,
        timeout: float = DEFAULT_TIMEOUT,
        retries: int = DEFAULT_RETRIES,
    ) -> Self:
        """Read a memory saved by :meth:`save` (Turtle or N-Triples, by suffix).

        The file is parsed completely, by Oxigraph into a store of its own,
        before any memory's store is touched, so a bad file leaves nothing
        behind. On the ``oxigraph`` backend that store becomes the memory's
        store, so nothing is copied; other backends get a copy of its triples.
        ``run_id`` defaults to the one in the file; ``endpoint``, ``timeout`` and
        ``retries`` are those of :class:`~emdb_kg.memory.LongTermMemory`.
        """
        source = Path(path)
        fmt = _format_of(source)
        try:
            data = source.read_bytes()
        except OSError as exc:
            raise InputError(f"cannot read {source}: {exc.strerror or exc}") from exc
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(f"{source} is not UTF-8 text (byte {exc.start})") from exc
        if too_deep(text):
            raise InputError(f"{source} nests deeper than {MAX_NESTING} levels")
        if run_id is not None:
            check_run_id(run_id)
        guess = run_id or _run_id_in_text(text)
        parsed = _parse(data, fmt, source, guess)
        found = run_id or _run_id_of(parsed, guess)
        if found != guess:  # the file names its run elsewhere than the text suggested
            parsed = _parse(data, fmt, source, found)
        if _may_hold_triple_terms(text) and parsed.query(
            "ASK { ?s ?p ?o FILTER(isTRIPLE(?o)) }", default_graph=_graph_of(found)
        ):
            raise InputError(
                f"{source} holds a term this memory cannot store: a quoted triple (RDF-star)"
            )
        memory = cls.__new__(cls)
        memory._setup(
            backend,
            found,
            endpoint=endpoint,
            preloaded=parsed,
            timeout=timeout,
            retries=retries,
        )
        if memory._ox is not parsed:  # the backend did not take the parsed store: copy it
            try:
                triples = [
                    (from_ox(q.subject), from_ox(q.predicate), from_ox(q.object))
                    for q in parsed.quads_for_pattern(None, None, None, _graph_of(found))
                ]
            except (TypeError, AssertionError, ValueError, RecursionError) as exc:
                raise InputError(f"{source} holds a term this memory cannot store: {exc}") from exc
            with guard(memory._remote, "cannot write to the store"):
                memory._graph.addN((s, p, o, memory._graph) for s, p, o in triples)
                memory._commit()
        memory._changed()
        return memory


def _format_of(path: Path) -> str:
    try:
        return _FORMATS[path.suffix.lower()]
    except KeyError:
        raise InputError(f"{path}: unknown format; use .ttl (Turtle) or .nt (N-Triples)") from None


def _graph_of(run_id: str) -> ox.NamedNode:
    """The name of the graph a memory of the run ``run_id`` lives in."""
    return ox.NamedNode(str(memory_namespace(run_id)))


def _parse(data: bytes, fmt: str, source: Path, run_id: str) -> ox.Store:
    """``data`` parsed into a new in-memory Oxigraph store, in the graph of ``run_id``."""
    store = ox.Store()
    try:
        # relative IRIs resolve against the working folder, as rdflib's parse() does
        store.load(
            data,
            format=_OX_RDF[fmt],
            base_iri=Path.cwd().as_uri() + "/",
            to_graph=_graph_of(run_id),
        )
    except Exception as exc:  # SyntaxError, mostly; the first line says where
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{source} is not valid {fmt}: {first[:300]}") from exc
    return store


def _may_hold_triple_terms(text: str) -> bool:
    """Whether Turtle or N-Triples ``text`` has the syntax of a triple term (RDF 1.2):
    ``<<( )>>``, a reified ``<< >>``, an annotation ``{| |}`` or a reifier ``~``."""
    return "<<" in text or "{|" in text or "~" in text


def _run_id_in_text(text: str) -> str:
    """The run id after the first memory IRI in ``text`` (``run`` when there is none)."""
    start = text.find(MEMORY_BASE)
    if start < 0:
        return "run"
    start += len(MEMORY_BASE)
    candidate = text[start : start + 200].split("/", 1)[0]
    return candidate if RUN_ID.match(candidate) else "run"


def _run_id_of(store: ox.Store, run_id: str) -> str:
    """The run id of the first memory IRI typed in the graph of ``run_id`` in ``store``
    (``run`` when there is none)."""
    for quad in store.quads_for_pattern(None, _RDF_TYPE, None, _graph_of(run_id)):
        subject = quad.subject
        if isinstance(subject, ox.NamedNode) and subject.value.startswith(MEMORY_BASE):
            candidate = subject.value[len(MEMORY_BASE) :].split("/", 1)[0]
            if RUN_ID.match(candidate):
                return candidate
    return "run"
