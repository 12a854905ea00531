"""Counting a world's steps against a budget, episode by episode.

A benchmark gives every method the same budget of environment steps. A
world whose policies are macros (MiniGrid's ``go_to_key``, Taxi's
``go_to_R``) reports after each step how many primitive env steps the policy
took (``last_primitive_steps``); a world that does not say takes one per
step. Two counts are kept apart: **primitive steps** (the env's own
actions) and **policy steps** (the world's policies, one per decision). The
budget is charged the primitive steps of each policy step, and at least one:
a policy that does nothing (a macro whose target is missing) takes no
primitive step, but a decision is never free, so that a run of such
decisions spends its budget like any other and the curves' axis (the
budget spent) moves on with it.

:class:`Meter` keeps the counts and the finished episodes;
:class:`MeteredWorld` wraps a world for the e-MDB loop: it counts, records
each trial, and, once the budget is spent, ends the trial under way
(``truncated``) so that the loop stops there; the episode cut short is left
out of the series.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from emdb_kg.loop.world import Mission, StepOutcome, TrialStart, World

__all__ = ["Episode", "Meter", "MeteredWorld", "RunSeries", "primitive_steps"]


@dataclass
class Episode:
    """One finished episode (a trial) of a run."""

    primitive_steps: int = 0
    policy_steps: int = 0
    success: bool = False
    optimum: int | None = None
    """The fewest policy steps to success from its start (the world's oracle)."""
    optimum_primitive: int | None = None
    """The fewest primitive steps to success from its start."""
    spent: int = 0
    """The run's budget spent when it ended (the x of the learning curves)."""
    idle_steps: int = 0
    """Policy steps that took no primitive step (a macro with nothing to do)."""
    uses: dict[int, int] = dataclasses.field(default_factory=dict)
    """Policy steps by policy number."""


def primitive_steps(world: object) -> int:
    """The primitive steps ``world``'s last step took (1 for a world that does not say)."""
    return int(getattr(world, "last_primitive_steps", 1))


def _oracle(world: object, name: str) -> int | None:
    ask = getattr(world, name, None)
    if ask is None:
        return None
    value = ask()
    return None if value is None else int(value)


class Meter:
    """A run's step counts against its budget, and its finished episodes."""

    def __init__(self, budget: int) -> None:
        self.budget = int(budget)
        self.primitive = 0
        self.policy = 0
        self.charged = 0
        """The budget spent: each policy step's primitive steps, at least one."""
        self.episodes: list[Episode] = []
        self.current: Episode | None = None

    @property
    def spent(self) -> bool:
        """The budget is used up."""
        return self.charged >= self.budget

    def start(self, world: object) -> None:
        """A new episode begins (one under way ends, unsuccessful: a trial's length ran out)."""
        self.finish(False)
        primitive = _oracle(world, "optimum_primitive")
        policy = _oracle(world, "optimum")
        if primitive is None and policy is not None and not hasattr(world, "last_primitive_steps"):
            primitive = policy  # each policy step is one primitive step
        self.current = Episode(optimum=policy, optimum_primitive=primitive)

    def count(self, world: object, policy: int | None = None) -> int:
        """Count the step ``world`` just took (with policy number ``policy``); returns its
        primitive steps."""
        steps = primitive_steps(world)
        self.primitive += steps
        self.policy += 1
        self.charged += max(1, steps)
        if self.current is not None:
            self.current.primitive_steps += steps
            self.current.policy_steps += 1
            self.current.idle_steps += steps == 0
            if policy is not None:
                self.current.uses[policy] = self.current.uses.get(policy, 0) + 1
        return steps

    def finish(self, success: bool) -> None:
        """The episode under way ended (at a success, the world's end, a trial's length)."""
        if self.current is None:
            return
        self.current.success = bool(success)
        self.current.spent = self.charged
        self.episodes.append(self.current)
        self.current = None

    def cut(self) -> None:
        """The episode under way is cut short by the budget: it is left out."""
        self.current = None

    def close(self) -> None:
        """The run ended: an episode under way is cut short by the budget, or had ended
        at its trial's length."""
        if self.current is not None and self.spent:
            self.cut()
        self.finish(False)


class MeteredWorld:
    """A world whose steps a :class:`Meter` counts; it ends the last trial on the budget.

    Everything else (the oracle, the labels of goals, the known sub-goals) is
    the wrapped world's.
    """

    def __init__(self, world: World, meter: Meter) -> None:
        self.world = world
        self.meter = meter
        self.name: str = world.name
        self.label: str = world.label
        self.perception_names: Sequence[str] = world.perception_names
        self.policy_names: Sequence[str] = world.policy_names
        self.missions: Sequence[Mission] = world.missions
        self.trial_length: int = world.trial_length

    def __getattr__(self, name: str) -> Any:
        if name == "world":  # not set yet: no recursion while unpickling
            raise AttributeError(name)
        return getattr(self.world, name)

    def seed(self, sequence: np.random.SeedSequence) -> None:
        """Seed the wrapped world."""
        self.world.seed(sequence)

    def reset(self, trial: int, *, missions: frozenset[str]) -> TrialStart:
        """Reset the wrapped world; a new episode begins."""
        start = self.world.reset(trial, missions=missions)
        self.meter.start(self.world)
        return start

    def step(self, policy: int) -> StepOutcome:
        """Step the wrapped world and count; at the budget, end the trial under way."""
        outcome = self.world.step(policy)
        self.meter.count(self.world, policy)
        if outcome.terminal or outcome.truncated:
            self.meter.finish(outcome.terminal)
        elif self.meter.spent:
            self.meter.cut()
            outcome = dataclasses.replace(outcome, truncated=True)
        return outcome

    def state_dict(self) -> dict[str, Any]:
        """The wrapped world's state."""
        return self.world.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the wrapped world's state."""
        self.world.load_state_dict(state)


@dataclass
class RunSeries:
    """One method's run for one seed: its episodes and what it cost."""

    method: str
    seed: int
    episodes: list[Episode]
    primitive_steps: int
    policy_steps: int
    seconds: float
    goals: dict[str, Any] | None = None
    """e-MDB only: the goals discovered and how they match the known sub-goals."""
