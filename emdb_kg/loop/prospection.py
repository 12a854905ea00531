"""Bottom-up sub-goal discovery: prospection (paper, section 2.2).

Once a goal and a P-Node are both learned (a P-Node's confidence passed 0.85,
a goal's 0.95), their classes are compared: if one lies inside the other, the
goals of the P-Node's C-Nodes take the goal as a sub-goal. The containment
estimates are written to the graph as ``emdb:Containment`` nodes and the links
are found by the SPARQL query ``ontology/queries/bottom_up_links.rq``, which
also excludes self-links, existing links and loops (by a property path); so
the linking is declarative and the same on every store.

When prospection works (``ProspectionConfig.schedule``), as the authors'
code did around the paper (``docs/reference-loop.md``): a *pass* runs only
when a class newly passes its threshold. It refreshes the containment
estimates of every pair of a learned goal G and a learned P-Node P not yet
decided, and walks those pairs, goals then P-Nodes in the order they were
learned; U is the goal of P's C-Node.

- ``first-pair`` (the default; the code that made the paper's figures): the
  first pair the query offers is recorded and the pass ends; a pair walked
  before it that fails is *discarded* for good (``emdb:DiscardedLink`` in the
  graph, with its reason, the estimate that failed and when; the query
  excludes it, so no other P-Node of U is tested against G again);
- ``every-pair`` (the authors' first working code): as ``first-pair``, but the
  pass records every pair the query offers;
- ``until-empty`` (this project's first reading): no passes and no discards; the
  query is rerun after every new learned class, and the policy adds its first
  row, then looks again, until nothing is left.

With a pass-based schedule the prospection policy has work while recorded
pairs wait, and running it links all of them (a pair that would now close a
loop, because of a link made since it was recorded, is discarded instead).
A goal's confidence counts for prospection as it was last *published*: when
the goal was asked for a reward, that is, active before a step
(``goal_confidence="when-asked"``, the reference; a top-down goal publishes its
P-Node's confidence then), or as it is now (``"live"``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from rdflib import XSD, URIRef
from rdflib import Literal as RDFLiteral

from emdb_kg.errors import ConfigError
from emdb_kg.loop.compiled import MemoryView
from emdb_kg.loop.internal import InternalPolicy, InternalPolicyConfig
from emdb_kg.memory import LongTermMemory
from emdb_kg.memory.vocab import EMDB
from emdb_kg.perception import ClassifierBank, ContainmentConfig, containment_scores

if TYPE_CHECKING:
    from emdb_kg.loop.agent import Agent
    from emdb_kg.loop.learning import Step

Schedule = Literal["first-pair", "every-pair", "until-empty"]
SCHEDULES: tuple[Schedule, ...] = ("first-pair", "every-pair", "until-empty")
GoalConfidence = Literal["when-asked", "live"]

__all__ = [
    "BottomUpLink",
    "Prospection",
    "ProspectionConfig",
    "apply_bottom_up_link",
    "bottom_up_links",
    "refresh_containment",
]


@dataclass(frozen=True)
class ProspectionConfig(InternalPolicyConfig):
    """Prospection's constants (the reference's values)."""

    weight: float | None = 1.0
    """Its activation while a link waits; None turns bottom-up discovery off."""
    min_pnode_confidence: float = 0.85
    """A P-Node takes part in prospection once its confidence passed this."""
    min_goal_confidence: float = 0.95
    """A goal takes part in prospection once its confidence passed this."""
    min_score: float = 1.0
    """The least share of a class's positives the other must accept for a link. The
    reference links only when *every* stored positive is accepted (1.0); 0.9 tolerates
    outliers but, measured, links more broadly (see docs/results/analysis.md)."""
    schedule: Schedule = "first-pair"
    """When passes run and what one records (see the module docstring)."""
    discards: bool = True
    """Whether a pass discards the pairs it walks that fail (pass-based schedules)."""
    goal_confidence: GoalConfidence = "when-asked"
    """A goal's confidence as last published when it was asked for a reward, or live."""
    containment: ContainmentConfig = field(default_factory=ContainmentConfig)
    """How containment between classes is estimated and stored (its ``min_support``
    is also the least support a link's estimate must have)."""

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise ConfigError(
                f"schedule must be one of {', '.join(SCHEDULES)}, not {self.schedule!r}"
            )
        if self.goal_confidence not in ("when-asked", "live"):
            raise ConfigError(
                f"goal_confidence must be 'when-asked' or 'live', not {self.goal_confidence!r}"
            )


