"""MiniGrid as a world of the e-MDB loop (the worlds ``minigrid:ENV_ID``).

## Description

A MiniGrid env (``minigrid`` package) seen through a few values instead of
its 7 x 7 x 3 egocentric image, and acted on through macro policies planned
on the grid. Made for the key-and-door tasks: ``MiniGrid-DoorKey-NxN-v0`` (any
size N >= 5, registered or not: an unregistered size is built as
``DoorKeyEnv(size=N)``) and ``MiniGrid-Unlock-v0``; any MiniGrid env with a
key, a door or a goal runs. The known sub-goal structure of a DoorKey task is
*carrying the key*, then *the door open*, then *at the goal*
(:meth:`MiniGridWorld.known_subgoals`).

## Action Space

``Discrete``: the world's policies, by position. With ``actions="macro"``
(the default) they are, for the objects the env holds:

| policy       | what it does                                                        |
|--------------|---------------------------------------------------------------------|
| `go_to_key`  | walk to the cell in front of the key and face it                    |
| `pick_up`    | pick up what lies in front (when there is something and hands free) |
| `go_to_door` | walk to the cell in front of the door and face it                   |
| `toggle`     | toggle the door in front (a locked door needs its key)              |
| `go_to_goal` | walk onto the goal                                                  |
| `drop`       | drop what is carried into the free cell in front                    |

A walk is planned by breadth-first search over MiniGrid's own turn-left,
turn-right and forward actions, with walls, closed doors, keys, lava and
(unless it is the target) the goal as obstacles, and executed step by step.
A macro whose target is missing or unreachable, or that would change
nothing, does nothing (zero steps). :attr:`MiniGridWorld.last_primitive_steps`
reports the primitive steps of the last policy. With ``actions="primitive"``
the policies are MiniGrid's actions ``left, right, forward, pickup, drop,
toggle`` (``done`` is left out: it does nothing). ``macros=...`` offers a
subset of the macro policies (DoorKey is solved without ``drop``).

## Observation Space

The perception, values in [0, 1], named :attr:`MiniGridWorld.perception_names`:
``agent_x, agent_y`` (the position over the grid's size minus one),
``agent_dir`` (MiniGrid's direction 0-3 over 3: right, down, left, up), and
for the objects present ``carrying_key``, ``door_open``, ``door_locked``
(0/1) and ``key_dx, key_dy, door_dx, door_dy, goal_dx, goal_dy``: where the
object lies from the agent, ``(object - agent) / (2 (size - 1)) + 0.5``, so
0.5 is the agent's own cell (a carried key lies there).

## Starting State

The env's reset: a new random layout every trial, from the env's generator,
seeded once from the run's seed.

## Rewards

The one mission ``success`` (terminal): the env's success, ``terminated``
with a positive reward (reaching the goal in DoorKey, opening the door in
Unlock); its drive input is 1 then, 0 otherwise.

## Episode End

Success; the env's truncation (``max_steps`` primitive steps); or
:attr:`MiniGridWorld.trial_length` policy steps: 20 macro steps, or the env's
``max_steps`` with primitive actions.

## Arguments

``emdb-kg run --world minigrid:MiniGrid-DoorKey-5x5-v0`` with
``--world-option actions=primitive`` for primitive actions, or
``--world-option macros=go_to_key,pick_up,go_to_door,toggle,go_to_goal``, and
``--world-option objects=key,door,goal`` to perceive (and offer the macros of)
object kinds the env may lack, so that tasks share one perception and one set
of policies and a memory can pass from one to the next (Unlock, then DoorKey),
and ``--world-option extent=11x6`` to measure positions and offsets against one
grid's size, so that tasks of different sizes also read a cell's step alike;
``MiniGridWorld(env_id, actions=..., macros=..., objects=..., trial_length=...,
**make_kwargs)`` from Python. :meth:`MiniGridWorld.optimum` is the fewest policy steps to success
from the reset state (breadth-first search over the world's policies on a copy
of the env), :meth:`MiniGridWorld.optimum_primitive` the fewest primitive
steps. Either is asked before the episode's first step (a layout whose answer the world
remembers may be asked at any time): the env is copied for the search only when the
answer is not known, since copying it costs more than a reset.
"""

