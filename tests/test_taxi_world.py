"""The Taxi world: perception, macro policies, the oracle, seeding, and e-MDB in it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from emdb_kg import World
from emdb_kg.config import preset
from emdb_kg.errors import ConfigError
from emdb_kg.loop.world import check_world
from emdb_kg.runs.experiments import run_one
from emdb_kg.runs.worlds import make_world
from sim.taxi_world import (
    LANDMARKS,
    MACROS,
    PERCEPTION_NAMES,
    PRIMITIVES,
    TaxiWorld,
    make_taxi_world,
)
from tests.helpers import rollout

ALL = frozenset({"delivered"})


def _seeded(actions: str = "macro", seed: int = 7) -> TaxiWorld:
    world = TaxiWorld(actions=actions)
    world.seed(np.random.SeedSequence(seed))
    return world


def _rollout(world: World, plan: list[int], first_trial: int) -> list[np.ndarray]:
    return rollout(world, plan, first_trial, ALL)


def _solve(world: TaxiWorld) -> tuple[int, int, bool]:
    """Fetch and deliver the passenger with the macros: policy steps, primitive steps, success."""
    _, _, passenger, destination = world.decode(world.state)
    steps = primitive = 0
    outcome = None
    for macro in (f"go_to_{LANDMARKS[passenger]}", "pick_up", f"go_to_{LANDMARKS[destination]}",
                  "drop_off"):  # fmt: skip
        outcome = world.step(world.policy_names.index(macro))
        if world.last_primitive_steps:
            steps += 1
        primitive += world.last_primitive_steps
    assert outcome is not None
    return steps, primitive, outcome.terminal


def test_taxi_is_registered_by_name(checkout_worlds: dict[str, str]) -> None:
    """pyproject.toml registers the factory as ``taxi``; the name builds the world."""
    assert checkout_worlds["taxi"] == "sim.taxi_world:make_taxi_world"
    world = make_world("taxi", trials=10, options={"actions": "primitive"})
    assert isinstance(world, TaxiWorld) and world.policy_names == PRIMITIVES
    assert world.trial_length == 200
    with pytest.raises(ConfigError, match="no argument"):
        make_world("taxi:Taxi-v3", trials=10)
    with pytest.raises(ConfigError, match="actions must be"):
        make_taxi_world(trials=1, actions="fly")


@pytest.mark.parametrize("actions", ["macro", "primitive"])
def test_world_invariants(actions: str) -> None:
    """Nine values in [0, 1]; the same seed gives the same series, also after a JSON round
    trip of the world's state between trials."""
    world = _seeded(actions)
    assert check_world(world) == []
    assert world.perception_names == PERCEPTION_NAMES and len(PERCEPTION_NAMES) == 9
    rng = np.random.default_rng(5)
    plan = [int(rng.integers(len(world.policy_names))) for _ in range(120)]
    first = _rollout(world, plan, 1)
    assert all(np.all((v >= 0.0) & (v <= 1.0)) for v in first)
    assert all(
        np.array_equal(a, b)
        for a, b in zip(first, _rollout(_seeded(actions), plan, 1), strict=True)
    )
    saved = json.loads(json.dumps(world.state_dict()))
    after = _rollout(world, plan, 40)
    restored = _seeded(actions, seed=99)
    restored.load_state_dict(saved)
    assert all(
        np.array_equal(a, b) for a, b in zip(after, _rollout(restored, plan, 40), strict=True)
    )


def test_the_tasks_do_not_depend_on_what_the_agent_does() -> None:
    """The fares of a seed are the same whatever policies ran in between (resets draw alone)."""
    busy, idle = _seeded(), _seeded()
    for trial in range(1, 11):
        busy.reset(trial, missions=ALL)
        idle.reset(trial, missions=ALL)
        assert busy.state == idle.state
        for policy in range(6):
            busy.step(policy)


def test_the_macros_deliver_and_the_oracle_agrees() -> None:
    """Going to the passenger, picking up, going to the destination and dropping off
    delivers; the oracle's optimum is at most those four policies and their moves."""
    world = _seeded()
    for trial in range(1, 31):
        world.reset(trial, missions=ALL)
        optimum, primitive_optimum = world.optimum(), world.optimum_primitive()
        steps, primitive, success = _solve(world)
        assert success
        assert optimum is not None and optimum <= steps <= 4
        assert primitive_optimum == primitive  # the macros' moves are shortest paths


