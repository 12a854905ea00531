"""Any Gymnasium environment as a world of the e-MDB loop (the world ``gym:ENV_ID``).

A Gymnasium env knows nothing of e-MDB; this adapter reads it as a world:

- the **perception** is the observation, when the observation space is a
  ``Box`` within [0, 1] (or ``MultiBinary``); for other spaces a *perception
  map* gives it: a function ``(observation, env.unwrapped) -> values in [0, 1]``;
- the **policies** are the actions of a ``Discrete`` action space, named by the
  env's ``get_action_meanings()`` when it has one (``action_0``, ... otherwise);
- the one **mission** is the env's success: ``terminated`` with a positive
  reward. It is terminal; any other end of an episode (``terminated`` without
  reward, ``truncated``) ends the trial as a failure;
- a **trial** is an episode, at most the env's ``max_episode_steps`` long;
- the env is seeded once, at its first reset, from the run's seed; its
  generator's state travels in checkpoints.

From the command line: ``emdb-kg run --world gym:ENV_ID`` (with
``--world-module MODULE`` to import the module that registers a user's env,
and ``--world-option perception=MODULE:FUNCTION`` for a perception map).
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from emdb_kg.errors import ConfigError
from emdb_kg.loop.world import Mission, StepOutcome, TrialStart
from sim.env_seed import EnvSeed

__all__ = ["DEFAULT_TRIAL_LENGTH", "GymWorld", "make_gym_world"]

PerceptionMap = Callable[[Any, Any], Any]
DEFAULT_TRIAL_LENGTH = 100
"""Steps in a trial of an env that declares no ``max_episode_steps``."""
_UNSAFE = re.compile(r"[^A-Za-z0-9_.\-]+")


def _name(text: str) -> str:
    """``text`` as a name the memory's IRIs can carry."""
    return _UNSAFE.sub("_", str(text).strip()).strip("_") or "x"


class GymWorld:
    """A Gymnasium environment read as an ``emdb_kg.World`` (see the module docstring).

    Args:
        env: an env, or the id of a registered one.
        perception: a perception map ``(observation, env.unwrapped) -> values``,
            for observation spaces that are not within [0, 1].
        perception_names: one name per perceived value (default ``obs_0``, ...).
        trial_length: the most steps of a trial (default: the env's
            ``max_episode_steps``, else :data:`DEFAULT_TRIAL_LENGTH`).
        kwargs: passed to ``gymnasium.make`` with an id.
    """

    def __init__(
        self,
        env: gym.Env[Any, Any] | str,
        *,
        perception: PerceptionMap | None = None,
        perception_names: Sequence[str] | None = None,
        trial_length: int | None = None,
        **kwargs: Any,
    ) -> None:
        try:
            self.env = gym.make(env, **kwargs) if isinstance(env, str) else env
        except gym.error.Error as exc:
            raise ConfigError(f"gymnasium cannot make {env!r}: {exc}") from exc
        spec = self.env.spec
        self.name = _name(spec.id if spec is not None else type(self.env.unwrapped).__name__)
        self.label = spec.id if spec is not None else self.name
        action_space = self.env.action_space
        if not isinstance(action_space, spaces.Discrete):
            raise ConfigError(
                f"{self.label}: the action space must be Discrete, not {action_space}"
            )
        self._first_action = int(action_space.start)
        meanings = getattr(self.env.unwrapped, "get_action_meanings", None)
        names = list(meanings()) if callable(meanings) else []
        if len(names) != action_space.n or len({_name(n) for n in names}) != len(names):
            names = [f"action_{i}" for i in range(int(action_space.n))]
        self.policy_names: Sequence[str] = tuple(_name(n) for n in names)
        self._map = perception
        if perception is None:
            _check_unit_space(self.label, self.env.observation_space)
            size = int(np.prod(self.env.observation_space.shape or ()))
        else:
            probe, _ = self.env.reset(seed=0)
            size = int(np.asarray(perception(probe, self.env.unwrapped)).size)
        self.perception_names: Sequence[str] = (
            tuple(perception_names)
            if perception_names is not None
            else tuple(f"obs_{i}" for i in range(size))
        )
        if len(self.perception_names) != size:
            raise ConfigError(
                f"{self.label}: {len(self.perception_names)} perception names for {size} values"
            )
        self.missions: Sequence[Mission] = (
            Mission("success", f"{self.label} solved", terminal=True),
        )
        steps = spec.max_episode_steps if spec is not None else None
        self.trial_length = int(trial_length or steps or DEFAULT_TRIAL_LENGTH)
        self._seed = EnvSeed(self.env, self.label)

    def _perceive(self, observation: Any) -> np.ndarray:
        """The observation as perceived values (the loop checks their range and number)."""
        raw = observation if self._map is None else self._map(observation, self.env.unwrapped)
        return np.asarray(raw, dtype=np.float64).reshape(-1)

    def seed(self, sequence: np.random.SeedSequence) -> None:
        """The env's seed for its first reset, from the run's seed."""
        self._seed.seed(sequence)

    def reset(self, trial: int, *, missions: frozenset[str]) -> TrialStart:
        """A new episode (seeded the first time)."""
        observation, _ = self._seed.reset()
        return TrialStart(self._perceive(observation), {"success": 0.0})

    def step(self, policy: int) -> StepOutcome:
        """One action; success is ``terminated`` with a positive reward."""
        observation, reward, terminated, truncated, _ = self.env.step(self._first_action + policy)
        success = bool(terminated) and float(reward) > 0.0
        return StepOutcome(
            self._perceive(observation),
            {"success": 1.0 if success else 0.0},
            terminal=success,
            truncated=not success and bool(terminated or truncated),
        )

    def state_dict(self) -> dict[str, Any]:
        """The env's generator (taken between episodes, it decides every later reset)."""
        return self._seed.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict`."""
        self._seed.load_state_dict(state)


def _check_unit_space(label: str, space: spaces.Space[Any]) -> None:
    """Refuse an observation space the loop cannot read as values in [0, 1]."""
    if isinstance(space, spaces.MultiBinary):
        return
    if isinstance(space, spaces.Box) and np.all(space.low >= 0.0) and np.all(space.high <= 1.0):
        return
    raise ConfigError(
        f"{label}: the observation space {space} is not within [0, 1]; give a perception "
        "map (--world-option perception=MODULE:FUNCTION, or GymWorld(..., perception=f))"
    )


def _function(text: str) -> PerceptionMap:
    """``MODULE:FUNCTION`` imported."""
    module, sep, attribute = text.partition(":")
    if not sep:
        raise ConfigError(f"perception must be MODULE:FUNCTION, not {text!r}")
    try:
        found = getattr(importlib.import_module(module), attribute)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"cannot find the perception map {text!r}: {exc}") from exc
    if not callable(found):
        raise ConfigError(f"the perception map {text!r} is not a function")
    return found


def make_gym_world(
    arg: str | None = None, *, trials: int, perception: str | None = None
) -> GymWorld:
    """The registered world ``gym:ENV_ID``: a Gymnasium env by its id."""
    if not arg:
        raise ConfigError("name the env: --world gym:ENV_ID")
    return GymWorld(arg, perception=_function(perception) if perception else None)
