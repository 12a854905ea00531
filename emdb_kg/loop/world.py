"""The ``World`` interface: what the e-MDB loop needs of a task, and nothing more.

The cognitive loop of the paper's section 2 acts in a world: it perceives a
few values in [0, 1], runs one of the world's policies per iteration, and is
moved by the world's missions (needs whose drive reads an input from the
world). The fruit shop of section 3 is one such world (``sim.world``); any
Gymnasium environment is another (``sim.gym_world``); a user's task is a
third. The loop imports no world: it sees only this protocol, as a
Gymnasium env knows nothing of its agents.

A world gives:

- ``perception_names`` and ``policy_names``: what it shows and what can be done;
- ``missions``: its needs, each with a label and whether reaching it ends a
  trial (the terminal goal); ``trial_length``: the most iterations of a trial;
- ``seed(sequence)``: once, before the first trial, from the run's seed;
- ``reset(trial, missions=...)``: the next trial's start (its curriculum is the
  world's business: which missions are live, which phase the trial is in);
- ``step(policy)``: run one policy; the new perception, every mission's drive
  input, and whether the terminal goal was reached;
- ``state_dict()`` / ``load_state_dict(state)``: JSON-ready state, taken between
  trials, so that a checkpoint resumes the same series;
- optionally ``optimum()``: the fewest steps that reach the terminal goal from
  the reset state (the floor of the learning curves), and ``describe(points)``
  / ``describe_effect(dimension)``: readable labels for goals.

A drive input is a number in [0, 1]: 1 when the mission is met, so that the
drive is satisfied (see :mod:`emdb_kg.loop.motivation`). A mission that is not
live in a trial reads whatever the world says it reads then (the fruit shop's
place mission reads 1, satisfied, outside its phase).

The loop meets a world through :func:`reset_world` and :func:`step_world`, which
check what arrives, at every reset and step, before the loop learns from it:
the perception finite, in [0, 1] and as long as ``perception_names``, every
drive input and progress measure finite. A world that breaks this, or raises,
stops the run with a :class:`~emdb_kg.errors.WorldError` naming the world, the
trial, the iteration and the value, and nothing it gave reaches the memory.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from emdb_kg.errors import WorldError, one_line

__all__ = [
    "Mission",
    "StepOutcome",
    "TrialStart",
    "World",
    "check_world",
    "reset_world",
    "step_world",
]


@dataclass(frozen=True)
class Mission:
    """One of a world's needs: a name (an IRI segment), a label, and whether it ends trials."""

    name: str
    """Names the mission's need, drive and goal in memory (letters, digits, ``_``)."""
    label: str
    """The readable name of the mission's goal (the paper's Table 2 names it so)."""
    terminal: bool = False
    """Reaching it ends the trial: the terminal goal (the fruit shop's classify)."""


@dataclass(frozen=True)
class TrialStart:
    """What a reset shows: the perception, the drive inputs, and the trial's phase."""

    perception: np.ndarray
    """The perceived values, each in [0, 1]."""
    drives: Mapping[str, float]
    """Every mission's drive input at the reset."""
    phase: int = 1
    """The curriculum phase of the trial (1 for a world without a curriculum)."""
    progress: Mapping[str, float] = field(default_factory=dict)
    """A shaped measure of progress for the missions that have one (the baseline's
    reward at every step of progress reads it instead of the drive input)."""


@dataclass(frozen=True)
class StepOutcome:
    """What one policy did: the new perception, the drive inputs, how the trial stands."""

    perception: np.ndarray
    """The perceived values after the step, each in [0, 1]."""
    drives: Mapping[str, float]
    """Every mission's drive input after the step."""
    terminal: bool = False
    """The terminal goal was reached: the trial ends, a success."""
    truncated: bool = False
    """The world cannot go on with this trial (a failure end, a time limit): it ends."""
    progress: Mapping[str, float] = field(default_factory=dict)
    """As :attr:`TrialStart.progress`, after the step."""


@runtime_checkable
class World(Protocol):
    """A task the e-MDB loop can live in (see the module docstring)."""

    name: str
    """Names the world's world model in memory (letters, digits, ``_``, ``-``, ``.``)."""
    label: str
    """The readable name of the world model."""
    perception_names: Sequence[str]
    """One name per perceived value."""
    policy_names: Sequence[str]
    """One name per policy; a policy is given to :meth:`step` by its position."""
    missions: Sequence[Mission]
    """The world's missions, in the order the loop considers them."""
    trial_length: int
    """Iterations a trial lasts at most (the fruit shop's 20)."""

    def seed(self, sequence: np.random.SeedSequence) -> None:
        """Seed every generator of the world from the run's seed (called once, first)."""
        ...

    def reset(self, trial: int, *, missions: frozenset[str]) -> TrialStart:
        """Begin trial ``trial`` (1-based); ``missions`` are those the agent pursues."""
        ...

    def step(self, policy: int) -> StepOutcome:
        """Run policy number ``policy`` of :attr:`policy_names`."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """JSON-ready state that, restored between trials, gives the same future."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a :meth:`state_dict`."""
        ...


