"""Bottom-up links by SPARQL, top-down candidates, and the cascade of activation."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rdflib import URIRef

from emdb_kg.config import preset
from emdb_kg.loop.agent import Agent
from emdb_kg.loop.compiled import compile_memory
from emdb_kg.loop.prospection import apply_bottom_up_link, bottom_up_links
from emdb_kg.loop.topdown import topdown_eligible
from emdb_kg.memory import LongTermMemory
from emdb_kg.memory.vocab import EMDB
from sim.fruit_shop import POLICIES
from tests.helpers import fruit_shop_agent

CONFIG = preset("combined")


@dataclass(frozen=True)
class Scenario:
    """A random memory for prospection: goals, P-Nodes, C-Nodes, links, containments."""

    goals: int
    pnodes: int
    cnodes: list[tuple[int, int]]  # (pnode, goal)
    links: list[tuple[int, int]]  # (child, parent), child > parent: no loop to start with
    learned_goals: list[int]
    learned_pnodes: list[int]
    containments: list[tuple[bool, int, int, float, int]]  # (pnode inside goal?, p, g, score, n)
    discards: tuple[tuple[int, int], ...] = ()  # (goal, upstream)


@st.composite
def scenarios(draw: st.DrawFn) -> Scenario:
    """Draw a random prospection scenario with random containment estimates."""
    n_goals = draw(st.integers(2, 7))
    n_pnodes = draw(st.integers(1, 6))
    cnodes = [(p, draw(st.integers(0, n_goals - 1))) for p in range(n_pnodes)]
    pairs = [(c, p) for c in range(n_goals) for p in range(c)]
    links = draw(st.lists(st.sampled_from(pairs), unique=True, max_size=5))
    learned_goals = draw(st.lists(st.integers(0, n_goals - 1), unique=True))
    learned_pnodes = draw(st.lists(st.integers(0, n_pnodes - 1), unique=True))
    containments = draw(
        st.lists(
            st.tuples(
                st.booleans(),
                st.integers(0, n_pnodes - 1),
                st.integers(0, n_goals - 1),
                st.sampled_from([0.5, 0.85, 0.9, 0.95, 1.0]),
                st.integers(1, 50),
            ),
            unique_by=lambda t: (t[0], t[1], t[2]),
            max_size=12,
        )
    )
    ordered = [(g, u) for g in range(n_goals) for u in range(n_goals) if g != u]
    discards = draw(st.lists(st.sampled_from(ordered), unique=True, max_size=4))
    return Scenario(
        n_goals, n_pnodes, cnodes, links, learned_goals, learned_pnodes, containments,
        tuple(discards),
    )  # fmt: skip


def build(
    s: Scenario, backend: str = "oxigraph"
) -> tuple[LongTermMemory, list[URIRef], list[URIRef]]:
    """Write a scenario into a memory."""
    ltm = LongTermMemory(backend, run_id="prospect")
    policy = ltm.add_policy("pick_fruit")
    world = ltm.add_world_model("fruit_shop")
    goals = [ltm.add_goal(f"G{i}", label=f"g{i}", origin="mission") for i in range(s.goals)]
    pnodes = [ltm.add_pnode(f"P{i}", class_index=i) for i in range(s.pnodes)]
    for i, (p, g) in enumerate(s.cnodes):
        ltm.add_cnode(f"C{i}", goal=goals[g], pnode=pnodes[p], policy=policy, world_model=world)
    for child, parent in s.links:
        ltm.add_subgoal_link(goals[child], goals[parent], origin="top-down")
    for order, g in enumerate(s.learned_goals):
        ltm.mark_learned(goals[g], iteration=order, confidence=0.96)
    for order, p in enumerate(s.learned_pnodes):
        ltm.mark_learned(pnodes[p], iteration=order, confidence=0.9)
    for inside, p, g, score, support in s.containments:
        sub, sup = (pnodes[p], goals[g]) if inside else (goals[g], pnodes[p])
        ltm.set_containment(subset=sub, superset=sup, score=score, support=support)
    for g, u in s.discards:
        ltm.add_discarded_link(goals[g], goals[u], reason="not-contained", score=0.5, iteration=3)
    return ltm, goals, pnodes


def _reaches(edges: set[tuple[URIRef, URIRef]], start: URIRef, target: URIRef) -> bool:
    """Whether ``start subGoalOf+ target`` holds in ``edges``."""
    frontier, seen = [start], set()
    while frontier:
        node = frontier.pop()
        for child, parent in edges:
            if child == node and parent not in seen:
                if parent == target:
                    return True
                seen.add(parent)
                frontier.append(parent)
    return False


def python_links(ltm: LongTermMemory) -> set[tuple[URIRef, URIRef, URIRef, URIRef]]:
    """The bottom-up rule in plain Python over the graph's triples (the reference for the query)."""
    g = ltm.graph
    learned = set(g.subjects(EMDB.learnedAtIteration, None))
    goals = {x for x in g.subjects(None, EMDB.Goal)} & learned
    pnodes = {x for x in g.subjects(None, EMDB.PNode)} & learned
    edges = {(c, p) for c, p in g.subject_objects(EMDB.subGoalOf)}
    discarded = {
        (g.value(d, EMDB.linkFrom), g.value(d, EMDB.linkTo))
        for d in g.subjects(None, EMDB.DiscardedLink)
    }
    upstream: dict[URIRef, set[URIRef]] = {}
    for cnode in g.subjects(EMDB.hasPNode, None):
        upstream.setdefault(g.value(cnode, EMDB.hasPNode), set()).add(g.value(cnode, EMDB.hasGoal))
    found = set()
    for c in g.subjects(None, EMDB.Containment):
        sub, sup = g.value(c, EMDB.subset), g.value(c, EMDB.superset)
        score = float(g.value(c, EMDB.score).toPython())
        support = int(g.value(c, EMDB.support).toPython())
        if (
            score < CONFIG.prospection.min_score
            or support < CONFIG.prospection.containment.min_support
        ):
            continue
        for goal, pnode in ((sup, sub), (sub, sup)):
            if goal not in goals or pnode not in pnodes:
                continue
            for up in upstream.get(pnode, set()):
                if up == goal or (goal, up) in edges or _reaches(edges, up, goal):
                    continue
                if (goal, up) in discarded:
                    continue
                found.add((up, goal, pnode, c))
    return found


