"""Goals and sub-goal links valued by what they bring the mission (the ``lifelong`` method).

The paper's loop gives a goal the activation of its drive and of the goals above
it, and never asks what reaching it brings them; so intrinsic goals and links
that do not pay keep pulling, and a long run gets worse. This module is the one
place that values them, from the agent's own trials, and that the agent consults
where activations flow (``Agent.goal_activations`` and ``Agent.policy_activations``).
Each mechanism has a switch of its own in :class:`ValueConfig`, so that each can be
measured alone; the paper's presets have all of them off.

**Value** (``links``). For a sub-goal link c -> u, over the trials in which c was
reached (rewarded): how often u's reward came at or after c's first reach, against
how often u's reward came at all, over all trials (:func:`link_value`, the lift of u
given c):

    p1 = (k1 + 1) / (n1 + 2)        p = (k + 1) / (n + 2)
    value = min(1, p1 / p)

shrunk towards the link's prior (1 for a link made in this task, 0 for one carried from
another) by ``prior_trials`` trials of evidence. A sub-goal after which u comes at least
as often as it comes at all is worth its full share; one after which u comes seldom,
while it does come otherwise, is worth little. An upstream goal that never rewards says
nothing against its sub-goals: with k = 0 the ratio reads (n + 2) / (n1 + 2), at least
1, so a link made here keeps its full share, and a carried one climbs to n1 / (n1 + 1)
as its sub-goal is reached in the new task, before the goal above it has rewarded there
(taken up on trust, and brought down by the upstream rewards that then do not follow
it). Waiting instead for the upstream reward (weighing the estimate by min(n1, k)) was
measured over 20 transfer runs: one of them never left a loop its carried memory held it
in, since nothing pulled it along the routes the memory could not yet prove
(``docs/results/transfer-screens/``). (A contrast with the trials that did not reach c
would call each of two alternative routes worthless, since u comes by the other; the
lift does not.) The counts are discounted by ``decay`` at every trial, so the value
follows a task that changes. A goal's value is the same estimate against the rewards of
the pursued missions (the mission is the root); a mission goal's value is 1. Activation
flows through a link at attenuation x value x the upstream goal's activation. A link or
goal whose value stays below ``retire_below`` over ``min_evidence`` trials of reaching
it is *retired*: it carries no activation (a retired goal gets none at all). It is
recorded in the graph with its evidence (``emdb:Retirement``), never deleted, and
returns when its value climbs over ``restore_above`` on the evidence that still comes in
(a goal is still reached now and then, by novelty or on the way to others). A goal whose
reward cannot come from the current state (an effect already present; a top-down goal
whose P-Node is already active, so its activation cannot rise by the delta) is
*satisfied*: it brings nothing now, so it takes no activation and passes none to its
sub-goals (``satisfied``).

**Holding** (``holding``, a switch of its own, off in every preset). The lift asks
whether u comes after c at all; a sub-goal that the robot reaches and then undoes (drop
the key, pick it up again) still sees u later, by another way, as often as u comes at
all, and keeps its full share while it loops. With ``holding``, a trial's following is
the share of c's reaches that handed the state over (:func:`held_share`): u's reward came
at the reach's step or later, while the reach still held (a top-down goal's class stays at
1 - delta or more, an effect stays present) and before c was reached again. A link is
made because u's C-Nodes apply where c is reached, so a step towards u hands over at
almost every reach, and an undo at none. The trials without u, and a carried link's
trust, are counted as before.

**Measured links** (``links``). Bottom-up discovery links a goal under another when
its classifier estimates say that reaching the first puts the robot where the second's
C-Nodes apply; some such pairs it never links (a goal "door opened or closed" is not
inside the P-Node "door open, facing it", since its class holds the closings too), and
once such an effect goal is learned the paper gives it no floor either: nothing pulls
it, and the run falls back to novelty. So the same relation is also measured on what
the robot lives, for the hand-overs that matter most, from an effect goal to a mission:
each reach of an effect goal counts, and it is a hand-over to a mission when the mission
is reached later in the trial, before the goal is reached again (of a goal reached again
and again, only the last reach before the mission counts; a reach at the very step that
reaches the mission does not precede it). So a step the mission needs (a pick-up before a
delivery, a door opened before the goal) hands over at almost every reach, however many
steps the mission takes after it, and an effect that comes about on every way, wanted or
not (a row changed while driving), at few of its reaches. Discounted as the values are,
the share of an effect goal's reaches that handed over to a mission, shrunk to 0 by
``prior_trials``, is a measured link from that goal to that mission. A goal uses its
measured links only where its drive and its graph links bring it nothing in this state (where
the graph has a route, its links and their values decide; a measured link beside them
would only compete with them): activation then flows through them at the attenuation
times that share, as through a graph link (the walk repeats until it settles, since
measured links need not follow the graph's order). A mission whose drive is off
carries nothing through them.

These activations steer the *choice* (``Agent.valued_goal_activations``). The
rewards, points and antipoints, and the discovery mechanisms, read the paper's
activations, so that lifelong learns from what it lives what the paper's loop would
learn, with one exception: a goal that only a measured link makes active learns as an
active goal (they read the larger of the two activations), since a goal the robot
pursues but whose C-Nodes never get a point could never widen them to the states it is
pursued from (a learned effect goal with no floor and no link gets no point in the
paper's loop, its C-Nodes freeze, and novelty is left to do its work).

**Fading** (``fade``). The floor external effectance puts under an unlearned effect
goal is scaled by the goal's measured learning progress: the change of its class's
confidence over the last ``progress_window`` trials, over ``progress_scale`` (at most
1). A goal whose confidence no longer moves, because it is reached reliably or can
never be learned, stops competing on its own account (what its links bring stays).

**Exploitation** (``exploit``). Where a mission goal's C-Node covers the state (its
P-Node's activation is above ``cover_threshold``), the world policies are chosen from
the mission's C-Nodes alone: no intrinsic goal, internal policy or novelty competes.
The agent still explores there with the probability 1 - c, c the confidence of the
covering C-Node's P-Node: a schedule measured, not set, that falls as the P-Node
proves itself.

**Returns** (``returns``). The goal values say which goals serve the mission, not which
of the C-Nodes that cover a state serves it soonest: a C-Node of a goal deep in a chain
may undo the progress of the step before (put a fruit back down that it just picked up)
and still see the mission rewarded later in the trial. So every C-Node's *return* is
measured on what the robot lives, as the reference's later utility models and h-DQN learn
a goal's worth from the extrinsic reward: each step, the most active C-Node of the
executed policy has run; the next mission reward of the trial, ``k`` steps later, gives
every run since the last one the return ``return_discount ** k``, and a run no reward
followed returns 0; runs, returns and their squares are discounted by ``decay`` a trial.
Where two or more C-Nodes with a measured return cover the state (active, their P-Node
above ``cover_threshold``) and one is :func:`clearly_best` (its mean return ahead of
every other policy's by ``return_margin`` standard errors of both), the agent runs its
policy, but for the share 1 - c of exploration, c its P-Node's confidence. Where the
returns say nothing clear (in a long task whose returns are all small and alike, say),
the choice stays the softmax over activations. The returns are written on the C-Nodes
(``emdb:value``, its runs as ``emdb:valueEvidence``).

The ``lifelong`` preset also lets top-down discovery build chains of any depth
(``chains``, ``TopDownConfig.max_chain_depth``; the paper's ``combined`` keeps depth 1):
a goal two levels down is what gives a step like asking for a fruit, which no goal of
depth 1 rewards, a C-Node; the returns then choose among the deeper goals' C-Nodes. And
it explains every rewarded goal by a C-Node of the policy that reached it (``explain``,
``MethodConfig.explain_every_reward``, in :mod:`emdb_kg.loop.learning`): the step's point
goes to the C-Node of the most active rewarded goal, and a rewarded goal without a C-Node
of that policy gets one, so that a goal rewarded beside another has C-Nodes for the
values and returns to choose by, and a goal nearer the mission learns the states where a
co-rewarded goal's C-Node is the more active. Its P-Nodes' confidence counts an antipoint
as a miss only where the class predicted the state inside (``confidence``,
``MethodConfig.confidence_by_prediction``, the ``"predicted"`` rule of
:meth:`~emdb_kg.perception.bank.ClassifierBank.add_sample`): the reference counts every
antipoint, so a C-Node whose policy is often tried, and fails, just beside its class's
border (toggling one turn away from a door) keeps a confidence near its share of points
however well its class reads those states, and top-down discovery never makes its P-Node
the goal that would pull the right policy there.

**Transfer.** A memory carried into a new task keeps its nodes, but its values are
estimated again from the new task's trials: the evidence starts empty and the carried
links start at a prior of 0, so a carried mission whose meaning changed pulls through
none of its old links until their sub-goals are reached in the new task; from then on
the new task's evidence values them (above: on trust until the goal above rewards). The
``lifelong`` preset also holds, for the classes the memory brings, every perceived
dimension that no sample of the old task varied in at the value it always had
(``held``, ``MethodConfig.hold_carried_inputs``, :mod:`emdb_kg.perception.held`): a class
taught where the goal square's offsets always read 0 otherwise reads a new task's state
by offsets it never learned, and a carried goal whose every point describes that state
can read 0.00 there, stay unsatisfied and pull its sub-goals. And its top-down goals keep
the meaning they were carried with (``meaning``, ``MethodConfig.keep_carried_meanings``):
each reads a copy of its P-Node's class as carried, which no longer learns, while the
P-Node's class learns where its C-Node applies in the new task; otherwise a C-Node failing
for a carried goal that misreads the new task narrows the goal above it too.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from rdflib import URIRef

from emdb_kg.errors import ConfigError
from emdb_kg.loop.compiled import MemoryView
from emdb_kg.loop.topdown import InternalEffectance

if TYPE_CHECKING:
    from emdb_kg.loop.agent import Agent
    from emdb_kg.loop.effectance import EffectRule
    from emdb_kg.loop.learning import Step

__all__ = ["GoalValues", "ValueConfig", "clearly_best", "held_share", "link_value"]


@dataclass(frozen=True)
class ValueConfig:
    """The ``lifelong`` method's mechanisms and constants (one setting for every world)."""

    links: bool = False
    """Value every goal and link from the trials; links carry activation by their value;
    what stays worthless is retired; an effect goal's hand-overs to a mission are
    measured links where the graph brings it nothing."""
    holding: bool = False
    """Value a link by the share of its sub-goal's reaches that handed the state over to
    the upstream goal (its reward came while the reach still held, :func:`held_share`),
    not by whether the upstream reward came at all after the first reach. Read only with
    ``links``."""
    satisfied: bool = False
    """A goal whose reward cannot come from the current state takes no activation."""
    fade: bool = False
    """Scale an effect goal's exploration floor by its measured learning progress."""
    exploit: bool = False
    """Where a mission's C-Node covers the state, choose from the mission's C-Nodes
    (but for a measured share of exploration)."""
    decay: float = 0.98
    """Every trial, the evidence so far counts this much (about 50 trials of memory)."""
    prior_trials: float = 1.0
    """The prior value counts as this many trials of evidence."""
    min_evidence: float = 10.0
    """A link or goal is retired only after this much (discounted) evidence."""
    retire_below: float = 0.1
    """Retire a link or goal whose value falls below this."""
    restore_above: float = 0.2
    """A retired link or goal returns once its value climbs above this."""
    progress_window: int = 20
    """Learning progress: the confidence's change over this many trials."""
    progress_scale: float = 0.05
    """A change of this much over the window keeps the full floor."""
    cover_threshold: float = 0.5
    """A mission C-Node covers the state when its P-Node's activation is above this."""
    returns: bool = False
    """Measure every C-Node's return to the missions; where a covering C-Node's return is
    clearly the best, choose its policy (but for a measured share of exploration)."""
    return_discount: float = 0.7
    """A mission reward ``k`` iterations after a C-Node's policy ran returns this ** k."""
    return_margin: float = 2.0
    """Clearly the best: ahead of every other policy's covering C-Node by this many
    standard errors of both returns."""

    def __post_init__(self) -> None:
        if not 0.0 < self.decay <= 1.0:
            raise ConfigError(f"value decay must lie in (0, 1], not {self.decay}")
        if self.retire_below > self.restore_above:
            raise ConfigError("retire_below must not exceed restore_above")
        if self.progress_window < 1 or self.progress_scale <= 0.0:
            raise ConfigError("progress_window must be >= 1 and progress_scale > 0")
        if not 0.0 < self.return_discount <= 1.0 or self.return_margin < 0.0:
            raise ConfigError("return_discount must lie in (0, 1] and return_margin be >= 0")

    @property
    def any(self) -> bool:
        """Whether any mechanism is on."""
        return self.links or self.satisfied or self.fade or self.exploit or self.returns