from __future__ import annotations

import copy
import re
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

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
    "MACROS",
    "MACRO_TRIAL_LENGTH",
    "OBJECTS",
    "PRIMITIVES",
    "MiniGridWorld",
    "make_minigrid_world",
]

OBJECTS = ("key", "door", "goal")
"""The object kinds a MiniGrid world can perceive, in the order of its perception."""
MACROS = ("go_to_key", "pick_up", "go_to_door", "toggle", "go_to_goal", "drop")
"""Every macro policy, in the order a world lists those its env can use."""
PRIMITIVES = ("left", "right", "forward", "pickup", "drop", "toggle")
"""MiniGrid's actions 0-5 (``done``, 6, does nothing and is left out)."""
ACTION_MODES = ("macro", "primitive")
MACRO_TRIAL_LENGTH = 20
"""Macro steps in a trial at most (the fruit shop's 20 iterations)."""
ORACLE_CACHE = 4096
"""Reset states whose optimum a world remembers (a layout seen again costs nothing)."""

LEFT, RIGHT, FORWARD, PICKUP, DROP, TOGGLE = range(6)
_DIRECTIONS = ((1, 0), (0, 1), (-1, 0), (0, -1))  # MiniGrid's DIR_TO_VEC
_NEEDS = {
    "go_to_key": "key",
    "pick_up": "key",
    "go_to_door": "door",
    "toggle": "door",
    "go_to_goal": "goal",
    "drop": "key",
}
_DOORKEY = re.compile(r"^MiniGrid-DoorKey-(\d+)x(\d+)-v0$")
_UNSAFE = re.compile(r"[^A-Za-z0-9_.\-]+")

_PHRASES: tuple[Phrase, ...] = (
    ("carrying_key", "key carried", "hands empty"),
    ("door_open", "door open", None),
    ("door_locked", "door locked", None),
    ("facing_key", "facing the key", None),
    ("facing_door", "facing the door", None),
    ("at_goal", "at the goal", None),
)
"""The words of a goal's label, for the facts nearly all of its states share."""

Step = Callable[[int], tuple[Any, Any, bool, bool, Any]]
Cell = tuple[int, int]


def _make(env_id: str, kwargs: dict[str, Any]) -> gym.Env[Any, Any]:
    """The env of ``env_id``; a DoorKey size that is not registered is built by its size."""
    try:
        import minigrid  # noqa: F401  (registers the MiniGrid envs)
    except ImportError as exc:
        raise ConfigError(
            "the minigrid worlds need the minigrid package: pip install minigrid"
        ) from exc
    match = _DOORKEY.match(env_id)
    if match and env_id not in gym.registry:
        width, height = int(match.group(1)), int(match.group(2))
        if width != height or width < 5:
            raise ConfigError(f"a DoorKey grid is square and at least 5x5, not {width}x{height}")
        return gym.make("MiniGrid-DoorKey-5x5-v0", size=width, **kwargs)
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as exc:
        raise ConfigError(f"gymnasium cannot make {env_id!r}: {exc}") from exc


def _without_images(env: Any) -> Callable[[int], Any]:
    """The step of a bare MiniGrid env (one :func:`_make` built) that no longer renders the
    agent's view after each step and reset: the world perceives the env's state, never its
    image observations, and rendering them costs more than the step itself. The wrappers
    ``gymnasium.make`` adds check a reset before a step and the first reset's and step's
    outputs (the first reset has run); the state moves alike without them."""
    env.gen_obs = lambda *args, **kwargs: None
    step: Callable[[int], Any] = env.step
    return step


def _find(grid: Any, kind: str) -> Cell | None:
    """The first cell (row by row) holding an object of type ``kind``."""
    for index, obj in enumerate(grid.grid):
        if obj is not None and obj.type == kind:
            return index % grid.width, index // grid.width
    return None


