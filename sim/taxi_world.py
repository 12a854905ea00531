"""Gymnasium's Taxi as a world of the e-MDB loop (the world ``taxi``).

## Description

``Taxi-v4`` (Dietterich's taxi, 5 x 5 with walls): fetch the passenger at one
of four landmarks, R, G, Y and B, and drop them off at their destination.
The state number is read through the env's ``decode``; moves and their walls
come from the env's own transition table ``P`` (deterministic), so the env's
generator is drawn from at resets only and a seed fixes the series of tasks
whatever the agent does. The known sub-goal structure: *at the passenger*,
then *the passenger aboard*, then *at the destination* (with the passenger),
then *delivered* (:meth:`TaxiWorld.known_subgoals`).

## Action Space

``Discrete``: with ``actions="macro"`` (the default) the policies
``go_to_R, go_to_G, go_to_Y, go_to_B`` (the fewest moves to that landmark,
by breadth-first search over the map with its walls, executed move by
move), ``pick_up`` and ``drop_off``. A macro that cannot act (already at the
landmark, no passenger here to pick up, no passenger aboard or no landmark
to drop them at) does nothing: zero steps and none of Taxi's -10 penalties.
:attr:`TaxiWorld.last_primitive_steps` reports the primitive steps of the
last policy. With ``actions="primitive"``: Taxi's six actions ``south,
north, east, west, pickup, dropoff``.

## Observation Space

Nine values in [0, 1], :attr:`TaxiWorld.perception_names`: ``taxi_row,
taxi_col`` (over 4), ``passenger_aboard`` (0/1), ``passenger_location`` (the
landmark's index 0-3 over 4; 1 aboard), ``destination`` (its index over 3),
and ``passenger_drow, passenger_dcol, destination_drow, destination_dcol``:
where the passenger and the destination lie from the taxi, ``(cell -
taxi) / 8 + 0.5`` (0.5: here; an aboard passenger is here).

## Starting State

The env's reset: taxi anywhere, passenger at a landmark, destination another.

## Rewards

The one mission ``delivered`` (terminal): Taxi's successful drop-off
(``terminated`` with its +20); drive input 1 then, 0 otherwise.

## Episode End

Delivery; Taxi's limit of 200 primitive steps (truncation); or
:attr:`TaxiWorld.trial_length` policy steps (20 macro steps, or 200 with
primitive actions).

## Arguments

``emdb-kg run --world taxi`` (``--world-option actions=primitive``);
``TaxiWorld(actions=..., trial_length=...)`` from Python.
:meth:`TaxiWorld.optimum` is the fewest policy steps from the reset state to
delivery (breadth-first search over the world's policies),
:meth:`TaxiWorld.optimum_primitive` the fewest primitive steps.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any, cast

import gymnasium as gym
import numpy as np

from emdb_kg.errors import ConfigError
from emdb_kg.loop.world import Mission, StepOutcome, TrialStart
from emdb_kg.runs.subgoals import KnownSubgoal
from sim.env_seed import EnvSeed
from sim.facts import Phrase, agreed_phrases, fact_predicate
from sim.planning import fewest_steps, shortest_path

__all__ = [
    "ACTION_MODES",
    "ENV_ID",
    "LANDMARKS",
    "MACROS",
    "MACRO_TRIAL_LENGTH",
    "PERCEPTION_NAMES",
    "PRIMITIVES",
    "TaxiWorld",
    "make_taxi_world",
]

ENV_ID = "Taxi-v4"
"""Taxi-v3 is deprecated since gymnasium 1.3."""
LANDMARKS = ("R", "G", "Y", "B")
MACROS = ("go_to_R", "go_to_G", "go_to_Y", "go_to_B", "pick_up", "drop_off")
PRIMITIVES = ("south", "north", "east", "west", "pickup", "dropoff")
ACTION_MODES = ("macro", "primitive")
MACRO_TRIAL_LENGTH = 20
PERCEPTION_NAMES = (
    "taxi_row",
    "taxi_col",
    "passenger_aboard",
    "passenger_location",
    "destination",
    "passenger_drow",
    "passenger_dcol",
    "destination_drow",
    "destination_dcol",
)
PICKUP, DROPOFF = 4, 5
ABOARD = 4
"""Taxi's passenger index for "in the taxi"."""

