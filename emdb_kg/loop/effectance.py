"""External effectance: environment effects become goals (paper, section 2).

A perceived value that rises by one (a hand closing on a fruit, the scale
switching on) is an *environment effect*. The first time one is seen, the
external-effectance policy has work: running it creates a goal "recreate
this effect" with a perceptual class of its own (history 300). Such a goal
rewards whenever the value jumps again; until it is learned (confidence above
0.95) its activation is at least a floor that falls as its confidence grows,
which keeps the robot trying; well below the threshold (x0.75) it counts as
unlearned again.

:class:`EffectRule` is the one place that says what a jump is, for the
detector and for the goals' rewards alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from rdflib import URIRef

from emdb_kg.loop.internal import InternalPolicy, InternalPolicyConfig

if TYPE_CHECKING:
    from emdb_kg.loop.agent import Agent
    from emdb_kg.loop.learning import Step

__all__ = ["EffectDetector", "EffectRule", "ExternalEffectance", "ExternalEffectanceConfig"]


@dataclass(frozen=True)
class ExternalEffectanceConfig(InternalPolicyConfig):
    """External effectance's constants (the reference's values)."""

    weight: float | None = 0.3
    """Its activation while a new effect waits; None turns it off."""
    goal_min_confidence: float = 0.95
    """An effect goal is learned above this confidence."""
    unlearn_factor: float = 0.75
    """A learned effect goal is unlearned again below this factor of its threshold."""
    floor: float = 0.5
    """An unlearned effect goal is active at least at floor + (1 - floor)(1 - confidence)."""
    jump: float = 1.0
    """A perceived value rising by this much is an environment effect."""
    tolerance: float | None = None
    """How close to ``jump`` a rise must be: None is the reference's ``math.isclose``
    (relative 1e-9), so only binary values can jump; 0.01 also lets a vanishing small
    fruit's size count as an effect."""


_RELATIVE = 1e-9
"""``math.isclose``'s default relative tolerance, the reference's test of a jump."""


@dataclass(frozen=True)
class EffectRule:
    """What an environment effect is: a value that was not at its top rising by ``jump``."""

    jump: float = 1.0
    tolerance: float | None = None

    def present(self, value: float) -> bool:
        """The effect is already there (the value is at its top)."""
        return value >= 1.0 - (self.tolerance or 0.0)

    def jumped(self, before: np.ndarray, after: np.ndarray) -> np.ndarray:
        """Element-wise: the value rose by ``jump`` (``math.isclose``, or within the
        tolerance)."""
        rise = after - before
        if self.tolerance is None:
            return np.abs(rise - self.jump) <= _RELATIVE * np.maximum(np.abs(rise), abs(self.jump))
        return np.abs(rise - self.jump) <= self.tolerance

    def jumped_value(self, before: float, after: float) -> bool:
        """:meth:`jumped` of one value as Python floats: for float64 values the same
        doubles and the same test, without numpy's cost per call."""
        rise = after - before
        if self.tolerance is None:
            return abs(rise - self.jump) <= _RELATIVE * max(abs(rise), abs(self.jump))
        return abs(rise - self.jump) <= self.tolerance

    def brought_about(self, before: np.ndarray, after: np.ndarray, dimension: int) -> bool:
        """The step from ``before`` to ``after`` brought the effect on ``dimension`` about:
        it was not there, and the value jumped (an effect goal's reward). On Python floats
        for float64 states, the same doubles; other dtypes take the element-wise test."""
        if before.dtype == np.float64 and after.dtype == np.float64:
            was, now = float(before[dimension]), float(after[dimension])
            return not self.present(was) and self.jumped_value(was, now)
        was_a, now_a = before[dimension : dimension + 1], after[dimension : dimension + 1]
        return not self.present(float(was_a[0])) and bool(self.jumped(was_a, now_a)[0])


