"""The lifelong method's values: links valued from the trials, retirement, fading, exploitation.

The rules of :mod:`emdb_kg.loop.value` are pinned on an agent whose memory is built by
hand (a parent goal, a top-down sub-goal under it) and whose trials are told to the value
module step by step, so that each rule is checked on the histories that define it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rdflib import URIRef

from emdb_kg.config import (
    ABLATIONS,
    METHODS,
    PAPER_METHODS,
    VALUE_MECHANISMS,
    MethodConfig,
    load_config,
    preset,
)
from emdb_kg.loop import learning
from emdb_kg.loop import value as value_module
from emdb_kg.loop.agent import Agent
from emdb_kg.loop.effectance import ExternalEffectance
from emdb_kg.loop.learning import Step
from emdb_kg.loop.value import GoalValues, ValueConfig, held_share, link_value
from emdb_kg.memory.vocab import EMDB
from emdb_kg.runs.experiments import run_one
from tests.helpers import fruit_shop_agent

HAND = 7  # a fruit-shop perception that jumps by one (the left hand closing on a fruit)


def _agent(**mechanisms: bool) -> tuple[Agent, GoalValues, int, int]:
    """An agent with an effect goal (the parent) and a top-down sub-goal of it (the child)."""
    config = preset("combined").replace(value=ValueConfig(**mechanisms))
    agent = fruit_shop_agent(config, trials=100)
    parent = agent.new_goal(
        "hand closed", origin="environment-effect", own_class=True, effect_dimension=HAND
    )
    k = agent.bank.add_class()
    pnode = agent.ltm.add_pnode(agent._name("pnode"), class_index=k)
    child = agent.new_goal("reach P1", origin="top-down", derived_from=pnode, chain_depth=1)
    agent.ltm.add_subgoal_link(child, parent, origin="top-down", attenuation=0.7)
    agent.refresh_view()
    assert agent.values is not None
    values = agent.values
    values.layout(agent)
    return agent, values, agent.view.goal_pos[parent], agent.view.goal_pos[child]


def _trial(agent: Agent, values: GoalValues, steps: list[list[int]]) -> None:
    """One trial whose steps rewarded the given goal positions, then the mission (so that
    every goal serves the mission: only the link's own evidence is under test), its end."""
    for goals in steps:
        values.reached(goals, [])
    values.reached([], ["classify"])
    agent.trial += 1
    values.end_trial(agent)


def _link_factor(agent: Agent, values: GoalValues, child: int) -> float:
    return values.link_factors(agent)[child][0]


@given(
    st.integers(1, 5).flatmap(
        lambda n: st.lists(st.integers(1, n), min_size=25, max_size=50).map(lambda b: (n, b))
    )
)
@settings(max_examples=15, deadline=None)
def test_a_link_whose_subgoal_never_precedes_the_upstream_reward_is_retired(
    case: tuple[int, list[int]],
) -> None:
    """The child is reached in every trial, the parent rewarded in every trial but only
    before it: the link ends retired, carries no activation, and stays in the memory with
    its record."""
    steps, parent_steps = case
    agent, values, parent, child = _agent(links=True)
    for before in parent_steps:
        trial = [[parent] if s < before else [] for s in range(steps)] + [[child]]
        _trial(agent, values, trial)
    row = values.links.index[f"{agent.view.goals[child]} {agent.view.goals[parent]}"]
    assert values.links.retired[row]
    assert _link_factor(agent, values, child) == 0.0
    acts = agent.valued_goal_activations()
    assert acts[parent] > 0.0  # the parent pulls (its exploration floor) ...
    assert acts[child] == 0.0  # ... and none of it reaches the child
    link = agent.ltm.link_iri(agent.view.goals[child], agent.view.goals[parent])
    assert agent.ltm.exists(link)  # never deleted
    retirements = list(agent.ltm.graph.subjects(EMDB.retires, link))
    assert len(retirements) == 1
    assert agent.ltm.graph.value(retirements[0], EMDB.valueEvidence) is not None


@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=1, max_size=60))
@settings(max_examples=25, deadline=None)
def test_a_retired_link_never_carries_activation(trials: list[tuple[bool, bool]]) -> None:
    """Whatever the history, a link's share is in [0, 1], and 0 once it is retired."""
    agent, values, parent, child = _agent(links=True)
    for child_reached, parent_after in trials:
        steps = [[child] if child_reached else []]
        if parent_after:
            steps.append([parent])
        _trial(agent, values, steps)
        factor = _link_factor(agent, values, child)
        assert 0.0 <= factor <= 1.0
        row = values.links.index[f"{agent.view.goals[child]} {agent.view.goals[parent]}"]
        acts = agent.valued_goal_activations()
        assert not values.goals.retired.any()  # the mission follows every trial
        if values.links.retired[row]:
            assert factor == 0.0 and acts[child] == 0.0
        else:
            assert acts[child] == pytest.approx(0.7 * factor * acts[parent])


