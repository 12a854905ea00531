"""What the loop learns from one world step: rewards, goal classes, points, new nodes.

The learning stage of the paper's section 2, with the reference's rules:

1. **Rewards.** Every goal active before the step is asked whether it was
   rewarded: a mission goal when its drive's evaluation fell; an
   environment-effect goal when its value jumped again; a top-down goal when
   its P-Node's activation rose by more than 0.5. Goals with a class of their
   own learn from the state reached (a success when rewarded and predicted,
   a failure when predicted and not rewarded); a top-down goal's own class (the
   meaning it was carried with, ``MethodConfig.keep_carried_meanings``) does not,
   since its reward is that class's rise: it would teach itself.
2. **Points and antipoints.** The C-Nodes of the executed policy, most active
   first: the first whose goal was rewarded gains the prior state as a point
   of its P-Node; the others whose P-Node was active gain it as an antipoint.
   A reward no C-Node explains creates a new P-Node and C-Node (and, for a
   mission drive without a goal yet, the mission goal). With
   ``explain_every_reward`` (``lifelong``) a step that rewards several goals at once
   (in Taxi a pick-up moves the passenger and gets them aboard; a drive to a landmark
   can reach a row's effect goal and the mission's sub-goal) explains each of them:
   the point goes to the most active C-Node of the *most active* rewarded goal (the
   one nearest the mission), and the first rewarded goal the executed policy has no
   C-Node for gets one even when another goal's C-Node took the point. By the paper's
   rule the point goes to the most active C-Node, so a mission-linked goal's C-Node
   that is silent in a state never learns it while a co-rewarded goal's C-Node covers
   it (in Taxi the pick-up's mission-linked C-Node stayed silent at a landmark whose
   pick-ups the "passenger moved" effect goal's C-Node took, and the pick-up lost the
   draw there in half of the iterations or more); and a goal rewarded beside another
   would never get a C-Node of that policy.
3. **Training** of the classes whose prediction disagreed, then the internal
   policies' reactions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, cast

import numpy as np

from emdb_kg.loop.effectance import ExternalEffectance
from emdb_kg.loop.topdown import InternalEffectance
from emdb_kg.loop.world import StepOutcome

if TYPE_CHECKING:
    from emdb_kg.loop.agent import Agent

__all__ = ["Step", "learn"]


@dataclass
class Step:
    """What one iteration saw, shared between its stages.

    ``classes_before`` and ``classes_after`` hold the activations of the classes the
    learning rules read (see ``Agent._needed_classes``: those of the active goals and
    their C-Nodes), the others 0; a plug-in that needs every class asks
    ``agent.class_activations()``.
    """

    before: np.ndarray
    classes_before: np.ndarray
    goals_before: np.ndarray
    cnodes_before: np.ndarray
    drives_before: dict[str, float]
    executed: str
    after: np.ndarray = field(default_factory=lambda: np.zeros(0))
    classes_after: np.ndarray = field(default_factory=lambda: np.zeros(0))
    drive_rewards: dict[str, bool] = field(default_factory=dict)
    """Which mission drives the step rewarded (set by :func:`learn`)."""


def learn(agent: Agent, step: Step, outcome: StepOutcome) -> None:
    """Rewards, goal classes, points and antipoints, new nodes, training, discovery."""
    cfg = agent.config
    view = agent.view
    for policy in agent.internal.values():
        policy.observe(agent, step)
    drive_rewards = {m: d.observe(agent.drive_input(m, outcome)) for m, d in agent.drives.items()}
    step.drive_rewards = drive_rewards
    changed = bool(np.any(step.after != step.before))
    rewarded: list[int] = []
    for g in map(int, np.flatnonzero(step.goals_before > cfg.activation_threshold)):
        if _goal_rewarded(agent, g, step, drive_rewards):
            rewarded.append(g)
        if view.goal_own_class[g] and view.goal_derived[g] is None and changed:
            _update_goal_class(agent, g, step, g in rewarded)
    _points(agent, step, rewarded, drive_rewards)
    agent.bank.train_pending()
    for policy in agent.internal.values():
        policy.after_learning(agent)


def _effectance(agent: Agent) -> ExternalEffectance:
    return cast(ExternalEffectance, agent.internal[ExternalEffectance.name])


def _goal_rewarded(agent: Agent, g: int, step: Step, drive_rewards: dict[str, bool]) -> bool:
    """Whether goal ``g`` was rewarded by the step, by the rule of its kind."""
    view = agent.view
    drive = view.goal_drive[g]
    if drive is not None:
        return drive_rewards.get(drive, False)
    dimension = view.goal_effect[g]
    if dimension is not None:
        return _effectance(agent).rewarded(dimension, step.before, step.after)
    k = int(view.goal_class[g])
    rise = float(step.classes_after[k]) - float(step.classes_before[k])
    topdown = cast(InternalEffectance, agent.internal[InternalEffectance.name])
    return topdown.rewarded(rise)


def _update_goal_class(agent: Agent, g: int, step: Step, rewarded: bool) -> None:
    """A goal's own class learns from the state reached (the reference's goal space)."""
    cfg = agent.config
    view = agent.view
    dimension = view.goal_effect[g]
    if dimension is not None and _effectance(agent).rule.present(float(step.before[dimension])):
        return  # the effect was already there: nothing to learn
    k = int(view.goal_class[g])
    predicted = float(step.classes_after[k])
    skip = cfg.skip_contradicted_training
    if rewarded:
        hit = predicted > cfg.goal_hit_threshold
        agent.bank.add_sample(k, step.after, True, history=hit, skip_contradicted=skip)
    elif predicted > cfg.activation_threshold:
        miss = False if predicted > cfg.goal_miss_threshold else None
        agent.bank.add_sample(k, step.after, False, history=miss, skip_contradicted=skip)


def _points(agent: Agent, step: Step, rewarded: list[int], drive_rewards: dict[str, bool]) -> None:
    """Points and antipoints for the executed policy's C-Nodes; new nodes if unexplained."""
    view = agent.view
    thr = agent.config.activation_threshold
    policy = agent.domain.index(step.executed)
    mine = np.flatnonzero(view.cnode_policy == policy) if view.cnodes else np.zeros(0, int)
    mine = mine[np.argsort(-step.cnodes_before[mine], kind="stable")]
    credited = None  # the paper's: the first rewarded C-Node below, the most active
    if agent.config.explain_every_reward:  # the C-Node of the most active rewarded goal
        goals = step.goals_before
        ranked = [c for c in mine.tolist() if int(view.cnode_goal[c]) in rewarded]
        if ranked:  # the first of the most active goals: the most active C-Node among them
            credited = max(ranked, key=lambda c: goals[view.cnode_goal[c]])
    explained: set[int] = set()
    point_added = False
    rule = "predicted" if agent.config.confidence_by_prediction else "pnode"
    skip = agent.config.skip_contradicted_training
    for c in mine:
        g, p = int(view.cnode_goal[c]), int(view.cnode_pnode[c])
        if step.goals_before[g] <= thr:
            continue
        k = int(view.pnode_class[p])
        if g in rewarded:
            explained.add(g)
            if not point_added and (credited is None or c == credited):
                agent.bank.add_sample(k, step.before, True, history=rule, skip_contradicted=skip)
                point_added = True
        elif step.classes_before[k] > thr:
            agent.bank.add_sample(k, step.before, False, history=rule, skip_contradicted=skip)
    if point_added and not agent.config.explain_every_reward:
        return
    for g in rewarded:  # the first rewarded goal without a C-Node of this policy
        if g not in explained:
            agent.new_pnode_and_cnode(view.goals[g], step.executed, step.before)
            return
    if point_added:  # explained: no mission goal to make
        return
    for mission, reward in drive_rewards.items():
        linked = view.goals_of_drive(mission)
        if reward and not linked and step.drives_before[mission] > thr:
            goal = agent.new_mission_goal(mission, step.after)
            agent.new_pnode_and_cnode(goal, step.executed, step.before)
            return
