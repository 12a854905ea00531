"""Known sub-goal structures, and the goals a run discovered scored against them.

A world whose task has a known chain of sub-goals (MiniGrid's DoorKey: the
key carried, then the door open, then at the goal) gives it as
``known_subgoals()``: :class:`KnownSubgoal` objects in the order the task meets
them, each a predicate over perceived states; the last is the mission's own
(terminal).

**How a discovered goal is matched.** Every perceived state has a *stage*:
the latest sub-goal of the chain that holds in it (0 when none does), so a
state with the door open and the key still carried is at the door's stage. A
goal is judged by the states its perceptual class was learned from, its
positive samples: the goal's own class, or for a top-down goal the class of
the P-Node it derives from (the states from which its policy reached the
upstream goal). It matches sub-goal *i* when at least :data:`MATCH_SHARE` of
those states are at stage *i*; otherwise it matches none (a goal of its own,
"facing the key", say, that the known structure does not name).

**Precision** is the share of the discovered goals (mission goals left out:
they were given, not discovered) that match a known sub-goal; **recall** the
share of the known sub-goals before the terminal one that at least one
discovered goal matches; both are computed by scikit-learn's ``precision_score`` and
``recall_score`` over those claims.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from emdb_kg.loop.compiled import compile_memory, local_name
from emdb_kg.memory import LongTermMemory

__all__ = [
    "MATCH_SHARE",
    "DiscoveredGoal",
    "KnownSubgoal",
    "SubgoalScore",
    "discovered_goals",
    "score_goals",
    "stages",
]

MATCH_SHARE = 0.9
"""The share of a goal's positive samples that must be at one stage for it to match."""


@dataclass(frozen=True)
class KnownSubgoal:
    """One sub-goal of a task's known structure: a name, a label and a predicate."""

    name: str
    """A short name (``carrying_key``)."""
    label: str
    """The readable name (``Carrying the key``)."""
    holds: Callable[[np.ndarray], np.ndarray]
    """Perceived states (n, D) -> (n,) booleans: where the sub-goal is met."""
    terminal: bool = False
    """The mission's own sub-goal (the task's success)."""


class _Bank(Protocol):
    def positives(self, k: int) -> np.ndarray: ...


@dataclass(frozen=True)
class DiscoveredGoal:
    """A goal of a memory with the states its perceptual class was learned from."""

    name: str
    label: str
    origin: str
    """``mission``, ``top-down``, ``bottom-up`` or ``environment-effect``."""
    points: np.ndarray = field(repr=False)


def stages(known: Sequence[KnownSubgoal], points: np.ndarray) -> np.ndarray:
    """The stage of each state: 1 + the position of the latest sub-goal met (0: none)."""
    x = np.atleast_2d(np.asarray(points, dtype=np.float64))
    stage = np.zeros(x.shape[0], dtype=np.int64)
    if x.shape[0] == 0:
        return stage
    for i, subgoal in enumerate(known, start=1):
        stage[np.asarray(subgoal.holds(x), dtype=bool)] = i
    return stage


def discovered_goals(
    memory: LongTermMemory, bank: _Bank, policies: Sequence[str]
) -> list[DiscoveredGoal]:
    """Every goal of ``memory`` in creation order, with its class's positive samples."""
    view = compile_memory(memory, list(policies))
    labels = {row["goal"]: row["label"] or "" for row in memory.query("goals").values()}
    return [
        DiscoveredGoal(
            local_name(goal),
            str(labels.get(str(goal), "")),
            _ORIGINS.get(local_name(view.goal_origin[g]), local_name(view.goal_origin[g])),
            np.asarray(bank.positives(int(view.goal_class[g])), dtype=np.float64),
        )
        for g, goal in enumerate(view.goals)
    ]


_ORIGINS = {
    "Mission": "mission",
    "TopDown": "top-down",
    "BottomUp": "bottom-up",
    "EnvironmentEffect": "environment-effect",
}


@dataclass(frozen=True)
class SubgoalScore:
    """How a run's goals meet a known structure (see the module docstring)."""

    matches: dict[str, str | None]
    """Each discovered goal's name -> the known sub-goal it matches (or None)."""
    shares: dict[str, float]
    """Each discovered goal's name -> the share of its samples at its commonest stage."""
    found: dict[str, list[str]]
    """Each known sub-goal -> the discovered goals that match it."""
    precision: float | None
    """Matched discovered goals / discovered goals (None when there are none)."""
    recall: float | None
    """Known sub-goals before the terminal one with a match / those sub-goals."""

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "matches": self.matches,
            "shares": self.shares,
            "found": self.found,
            "precision": self.precision,
            "recall": self.recall,
        }


def score_goals(
    goals: Sequence[DiscoveredGoal],
    known: Sequence[KnownSubgoal],
    *,
    share: float = MATCH_SHARE,
) -> SubgoalScore:
    """Match each discovered goal to a known sub-goal and count precision and recall.

    >>> on = KnownSubgoal("on", "Light on", lambda x: x[:, 0] > 0.5, terminal=True)
    >>> lit = DiscoveredGoal("G2", "", "top-down", np.array([[0.9], [1.0]]))
    >>> score_goals([lit], [on]).matches
    {'G2': 'on'}
    """
    matches: dict[str, str | None] = {}
    shares: dict[str, float] = {}
    found: dict[str, list[str]] = {k.name: [] for k in known}
    for goal in goals:
        if goal.origin == "mission":
            continue
        stage = stages(known, goal.points)
        if stage.size == 0:
            matches[goal.name], shares[goal.name] = None, 0.0
            continue
        counts = np.bincount(stage, minlength=len(known) + 1)
        top = int(np.argmax(counts))
        shares[goal.name] = float(counts[top] / stage.size)
        matched = known[top - 1].name if top > 0 and shares[goal.name] >= share else None
        matches[goal.name] = matched
        if matched is not None:
            found[matched].append(goal.name)
    from sklearn.metrics import precision_score, recall_score

    targets = [k.name for k in known if not k.terminal]
    precision = recall = None
    if matches:  # every discovered goal claims a sub-goal; the claim holds where it matched
        held = [int(m is not None) for m in matches.values()]
        precision = float(precision_score(held, [1] * len(held), zero_division=0.0))
    if targets:  # every known sub-goal wants a goal; it has one where one matched
        have = [int(bool(found[t])) for t in targets]
        recall = float(recall_score([1] * len(have), have, zero_division=0.0))
    return SubgoalScore(matches, shares, found, precision, recall)