def _position(env: Any) -> Cell:
    x, y = env.agent_pos
    return int(x), int(y)


def _front(env: Any) -> Cell:
    x, y = _position(env)
    dx, dy = _DIRECTIONS[int(env.agent_dir)]
    return x + dx, y + dy


def _walk(env: Any, target: Cell, *, onto: bool) -> list[int] | None:
    """Turns and forward moves that end facing ``target`` (or standing on it, ``onto``)."""
    grid = env.grid

    def free(cell: Cell) -> bool:
        x, y = cell
        if not (0 <= x < grid.width and 0 <= y < grid.height):
            return False
        if onto and cell == target:
            return True
        obj = grid.get(x, y)
        return obj is None or (obj.can_overlap() and obj.type not in ("goal", "lava"))

    def successors(state: tuple[int, int, int]) -> Iterator[tuple[int, tuple[int, int, int]]]:
        x, y, d = state
        yield LEFT, (x, y, (d - 1) % 4)
        yield RIGHT, (x, y, (d + 1) % 4)
        dx, dy = _DIRECTIONS[d]
        if free((x + dx, y + dy)):
            yield FORWARD, (x + dx, y + dy, d)

    def done(state: tuple[int, int, int]) -> bool:
        x, y, d = state
        if onto:
            return (x, y) == target
        dx, dy = _DIRECTIONS[d]
        return (x + dx, y + dy) == target

    x, y = _position(env)
    return shortest_path((x, y, int(env.agent_dir)), successors, done)


def macro_plan(env: Any, macro: str) -> list[int]:
    """The primitive actions macro policy ``macro`` takes from ``env``'s state (``[]``: none)."""
    grid = env.grid
    if macro in ("go_to_key", "go_to_door", "go_to_goal"):
        target = _find(grid, macro.removeprefix("go_to_"))
        if target is None:
            return []
        return _walk(env, target, onto=macro == "go_to_goal") or []
    ahead = grid.get(*_front(env))
    if macro == "pick_up":
        return [PICKUP] if ahead is not None and ahead.can_pickup() and env.carrying is None else []
    if macro == "drop":
        return [DROP] if ahead is None and env.carrying is not None else []
    if macro == "toggle":
        if ahead is None or ahead.type not in ("door", "box"):
            return []
        carried = env.carrying
        if (
            ahead.type == "door"
            and ahead.is_locked
            and not (carried is not None and carried.type == "key" and carried.color == ahead.color)
        ):
            return []
        return [TOGGLE]
    raise ConfigError(f"no macro policy {macro!r}")


def _execute(actions: Sequence[int], step: Step) -> tuple[int, float, bool, bool]:
    """Take ``actions`` through ``step`` until the episode ends: the steps taken, the last
    reward, terminated, truncated."""
    steps, reward, terminated, truncated = 0, 0.0, False, False
    for action in actions:
        _, r, terminated, truncated, _ = step(action)
        steps += 1
        reward = float(r)
        if terminated or truncated:
            break
    return steps, reward, bool(terminated), bool(truncated)


def _primitive(action: int) -> Callable[[Any], list[int]]:
    return lambda env: [action]


def _macro(name: str) -> Callable[[Any], list[int]]:
    return lambda env: macro_plan(env, name)


@dataclass(frozen=True)
class _Snapshot:
    """A state of a searched copy of the env, to restore and to recognise."""

    key: Hashable
    position: Cell
    direction: int
    carrying: Any
    cells: list[Any]
    doors: tuple[tuple[bool, bool], ...]