def _apply_all(ltm: LongTermMemory) -> int:
    """Apply bottom-up links one at a time, re-querying after each, until none is left."""
    added = 0
    while links := bottom_up_links(ltm, CONFIG.prospection):
        apply_bottom_up_link(ltm, links[0], attenuation=0.7, iteration=0, trial=0)
        added += 1
        assert added < 100, "prospection did not terminate"
    return added


def _acyclic(ltm: LongTermMemory) -> bool:
    edges = set(ltm.graph.subject_objects(EMDB.subGoalOf))
    return not any(_reaches(edges, c, c) for c, _ in edges)  # type: ignore[arg-type]


@given(s=scenarios())
def test_query_gives_exactly_the_plain_python_links(s: Scenario) -> None:
    """The SPARQL rule and a plain-Python implementation of it give the same candidates."""
    for backend in ("oxigraph", "memory"):
        ltm, _, _ = build(s, backend)
        rows = {
            (link.upstream, link.goal, link.pnode, link.containment)
            for link in bottom_up_links(ltm, CONFIG.prospection)
        }
        assert rows == python_links(ltm)


@given(s=scenarios())
def test_a_discarded_pair_is_never_linked(s: Scenario) -> None:
    """However prospection goes on, a pair it discarded never becomes a sub-goal link."""
    ltm, goals, _ = build(s)
    _apply_all(ltm)
    for g, u in s.discards:
        assert (goals[g], EMDB.subGoalOf, goals[u]) not in ltm.graph or (g, u) in s.links
    assert ltm.validate().conforms


@given(s=scenarios())
def test_applying_links_never_loops_nor_self_links(s: Scenario) -> None:
    """Applying every bottom-up link leaves subGoalOf acyclic and with no self-link."""
    ltm, _, _ = build(s)
    _apply_all(ltm)
    assert _acyclic(ltm)
    assert not any(c == p for c, p in ltm.graph.subject_objects(EMDB.subGoalOf))
    assert ltm.validate().conforms


@given(s=scenarios())
def test_bottom_up_is_idempotent(s: Scenario) -> None:
    """Once the links are in, running prospection again adds nothing."""
    ltm, _, _ = build(s)
    _apply_all(ltm)
    size = len(ltm)
    assert bottom_up_links(ltm, CONFIG.prospection) == []
    assert _apply_all(ltm) == 0
    assert len(ltm) == size