def refresh_containment(
    ltm: LongTermMemory,
    bank: ClassifierBank,
    view: MemoryView,
    *,
    goals: list[int],
    pnodes: list[int],
    config: ContainmentConfig,
) -> dict[tuple[URIRef, URIRef], tuple[float, int]]:
    """Estimate containment between the given goals and P-Nodes, both ways, in one batched
    evaluation per direction, and write it to the graph (pairs below the floor removed, but
    for those a link or a discard rests on, which keep their latest score).

    Returns every estimate, stored or not: ``(subset, superset) -> (score, support)``.
    """
    estimates: dict[tuple[URIRef, URIRef], tuple[float, int]] = {}
    if not goals or not pnodes:
        return estimates
    goal_classes, goal_iris = view.goal_class[goals], [view.goals[g] for g in goals]
    pnode_classes, pnode_iris = view.pnode_class[pnodes], [view.pnodes[p] for p in pnodes]
    for sup_cls, sup_iris, sub_cls, sub_iris in (
        (goal_classes, goal_iris, pnode_classes, pnode_iris),
        (pnode_classes, pnode_iris, goal_classes, goal_iris),
    ):
        scores, support = containment_scores(bank, sup_cls, sub_cls, config)
        for a, superset in enumerate(sup_iris):
            for b, subset in enumerate(sub_iris):
                if subset == superset:
                    continue
                estimates[(subset, superset)] = (float(scores[a, b]), int(support[b]))
                if scores[a, b] >= config.floor and support[b] >= config.min_support:
                    ltm.set_containment(
                        subset=subset,
                        superset=superset,
                        score=float(scores[a, b]),
                        support=int(support[b]),
                    )
                else:
                    ltm.remove_containment(
                        subset=subset,
                        superset=superset,
                        score=float(scores[a, b]),
                        support=int(support[b]),
                    )
    return estimates


@dataclass(frozen=True)
class BottomUpLink:
    """One candidate of the bottom-up query: ``goal`` may become a sub-goal of ``upstream``."""

    upstream: URIRef
    goal: URIRef
    pnode: URIRef
    containment: URIRef
    score: float


def bottom_up_links(ltm: LongTermMemory, config: ProspectionConfig) -> list[BottomUpLink]:
    """Run ``bottom_up_links.rq`` with the configured thresholds bound; rows in query order."""
    result = ltm.query(
        "bottom_up_links",
        minScore=RDFLiteral(float(config.min_score), datatype=XSD.double),
        minSupport=RDFLiteral(int(config.containment.min_support)),
    )
    links = []
    for row in result.dicts():
        score = row["score"]
        links.append(
            BottomUpLink(
                upstream=row["upstream"],  # type: ignore[arg-type]
                goal=row["goal"],  # type: ignore[arg-type]
                pnode=row["pnode"],  # type: ignore[arg-type]
                containment=row["containment"],  # type: ignore[arg-type]
                score=float(score.toPython()) if isinstance(score, RDFLiteral) else 0.0,
            )
        )
    return links


def apply_bottom_up_link(
    ltm: LongTermMemory, link: BottomUpLink, *, attenuation: float, iteration: int, trial: int
) -> URIRef:
    """Insert ``goal emdb:subGoalOf upstream`` with its provenance (origin, attenuation,
    evidence)."""
    return ltm.add_subgoal_link(
        link.goal,
        link.upstream,
        origin="bottom-up",
        attenuation=attenuation,
        evidence=link.containment,
        iteration=iteration,
        trial=trial,
    )