def link_value(
    n1: np.ndarray | float,
    k1: np.ndarray | float,
    n: np.ndarray | float,
    k: np.ndarray | float,
    prior: np.ndarray | float,
    prior_trials: float,
) -> np.ndarray:
    """What reaching a sub-goal brings its upstream goal, in [0, 1] (module docstring).

    ``n1`` trials reached the sub-goal, ``k1`` of them saw the upstream reward at or
    after its first reach; of all ``n`` trials, ``k`` saw the upstream reward at all.
    ``prior`` is the value before any evidence.
    """
    n1, k1, n, k = (np.asarray(a, dtype=np.float64) for a in (n1, k1, n, k))
    p1 = (k1 + 1.0) / (n1 + 2.0)
    p = (k + 1.0) / (n + 2.0)
    estimate = np.minimum(1.0, p1 / p)
    return np.asarray((n1 * estimate + prior_trials * np.asarray(prior)) / (n1 + prior_trials))


def held_share(reaches: Sequence[Sequence[float]], rewards: Sequence[float]) -> float:
    """The share of a sub-goal's ``reaches`` in a trial (each [the step that rewarded it,
    the step whose state no longer held it, inf if it held to the end], ascending) that
    handed the state over: an upstream reward (``rewards``, the steps of the upstream
    goal's rewards, ascending) came at the reach's step or later, no later than the step
    that left it, and before the next reach. What ``ValueConfig.holding`` counts as a
    trial's following: a reach that is undone before the upstream goal comes brings it
    nothing, however often the upstream goal comes later by another way."""
    if not reaches:
        raise ValueError("a share of no reaches")
    handed = 0
    for i, (step, left) in enumerate(reaches):
        end = left if i + 1 == len(reaches) else min(left, reaches[i + 1][0] - 1)
        j = bisect.bisect_left(rewards, step)
        if j < len(rewards) and rewards[j] <= end:
            handed += 1
    return handed / len(reaches)