class _Search:
    """Breadth-first search over a world's policies on a copy of its env (the oracle)."""

    def __init__(self, env: Any) -> None:
        # the spaces and the spec are shared, not copied: the search steps the env and
        # reads its state, never its spaces (whose copies cost about half the grid's)
        shared = (
            getattr(env, name, None) for name in ("observation_space", "action_space", "spec")
        )
        self.env = copy.deepcopy(env, {id(o): o for o in shared if o is not None})
        self.env.render_mode = None
        self.env.max_steps = 1 << 30  # the search has its own limit
        self.env.gen_obs = lambda *args, **kwargs: None  # the search reads the state, not images
        cells = self.env.grid.grid
        self.doors = [o for o in cells if o is not None and o.type == "door"]
        self.open_cells = [i for i, o in enumerate(cells) if o is None or o.type != "wall"]
        """The cells without a wall: a step never moves, makes or takes a wall, so only
        these can hold an object that moves, and a snapshot looks at them alone."""
        self.start = self.snapshot()

    def snapshot(self) -> _Snapshot:
        env = self.env
        cells = list(env.grid.grid)
        doors = tuple((bool(d.is_open), bool(d.is_locked)) for d in self.doors)
        movable = tuple(
            (i, id(o)) for i in self.open_cells if (o := cells[i]) is not None and o.type != "wall"
        )
        position, direction = _position(env), int(env.agent_dir)
        key = (position, direction, id(env.carrying), doors, movable)
        return _Snapshot(key, position, direction, env.carrying, cells, doors)

    def restore(self, snap: _Snapshot) -> None:
        env = self.env
        env.agent_pos = snap.position
        env.agent_dir = snap.direction
        env.carrying = snap.carrying
        env.grid.grid[:] = snap.cells
        for door, (is_open, is_locked) in zip(self.doors, snap.doors, strict=True):
            door.is_open, door.is_locked = is_open, is_locked

    def fewest(self, plans: Sequence[Callable[[Any], list[int]]], limit: int) -> int | None:
        """The fewest policies (each planned by one of ``plans``) from the start to success."""

        def moves(snap: _Snapshot) -> Iterator[tuple[_Snapshot, bool]]:
            for plan in plans:
                self.restore(snap)
                steps, reward, terminated, _ = _execute(plan(self.env), self.env.step)
                if steps == 0:
                    continue
                if terminated:
                    if reward > 0:
                        yield snap, True
                    continue  # a failure end (lava): not a way on
                yield self.snapshot(), False

        return fewest_steps(self.start, lambda s: s.key, moves, limit=limit)


