"""Worlds: the loop depends on the World interface only; any world runs through it.

The Gymnasium env below is defined here and nowhere in emdb-kg: it reaches the
loop only through ``--world gym:...`` and ``--world-module``.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from emdb_kg import World
from emdb_kg.cli import main
from emdb_kg.config import preset
from emdb_kg.errors import ConfigError
from emdb_kg.loop.world import check_world
from emdb_kg.memory import LongTermMemory
from emdb_kg.runs.checkpoint import checkpoint_folders
from emdb_kg.runs.experiments import read_trials, resume_run, run_one
from emdb_kg.runs.worlds import make_world, world_names

ROOT = Path(__file__).resolve().parent.parent
CORRIDOR = "emdbkg-test/Corridor-v0"


class Corridor(gym.Env[np.ndarray, np.int64]):
    """Five cells in a row; walk from the left end to the right end (reward 1 there)."""

    def __init__(self, length: int = 5) -> None:
        self.length = length
        self.observation_space = spaces.Box(0.0, 1.0, (2,), np.float32)
        self.action_space = spaces.Discrete(3)
        self.position = 0

    def _obs(self) -> np.ndarray:
        return np.array([self.position / (self.length - 1), float(self.position == 0)], np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.position = int(self.np_random.integers(0, 2))
        return self._obs(), {}

    def step(self, action: np.int64) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        move = {0: -1, 1: 1, 2: 0}[int(action)]
        self.position = min(self.length - 1, max(0, self.position + move))
        done = self.position == self.length - 1
        return self._obs(), 1.0 if done else 0.0, done, False, {}

    def get_action_meanings(self) -> list[str]:
        return ["left", "right", "wait"]


if CORRIDOR not in gym.registry:
    gym.register(id=CORRIDOR, entry_point=Corridor, max_episode_steps=12)


def _imports(path: Path) -> set[str]:
    """The top-level packages a module imports (at any depth of its code)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("part", ["loop", "runs", "memory", "perception", "config.py"])
def test_the_toolkit_imports_no_world(part: str) -> None:
    """The loop, the runs, the memory and the classes import nothing from sim."""
    base = ROOT / "emdb_kg" / part
    files = [base] if base.suffix == ".py" else sorted(base.rglob("*.py"))
    if not base.exists():  # a module not yet turned into a subpackage
        files = [base.with_suffix(".py")]
    assert files
    offenders = [str(f.relative_to(ROOT)) for f in files if "sim" in _imports(f)]
    assert offenders == []


def test_registered_worlds_include_the_fruit_shop_and_gym() -> None:
    """The fruit shop and the Gymnasium adapter are registered like any other world."""
    assert {"fruit-shop", "gym"} <= set(world_names())


def test_unknown_world_and_option_are_one_line_errors() -> None:
    """An unknown world or option is a ConfigError that names what is known."""
    with pytest.raises(ConfigError, match=r"registered worlds: .*fruit-shop"):
        make_world("no-such-world", trials=10)
    with pytest.raises(ConfigError, match="takes no option 'speed'; its options: curriculum"):
        make_world("fruit-shop", trials=10, options={"speed": "1"})
    with pytest.raises(ConfigError, match="not within"):
        make_world("gym:CartPole-v1", trials=10)


def _worlds() -> list[World]:
    return [
        make_world("fruit-shop", trials=40),
        make_world(f"gym:{CORRIDOR}", trials=40),
    ]


@pytest.mark.parametrize("index", [0, 1], ids=["fruit-shop", "gym-corridor"])
def test_world_invariants(index: int) -> None:
    """A world serves the loop: its perception lies in [0, 1] and a seed fixes its future,
    also after its state was saved as JSON and restored."""
    world = _worlds()[index]
    assert check_world(world) == []
    rng = np.random.default_rng(3)
    plan = [int(rng.integers(len(world.policy_names))) for _ in range(60)]

    def rollout(w: World, first_trial: int) -> list[np.ndarray]:
        seen = []
        trial = first_trial
        start = w.reset(trial, missions=frozenset(m.name for m in w.missions))
        seen.append(start.perception)
        for policy in plan:
            outcome = w.step(policy)
            seen.append(outcome.perception)
            assert set(outcome.drives) >= {m.name for m in w.missions}
            if outcome.terminal or outcome.truncated:
                trial += 1
                seen.append(
                    w.reset(trial, missions=frozenset(m.name for m in w.missions)).perception
                )
        return seen

    world.seed(np.random.SeedSequence(7))
    first = rollout(world, 25)
    for values in first:
        assert np.all((values >= 0.0) & (values <= 1.0))
    twin = _worlds()[index]
    twin.seed(np.random.SeedSequence(7))
    assert all(np.array_equal(a, b) for a, b in zip(first, rollout(twin, 25), strict=True))
    saved = json.loads(json.dumps(world.state_dict()))
    after_save = rollout(world, 30)
    restored = _worlds()[index]
    restored.seed(np.random.SeedSequence(99))
    restored.load_state_dict(saved)
    assert all(np.array_equal(a, b) for a, b in zip(after_save, rollout(restored, 30), strict=True))