def clearly_best(
    mean: Sequence[float], error: Sequence[float], policies: Sequence[int], margin: float
) -> int | None:
    """The position of the return that is clearly the best, if one is: the highest mean
    (the first, if tied), whose lower bound (``margin`` standard errors under it) is above
    the upper bound of every return of another policy; None if there is none, or no
    other policy. (A handful of returns at a time: Python floats, not numpy.)"""
    if not len(mean):
        return None
    best = max(range(len(mean)), key=mean.__getitem__)
    rivals = [i for i in range(len(mean)) if policies[i] != policies[best]]
    if not rivals:
        return None
    low = mean[best] - margin * error[best]
    return best if all(low > mean[i] + margin * error[i] for i in rivals) else None


def _explores(agent: Agent, confidence: float) -> bool:
    """Whether the agent explores instead of taking a known choice this time: with the
    probability 1 - ``confidence``, the schedule exploitation and the returns share (one
    draw of the agent's generator)."""
    return bool(agent.rng.random() < 1.0 - confidence)


class _Evidence:
    """Discounted counts (n1, k1, n, k) and a prior per keyed item, in growing arrays."""

    def __init__(self) -> None:
        self.keys: list[str] = []
        self.index: dict[str, int] = {}
        self.counts = np.zeros((0, 4))
        self.prior = np.zeros(0)
        self.retired = np.zeros(0, dtype=bool)

    def positions(self, keys: list[str], prior: float) -> np.ndarray:
        """The rows of ``keys``, new ones added with ``prior``."""
        new = [k for k in keys if k not in self.index]
        if new:
            for key in new:
                self.index[key] = len(self.keys)
                self.keys.append(key)
            self.counts = np.vstack([self.counts, np.zeros((len(new), 4))])
            self.prior = np.concatenate([self.prior, np.full(len(new), prior)])
            self.retired = np.concatenate([self.retired, np.zeros(len(new), dtype=bool)])
        return np.array([self.index[k] for k in keys], dtype=np.int64)

    def add(
        self, rows: np.ndarray, reached: np.ndarray, followed: np.ndarray, upstream: np.ndarray
    ) -> None:
        """One trial's evidence for ``rows``: whether each was reached, how far its upstream
        reward followed it (1 or 0: at or after its first reach; a link's, with
        ``ValueConfig.holding``: the share of its reaches it followed while they held; 0
        where the item was not reached), whether the upstream reward came at all."""
        trial = np.ones_like(reached)
        np.add.at(
            self.counts,
            rows,
            np.stack(
                [reached.astype(np.float64), followed, trial, upstream.astype(np.float64)],
                axis=1,
            ),
        )

    def values(self, prior_trials: float) -> np.ndarray:
        """Every row's value (:func:`link_value`)."""
        n1, k1, n, k = self.counts.T
        return link_value(n1, k1, n, k, self.prior, prior_trials)

    def state(self) -> dict[str, Any]:
        return {
            "keys": list(self.keys),
            "counts": self.counts.tolist(),
            "prior": self.prior.tolist(),
            "retired": self.retired.tolist(),
        }

    def restore(self, state: dict[str, Any]) -> None:
        self.keys = [str(k) for k in state["keys"]]
        self.index = {k: i for i, k in enumerate(self.keys)}
        self.counts = np.array(state["counts"], dtype=np.float64).reshape(-1, 4)
        self.prior = np.array(state["prior"], dtype=np.float64)
        self.retired = np.array(state["retired"], dtype=bool)