def test_bottom_up_link_carries_its_evidence() -> None:
    """A bottom-up link records origin BottomUp, attenuation 0.7 and the containment behind it."""
    s = Scenario(2, 1, [(0, 0)], [], [1], [0], [(True, 0, 1, 1.0, 10)])
    ltm, goals, pnodes = build(s)
    (link,) = bottom_up_links(ltm, CONFIG.prospection)
    assert (link.upstream, link.goal) == (goals[0], goals[1])
    node = apply_bottom_up_link(ltm, link, attenuation=0.7, iteration=7, trial=2)
    assert (goals[1], EMDB.subGoalOf, goals[0]) in ltm.graph
    assert ltm.graph.value(node, EMDB.origin) == EMDB.BottomUp
    assert float(ltm.graph.value(node, EMDB.attenuation).toPython()) == 0.7  # type: ignore[union-attr]
    assert ltm.graph.value(node, EMDB.evidence) == ltm.containment_iri(pnodes[0], goals[1])


def test_low_score_or_unlearned_gives_no_link() -> None:
    """A containment below the score, or a class not yet learned, gives no candidate."""
    low = Scenario(2, 1, [(0, 0)], [], [1], [0], [(True, 0, 1, 0.95, 10)])
    assert bottom_up_links(build(low)[0], CONFIG.prospection) == []
    unlearned = Scenario(2, 1, [(0, 0)], [], [], [0], [(True, 0, 1, 1.0, 10)])
    assert bottom_up_links(build(unlearned)[0], CONFIG.prospection) == []


def test_loop_is_refused() -> None:
    """A link that would close a loop (the upstream goal already below the goal) is refused."""
    # G0 is already a sub-goal of G1; P0 (a P-Node of G0) lies inside G1.
    s = Scenario(2, 1, [(0, 0)], [(0, 1)], [1], [0], [(True, 0, 1, 1.0, 10)])
    assert bottom_up_links(build(s)[0], CONFIG.prospection) == []


def _chain_agent(depth: int) -> tuple[Agent, list[URIRef]]:
    """An agent whose memory holds the classify goal and a chain of sub-goals below it."""
    agent = fruit_shop_agent(CONFIG)
    ltm = agent.ltm
    top = agent.new_mission_goal("classify", np.zeros(10))
    chain = [top]
    for i in range(depth):
        k = agent.bank.add_class()
        pnode = ltm.add_pnode(f"Q{i}", class_index=k)
        ltm.add_cnode(
            f"D{i}",
            goal=chain[-1],
            pnode=pnode,
            policy=ltm.iri("policy", POLICIES[0]),
            world_model=ltm.iri("world-model", "fruit_shop"),
        )
        goal = ltm.add_goal(f"T{i}", label=f"t{i}", origin="top-down", derived_from=pnode)
        ltm.add_subgoal_link(goal, chain[-1], origin="top-down")
        chain.append(goal)
    agent.refresh_view()
    return agent, chain


@pytest.mark.parametrize("depth", [1, 3, 6])
def test_cascade_is_strictly_attenuated_down_a_chain(depth: int) -> None:
    """Down a chain of sub-goals each goal's activation is strictly below its upstream goal's."""
    agent, chain = _chain_agent(depth)
    acts = agent.goal_activations()
    values = [acts[agent.view.goal_pos[g]] for g in chain]
    assert values[0] == pytest.approx(1.0)
    for upstream, below in itertools.pairwise(values):
        assert below < upstream
        assert below == pytest.approx(0.7 * upstream)


def test_topdown_depth_limit() -> None:
    """With chains limited to depth 1, P-Nodes of a top-down goal's C-Nodes are not eligible."""
    agent, _ = _chain_agent(2)
    view = compile_memory(agent.ltm, list(POLICIES))
    eligible = topdown_eligible(view, CONFIG.internal_effectance.max_chain_depth)
    depth_of_goal = view.goal_depth[view.pnode_goal]
    assert not eligible[depth_of_goal >= 1].any()
    unlimited = topdown_eligible(view, None)
    assert unlimited.sum() >= eligible.sum()


class _StubAgent:
    """What a prospection pass reads of an agent: its memory, view, bank and clock."""

    def __init__(self, ltm: LongTermMemory, bank: object) -> None:
        self.ltm, self.bank = ltm, bank
        self.iteration, self.trial = 42, 7
        self.config = CONFIG
        self.view = compile_memory(ltm, ["pick_fruit"])

    def refresh_view(self) -> None:
        if self.view.version != self.ltm.structure_version:
            self.view = compile_memory(self.ltm, ["pick_fruit"])