def test_a_carried_memory_numbers_its_retirements_on_from_the_earlier_runs() -> None:
    """A link retired and restored in one run, then retired again in the next run from the
    same memory (its values estimated again): the second retirement is a record of its own,
    numbered 2, the first keeps its return, and the memory conforms to the shapes."""
    agent, values, parent, child = _agent(links=True)
    for steps in [[[parent], [child]]] * 30 + [[[child], [parent]]] * 30:
        _trial(agent, values, steps)
    again = GoalValues(values.config, values.missions)
    agent.values = again
    again.adopt(agent)
    for _ in range(40):
        _trial(agent, again, [[parent], [child]])
    row = again.links.index[f"{agent.view.goals[child]} {agent.view.goals[parent]}"]
    assert again.links.retired[row]
    link = agent.ltm.link_iri(agent.view.goals[child], agent.view.goals[parent])
    assert agent.ltm.retirements_of(link) == 2
    first, second = (agent.ltm.retirement_iri(link, n) for n in (1, 2))
    assert agent.ltm.graph.value(first, EMDB.restoredAtTrial) is not None
    assert agent.ltm.graph.value(second, EMDB.restoredAtTrial) is None
    assert len(list(agent.ltm.graph.objects(second, EMDB.value))) == 1
    assert agent.ltm.validate().conforms


def test_a_retired_link_returns_when_the_evidence_changes() -> None:
    """Retired after 30 trials in which the parent never followed; restored once it does
    follow again, with the end of the retirement in the graph."""
    agent, values, parent, child = _agent(links=True)
    for _ in range(30):
        _trial(agent, values, [[parent], [child]])
    row = values.links.index[f"{agent.view.goals[child]} {agent.view.goals[parent]}"]
    assert values.links.retired[row]
    for _ in range(30):
        _trial(agent, values, [[child], [parent]])
    assert not values.links.retired[row]
    assert _link_factor(agent, values, child) > 0.5
    link = agent.ltm.link_iri(agent.view.goals[child], agent.view.goals[parent])
    (record,) = agent.ltm.graph.subjects(EMDB.retires, link)
    assert agent.ltm.graph.value(record, EMDB.restoredAtTrial) is not None
    rows = [r for r in agent.ltm.query("goal_values").values() if r["kind"] == "link"]
    assert rows == []  # values are written at the end of a run, not per trial
    agent.finish()
    (row_written,) = [r for r in agent.ltm.query("goal_values").values() if r["kind"] == "link"]
    assert row_written["retired"] in (False, "false")
    assert 0.5 < float(row_written["value"]) <= 1.0


def _spans(draws: list[tuple[int, int]], last_holds: bool) -> list[list[float]]:
    """A trial's reaches from (steps after the last one was left, steps it holds): each is
    left before the next reach; the last holds to the end if ``last_holds``."""
    spans: list[list[float]] = []
    left = 0.0
    for gap, holds in draws:
        reach = left + gap
        left = reach + holds
        spans.append([reach, left])
    if last_holds:
        spans[-1][1] = math.inf
    return spans


_REACHES = st.tuples(
    st.lists(st.tuples(st.integers(1, 4), st.integers(0, 4)), min_size=1, max_size=8),
    st.booleans(),
)
_REWARDS = st.lists(st.integers(1, 60), max_size=10, unique=True).map(sorted)


@given(st.integers(1, 40), _REWARDS)
def test_one_reach_held_to_the_end_follows_by_the_first_reach_rule(
    reach: int, rewards: list[int]
) -> None:
    """A sub-goal reached once and never left hands over exactly when the upstream reward
    comes at its step or later, as the first-reach rule counts."""
    assert held_share([[reach, math.inf]], rewards) == float(any(s >= reach for s in rewards))