@dataclass
class _Layout:
    """The value module's arrays for one compiled view."""

    view: MemoryView
    link_child: np.ndarray
    link_parent: np.ndarray
    link_rows: np.ndarray
    goal_rows: np.ndarray
    mission_goal: np.ndarray
    topdown_class: np.ndarray
    """The classes of the P-Nodes of the goals rewarded by their P-Node's rise ..."""
    topdown: list[tuple[int, int]]
    """... and (goal, class) of each of these goals."""
    cnode_class: np.ndarray
    """Every C-Node's P-Node's class."""
    mission_cnodes: list[tuple[int, int, int]]
    """(C-Node, its goal, its P-Node's class) of every C-Node of a mission goal."""
    is_effect: np.ndarray
    """(G,) bool: the environment-effect goals."""
    effect_dimension: dict[int, int]
    """Each effect goal's perceived dimension (what :meth:`GoalValues._left` reads)."""
    goal_keys: list[str]
    """Every goal's IRI as a string, the key of its evidence ..."""
    goal_index: dict[str, int]
    """... and each key's position (``view.goal_pos`` without making an IRI of it)."""
    cnode_keys: list[str]
    """Every C-Node's IRI as a string, the key of its return ..."""
    policy_cnodes: list[list[int]]
    """... and, per world policy, the positions of its C-Nodes (ascending)."""
    rule: EffectRule
    """The agent's effect rule and ..."""
    topdown_delta: float
    """... the rise that rewards a top-down goal, and ..."""
    topdown_rule: InternalEffectance
    """... the policy whose rule that rise is read by (constants of the run, read once a
    view)."""


def _link_key(child: URIRef, parent: URIRef) -> str:
    return f"{child} {parent}"


