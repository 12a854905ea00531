"""Peers: stable-baselines3's PPO and DQN in the same world as e-MDB, on the same terms.

:class:`WorldEnv` shows any :class:`~emdb_kg.loop.world.World` as a
Gymnasium env: the perception is the observation (a ``Box`` in [0, 1]), the
world's policies are the actions (``Discrete``), the reward is 1 when the
terminal mission is reached and 0 otherwise (the drive input e-MDB's
mission reads), an episode is a trial (it ends at success, at the world's
end of a trial, or after the world's ``trial_length`` policy steps). The
world is seeded from the run's seed exactly as the e-MDB agent seeds it (at
construction, and again by ``reset(seed=...)``), so a peer meets the same
series of tasks in worlds whose generator is drawn at resets only
(MiniGrid, Taxi).

:func:`train_peer` trains one peer until the budget of environment steps
(:mod:`emdb_kg.runs.metering`) is spent, with one torch thread. Needs the
``peers`` extra (``pip install -e .[peers]``). :func:`random_policy` is the
floor beside them: uniformly random policies, metered alike.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from emdb_kg.errors import ConfigError
from emdb_kg.loop.agent import run_seeds
from emdb_kg.loop.world import World, reset_world, step_world
from emdb_kg.runs.metering import Meter, RunSeries

__all__ = [
    "PEERS",
    "DQNSettings",
    "PPOSettings",
    "WorldEnv",
    "random_policy",
    "train_peer",
    "world_seed",
]

PEERS = ("ppo", "dqn")


def world_seed(seed: int) -> np.random.SeedSequence:
    """The world's seed sequence for a run's seed: the one the e-MDB agent gives its world."""
    return run_seeds(seed)[0]


class WorldEnv(gym.Env[np.ndarray, np.int64]):
    """A World as a Gymnasium env (see the module docstring).

    Args:
        world: the world; this env seeds it.
        seed: the run's seed.
        meter: counts the steps and records the episodes (a new one by default).
    """

    def __init__(self, world: World, *, seed: int = 0, meter: Meter | None = None) -> None:
        self.metadata = {"render_modes": []}
        self.world = world
        self.meter = meter if meter is not None else Meter(budget=1 << 62)
        world.seed(world_seed(seed))
        size = len(world.perception_names)
        self.observation_space = spaces.Box(0.0, 1.0, (size,), np.float32)
        self.action_space = spaces.Discrete(len(world.policy_names))
        self._missions = frozenset(m.name for m in world.missions)
        self.trial = 0
        self.steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """The world's next trial; with ``seed``, the world is seeded anew from it first (as
        the e-MDB agent seeds it for a run of that seed)."""
        super().reset(seed=seed)
        if seed is not None:
            self.world.seed(world_seed(seed))
        self.trial += 1
        self.steps = 0
        start = reset_world(self.world, self.trial, missions=self._missions)
        self.meter.start(self.world)
        return start.perception.astype(np.float32), {}

    def step(self, action: np.int64 | int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One of the world's policies; reward 1 at the terminal mission."""
        self.steps += 1
        outcome = step_world(self.world, int(action), trial=self.trial, iteration=self.steps)
        primitive = self.meter.count(self.world, int(action))
        terminated = bool(outcome.terminal)
        truncated = not terminated and (outcome.truncated or self.steps >= self.world.trial_length)
        if terminated or truncated:
            self.meter.finish(terminated)
        obs = outcome.perception.astype(np.float32)
        return obs, 1.0 if terminated else 0.0, terminated, truncated, {"primitive": primitive}


@dataclass(frozen=True)
class PPOSettings:
    """PPO's settings: rl-baselines3-zoo's MiniGrid ones, for one env and small budgets."""

    n_steps: int = 256
    """Steps per rollout (the zoo: 128 in each of 8 envs)."""
    batch_size: int = 64
    n_epochs: int = 10
    learning_rate: float = 2.5e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.01
    """A little entropy bonus keeps a sparse-reward task explored."""


