"""One frozen configuration per method, with the reference's values as defaults.

The paper compares three methods (section 3): a baseline rewarded at every
correct step, top-down sub-goal discovery alone, and top-down plus bottom-up.
Each is a preset of :class:`MethodConfig`; every constant of the cognitive
loop is a named field here, none is buried in the code. The values are those
of the authors' public implementation (``docs/reference-loop.md``).

:func:`load_config` reads a method's overrides from a TOML file::

    method = "top-down"          # the preset to start from (default: "combined")
    attenuation = 0.8            # any MethodConfig field, by its name

    [novelty]                    # an internal policy's config
    weight = 0.2

    [internal_effectance]
    max_chain_depth = false      # false turns off a field that None disables: any depth

    [prospection]
    weight = false               # ... here: no bottom-up discovery

    [prospection.containment]    # nested further
    floor = 0.6

    [perception]                 # the nested PerceptionConfig
    epochs = 20
    hidden = [64, 32]

An unknown key, a value of the wrong type (``true`` is not an integer, an
integer is a fine float, ``nan`` is refused) or one the dataclass rejects
raises ConfigError naming the key (``perception.epochs``); a file that cannot
be read as TOML raises InputError naming the file.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import (
    TYPE_CHECKING,
    Any,
    Literal,
    TypeVar,
    Union,
    get_args,
    get_origin,
    get_type_hints,
)

from emdb_kg.errors import ConfigError, InputError
from emdb_kg.loop.effectance import ExternalEffectanceConfig
from emdb_kg.loop.novelty import NoveltyConfig
from emdb_kg.loop.prospection import ProspectionConfig
from emdb_kg.loop.topdown import TopDownConfig
from emdb_kg.loop.value import ValueConfig
from emdb_kg.perception import PerceptionConfig

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = ["ABLATIONS", "METHODS", "PAPER_METHODS", "MethodConfig", "load_config", "preset"]


@dataclass(frozen=True)
class MethodConfig:
    """Everything that defines one method of the paper's experiments, in any world."""

    name: str = "combined"
    """The method's name: ``baseline``, ``top-down``, ``combined`` or ``lifelong``."""
    progress_reward: bool = False
    """Reward the missions at every step of progress, where the world measures progress
    (the baseline), instead of only when they are met."""
    terminal_mission_only: bool = False
    """Pursue only the world's terminal mission (the baseline has no place mission)."""

    # --- needs and drives (section 2; their weights compete in policy selection)
    mission_weight: float = 1.0
    """Weight of the mission needs (the fruit shop's classify and place)."""
    drive_min_evaluation: float = 0.8
    """A mission drive evaluates (1 - m) exp(-k x) + m for an input x in [0, 1), 0 at 1."""
    drive_decay: float = 5.0
    """The k of the exponential drive evaluation."""

    # --- policy selection
    softmax_temperature: float = 0.3
    """Temperature of the softmax over policy activations."""
    activation_threshold: float = 0.01
    """A node counts as active above this activation."""
    skip_unchanged_policies: bool = True
    """Leave out a policy that changed nothing until the perception changes again (the
    reference's behaviour when the paper was written)."""
    change_tolerance: float = 0.01
    """A perceived value moved when it changed by more than this."""

    # --- goals
    attenuation: float = 0.7
    """An upstream goal feeds its sub-goal at this factor of its activation."""
    goal_history: int = 300
    """Confidence window of a goal's own perceptual class."""
    goal_hit_threshold: float = 0.5
    """A rewarded state counts as a success of the goal's class when predicted above it."""
    goal_miss_threshold: float = 0.1
    """An unrewarded state counts as a failure of the goal's class when predicted above it."""

    # --- learning
    explain_every_reward: bool = False
    """Explain every goal a step rewarded: the step's point goes to the most active C-Node
    of the executed policy of the most active rewarded goal, and a rewarded goal without a
    C-Node of that policy gets one, even where another goal's C-Node took the point (the
    paper gives the point to the most active rewarded C-Node and makes a node only for a
    reward no C-Node explained, so a goal whose reward comes with another's never gets a
    C-Node of that policy, or never teaches it the states the other's covers;
    ``lifelong``'s ``explain``)."""

    confidence_by_prediction: bool = False
    """A P-Node's confidence counts an antipoint as a miss only where its class predicted the
    state inside (over ``antipoint_threshold``, where the antipoint also trains it); the
    reference counts every antipoint, so a C-Node whose policy is tried, and fails, near its
    class's border keeps a confidence near the share of its points however well its class
    reads those states as outside, and top-down discovery never makes its P-Node a goal
    (``lifelong``'s ``confidence``; ``docs/results/holding/``)."""

    skip_contradicted_training: bool = False
    """A sample that disagrees with its class's prediction marks the class for training
    only if the class's FIFO does not hold the same state with the other label (the
    reference trains on every disagreement). A class holding both labels of one state
    reads it near 0.5, which disagrees with every later sample of it, so it trains on
    each one and never learns more from it: in DoorKey the effect goal "Agent turned",
    whose states after a turn look like those after any other step, and C-Nodes seeded by
    a reward that the state does not decide (``lifelong``'s ``contradiction``;
    ``ClassifierBank.add_sample``)."""

    # --- transfer
    hold_carried_inputs: bool = False
    """In a memory carried into a new task, every class it brings reads (and learns from)
    each state with the dimensions no sample of the old task varied in held at the value
    they always had (:mod:`emdb_kg.perception.held`; ``lifelong``'s ``held``): what those
    dimensions do in the new task taught these classes nothing."""

    keep_carried_meanings: bool = False
    """In a memory carried into a new task, every top-down goal keeps the meaning it was
    carried with: a copy of its P-Node's class as carried becomes the goal's own class,
    which no longer learns, while the P-Node's class goes on learning where its C-Node
    applies in the new task (``lifelong``'s ``meaning``). A top-down goal reads its
    P-Node's class, so without it a C-Node that fails in the new task (its goal's class
    misreading the new task) narrows the goal above it too: a carried goal "key carried"
    then no longer reads itself reached with the key in hand and pulls the sub-goal
    before it, reached by dropping the key (``docs/results/transfer-screens/``)."""

    # --- trials
    iterations_per_trial: int | None = None
    """A trial ends after this many iterations, or on the terminal reward (None: the
    world's own trial length, the fruit shop's 20)."""

    # --- the internal policies (section 2), one config each; weight None turns one off
    novelty: NoveltyConfig = field(default_factory=NoveltyConfig)
    """Novelty, the only exploration."""
    external_effectance: ExternalEffectanceConfig = field(default_factory=ExternalEffectanceConfig)
    """External effectance: environment effects become goals."""
    internal_effectance: TopDownConfig = field(default_factory=TopDownConfig)
    """Internal effectance: top-down sub-goals (section 2.1)."""
    prospection: ProspectionConfig = field(default_factory=ProspectionConfig)
    """Prospection: bottom-up sub-goal links from containment (section 2.2)."""

    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    """The perceptual classes' network, training and confidence window."""

    value: ValueConfig = field(default_factory=ValueConfig)
    """Goals and links valued by what they bring the mission (all off in the paper's
    methods; see :mod:`emdb_kg.loop.value`)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.attenuation < 1.0:
            raise ConfigError(f"attenuation must lie in (0, 1), not {self.attenuation}")
        if self.softmax_temperature <= 0.0:
            raise ConfigError("softmax_temperature must be > 0")
        if self.iterations_per_trial is not None and self.iterations_per_trial < 1:
            raise ConfigError("iterations_per_trial must be >= 1")

    @property
    def top_down(self) -> bool:
        """Whether top-down discovery is on."""
        return self.internal_effectance.weight is not None

    @property
    def bottom_up(self) -> bool:
        """Whether bottom-up discovery is on."""
        return self.prospection.weight is not None

    def replace(self, **changes: Any) -> MethodConfig:
        """A copy with some fields changed; an unknown field raises ConfigError naming it."""
        known = {f.name for f in dataclasses.fields(self)}
        for key in changes:
            if key not in known:
                raise ConfigError(f"unknown config key {key!r}")
        return dataclasses.replace(self, **changes)


VALUE_MECHANISMS = ("links", "satisfied", "fade", "exploit", "returns")
"""The mechanisms ``lifelong`` adds to ``combined`` that are switches of ValueConfig."""

LIFELONG_MECHANISMS = (
    *VALUE_MECHANISMS,
    "chains",
    "explain",
    "confidence",
    "contradiction",
    "held",
    "meaning",
)
"""Every mechanism ``lifelong`` adds to ``combined``: the value switches, ``chains``
(top-down discovery's chains of any depth; ``combined`` keeps the paper's depth 1),
``explain`` (every rewarded goal explained: the point to the most active rewarded goal's
C-Node, a C-Node for a rewarded goal the executed policy has none for), ``confidence``
(a P-Node's confidence misses only the antipoints its class predicted inside),
``contradiction`` (a class does not train on a state its FIFO holds with both labels), ``held`` (a
carried memory's classes read what their old task never varied at its old value) and
``meaning`` (a carried memory's top-down goals keep the class they were carried with);
only a run from a carried memory is changed by the last two."""


def _with_mechanisms(name: str, mechanisms: tuple[str, ...]) -> MethodConfig:
    """``combined`` with ``mechanisms`` of ``lifelong``'s on (value switches, ``chains``,
    ``explain``, ``confidence``, ``contradiction``, ``held``, ``meaning``)."""
    switches = {m: True for m in mechanisms if m in VALUE_MECHANISMS}
    depth = None if "chains" in mechanisms else TopDownConfig().max_chain_depth
    return MethodConfig(
        name=name,
        value=ValueConfig(**switches),
        internal_effectance=TopDownConfig(max_chain_depth=depth),
        explain_every_reward="explain" in mechanisms,
        confidence_by_prediction="confidence" in mechanisms,
        skip_contradicted_training="contradiction" in mechanisms,
        hold_carried_inputs="held" in mechanisms,
        keep_carried_meanings="meaning" in mechanisms,
    )


METHODS: dict[str, MethodConfig] = {
    "baseline": MethodConfig(
        name="baseline",
        progress_reward=True,
        terminal_mission_only=True,
        novelty=NoveltyConfig(weight=0.2),
        external_effectance=ExternalEffectanceConfig(weight=None),
        internal_effectance=TopDownConfig(weight=None),
        prospection=ProspectionConfig(weight=None),
    ),
    "top-down": MethodConfig(
        name="top-down",
        internal_effectance=TopDownConfig(max_chain_depth=None),
        prospection=ProspectionConfig(weight=None),
    ),
    "combined": MethodConfig(name="combined"),
    "lifelong": _with_mechanisms("lifelong", LIFELONG_MECHANISMS),
}
"""The paper's three methods, and ``lifelong``: ``combined`` with every mechanism of
:mod:`emdb_kg.loop.value`, top-down chains of any depth (``chains``: the returns choose
among the deeper goals' C-Nodes) and every rewarded goal explained by a C-Node of the
executed policy (``explain``), one setting for every world."""

PAPER_METHODS = ("baseline", "top-down", "combined")
"""The paper's methods, whose recorded series never move."""

ABLATIONS: dict[str, MethodConfig] = {
    f"only-{m}": _with_mechanisms(f"only-{m}", (m,)) for m in LIFELONG_MECHANISMS
}
"""``combined`` with one of ``lifelong``'s mechanisms alone, to measure each apart."""


def preset(name: str) -> MethodConfig:
    """The preset of method ``name`` (a method or an ablation); an unknown name raises
    ConfigError."""
    found = METHODS.get(name) or ABLATIONS.get(name)
    if found is None:
        known = ", ".join([*METHODS, *ABLATIONS])
        raise ConfigError(f"unknown method {name!r}; choose one of {known}")
    return found


# ---------------------------------------------------------------- config files

_T = TypeVar("_T", bound="DataclassInstance")
_TOML_TYPES = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}


def load_config(
    path: str | os.PathLike[str], *, base: str | MethodConfig | None = None
) -> MethodConfig:
    """A method's configuration: a preset with the overrides of the TOML file ``path``.

    The preset is the file's ``method`` key, else ``base`` (a preset's name or a
    config), else ``combined``. Top-level keys are :class:`MethodConfig` fields,
    tables its nested configs (``[perception]``, ``[prospection]``,
    ``[prospection.containment]``, ...); types are checked against the fields'
    annotations. ``false`` sets a field that takes None (``weight = false`` under
    ``[prospection]`` turns prospection off), since TOML has no null. See the
    module docstring for an example.

    Raises:
        InputError: the file is missing, unreadable, not UTF-8 or not TOML.
        ConfigError: an unknown key, a wrong type or a rejected value; the
            message names the key, dotted when nested (``perception.epochs``).
    """
    source = Path(path)
    try:
        text = source.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"cannot read {source}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"{source} is not UTF-8 text (byte {exc.start})") from exc
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source} is not valid TOML: {exc}") from exc
    except RecursionError:  # tomllib recurses once per nested array or inline table
        raise InputError(f"{source} is not valid TOML: nested too deeply") from None
    method = table.pop("method", None)
    try:
        if method is not None:
            if not isinstance(method, str):
                raise ConfigError(f"method: expected a string, got {_show(method)}")
            try:
                start = preset(method)
            except ConfigError as exc:
                raise ConfigError(f"method: {exc}") from None
        elif isinstance(base, MethodConfig):
            start = base
        else:
            start = preset(base or "combined")
        return _override(start, table, "")
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


def _override(config: _T, table: Mapping[str, object], prefix: str) -> _T:
    """``config`` (a dataclass) with the values of ``table``, checked against its fields."""
    hints = get_type_hints(type(config))
    fields = {f.name for f in dataclasses.fields(config) if f.init}
    changes: dict[str, object] = {}
    for name, value in table.items():
        key = prefix + name
        if name not in fields:
            raise ConfigError(f"unknown key {key!r}")
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise ConfigError(f"{key}: expected a table [{key}], got {_show(value)}")
            changes[name] = _override(getattr(config, name), value, key + ".")
        else:
            changes[name] = _value(value, hint, key)
    try:
        return dataclasses.replace(config, **changes)
    except ConfigError as exc:  # __post_init__ rejected a value: find which one
        for name, value in changes.items():
            try:
                dataclasses.replace(config, **{name: value})
            except ConfigError:
                raise ConfigError(f"{prefix + name}: {exc}") from exc
        raise ConfigError(f"{', '.join(prefix + n for n in changes)}: {exc}") from exc


def _value(value: object, hint: Any, key: str) -> object:
    """``value`` as read from TOML, checked against the annotation ``hint`` (and converted)."""
    origin, args = get_origin(hint), get_args(hint)
    if origin in (Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        if value is False and len(options) < len(args) and bool not in options:
            return None
        for option in options:
            try:
                return _value(value, option, key)
            except ConfigError:
                pass
        wanted = " or ".join(_describe(a) for a in options)
        if len(options) < len(args):
            wanted += " or false (none)"
        raise ConfigError(f"{key}: expected {wanted}, got {_show(value)}")
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{key}: expected {_describe(hint)}, got {_show(value)}")
        items = [args[0]] * len(value) if args[-1] is Ellipsis else list(args)
        if len(items) != len(value):
            raise ConfigError(f"{key}: expected {len(items)} values, got {len(value)}")
        return tuple(
            _value(v, h, f"{key}[{i}]") for i, (v, h) in enumerate(zip(value, items, strict=True))
        )
    if origin is Literal:
        if any(type(value) is type(a) and value == a for a in args):
            return value
    elif hint is float:  # an integer is a fine float; a boolean is neither; nan passes no check
        if isinstance(value, int | float) and not isinstance(value, bool) and value == value:
            return float(value)
    elif hint in _TOML_TYPES:
        if type(value) is hint:
            return value
    else:  # a field of a type this reader does not know yet: a bug here, not in the file
        raise TypeError(f"{key}: no TOML reading of the annotation {hint!r}")
    raise ConfigError(f"{key}: expected {_describe(hint)}, got {_show(value)}")


def _describe(hint: Any) -> str:
    """The annotation ``hint`` in a TOML user's words."""
    if get_origin(hint) is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(hint))
    if get_origin(hint) is tuple:
        return "an array"
    return _TOML_TYPES.get(hint, str(hint))


def _show(value: object) -> str:
    """A TOML value for an error message: its type and a short form, on one line."""
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    text = repr(value)
    return f"{type(value).__name__} {text[:40] + '...' if len(text) > 40 else text}"
