"""The per-class training count (``bench/training_events.py``): what it tallies while a
run lives, and what it reads from a class's FIFO at the end."""

from __future__ import annotations

import numpy as np

from emdb_kg.perception.bank import ClassifierBank
from tests.helpers import bench_module

training_events = bench_module("training_events")


def test_the_tally_counts_samples_marks_and_trainings_per_class_and_then_lets_go() -> None:
    """Two classes: class 0 gets a point and two antipoints at the point's state (the first
    sample has nothing to disagree with; the second and third disagree with a class that
    reads every state near 0.5 untrained), class 1 a point only. One training pass, in the
    second half, trains class 0 alone; after the block the bank's methods are its own again."""
    add, train = ClassifierBank.add_sample, ClassifierBank.train_pending
    bank = ClassifierBank(seed=0)
    k0, k1 = bank.add_class(), bank.add_class()
    state = np.full(10, 0.25, np.float32)
    with training_events._Tally() as tally:
        bank.add_sample(k0, state, True)
        bank.add_sample(k0, state, False)
        bank.add_sample(k0, state, False, skip_contradicted=True)
        bank.add_sample(k1, state, True)
        tally.mark_half()
        trained = bank.train_pending()
    assert trained == [k0]
    assert tally.samples == {(k0, True): 1, (k0, False): 2, (k1, True): 1}
    assert +tally.marked == {(k0, False): 1}  # the third was held with the other label
    assert tally.events == {k0: 1} and tally.late == {k0: 1}
    assert ClassifierBank.add_sample is add and ClassifierBank.train_pending is train


def test_the_fifo_summary_counts_distinct_states_and_shared_antipoints() -> None:
    """Three points in two states, two antipoints: one at a point's state, one elsewhere."""
    bank = ClassifierBank(seed=0)
    k = bank.add_class()
    a, b, c = (np.full(10, v, np.float32) for v in (0.1, 0.2, 0.3))
    for x, label in ((a, True), (a, True), (b, True), (a, False), (c, False)):
        bank.add_sample(k, x, label)
    fields = training_events._fifo(bank, k).split()
    assert fields[:7] == ["3", "(", "2)", "2", "(", "2)", "1"]
    assert 0.0 <= float(fields[7]) <= 1.0