class MiniGridWorld:
    """A MiniGrid env as an ``emdb_kg.World`` with macro policies (see the module docstring).

    Args:
        env: an env id (``MiniGrid-DoorKey-5x5-v0``) or a MiniGrid env.
        actions: ``"macro"`` (planned macro policies) or ``"primitive"``.
        macros: the macro policies to offer (default: every one the env can use).
        objects: the object kinds the perception and the macros cover, among
            ``key, door, goal`` (default: those the env holds). Two tasks with
            the same ``objects`` perceive and act alike, so one's memory can
            start the other (``--from-memory``); an object the env lacks reads
            ``dx = dy = 0`` and its macros do nothing.
        trial_length: policy steps per trial at most (default: 20 macro steps,
            or the env's ``max_steps`` with primitive actions).
        extent: the (width, height) of grid that positions and offsets are measured
            against (default: the env's own grid). Two tasks of different sizes perceive
            a cell's step alike only with one extent (Unlock's 11 x 6 for Unlock and
            DoorKey-5x5: a door one cell to the right reads ``door_dx`` 0.55 in Unlock,
            0.625 in DoorKey-5x5 by its own grid); it must hold the env's grid.
        kwargs: passed to ``gymnasium.make`` with an id.
    """

    def __init__(
        self,
        env: str | gym.Env[Any, Any],
        *,
        actions: str = "macro",
        macros: Sequence[str] | None = None,
        objects: Sequence[str] | None = None,
        trial_length: int | None = None,
        extent: tuple[int, int] | None = None,
        **kwargs: Any,
    ) -> None:
        if actions not in ACTION_MODES:
            raise ConfigError(f"actions must be one of {', '.join(ACTION_MODES)}, not {actions!r}")
        self.env = _make(env, kwargs) if isinstance(env, str) else env
        unwrapped: Any = self.env.unwrapped
        if not hasattr(unwrapped, "grid") or not hasattr(unwrapped, "agent_pos"):
            raise ConfigError(f"{env!r} is not a MiniGrid env")
        env_id = env if isinstance(env, str) else getattr(self.env.spec, "id", "MiniGrid")
        self.actions = actions
        self.name = _UNSAFE.sub("_", env_id) + ("-primitive" if actions == "primitive" else "")
        self.label = env_id + (" (primitive actions)" if actions == "primitive" else "")
        self.env.reset(seed=0)  # a first layout shows which objects the task holds
        self._step_env: Callable[[int], Any] = self.env.step
        """What a primitive step goes through: the env as given, or, for an env made here
        from its id, the bare env without its images (:func:`_without_images`)."""
        if isinstance(env, str):
            self._step_env = _without_images(unwrapped)
        grid = unwrapped.grid
        self.present = tuple(k for k in OBJECTS if _find(grid, k) is not None)
        """The object kinds the env holds."""
        if objects is not None and (not objects or any(k not in OBJECTS for k in objects)):
            raise ConfigError(
                f"objects are a choice among {', '.join(OBJECTS)}, "
                f"not {', '.join(objects) or 'none'}"
            )
        self.kinds = self.present if objects is None else tuple(k for k in OBJECTS if k in objects)
        """The object kinds perceived (and acted on by the macros)."""
        self.size = (int(grid.width), int(grid.height))
        self.extent = self.size if extent is None else (int(extent[0]), int(extent[1]))
        """The grid positions and offsets are measured against (``extent``)."""
        if self.extent[0] < self.size[0] or self.extent[1] < self.size[1]:
            raise ConfigError(
                f"extent {self.extent[0]}x{self.extent[1]} does not hold the env's grid "
                f"{self.size[0]}x{self.size[1]}"
            )
        usable = tuple(m for m in MACROS if _NEEDS[m] in self.kinds)
        if macros is not None:
            unknown = [m for m in macros if m not in usable]
            if unknown or not macros or actions != "macro":
                raise ConfigError(
                    f"macros are a choice among {', '.join(usable)} (with macro actions), "
                    f"not {', '.join(unknown) or 'none'}"
                )
            usable = tuple(m for m in usable if m in macros)
        self.policy_names: Sequence[str] = usable if actions == "macro" else PRIMITIVES
        names = ["agent_x", "agent_y", "agent_dir"]
        names += [n for k, n in (("key", "carrying_key"), ("door", "door_open")) if k in self.kinds]
        names += ["door_locked"] if "door" in self.kinds else []
        for kind in self.kinds:
            names += [f"{kind}_dx", f"{kind}_dy"]
        self.perception_names: Sequence[str] = tuple(names)
        self._index = {n: i for i, n in enumerate(names)}
        self._primitive_plans = [_primitive(a) for a in range(len(PRIMITIVES))]
        self._plans = (
            [_macro(m) for m in self.policy_names] if actions == "macro" else self._primitive_plans
        )
        self.missions: Sequence[Mission] = (Mission("success", f"{env_id} solved", terminal=True),)
        self.trial_length = int(
            trial_length or (MACRO_TRIAL_LENGTH if actions == "macro" else int(unwrapped.max_steps))
        )
        self.last_primitive_steps = 0
        """Primitive env steps the last :meth:`step` took (0 for a macro that did nothing)."""
        self._seed = EnvSeed(self.env, self.label)
        self._oracle: OrderedDict[str, dict[str, int | None]] = OrderedDict()
        self._start: tuple[str, _Search | None] | None = None
        """The reset's layout key and, once a search needed it, the copy of its env."""
        self._stepped = False
        """Whether the env stepped since the reset (its reset state is then gone)."""

    # ------------------------------------------------------------ perception

    def _perceive(self) -> np.ndarray:
        env: Any = self.env.unwrapped
        width, height = self.extent
        x, y = _position(env)
        values = {
            "agent_x": x / (width - 1),
            "agent_y": y / (height - 1),
            "agent_dir": int(env.agent_dir) / 3,
        }
        carried = env.carrying
        values["carrying_key"] = float(carried is not None and carried.type == "key")
        door = _find(env.grid, "door")
        door_obj = env.grid.get(*door) if door is not None else None
        values["door_open"] = float(door_obj is not None and bool(door_obj.is_open))
        values["door_locked"] = float(door_obj is not None and bool(door_obj.is_locked))
        for kind in self.kinds:
            if kind not in self.present:  # a corner no object of the env can be in
                values[f"{kind}_dx"] = values[f"{kind}_dy"] = 0.0
                continue
            cell = _find(env.grid, kind) or (x, y)  # a carried (or gone) object is with the agent
            values[f"{kind}_dx"] = (cell[0] - x) / (2 * (width - 1)) + 0.5
            values[f"{kind}_dy"] = (cell[1] - y) / (2 * (height - 1)) + 0.5
        return np.array([values[n] for n in self.perception_names], dtype=np.float64)

    # ------------------------------------------------------------ the World protocol

    def seed(self, sequence: np.random.SeedSequence) -> None:
        """The env's seed for its first reset, from the run's seed."""
        self._seed.seed(sequence)

    def reset(self, trial: int, *, missions: frozenset[str]) -> TrialStart:
        """A new layout (the env seeded at the first one)."""
        self._seed.reset()
        env: Any = self.env.unwrapped
        self._start = (str(env.hash(size=32)), None)
        self._stepped = False
        self.last_primitive_steps = 0
        return TrialStart(self._perceive(), {"success": 0.0})

    def step(self, policy: int) -> StepOutcome:
        """Run one policy; success is ``terminated`` with a positive reward."""
        if not 0 <= policy < len(self.policy_names):
            raise ConfigError(f"{self.label}: no policy number {policy}")
        plan = self._plans[policy](self.env.unwrapped)
        self._stepped = True
        steps, reward, terminated, truncated = _execute(plan, self._step_env)
        self.last_primitive_steps = steps
        success = terminated and reward > 0.0
        return StepOutcome(
            self._perceive(),
            {"success": 1.0 if success else 0.0},
            terminal=success,
            truncated=not success and (terminated or truncated),
        )

    def state_dict(self) -> dict[str, Any]:
        """The env's generator (taken between episodes, it decides every later layout)."""
        return self._seed.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict`."""
        self._seed.load_state_dict(state)

    # ------------------------------------------------------------ the oracle

    def _optimum(self, kind: str) -> int | None:
        if self.actions == "primitive":
            kind = "primitive"  # the policies are the primitive actions
        if self._start is None:
            raise ConfigError(f"{self.label}: reset the world before asking for its optimum")
        key, search = self._start
        entry = self._oracle.setdefault(key, {})
        self._oracle.move_to_end(key)
        if kind not in entry:
            if search is None:
                if self._stepped:
                    raise ConfigError(
                        f"{self.label}: ask for the optimum before the episode's first step"
                    )
                search = _Search(self.env.unwrapped)  # the env is still in its reset state
                self._start = (key, search)
            if kind == "primitive":
                limit = int(getattr(self.env.unwrapped, "max_steps", self.trial_length))
                entry[kind] = search.fewest(self._search_plans(search.env), limit)
            else:
                entry[kind] = search.fewest(self._plans, self.trial_length)
            while len(self._oracle) > ORACLE_CACHE:
                self._oracle.popitem(last=False)
        return entry[kind]

    def _search_plans(self, env: Any) -> list[Callable[[Any], list[int]]]:
        """The primitive actions worth searching: all, but ``drop`` when at most one object
        can be picked up (then dropping it never shortens a way: a carried object blocks
        nothing and is needed for the locked door), which keeps large grids searchable."""
        pickable = sum(1 for o in env.grid.grid if o is not None and o.can_pickup())
        pickable += env.carrying is not None
        return [
            plan
            for action, plan in enumerate(self._primitive_plans)
            if action != DROP or pickable > 1
        ]

    def optimum(self) -> int | None:
        """The fewest policy steps from the reset state to success (None: not within a trial)."""
        return self._optimum("policy")

    def optimum_primitive(self) -> int | None:
        """The fewest primitive steps from the reset state to success (see
        :meth:`_search_plans` for the one action the search may leave out)."""
        return self._optimum("primitive")

    # ------------------------------------------------------------ goals in words

    def facts(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """Named truths about each perceived state (rows of ``points``), as boolean arrays."""
        x = np.atleast_2d(np.asarray(points, dtype=np.float64))
        index = self._index
        width, height = self.extent
        out: dict[str, np.ndarray] = {}
        direction = np.rint(x[:, index["agent_dir"]] * 3).astype(int) % 4
        step = np.array(_DIRECTIONS)[direction]
        for kind in self.kinds:
            dx = np.rint((x[:, index[f"{kind}_dx"]] - 0.5) * 2 * (width - 1)).astype(int)
            dy = np.rint((x[:, index[f"{kind}_dy"]] - 0.5) * 2 * (height - 1)).astype(int)
            out[f"at_{kind}"] = (dx == 0) & (dy == 0)
            out[f"facing_{kind}"] = (dx == step[:, 0]) & (dy == step[:, 1])
        if "key" in self.kinds:
            out["carrying_key"] = x[:, index["carrying_key"]] > 0.5
        if "door" in self.kinds:
            out["door_open"] = x[:, index["door_open"]] > 0.5
            out["door_locked"] = x[:, index["door_locked"]] > 0.5
        return out

    def known_subgoals(self) -> list[KnownSubgoal]:
        """The task's sub-goals in order: carrying the key, the door open, at the goal.

        The last is the env's success (terminal); each holds of a perceived state.
        """
        chain = [
            ("key", "carrying_key", "Carrying the key"),
            ("door", "door_open", "The door open"),
            ("goal", "at_goal", "At the goal"),
        ]
        present = [(fact, label) for kind, fact, label in chain if kind in self.present]
        return [
            KnownSubgoal(
                fact, label, fact_predicate(self.facts, fact), terminal=i == len(present) - 1
            )
            for i, (fact, label) in enumerate(present)
        ]

    def describe(self, points: np.ndarray, *, agreement: float = 0.9) -> str:
        """What nearly all of the states share, in words (top-down goals' labels)."""
        x = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if x.shape[0] == 0:
            return ""
        facts = self.facts(x)
        return ", ".join(agreed_phrases(facts, _PHRASES, agreement))

    def describe_effect(self, dimension: int) -> str:
        """The label of the goal that recreates a jump of perceived value ``dimension``."""
        names = self.perception_names
        name = names[dimension] if 0 <= dimension < len(names) else "?"
        fixed = {
            "carrying_key": "Key picked up or dropped",
            "door_open": "Door opened or closed",
            "door_locked": "Door unlocked",
            "agent_dir": "Agent turned",
        }
        return fixed.get(name, f"Effect on {name} recreated")


def make_minigrid_world(
    arg: str | None = None,
    *,
    trials: int,
    actions: str = "macro",
    macros: str | None = None,
    objects: str | None = None,
    extent: str | None = None,
) -> MiniGridWorld:
    """The registered world ``minigrid:ENV_ID``; options ``actions=primitive``,
    ``macros=go_to_key,pick_up,...`` (a subset of the macro policies),
    ``objects=key,door,goal`` (the object kinds perceived) and ``extent=11x6`` (the
    grid positions and offsets are measured against)."""
    if not arg:
        raise ConfigError("name the env: --world minigrid:MiniGrid-DoorKey-5x5-v0")

    def listed(text: str | None) -> list[str] | None:
        return None if text is None else [m.strip() for m in text.split(",") if m.strip()]

    size = None
    if extent is not None:
        width, _, height = extent.lower().partition("x")
        if not (width.strip().isdigit() and height.strip().isdigit()):
            raise ConfigError(f"extent is WIDTHxHEIGHT in cells (11x6), not {extent!r}")
        size = (int(width), int(height))
    return MiniGridWorld(
        arg, actions=actions, macros=listed(macros), objects=listed(objects), extent=size
    )