def test_gym_env_runs_through_the_cli(tmp_path: Path) -> None:
    """An env emdb-kg has never seen runs 100 trials through --world gym:ID; its memory
    passes SHACL and its goals answer the named queries."""
    out = tmp_path / "runs"
    argv = ["run", "--world", f"gym:{CORRIDOR}", "--world-module", "tests.test_worlds"]
    assert main([*argv, "--trials", "100", "--out", str(out), "--checkpoint-every", "0"]) == 0
    folder = out / "combined" / "seed-0"
    trials = read_trials(folder / "trials.csv")
    assert len(trials) == 100 and all(1 <= t.iterations <= 12 for t in trials)
    assert any(t.success for t in trials)
    memory = LongTermMemory.load(folder / "ltm.ttl")
    assert memory.validate().conforms
    goals = memory.query("goals").values()
    assert any(row["origin"].endswith("Mission") for row in goals)
    labels = {row["label"] for row in goals}
    assert f"{CORRIDOR} solved" in labels
    policies = {
        str(p).rsplit("/", 1)[-1] for p in memory.query("cnodes").values() for p in [p["policy"]]
    }
    assert policies <= {"left", "right", "wait"}


def test_gym_world_resumes_the_same_series(tmp_path: Path) -> None:
    """A run in a Gymnasium world resumed from a checkpoint gives the uninterrupted series."""
    spec = f"gym:{CORRIDOR}"
    whole = run_one(preset("combined"), 4, trials=30, world=spec)
    folder = tmp_path / "run"
    run_one(preset("combined"), 4, trials=30, world=spec, folder=folder, checkpoint_every=10)
    for late in checkpoint_folders(folder)[1:]:
        shutil.rmtree(late)  # keep the checkpoint of trial 10 only
    resumed = resume_run(folder)
    assert resumed.trials == whole.trials


def test_world_given_as_an_object(tmp_path: Path) -> None:
    """A World object runs as well as a name; resuming its run needs the object again."""
    from sim.gym_world import GymWorld

    result = run_one(
        preset("top-down"), 1, trials=20, world=GymWorld(CORRIDOR), folder=tmp_path,
        checkpoint_every=10,
    )  # fmt: skip
    assert len(result.trials) == 20
    with pytest.raises(Exception, match="pass it"):
        resume_run(tmp_path)
    assert resume_run(tmp_path, world=GymWorld(CORRIDOR)).trials == result.trials


PLUGIN = '''
"""A throwaway world package: a light to switch on, registered by entry point."""

import numpy as np

from emdb_kg import Mission, StepOutcome, TrialStart


class Switch:
    name = "switch"
    label = "A light switch"
    perception_names = ("light",)
    policy_names = ("press", "wait")
    missions = (Mission("light_on", "Light switched on", terminal=True),)
    trial_length = 6

    def seed(self, sequence):
        self.rng = np.random.default_rng(sequence)

    def reset(self, trial, *, missions):
        self.light = 0.0
        return TrialStart(np.array([self.light]), {"light_on": 0.0})

    def step(self, policy):
        if policy == 0 and self.rng.random() < 0.7:
            self.light = 1.0
        done = self.light == 1.0
        return StepOutcome(np.array([self.light]), {"light_on": float(done)}, terminal=done)

    def state_dict(self):
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state):
        self.rng.bit_generator.state = state["rng"]


def make_switch(arg=None, *, trials):
    return Switch()
'''


def test_a_package_adds_a_world_by_entry_point(tmp_path: Path) -> None:
    """A package built and installed here, with an entry point in emdb_kg.worlds, runs
    through emdb-kg run --world NAME in a fresh process."""
    source = tmp_path / "src"
    (source / "switch_world").mkdir(parents=True)
    (source / "switch_world" / "__init__.py").write_text(textwrap.dedent(PLUGIN))
    (source / "pyproject.toml").write_text(
        textwrap.dedent(
            """
            [build-system]
            requires = ["hatchling"]
            build-backend = "hatchling.build"

            [project]
            name = "switch-world"
            version = "0.1"

            [project.entry-points."emdb_kg.worlds"]
            switch = "switch_world:make_switch"
            """
        )
    )
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
         "--no-index", "--target", str(target), str(source)],
        check=True, capture_output=True,
    )  # fmt: skip
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), str(ROOT)])}
    out = tmp_path / "runs"
    done = subprocess.run(
        [sys.executable, "-m", "emdb_kg", "run", "--world", "switch", "--method", "combined",
         "--trials", "40", "--out", str(out), "--checkpoint-every", "0"],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    trials = read_trials(out / "combined" / "seed-0" / "trials.csv")
    assert len(trials) == 40 and sum(t.success for t in trials) > 20
    memory = LongTermMemory.load(out / "combined" / "seed-0" / "ltm.ttl")
    assert memory.validate().conforms
    assert "Light switched on" in {row["label"] for row in memory.query("goals").values()}
