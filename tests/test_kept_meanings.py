"""Kept meanings (``MethodConfig.keep_carried_meanings``): a carried memory's top-down goals
keep a copy of their P-Node's class as carried, while the P-Node's class learns the new
task; and the bank's class copies that this rests on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from emdb_kg.config import preset
from emdb_kg.loop.compiled import MemoryView, compile_memory
from emdb_kg.perception.bank import ClassifierBank
from emdb_kg.perception.config import PerceptionConfig
from emdb_kg.runs.experiments import run_one
from emdb_kg.runs.worlds import make_world
from tests.helpers import taught_bank

D = 10  # the bank's default input width
OBJECTS = {"objects": "key,door,goal"}


def _states(seed: int, n: int = 20) -> np.ndarray:
    return np.random.default_rng(seed).random((n, D)).astype(np.float32)


@pytest.mark.parametrize("model", ["torch-mlp", "sklearn-mlp"])
def test_a_copied_class_is_its_original_until_they_learn_apart(model: str) -> None:
    """A copy reads every state as its original, holds its samples, flags and confidence,
    and survives the bank's state; training the copy leaves the original as it was."""
    bank = taught_bank(model)
    j = bank.copy_class(0)
    assert j == 2 and len(bank) == 3
    xs = _states(1)
    before = bank.activations(xs)
    logits = bank.raw_logits(xs, [0, j])  # (the sigmoid of an array may round by position)
    np.testing.assert_array_equal(logits[1], logits[0])
    for got, want in zip(bank.samples(j), bank.samples(0), strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(bank.stored_points(j), bank.stored_points(0))
    assert bank.confidence()[j] == bank.confidence()[0]
    again = ClassifierBank(PerceptionConfig(model=model), seed=bank.seed)
    again.load_state_dict(bank.state_dict())
    np.testing.assert_array_equal(again.activations(xs), before)
    for x in _states(2, 30):  # the copy alone learns the opposite of its original
        bank.add_sample(j, x, bool(x[0] < 0.5))
    assert bank.train_pending() == [j]
    after = bank.activations(xs)
    np.testing.assert_array_equal(after[0], before[0])
    assert not np.array_equal(after[j], before[j])


def test_a_copy_of_a_carried_class_reads_held_states_as_its_original() -> None:
    """Copied before the hold or after it, a carried class's copy reads held states, as its
    original does; a copy of a class made after the hold reads states as they are."""
    bank = taught_bank()
    early = bank.copy_class(0)
    bank.hold_unvaried_inputs()
    late = bank.copy_class(1)
    fresh = bank.add_class(seed=11)
    for x in _states(3, 30):
        bank.add_sample(fresh, x, bool(x[-1] > 0.5))
    bank.train_pending()
    fresh_copy = bank.copy_class(fresh)
    xs = _states(4)
    logits = bank.raw_logits(xs)
    for copy, original in ((early, 0), (late, 1), (fresh_copy, fresh)):
        np.testing.assert_array_equal(logits[copy], logits[original])
    again = ClassifierBank(seed=bank.seed)
    again.load_state_dict(bank.state_dict())
    np.testing.assert_array_equal(again.raw_logits(xs), logits)


def test_a_lifelong_transfer_keeps_each_carried_top_down_goals_class(tmp_path: Path) -> None:
    """From Unlock's memory, every top-down goal of a lifelong DoorKey run has a class of
    its own, which holds what its P-Node's class held when carried and has learned
    nothing since, while some P-Node's class learned the new task; a goal made in the new
    task, and every goal of a combined run, still reads its P-Node's class."""
    unlock = make_world("minigrid:MiniGrid-Unlock-v0", trials=200, options=OBJECTS)
    folder = tmp_path / "unlock"  # 200 episodes: long enough for top-down goals
    source = run_one(
        preset("lifelong"), 0, trials=200, world=unlock, folder=folder, checkpoint_every=200
    )
    assert source.bank is not None
    policies = list(unlock.policy_names)
    carried = compile_memory(source.memory, policies)
    topdown = [g for g, p in enumerate(carried.goal_derived) if p is not None]
    assert topdown, "Unlock's memory should carry top-down goals"

    def doorkey(method: str) -> tuple[MemoryView, ClassifierBank]:
        result = run_one(
            preset(method),
            1,
            trials=20,
            world="minigrid:MiniGrid-DoorKey-5x5-v0",
            world_options=OBJECTS,
            from_memory=folder,
        )
        assert result.bank is not None
        return compile_memory(result.memory, policies), result.bank

    view, bank = doorkey("lifelong")
    moved = 0
    for g in topdown:
        here = view.goal_pos[carried.goals[g]]
        p = carried.goal_derived[g]
        assert p is not None
        was, kept = int(carried.pnode_class[p]), int(view.goal_class[here])
        assert view.goal_own_class[here] and kept != was
        for got, want in zip(bank.samples(kept), source.bank.samples(was), strict=True):
            np.testing.assert_array_equal(got, want)
        moved += bank.samples(was)[0].shape != source.bank.samples(was)[0].shape or not (
            np.array_equal(bank.samples(was)[0], source.bank.samples(was)[0])
        )
    assert moved, "some carried P-Node should have learned in DoorKey"
    made_here = [
        g
        for g, p in enumerate(view.goal_derived)
        if p is not None and view.goals[g] not in carried.goal_pos
    ]
    assert not view.goal_own_class[made_here].any()
    combined, _ = doorkey("combined")
    derived = [g for g, p in enumerate(combined.goal_derived) if p is not None]
    assert not combined.goal_own_class[derived].any()