@given(_REACHES, _REWARDS)
@settings(max_examples=200)
def test_a_reach_counts_only_while_it_holds(
    reaches: tuple[list[tuple[int, int]], bool], rewards: list[int]
) -> None:
    """The share lies in [0, 1] in steps of one reach; a reach held up to the next counts
    at least as often as one left earlier; no upstream reward, no share; a reward at a
    reach's own step counts for it, one after the step that left it does not."""
    spans = _spans(*reaches)
    share = held_share(spans, rewards)
    assert 0.0 <= share <= 1.0
    assert share * len(spans) == pytest.approx(round(share * len(spans)))
    assert held_share(spans, []) == 0.0
    for i, (reach, left) in enumerate(spans):
        longer = [list(r) for r in spans]
        longer[i][1] = spans[i + 1][0] - 1 if i + 1 < len(spans) else math.inf
        assert held_share(longer, rewards) >= share
        assert held_share([[reach, left]], [int(reach)]) == 1.0
        if left != math.inf:
            assert held_share([[reach, left]], [int(left) + 1]) == 0.0


def _held_trial(agent: Agent, values: GoalValues, steps: list[tuple[list[int], list[int]]]) -> None:
    """One trial whose steps rewarded the given goal positions and left the given ones
    (``ValueConfig.holding``), then the mission, its end."""
    for goals, left in steps:
        values.reached(goals, [], left)
    values.reached([], ["classify"])
    agent.trial += 1
    values.end_trial(agent)


def test_a_link_whose_subgoal_is_undone_before_the_upstream_reward_is_retired_by_holding() -> None:
    """The child is reached, then left, and only then the parent rewarded, in every trial:
    by the first reach the link keeps its full share; with holding it is retired. A child
    that holds until the parent comes keeps the full share either way."""
    for holding, undone, kept in ((False, True, True), (True, True, False), (True, False, True)):
        agent, values, parent, child = _agent(links=True, holding=holding)
        for _ in range(30):
            if undone:
                _held_trial(agent, values, [([child], []), ([], [child]), ([parent], [])])
            else:
                _held_trial(agent, values, [([child], []), ([parent], [child])])
        factor = _link_factor(agent, values, child)
        if kept:
            assert factor > 0.9
        else:
            row = values.links.index[f"{agent.view.goals[child]} {agent.view.goals[parent]}"]
            assert values.links.retired[row] and factor == 0.0


def test_a_top_down_reach_is_left_when_its_class_falls_under_one_minus_delta() -> None:
    """Observed step by step, a top-down goal's class rising by the delta reaches it, and
    falling under 1 - delta leaves it; an effect that goes away leaves its goal."""
    agent, values, parent, child = _agent(links=True, holding=True)
    k = int(agent.view.goal_class[child])
    state = np.zeros_like(agent.state)
    raised = state.copy()
    raised[HAND] = 1.0

    def step(classes: tuple[float, float], before: np.ndarray, after: np.ndarray) -> None:
        acts = [np.zeros(len(agent.bank), dtype=np.float32) for _ in classes]
        for a, c in zip(acts, classes, strict=True):
            a[k] = c
        values.observe(
            agent,
            Step(
                before=before,
                classes_before=acts[0],
                goals_before=np.zeros(len(agent.view.goals)),
                cnodes_before=np.zeros(len(agent.view.cnodes)),
                drives_before={},
                executed=agent.domain[0],
                after=after,
                classes_after=acts[1],
            ),
        )

    step((0.0, 0.9), state, raised)  # both reached
    step((0.9, 0.6), raised, raised)  # the class is over 1 - delta: still held
    step((0.6, 0.4), raised, state)  # both left
    step((0.4, 0.95), state, state)  # the child again
    assert values._spans[child] == [[1, 3], [4, math.inf]]
    assert values._spans[parent] == [[1, 3]]


@given(st.floats(0, 100), st.floats(0, 1), st.floats(0, 100), st.floats(0, 1), st.floats(0, 1))
def test_link_value_is_a_share_and_grows_with_what_follows(
    n1: float, follow: float, others: float, rate: float, prior: float
) -> None:
    """A value lies in [0, 1]; an upstream reward that always followed is worth the most,
    one that never followed (though it came in half the other trials or more) less; with no
    evidence the value is the prior."""
    n = n1 + others
    k1, k = n1 * follow, n1 * follow + others * rate
    value = float(link_value(n1, k1, n, k, prior, 1.0))
    assert 0.0 <= value <= 1.0
    best = float(link_value(n1, n1, n, n1 + others * rate, prior, 1.0))
    assert best >= value - 1e-12
    assert float(link_value(0, 0, n, k, prior, 1.0)) == pytest.approx(prior)
    if n1 >= 3 and others >= 2 and rate >= 0.5:  # u comes in half the other trials at least
        assert float(link_value(n1, 0.0, n, others * rate, prior, 1.0)) < best