@dataclass(frozen=True)
class DQNSettings:
    """DQN's settings: stable-baselines3's defaults, scaled to budgets of thousands of steps."""

    learning_rate: float = 1e-4
    buffer_size: int = 50_000
    learning_starts: int = 200
    batch_size: int = 64
    gamma: float = 0.99
    train_freq: int = 4
    target_update_interval: int = 500
    """The default's 10,000 is beyond a small budget."""
    exploration_fraction: float = 0.2
    """Of ``total_timesteps`` (the budget, counted in policy steps by SB3)."""
    exploration_final_eps: float = 0.05


def random_policy(
    world: World, *, seed: int, budget: int, progress: Callable[[int], None] | None = None
) -> RunSeries:
    """Uniformly random policies in ``world`` (through :class:`WorldEnv`, metered alike)
    until ``budget`` steps are spent: the floor any learner should beat, drawn from a
    generator of the run's seed. Needs no extra."""
    meter = Meter(budget)
    env = WorldEnv(world, seed=seed, meter=meter)
    rng = run_seeds(seed)[1]  # the generator the e-MDB agent of this seed draws from
    actions = len(world.policy_names)
    start = time.perf_counter()
    told = 0
    env.reset(seed=seed)
    while not meter.spent:
        _, _, terminated, truncated, _ = env.step(int(rng.integers(actions)))
        if terminated or truncated:
            env.reset()
        if progress is not None and meter.charged - told >= 64:
            progress(meter.charged - told)
            told = meter.charged
    if progress is not None and meter.charged > told:
        progress(meter.charged - told)
    seconds = time.perf_counter() - start
    meter.close()
    return RunSeries("random", seed, meter.episodes, meter.primitive, meter.policy, seconds)


def train_peer(
    method: str,
    world: World,
    *,
    seed: int,
    budget: int,
    progress: Callable[[int], None] | None = None,
    settings: PPOSettings | DQNSettings | None = None,
) -> RunSeries:
    """Train ``method`` (``ppo`` or ``dqn``) in ``world`` until ``budget`` steps are spent.

    ``progress(n)`` is told of every ``n`` steps of the budget spent.
    """
    try:
        import torch
        from stable_baselines3 import DQN, PPO
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.monitor import Monitor
    except ImportError as exc:  # pragma: no cover - the extra is missing
        raise ConfigError("the peers need stable-baselines3: pip install -e .[peers]") from exc
    if method not in PEERS:
        raise ConfigError(f"a peer is one of {', '.join(PEERS)}, not {method!r}")
    meter = Meter(budget)
    env = Monitor(WorldEnv(world, seed=seed, meter=meter))

    class Budget(BaseCallback):
        """Stops training once the budget is spent, and reports progress."""

        told = 0

        def _on_step(self) -> bool:
            if progress is not None and meter.charged - self.told >= 64:
                progress(meter.charged - self.told)
                self.told = meter.charged
            return not meter.spent

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    start = time.perf_counter()
    try:
        if method == "ppo":
            ppo = settings if isinstance(settings, PPOSettings) else PPOSettings()
            model: Any = PPO("MlpPolicy", env, seed=seed, device="cpu", **dataclasses.asdict(ppo))
        else:
            dqn = settings if isinstance(settings, DQNSettings) else DQNSettings()
            model = DQN("MlpPolicy", env, seed=seed, device="cpu", **dataclasses.asdict(dqn))
        callback = Budget()
        model.learn(total_timesteps=budget, callback=callback)
        if progress is not None and meter.charged > callback.told:
            progress(meter.charged - callback.told)
    finally:
        torch.set_num_threads(threads)
    seconds = time.perf_counter() - start
    meter.close()
    return RunSeries(method, seed, meter.episodes, meter.primitive, meter.policy, seconds)
