"""The SHACL shapes reject each planted violation with a message that names it."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from rdflib import RDF, XSD, Literal, URIRef

from emdb_kg.memory import LongTermMemory
from emdb_kg.memory.vocab import EMDB


def _valid_memory() -> LongTermMemory:
    ltm = LongTermMemory("memory", run_id="shapes")
    policy = ltm.add_policy("pick_fruit")
    world = ltm.add_world_model("fruit_shop")
    g1 = ltm.add_goal("G1", label="mission", origin="mission")
    g2 = ltm.add_goal("G2", label="sub", origin="top-down")
    p1 = ltm.add_pnode("P1", class_index=0)
    ltm.add_cnode("C1", goal=g1, pnode=p1, policy=policy, world_model=world)
    ltm.add_subgoal_link(g2, g1, origin="top-down")
    ltm.set_containment(subset=p1, superset=g1, score=0.95, support=12)
    ltm.set_handover(g2, g1, value=0.5, evidence=3.0)
    return ltm


def test_valid_memory_conforms() -> None:
    """A memory built through the API conforms to the shapes."""
    report = _valid_memory().validate()
    assert report.conforms, report.text


def _iri(ltm: LongTermMemory, kind: str, name: str):  # type: ignore[no-untyped-def]
    return ltm.iri(kind, name)


def _cnode_without_goal(ltm: LongTermMemory) -> None:
    ltm.graph.remove((_iri(ltm, "cnode", "C1"), EMDB.hasGoal, None))


def _cnode_with_two_pnodes(ltm: LongTermMemory) -> None:
    p2 = ltm.add_pnode("P2")
    ltm.graph.add((_iri(ltm, "cnode", "C1"), EMDB.hasPNode, p2))


def _cnode_without_policy(ltm: LongTermMemory) -> None:
    ltm.graph.remove((_iri(ltm, "cnode", "C1"), EMDB.hasPolicy, None))


def _cnode_without_world_model(ltm: LongTermMemory) -> None:
    ltm.graph.remove((_iri(ltm, "cnode", "C1"), EMDB.hasWorldModel, None))


def _score_above_one(ltm: LongTermMemory) -> None:
    node = _iri(ltm, "containment", "P1--in--G1")
    ltm.graph.set((node, EMDB.score, Literal(1.5, datatype=XSD.double)))


def _score_not_double(ltm: LongTermMemory) -> None:
    node = _iri(ltm, "containment", "P1--in--G1")
    ltm.graph.set((node, EMDB.score, Literal("high")))


def _support_zero(ltm: LongTermMemory) -> None:
    node = _iri(ltm, "containment", "P1--in--G1")
    ltm.graph.set((node, EMDB.support, Literal(0)))


def _self_containment(ltm: LongTermMemory) -> None:
    node = _iri(ltm, "containment", "P1--in--G1")
    ltm.graph.set((node, EMDB.superset, _iri(ltm, "pnode", "P1")))


def _link_without_origin(ltm: LongTermMemory) -> None:
    ltm.graph.remove((_iri(ltm, "link", "G2--G1"), EMDB.origin, None))


def _link_without_to(ltm: LongTermMemory) -> None:
    ltm.graph.remove((_iri(ltm, "link", "G2--G1"), EMDB.linkTo, None))


def _handover_without_to(ltm: LongTermMemory) -> None:
    ltm.graph.remove((_iri(ltm, "handover", "G2--G1"), EMDB.linkTo, None))


def _handover_share_above_one(ltm: LongTermMemory) -> None:
    ltm.graph.set((_iri(ltm, "handover", "G2--G1"), EMDB.value, Literal(1.5)))


def _goal_sub_goal_of_itself(ltm: LongTermMemory) -> None:
    g1 = _iri(ltm, "goal", "G1")
    ltm.graph.add((g1, EMDB.subGoalOf, g1))


def _goal_without_origin(ltm: LongTermMemory) -> None:
    ltm.graph.remove((_iri(ltm, "goal", "G2"), EMDB.origin, None))


def _cnode_goal_is_a_policy(ltm: LongTermMemory) -> None:
    ltm.graph.set((_iri(ltm, "cnode", "C1"), EMDB.hasGoal, _iri(ltm, "policy", "pick_fruit")))
    ltm.graph.remove((_iri(ltm, "policy", "pick_fruit"), RDF.type, EMDB.Goal))


VIOLATIONS: list[tuple[Callable[[LongTermMemory], None], str]] = [
    (_cnode_without_goal, "A C-Node must have exactly one goal."),
    (_cnode_goal_is_a_policy, "A C-Node must have exactly one goal."),
    (_cnode_with_two_pnodes, "A C-Node must have exactly one P-Node."),
    (_cnode_without_policy, "A C-Node must have exactly one policy."),
    (_cnode_without_world_model, "A C-Node must have exactly one world model."),
    (_score_above_one, "A containment's score must be one xsd:double in [0, 1]."),
    (_score_not_double, "A containment's score must be one xsd:double in [0, 1]."),
    (_support_zero, "A containment's support must be one xsd:integer >= 1."),
    (
        _self_containment,
        "A containment must have exactly one subset, a perceptual class that is not its superset.",
    ),
    (_link_without_origin, "A sub-goal link must have exactly one origin."),
    (_link_without_to, "A sub-goal link must have exactly one 'to' goal."),
    (_handover_without_to, "A hand-over must have exactly one 'to' goal."),
    (_handover_share_above_one, "A value must be one xsd:double in [0, 1]."),
    (_goal_sub_goal_of_itself, "A goal must not be a sub-goal of itself."),
    (_goal_without_origin, "A goal must have exactly one origin."),
]


@pytest.mark.parametrize("backend", ["memory", "oxigraph"])
@pytest.mark.parametrize(("plant", "message"), VIOLATIONS, ids=[v[0].__name__ for v in VIOLATIONS])
def test_planted_violation_is_named(
    plant: Callable[[LongTermMemory], None], message: str, backend: str
) -> None:
    """Planting one violation makes validation fail with that violation's message."""
    ltm = _valid_memory()
    if backend != "memory":
        copy = LongTermMemory(backend, run_id="shapes")
        copy.graph += ltm.graph
        ltm = copy
    plant(ltm)
    report = ltm.validate()
    assert not report.conforms
    assert message in report.messages()


def test_unknown_emdb_terms_fail_validation() -> None:
    """A predicate or class in the e-MDB namespace that the ontology lacks is reported."""
    ltm = _valid_memory()
    goal = ltm.iri("goal", "G1")
    ltm.graph.add((goal, URIRef("https://w3id.org/emdb-kg/ontology#confidance"), Literal(0.5)))
    ltm.graph.add((goal, RDF.type, URIRef("https://w3id.org/emdb-kg/ontology#Gaol")))
    report = ltm.validate()
    assert not report.conforms
    assert report.unknown_terms == (
        "https://w3id.org/emdb-kg/ontology#Gaol",
        "https://w3id.org/emdb-kg/ontology#confidance",
    )
    assert "Unknown e-MDB term: https://w3id.org/emdb-kg/ontology#Gaol" in report.messages()
    assert "confidance" in report.text