def test_a_carried_link_is_taken_up_on_trust_and_brought_down_by_the_upstream_reward() -> None:
    """A link carried from another task starts at 0; reaching its sub-goal in the new task,
    before the goal above it has rewarded there, takes it up (nothing yet says against
    it); once the upstream goal rewards, and only before the sub-goal, it is retired."""
    agent, made_here, parent, child = _agent(links=True)
    values = agent.values = GoalValues(made_here.config, made_here.missions)  # a new task
    values.adopt(agent)
    assert _link_factor(agent, values, child) == 0.0
    assert agent.valued_goal_activations()[child] == 0.0
    for _ in range(4):
        _trial(agent, values, [[child]])
    assert _link_factor(agent, values, child) > 0.7
    for _ in range(30):
        _trial(agent, values, [[parent], [child]])
    row = values.links.index[f"{agent.view.goals[child]} {agent.view.goals[parent]}"]
    assert values.links.retired[row]
    assert _link_factor(agent, values, child) == 0.0


@given(st.floats(0.0, 1.0, width=32), st.floats(0.0, 1.0, width=32))
@settings(max_examples=60, deadline=None)
def test_the_evidence_reads_a_top_down_reward_as_learning_does(before: float, after: float) -> None:
    """The value module's evidence and learning read the same top-down reward on the
    classes' float32 activations, at and near the delta too (from float32(0.1) to
    float32(0.6) the rise is above the delta of 0.5 in doubles, and rounds to 0.5 in
    float32)."""
    agent, values, _, child = _agent(links=True)
    k = int(agent.view.goal_class[child])
    assert agent.topdown_delta == 0.5
    near = (float(np.float32(0.1)), float(np.float32(0.6)))
    for b, a in ((before, after), near, (0.25, 0.75)):
        classes_before = np.zeros(len(agent.bank), dtype=np.float32)
        classes_after = np.zeros(len(agent.bank), dtype=np.float32)
        classes_before[k], classes_after[k] = b, a
        step = Step(
            before=agent.state,
            classes_before=classes_before,
            goals_before=np.zeros(len(agent.view.goals)),
            cnodes_before=np.zeros(len(agent.view.cnodes)),
            drives_before={},
            executed=agent.domain[0],
            after=agent.state,
            classes_after=classes_after,
        )
        learned = learning._goal_rewarded(agent, child, step, {})
        assert (child in value_module._reached(agent, values.layout(agent), step)) == learned


def test_a_satisfied_goal_takes_no_activation() -> None:
    """An effect goal whose effect is already there, and the sub-goals under it, get none."""
    agent, _, parent, child = _agent(satisfied=True)
    agent.state = np.zeros_like(agent.state)
    agent._perceived += 1
    open_acts = agent.valued_goal_activations()
    assert open_acts[parent] > 0.0
    held = agent.state.copy()
    held[HAND] = 1.0
    agent.state = held
    agent._perceived += 1
    acts = agent.valued_goal_activations()
    assert acts[parent] == 0.0 and acts[child] == 0.0


def test_fading_removes_the_floor_of_a_goal_that_stopped_learning() -> None:
    """An effect goal whose confidence does not move for a whole window loses its floor."""
    agent, values, parent, _ = _agent(fade=True)
    floors = agent.internal["external_effectance"].goal_floors(agent)
    assert floors[parent] > 0.5
    for _ in range(values.config.progress_window):
        _trial(agent, values, [])
        assert values.floor_scale(agent, parent) == 1.0  # a young goal keeps its floor
    _trial(agent, values, [])
    assert values.floor_scale(agent, parent) == 0.0
    assert agent.valued_goal_activations()[parent] == 0.0


def _teach(agent: Agent, k: int, point: np.ndarray, antipoints: list[np.ndarray]) -> None:
    """Train class ``k`` until it is active at ``point`` and at none of ``antipoints``."""
    bank = agent.bank
    for _ in range(200):
        bank.add_sample(k, point, True, history=None)
        for x in antipoints:
            bank.add_sample(k, x, False, history=None)
        bank.train_pending()
        if bank.activation(k, point) > 0.9 and all(bank.activation(k, x) < 0.1 for x in antipoints):
            return
    raise AssertionError("the class did not separate its samples")


