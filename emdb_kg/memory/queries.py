"""SPARQL over the memory (named queries, ``.rq`` files or text) and SHACL validation."""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyoxigraph as ox
from rdflib import Graph, URIRef
from rdflib import Literal as RDFLiteral
from rdflib.plugins.sparql import prepareQuery
from rdflib.term import Identifier, Node

from emdb_kg.errors import EndpointError, QueryError, StoreError
from emdb_kg.memory.base import STORE_ERRORS, MemoryBase, guard
from emdb_kg.memory.limits import MAX_NESTING, too_deep
from emdb_kg.memory.oxterms import from_ox, to_ox, to_quads
from emdb_kg.memory.resources import query_text
from emdb_kg.memory.shacl import validate as shacl_validate
from emdb_kg.memory.shacl import with_ontology
from emdb_kg.memory.terms import normal
from emdb_kg.memory.vocab import EMDB, EMDB_IRI

__all__ = ["QueryMethods", "QueryResult", "ValidationReport"]

_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
_EMDB_TERMS = f"""SELECT DISTINCT ?term WHERE {{
  {{ ?s ?term ?o }} UNION {{ ?s a ?term }}
  FILTER(isIRI(?term) && STRSTARTS(STR(?term), "{EMDB_IRI}"))
}}"""
"""The e-MDB IRIs a memory uses as predicates or classes (each must be in the ontology)."""
_KEPT_TERMS = 100_000
"""The converted answer terms a memory keeps at most (then it starts again)."""


@dataclass(frozen=True)
class QueryResult:
    """The rows of a SPARQL SELECT (or the answer of an ASK) as plain tuples."""

    columns: tuple[str, ...]
    rows: list[tuple[Node | None, ...]]

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self) -> Iterator[tuple[Node | None, ...]]:
        return iter(self.rows)

    def dicts(self) -> list[dict[str, Node | None]]:
        """The rows as ``{column: term}`` dicts."""
        return [dict(zip(self.columns, row, strict=True)) for row in self.rows]

    def values(self) -> list[dict[str, Any]]:
        """The rows with every term turned into its Python value (IRIs stay strings)."""
        return [
            {
                c: (None if t is None else _python_value(t))
                for c, t in zip(self.columns, row, strict=True)
            }
            for row in self.rows
        ]


def _python_value(term: Node) -> Any:
    if isinstance(term, RDFLiteral):
        return term.toPython()
    return str(term)


@dataclass(frozen=True)
class ValidationReport:
    """The outcome of a SHACL validation: does the graph conform, and why not."""

    conforms: bool
    text: str
    results: Graph
    unknown_terms: tuple[str, ...] = ()
    """IRIs in the e-MDB namespace that the ontology does not define (a typo, usually)."""

    def messages(self) -> list[str]:
        """The ``sh:resultMessage`` of every violation, and one per unknown term, sorted."""
        sh = "http://www.w3.org/ns/shacl#"
        found = [str(m) for m in self.results.objects(None, URIRef(sh + "resultMessage"))]
        found += [f"Unknown e-MDB term: {term}" for term in self.unknown_terms]
        return sorted(found)