def test_following_the_next_macro_delivers_in_the_fewest_steps() -> None:
    """Running :meth:`TaxiWorld.next_macro` at every step delivers in the optimum's policy
    and primitive steps, from every fare."""
    world = _seeded(seed=5)
    for trial in range(1, 31):
        world.reset(trial, missions=ALL)
        optimum, primitive_optimum = world.optimum(), world.optimum_primitive()
        steps = primitive = 0
        terminal = False
        while not terminal and steps < 10:
            terminal = world.step(world.policy_names.index(world.next_macro())).terminal
            steps += 1
            primitive += world.last_primitive_steps
        assert terminal
        assert (steps, primitive) == (optimum, primitive_optimum)


def test_a_macro_that_cannot_act_does_nothing() -> None:
    """No pick-up without the passenger here, no drop-off without them aboard: zero steps."""
    world = _seeded()
    world.reset(1, missions=ALL)
    row, col, passenger, _ = world.decode(world.state)
    elsewhere = next(i for i, loc in enumerate(world.locs) if loc != (row, col) and i != passenger)
    world.step(world.policy_names.index(f"go_to_{LANDMARKS[elsewhere]}"))
    before = world.state
    for macro in ("pick_up", "drop_off", f"go_to_{LANDMARKS[elsewhere]}"):
        world.step(world.policy_names.index(macro))
        assert world.last_primitive_steps == 0 and world.state == before


def test_the_oracle_is_never_beaten_by_random_rollouts() -> None:
    """No random series of macros delivers in fewer steps than the oracle says."""
    world = _seeded(seed=3)
    rng = np.random.default_rng(1)
    successes = 0
    for trial in range(1, 201):
        world.reset(trial, missions=ALL)
        optimum, primitive_optimum = world.optimum(), world.optimum_primitive()
        assert optimum is not None and primitive_optimum is not None
        steps = primitive = 0
        for _ in range(world.trial_length):
            outcome = world.step(int(rng.integers(len(world.policy_names))))
            steps += 1
            primitive += world.last_primitive_steps
            if outcome.terminal or outcome.truncated:
                break
        if outcome.terminal:
            successes += 1
            assert steps >= optimum and primitive >= primitive_optimum
    assert successes > 0


def test_known_subgoals_follow_the_fare() -> None:
    """At the passenger, aboard, at the destination, delivered: each holds in its turn."""
    world = _seeded()
    known = world.known_subgoals()
    assert [k.name for k in known] == [
        "at_passenger", "passenger_aboard", "at_destination", "delivered",
    ]  # fmt: skip
    assert [k.terminal for k in known] == [False, False, False, True]
    for trial in range(1, 6):
        states = [world.reset(trial, missions=ALL).perception]
        _, _, passenger, destination = world.decode(world.state)
        for macro in (f"go_to_{LANDMARKS[passenger]}", "pick_up",
                      f"go_to_{LANDMARKS[destination]}", "drop_off"):  # fmt: skip
            states.append(world.step(world.policy_names.index(macro)).perception)
        held = np.array([k.holds(np.array(states)) for k in known])
        assert held[:, 1].tolist() == [True, False, False, False]
        assert held[:, 2].tolist() == [False, True, False, False]
        assert held[:, 3].tolist() == [False, True, True, False]
        assert held[3, 4] and not held[1, 4]
    assert "passenger aboard" in world.describe(np.array(states[2:4]))


def test_emdb_runs_in_taxi_and_its_memory_conforms() -> None:
    """Fifteen trials of e-MDB in Taxi: it drives about, learns effects, and its memory
    passes SHACL (delivering takes it a few dozen trials)."""
    result = run_one(preset("combined"), 0, trials=15, world=TaxiWorld())
    assert len(result.trials) == 15
    assert all(t.optimal_steps is not None and t.optimal_steps <= 4 for t in result.trials)
    assert result.memory.validate().conforms
    goals = result.memory.query("goals").values()
    assert any(row["origin"].endswith("EnvironmentEffect") for row in goals)
    policies = {str(r["policy"]).rsplit("/", 1)[-1] for r in result.memory.query("cnodes").values()}
    assert policies and policies <= set(MACROS)
