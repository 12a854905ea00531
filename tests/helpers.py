"""Small builders the tests share: an agent in the fruit shop, by the world's registered name,
a rollout of a plan through any world, a bench script imported from its file, and the
digests of a folder's files (to show a reader left them as they were)."""

from __future__ import annotations

import hashlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np

from emdb_kg.config import MethodConfig
from emdb_kg.loop.agent import Agent
from emdb_kg.loop.world import World
from emdb_kg.perception.bank import ClassifierBank
from emdb_kg.perception.config import PerceptionConfig
from emdb_kg.runs.worlds import make_world


def fruit_shop_agent(config: MethodConfig, *, seed: int = 0, trials: int = 750) -> Agent:
    """An agent of ``config`` in the registered ``fruit-shop`` world, for ``trials`` trials."""
    return Agent(config, make_world("fruit-shop", trials=trials), seed=seed)


def rollout(
    world: World, plan: list[int], first_trial: int, missions: frozenset[str]
) -> list[np.ndarray]:
    """The perceptions of ``plan`` played from a reset at ``first_trial``, resetting the
    world (the next trial) whenever an episode ends or a trial's length runs out."""
    seen = [world.reset(first_trial, missions=missions).perception]
    trial, steps = first_trial, 0
    for policy in plan:
        outcome = world.step(policy)
        steps += 1
        seen.append(outcome.perception)
        if outcome.terminal or outcome.truncated or steps >= world.trial_length:
            trial, steps = trial + 1, 0
            seen.append(world.reset(trial, missions=missions).perception)
    return seen


BENCH = Path(__file__).resolve().parent.parent / "bench"


def bench_module(name: str) -> ModuleType:
    """The bench script ``bench/<name>.py``, imported from its file (bench/ is not a
    package), once."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def file_digests(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (by its path there) and the SHA-256 of its bytes."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def taught_bank(model: str = "torch-mlp", seed: int = 3, dim: int = 10) -> ClassifierBank:
    """A bank of two trained classes (class k: "dimension k above 0.5") whose samples never
    vary in the last dimension (0.25 there), for the tests of carried classes."""
    rng = np.random.default_rng(seed)
    bank = ClassifierBank(PerceptionConfig(model=model), seed=seed)
    for _ in range(2):
        bank.add_class()
    for _ in range(40):
        x = rng.random(dim).astype(np.float32)
        x[-1] = 0.25
        for k in range(2):
            bank.add_sample(k, x, bool(x[k] > 0.5))
    bank.train_pending()
    return bank


def write_episodes(
    folder: Path, seed: int, won: list[int], *, steps: int = 5, method: str = "lifelong"
) -> None:
    """A benchmark run's episodes file (``episodes/<method>-seed<N>.csv``, the columns
    ``emdb-kg benchmark`` writes): success per episode as ``won``, ``steps`` primitive and
    policy steps each."""
    (folder / "episodes").mkdir(parents=True, exist_ok=True)
    header = (
        "episode,primitive_steps,policy_steps,success,optimum,optimum_primitive,"
        "spent,idle_steps,uses"
    )
    rows = [header] + [f"{i + 1},{steps},{steps},{w},3,5,3,0,0:3" for i, w in enumerate(won)]
    (folder / "episodes" / f"{method}-seed{seed}.csv").write_text("\n".join(rows) + "\n")
