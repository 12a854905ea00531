"""The shapes run as SPARQL on Oxigraph report what pySHACL reports, result by result."""

from __future__ import annotations

from collections.abc import Callable

import pyshacl
import pytest
from rdflib import RDF, RDFS, SH, XSD, BNode, Graph, Literal, URIRef
from rdflib.term import Node

from emdb_kg.config import preset
from emdb_kg.memory import LongTermMemory
from emdb_kg.memory.resources import ontology_graph, shapes_graph
from emdb_kg.memory.shacl import UnsupportedShapeError, compile_shapes
from emdb_kg.memory.terms import normal
from emdb_kg.memory.vocab import EMDB
from emdb_kg.runs.experiments import run_one
from tests.test_shapes import VIOLATIONS, _valid_memory

Result = tuple[Node, Node | None, Node, Node | None, frozenset[str]]
"""A result as both engines name it: focus node, path, constraint component, value, messages."""


def _results(report: Graph) -> set[Result]:
    found = set()
    for result in report.objects(None, SH.result):
        value = report.value(result, SH.value)
        found.add(
            (
                report.value(result, SH.focusNode),
                report.value(result, SH.resultPath),
                report.value(result, SH.sourceConstraintComponent),
                None if value is None else normal(value),  # "x" is "x"^^xsd:string
                frozenset(str(m) for m in report.objects(result, SH.resultMessage)),
            )
        )
    return found


def _pyshacl(ltm: LongTermMemory) -> tuple[bool, set[Result]]:
    """What pySHACL finds, run as ``validate`` ran it before (the ontology mixed in)."""
    data = Graph()
    data += ltm.graph
    conforms, report, _ = pyshacl.validate(
        data, shacl_graph=shapes_graph(), ont_graph=ontology_graph(), inference="none"
    )
    return bool(conforms), _results(report)


def _both_agree(ltm: LongTermMemory) -> set[Result]:
    expected_conforms, expected = _pyshacl(ltm)
    report = ltm.validate()
    assert _results(report.results) == expected
    assert report.conforms == (expected_conforms and not report.unknown_terms)
    return expected


def _mem(ltm: LongTermMemory, kind: str, name: str) -> URIRef:
    return ltm.iri(kind, name)


def _two_scores(ltm: LongTermMemory) -> None:
    node = _mem(ltm, "containment", "P1--in--G1")
    ltm.graph.add((node, EMDB.score, Literal(0.5, datatype=XSD.double)))


def _ill_typed_support(ltm: LongTermMemory) -> None:
    node = _mem(ltm, "containment", "P1--in--G1")
    ltm.graph.set((node, EMDB.support, Literal("many", datatype=XSD.integer)))


def _attenuation_zero(ltm: LongTermMemory) -> None:
    link = _mem(ltm, "link", "G2--G1")
    ltm.graph.set((link, EMDB.attenuation, Literal(0.0, datatype=XSD.double)))


def _sub_goal_of_a_policy(ltm: LongTermMemory) -> None:
    ltm.graph.add((_mem(ltm, "goal", "G2"), EMDB.subGoalOf, _mem(ltm, "policy", "pick_fruit")))


def _goal_by_a_subclass_of_the_data(ltm: LongTermMemory) -> None:
    kind = URIRef("https://example.org/SpecialGoal")
    ltm.graph.add((kind, RDFS.subClassOf, EMDB.Goal))
    ltm.graph.add((_mem(ltm, "goal", "G9"), RDF.type, kind))


def _blank_containment(ltm: LongTermMemory) -> None:
    node = BNode("c1")
    ltm.graph.add((node, RDF.type, EMDB.Containment))
    ltm.graph.add((node, EMDB.score, Literal(-1.0, datatype=XSD.double)))


def _negative_trial(ltm: LongTermMemory) -> None:
    ltm.graph.set((_mem(ltm, "pnode", "P1"), EMDB.createdAtTrial, Literal(-3)))


def _several_at_once(ltm: LongTermMemory) -> None:
    for plant, _ in VIOLATIONS:
        plant(ltm)