def _term(name: str, value: object) -> Identifier:
    """A bound value as an RDF term: Python values become literals, terms stay as they are."""
    if not _NAME.match(name.lower()):
        raise QueryError(f"not a variable name: {name!r}")
    if isinstance(value, Identifier):
        return value
    if isinstance(value, (bool, int, float, str)):
        return RDFLiteral(value)
    raise QueryError(f"cannot bind {name!r} to a {type(value).__name__}")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class QueryMethods(MemoryBase):
    """``query``, ``update`` and ``validate``."""

    def _resolve(self, name_or_text: str) -> tuple[str, str | None]:
        """The query text and, for a named query, its name (the cache key)."""
        if _NAME.match(name_or_text):
            return query_text(name_or_text), name_or_text
        if name_or_text.endswith(".rq") and "\n" not in name_or_text:
            path = Path(name_or_text)
            try:
                return path.read_text(encoding="utf-8"), None
            except (OSError, UnicodeDecodeError) as exc:
                raise QueryError(f"cannot read the query file {path}: {exc}") from exc
        return name_or_text, None

    def _run(self, name_or_text: str, bindings: Mapping[str, object], update: bool) -> Any:
        text, name = self._resolve(name_or_text)
        what = name or "the query"
        if too_deep(text):
            raise QueryError(f"{what} nests deeper than {MAX_NESTING} levels")
        init: dict[str, Identifier] = {k: _term(k, v) for k, v in bindings.items()}
        try:
            if update:
                return self.graph.update(text, initBindings=init)
            if self._ox is not None:
                return self._select(self._ox, text, init)
            if not self._remote:  # rdflib's own engine: parse once
                key = name if name is not None else text
                prepared = self._prepared.get(key)
                if prepared is None:
                    prepared = self._prepared[key] = prepareQuery(text)
                return self.graph.query(prepared, initBindings=init)
            return self.graph.query(text, initBindings=init)
        except EndpointError as exc:
            raise StoreError(f"cannot {'update' if update else 'query'} the store: {exc}") from exc
        except StoreError:
            raise
        except STORE_ERRORS as exc:
            raise StoreError(f"cannot reach the store: {exc}") from exc
        except ValueError as exc:
            if self._remote:
                raise StoreError(f"the SPARQL store refused the request: {exc}") from exc
            raise QueryError(f"{what}: {_first_line(exc)}") from exc
        except Exception as exc:  # the engines raise SyntaxError, ParseException, ValueError...
            raise QueryError(f"{what}: {_first_line(exc)}") from exc

    def _select(self, store: ox.Store, text: str, init: Mapping[str, Identifier]) -> QueryResult:
        """Run a query on the Oxigraph store itself, as oxrdflib would, converting each
        distinct term of the answer once."""
        self._flush()
        answer = store.query(
            text,
            default_graph=self._ox_graph,
            prefixes={prefix: str(namespace) for prefix, namespace in self._graph.namespaces()},
            substitutions={ox.Variable(k): to_ox(v) for k, v in init.items()},
        )
        if isinstance(answer, ox.QueryBoolean):
            return QueryResult(("ask",), [(RDFLiteral(bool(answer)),)])
        if isinstance(answer, ox.QueryTriples):
            triples = Graph()
            for t in answer:
                triples.add(tuple(from_ox(x, plain_strings=False) for x in t))  # type: ignore[arg-type]
            return QueryResult(("subject", "predicate", "object"), [tuple(t) for t in triples])
        # the view's queries return the same nodes and small literals over and over (every
        # compile of the memory reads them all): each term is converted once, for as long
        # as the memory keeps no more than _KEPT_TERMS of them
        terms = self._answer_terms
        if len(terms) > _KEPT_TERMS:
            terms.clear()

        def term(value: Any) -> Node | None:
            if value is None:
                return None
            found = terms.get(value)
            if found is None:
                found = terms[value] = from_ox(value)
            return found

        columns = tuple(v.value for v in answer.variables)
        return QueryResult(columns, [tuple(term(value) for value in row) for row in answer])

    def query(self, name_or_text: str, **bindings: object) -> QueryResult:
        """Run a SELECT or ASK query: a name from ``ontology/queries``, a ``.rq`` path or text.

        Values are passed only as bindings (``initBindings``), never spliced
        into the text, so a value cannot change the query's shape. Python
        values become literals; pass a ``URIRef`` for an IRI.
        """
        result = self._run(name_or_text, bindings, update=False)
        if isinstance(result, QueryResult):
            return result
        if result.type == "ASK":
            return QueryResult(("ask",), [(RDFLiteral(bool(result.askAnswer)),)])
        if result.type in ("CONSTRUCT", "DESCRIBE"):
            return QueryResult(("subject", "predicate", "object"), [tuple(t) for t in result])
        columns = tuple(str(v) for v in result.vars or ())
        rows = [tuple(None if t is None else normal(t) for t in row) for row in result]
        return QueryResult(columns, rows)

    def update(self, name_or_text: str, **bindings: object) -> None:
        """Run a SPARQL Update (a name, a ``.rq`` path or text) with values bound, not spliced."""
        self._run(name_or_text, bindings, update=True)
        self._commit()
        self._changed()  # an update may change anything

    def validate(self) -> ValidationReport:
        """Check the graph against ``ontology/shapes.ttl`` (SHACL, with the ontology's classes).

        Each constraint is one SPARQL query on Oxigraph (:mod:`emdb_kg.memory.shacl`), over
        a copy of the memory beside the ontology, whatever the backend; e-MDB terms that the
        ontology does not define fail it too.
        """
        with guard(self._remote, "cannot read the store"):
            if self._ox is not None:
                self._flush()
                graph = self._ox_graph
                store = with_ontology(self._ox.quads_for_pattern(None, None, None, graph))
            else:
                graph = ox.NamedNode(self._prefix)
                store = with_ontology(to_quads(self.graph, graph))
        found = shacl_validate(store, graph)
        used = store.query(_EMDB_TERMS, default_graph=graph)
        assert isinstance(used, ox.QuerySolutions)
        known = set(EMDB.__annotations__)
        unknown = tuple(
            sorted(term for (named,) in used if (term := named.value)[len(EMDB_IRI) :] not in known)
        )
        text = found.text
        if unknown:
            lines = "\n".join(f"Unknown e-MDB term: {term}" for term in unknown)
            text = (
                f"{text}\n{lines}"
                if not found.conforms
                else f"Validation Report\nConforms: False\n{lines}"
            )
        return ValidationReport(found.conforms and not unknown, text, found.results, unknown)
