"""rdflib terms to pyoxigraph terms and back, for writing to an Oxigraph store directly.

oxrdflib converts every term of every quad on its own; writing a batch of a
memory's triples repeats the same predicates, classes and subjects many times,
so :func:`to_ntriples` and :func:`to_quads` write each distinct IRI once per
batch. The mapping is oxrdflib's: a plain literal is an ``xsd:string``, a blank
node keeps its id; a :data:`~emdb_kg.memory.terms.Value` becomes its literal.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Iterator
from typing import Any

import pyoxigraph as ox
from rdflib import XSD, BNode, Graph, URIRef
from rdflib import Literal as RDFLiteral
from rdflib.graph import DATASET_DEFAULT_GRAPH_ID
from rdflib.term import Node

from emdb_kg.memory.terms import XSD_DOUBLE, XSD_INTEGER, Object, Pattern, Statement, lexical
from emdb_kg.memory.vocab import EMDB, RDF_TYPE, RDFS_LABEL

__all__ = [
    "OxTerm",
    "check_iri",
    "from_ox",
    "graph_name",
    "matching",
    "to_ntriples",
    "to_ox",
    "to_quads",
]

OxTerm = ox.NamedNode | ox.BlankNode | ox.Literal
OxGraphName = ox.NamedNode | ox.BlankNode | ox.DefaultGraph

_STRING = ox.NamedNode(str(XSD.string))
_DATATYPES = {
    URIRef(str(dt)): ox.NamedNode(str(dt))
    for dt in (XSD.string, XSD.integer, XSD.double, XSD.boolean, XSD.decimal, XSD.dateTime)
}


_VOCABULARY: dict[Node, ox.NamedNode] = {
    term: ox.NamedNode(term)
    for term in (RDF_TYPE, RDFS_LABEL, *(getattr(EMDB, name) for name in EMDB.__annotations__))
}
"""The ontology's terms as pyoxigraph terms, made once: most patterns a memory reads by
(``exists``, the removals of an update) name one of them."""


def to_ox(term: Object) -> OxTerm:
    """The pyoxigraph term of an rdflib IRI, blank node or literal, or of a :data:`Value`."""
    kind = type(term)
    if kind is URIRef:
        named = _VOCABULARY.get(term)  # type: ignore[arg-type]
        return ox.NamedNode(term) if named is None else named  # type: ignore[arg-type]
    if kind is RDFLiteral:
        return _literal(term)  # type: ignore[arg-type]
    if kind is str or kind is int or kind is float:
        text, datatype = lexical(term)  # type: ignore[arg-type]
        return ox.Literal(text, datatype=None if datatype is None else _DATATYPES[datatype])
    if isinstance(term, URIRef):
        return ox.NamedNode(term)
    if isinstance(term, RDFLiteral):
        return _literal(term)
    if isinstance(term, BNode):
        return ox.BlankNode(term)
    raise ValueError(f"not a term an Oxigraph store holds: {term!r}")


def _literal(term: RDFLiteral) -> ox.Literal:
    language = term.language
    if language:
        return ox.Literal(term, language=language)
    datatype = term.datatype
    if datatype is None:
        return ox.Literal(term)
    named = _DATATYPES.get(datatype)
    return ox.Literal(term, datatype=named if named is not None else ox.NamedNode(datatype))


def graph_name(graph: Graph) -> OxGraphName:
    """The name, in the Oxigraph store, of the graph ``graph`` reads and writes."""
    identifier = graph.identifier
    if identifier == DATASET_DEFAULT_GRAPH_ID:
        return ox.DefaultGraph()
    if isinstance(identifier, BNode):
        return ox.BlankNode(identifier)
    return ox.NamedNode(identifier)


def to_quads(triples: Iterable[Statement], graph: OxGraphName) -> list[ox.Quad]:
    """``triples`` as quads of ``graph``, each distinct IRI converted once."""
    named: dict[Node, OxTerm] = {}
    quads = []
    for s, p, o in triples:
        ss = named.get(s)
        if ss is None:
            ss = named[s] = to_ox(s)
        pp = named.get(p)
        if pp is None:
            pp = named[p] = to_ox(p)
        if type(o) is URIRef:
            oo = named.get(o)
            if oo is None:
                oo = named[o] = ox.NamedNode(o)
        else:
            oo = to_ox(o)  # literals are mostly distinct: not worth a lookup
        quads.append(ox.Quad(ss, pp, oo, graph))  # type: ignore[arg-type]
    return quads


_ESCAPES = str.maketrans({"\\": "\\\\", '"': '\\"', "\n": "\\n", "\r": "\\r"})
_INTEGER_END = f'"^^<{XSD_INTEGER}> .\n'
_DOUBLE_END = f'"^^<{XSD_DOUBLE}> .\n'
_VOCABULARY_TEXT: dict[Node, str] = {term: f"<{term}>" for term in _VOCABULARY}
"""The ontology's terms as N-Triples, checked once (as NamedNodes, in ``_VOCABULARY``)."""


