"""Held inputs (:mod:`emdb_kg.perception.held`): a carried memory's classes read, and learn
from, what their old task never varied at the value it always had there."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from emdb_kg.config import preset
from emdb_kg.perception.bank import ClassifierBank
from emdb_kg.perception.held import HeldInputs, unvaried
from emdb_kg.runs.checkpoint import checkpoint_folders
from emdb_kg.runs.experiments import RunResult, resume_run, run_one
from emdb_kg.runs.worlds import make_world
from tests.helpers import taught_bank

D = 10  # the bank's default input width
OBJECTS = {"objects": "key,door,goal"}


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        arrays(
            np.float32,
            st.tuples(st.integers(0, 4), st.just(4)),
            elements=st.sampled_from([0.0, 0.5]),
        ),
        max_size=4,
    )
)
def test_unvaried_marks_exactly_the_dimensions_no_sample_varied_in(
    samples: list[np.ndarray],
) -> None:
    """A dimension is held when every sample of every array has one value there, and it is
    held at that value; with no sample, nothing is held."""
    held, values = unvaried(samples, 4)
    rows = [s for s in samples if len(s)]
    if not rows:
        assert not held.any() and not values.any()
        return
    stacked = np.concatenate(rows)
    for d in range(4):
        alike = bool(np.all(stacked[:, d] == stacked[0, d]))
        assert held[d] == alike
        assert values[d] == (stacked[0, d] if alike else 0.0)


def _twin(bank: ClassifierBank) -> ClassifierBank:
    twin = ClassifierBank(seed=bank.seed)
    twin.load_state_dict(bank.state_dict())
    return twin


def _held(x: np.ndarray) -> np.ndarray:
    out = x.copy()
    out[-1] = 0.25
    return out


def test_carried_classes_read_held_states_and_later_classes_read_them_as_they_are() -> None:
    """After the hold, the classes the bank had read a state as an unheld twin reads it with
    the held dimension at its old value; a class added after reads the state itself."""
    bank = taught_bank()
    twin = _twin(bank)
    assert bank.hold_unvaried_inputs().tolist() == [False] * (D - 1) + [True]
    assert isinstance(bank.model, HeldInputs)
    for b in (bank, twin):
        b.add_class(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(30):  # the new class learns from states whose last dimension varies
        x = rng.random(D).astype(np.float32)
        for b in (bank, twin):
            b.add_sample(2, x, bool(x[-1] > 0.5))
    bank.train_pending()
    twin.train_pending()
    for _ in range(20):
        x = rng.random(D).astype(np.float32)
        np.testing.assert_array_equal(bank.activations(x)[:2], twin.activations(_held(x))[:2])
        assert bank.activations(x)[2] == twin.activations(x)[2]
    assert (
        bank.activations(np.full(D, 0.9, np.float32))[2]
        != bank.activations(_held(np.full(D, 0.9, np.float32)))[2]
    )  # the new class does read the last dimension


def test_a_held_class_learns_from_held_states() -> None:
    """A carried class trained on states whose held dimension varies ends as its twin
    trained on the same states held, sample for sample."""
    bank = taught_bank()
    twin = _twin(bank)
    bank.hold_unvaried_inputs()
    rng = np.random.default_rng(5)
    for _ in range(60):
        x = rng.random(D).astype(np.float32)
        label = bool(x[0] > 0.5)
        marked = bank.add_sample(0, x, label)
        assert marked == twin.add_sample(0, _held(x), label)
        bank.train_pending()
        twin.train_pending()
    for _ in range(20):
        x = rng.random(D).astype(np.float32)
        assert bank.activations(x)[0] == twin.activations(_held(x))[0]


def test_the_hold_is_part_of_the_banks_state() -> None:
    """A bank loaded from a held bank's state holds as it did; loading a state without a
    hold drops it."""
    bank = taught_bank()
    plain = bank.state_dict()
    bank.hold_unvaried_inputs()
    again = ClassifierBank(seed=bank.seed)
    again.load_state_dict(bank.state_dict())
    assert isinstance(again.model, HeldInputs)
    x = np.full(D, 0.8, np.float32)
    np.testing.assert_array_equal(again.activations(x), bank.activations(x))
    bank.load_state_dict(plain)
    assert not isinstance(bank.model, HeldInputs)
    np.testing.assert_array_equal(bank.activations(x), _twin(bank).activations(x))


def test_a_hold_saved_as_a_count_of_classes_still_loads() -> None:
    """A state saved before holds marked classes one by one (``n_held``: the first classes
    are carried) loads as the same hold: a class added after it reads states as they are."""
    bank = taught_bank()
    bank.hold_unvaried_inputs()
    bank.add_class(seed=11)
    state = bank.state_dict()
    hold = state["held_inputs"]
    assert hold["carried"].tolist() == [True, True, False]
    state["held_inputs"] = {"held": hold["held"], "values": hold["values"], "n_held": 2}
    again = ClassifierBank(seed=bank.seed)
    again.load_state_dict(state)
    model = again.model
    assert isinstance(model, HeldInputs)
    assert model.carried.tolist() == [True, True, False]
    xs = np.random.default_rng(2).random((5, D)).astype(np.float32)
    np.testing.assert_array_equal(again.raw_logits(xs), bank.raw_logits(xs))


def test_a_lifelong_transfer_holds_what_unlock_never_varied_and_resumes_identically(
    tmp_path: Path, checkout_worlds: dict[str, str]
) -> None:
    """From Unlock's memory (Unlock has no goal square: its offsets always read 0), a
    lifelong DoorKey run holds the goal's offsets for the carried classes, a combined one
    holds nothing, and the lifelong run resumed from its first checkpoint ends as the run
    without a break."""
    unlock = make_world("minigrid:MiniGrid-Unlock-v0", trials=30, options=OBJECTS)
    source = tmp_path / "unlock"
    run_one(preset("lifelong"), 0, trials=30, world=unlock, folder=source, checkpoint_every=30)
    spec = "minigrid:MiniGrid-DoorKey-5x5-v0"

    def doorkey(method: str, folder: Path | None = None) -> RunResult:
        return run_one(
            preset(method),
            1,
            trials=20,
            world=spec,
            world_options=OBJECTS,
            from_memory=source,
            folder=folder,
            checkpoint_every=10 if folder else 0,
        )

    whole = doorkey("lifelong")
    assert whole.bank is not None
    model = whole.bank.model
    assert isinstance(model, HeldInputs)
    names = make_world(spec, trials=1, options=OBJECTS).perception_names
    held = {names[d] for d in np.flatnonzero(model.held).tolist()}
    assert {"goal_dx", "goal_dy"} <= held and "carrying_key" not in held
    combined = doorkey("combined").bank
    assert combined is not None and not isinstance(combined.model, HeldInputs)
    folder = tmp_path / "doorkey"
    doorkey("lifelong", folder)
    for late in checkpoint_folders(folder)[1:]:
        shutil.rmtree(late)
    assert resume_run(folder).trials == whole.trials
