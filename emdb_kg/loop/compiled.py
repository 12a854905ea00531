"""A compiled view of the long-term memory's structure, for the per-iteration path.

The RDF graph is the single source of truth for which goals, P-Nodes and
C-Nodes exist and how they link; but the cognitive loop runs thousands of
iterations and must not query SPARQL in each. :func:`compile_memory` reads
the structure once through named queries (``goal_structure``, ``goal_tree``,
``pnodes``, ``cnodes``) into index maps and numpy arrays; the loop rebuilds it
only when the memory's ``structure_version`` says the structure changed (a
confidence, a learned mark or a containment estimate written does not).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from rdflib import Literal, URIRef
from rdflib.term import Node

from emdb_kg.errors import EmdbError
from emdb_kg.memory import LongTermMemory

__all__ = ["MemoryView", "compile_memory", "local_name"]


def local_name(iri: Node | None) -> str:
    """The last segment of an IRI (``.../policy/pick_fruit`` -> ``pick_fruit``)."""
    return "" if iri is None else str(iri).rstrip("/").rsplit("/", 1)[-1].rsplit("#", 1)[-1]


def _iri(term: Node | None) -> URIRef:
    """A query cell that must hold an IRI."""
    if not isinstance(term, URIRef):
        raise EmdbError(f"expected an IRI in the memory's structure, found {term!r}")
    return term


def _int(term: Node | None, default: int = -1) -> int:
    return int(term.toPython()) if isinstance(term, Literal) else default


@dataclass
class MemoryView:
    """The structure of a memory as positions and arrays (goals, P-Nodes, C-Nodes)."""

    version: int
    goals: list[URIRef] = field(default_factory=list)
    goal_origin: list[URIRef] = field(default_factory=list)
    goal_own_class: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    goal_class: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    goal_drive: list[str | None] = field(default_factory=list)
    drive_goals: list[tuple[int, str]] = field(default_factory=list)
    """(position, drive) of every goal a drive feeds directly, in goal order."""
    goal_effect: list[int | None] = field(default_factory=list)
    effect_goals: list[tuple[int, int]] = field(default_factory=list)
    """(position, dimension) of every environment-effect goal, in goal order."""
    goal_derived: list[int | None] = field(default_factory=list)
    goal_depth: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    goal_parents: list[list[tuple[int, float]]] = field(default_factory=list)
    order: list[int] = field(default_factory=list)
    pnodes: list[URIRef] = field(default_factory=list)
    pnode_class: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    pnode_goal: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    pnode_linked: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    cnodes: list[URIRef] = field(default_factory=list)
    cnode_goal: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    cnode_pnode: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    cnode_policy: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    cnode_class: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    """Every C-Node's P-Node's class (``pnode_class[cnode_pnode]``, read every iteration)."""
    goal_pos: dict[URIRef, int] = field(default_factory=dict)
    pnode_pos: dict[URIRef, int] = field(default_factory=dict)

    def goals_of_drive(self, drive: str) -> list[int]:
        """Positions of the goals fed directly by the drive named ``drive``."""
        return [g for g, d in self.drive_goals if d == drive]


def compile_memory(ltm: LongTermMemory, policies: list[str]) -> MemoryView:
    """Read the structure of ``ltm`` into a :class:`MemoryView`.

    ``policies`` gives the order of the domain policies (their positions are
    the values of ``cnode_policy``).
    """
    view = MemoryView(version=ltm.structure_version)
    goal_rows = ltm.query("goal_structure").dicts()
    view.goals = [_iri(row["goal"]) for row in goal_rows]
    view.goal_pos = {g: i for i, g in enumerate(view.goals)}
    pnode_rows = ltm.query("pnodes").dicts()
    view.pnodes = [_iri(row["pnode"]) for row in pnode_rows]
    view.pnode_pos = {p: i for i, p in enumerate(view.pnodes)}
    view.pnode_class = np.array([_int(r["classIndex"]) for r in pnode_rows], dtype=np.int64)

    n = len(view.goals)
    view.goal_origin = [_iri(row["origin"]) for row in goal_rows]
    own = np.array([_int(r["classIndex"]) for r in goal_rows], dtype=np.int64)
    view.goal_own_class = own >= 0
    view.goal_drive = [local_name(r["drive"]) or None for r in goal_rows]
    view.drive_goals = [(g, d) for g, d in enumerate(view.goal_drive) if d is not None]
    view.goal_effect = [
        None if r["effectDimension"] is None else _int(r["effectDimension"]) for r in goal_rows
    ]
    view.effect_goals = [(g, d) for g, d in enumerate(view.goal_effect) if d is not None]
    view.goal_derived = [
        None if r["derivedFrom"] is None else view.pnode_pos.get(_iri(r["derivedFrom"]))
        for r in goal_rows
    ]
    classes = own.copy()
    for g, p in enumerate(view.goal_derived):
        if p is not None and own[g] < 0:  # a goal's own class (a kept meaning) comes first
            classes[g] = view.pnode_class[p]
    if np.any(classes < 0):
        bad = view.goals[int(np.flatnonzero(classes < 0)[0])]
        raise EmdbError(f"goal {bad} has neither a class nor a P-Node it derives from")
    view.goal_class = classes
    view.goal_depth = np.array([max(0, _int(r["chainDepth"], 0)) for r in goal_rows], np.int64)

    view.goal_parents = [[] for _ in range(n)]
    for row in ltm.query("goal_tree").dicts():
        child = view.goal_pos.get(_iri(row["child"]))
        parent = view.goal_pos.get(_iri(row["parent"]))
        if child is None or parent is None:
            continue
        att = row["attenuation"]
        view.goal_parents[child].append(
            (parent, float(att.toPython()) if isinstance(att, Literal) else 1.0)
        )
    view.order = _topological(view.goal_parents)

    cnode_rows = ltm.query("cnodes").dicts()
    policy_pos = {name: i for i, name in enumerate(policies)}
    view.cnodes = [_iri(row["cnode"]) for row in cnode_rows]
    view.cnode_goal = np.array([view.goal_pos[_iri(r["goal"])] for r in cnode_rows], np.int64)
    view.cnode_pnode = np.array([view.pnode_pos[_iri(r["pnode"])] for r in cnode_rows], np.int64)
    view.cnode_policy = np.array(
        [policy_pos[local_name(r["policy"])] for r in cnode_rows], np.int64
    )
    view.cnode_class = view.pnode_class[view.cnode_pnode]
    view.pnode_goal = np.full(len(view.pnodes), -1, np.int64)
    view.pnode_goal[view.cnode_pnode] = view.cnode_goal
    view.pnode_linked = np.zeros(len(view.pnodes), bool)
    for p in view.goal_derived:
        if p is not None:
            view.pnode_linked[p] = True
    return view


def _topological(parents: list[list[tuple[int, float]]]) -> list[int]:
    """Goal positions with every upstream goal before its sub-goals (Kahn's algorithm)."""
    n = len(parents)
    children: list[list[int]] = [[] for _ in range(n)]
    waiting = [len(p) for p in parents]
    for child, ups in enumerate(parents):
        for parent, _ in ups:
            children[parent].append(child)
    ready = deque(g for g in range(n) if waiting[g] == 0)
    order: list[int] = []
    while ready:
        g = ready.popleft()
        order.append(g)
        for child in children[g]:
            waiting[child] -= 1
            if waiting[child] == 0:
                ready.append(child)
    if len(order) != n:
        raise EmdbError("the sub-goal links of this memory form a loop")
    return order
