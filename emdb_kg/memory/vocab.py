"""The e-MDB ontology's terms as an rdflib namespace that fails on a typo.

``EMDB.Goal`` is the IRI ``https://w3id.org/emdb-kg/ontology#Goal``;
``EMDB.Gaol`` raises ``AttributeError``, so a misspelled term never silently
becomes a new IRI. ``tests/test_vocab.py`` checks that this list and
``ontology/emdb.ttl`` declare exactly the same terms.
"""

from __future__ import annotations

from rdflib import RDF, RDFS, Namespace, URIRef
from rdflib.namespace import DefinedNamespace

__all__ = [
    "DISCARD_REASONS",
    "EMDB",
    "EMDB_IRI",
    "MEMORY_BASE",
    "ORIGINS",
    "RDFS_LABEL",
    "RDF_TYPE",
    "memory_namespace",
]

EMDB_IRI = "https://w3id.org/emdb-kg/ontology#"
MEMORY_BASE = "https://w3id.org/emdb-kg/memory/"


class EMDB(DefinedNamespace):
    """The terms of ``ontology/emdb.ttl``."""

    _NS = Namespace(EMDB_IRI)
    _fail = True

    # classes
    CognitiveNode: URIRef
    PerceptualClass: URIRef
    Goal: URIRef
    PNode: URIRef
    CNode: URIRef
    Policy: URIRef
    WorldModel: URIRef
    Drive: URIRef
    Need: URIRef
    GoalPair: URIRef
    SubGoalLink: URIRef
    DiscardedLink: URIRef
    Containment: URIRef
    Origin: URIRef
    DiscardReason: URIRef
    Retirement: URIRef
    HandOver: URIRef

    # origins
    Innate: URIRef
    Mission: URIRef
    EnvironmentEffect: URIRef
    TopDown: URIRef
    BottomUp: URIRef
    Learned: URIRef

    # why a pair was discarded
    NotContained: URIRef
    WouldLoop: URIRef
    AlreadyLinked: URIRef

    # C-Node parts
    hasGoal: URIRef
    hasPNode: URIRef
    hasPolicy: URIRef
    hasWorldModel: URIRef

    # goal structure
    subGoalOf: URIRef
    derivedFrom: URIRef
    drivenBy: URIRef
    satisfies: URIRef
    effectDimension: URIRef
    chainDepth: URIRef

    # provenance
    origin: URIRef
    linkFrom: URIRef
    linkTo: URIRef
    attenuation: URIRef
    evidence: URIRef
    createdAtIteration: URIRef
    createdAtTrial: URIRef
    discardReason: URIRef
    discardScore: URIRef

    # state
    confidence: URIRef
    learnedAtIteration: URIRef
    classIndex: URIRef
    weight: URIRef

    # value (the lifelong method)
    value: URIRef
    valueEvidence: URIRef
    retires: URIRef
    restoredAtTrial: URIRef
    # containment
    subset: URIRef
    superset: URIRef
    score: URIRef
    support: URIRef


#: ``rdf:type`` and ``rdfs:label`` made once: rdflib's ``RDF.type`` builds a new URIRef on
#: every access (about 2 us), and the writers state both for every node.
RDF_TYPE: URIRef = RDF.type
RDFS_LABEL: URIRef = RDFS.label


#: The origins a node or link may have, by their short names.
ORIGINS: dict[str, URIRef] = {
    "innate": EMDB.Innate,
    "mission": EMDB.Mission,
    "environment-effect": EMDB.EnvironmentEffect,
    "top-down": EMDB.TopDown,
    "bottom-up": EMDB.BottomUp,
    "learned": EMDB.Learned,
}


#: Why prospection may discard a pair of goals, by short names.
DISCARD_REASONS: dict[str, URIRef] = {
    "not-contained": EMDB.NotContained,
    "would-loop": EMDB.WouldLoop,
    "already-linked": EMDB.AlreadyLinked,
}


def memory_namespace(run_id: str) -> Namespace:
    """The namespace of one memory's instances: ``<MEMORY_BASE><run_id>/``."""
    return Namespace(f"{MEMORY_BASE}{run_id}/")


# Every term also as a plain class attribute: ``EMDB.Goal`` is then an ordinary lookup,
# and the metaclass's ``__getattr__`` (which checks the name and finds its IRI on each
# access) runs only for a name the ontology lacks, which it refuses as before.
for _name in EMDB.__annotations__:
    setattr(EMDB, _name, EMDB[_name])
del _name