Decoded = tuple[int, int, int, int]
_INDEX = {name: i for i, name in enumerate(PERCEPTION_NAMES)}


_PHRASES: tuple[Phrase, ...] = (
    ("passenger_aboard", "passenger aboard", "passenger waiting"),
    ("at_passenger", "at the passenger", None),
    ("at_destination", "at the destination", None),
)
"""The words of a goal's label, for the facts nearly all of its states share."""


class TaxiWorld:
    """Taxi-v4 as an ``emdb_kg.World`` (see the module docstring).

    Args:
        actions: ``"macro"`` (planned macro policies) or ``"primitive"``.
        trial_length: policy steps per trial at most (default: 20 macro steps,
            or Taxi's 200 with primitive actions).
    """

    def __init__(self, *, actions: str = "macro", trial_length: int | None = None) -> None:
        if actions not in ACTION_MODES:
            raise ConfigError(f"actions must be one of {', '.join(ACTION_MODES)}, not {actions!r}")
        self.actions = actions
        self.env = gym.make(ENV_ID)
        self.taxi = cast(Any, self.env.unwrapped)  # TaxiEnv: decode, locs, P, s
        spec = self.env.spec
        self.max_steps = int(spec.max_episode_steps or 200) if spec is not None else 200
        self.name = "Taxi-v4" + ("-primitive" if actions == "primitive" else "")
        self.label = "Taxi-v4" + (" (primitive actions)" if actions == "primitive" else "")
        self.perception_names: Sequence[str] = PERCEPTION_NAMES
        self.policy_names: Sequence[str] = MACROS if actions == "macro" else PRIMITIVES
        self.missions: Sequence[Mission] = (
            Mission("delivered", "Passenger delivered", terminal=True),
        )
        self.trial_length = int(
            trial_length or (MACRO_TRIAL_LENGTH if actions == "macro" else self.max_steps)
        )
        self.locs: list[tuple[int, int]] = [(int(r), int(c)) for r, c in self.taxi.locs]
        self._primitive_plans = [_primitive(a) for a in range(len(PRIMITIVES))]
        self._plans = (
            [self._macro(m) for m in MACROS] if actions == "macro" else self._primitive_plans
        )
        self.last_primitive_steps = 0
        """Primitive env steps the last :meth:`step` took (0 for a macro that did nothing)."""
        self.state = 0
        self.steps = 0
        self._seed = EnvSeed(self.env, self.label)
        self._optima: dict[tuple[str, int], int | None] = {}
        self._start = 0

    # ------------------------------------------------------------ the model

    def _next(self, state: int, action: int) -> tuple[int, float, bool]:
        """Taxi's own transition: the next state, the reward, terminated."""
        _, following, reward, terminated = self.taxi.P[state][action][0]
        return int(following), float(reward), bool(terminated)

    def decode(self, state: int) -> Decoded:
        """Taxi's ``decode``: (taxi row, taxi column, passenger index, destination index)."""
        row, col, passenger, destination = self.taxi.decode(state)
        return int(row), int(col), int(passenger), int(destination)

    def _macro(self, name: str) -> Callable[[int], list[int]]:
        if name.startswith("go_to_"):
            target = self.locs[LANDMARKS.index(name.removeprefix("go_to_"))]
            return lambda state: self._drive_to(state, target)
        if name == "pick_up":
            return lambda state: [PICKUP] if self._can_pick_up(state) else []
        return lambda state: [DROPOFF] if self._can_drop_off(state) else []

    def _drive_to(self, state: int, target: tuple[int, int]) -> list[int]:
        def successors(s: int) -> Iterator[tuple[int, int]]:
            for action in range(4):
                following, _, _ = self._next(s, action)
                if following != s:
                    yield action, following

        plan = shortest_path(state, successors, lambda s: self.decode(s)[:2] == target)
        return plan or []

    def _can_pick_up(self, state: int) -> bool:
        row, col, passenger, _ = self.decode(state)
        return passenger < ABOARD and self.locs[passenger] == (row, col)

    def _can_drop_off(self, state: int) -> bool:
        row, col, passenger, _ = self.decode(state)
        return passenger == ABOARD and (row, col) in self.locs

    def _execute(self, state: int, actions: Sequence[int]) -> tuple[int, int, float, bool]:
        """Take ``actions`` from ``state``: the state reached, the steps, the last reward,
        terminated."""
        steps, reward, terminated = 0, 0.0, False
        for action in actions:
            state, reward, terminated = self._next(state, action)
            steps += 1
            if terminated:
                break
        return state, steps, reward, terminated

    # ------------------------------------------------------------ perception

    def perceive(self, state: int) -> np.ndarray:
        """The nine perceived values of a Taxi state number."""
        row, col, passenger, destination = self.decode(state)
        aboard = passenger == ABOARD
        p_row, p_col = (row, col) if aboard else self.locs[passenger]
        d_row, d_col = self.locs[destination]
        return np.array(
            [
                row / 4,
                col / 4,
                float(aboard),
                passenger / 4,
                destination / 3,
                (p_row - row) / 8 + 0.5,
                (p_col - col) / 8 + 0.5,
                (d_row - row) / 8 + 0.5,
                (d_col - col) / 8 + 0.5,
            ],
            dtype=np.float64,
        )

    # ------------------------------------------------------------ the World protocol

    def seed(self, sequence: np.random.SeedSequence) -> None:
        """The env's seed for its first reset, from the run's seed."""
        self._seed.seed(sequence)

    def reset(self, trial: int, *, missions: frozenset[str]) -> TrialStart:
        """A new fare (the env seeded at the first one)."""
        state, _ = self._seed.reset()
        self.state = self._start = int(state)
        self.steps = 0
        self.last_primitive_steps = 0
        return TrialStart(self.perceive(self.state), {"delivered": 0.0})

    def step(self, policy: int) -> StepOutcome:
        """Run one policy; the trial ends on delivery or at Taxi's 200 primitive steps."""
        if not 0 <= policy < len(self.policy_names):
            raise ConfigError(f"{self.label}: no policy number {policy}")
        plan = self._plans[policy](self.state)[: self.max_steps - self.steps]
        self.state, steps, reward, terminated = self._execute(self.state, plan)
        self.taxi.s = self.state  # the env shows (and renders) the same state
        self.steps += steps
        self.last_primitive_steps = steps
        success = terminated and reward > 0.0
        return StepOutcome(
            self.perceive(self.state),
            {"delivered": 1.0 if success else 0.0},
            terminal=success,
            truncated=not success and self.steps >= self.max_steps,
        )

    def state_dict(self) -> dict[str, Any]:
        """The env's generator (taken between episodes, it decides every later fare)."""
        return self._seed.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict`."""
        self._seed.load_state_dict(state)

    # ------------------------------------------------------------ the oracle

    def _fewest(self, plans: Sequence[Callable[[int], list[int]]], limit: int) -> int | None:
        def moves(state: int) -> Iterator[tuple[int, bool]]:
            for plan in plans:
                following, steps, reward, terminated = self._execute(state, plan(state))
                if steps:
                    yield following, terminated and reward > 0.0

        return fewest_steps(self._start, lambda s: s, moves, limit=limit)

    def next_macro(self) -> str:
        """The macro a shortest delivery runs next from the current state: drive to the
        waiting passenger, pick them up, drive to the destination, drop them off (the
        macros drive by shortest paths, so this is shortest in primitive steps too)."""
        row, col, passenger, destination = self.decode(self.state)
        if passenger == ABOARD:
            target, act = destination, "drop_off"
        else:
            target, act = passenger, "pick_up"
        if self.locs[target] == (row, col):
            return act
        return f"go_to_{LANDMARKS[target]}"

    def optimum(self) -> int | None:
        """The fewest policy steps from the reset state to delivery."""
        key = ("policy", self._start)
        if key not in self._optima:
            self._optima[key] = self._fewest(self._plans, self.trial_length)
        return self._optima[key]

    def optimum_primitive(self) -> int | None:
        """The fewest primitive steps from the reset state to delivery."""
        key = ("primitive", self._start)
        if key not in self._optima:
            self._optima[key] = self._fewest(self._primitive_plans, self.max_steps)
        return self._optima[key]

    # ------------------------------------------------------------ goals in words

    @staticmethod
    def facts(points: np.ndarray) -> dict[str, np.ndarray]:
        """Named truths about each perceived state (rows of ``points``), as boolean arrays."""
        x = np.atleast_2d(np.asarray(points, dtype=np.float64))
        aboard = x[:, _INDEX["passenger_aboard"]] > 0.5

        def here(row: str, col: str) -> np.ndarray:
            return (np.abs(x[:, _INDEX[row]] - 0.5) < 1e-6) & (
                np.abs(x[:, _INDEX[col]] - 0.5) < 1e-6
            )

        at_destination = here("destination_drow", "destination_dcol")
        passenger = np.rint(x[:, _INDEX["passenger_location"]] * 4).astype(int)
        destination = np.rint(x[:, _INDEX["destination"]] * 3).astype(int)
        return {
            "at_passenger": here("passenger_drow", "passenger_dcol") & ~aboard,
            "passenger_aboard": aboard,
            "at_destination": at_destination & aboard,
            "delivered": (passenger == destination) & ~aboard,
        }

    def known_subgoals(self) -> list[KnownSubgoal]:
        """At the passenger, the passenger aboard, at the destination, delivered (terminal)."""
        chain = (
            ("at_passenger", "At the passenger"),
            ("passenger_aboard", "Passenger aboard"),
            ("at_destination", "At the destination with the passenger"),
            ("delivered", "Passenger delivered"),
        )
        return [
            KnownSubgoal(
                name, label, fact_predicate(self.facts, name), terminal=i == len(chain) - 1
            )
            for i, (name, label) in enumerate(chain)
        ]

    def describe(self, points: np.ndarray, *, agreement: float = 0.9) -> str:
        """What nearly all of the states share, in words (top-down goals' labels)."""
        x = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if x.shape[0] == 0:
            return ""
        facts = self.facts(x)
        parts = agreed_phrases(facts, _PHRASES, agreement)
        cells = np.rint(x[:, :2] * 4).astype(int)
        for landmark, loc in zip(LANDMARKS, self.locs, strict=True):
            if float(np.mean(np.all(cells == loc, axis=1))) >= agreement:
                parts.append(f"at {landmark}")
        return ", ".join(parts)

    def describe_effect(self, dimension: int) -> str:
        """The label of the goal that recreates a jump of perceived value ``dimension``."""
        name = PERCEPTION_NAMES[dimension] if 0 <= dimension < len(PERCEPTION_NAMES) else "?"
        fixed = {
            "passenger_aboard": "Passenger picked up or dropped off",
            "passenger_location": "Passenger moved",
        }
        return fixed.get(name, f"Effect on {name} recreated")


def _primitive(action: int) -> Callable[[int], list[int]]:
    return lambda state: [action]


def make_taxi_world(arg: str | None = None, *, trials: int, actions: str = "macro") -> TaxiWorld:
    """The registered world ``taxi`` (``--world-option actions=primitive``)."""
    if arg:
        raise ConfigError(f"taxi takes no argument after 'taxi:', got {arg!r}")
    return TaxiWorld(actions=actions)