def _pass_world(
    monkeypatch: pytest.MonkeyPatch, contained: set[tuple[int, int]]
) -> tuple[_StubAgent, list[URIRef], list[URIRef]]:
    """Goals G0 (upstream of P0's and P1's C-Nodes), G1 and G2 learned, P0 and P1 learned;
    containment scores 1.0 for the (goal, pnode) pairs in ``contained``, else 0.3."""
    from emdb_kg.loop import prospection

    ltm = LongTermMemory(run_id="pass")
    policy = ltm.add_policy("pick_fruit")
    world = ltm.add_world_model("fruit_shop")
    goals = [
        ltm.add_goal(f"G{i}", label=f"g{i}", origin="mission", class_index=i) for i in range(3)
    ]
    pnodes = [ltm.add_pnode(f"P{i}", class_index=3 + i) for i in range(2)]
    ltm.add_cnode("C0", goal=goals[0], pnode=pnodes[0], policy=policy, world_model=world)
    ltm.add_cnode("C1", goal=goals[1], pnode=pnodes[1], policy=policy, world_model=world)
    for order, node in enumerate([*goals, *pnodes]):
        ltm.mark_learned(node, iteration=order, confidence=0.99)

    def scores(bank: object, sup: np.ndarray, sub: np.ndarray, config: object) -> tuple:
        out = np.full((len(sup), len(sub)), 0.3)
        for a, s in enumerate(sup):
            for b, t in enumerate(sub):
                if (int(s), int(t) - 3) in contained or (int(t), int(s) - 3) in contained:
                    out[a, b] = 1.0
        return out, np.full(len(sub), 20)

    monkeypatch.setattr(prospection, "containment_scores", scores)
    agent = _StubAgent(ltm, bank=None)
    return agent, goals, pnodes


def test_first_pair_pass_records_one_pair_and_discards_those_before(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A first-pair pass walks goals then P-Nodes in learned order: the pairs that fail before
    the first contained one are discarded, that one is recorded, the rest wait; the policy
    links what was recorded, and a later pass never tests a discarded pair again."""
    from emdb_kg.loop.prospection import Prospection

    agent, goals, pnodes = _pass_world(monkeypatch, contained={(2, 0), (2, 1)})
    plugin = Prospection(CONFIG.prospection)
    plugin.learned_goals, plugin.learned_pnodes = list(goals), list(pnodes)
    plugin._pass(agent)  # type: ignore[arg-type]
    discarded = {(r["goal"], r["upstream"]) for r in agent.ltm.query("discarded_links").values()}
    # G0 x P1 (U = G1) fails, G1 x P0 (U = G0) fails; G2 x P0 is the first contained pair
    assert discarded == {(str(goals[0]), str(goals[1])), (str(goals[1]), str(goals[0]))}
    assert [(u, g) for u, g, _ in plugin.pending] == [(goals[0], goals[2])]
    assert plugin.has_work(agent)  # type: ignore[arg-type]
    plugin.run(agent)  # type: ignore[arg-type]
    assert (goals[2], EMDB.subGoalOf, goals[0]) in agent.ltm.graph
    assert not plugin.pending
    plugin._pass(agent)  # type: ignore[arg-type]  # now G2 x P1 (U = G1) is recorded
    assert [(u, g) for u, g, _ in plugin.pending] == [(goals[1], goals[2])]
    again = {(r["goal"], r["upstream"]) for r in agent.ltm.query("discarded_links").values()}
    assert again == discarded
    assert agent.ltm.validate().conforms


def test_every_pair_pass_records_every_contained_pair(monkeypatch: pytest.MonkeyPatch) -> None:
    """An every-pair pass records all the contained pairs it walks in one go."""
    import dataclasses as dc

    from emdb_kg.loop.prospection import Prospection

    agent, goals, pnodes = _pass_world(monkeypatch, contained={(2, 0), (2, 1)})
    plugin = Prospection(dc.replace(CONFIG.prospection, schedule="every-pair"))
    plugin.learned_goals, plugin.learned_pnodes = list(goals), list(pnodes)
    plugin._pass(agent)  # type: ignore[arg-type]
    assert [(u, g) for u, g, _ in plugin.pending] == [(goals[0], goals[2]), (goals[1], goals[2])]
