"""The typed writers of the memory: one method per kind of cognitive node or link.

Each writer states one node (or link, or estimate) with its class, label,
origin and creation time, under a stable IRI of this memory (section 2 of the
paper lists the nodes; ``ontology/emdb.ttl`` defines their terms). Values are
stated as Python values (``str``, ``int``, ``float``), which the store side
writes as plain, ``xsd:integer`` and ``xsd:double`` literals.
"""

from __future__ import annotations

from collections.abc import Iterable

from rdflib import URIRef

from emdb_kg.errors import ConfigError
from emdb_kg.memory.base import MemoryBase
from emdb_kg.memory.terms import Object, Statement, local
from emdb_kg.memory.terms import origin as origin_term
from emdb_kg.memory.vocab import DISCARD_REASONS, EMDB, RDF_TYPE, RDFS_LABEL

__all__ = ["NodeWriters"]


class NodeWriters(MemoryBase):
    """``add_goal``, ``add_pnode``, ``set_containment``, ...: the memory's structure, typed."""

    def _node(
        self,
        kind: str,
        name: str,
        cls: URIRef,
        *,
        label: str,
        origin: str,
        iteration: int,
        trial: int,
        extra: Iterable[tuple[URIRef, Object]] = (),
    ) -> URIRef:
        """Write the node ``<kind>/<name>`` of class ``cls`` with its provenance and ``extra``."""
        node = self.iri(kind, name)
        if self.exists(node):
            raise ConfigError(f"{kind} {name!r} exists already")
        triples: list[Statement] = [
            (node, RDF_TYPE, cls),
            (node, RDFS_LABEL, str(label)),
            (node, EMDB.origin, origin_term(origin)),
            (node, EMDB.createdAtIteration, int(iteration)),
            (node, EMDB.createdAtTrial, int(trial)),
        ]
        for predicate, value in extra:
            triples.append((node, predicate, value))
        self._write(triples)
        return node

    def add_policy(self, name: str, *, label: str | None = None) -> URIRef:
        """Add an innate policy (an action of the domain)."""
        return self._node(
            "policy", name, EMDB.Policy, label=label or name, origin="innate", iteration=0, trial=0
        )

    def add_world_model(self, name: str, *, label: str | None = None) -> URIRef:
        """Add an innate world model."""
        return self._node(
            "world-model",
            name,
            EMDB.WorldModel,
            label=label or name,
            origin="innate",
            iteration=0,
            trial=0,
        )

    def add_need(self, name: str, *, weight: float, label: str | None = None) -> URIRef:
        """Add an innate need with its weight."""
        return self._node(
            "need",
            name,
            EMDB.Need,
            label=label or name,
            origin="innate",
            iteration=0,
            trial=0,
            extra=[(EMDB.weight, float(weight))],
        )

    def add_drive(
        self,
        name: str,
        *,
        weight: float,
        need: URIRef | None = None,
        label: str | None = None,
        iteration: int = 0,
        trial: int = 0,
    ) -> URIRef:
        """Add a drive with its weight, serving ``need`` if given."""
        extra: list[tuple[URIRef, Object]] = [(EMDB.weight, float(weight))]
        if need is not None:
            extra.append((EMDB.satisfies, need))
        return self._node(
            "drive",
            name,
            EMDB.Drive,
            label=label or name,
            origin="innate",
            iteration=iteration,
            trial=trial,
            extra=extra,
        )

    def add_goal(
        self,
        name: str,
        *,
        label: str,
        origin: str,
        iteration: int = 0,
        trial: int = 0,
        class_index: int | None = None,
        drive: URIRef | None = None,
        derived_from: URIRef | None = None,
        effect_dimension: int | None = None,
        chain_depth: int | None = None,
    ) -> URIRef:
        """Add a goal: its label, origin, creation time and how it is fed and defined."""
        extra: list[tuple[URIRef, Object]] = []
        if class_index is not None:
            extra.append((EMDB.classIndex, int(class_index)))
        if drive is not None:
            extra.append((EMDB.drivenBy, drive))
        if derived_from is not None:
            extra.append((EMDB.derivedFrom, derived_from))
        if effect_dimension is not None:
            extra.append((EMDB.effectDimension, int(effect_dimension)))
        if chain_depth is not None:
            extra.append((EMDB.chainDepth, int(chain_depth)))
        return self._node(
            "goal",
            name,
            EMDB.Goal,
            label=label,
            origin=origin,
            iteration=iteration,
            trial=trial,
            extra=extra,
        )

    def add_pnode(
        self,
        name: str,
        *,
        label: str | None = None,
        class_index: int | None = None,
        iteration: int = 0,
        trial: int = 0,
        origin: str = "learned",
    ) -> URIRef:
        """Add a P-Node (a perceptual class of prior states)."""
        extra = [] if class_index is None else [(EMDB.classIndex, int(class_index))]
        return self._node(
            "pnode",
            name,
            EMDB.PNode,
            label=label or name,
            origin=origin,
            iteration=iteration,
            trial=trial,
            extra=extra,
        )

    def add_cnode(
        self,
        name: str,
        *,
        goal: URIRef,
        pnode: URIRef,
        policy: URIRef,
        world_model: URIRef,
        iteration: int = 0,
        trial: int = 0,
        origin: str = "learned",
    ) -> URIRef:
        """Add a C-Node relating a goal, a P-Node, a policy and a world model."""
        return self._node(
            "cnode",
            name,
            EMDB.CNode,
            label=name,
            origin=origin,
            iteration=iteration,
            trial=trial,
            extra=[
                (EMDB.hasGoal, goal),
                (EMDB.hasPNode, pnode),
                (EMDB.hasPolicy, policy),
                (EMDB.hasWorldModel, world_model),
            ],
        )

    def link_iri(self, child: URIRef, parent: URIRef) -> URIRef:
        """The stable IRI of the sub-goal link ``child -> parent``."""
        return self.iri("link", f"{local(child)}--{local(parent)}")

    def add_subgoal_link(
        self,
        child: URIRef,
        parent: URIRef,
        *,
        origin: str,
        attenuation: float = 0.7,
        evidence: URIRef | None = None,
        iteration: int = 0,
        trial: int = 0,
    ) -> URIRef:
        """State ``child emdb:subGoalOf parent`` with an ``emdb:SubGoalLink`` as provenance."""
        if child == parent:
            raise ConfigError(f"a goal cannot be a sub-goal of itself: {child}")
        link = self.link_iri(child, parent)
        triples: list[Statement] = [
            (child, EMDB.subGoalOf, parent),
            (link, RDF_TYPE, EMDB.SubGoalLink),
            (link, EMDB.linkFrom, child),
            (link, EMDB.linkTo, parent),
            (link, EMDB.origin, origin_term(origin)),
            (link, EMDB.attenuation, float(attenuation)),
            (link, EMDB.createdAtIteration, int(iteration)),
            (link, EMDB.createdAtTrial, int(trial)),
        ]
        if evidence is not None:
            triples.append((link, EMDB.evidence, evidence))
        self._write(triples)
        return link

    def discard_iri(self, child: URIRef, parent: URIRef) -> URIRef:
        """The stable IRI of the discarded pair ``child -> parent``."""
        return self.iri("discard", f"{local(child)}--{local(parent)}")

    def add_discarded_link(
        self,
        child: URIRef,
        parent: URIRef,
        *,
        reason: str,
        score: float,
        evidence: URIRef | None = None,
        iteration: int = 0,
        trial: int = 0,
    ) -> URIRef:
        """Rule out ``child emdb:subGoalOf parent`` for good (an ``emdb:DiscardedLink``):
        why (``not-contained``, ``would-loop``, ``already-linked``), the containment
        score it had then, the estimate behind it if one was stored, and when."""
        try:
            why = DISCARD_REASONS[reason]
        except KeyError:
            raise ConfigError(
                f"unknown discard reason {reason!r}; known: {', '.join(DISCARD_REASONS)}"
            ) from None
        node = self.discard_iri(child, parent)
        triples: list[Statement] = [
            (node, RDF_TYPE, EMDB.DiscardedLink),
            (node, EMDB.linkFrom, child),
            (node, EMDB.linkTo, parent),
            (node, EMDB.origin, origin_term("bottom-up")),
            (node, EMDB.discardReason, why),
            (node, EMDB.discardScore, min(1.0, max(0.0, float(score)))),
            (node, EMDB.createdAtIteration, int(iteration)),
            (node, EMDB.createdAtTrial, int(trial)),
        ]
        if evidence is not None:
            triples.append((node, EMDB.evidence, evidence))
        self._write(triples, structural=False)  # a record of a link that is not
        return node

    def set_class_index(self, node: URIRef, index: int) -> None:
        """Give a node the bank's class ``index`` as its own (replaces the old one): a
        top-down goal carried into a new task keeps its P-Node's class as carried
        (``MethodConfig.keep_carried_meanings``)."""
        self._write(
            add=[(node, EMDB.classIndex, int(index))],
            remove=[(node, EMDB.classIndex, None)],
        )

    def set_confidence(self, node: URIRef, value: float) -> None:
        """Record a perceptual class's current confidence (replaces the old value)."""
        self._write(
            add=[(node, EMDB.confidence, float(value))],
            remove=[(node, EMDB.confidence, None)],
            structural=False,
        )

    def mark_learned(self, node: URIRef, *, iteration: int, confidence: float) -> None:
        """Record that a perceptual class passed its prospection threshold (first time only)."""
        if self._has(node, EMDB.learnedAtIteration):
            return
        self._write(
            add=[
                (node, EMDB.learnedAtIteration, int(iteration)),
                (node, EMDB.confidence, float(confidence)),
            ],
            remove=[(node, EMDB.confidence, None)],
            structural=False,
        )

    def set_value(self, node: URIRef, *, value: float, evidence: float) -> None:
        """Record what a goal or sub-goal link brings the goal above it (its value, in
        [0, 1]) and the evidence behind it: the discounted trials that reached it."""
        self._write(
            add=[
                (node, EMDB.value, min(1.0, max(0.0, float(value)))),
                (node, EMDB.valueEvidence, max(0.0, float(evidence))),
            ],
            remove=[(node, EMDB.value, None), (node, EMDB.valueEvidence, None)],
            structural=False,
        )

    def set_handover(
        self, goal: URIRef, mission: URIRef, *, value: float, evidence: float
    ) -> URIRef:
        """Record a measured link of the lifelong method (an ``emdb:HandOver``): the share
        of ``goal``'s reaches that handed the state over to ``mission``'s C-Nodes, and the
        discounted reaches behind it; written again, the new share replaces the old."""
        node = self.iri("handover", f"{local(goal)}--{local(mission)}")
        self._write(
            add=[
                (node, RDF_TYPE, EMDB.HandOver),
                (node, EMDB.linkFrom, goal),
                (node, EMDB.linkTo, mission),
                (node, EMDB.value, min(1.0, max(0.0, float(value)))),
                (node, EMDB.valueEvidence, max(0.0, float(evidence))),
            ],
            remove=[(node, EMDB.value, None), (node, EMDB.valueEvidence, None)],
            structural=False,
        )
        return node

    def retirement_iri(self, subject: URIRef, ordinal: int) -> URIRef:
        """The stable IRI of the ``ordinal``-th retirement (from 1) of a goal or link."""
        return self.iri("retirement", f"{local(subject)}--{int(ordinal)}")

    def retirements_of(self, subject: URIRef) -> int:
        """How many retirements of a goal or link the memory records, those of the runs it
        was carried from included (the next one's ordinal is one more)."""
        n = 0
        while self.exists(self.retirement_iri(subject, n + 1)):
            n += 1
        return n

    def add_retirement(
        self,
        subject: URIRef,
        *,
        ordinal: int,
        value: float,
        evidence: float,
        iteration: int,
        trial: int,
    ) -> URIRef:
        """Record that a goal or link was retired (an ``emdb:Retirement``): it carries no
        activation from now on, and stays in the memory with the value and evidence that
        retired it. Nothing is removed."""
        node = self.retirement_iri(subject, ordinal)
        self._write(
            [
                (node, RDF_TYPE, EMDB.Retirement),
                (node, EMDB.retires, subject),
                (node, EMDB.value, min(1.0, max(0.0, float(value)))),
                (node, EMDB.valueEvidence, max(0.0, float(evidence))),
                (node, EMDB.createdAtIteration, int(iteration)),
                (node, EMDB.createdAtTrial, int(trial)),
            ],
            structural=False,
        )
        return node

    def end_retirement(self, subject: URIRef, *, ordinal: int, trial: int) -> None:
        """Record that a retired goal or link returned (its value climbed back) at ``trial``."""
        node = self.retirement_iri(subject, ordinal)
        self._write(add=[(node, EMDB.restoredAtTrial, int(trial))], structural=False)

    def containment_iri(self, subset: URIRef, superset: URIRef) -> URIRef:
        """The stable IRI of the estimate that ``subset`` lies inside ``superset``."""
        return self.iri("containment", f"{local(subset)}--in--{local(superset)}")

    def set_containment(
        self, *, subset: URIRef, superset: URIRef, score: float, support: int
    ) -> URIRef:
        """Create or update in place the estimate that ``subset`` lies inside ``superset``."""
        node = self.containment_iri(subset, superset)
        self._write(
            add=[
                (node, RDF_TYPE, EMDB.Containment),
                (node, EMDB.subset, subset),
                (node, EMDB.superset, superset),
                (node, EMDB.score, float(score)),
                (node, EMDB.support, int(support)),
            ],
            remove=[(node, EMDB.score, None), (node, EMDB.support, None)],
            structural=False,
        )
        return node

    def remove_containment(
        self,
        *,
        subset: URIRef,
        superset: URIRef,
        score: float | None = None,
        support: int | None = None,
    ) -> None:
        """Forget the estimate that ``subset`` lies inside ``superset``, if there is one and
        nothing rests on it. An estimate that is the evidence of a sub-goal link or of a
        discarded pair stays (with ``score`` and ``support``, the latest, when given): what
        a link or a discard was decided on is never lost from the graph, and the estimate
        then says how it reads now."""
        node = self.containment_iri(subset, superset)
        if not self.exists(node):
            return
        if not self._referenced(EMDB.evidence, node):
            self._write(remove=[(node, None, None)], structural=False)
        elif score is not None and support is not None:
            self.set_containment(subset=subset, superset=superset, score=score, support=support)