def to_ntriples(triples: Iterable[Statement]) -> str | None:
    """``triples`` as N-Triples text, for Oxigraph's parser to load in one call.

    None when a triple holds a blank node, whose label a parser need not keep.
    Every IRI and language tag is checked here, once per distinct one, as a
    pyoxigraph ``NamedNode`` or language-tagged ``Literal`` of it would be (a
    ValueError if not valid), so the text may be loaded with ``lenient=True``,
    whose parser skips those checks.
    """
    try:
        return _ntriples(triples)
    except _BlankNodeError:
        return None


def _ntriples(triples: Iterable[Statement]) -> str:
    iris = dict(_VOCABULARY_TEXT)
    lines: list[str] = []
    append = lines.append
    last: Node | None = None  # a write's triples mostly share their subject: look it up once
    ss = ""
    o: Any  # dispatched on its exact type, the fastest test, which mypy does not narrow by
    for s, p, o in triples:
        if s is not last:
            ss = iris.get(s) or iris.setdefault(s, _iri(s))
            last = s
        pp = iris.get(p) or iris.setdefault(p, _iri(p))
        kind = type(o)
        if kind is URIRef:
            append(f"{ss} {pp} {iris.get(o) or iris.setdefault(o, _iri(o))} .\n")
        elif kind is int:
            append(f'{ss} {pp} "{o}{_INTEGER_END}')
        elif kind is float:
            append(f'{ss} {pp} "{o!r}{_DOUBLE_END}')
        elif kind is str:
            append(f'{ss} {pp} "{o.translate(_ESCAPES)}" .\n')
        elif isinstance(o, RDFLiteral):
            text = o.translate(_ESCAPES)
            if o.language:
                oo = f'"{text}"@{_language(o.language)}'
            elif o.datatype is not None:
                oo = f'"{text}"^^{iris.get(o.datatype) or _iri(o.datatype)}'
            else:
                oo = f'"{text}"'
            append(f"{ss} {pp} {oo} .\n")
        else:
            append(f"{ss} {pp} {_iri(o)} .\n")
    return "".join(lines)


def check_iri(text: str) -> None:
    """Raise ValueError (with the reason) unless ``text`` is an absolute IRI a store holds.

    The IRI syntax (RFC 3987) a strict parser checks, by pyoxigraph's ``NamedNode``: it
    also refuses every character that would end an IRI early or break a line.
    """
    try:
        ox.NamedNode(text)
    except ValueError as exc:
        raise ValueError(f"not an IRI an Oxigraph store holds: {text!r} ({exc})") from None


def _iri(term: Node) -> str:
    """``<term>``, once ``term`` is known to be an absolute IRI that N-Triples can hold."""
    if not isinstance(term, URIRef):
        raise _BlankNodeError
    check_iri(term)
    return f"<{term}>"


@functools.cache
def _language(tag: str) -> str:
    """``tag``, once known to be a language tag Oxigraph takes (BCP 47)."""
    try:
        ox.Literal("", language=tag)
    except ValueError as exc:
        raise ValueError(f"not a language tag an Oxigraph store holds: {tag!r} ({exc})") from None
    return tag


class _BlankNodeError(Exception):
    """A blank node among the triples: they go in as quads instead."""


def matching(store: ox.Store, pattern: Pattern, graph: OxGraphName) -> Iterator[ox.Quad]:
    """The quads of ``graph`` in ``store`` that match ``pattern`` (``None`` matches any term).

    A pattern term no quad can hold (an ill-formed IRI, say) matches nothing, as in oxrdflib.
    """
    s, p, o = pattern
    try:
        return iter(
            store.quads_for_pattern(
                None if s is None else to_ox(s),  # type: ignore[arg-type]
                None if p is None else to_ox(p),  # type: ignore[arg-type]
                None if o is None else to_ox(o),
                graph,
            )
        )
    except (TypeError, ValueError):
        return iter(())


def from_ox(term: OxTerm | ox.Triple, *, plain_strings: bool = True) -> Node:
    """The rdflib term of a pyoxigraph term.

    An ``xsd:string`` comes back as a plain literal (the same term in RDF 1.1),
    unless ``plain_strings`` is false, as oxrdflib hands it back.
    """
    if isinstance(term, ox.NamedNode):
        return URIRef(term.value)
    if isinstance(term, ox.BlankNode):
        return BNode(term.value)
    if isinstance(term, ox.Literal):
        if term.language:
            return RDFLiteral(term.value, lang=term.language)
        if plain_strings and term.datatype == _STRING:
            return RDFLiteral(term.value)
        return RDFLiteral(term.value, datatype=URIRef(term.datatype.value))
    raise ValueError(f"not a term this memory holds: {term!r}")