def _handing_over_agent() -> tuple[Agent, GoalValues, int, int, dict[str, np.ndarray]]:
    """The fading agent of :func:`_agent`, with a mission goal and a goal linked to nothing,
    each with a C-Node whose P-Node is active only in the state after its own hand-over:
    the effect goal's and the mission's positions, and the states before a reach and
    after it, for each destination."""
    agent, values, parent, _ = _agent(links=True, fade=True)
    effect = agent.view.goals[parent]
    before = np.zeros_like(agent.state)
    after = {"none": before.copy()}
    for name, dimension in (("mission", 0), ("alone", 1)):
        after[name] = before.copy()
        after[name][dimension] = 1.0
    for state in after.values():
        state[HAND] = 1.0
    mission = agent.new_mission_goal("classify", before)
    alone = agent.new_goal("elsewhere", origin="environment-effect", own_class=True)
    for goal, name, policy in ((mission, "mission", 0), (alone, "alone", 1)):
        agent.new_pnode_and_cnode(goal, agent.domain[policy], after[name])
        others = [before] + [x for n, x in after.items() if n != name]
        _teach(agent, len(agent.bank) - 1, after[name], others)
    agent.refresh_view()
    values.layout(agent)
    after["before"] = before
    return agent, values, agent.view.goal_pos[effect], agent.view.goal_pos[mission], after


def _step(agent: Agent, before: np.ndarray, after: np.ndarray, **rewards: bool) -> Step:
    """A step from ``before`` to ``after`` that rewarded the mission drives named."""
    return Step(
        before=before,
        classes_before=np.zeros(len(agent.bank)),
        goals_before=np.zeros(len(agent.view.goals)),
        cnodes_before=np.zeros(len(agent.view.cnodes)),
        drives_before={},
        executed=agent.domain[0],
        after=after,
        classes_after=np.zeros(len(agent.bank)),
        drive_rewards=dict(rewards),
    )


@given(
    st.lists(
        st.lists(st.sampled_from(["reach", "wait", "mission", "elsewhere"]), max_size=6),
        min_size=21,
        max_size=40,
    )
)
@settings(max_examples=15, deadline=None)
def test_a_goal_takes_the_share_of_activation_its_reaches_hand_over_to_the_mission(
    trials: list[list[str]],
) -> None:
    """An effect goal whose floor has faded: its activation is the attenuation times the
    discounted share of its reaches after which the mission was reached later in the trial,
    before the goal was reached again (shrunk by the prior), times the mission's. A reach
    the trial ends after, or that another reach of the goal follows before the mission,
    counts for nothing, wherever the steps between lead (here a state only a goal that
    nothing activates covers, or the mission's C-Node's)."""
    agent, values, parent, mission, states = _handing_over_agent()
    before = states["before"]
    cfg = values.config
    reaches, handed = np.zeros(len(trials)), np.zeros(len(trials))
    for t, events in enumerate(trials):
        state, waiting = before, False
        for event in events:
            if event == "reach":  # back to an open hand if needed, then close it on a fruit
                if state is not before:
                    values.observe(agent, _step(agent, state, before))
                state = states["mission"]
                values.observe(agent, _step(agent, before, state))
                reaches[t] += 1
                waiting = True
            elif event == "mission":
                values.observe(agent, _step(agent, state, state, classify=True))
                handed[t] += waiting
                waiting = False
            else:  # a step that reaches nothing, to where the goal's state is or elsewhere
                target = states["alone"] if event == "elsewhere" and state is not before else state
                values.observe(agent, _step(agent, state, target))
                state = target
        agent.trial += 1
        values.end_trial(agent)
    weights = cfg.decay ** np.arange(1, len(trials) + 1)[::-1]
    share = float(np.sum(weights * handed) / (np.sum(weights * reaches) + cfg.prior_trials))
    assert values.floor_scale(agent, parent) == 0.0  # its confidence never moved
    agent._perceived += 1
    acts = agent.valued_goal_activations()
    assert acts[mission] > 0.0
    assert acts[parent] == pytest.approx(agent.config.attenuation * share * acts[mission])


def test_a_reach_hands_over_to_a_mission_steps_later_but_not_past_its_next_reach() -> None:
    """The rule on one trial: reach, two steps, the mission: handed over; reach, reach,
    the mission: one of two reaches handed over; a reach at the mission's own step: none."""
    agent, values, parent, mission, states = _handing_over_agent()
    before, closed = states["before"], states["mission"]
    key, target = str(agent.view.goals[parent]), str(agent.view.goals[mission])
    values.observe(agent, _step(agent, before, closed))
    for _ in range(2):
        values.observe(agent, _step(agent, closed, closed))
    values.observe(agent, _step(agent, closed, closed, classify=True))
    assert values._handoffs[key][target] == 1.0 and values._reaches[key] == 1.0
    for _ in range(2):
        values.observe(agent, _step(agent, before, closed))
    values.observe(agent, _step(agent, closed, closed, classify=True))
    assert values._handoffs[key][target] == 2.0 and values._reaches[key] == 3.0
    values.observe(agent, _step(agent, before, closed, classify=True))
    agent.trial += 1
    values.end_trial(agent)
    assert values._handoffs[key][target] == pytest.approx(2.0 * values.config.decay)
    assert values._reaches[key] == pytest.approx(4.0 * values.config.decay)