MORE: list[Callable[[LongTermMemory], None]] = [
    _two_scores,
    _ill_typed_support,
    _attenuation_zero,
    _sub_goal_of_a_policy,
    _goal_by_a_subclass_of_the_data,
    _blank_containment,
    _negative_trial,
    _several_at_once,
]
PLANTS = [plant for plant, _ in VIOLATIONS] + MORE


def test_valid_memory_agrees() -> None:
    """Both engines find nothing in a memory built through the API."""
    assert _both_agree(_valid_memory()) == set()


@pytest.mark.parametrize("backend", ["memory", "oxigraph"])
@pytest.mark.parametrize("plant", PLANTS, ids=[p.__name__ for p in PLANTS])
def test_violations_agree_with_pyshacl(
    plant: Callable[[LongTermMemory], None], backend: str
) -> None:
    """Every planted violation gives the same results as pySHACL's: the same focus nodes,
    paths, constraint components, values and messages, and the same verdict."""
    ltm = _valid_memory()
    if backend != "memory":
        copy = LongTermMemory(backend, run_id="shapes")
        copy.graph += ltm.graph
        ltm = copy
    plant(ltm)
    assert _both_agree(ltm)  # each plant breaks something


def test_a_run_memory_agrees() -> None:
    """A memory written by a real (short) run conforms for both engines."""
    from emdb_kg.config import preset
    from emdb_kg.runs.experiments import run_one

    memory = run_one(preset("combined"), seed=0, trials=40).memory
    assert _both_agree(memory) == set()


def test_report_text_names_each_violation() -> None:
    """The text says which focus node broke which constraint of which shape, with the
    shape's message, as the CLI prints it."""
    ltm = _valid_memory()
    _two_scores(ltm)
    text = ltm.validate().text
    assert text.startswith("Validation Report\nConforms: False\nResults (1):\n")
    assert "MaxCountConstraintComponent" in text
    assert "Source Shape: emdb:ContainmentShape, the property emdb:score" in text
    assert f"Focus Node: <{_mem(ltm, 'containment', 'P1--in--G1')}>" in text
    assert "Message: A containment's score must be one xsd:double in [0, 1]." in text


@pytest.mark.parametrize(
    "extra",
    [
        'sh:pattern "^G"',
        "sh:node emdb:GoalShape",
        "sh:in ( 1 2 )",
    ],
)
def test_unsupported_shapes_are_refused(extra: str) -> None:
    """A shape using a part of SHACL the compiler does not translate is refused, not skipped."""
    text = f"""
        @prefix sh: <http://www.w3.org/ns/shacl#> .
        @prefix emdb: <https://w3id.org/emdb-kg/ontology#> .
        emdb:S a sh:NodeShape ; sh:targetClass emdb:Goal ;
            sh:property [ sh:path emdb:origin ; {extra} ] .
    """
    with pytest.raises(UnsupportedShapeError):
        compile_shapes(Graph().parse(data=text, format="turtle"))


def test_packaged_shapes_compile_whole() -> None:
    """Every constraint of ontology/shapes.ttl becomes a check (none is left out)."""
    shapes = shapes_graph()
    constraints = {SH.minCount, SH.maxCount, SH["class"], SH.datatype, SH.disjoint}
    constraints |= {SH.minInclusive, SH.maxInclusive, SH.minExclusive, SH.maxExclusive}
    expected = sum(1 for _, p, _ in shapes if p in constraints or p == SH.sparql)
    assert len(compile_shapes(shapes)) == expected


@pytest.mark.slow  # about 30 s on one core
def test_long_runs_leave_memories_that_conform() -> None:
    """A 750-trial lifelong fruit-shop run (seed 6: prospection lowers estimates that links
    rest on) and a combined one (seed 4) leave memories that conform to the shapes."""
    for method, seed in (("lifelong", 6), ("combined", 4)):
        memory = run_one(preset(method), seed, trials=750).memory
        report = memory.validate()
        assert report.conforms, (method, seed, report.text[:2000])
