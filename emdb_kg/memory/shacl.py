"""SHACL validation as SPARQL on Oxigraph: each constraint of the shapes is one query.

pySHACL visits every focus node in Python; on a memory of 10^6 triples it takes minutes.
Here :func:`compile_shapes` turns each constraint of a shapes graph into one SELECT whose
solutions ``(?this, ?value)`` are all its violations, and Oxigraph's engine evaluates it
over the whole graph at once. The compiler knows the part of SHACL the e-MDB shapes use:
node shapes with ``sh:targetClass``; property shapes with an IRI ``sh:path`` and
``sh:class``, ``sh:datatype``, ``sh:minCount``, ``sh:maxCount``, ``sh:minInclusive``,
``sh:maxInclusive``, ``sh:minExclusive``, ``sh:maxExclusive``, ``sh:disjoint``; and
SPARQL-based constraints (``sh:sparql`` with ``sh:select``) on node shapes. A shape that
uses anything else is refused when compiled (:class:`UnsupportedShapeError`), never skipped.
``tests/test_shacl.py`` checks that it reports what pySHACL reports.

The data graph is the memory together with the ontology, as pySHACL's ``ont_graph``
mixes the ontology in: ``sh:targetClass`` and ``sh:class`` follow the ontology's
``rdfs:subClassOf`` and see the types of its named individuals (the origins, the
discard reasons).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache

import pyoxigraph as ox
from rdflib import RDF, RDFS, SH, XSD, BNode, Graph, Literal, URIRef
from rdflib.term import Node

from emdb_kg.memory.oxterms import OxGraphName, from_ox, to_quads
from emdb_kg.memory.resources import ontology_graph, shapes_graph

__all__ = [
    "Check",
    "ShaclReport",
    "UnsupportedShapeError",
    "Violation",
    "compile_shapes",
    "validate",
    "with_ontology",
]

_ONTOLOGY = ox.NamedNode("urn:emdb-kg:shacl:ontology")
"""Where the ontology goes in the store a validation queries."""

_PREFIXES = f"PREFIX rdf: <{RDF}>\nPREFIX rdfs: <{RDFS}>\n"
_HEADER = (
    _PREFIXES + "SELECT DISTINCT ?this ?value WHERE {{\n"
    "  ?this rdf:type/rdfs:subClassOf* ?target . VALUES ?target {{ {targets} }}\n"
)

_CASTS = {XSD.double, XSD.float, XSD.decimal, XSD.integer, XSD.boolean, XSD.dateTime, XSD.string}
"""Datatypes with a SPARQL cast: a literal of one conforms only if its lexical form casts."""

_RANGES = {
    SH.minInclusive: (SH.MinInclusiveConstraintComponent, ">="),
    SH.maxInclusive: (SH.MaxInclusiveConstraintComponent, "<="),
    SH.minExclusive: (SH.MinExclusiveConstraintComponent, ">"),
    SH.maxExclusive: (SH.MaxExclusiveConstraintComponent, "<"),
}
_COUNTS = {
    SH.minCount: (SH.MinCountConstraintComponent, "<"),
    SH.maxCount: (SH.MaxCountConstraintComponent, ">"),
}
_SHAPE_KEYS = {RDF.type, SH.targetClass, SH.property, SH.sparql, SH.severity, SH.name}
_PROPERTY_KEYS = {
    RDF.type,
    SH.path,
    SH.message,
    SH.severity,
    SH.name,
    SH.description,
    SH["class"],
    SH.datatype,
    SH.disjoint,
    *_RANGES,
    *_COUNTS,
}
_SPARQL_KEYS = {RDF.type, SH.select, SH.message, SH.prefixes}
_NOTES = {RDFS.label, RDFS.comment}
"""Annotations a shape may carry anywhere; they do not constrain."""


class UnsupportedShapeError(ValueError):
    """A shape uses a part of SHACL that :func:`compile_shapes` does not translate."""


@dataclass(frozen=True)
class Check:
    """One constraint of one shape, as a query whose solutions are its violations."""

    shape: Node
    """The node shape that chose the focus nodes (``sh:sourceShape`` of a SPARQL check)."""
    source: Node
    """The property shape (``sh:sourceShape``) or SPARQL constraint (``sh:sourceConstraint``)."""
    component: URIRef
    path: URIRef | None
    messages: tuple[Literal, ...]
    severity: URIRef
    query: str
    """A SELECT of ``?this`` (the focus node) and ``?value`` (unbound: the focus node)."""
    screen: str | None = None
    """An ASK, cheaper than ``query``, that is false only if ``query`` finds nothing: it
    leaves out the focus nodes (a join with them costs more than the rest of the query)."""


@dataclass(frozen=True)
class Violation:
    """One result of a validation: a check that a focus node (at a value) failed."""

    check: Check
    focus: Node
    value: Node | None


@dataclass(frozen=True)
class ShaclReport:
    """What :func:`validate` found, in SHACL's report vocabulary and in words."""

    violations: tuple[Violation, ...]
    results: Graph
    text: str

    @property
    def conforms(self) -> bool:
        return not self.violations