class GoalValues:
    """The lifelong method's values, retirements, fading, exploitation and returns (module
    docstring).

    The agent calls :meth:`gates` and :meth:`link_factors` in its goal walk,
    :meth:`floor_scale` on the effect floors, :meth:`exploiting` and
    :meth:`best_by_return` when it chooses, :meth:`observe` after each step and
    :meth:`end_trial` after each trial.
    """

    def __init__(self, config: ValueConfig, missions: list[str]) -> None:
        self.config = config
        self.missions = list(missions)
        self.links = _Evidence()
        self.goals = _Evidence()
        self.version = 0
        """Changes whenever a factor, a retirement, a measured link or a floor scale may have
        changed (at the end of every trial, and with every new view)."""
        self._layout: _Layout | None = None
        self._factors: tuple[tuple[int, int], list[list[float]]] | None = None
        self._handoff_edges: tuple[tuple[int, int], list[list[tuple[int, float]]]] | None = None
        self._scales: tuple[tuple[int, int], list[float]] | None = None
        self._open: tuple[_Layout, int, tuple[bool, ...]] | None = None
        """The goals not retired, for a layout and version (:meth:`_open_goals`)."""
        self._link_values = np.zeros(0)
        self._goal_values = np.zeros(0)
        self._fade: dict[str, float] = {}
        self._history: dict[str, list[float]] = {}
        self._spans: dict[int, list[list[float]]] = {}
        """Per goal position: every reach of this trial, as [the step that rewarded it, the
        step whose state no longer held it (inf while it holds)], ascending."""
        self._holding: set[int] = set()
        """The goals whose latest reach still holds (read with ``ValueConfig.holding``)."""
        self._mission_last: dict[str, int] = {}
        self._step = 0
        self._carried_prior = 1.0
        self._reaches: dict[str, float] = {}
        """Per goal: its (discounted) reaches, for the hand-over rates."""
        self._handoffs: dict[str, dict[str, float]] = {}
        """Per effect goal, per mission goal: the (discounted) reaches after which the
        mission was reached before the effect goal was reached again in the trial."""
        self._waiting: set[str] = set()
        """The effect goals reached since the trial's last mission reward (each by its latest
        reach), which the next mission reward hands over."""
        self.retirements: list[dict[str, Any]] = []
        self._returns: dict[str, list[float]] = {}
        """Per C-Node: its (discounted) runs, and the sums of their returns and squares."""
        self._running: list[tuple[str, int]] = []
        """This trial's C-Node runs no mission reward followed yet: (C-Node, step)."""
        self._return_step = 0

    # ------------------------------------------------------------ layout

    def layout(self, agent: Agent) -> _Layout:
        """The arrays of the agent's current view (rebuilt when the view is new)."""
        view = agent.view
        if self._layout is not None and self._layout.view is view:
            return self._layout
        children: list[int] = []
        parents: list[int] = []
        for child, ups in enumerate(view.goal_parents):
            for parent, _ in ups:
                children.append(child)
                parents.append(parent)
        link_keys = [
            _link_key(view.goals[c], view.goals[p]) for c, p in zip(children, parents, strict=True)
        ]
        goal_keys = [str(g) for g in view.goals]
        topdown = np.array([p is not None for p in view.goal_derived], dtype=bool)
        is_effect = np.zeros(len(view.goals), dtype=bool)
        is_effect[[g for g, _ in view.effect_goals]] = True
        missions = np.array([d is not None for d in view.goal_drive], dtype=bool)
        cnode_class = view.cnode_class
        old = self._layout
        layout = _Layout(
            view=view,
            link_child=np.array(children, dtype=np.int64),
            link_parent=np.array(parents, dtype=np.int64),
            link_rows=self.links.positions(link_keys, self._carried_prior),
            goal_rows=self.goals.positions(goal_keys, self._carried_prior),
            mission_goal=missions,
            topdown_class=view.goal_class[topdown] if len(view.goals) else np.zeros(0, np.int64),
            topdown=[(g, int(view.goal_class[g])) for g in np.flatnonzero(topdown).tolist()],
            cnode_class=cnode_class,
            mission_cnodes=[
                (c, g, k)
                for c, (g, k) in enumerate(
                    zip(view.cnode_goal.tolist(), cnode_class.tolist(), strict=True)
                )
                if missions[g]
            ],
            is_effect=is_effect,
            effect_dimension=dict(view.effect_goals),
            goal_keys=goal_keys,
            goal_index={k: g for g, k in enumerate(goal_keys)},
            cnode_keys=[str(c) for c in view.cnodes],
            policy_cnodes=[
                np.flatnonzero(view.cnode_policy == p).tolist() if view.cnodes else []
                for p in range(len(agent.domain))
            ],
            rule=agent.effect_rule,
            topdown_delta=agent.topdown_delta,
            topdown_rule=cast(InternalEffectance, agent.internal[InternalEffectance.name]),
        )
        if old is not None:  # this trial's reaches move to the new positions
            moved = {str(old.view.goals[g]): s for g, s in self._spans.items()}
            self._spans = {layout.goal_index[k]: s for k, s in moved.items()}
            self._holding = {layout.goal_index[str(old.view.goals[g])] for g in self._holding}
        self._layout = layout
        self._refresh_values()
        return layout

    def _refresh_values(self) -> None:
        cfg = self.config
        self._link_values = self.links.values(cfg.prior_trials)
        self._goal_values = self.goals.values(cfg.prior_trials)
        self.version += 1

    # ------------------------------------------------------------ what the walk reads

    def link_factors(self, agent: Agent) -> list[list[float]]:
        """Per goal, per upstream link (in ``view.goal_parents`` order): the share of the
        upstream activation the link carries (its value; 0 once retired)."""
        layout = self.layout(agent)
        if self._factors is not None and self._factors[0] == (id(layout), self.version):
            return self._factors[1]
        view = layout.view
        factors: list[list[float]] = [[] for _ in view.goals]
        self._factors = ((id(layout), self.version), factors)
        if not self.config.links:
            for g, ups in enumerate(view.goal_parents):
                factors[g] = [1.0] * len(ups)
            return factors
        values = np.where(
            self.links.retired[layout.link_rows], 0.0, self._link_values[layout.link_rows]
        )
        for child, value in zip(layout.link_child.tolist(), values.tolist(), strict=True):
            factors[child].append(value)
        return factors

    def handoffs(self, agent: Agent) -> list[list[tuple[int, float]]] | None:
        """Per goal, the measured links the walk may add (module docstring): for an effect
        goal, (goal it hands the state over to, the share of its reaches that did, shrunk
        to 0 by ``prior_trials``); None without values."""
        if not self.config.links:
            return None
        layout = self.layout(agent)
        if self._handoff_edges is not None and self._handoff_edges[0] == (
            id(layout),
            self.version,
        ):
            return self._handoff_edges[1]
        index = layout.goal_index
        edges: list[list[tuple[int, float]]] = [[] for _ in layout.view.goals]
        for key, counts in self._handoffs.items():
            g = index.get(key)
            if g is None:
                continue
            reaches = self._reaches.get(key, 0.0) + self.config.prior_trials
            for other, m in sorted(counts.items()):
                h = index.get(other)
                if h is not None and m > 0.0:
                    edges[g].append((h, m / reaches))
        self._handoff_edges = ((id(layout), self.version), edges)
        return edges

    def gates(self, agent: Agent, classes: np.ndarray) -> tuple[bool, ...]:
        """Per goal, whether it may take activation now (not retired, not satisfied).

        ``classes``: the classes' activations in the current state (those of the
        top-down goals' P-Nodes at least). A tuple of Python bools, since the walk reads
        it goal by goal and keys its result by it, once an iteration."""
        layout = self.layout(agent)
        open_ = self._open_goals(layout)
        if not self.config.satisfied or not open_:
            return open_
        # a few goals: numpy scalars compared one by one, as the arrays' elements would be
        state, rule = agent.state, layout.rule
        closed = [g for g, d in layout.view.effect_goals if rule.present(state[d])]
        top = 1.0 - layout.topdown_delta
        closed += [g for g, k in layout.topdown if classes[k] >= top]
        if not closed:
            return open_
        gates = list(open_)
        for g in closed:
            gates[g] = False
        return tuple(gates)

    def _open_goals(self, layout: _Layout) -> tuple[bool, ...]:
        """Per goal, whether it is not retired (a mission goal never is), kept per layout
        and version (a retirement changes the version)."""
        kept = self._open
        if kept is not None and kept[0] is layout and kept[1] == self.version:
            return kept[2]
        open_ = np.ones(len(layout.view.goals), dtype=bool)
        if self.config.links:
            open_ &= ~self.goals.retired[layout.goal_rows] | layout.mission_goal
        gates = tuple(open_.tolist())
        self._open = (layout, self.version, gates)
        return gates

    def needed_classes(self, agent: Agent) -> np.ndarray:
        """The classes the gates read (the top-down goals' P-Nodes' classes)."""
        layout = self.layout(agent)
        if not self.config.satisfied and not self.config.links:
            return np.zeros(0, dtype=np.int64)
        return layout.topdown_class

    def floor_scale(self, agent: Agent, g: int) -> float:
        """The share of its exploration floor goal ``g`` keeps (1 without fading)."""
        return self.floor_scales(agent)[g]

    def floor_scales(self, agent: Agent) -> list[float]:
        """Every goal's :meth:`floor_scale`, by position (kept while nothing changed)."""
        layout = self.layout(agent)
        if self._scales is not None and self._scales[0] == (id(layout), self.version):
            return self._scales[1]
        keys = layout.goal_keys
        if self.config.fade:
            scales = [self._fade.get(key, 1.0) for key in keys]
        else:
            scales = [1.0] * len(keys)
        self._scales = ((id(layout), self.version), scales)
        return scales

    def exploiting(self, agent: Agent, goals: np.ndarray, classes: np.ndarray) -> np.ndarray | None:
        """(C,) bool: the C-Nodes to choose from when a mission's C-Node covers the state
        and the agent does not explore this time (None: choose as the paper does).
        ``goals`` and ``classes``: the iteration's activations."""
        if not self.config.exploit:
            return None
        view = agent.view
        if not view.cnodes:
            return None
        layout = self.layout(agent)
        thr = agent.config.activation_threshold
        cover = self.config.cover_threshold
        # most iterations end here: no mission goal active, or none of its C-Nodes covering
        # (a few numpy scalars compared, as the arrays' elements would be)
        active = [(c, k) for c, g, k in layout.mission_cnodes if goals[g] > thr]
        if not any(classes[k] > cover for _, k in active):
            return None
        mission = np.zeros(len(view.cnodes), dtype=bool)
        mission[[c for c, _ in active]] = True
        covering = mission & (classes[layout.cnode_class] > cover)
        confidence = agent.bank.confidence()[layout.cnode_class]
        if _explores(agent, float(np.max(np.where(covering, confidence, 0.0)))):
            return None
        return mission

    def best_by_return(
        self, agent: Agent, cnodes: np.ndarray, classes: np.ndarray
    ) -> np.ndarray | None:
        """(C,) bool: the one C-Node to choose from, when among the C-Nodes that cover the
        state (active, their P-Node above ``cover_threshold``) one's measured return is
        :func:`clearly_best` and the agent does not explore this time (the share 1 - c,
        c its P-Node's confidence); else None. ``cnodes`` and ``classes``: the
        iteration's activations."""
        if not self.config.returns:
            return None
        view = agent.view
        layout = self.layout(agent)
        keys = layout.cnode_keys
        thr = agent.config.activation_threshold
        covering = (cnodes > thr) & (classes[layout.cnode_class] > self.config.cover_threshold)
        returns = self._returns
        known = [
            (c, got)
            for c in covering.nonzero()[0].tolist()
            if (got := returns.get(keys[c])) is not None and got[0] >= 1.0
        ]
        if len(known) < 2:
            return None
        mean = [got[1] / got[0] for _, got in known]
        error = [
            math.sqrt(max(0.0, got[2] / got[0] - m * m) / got[0])
            for (_, got), m in zip(known, mean, strict=True)
        ]
        policies = [int(view.cnode_policy[c]) for c, _ in known]
        best = clearly_best(mean, error, policies, self.config.return_margin)
        if best is None:
            return None
        c = known[best][0]
        if _explores(agent, float(agent.bank.confidence()[layout.cnode_class[c]])):
            return None
        chosen = np.zeros(len(view.cnodes), dtype=bool)
        chosen[c] = True
        return chosen

    def cnode_return(self, cnode: URIRef) -> tuple[float, float] | None:
        """A C-Node's (discounted) runs and mean return, if it has run."""
        got = self._returns.get(str(cnode))
        if got is None or got[0] <= 0.0:
            return None
        return got[0], got[1] / got[0]

    def _observe_returns(self, agent: Agent, step: Step) -> None:
        """The step's run: the most active C-Node of the executed policy (above the
        threshold, among those the step chose from) ran; a mission reward closes every open
        run of the trial with the discount to the power of the steps since it."""
        self._return_step += 1
        policy = agent.domain_index.get(step.executed)
        before = step.cnodes_before
        if policy is not None and before.size:
            layout = self.layout(agent)
            keys = layout.cnode_keys
            mine = layout.policy_cnodes[policy]
            if mine and mine[-1] >= before.size:
                # the C-Nodes the step made itself are not among those it chose from
                mine = [c for c in mine if c < before.size]
            if mine:
                acts = before.tolist()
                c = max(mine, key=acts.__getitem__)  # the first of the most active, as argmax
                if acts[c] > agent.config.activation_threshold:
                    self._running.append((keys[c], self._return_step))
        if any(step.drive_rewards.values()):
            gamma = self.config.return_discount
            for key, start in self._running:
                got = self._returns.setdefault(key, [0.0, 0.0, 0.0])
                value = gamma ** (self._return_step - start)
                got[0] += 1.0
                got[1] += value
                got[2] += value * value
            self._running = []

    def _end_returns(self) -> None:
        """The runs no mission reward followed return 0; the evidence so far counts
        ``decay`` as much."""
        for key, _ in self._running:
            self._returns.setdefault(key, [0.0, 0.0, 0.0])[0] += 1.0
        self._running = []
        self._return_step = 0
        decay = self.config.decay
        for got in self._returns.values():  # in place: nothing else holds these lists
            got[0] *= decay
            got[1] *= decay
            got[2] *= decay

    # ------------------------------------------------------------ evidence

    def observe(self, agent: Agent, step: Step) -> None:
        """Record which goals (and missions) the step rewarded, for this trial's evidence,
        and where the reached effect goals handed the state over to."""
        if self.config.returns:
            self._observe_returns(agent, step)
        if not self.config.links:
            return
        layout = self.layout(agent)
        reached = _reached(agent, layout, step)
        missions = [m for m, rewarded in step.drive_rewards.items() if rewarded]
        left = self._left(layout, step) if self._holding else []
        self.reached(reached, missions, left)
        self._observe_handoffs(layout, reached)

    def _observe_handoffs(self, layout: _Layout, reached: list[int]) -> None:
        """A mission this step reached takes over every effect goal's reach still waiting
        (made at an earlier step of the trial, not followed by another reach of the goal);
        then every effect goal this step reached counts the reach and waits (a reach it made
        before and that still waits is not handed over)."""
        keys = layout.goal_keys
        if self._waiting:
            missions = [keys[g] for g in reached if layout.mission_goal[g]]
            if missions:
                for key in sorted(self._waiting):
                    counts = self._handoffs.setdefault(key, {})
                    for other in missions:
                        if other != key:
                            counts[other] = counts.get(other, 0.0) + 1.0
                self._waiting = set()
        for g in reached:
            if layout.is_effect[g]:
                key = keys[g]
                self._reaches[key] = self._reaches.get(key, 0.0) + 1.0
                self._waiting.add(key)

    def _left(self, layout: _Layout, step: Step) -> list[int]:
        """The goals whose latest reach held before the step and no longer holds after it:
        a top-down goal's class fell under 1 - delta (where its goal would be satisfied), an
        effect is no longer present. (A mission's reach holds to the trial's end.)"""
        view, rule, top = layout.view, layout.rule, 1.0 - layout.topdown_delta
        derived, effects = view.goal_derived, layout.effect_dimension
        after, classes = step.after, step.classes_after
        left = []
        for g in sorted(self._holding):
            if derived[g] is not None:
                if classes[view.goal_class[g]] < top:
                    left.append(g)
            elif g in effects and not rule.present(after[effects[g]]):
                left.append(g)
        return left

    def reached(self, goals: list[int], missions: list[str], left: Sequence[int] = ()) -> None:
        """One more step of the trial, which rewarded ``goals`` (positions in the current
        view) and the drives of ``missions``, and whose state no longer holds the latest
        reach of the goals ``left``."""
        self._step += 1
        for g in left:
            self._spans[g][-1][1] = self._step
            self._holding.discard(g)
        for g in goals:
            self._spans.setdefault(g, []).append([self._step, math.inf])
        if self.config.holding:
            self._holding.update(goals)
        for mission in missions:
            self._mission_last[mission] = self._step

    def end_trial(self, agent: Agent) -> None:
        """Add the trial's evidence, decay the old, re-value, retire and restore; measure
        the learning progress of every goal with a class of its own."""
        cfg = self.config
        layout = self.layout(agent)
        view = layout.view
        if cfg.links:
            n = len(view.goals)
            first = np.full(n, np.inf)
            last = np.full(n, -np.inf)
            for g, spans in self._spans.items():
                first[g] = spans[0][0]
                last[g] = spans[-1][0]
            self.links.counts *= cfg.decay
            self.goals.counts *= cfg.decay
            child, parent = layout.link_child, layout.link_parent
            reached = np.isfinite(first[child])
            if cfg.holding:
                followed = self._held_shares(layout)
            else:
                followed = (reached & (last[parent] >= first[child])).astype(np.float64)
            self.links.add(layout.link_rows, reached, followed, np.isfinite(last[parent]))
            missions = [self._mission_last.get(m, -math.inf) for m in self.missions]
            mission_last = max(missions, default=-math.inf)
            reached_g = np.isfinite(first)
            self.goals.add(
                layout.goal_rows,
                reached_g,
                (reached_g & (mission_last >= first)).astype(np.float64),
                np.full(n, np.isfinite(mission_last)),
            )
            self._decay_handoffs()
            self._refresh_values()
            self._retire(agent, layout)
        if cfg.fade:
            self._measure_progress(agent)
        if cfg.returns:
            self._end_returns()
        self.version += 1  # what is kept by version (factors, hand-overs, floor scales) is stale
        self._spans, self._holding, self._mission_last, self._step = {}, set(), {}, 0
        self._waiting = set()

    def _held_shares(self, layout: _Layout) -> np.ndarray:
        """Per link: the share of its sub-goal's reaches in this trial that handed the state
        over to the upstream goal (:func:`held_share`; 0 where the sub-goal was not
        reached)."""
        spans = self._spans
        shares = np.zeros(len(layout.link_child))
        for i, (c, u) in enumerate(
            zip(layout.link_child.tolist(), layout.link_parent.tolist(), strict=True)
        ):
            reaches = spans.get(c)
            if reaches:
                shares[i] = held_share(reaches, [r for r, _ in spans.get(u, [])])
        return shares

    def _retire(self, agent: Agent, layout: _Layout) -> None:
        """Retire what stays worthless over enough evidence; restore what climbs back."""
        cfg = self.config
        view = layout.view
        for evidence, values, rows, what in (
            (self.links, self._link_values, layout.link_rows, "link"),
            (self.goals, self._goal_values, layout.goal_rows, "goal"),
        ):
            n1 = evidence.counts[rows, 0]
            value = values[rows]
            retire = ~evidence.retired[rows] & (n1 >= cfg.min_evidence) & (value < cfg.retire_below)
            if what == "goal":
                retire &= ~layout.mission_goal
            restore = evidence.retired[rows] & (value > cfg.restore_above)
            for i in np.flatnonzero(retire | restore).tolist():
                row = int(rows[i])
                evidence.retired[row] = bool(retire[i])
                if what == "link":
                    subject = agent.ltm.link_iri(
                        view.goals[int(layout.link_child[i])],
                        view.goals[int(layout.link_parent[i])],
                    )
                else:
                    subject = view.goals[i]
                # counted in the graph: a carried memory's retirements keep their names
                ordinal = agent.ltm.retirements_of(subject)
                worth, seen = float(value[i]), float(n1[i])
                self.retirements.append(
                    {
                        "subject": str(subject),
                        "retired": bool(retire[i]),
                        "value": worth,
                        "evidence": seen,
                        "trial": agent.trial,
                        "iteration": agent.iteration,
                    }
                )
                if retire[i]:
                    agent.ltm.add_retirement(
                        subject,
                        ordinal=ordinal + 1,
                        value=worth,
                        evidence=seen,
                        iteration=agent.iteration,
                        trial=agent.trial,
                    )
                else:
                    agent.ltm.end_retirement(subject, ordinal=ordinal, trial=agent.trial)

    def _decay_handoffs(self) -> None:
        """The hand-over evidence so far counts ``decay`` as much at every trial."""
        decay = self.config.decay
        self._reaches = {k: n * decay for k, n in self._reaches.items()}
        self._handoffs = {
            k: {h: m * decay for h, m in counts.items()} for k, counts in self._handoffs.items()
        }

    def _measure_progress(self, agent: Agent) -> None:
        """Every effect goal's floor scale: its confidence's change over the window."""
        cfg = self.config
        view = agent.view
        confidence = agent.bank.confidence()
        for g, _ in view.effect_goals:
            key = str(view.goals[g])
            history = self._history.setdefault(key, [])
            history.append(float(confidence[view.goal_class[g]]))
            if len(history) > cfg.progress_window + 1:
                del history[0]
            if len(history) <= cfg.progress_window:
                self._fade[key] = 1.0
            else:
                progress = abs(history[-1] - history[0])
                self._fade[key] = min(1.0, progress / cfg.progress_scale)

    # ------------------------------------------------------------ what the graph keeps

    def write(self, agent: Agent) -> None:
        """Write every link's and goal's value and evidence, every measured link (an
        ``emdb:HandOver``) and every C-Node's mean return, with its runs, into the memory."""
        view = agent.view
        ltm = agent.ltm
        if self.config.returns:
            for cnode in view.cnodes:
                measured = self.cnode_return(cnode)
                if measured is not None:
                    ltm.set_value(cnode, value=measured[1], evidence=measured[0])
        if not self.config.links:
            return
        layout = self.layout(agent)
        for i, row in enumerate(layout.link_rows.tolist()):
            link = ltm.link_iri(
                view.goals[int(layout.link_child[i])], view.goals[int(layout.link_parent[i])]
            )
            ltm.set_value(
                link, value=float(self._link_values[row]), evidence=float(self.links.counts[row, 0])
            )
        for g, row in enumerate(layout.goal_rows.tolist()):
            mission = bool(layout.mission_goal[g])
            ltm.set_value(
                view.goals[g],
                value=1.0 if mission else float(self._goal_values[row]),
                evidence=float(self.goals.counts[row, 0]),
            )
        for g, edges in enumerate(self.handoffs(agent) or []):
            for h, share in edges:
                ltm.set_handover(
                    view.goals[g],
                    view.goals[h],
                    value=share,
                    evidence=self._reaches.get(str(view.goals[g]), 0.0),
                )

    def adopt(self, agent: Agent) -> None:
        """A carried memory: its values are estimated again in the new task; its links start
        at a prior of 0 (links made from now on start at 1)."""
        self._carried_prior = 0.0
        self._layout = None
        self.layout(agent)
        self._carried_prior = 1.0
        self._layout = None

    def state_dict(self) -> dict[str, Any]:
        """JSON-ready state, taken between trials."""
        return {
            "links": self.links.state(),
            "goals": self.goals.state(),
            "history": {k: list(v) for k, v in self._history.items()},
            "fade": dict(self._fade),
            "reaches": dict(self._reaches),
            "handoffs": {k: dict(v) for k, v in self._handoffs.items()},
            "retirements": list(self.retirements),
            "returns": {k: list(v) for k, v in self._returns.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict`."""
        self.links.restore(state["links"])
        self.goals.restore(state["goals"])
        self._history = {str(k): [float(x) for x in v] for k, v in state["history"].items()}
        self._fade = {str(k): float(v) for k, v in state["fade"].items()}
        self._reaches = {str(k): float(v) for k, v in state.get("reaches", {}).items()}
        self._handoffs = {
            str(k): {str(h): float(m) for h, m in v.items()}
            for k, v in state.get("handoffs", {}).items()
        }
        self.retirements = list(state["retirements"])
        self._returns = {str(k): [float(x) for x in v] for k, v in state.get("returns", {}).items()}
        self._layout = None


def _reached(agent: Agent, layout: _Layout, step: Step) -> list[int]:
    """The positions of the goals the step rewarded, by the rule of each goal's kind,
    ascending (a handful of goals a step: Python lists, not numpy masks)."""
    view = layout.view
    hit = [g for g, drive in view.drive_goals if step.drive_rewards.get(drive, False)]
    if view.effect_goals:
        rule = layout.rule
        hit += [g for g, d in view.effect_goals if rule.brought_about(step.before, step.after, d)]
    # the rule learning reads (``learning._goal_rewarded``), on the same doubles
    after, before, rewarded = step.classes_after, step.classes_before, layout.topdown_rule.rewarded
    hit += [g for g, k in layout.topdown if rewarded(float(after[k]) - float(before[k]))]
    return sorted(set(hit))