def test_a_measured_link_is_written_as_a_hand_over_that_validates() -> None:
    """The memory keeps every measured link with its share and evidence (named query
    ``goal_values``, kind "handover"), and conforms to the shapes."""
    agent, values, parent, mission, states = _handing_over_agent()
    for _ in range(5):
        values.observe(agent, _step(agent, states["before"], states["mission"]))
        values.observe(agent, _step(agent, states["mission"], states["mission"], classify=True))
        agent.trial += 1
        values.end_trial(agent)
    values.write(agent)
    rows = [r for r in agent.ltm.query("goal_values").values() if r["kind"] == "handover"]
    assert len(rows) == 1
    (share,) = [s for h, s in (values.handoffs(agent) or [])[parent] if h == mission]
    assert URIRef(rows[0]["goal"]) == agent.view.goals[parent]
    assert URIRef(rows[0]["upstream"]) == agent.view.goals[mission]
    assert float(rows[0]["value"]) == pytest.approx(share)
    assert agent.ltm.validate().conforms


def test_a_goal_uses_its_measured_links_only_where_the_graph_brings_it_nothing() -> None:
    """The effect goal, with nothing above it in the graph, takes its measured link to the
    mission; its top-down sub-goal, which its graph link reaches, takes the link's share of
    it, and not its own larger measured link to the mission."""
    agent, _, parent, mission, _ = _handing_over_agent()
    child = next(
        g for g, ups in enumerate(agent.view.goal_parents) if any(p == parent for p, _ in ups)
    )
    mission_act = agent.drives["classify"].activation
    assert mission_act > 0.0
    handoffs: list[list[tuple[int, float]]] = [[] for _ in agent.view.goals]
    handoffs[parent] = [(mission, 0.5)]
    handoffs[child] = [(mission, 1.0)]
    acts = agent._walk({parent: 0.1}, None, None, handoffs)
    a = agent.config.attenuation
    assert acts[parent] == pytest.approx(a * 0.5 * mission_act)
    assert acts[child] == pytest.approx(a * acts[parent])
    paper = agent._walk({parent: 0.1})
    assert paper[parent] == pytest.approx(0.1) and paper[child] == pytest.approx(a * 0.1)


def test_a_goal_only_a_measured_link_activates_learns_as_an_active_goal() -> None:
    """The iteration's activations that rewards and points read are the paper's, raised
    where a measured link raised the valued ones (and only there)."""
    agent, values, parent, _, states = _handing_over_agent()
    for _ in range(values.config.progress_window + 1):
        values.observe(agent, _step(agent, states["before"], states["mission"]))
        values.observe(agent, _step(agent, states["mission"], states["mission"], classify=True))
        agent.trial += 1
        values.end_trial(agent)
    effectance = agent.internal["external_effectance"]
    assert isinstance(effectance, ExternalEffectance)
    effectance.learned[agent.view.goals[parent]] = True  # learned: no floor in the paper
    agent.state = states["before"].copy()
    agent._perceived += 1
    agent.policy_activations()
    paper = agent.goal_activations()
    valued = agent.valued_goal_activations()
    assert paper[parent] == 0.0 < valued[parent]  # the measured link pulls it
    assert agent._goals[parent] == pytest.approx(valued[parent])
    others = np.arange(len(paper)) != parent
    assert np.array_equal(agent._goals[others], np.maximum(paper, valued)[others])


def test_exploiting_a_covering_mission_cnode_silences_the_rest() -> None:
    """Where a confident mission C-Node covers the state, only the mission's C-Nodes choose
    and the internal policies get nothing; where none covers it, the paper's choice holds."""
    agent = fruit_shop_agent(
        preset("combined").replace(value=ValueConfig(exploit=True)), trials=200
    )
    agent.run(120)
    view = agent.view
    missions = [c for c in range(len(view.cnodes)) if view.goal_drive[view.cnode_goal[c]]]
    assert missions, "120 trials of the fruit shop make a mission C-Node"
    exploited = explored = 0
    for _ in range(40):
        agent.start_trial()
        for _ in range(5):
            acts = agent.policy_activations()
            if agent.exploited:
                exploited += 1
                assert all(acts[name] == 0.0 for name in agent.internal if name in acts)
                now = agent.view
                mission_policies = {
                    agent.domain[int(now.cnode_policy[c])]
                    for c in range(len(now.cnodes))
                    if now.goal_drive[now.cnode_goal[c]]
                }
                assert {n for n in agent.domain if acts[n] > 0.0} <= mission_policies
            else:
                explored += 1
            agent.iterate()
    assert exploited > 0 and explored > 0