def _one(shapes: Graph, node: Node, key: URIRef) -> Node | None:
    values = list(shapes.objects(node, key))
    if len(values) > 1:
        raise UnsupportedShapeError(f"{node.n3()} has {len(values)} values of {key.n3()}")
    return values[0] if values else None


def _severity(shapes: Graph, node: Node) -> URIRef:
    severity = _one(shapes, node, SH.severity)
    if severity is None:
        return SH.Violation
    if not isinstance(severity, URIRef):
        raise UnsupportedShapeError(f"{node.n3()} has a severity that is not an IRI")
    return severity


def _refuse_unknown(shapes: Graph, node: Node, known: set[URIRef]) -> None:
    for key in set(shapes.predicates(node)) - known - _NOTES:
        raise UnsupportedShapeError(f"{node.n3()} uses {key.n3()}, which is not compiled to SPARQL")


def compile_shapes(shapes: Graph) -> tuple[Check, ...]:
    """Every constraint of the node shapes of ``shapes``, each as one :class:`Check`."""
    checks: list[Check] = []
    nodes = set(shapes.subjects(RDF.type, SH.NodeShape))
    for key in (SH.target, SH.targetNode, SH.targetSubjectsOf, SH.targetObjectsOf):
        if next(shapes.subjects(key, None), None) is not None:
            raise UnsupportedShapeError(f"the shapes use {key.n3()}, not compiled to SPARQL")
    for shape in set(shapes.subjects(SH.targetClass, None)) - nodes:
        raise UnsupportedShapeError(f"{shape.n3()} has a target but is not a sh:NodeShape")
    for shape in sorted(nodes, key=str):
        _refuse_unknown(shapes, shape, _SHAPE_KEYS)
        if set(shapes.objects(shape, RDF.type)) != {SH.NodeShape}:  # an implicit class target
            raise UnsupportedShapeError(f"{shape.n3()} must be typed sh:NodeShape alone")
        targets = sorted(shapes.objects(shape, SH.targetClass), key=str)
        if not targets or not all(isinstance(t, URIRef) for t in targets):
            raise UnsupportedShapeError(f"{shape.n3()} needs sh:targetClass IRIs")
        header = _HEADER.format(targets=" ".join(t.n3() for t in targets))
        severity = _severity(shapes, shape)
        for prop in shapes.objects(shape, SH.property):
            checks += _property_checks(shapes, shape, prop, header)
        for constraint in shapes.objects(shape, SH.sparql):
            checks.append(_sparql_check(shapes, shape, constraint, header, severity))
    return tuple(checks)