@dataclass
class EffectDetector:
    """Finds new environment effects; each value is a sensor of its own."""

    rule: EffectRule
    seen: set[int] = field(default_factory=set)
    queue: list[int] = field(default_factory=list)

    def observe(self, before: np.ndarray, after: np.ndarray) -> list[int]:
        """Record the effects of one step; return the dimensions seen for the first time."""
        new = [int(d) for d in np.flatnonzero(self.rule.jumped(before, after))]
        new = [d for d in new if d not in self.seen]
        self.seen.update(new)
        self.queue.extend(new)
        return new

    def take(self) -> list[int]:
        """Empty the queue of new effects and return it."""
        queued, self.queue = self.queue, []
        return queued


class ExternalEffectance(InternalPolicy):
    """Turns each new environment effect into a goal (see the module docstring)."""

    name = "external_effectance"
    config: ExternalEffectanceConfig

    def __init__(self, config: ExternalEffectanceConfig) -> None:
        super().__init__(config)
        self.rule = EffectRule(config.jump, config.tolerance)
        self.detector = EffectDetector(self.rule)
        self.learned: dict[URIRef, bool] = {}

    def has_work(self, agent: Agent) -> bool:
        """A new effect waits to become a goal."""
        return bool(self.detector.queue)

    def run(self, agent: Agent) -> str | None:
        """A goal "recreate this effect" for every new effect."""
        for dimension in self.detector.take():
            goal = agent.new_goal(
                agent.describe_effect(dimension),
                origin="environment-effect",
                own_class=True,
                effect_dimension=dimension,
            )
            self.learned[goal] = False
        return None

    def observe(self, agent: Agent, step: Step) -> None:
        """Watch the step for effects never seen before."""
        if self.enabled:
            self.detector.observe(step.before, step.after)

    def rewarded(self, dimension: int, before: np.ndarray, after: np.ndarray) -> bool:
        """An effect goal's reward: its value jumped from below its top."""
        return self.rule.brought_about(before, after, dimension)

    def after_learning(self, agent: Agent) -> None:
        """Effect goals become learned above their threshold, and unlearned well below it."""
        if not self.learned:
            return
        cfg = self.config
        view = agent.view
        confidence = agent.bank.confidence()
        high = cfg.goal_min_confidence
        for goal, learned in self.learned.items():
            g = view.goal_pos.get(goal)
            if g is None:
                continue
            conf = float(confidence[view.goal_class[g]])
            if not learned and conf > high:
                self.learned[goal] = True
            elif learned and conf < cfg.unlearn_factor * high:
                self.learned[goal] = False

    def goal_floors(self, agent: Agent) -> dict[int, float]:
        """The floor of every unlearned effect goal, falling as its confidence rises."""
        view = agent.view
        floors: dict[int, float] = {}
        if not view.goals:
            return floors
        confidence = agent.bank.confidence()
        floor = self.config.floor
        for g, _ in view.effect_goals:
            if not self.learned.get(view.goals[g]):
                conf = float(confidence[view.goal_class[g]])
                floors[g] = floor + (1.0 - floor) * (1.0 - conf)
        return floors

    def adopt(self, agent: Agent) -> None:
        """Effects already turned into goals are not new; their learned flags are re-read."""
        view = agent.view
        confidence = agent.bank.confidence()
        for g, dimension in enumerate(view.goal_effect):
            if dimension is not None:
                self.detector.seen.add(dimension)
                conf = float(confidence[view.goal_class[g]])
                self.learned[view.goals[g]] = conf > self.config.goal_min_confidence

    def state_dict(self) -> dict[str, Any]:
        """Effects seen, waiting, and which effect goals are learned."""
        return {
            "seen": sorted(self.detector.seen),
            "queue": list(self.detector.queue),
            "learned": {str(k): v for k, v in self.learned.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict`."""
        self.detector.seen = {int(d) for d in state["seen"]}
        self.detector.queue = [int(d) for d in state["queue"]]
        self.learned = {URIRef(k): bool(v) for k, v in state["learned"].items()}