def _as_combined(config: MethodConfig) -> MethodConfig:
    """``config`` with every mechanism of ``lifelong`` off, named ``combined``."""
    return config.replace(
        name="combined",
        value=ValueConfig(),
        internal_effectance=preset("combined").internal_effectance,
        explain_every_reward=False,
        confidence_by_prediction=False,
        skip_contradicted_training=False,
        hold_carried_inputs=False,
        keep_carried_meanings=False,
    )


def test_the_paper_presets_have_no_value_mechanism_and_lifelong_has_all() -> None:
    """The paper's methods run as they did; lifelong is combined with every mechanism on
    (the value switches, chains of any depth, explain, confidence by prediction, held
    inputs, kept meanings), and each ablation is combined with exactly one."""
    for name in PAPER_METHODS:
        assert not preset(name).value.any
        assert fruit_shop_agent(preset(name), trials=100).values is None
    lifelong, combined = METHODS["lifelong"], preset("combined")
    assert _as_combined(lifelong) == combined
    assert all(getattr(lifelong.value, m) for m in VALUE_MECHANISMS)
    assert lifelong.internal_effectance.max_chain_depth is None
    assert lifelong.explain_every_reward and lifelong.hold_carried_inputs
    assert lifelong.confidence_by_prediction and lifelong.skip_contradicted_training
    assert lifelong.keep_carried_meanings
    assert combined.internal_effectance.max_chain_depth == 1
    assert not any(preset(name).explain_every_reward for name in PAPER_METHODS)
    assert not any(preset(name).hold_carried_inputs for name in PAPER_METHODS)
    assert not any(preset(name).confidence_by_prediction for name in PAPER_METHODS)
    assert not any(preset(name).skip_contradicted_training for name in PAPER_METHODS)
    assert not any(preset(name).keep_carried_meanings for name in PAPER_METHODS)
    for name, config in ABLATIONS.items():
        switches = [getattr(config.value, m) for m in VALUE_MECHANISMS]
        switches.append(config.internal_effectance.max_chain_depth is None)
        switches.append(config.explain_every_reward)
        switches.append(config.confidence_by_prediction)
        switches.append(config.skip_contradicted_training)
        switches.append(config.hold_carried_inputs)
        switches.append(config.keep_carried_meanings)
        assert sum(switches) == 1, name
        assert _as_combined(config) == combined, name