def _property_checks(shapes: Graph, shape: Node, prop: Node, header: str) -> list[Check]:
    _refuse_unknown(shapes, prop, _PROPERTY_KEYS)
    path = _one(shapes, prop, SH.path)
    if not isinstance(path, URIRef):
        raise UnsupportedShapeError(f"a property of {shape.n3()} needs an IRI as its sh:path")
    messages = tuple(m for m in shapes.objects(prop, SH.message) if isinstance(m, Literal))
    severity = _severity(shapes, prop)

    def check(component: URIRef, body: str, screen: str | None = None) -> Check:
        query = f"{header}{body}\n}}"
        ask = None if screen is None else f"{_PREFIXES}ASK {{\n{screen}\n}}"
        return Check(shape, prop, component, path, messages, severity, query, ask)

    step = f"?this {path.n3()} ?value ."
    found: list[Check] = []
    for key, (component, op) in _COUNTS.items():
        limit = _one(shapes, prop, key)
        if limit is not None:  # a focus node without a value has no count: it counts 0
            found.append(
                check(
                    component,
                    f"  OPTIONAL {{ SELECT ?this (COUNT(DISTINCT ?v) AS ?n)\n"
                    f"    WHERE {{ ?this {path.n3()} ?v }} GROUP BY ?this }}\n"
                    f"  FILTER(COALESCE(?n, 0) {op} {limit.n3()})",
                    # a subject with too many values, focus node or not (none lacks one)
                    None
                    if key == SH.minCount
                    else f"  SELECT ?this WHERE {{ ?this {path.n3()} ?v }} GROUP BY ?this\n"
                    f"  HAVING(COUNT(DISTINCT ?v) > {limit.n3()})",
                )
            )

    def value_check(component: URIRef, test: str) -> Check:
        """A check of each value on its own: its screen is the same test on every subject."""
        body = f"  {step}\n  {test}"
        return check(component, body, body)

    cls = _one(shapes, prop, SH["class"])
    if cls is not None:
        found.append(
            value_check(
                SH.ClassConstraintComponent,
                f"FILTER NOT EXISTS {{ ?value rdf:type/rdfs:subClassOf* {cls.n3()} }}",
            )
        )
    datatype = _one(shapes, prop, SH.datatype)
    if datatype is not None:
        test = f"isLiteral(?value) && datatype(?value) = {datatype.n3()}"
        if datatype in _CASTS:  # ill-typed ("abc"^^xsd:integer) does not conform
            test += f" && COALESCE(isLiteral({datatype.n3()}(?value)), false)"
        found.append(value_check(SH.DatatypeConstraintComponent, f"FILTER(!({test}))"))
    for key, (component, op) in _RANGES.items():
        bound = _one(shapes, prop, key)
        if bound is not None:  # an incomparable value (an error) does not conform
            found.append(
                value_check(component, f"FILTER(!COALESCE(?value {op} {bound.n3()}, false))")
            )
    other = _one(shapes, prop, SH.disjoint)
    if other is not None:
        found.append(value_check(SH.DisjointConstraintComponent, f"?this {other.n3()} ?value ."))
    return found


def _sparql_check(
    shapes: Graph, shape: Node, constraint: Node, header: str, severity: URIRef
) -> Check:
    _refuse_unknown(shapes, constraint, _SPARQL_KEYS)
    select = _one(shapes, constraint, SH.select)
    if select is None or any(v in str(select) for v in ("$PATH", "$currentShape", "$shapesGraph")):
        raise UnsupportedShapeError(f"a SPARQL constraint of {shape.n3()} needs a plain sh:select")
    prefixes = "".join(
        f"PREFIX {_one(shapes, d, SH.prefix)}: <{_one(shapes, d, SH.namespace)}>\n"
        for declared in shapes.objects(constraint, SH.prefixes)
        for d in shapes.objects(declared, SH.declare)
    )
    messages = tuple(m for m in shapes.objects(constraint, SH.message) if isinstance(m, Literal))
    # the constraint's solutions joined with the focus nodes: its $this pre-bound, as a
    # subquery without nested uses of $this needs
    query = f"{prefixes}{header}  {{ {select} }}\n}}"  # prefixes before the header's
    screen = f"{_PREFIXES}{prefixes}ASK {{ {{ {select} }} }}"
    return Check(
        shape, constraint, SH.SPARQLConstraintComponent, None, messages, severity, query, screen
    )


@cache
def _packaged() -> tuple[Check, ...]:
    return compile_shapes(shapes_graph())


@cache
def _ontology_quads() -> tuple[ox.Quad, ...]:
    return tuple(to_quads(ontology_graph(), _ONTOLOGY))


def with_ontology(quads: Iterable[ox.Quad]) -> ox.Store:
    """A store of the validation's own: ``quads`` beside the ontology, so that validating
    only reads the memory's store."""
    store = ox.Store()
    store.bulk_extend(quads)
    store.bulk_extend(_ontology_quads())
    return store