@dataclass
class _Marks:
    """Which of a view's P-Nodes and goals prospection has learned, and each goal's published
    confidence (0 until published), by the view's positions."""

    view: MemoryView
    pnode_learned: np.ndarray
    goal_learned: np.ndarray
    goal_published: np.ndarray


class Prospection(InternalPolicy):
    """Links goals bottom-up from containment (see the module docstring)."""

    name = "prospection"
    config: ProspectionConfig

    def __init__(self, config: ProspectionConfig) -> None:
        super().__init__(config)
        self.learned: set[URIRef] = set()
        self.learned_goals: list[URIRef] = []
        self.learned_pnodes: list[URIRef] = []
        self.links_pending = False
        self.pending: list[tuple[URIRef, URIRef, URIRef]] = []  # (upstream, goal, evidence)
        self.published: dict[URIRef, float] = {}  # a goal's confidence when last asked
        self._marks: _Marks | None = None  # learned and published, as arrays of one view

    def _marks_of(self, view: MemoryView) -> _Marks:
        """``learned`` and ``published`` as arrays aligned with ``view`` (rebuilt only when
        the view or the learned set changes), so an iteration's scan is vectorised."""
        marks = self._marks
        if marks is None or marks.view is not view:
            marks = self._marks = _Marks(
                view,
                np.array([p in self.learned for p in view.pnodes], dtype=bool),
                np.array([g in self.learned for g in view.goals], dtype=bool),
                np.array([self.published.get(g, 0.0) for g in view.goals], dtype=np.float64),
            )
        return marks

    @property
    def _passes(self) -> bool:
        return self.config.schedule != "until-empty"

    def has_work(self, agent: Agent) -> bool:
        """Recorded pairs wait to be linked (until-empty: the query had rows)."""
        return bool(self.pending) if self._passes else self.links_pending

    def run(self, agent: Agent) -> str | None:
        """Link what waits (see the module docstring)."""
        if self._passes:
            self._link_pending(agent)
            return None
        links = bottom_up_links(agent.ltm, self.config)
        if links:
            apply_bottom_up_link(
                agent.ltm,
                links[0],
                attenuation=agent.config.attenuation,
                iteration=agent.iteration,
                trial=agent.trial,
            )
            links = bottom_up_links(agent.ltm, self.config)
        self.links_pending = bool(links)
        return None

    def _link_pending(self, agent: Agent) -> None:
        """Link every recorded pair, in the order recorded; discard one that would loop."""
        ltm = agent.ltm
        for upstream, goal, evidence in self.pending:
            agent.refresh_view()
            view = agent.view
            if _reaches(view, view.goal_pos[upstream], view.goal_pos[goal]):
                if self.config.discards:
                    ltm.add_discarded_link(
                        goal,
                        upstream,
                        reason="would-loop",
                        score=_score_of(ltm, evidence),
                        evidence=evidence,
                        iteration=agent.iteration,
                        trial=agent.trial,
                    )
                continue
            ltm.add_subgoal_link(
                goal,
                upstream,
                origin="bottom-up",
                attenuation=agent.config.attenuation,
                evidence=evidence,
                iteration=agent.iteration,
                trial=agent.trial,
            )
        self.pending = []

    def observe(self, agent: Agent, step: Step) -> None:
        """Goals asked for a reward (active before the step) publish their confidence; a
        top-down goal publishes its P-Node's."""
        if not self.enabled or self.config.goal_confidence != "when-asked":
            return
        view = agent.view
        active = np.flatnonzero(step.goals_before > agent.config.activation_threshold)
        if active.size:
            confidence = agent.bank.confidence()
            marks = self._marks_of(view)
            for g in map(int, active):
                value = float(confidence[view.goal_class[g]])
                self.published[view.goals[g]] = marks.goal_published[g] = value

    def after_learning(self, agent: Agent) -> None:
        """A P-Node or a goal newly passing its threshold joins prospection: a pass (or,
        until-empty, a refresh against the learned classes of the other kind and the query
        rerun)."""
        if not self.enabled:
            return
        cfg = self.config
        agent.refresh_view()
        view = agent.view
        confidence = agent.bank.confidence()
        marks = self._marks_of(view)
        newly: list[tuple[URIRef, float, bool]] = []
        pnode_confidence = confidence[view.pnode_class]
        passing = (pnode_confidence > cfg.min_pnode_confidence) & ~marks.pnode_learned
        for p in np.flatnonzero(passing):
            newly.append((view.pnodes[p], float(pnode_confidence[p]), False))
        # a goal with a class of its own reads it (it changes only when the goal is asked);
        # one without, when-asked, reads what its P-Node published when it was last asked
        goal_confidence = confidence[view.goal_class]
        if cfg.goal_confidence != "live":
            borrowed = ~view.goal_own_class
            goal_confidence[borrowed] = marks.goal_published[borrowed]
        passing = (goal_confidence > cfg.min_goal_confidence) & ~marks.goal_learned
        for g in np.flatnonzero(passing):
            newly.append((view.goals[g], float(goal_confidence[g]), True))
        if not newly:
            return
        self._marks = None
        for iri, conf, is_goal in newly:
            self.learned.add(iri)
            (self.learned_goals if is_goal else self.learned_pnodes).append(iri)
            agent.ltm.mark_learned(iri, iteration=agent.iteration, confidence=conf)
        agent.refresh_view()
        if self._passes:
            for _ in newly:
                self._pass(agent)
            return
        view = agent.view
        goals = [view.goal_pos[g] for g in self.learned_goals]
        pnodes = [view.pnode_pos[p] for p in self.learned_pnodes]
        for iri, _, is_goal in newly:
            refresh_containment(
                agent.ltm,
                agent.bank,
                view,
                goals=[view.goal_pos[iri]] if is_goal else goals,
                pnodes=pnodes if is_goal else [view.pnode_pos[iri]],
                config=cfg.containment,
            )
        self.links_pending = bool(bottom_up_links(agent.ltm, cfg))

    def _pass(self, agent: Agent) -> None:
        """One pass: refresh the estimates of the undecided pairs, walk them, record the
        query's first (or every) pair, discard those that fail before it."""
        cfg = self.config
        ltm = agent.ltm
        view = agent.view
        decided = _decided(ltm) | {(u, g) for u, g, _ in self.pending}
        walk: list[tuple[int, int, int]] = []  # (goal, pnode, upstream) positions
        for goal in self.learned_goals:
            g = view.goal_pos[goal]
            for pnode in self.learned_pnodes:
                p = view.pnode_pos[pnode]
                u = int(view.pnode_goal[p])
                if u < 0 or u == g or (view.goals[u], goal) in decided:
                    continue
                walk.append((g, p, u))
        if not walk:
            return
        estimates = refresh_containment(
            ltm,
            agent.bank,
            view,
            goals=sorted({g for g, _, _ in walk}),
            pnodes=sorted({p for _, p, _ in walk}),
            config=cfg.containment,
        )
        offered = {
            (link.goal, link.pnode, link.upstream): link for link in bottom_up_links(ltm, cfg)
        }
        agent.refresh_view()
        view = agent.view
        for g, p, u in walk:
            goal, pnode, upstream = view.goals[g], view.pnodes[p], view.goals[u]
            if (upstream, goal) in decided:
                continue  # decided earlier in this pass (another P-Node of the same goal)
            link = offered.get((goal, pnode, upstream))
            if link is not None:
                self.pending.append((upstream, goal, link.containment))
                decided.add((upstream, goal))
                if cfg.schedule == "first-pair":
                    return
                continue
            if cfg.discards:
                self._discard(agent, estimates, g, p, u)
                decided.add((upstream, goal))

    def _discard(
        self,
        agent: Agent,
        estimates: dict[tuple[URIRef, URIRef], tuple[float, int]],
        g: int,
        p: int,
        u: int,
    ) -> None:
        """Discard (U, G) for good, saying why: not contained, already linked, or a loop."""
        cfg = self.config
        view = agent.view
        goal, pnode, upstream = view.goals[g], view.pnodes[p], view.goals[u]
        (inside, n_in), (around, n_around) = (
            estimates.get((pnode, goal), (0.0, 0)),
            estimates.get((goal, pnode), (0.0, 0)),
        )
        support = cfg.containment.min_support
        contained = (inside >= cfg.min_score and n_in >= support) or (
            around >= cfg.min_score and n_around >= support
        )
        subset, superset = (pnode, goal) if inside >= around else (goal, pnode)
        best, stored = max(inside, around), agent.ltm.containment_iri(subset, superset)
        if not contained:
            reason = "not-contained"
        elif any(parent == u for parent, _ in view.goal_parents[g]):
            reason = "already-linked"
        else:
            reason = "would-loop"
        agent.ltm.add_discarded_link(
            goal,
            upstream,
            reason=reason,
            score=best,
            evidence=stored if agent.ltm.exists(stored) else None,
            iteration=agent.iteration,
            trial=agent.trial,
        )

    def adopt(self, agent: Agent) -> None:
        """The classes an earlier run marked learned stay learned (its discards are in the
        graph)."""
        view = agent.view
        for row in agent.ltm.query("learned_classes").dicts():
            node = row["node"]
            if isinstance(node, URIRef) and node not in self.learned:
                self._marks = None
                self.learned.add(node)
                (self.learned_goals if node in view.goal_pos else self.learned_pnodes).append(node)

    def state_dict(self) -> dict[str, Any]:
        """The learned classes in the order they joined, the pairs waiting, the published
        confidences (the discards live in the graph)."""
        return {
            "learned_goals": [str(x) for x in self.learned_goals],
            "learned_pnodes": [str(x) for x in self.learned_pnodes],
            "links_pending": self.links_pending,
            "pending": [[str(x) for x in entry] for entry in self.pending],
            "published": {str(k): v for k, v in self.published.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict`."""
        self.learned_goals = [URIRef(x) for x in state["learned_goals"]]
        self.learned_pnodes = [URIRef(x) for x in state["learned_pnodes"]]
        self.learned = set(self.learned_goals) | set(self.learned_pnodes)
        self.links_pending = bool(state["links_pending"])
        self.pending = [(URIRef(u), URIRef(g), URIRef(e)) for u, g, e in state["pending"]]
        self.published = {URIRef(k): float(v) for k, v in state["published"].items()}
        self._marks = None


def _decided(ltm: LongTermMemory) -> set[tuple[URIRef, URIRef]]:
    """(upstream, goal) pairs prospection decided already: discarded, or linked bottom-up."""
    pairs: set[tuple[URIRef, URIRef]] = set()
    for row in ltm.query("discarded_links").dicts():
        pairs.add((row["upstream"], row["goal"]))  # type: ignore[arg-type]
    for row in ltm.query("goal_tree").dicts():
        if row["origin"] == EMDB.BottomUp:
            pairs.add((row["parent"], row["child"]))  # type: ignore[arg-type]
    return pairs


def _reaches(view: MemoryView, start: int, target: int) -> bool:
    """Whether goal ``start`` is ``target`` or lies below it (``start subGoalOf* target``)."""
    seen, frontier = {start}, [start]
    while frontier:
        g = frontier.pop()
        if g == target:
            return True
        for parent, _ in view.goal_parents[g]:
            if parent not in seen:
                seen.add(parent)
                frontier.append(parent)
    return False


def _score_of(ltm: LongTermMemory, containment: URIRef) -> float:
    """The stored score of a containment estimate (0 if it is gone)."""
    value = ltm.graph.value(containment, EMDB.score)
    return float(value.toPython()) if isinstance(value, RDFLiteral) else 0.0
