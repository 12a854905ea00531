"""Top-down sub-goal discovery: internal effectance (paper, section 2.1).

A P-Node that is not yet the root of a goal and whose confidence reached
``min_confidence`` (0.84) gives the internal-effectance policy work: running
it turns the most confident such P-Node (above ``min_candidate``) into a goal
"reach this P-Node". That goal rewards when the P-Node's activation rises by
more than ``threshold_delta`` (0.5), and the goal of the P-Node's C-Node feeds
it at the attenuation (0.7), so it is a sub-goal of that goal. Repeating this
builds chains; ``max_chain_depth`` limits them (the paper's combined
experiment kept depth 1; top-down alone allowed any depth).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from emdb_kg.loop.compiled import MemoryView, local_name
from emdb_kg.loop.internal import InternalPolicy, InternalPolicyConfig

if TYPE_CHECKING:
    from emdb_kg.loop.agent import Agent

__all__ = ["InternalEffectance", "TopDownConfig", "topdown_candidate", "topdown_eligible"]


@dataclass(frozen=True)
class TopDownConfig(InternalPolicyConfig):
    """Internal effectance's constants (the reference's values)."""

    weight: float | None = 0.25
    """Its activation while a P-Node qualifies; None turns top-down discovery off."""
    min_confidence: float = 0.84
    """A P-Node not yet linked to a goal qualifies at this confidence."""
    min_candidate: float = 0.5
    """The most confident eligible P-Node must exceed this when the policy runs."""
    threshold_delta: float = 0.5
    """A top-down goal rewards when its P-Node's activation rises by more than this."""
    max_chain_depth: int | None = 1
    """Chains stop at this depth (None: unlimited)."""

    def __post_init__(self) -> None:
        from emdb_kg.errors import ConfigError

        if self.max_chain_depth is not None and self.max_chain_depth < 1:
            raise ConfigError("max_chain_depth must be >= 1 or None")


def topdown_eligible(view: MemoryView, max_chain_depth: int | None) -> np.ndarray:
    """(P,) bool: the P-Nodes that may still become a top-down goal.

    A P-Node qualifies when no goal derives from it yet and the goal of its
    C-Node is shallow enough for one more level.
    """
    eligible = ~view.pnode_linked & (view.pnode_goal >= 0)
    if max_chain_depth is not None and eligible.any():
        depth = view.goal_depth[np.maximum(view.pnode_goal, 0)]
        eligible &= depth < max_chain_depth
    return eligible


def topdown_candidate(
    view: MemoryView,
    confidence: np.ndarray,
    max_chain_depth: int | None,
    *,
    threshold: float,
    eligible: np.ndarray | None = None,
) -> int | None:
    """The position of the most confident eligible P-Node above ``threshold``, if any
    (``eligible``: :func:`topdown_eligible` of the view, if the caller has it)."""
    if eligible is None:
        eligible = topdown_eligible(view, max_chain_depth)
    if not eligible.any():
        return None
    scores = np.where(eligible, confidence[view.pnode_class], -1.0)
    best = int(np.argmax(scores))
    return best if scores[best] >= threshold else None


class InternalEffectance(InternalPolicy):
    """Makes a goal of a confident P-Node (see the module docstring)."""

    name = "internal_effectance"
    config: TopDownConfig

    def __init__(self, config: TopDownConfig) -> None:
        super().__init__(config)
        # the last answer and what it was computed from: the view and the confidence array
        # (both replaced, never changed, when they change), and the threshold
        self._last: tuple[MemoryView, np.ndarray, float, int | None] | None = None
        self._eligible: tuple[MemoryView, np.ndarray] | None = None  # of one view

    def _candidate(self, agent: Agent, threshold: float) -> int | None:
        view, confidence = agent.view, agent.bank.confidence()
        last = self._last
        if last is not None and last[0] is view and last[1] is confidence and last[2] == threshold:
            return last[3]
        if self._eligible is None or self._eligible[0] is not view:
            self._eligible = (view, topdown_eligible(view, self.config.max_chain_depth))
        found = topdown_candidate(
            view,
            confidence,
            self.config.max_chain_depth,
            threshold=threshold,
            eligible=self._eligible[1],
        )
        self._last = (view, confidence, threshold, found)
        return found

    def has_work(self, agent: Agent) -> bool:
        """Some eligible P-Node is confident enough."""
        return self._candidate(agent, self.config.min_confidence) is not None

    def run(self, agent: Agent) -> str | None:
        """The most confident eligible P-Node becomes a goal, a sub-goal of its C-Node's."""
        view = agent.view
        p = self._candidate(agent, self.config.min_candidate)
        if p is None:
            return None
        parent = int(view.pnode_goal[p])
        pnode = view.pnodes[p]
        what = agent.describe(agent.bank.positives(int(view.pnode_class[p])))
        goal = agent.new_goal(
            f"Reach {local_name(pnode)}" + (f": {what}" if what else ""),
            origin="top-down",
            derived_from=pnode,
            chain_depth=int(view.goal_depth[parent]) + 1,
        )
        agent.ltm.add_subgoal_link(
            goal,
            view.goals[parent],
            origin="top-down",
            attenuation=agent.config.attenuation,
            iteration=agent.iteration,
            trial=agent.trial,
        )
        return None

    def rewarded(self, rise: float) -> bool:
        """A top-down goal's reward: its P-Node's activation rose by more than the delta."""
        return rise > self.config.threshold_delta