def test_a_lifelong_run_writes_values_that_validate_and_resumes_identically(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A short lifelong run: its memory holds a value for every goal and link, conforms to
    the shapes, and the same seed gives the same series."""
    first = run_one(preset("lifelong"), 3, trials=40)
    again = run_one(preset("lifelong"), 3, trials=40)
    assert [r.iterations for r in first.trials] == [r.iterations for r in again.trials]
    rows = first.memory.query("goal_values").values()
    goals = first.memory.query("goals").values()
    assert {r["goal"] for r in rows if r["kind"] == "goal"} == {g["goal"] for g in goals}
    assert all(0.0 <= float(r["value"]) <= 1.0 for r in rows)
    assert first.memory.validate().conforms
    assert isinstance(URIRef(rows[0]["item"]), URIRef)


def _goals_with_cnodes(explain: bool, cnodes: list[int]) -> tuple[Agent, list[URIRef]]:
    """A fruit-shop agent (``explain_every_reward`` as given) with one effect goal per entry
    of ``cnodes``, each with that many C-Nodes of the first policy (P-Nodes seeded with the
    zero state); the view refreshed."""
    agent = fruit_shop_agent(preset("combined").replace(explain_every_reward=explain))
    policy, state = agent.domain[0], np.zeros_like(agent.state)
    made = [
        agent.new_goal(f"goal {i}", origin="environment-effect", own_class=True)
        for i in range(len(cnodes))
    ]
    for goal, count in zip(made, cnodes, strict=True):
        for _ in range(count):
            agent.new_pnode_and_cnode(goal, policy, state)
    agent.refresh_view()
    return agent, made


@given(
    st.lists(st.tuples(st.booleans(), st.booleans()), min_size=1, max_size=4),
    st.booleans(),
)
@settings(max_examples=40, deadline=None)
def test_explain_gives_the_first_rewarded_goal_without_a_cnode_one(
    goals: list[tuple[bool, bool]], explain: bool
) -> None:
    """Points for a step that rewarded several goals, some with a C-Node of the executed
    policy: the paper's rule makes a node only when none of them had one (for the first
    rewarded goal); ``explain_every_reward`` makes one for the first rewarded goal without
    a C-Node of that policy, whether or not another's C-Node took the point; never more
    than one a step."""
    agent, made = _goals_with_cnodes(explain, [int(has) for has, _ in goals])
    policy, state = agent.domain[0], np.zeros_like(agent.state)
    view = agent.view
    rewarded = [view.goal_pos[g] for g, (_, hit) in zip(made, goals, strict=True) if hit]
    step = Step(
        before=state,
        classes_before=np.zeros(len(agent.bank)),
        goals_before=np.full(len(view.goals), 0.8),
        cnodes_before=np.full(len(view.cnodes), 0.5),
        drives_before={},
        executed=policy,
    )
    learning._points(agent, step, rewarded, {})
    agent.refresh_view()
    new = [
        (agent.view.goals[agent.view.cnode_goal[c]], agent.domain[agent.view.cnode_policy[c]])
        for c in range(len(view.cnodes), len(agent.view.cnodes))
    ]
    lacking = [g for g, (has, hit) in zip(made, goals, strict=True) if hit and not has]
    point_taken = any(has and hit for has, hit in goals)
    expected = lacking[:1] if explain or not point_taken else []
    assert new == [(g, policy) for g in expected]


@given(
    st.lists(st.tuples(st.integers(1, 2), st.booleans()), min_size=1, max_size=4),
    st.booleans(),
    st.randoms(use_true_random=False),
)
@settings(max_examples=40, deadline=None)
def test_explain_gives_the_point_to_the_most_active_rewarded_goals_cnode(
    goals: list[tuple[int, bool]], explain: bool, random: Any
) -> None:
    """A step that rewarded several goals, each with one or two C-Nodes of the executed
    policy, at random activations: the paper's rule gives the step's one point to the most
    active C-Node whose goal was rewarded; ``explain_every_reward`` gives it to the most
    active C-Node of the most active rewarded goal (so a goal nearer the mission learns the
    states where a co-rewarded goal's C-Node is the more active). One point either way."""
    agent, made = _goals_with_cnodes(explain, [cnodes for cnodes, _ in goals])
    policy, state = agent.domain[0], np.zeros_like(agent.state)
    view = agent.view
    rewarded = [view.goal_pos[g] for g, (_, hit) in zip(made, goals, strict=True) if hit]
    goal_acts = [0.2 + 0.8 * random.random() for _ in view.goals]
    cnode_acts = [random.random() for _ in view.cnodes]
    step = Step(
        before=state,
        classes_before=np.zeros(len(agent.bank)),
        goals_before=np.array(goal_acts),
        cnodes_before=np.array(cnode_acts),
        drives_before={},
        executed=policy,
    )
    pointed: list[int] = []
    add_sample = agent.bank.add_sample

    def recorded(k: int, x: Any, label: bool, **kwargs: Any) -> bool:
        if label:
            pointed.append(k)
        return bool(add_sample(k, x, label, **kwargs))

    agent.bank.add_sample = recorded  # type: ignore[method-assign]
    learning._points(agent, step, rewarded, {})
    candidates = [c for c in range(len(view.cnodes)) if int(view.cnode_goal[c]) in rewarded]
    if explain:  # the most active goal first, then the most active of its C-Nodes
        candidates.sort(key=lambda c: (-goal_acts[int(view.cnode_goal[c])], -cnode_acts[c]))
    else:
        candidates.sort(key=lambda c: -cnode_acts[c])
    expected = [int(view.pnode_class[view.cnode_pnode[c]]) for c in candidates[:1]]
    assert pointed == expected


def test_the_holding_config_is_lifelong_with_holding_alone() -> None:
    """bench/holding.toml, the screen's setting, differs from ``lifelong`` in the one
    switch."""
    path = Path(__file__).parent.parent / "bench" / "holding.toml"
    config = load_config(path)
    assert config.value.holding and not preset("lifelong").value.holding
    assert config.replace(value=preset("lifelong").value) == preset("lifelong")