def validate(
    store: ox.Store, graph: OxGraphName, checks: Sequence[Check] | None = None
) -> ShaclReport:
    """Validate ``graph`` of ``store`` (made by :func:`with_ontology`), with the ontology,
    against ``checks`` (by default the packaged ``ontology/shapes.ttl``, compiled once)."""
    found: list[Violation] = []
    screened: dict[str, bool] = {}  # checks of one path on several shapes share a screen
    for check in _packaged() if checks is None else checks:
        if check.screen is not None:
            if check.screen not in screened:
                answer = store.query(check.screen, default_graph=[graph, _ONTOLOGY])
                screened[check.screen] = bool(answer)
            if not screened[check.screen]:
                continue
        solutions = store.query(check.query, default_graph=[graph, _ONTOLOGY])
        assert isinstance(solutions, ox.QuerySolutions)
        sparql = check.component == SH.SPARQLConstraintComponent
        for row in solutions:
            focus, value = from_ox(row["this"]), row["value"]
            if value is not None:
                found.append(Violation(check, focus, from_ox(value)))
            else:  # a SPARQL constraint's value is its focus node unless it binds ?value
                found.append(Violation(check, focus, focus if sparql else None))
    found.sort(key=_order)
    return ShaclReport(tuple(found), _results_graph(found), _text(found))


def _order(v: Violation) -> tuple[str, ...]:
    return (str(v.focus), str(v.check.path or ""), str(v.check.component), str(v.value))


def _results_graph(violations: Sequence[Violation]) -> Graph:
    """The violations as a SHACL validation report (``sh:ValidationReport``)."""
    shapes = shapes_graph()
    results = Graph()
    for prefix, namespace in shapes.namespaces():
        results.bind(prefix, namespace)
    report = BNode()
    results.add((report, RDF.type, SH.ValidationReport))
    results.add((report, SH.conforms, Literal(not violations)))
    described: set[Node] = set()
    for v in violations:
        check = v.check
        result = BNode()
        results.add((report, SH.result, result))
        results.add((result, RDF.type, SH.ValidationResult))
        results.add((result, SH.focusNode, v.focus))
        if v.value is not None:
            results.add((result, SH.value, v.value))
        if check.path is not None:
            results.add((result, SH.resultPath, check.path))
        results.add((result, SH.resultSeverity, check.severity))
        results.add((result, SH.sourceConstraintComponent, check.component))
        for message in check.messages:
            results.add((result, SH.resultMessage, message))
        sparql = check.component == SH.SPARQLConstraintComponent
        results.add((result, SH.sourceShape, check.shape if sparql else check.source))
        if sparql:
            results.add((result, SH.sourceConstraint, check.source))
        if check.source not in described:  # the shape's own words, as pySHACL copies them
            described.add(check.source)
            for _, p, o in shapes.triples((check.source, None, None)):
                results.add((check.source, p, o))
    return results


def _text(violations: Sequence[Violation]) -> str:
    """The report in words, laid out as pySHACL lays out its text."""
    names = shapes_graph().namespace_manager
    lines = ["Validation Report", f"Conforms: {not violations}"]
    if violations:
        lines.append(f"Results ({len(violations)}):")
    for v in violations:
        check = v.check
        where = check.shape.n3(names)
        if check.path is not None:
            where += f", the property {check.path.n3(names)}"
        kind = {SH.Warning: "Validation Warning", SH.Info: "Validation Info"}.get(
            check.severity, "Constraint Violation"
        )
        local = str(check.component).removeprefix(str(SH))
        lines += [
            f"{kind} in {local} ({check.component}):",
            f"\tSeverity: {check.severity.n3(names)}",
            f"\tSource Shape: {where}",
            f"\tFocus Node: {v.focus.n3()}",
        ]
        if v.value is not None:
            lines.append(f"\tValue Node: {v.value.n3()}")
        if check.path is not None:
            lines.append(f"\tResult Path: {check.path.n3(names)}")
        lines += [f"\tMessage: {message}" for message in check.messages]
    return "\n".join(lines)