def check_world(world: object) -> list[str]:
    """What keeps ``world`` from serving the loop, in words (empty when it can).

    Checks the static parts: the names, the missions, the methods. A world's
    behaviour is checked by running it (``tests/test_worlds.py`` does, for
    every registered world).
    """
    problems: list[str] = []
    if not isinstance(world, World):
        missing = [
            name
            for name in (*World.__annotations__, "seed", "reset", "step", "state_dict")
            if not hasattr(world, name)
        ]
        return [f"it lacks {', '.join(missing) or 'part of the World protocol'}"]
    if not world.perception_names:
        problems.append("it perceives nothing")
    if not world.policy_names:
        problems.append("it has no policies")
    if len(set(world.policy_names)) != len(world.policy_names):
        problems.append("two of its policies share a name")
    names = [m.name for m in world.missions]
    if not names:
        problems.append("it has no mission")
    if len(set(names)) != len(names):
        problems.append("two of its missions share a name")
    if not any(m.terminal for m in world.missions):
        problems.append("none of its missions is terminal")
    if not isinstance(world.trial_length, int) or world.trial_length < 1:
        problems.append(f"its trial_length must be a positive integer, not {world.trial_length!r}")
    return problems


def reset_world(world: World, trial: int, *, missions: frozenset[str]) -> TrialStart:
    """``world.reset(trial, missions=missions)``, checked (see the module docstring).

    Raises WorldError, caused by what the world raised if it did.
    """
    try:
        start = world.reset(trial, missions=missions)
    except Exception as exc:
        raise WorldError(f"{_at(world, trial)}: its reset raised {one_line(exc)}") from exc
    if not _fits(world, start):
        _refuse(world, start, _at(world, trial))
    return start


def step_world(world: World, policy: int, *, trial: int, iteration: int) -> StepOutcome:
    """``world.step(policy)`` at ``iteration`` of the run, in ``trial``, checked (see the
    module docstring).

    Raises WorldError, caused by what the world raised if it did.
    """
    try:
        outcome = world.step(policy)
    except Exception as exc:
        raise WorldError(
            f"{_at(world, trial, iteration, policy)}: its step raised {one_line(exc)}"
        ) from exc
    if not _fits(world, outcome):
        _refuse(world, outcome, _at(world, trial, iteration, policy))
    return outcome


def _fits(world: World, seen: TrialStart | StepOutcome) -> bool:
    """Whether ``seen`` keeps the protocol: a handful of numpy reductions, no loop in Python
    (a NaN fails both comparisons; a sum of drive inputs is finite when each one is,
    unless finite ones overflow, which :func:`_refuse` then lets pass)."""
    try:
        perception = seen.perception
        return bool(
            perception.shape == (len(world.perception_names),)
            and perception.dtype.kind in "biuf"
            and perception.min() >= 0.0
            and perception.max() <= 1.0
            and math.isfinite(sum(seen.drives.values()))
            and math.isfinite(sum(seen.progress.values()))
        )
    except (AttributeError, TypeError, ValueError):
        return False


def _refuse(world: World, seen: TrialStart | StepOutcome, where: str) -> None:
    """Raise WorldError naming the first value of ``seen`` that breaks the protocol."""
    perception = getattr(seen, "perception", None)
    names = world.perception_names
    problem = None
    if not isinstance(seen, TrialStart | StepOutcome):
        problem = f"a {type(seen).__name__}, not a TrialStart or a StepOutcome"
    elif not isinstance(perception, np.ndarray) or perception.dtype.kind not in "biuf":
        kind = getattr(perception, "dtype", type(perception).__name__)
        problem = f"a perception of {kind}, not a numpy array of numbers"
    elif perception.shape != (len(names),):
        problem = (
            f"a perception of shape {perception.shape}, not the ({len(names)},) "
            "of its perception_names"
        )
    else:
        outside = np.flatnonzero(~((perception >= 0.0) & (perception <= 1.0)))
        if outside.size:
            i = int(outside[0])
            problem = f"perception[{i}] ({names[i]!r}) = {_shown(perception[i])}, not in [0, 1]"
    for kind, field_name in (("drive input", "drives"), ("progress", "progress")):
        if problem is not None:
            break
        values = getattr(seen, field_name)
        if not isinstance(values, Mapping):
            problem = f"{kind}s of {type(values).__name__}, not a mapping of missions to numbers"
            break
        for key, value in values.items():
            try:
                finite = math.isfinite(value)
            except TypeError:
                finite = False
            if not finite:
                problem = f"{kind} {key!r} = {_shown(value)}, not a finite number"
                break
    if problem is not None:
        raise WorldError(f"{where}: {problem}")


def _at(world: World, trial: int, iteration: int | None = None, policy: int = 0) -> str:
    """Where a world went wrong: at a trial's reset, or at an iteration and its policy."""
    name = f"world {getattr(world, 'name', type(world).__name__)!r}"
    if iteration is None:
        return f"{name} at the reset of trial {trial}"
    names = world.policy_names
    done = repr(names[policy]) if 0 <= policy < len(names) else str(policy)
    return f"{name} at trial {trial}, iteration {iteration} (policy {done})"


def _shown(value: object) -> str:
    """A value as a number when it is one (``nan``, ``7.0``), else its repr, short."""
    try:
        return repr(float(value))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return repr(value)[:40]
