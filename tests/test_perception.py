"""The perceptual classes: the batched bank against single networks and the reference's rules.

The tests of the bank's rules and state run with every registered model; those
of the stacked torch MLP's arithmetic with it alone.
"""

from __future__ import annotations

import io
from collections import deque

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from emdb_kg.errors import ConfigError
from emdb_kg.perception import ClassifierBank, PerceptionConfig, epoch_orders, model_names
from emdb_kg.perception.bank import PNODE_RULES
from tests.strategies import Box, boxes, sample_inside, sample_outside, train_on_boxes

SEEDS = st.integers(0, 2**31 - 1)
MODELS = pytest.mark.parametrize(
    "model",
    [
        name if name == PerceptionConfig().model else pytest.param(name, marks=pytest.mark.slow)
        for name in model_names()
    ],
)  # the default model in make test, the others (sklearn-mlp) in make test-slow


def _sequential(bank: ClassifierBank, k: int, *, sigmoid: bool = True) -> torch.nn.Sequential:
    """Class k rebuilt as an ordinary torch MLP with the bank's weights."""
    return bank.class_module(k, sigmoid=sigmoid)


def _random_samples(bank: ClassifierBank, k: int, rng: np.random.Generator, n: int) -> None:
    """Feed class k ``n`` random labelled states (label: first value > 0.5)."""
    for x in rng.random((n, bank.config.input_dim), dtype=np.float32):
        bank.add_sample(k, x, bool(x[0] > 0.5))


def _trained_bank(
    seed: int, n_classes: int = 3, rounds: int = 2, model: str = "torch-mlp"
) -> ClassifierBank:
    """A small bank whose classes went through a few real training events."""
    bank = ClassifierBank(PerceptionConfig(model=model), seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(n_classes):
        bank.add_class()
    for _ in range(rounds):
        for k in range(n_classes):
            _random_samples(bank, k, rng, 30)
        bank.train_pending()
    return bank


# ---------------------------------------------------------------- the network


@MODELS
@settings(max_examples=8, deadline=None)
@given(
    seed=SEEDS,
    n_classes=st.integers(1, 12),
    masks=st.lists(st.integers(0, 2**12 - 1), min_size=1, max_size=4),
)
def test_activations_of_the_needed_classes_are_those_of_all(
    model: str, seed: int, n_classes: int, masks: list[int]
) -> None:
    """``activations(x, needed)`` gives the full forward's bits on the needed classes and 0
    elsewhere: at a new state, at a remembered one, after training and after a new class
    (the logit cache then evaluates only what is missing or stale)."""
    bank = _trained_bank(seed, n_classes=n_classes, rounds=1, model=model)
    rng = np.random.default_rng(seed)
    x = rng.random(bank.config.input_dim, dtype=np.float32)

    def check() -> None:
        k = len(bank)
        full = ClassifierBank(bank.config, seed=seed)
        full.load_state_dict(bank.state_dict())  # no cache: a fresh full forward
        expected = full.activations(x)
        for bits in masks:
            needed = np.array([(bits >> j) & 1 == 1 for j in range(k)], dtype=bool)
            got = bank.activations(x, needed)
            assert got.shape == (k,)
            assert np.array_equal(got[needed], expected[needed])
            assert not got[~needed].any()
        assert np.array_equal(bank.activations(x), expected)

    check()
    _random_samples(bank, 0, rng, 30)
    bank.train_pending()
    check()
    _random_samples(bank, bank.add_class(), rng, 20)
    check()


@MODELS
@settings(max_examples=5)
@given(seed=SEEDS, batch=st.integers(1, 40))
def test_bank_outputs_equal_each_class_alone(model: str, seed: int, batch: int) -> None:
    """Every class's output from the batched bank equals its own nn.Sequential to 1e-5."""
    bank = _trained_bank(seed, model=model)
    x = torch.rand((batch, 10), generator=torch.Generator().manual_seed(seed))
    raw = bank.raw_predict(x.numpy())
    acts = bank.activations(x.numpy())
    assert raw.shape == acts.shape == (len(bank), batch)
    for k in range(len(bank)):
        with torch.no_grad():
            alone = _sequential(bank, k)(x)[:, 0].numpy()
        np.testing.assert_allclose(raw[k], alone, atol=1e-5)
        expected = np.where(alone < bank.config.activation_floor, 0.0, alone)
        np.testing.assert_allclose(acts[k], expected, atol=1e-5)
        for j in range(min(batch, 3)):
            assert bank.activation(k, x[j].numpy()) == pytest.approx(expected[j], abs=1e-5)
            assert bank.activations(x[j].numpy())[k] == pytest.approx(expected[j], abs=1e-5)


@MODELS
@settings(max_examples=5)
@given(seed=SEEDS, n_classes=st.integers(1, 40))
def test_a_logit_does_not_depend_on_the_other_classes(
    model: str, seed: int, n_classes: int
) -> None:
    """A class's logits are bit for bit the same evaluated alone or with any other classes."""
    bank = ClassifierBank(PerceptionConfig(model=model), seed=seed)
    for _ in range(n_classes):
        bank.add_class()
    x = np.random.default_rng(seed).random((70, 10), dtype=np.float32)
    every = bank.raw_logits(x)
    for k in {0, n_classes // 2, n_classes - 1}:
        np.testing.assert_array_equal(bank.raw_logits(x, [k])[0], every[k])
        np.testing.assert_array_equal(bank.raw_logits(x[3], [k]), bank.raw_logits(x[3])[[k]])


@MODELS
def test_evaluating_first_does_not_change_what_is_learned(model: str) -> None:
    """Calling activations before add_sample (so its prediction comes cached) changes nothing."""
    config = PerceptionConfig(model=model)
    banks = [ClassifierBank(config, seed=8), ClassifierBank(config, seed=8)]
    rng = np.random.default_rng(8)
    for bank in banks:
        for _ in range(5):
            bank.add_class()
    for _ in range(6):
        for x in rng.random((15, 10), dtype=np.float32):
            k, label = int(x[9] * 5), bool(x[0] > 0.5)
            banks[0].activations(x)
            assert banks[0].add_sample(k, x, label) == banks[1].add_sample(k, x, label)
        for bank in banks:
            bank.train_pending()
    _assert_same_state(banks[0].state_dict(), banks[1].state_dict())


@MODELS
def test_a_repeated_state_gives_the_same_answer(model: str) -> None:
    """A state evaluated again (served from the last-states cache) gives what a fresh bank gives."""
    bank = _trained_bank(2, model=model)
    x = np.random.default_rng(2).random(10, dtype=np.float32)
    first = bank.activations(x)
    first[:] = -1.0  # the caller owns the returned array
    fresh = ClassifierBank(bank.config, seed=2)
    fresh.load_state_dict(bank.state_dict())  # same weights, empty cache
    np.testing.assert_array_equal(bank.activations(x), fresh.activations(x))
    for other in (bank, fresh):
        _random_samples(other, 0, np.random.default_rng(3), 40)
        other.train_pending()
    np.testing.assert_array_equal(bank.activations(x), fresh.activations(x))


@MODELS
def test_a_state_seen_again_after_learning_evaluates_only_what_changed(model: str) -> None:
    """The state again after one class trained and one was added: only those two go through
    the network, and the answer is a fresh bank's."""
    bank = _trained_bank(3, model=model)
    x = np.random.default_rng(4).random(10, dtype=np.float32)
    bank.activations(x)
    _random_samples(bank, 1, np.random.default_rng(5), 40)
    bank.train_pending()
    new = bank.add_class()
    bank.add_sample(new, x, True)
    asked: list[list[int]] = []
    logits = bank._model.logits

    def spy(states: np.ndarray, indices: np.ndarray | None = None) -> np.ndarray:
        asked.append(list(range(len(bank))) if indices is None else indices.tolist())
        return logits(states, indices)

    bank._model.logits = spy  # type: ignore[method-assign]
    again = bank.activations(x)
    assert asked == [[1, new]]
    fresh = ClassifierBank(bank.config, seed=3)
    fresh.load_state_dict(bank.state_dict())
    np.testing.assert_array_equal(again, fresh.activations(x))


def test_activations_of_many_states_are_the_rules_on_raw_predict() -> None:
    """Activations of a batch beyond one chunk are raw_predict under the rules, bit for bit."""
    bank = _trained_bank(3)
    k = bank.add_class()
    bank.add_sample(k, np.zeros(10, dtype=np.float32), True)  # points only: 1.0 everywhere
    x = np.random.default_rng(3).random((129, 10), dtype=np.float32)  # a last chunk of one
    expected = bank.raw_predict(x)
    expected[expected < bank.config.activation_floor] = 0.0
    expected[k] = bank.config.only_points_activation
    np.testing.assert_array_equal(bank.activations(x), expected)


def test_activation_shapes_and_empty_bank() -> None:
    """One state gives (K,), a batch gives (K, B), float32; an empty bank gives empty arrays."""
    bank = ClassifierBank()
    assert bank.activations(np.zeros(10)).shape == (0,)
    assert bank.activations(np.zeros((4, 10))).shape == (0, 4)
    for _ in range(3):
        bank.add_class()
    one, many = bank.activations(np.zeros(10)), bank.activations(np.zeros((4, 10)))
    assert one.shape == (3,) and many.shape == (3, 4)
    assert one.dtype == many.dtype == np.float32
    with pytest.raises(ValueError):
        bank.activations(np.zeros(9))


@MODELS
def test_growing_keeps_existing_classes(model: str) -> None:
    """Adding classes past the capacity (which doubles) leaves the earlier classes unchanged."""
    bank = _trained_bank(7, n_classes=3, model=model)
    x = np.random.default_rng(0).random((5, 10), dtype=np.float32)
    before = bank.raw_logits(x)  # logits: the sigmoid's last bit depends on K
    params = [bank.class_parameters(k) for k in range(3)]
    for _ in range(40):
        bank.add_class()
    assert len(bank) == 43
    np.testing.assert_array_equal(bank.raw_logits(x)[:3], before)
    for k in range(3):
        for a, b in zip(params[k], bank.class_parameters(k), strict=True):
            assert torch.equal(a, b)


@MODELS
def test_equal_seeds_make_equal_classes(model: str) -> None:
    """A class added with an explicit seed has the same weights in any bank and position."""
    config = PerceptionConfig(model=model)
    a, b = ClassifierBank(config, seed=1), ClassifierBank(config, seed=2)
    a.add_class()
    ka = a.add_class(seed=99)
    kb = b.add_class(seed=99)
    for pa, pb in zip(a.class_parameters(ka), b.class_parameters(kb), strict=True):
        assert torch.equal(pa, pb)
    assert not torch.equal(a.class_parameters(0)[0], a.class_parameters(ka)[0])


# ---------------------------------------------------------------- training


def test_training_matches_autograd_and_torch_adam() -> None:
    """One training event equals epochs of weighted BCE + torch.optim.Adam on the same batches."""
    config = PerceptionConfig()
    bank = ClassifierBank(config, seed=3)
    k = bank.add_class()
    rng = np.random.default_rng(3)
    xs = rng.random((120, 10), dtype=np.float32)  # 120 = 50 + 50 + a short batch of 20
    labels = xs[:, 0] + xs[:, 1] > 1.0
    for x, y in zip(xs, labels, strict=True):
        bank.add_sample(k, x, bool(y))
    assert bank.pending == [k]
    state = bank.state_dict()
    model = _sequential(bank, k, sigmoid=False)
    generator = torch.Generator()
    generator.set_state(state["model"]["class_generators"][k])
    n = int(state["buffer_n"][k])
    x_all, y_all = state["buffer_x"][k, :n], state["buffer_y"][k, :n]
    n1 = float(y_all.sum())
    w1, w0 = n / (2 * n1), n / (2 * (n - n1))
    optimizer = torch.optim.Adam(
        model.parameters(), lr=config.learning_rate, betas=config.adam_betas, eps=config.adam_eps
    )
    for order in epoch_orders(generator, config.epochs, n):
        for start in range(0, n, config.batch_size):
            batch = order[start : start + config.batch_size]
            y = y_all[batch]
            weight = torch.where(y > 0.5, w1, w0)
            logits = model(x_all[batch])[:, 0]
            losses = torch.nn.functional.binary_cross_entropy_with_logits(
                logits, y, reduction="none"
            )
            loss = (weight * losses).sum() / len(batch)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    assert bank.train_pending() == [k]
    ours = bank.class_parameters(k)
    theirs = [p.detach() for p in model.parameters()]
    # 150 steps apart, only float rounding separates the two (measured: ~1e-7)
    for i in range(0, len(ours), 2):
        torch.testing.assert_close(ours[i], theirs[i].T, atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(ours[i + 1], theirs[i + 1], atol=1e-6, rtol=1e-5)


@settings(max_examples=5)
@given(seeds=st.lists(SEEDS, min_size=2, max_size=4, unique=True), data_seed=SEEDS)
def test_batched_training_equals_training_alone(seeds: list[int], data_seed: int) -> None:
    """Classes trained together in one batched step end exactly as each trained alone."""
    together = ClassifierBank()
    alone = [ClassifierBank() for _ in seeds]
    for bank, seed in zip(alone, seeds, strict=True):
        bank.add_class(seed=seed)
    for seed in seeds:
        together.add_class(seed=seed)
    for round_ in range(2):
        for j in range(len(seeds)):
            # different sample counts, so the classes take different numbers of steps
            rng = np.random.default_rng([data_seed, j, round_])
            xs = rng.random((20 + 25 * j, 10), dtype=np.float32)
            for x in xs:
                together.add_sample(j, x, bool(x[j] > 0.5))
                alone[j].add_sample(0, x, bool(x[j] > 0.5))
        together.train_pending()
        for bank in alone:
            bank.train_pending()
    x = np.random.default_rng(data_seed).random((16, 10), dtype=np.float32)
    out = together.raw_logits(x)  # logits: the sigmoid's last bit depends on the batch
    for j, bank in enumerate(alone):
        for a, b in zip(together.class_parameters(j), bank.class_parameters(0), strict=True):
            assert torch.equal(a, b)
        np.testing.assert_array_equal(out[j], bank.raw_logits(x)[0])
        np.testing.assert_allclose(together.confidence_of(j), bank.confidence_of(0))


def test_classifier_learns_a_box_about_as_well_as_sklearn() -> None:
    """Trained online through the bank, a class separates a box about as well as sklearn's MLP."""
    import warnings

    from sklearn.metrics import balanced_accuracy_score, roc_auc_score
    from sklearn.neural_network import MLPClassifier

    box = Box(lo=(0.2, 0.0, 0.0, 0.3) + (0.0,) * 6, hi=(0.75, 1.0, 1.0, 0.9) + (1.0,) * 6)
    bank = ClassifierBank(seed=5)
    k = bank.add_class()
    train_on_boxes(bank, [k], [box], [5])
    rng = np.random.default_rng(123)
    held_out = np.concatenate([sample_inside(box, 500, rng), sample_outside(box, 500, rng)])
    truth = np.arange(1000) < 500
    ours = bank.activations(held_out)[k]
    # an independent implementation, trained offline on the same final FIFO
    xs, ys = bank.samples(k)
    mlp = MLPClassifier(
        (128, 64, 32), learning_rate_init=1e-3, batch_size=50, max_iter=50, random_state=5
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning at 50 epochs, as intended
        mlp.fit(xs, ys)
    theirs = mlp.predict_proba(held_out)[:, 1]
    assert roc_auc_score(truth, ours) > 0.95
    assert balanced_accuracy_score(truth, ours >= 0.5) > (
        balanced_accuracy_score(truth, theirs >= 0.5) - 0.05
    )


# ---------------------------------------------------------------- the reference's rules


@MODELS
def test_activation_rules(model: str) -> None:
    """No points: 0; points but no antipoints: only_points_activation; both: the network."""
    config = PerceptionConfig(only_points_activation=0.7, model=model)
    bank = ClassifierBank(config, seed=0)
    k = bank.add_class()
    x = np.full(10, 0.5, dtype=np.float32)
    assert bank.activation(k, x) == 0.0 and bank.activations(x)[k] == 0.0
    bank.add_sample(k, x, True)
    assert bank.activation(k, x) == pytest.approx(0.7)
    assert bank.activations(np.stack([x, 1 - x]))[k].tolist() == pytest.approx([0.7, 0.7])
    bank.add_sample(k, 1 - x, False)
    raw = float(bank.raw_predict(x)[k])
    assert bank.activation(k, x) == pytest.approx(raw if raw >= 0.01 else 0.0)


def test_reference_only_points_activation_is_one() -> None:
    """By default (the reference) a class with only points activates 1.0 everywhere."""
    bank = ClassifierBank()
    k = bank.add_class()
    bank.add_sample(k, np.zeros(10), True)
    assert bank.activations(np.random.default_rng(0).random((5, 10)))[k].tolist() == [1.0] * 5


@MODELS
def test_training_starts_only_with_both_kinds_and_on_disagreement(model: str) -> None:
    """A class is marked only once it has both kinds of sample, and only when one disagrees."""
    bank = ClassifierBank(PerceptionConfig(model=model), seed=1)
    k = bank.add_class()
    rng = np.random.default_rng(1)
    for x in rng.random((5, 10), dtype=np.float32):
        assert bank.add_sample(k, x, True) is False  # points only: nothing to learn yet
    assert bank.pending == []
    x = rng.random(10, dtype=np.float32)
    p = float(bank.raw_predict(x)[k])
    assert bank.add_sample(k, x, False) is (p > 0.2)
    _random_samples(bank, k, rng, 100)
    for _ in range(8):
        bank.train_pending()
        for x in rng.random((20, 10), dtype=np.float32):
            bank.add_sample(k, x, bool(x[0] > 0.5))
    bank.train_pending()
    # after training, a sample is marked exactly when the network gets it wrong
    for x in rng.random((50, 10), dtype=np.float32):
        label = bool(x[0] > 0.5)
        p = float(bank.raw_predict(x)[k])
        if not label and p < 0.01:
            continue  # rejected outright: not even stored
        expected = p < 0.8 if label else p > 0.2
        assert bank.add_sample(k, x, label) is expected
        bank._pending.clear()


def test_rejected_antipoints_are_not_stored_but_count_in_history() -> None:
    """An antipoint the class rejects outright (activation 0) takes no FIFO place (reference)."""
    for store in (False, True):
        bank = ClassifierBank(PerceptionConfig(store_rejected_antipoints=store, history=4))
        k = bank.add_class()
        bank.add_sample(k, np.zeros(10), False)  # no points yet: activation 0
        assert bank.n_antipoints(k) == int(store)
        assert len(bank._histories[k]) == 1


@settings(max_examples=40)
@given(
    labels=st.lists(st.booleans(), max_size=60),
    history=st.integers(1, 12),
)
def test_confidence_is_informative_points_over_window(labels: list[bool], history: int) -> None:
    """Confidence = points arriving after a stored antipoint among the last `history`, / history."""
    bank = ClassifierBank(PerceptionConfig(history=5))
    k = bank.add_class(history=history)
    window: deque[bool] = deque(maxlen=history)
    seen_point = seen_antipoint = False
    rng = np.random.default_rng(0)
    for label in labels:
        # untrained, the network never rejects outright, so an antipoint is
        # stored exactly when the class already has a point
        window.append(label and seen_antipoint)
        if label:
            seen_point = True
        elif seen_point:
            seen_antipoint = True
        bank.add_sample(k, rng.random(10, dtype=np.float32), label)
        assert bank.confidence_of(k) == pytest.approx(sum(window) / history)
    assert bank.confidence()[k] == pytest.approx(sum(window) / history)
    assert bank.history_size(k) == history


def test_add_sample_history_override() -> None:
    """history=True/False appends that outcome to the confidence window, history=None nothing."""
    bank = ClassifierBank()
    k = bank.add_class(history=4)
    bank.add_sample(k, np.zeros(10), True, history=None)
    assert bank.confidence_of(k) == 0.0 and bank.n_points(k) == 1
    bank.add_sample(k, np.ones(10), True, history=True)
    bank.add_sample(k, np.ones(10), False, history=True)
    assert bank.confidence_of(k) == pytest.approx(2 / 4)
    bank.add_sample(k, np.ones(10), True, history=False)
    assert bank.confidence_of(k) == pytest.approx(2 / 4)
    bank.add_sample(k, np.ones(10), True)  # the P-Node rule: a point after an antipoint
    assert bank.confidence_of(k) == pytest.approx(3 / 4)


@settings(max_examples=25)
@given(labels=st.lists(st.booleans(), min_size=1, max_size=40), size=st.integers(1, 9))
def test_fifo_keeps_the_last_samples_in_order(labels: list[bool], size: int) -> None:
    """The FIFO holds the last buffer_size stored samples, oldest first, and counts them right."""
    config = PerceptionConfig(buffer_size=size, store_rejected_antipoints=True)
    bank = ClassifierBank(config)
    k = bank.add_class()
    xs = np.arange(len(labels), dtype=np.float32)[:, None] * np.ones((1, 10), dtype=np.float32)
    for x, label in zip(xs, labels, strict=True):
        bank.add_sample(k, x, label)
    kept_x, kept_y = xs[-size:], np.asarray(labels[-size:])
    got_x, got_y = bank.samples(k)
    np.testing.assert_array_equal(got_x, kept_x)
    np.testing.assert_array_equal(got_y, kept_y)
    np.testing.assert_array_equal(bank.positives(k), kept_x[kept_y])
    assert bank.n_points(k) == int(kept_y.sum())
    assert bank.n_antipoints(k) == int((~kept_y).sum())
    points, owner, support = bank.stacked_positives()  # in ring order: compare as a set
    np.testing.assert_array_equal(np.sort(points, axis=0), kept_x[kept_y])
    assert owner.tolist() == [0] * int(kept_y.sum()) and support.tolist() == [int(kept_y.sum())]


@MODELS
def test_only_marked_classes_train(model: str) -> None:
    """train_pending changes the weights of the marked classes only, and clears their marks."""
    bank = _trained_bank(12, n_classes=4, model=model)
    rng = np.random.default_rng(12)
    marked: set[int] = set()
    while not marked or len(marked) == len(bank):
        bank._pending.clear()
        marked = set()
        for k in range(len(bank)):
            x = rng.random(10, dtype=np.float32)
            if bank.add_sample(k, x, bool(x[0] > 0.5)):
                marked.add(k)
    assert bank.pending == sorted(marked)
    before = [bank.class_parameters(k) for k in range(len(bank))]
    assert bank.train_pending() == sorted(marked) and bank.pending == []
    for k in range(len(bank)):
        same = all(
            torch.equal(a, b) for a, b in zip(before[k], bank.class_parameters(k), strict=True)
        )
        assert same is (k not in marked), k


# ---------------------------------------------------------------- the scikit-learn model


def test_sklearn_model_trains_from_the_weights_it_predicted_with() -> None:
    """An untrained sklearn class predicts with the weights its first partial_fit starts from."""
    # a learning rate too small to move a float32 weight: training leaves the start in place
    bank = ClassifierBank(PerceptionConfig(model="sklearn-mlp", learning_rate=1e-30), seed=3)
    k = bank.add_class()
    start = bank.class_parameters(k)
    assert any(bool(p.abs().sum()) for p in start[1::2])  # scikit-learn draws biases too
    _random_samples(bank, k, np.random.default_rng(3), 60)
    assert bank.train_pending() == [k]
    for a, b in zip(start, bank.class_parameters(k), strict=True):
        assert torch.equal(a, b)


def test_sklearn_model_learns_a_box() -> None:
    """Trained online through the bank, an sklearn class separates a box about as well."""
    from sklearn.metrics import roc_auc_score

    box = Box(lo=(0.2, 0.0, 0.0, 0.3) + (0.0,) * 6, hi=(0.75, 1.0, 1.0, 0.9) + (1.0,) * 6)
    bank = ClassifierBank(PerceptionConfig(model="sklearn-mlp"), seed=5)
    k = bank.add_class()
    train_on_boxes(bank, [k], [box], [5])
    rng = np.random.default_rng(123)
    held_out = np.concatenate([sample_inside(box, 500, rng), sample_outside(box, 500, rng)])
    assert roc_auc_score(np.arange(1000) < 500, bank.activations(held_out)[k]) > 0.95


@pytest.mark.slow
def test_a_short_run_with_the_sklearn_model_conforms() -> None:
    """A 30-trial combined run on the sklearn model completes and its memory passes SHACL."""
    import dataclasses

    from emdb_kg.config import preset
    from emdb_kg.runs.experiments import run_one

    base = preset("combined")
    config = base.replace(perception=dataclasses.replace(base.perception, model="sklearn-mlp"))
    result = run_one(config, 0, trials=30)
    assert len(result.trials) == 30
    report = result.memory.validate()
    assert report.conforms, report.text


# ---------------------------------------------------------------- determinism and state


def _drive(bank: ClassifierBank, seed: int, rounds: int = 2) -> None:
    """Add a class, samples and training rounds deterministically."""
    rng = np.random.default_rng(seed)
    bank.add_class(history=7)
    for _ in range(rounds):
        for k in range(len(bank)):
            _random_samples(bank, k, rng, 25)
        bank.train_pending()


def _assert_same_state(a: object, b: object, key: str = "state") -> None:
    """Two state_dicts (or parts of them) hold equal values, tensors compared bit for bit."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), key
        for name in a:
            _assert_same_state(a[name], b[name], f"{key}.{name}")
    elif isinstance(a, list | tuple) and any(isinstance(v, list | tuple | torch.Tensor) for v in a):
        assert isinstance(b, list | tuple) and len(a) == len(b), key
        for i, (va, vb) in enumerate(zip(a, b, strict=True)):
            _assert_same_state(va, vb, f"{key}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and torch.equal(a, b), key
    else:
        assert a == b, key


@MODELS
def test_same_seed_same_bank(model: str) -> None:
    """Two banks with one seed and the same calls end identical; another seed differs."""
    config = PerceptionConfig(model=model)
    a, b, c = (ClassifierBank(config, seed=seed) for seed in (11, 11, 12))
    for bank in (a, b, c):
        for _ in range(2):
            bank.add_class()
        _drive(bank, 0)
    _assert_same_state(a.state_dict(), b.state_dict())
    assert not torch.equal(
        a.state_dict()["model"]["layers"][0], c.state_dict()["model"]["layers"][0]
    )


@MODELS
def test_state_dict_round_trip_behaves_identically(model: str) -> None:
    """A bank loaded from its saved state_dict (torch.save, weights_only) continues identically."""
    bank = ClassifierBank(PerceptionConfig(model=model), seed=4)
    for _ in range(3):
        bank.add_class()
    _drive(bank, 1)
    bank.add_sample(0, np.full(10, 0.9, dtype=np.float32), False)  # leave a mark pending
    buffer = io.BytesIO()
    torch.save(bank.state_dict(), buffer)
    buffer.seek(0)
    copy = ClassifierBank(bank.config, seed=999)
    copy.load_state_dict(torch.load(buffer, weights_only=True))
    _assert_same_state(bank.state_dict(), copy.state_dict())
    x = np.random.default_rng(2).random((6, 10), dtype=np.float32)
    np.testing.assert_array_equal(bank.activations(x), copy.activations(x))
    for other in (bank, copy):
        _drive(other, 2)  # adds a class from the generator, trains everyone
    _assert_same_state(bank.state_dict(), copy.state_dict())
    np.testing.assert_array_equal(bank.activations(x[0]), copy.activations(x[0]))


def test_a_version_1_state_loads_and_continues_identically() -> None:
    """A state in the layout before the model had its own entry (version 1) resumes exactly."""
    bank = ClassifierBank(seed=4)
    for _ in range(3):
        bank.add_class()
    _drive(bank, 1)
    state = bank.state_dict()
    old = {key: value for key, value in state.items() if key != "model"}
    old.update({key: state["model"][key] for key in state["model"] if key != "n_classes"})
    old["version"] = 1
    old["config"] = {key: v for key, v in state["config"].items() if key != "model"}
    copy = ClassifierBank()
    copy.load_state_dict(old)
    _assert_same_state(bank.state_dict(), copy.state_dict())
    for other in (bank, copy):
        _drive(other, 2)
    _assert_same_state(bank.state_dict(), copy.state_dict())


def test_load_refuses_another_config() -> None:
    """Loading a state saved under another PerceptionConfig raises ConfigError."""
    state = ClassifierBank(PerceptionConfig(epochs=3)).state_dict()
    with pytest.raises(ConfigError):
        ClassifierBank().load_state_dict(state)


# ---------------------------------------------------------------- API


@pytest.mark.parametrize(
    "kwargs",
    [
        {"epochs": 0},
        {"hidden": ()},
        {"learning_rate": 0.0},
        {"point_threshold": 1.5},
        {"buffer_size": -1},
        {"activation_floor": 1.0},
        {"model": "no-such-model"},
    ],
)
def test_bad_config_raises_config_error(kwargs: dict[str, object]) -> None:
    """A PerceptionConfig value that cannot work raises ConfigError."""
    with pytest.raises(ConfigError):
        PerceptionConfig(**kwargs)  # type: ignore[arg-type]


def test_bad_class_index_raises() -> None:
    """Asking for a class the bank does not have raises IndexError."""
    bank = ClassifierBank()
    bank.add_class()
    with pytest.raises(IndexError):
        bank.add_sample(1, np.zeros(10), True)
    with pytest.raises(IndexError):
        bank.raw_predict(np.zeros(10), [3])


@settings(max_examples=3)
@given(box=boxes())
def test_box_strategy_samples_respect_the_margin(box: Box) -> None:
    """The test data is what it claims: points inside the box, antipoints MARGIN outside it."""
    rng = np.random.default_rng(0)
    assert box.contains(sample_inside(box, 200, rng)).all()
    assert not box.contains(sample_outside(box, 200, rng), margin=0.0799).any()


def test_confidence_is_read_only_and_follows_every_history() -> None:
    """confidence() is served again until a history changes, and always equals the windows."""
    bank = ClassifierBank(PerceptionConfig(history=4))
    rng = np.random.default_rng(0)
    for _ in range(3):
        bank.add_class()
    first = bank.confidence()
    assert bank.confidence() is first and not first.flags.writeable
    for x in rng.random((12, 10), dtype=np.float32):
        k = int(x[9] * 3)
        bank.add_sample(k, x, bool(x[0] > 0.5))
        window = [bank._hist_sum[j] / bank._hist_size[j] for j in range(len(bank))]
        np.testing.assert_array_equal(bank.confidence(), window)
    bank.add_class(history=2)
    assert bank.confidence().shape == (4,)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 400), st.integers(1, 2000), st.integers(0, 2**31))
def test_epoch_orders_are_torchs_argsort(n: int, levels: int, seed: int) -> None:
    """The epoch orders are exactly ``argsort`` of the class's uniform keys, tied keys included
    (few levels make ties in most rows; torch's unstable order for them is kept)."""
    from emdb_kg.perception.mlp import _argsort_rows

    generator = torch.Generator().manual_seed(seed)
    keys = torch.randint(0, levels, (50, n), generator=generator).float() / levels
    assert torch.equal(torch.from_numpy(_argsort_rows(keys)), keys.argsort(dim=1))
    generator.manual_seed(seed)
    drawn = epoch_orders(generator, 50, n)
    generator.manual_seed(seed)
    assert torch.equal(drawn, torch.rand((50, n), generator=generator).argsort(dim=1))


@settings(max_examples=30, deadline=None)
@given(
    labels=st.lists(st.booleans(), min_size=1, max_size=50),
    seed=st.integers(0, 2**16),
)
def test_predicted_rule_counts_only_the_antipoints_read_inside(
    labels: list[bool], seed: int
) -> None:
    """``history="predicted"`` is the P-Node rule except that an antipoint the class predicted at
    or under ``antipoint_threshold`` appends nothing; what is stored and trained is the same as
    with ``"pnode"``, which appends every sample."""
    config = PerceptionConfig(history=8)
    banks = {rule: ClassifierBank(config, seed=seed) for rule in PNODE_RULES}
    for bank in banks.values():
        bank.add_class()
    windows: dict[str, deque[bool]] = {rule: deque(maxlen=8) for rule in PNODE_RULES}
    rng = np.random.default_rng(seed)
    for i, label in enumerate(labels):
        x = rng.random(10, dtype=np.float32)
        x[0] = 0.5 + 0.4 * (1 if label else -1) * x[0]  # points and antipoints apart on x[0]
        ref = banks["pnode"]
        both = (ref._has_points[0] or label) and (ref._has_antipoints[0] or not label)
        p = float(ref.raw_predict(x)[0])
        hit = label and bool(ref._has_antipoints[0])
        windows["pnode"].append(hit)
        if label or not both or p > config.antipoint_threshold:
            windows["predicted"].append(hit)
        for rule, bank in banks.items():
            bank.add_sample(0, x, label, history=rule)
            if i % 5 == 4:
                bank.train_pending()
            assert bank.confidence_of(0) == pytest.approx(sum(windows[rule]) / 8)
    assert banks["pnode"].n_points(0) == banks["predicted"].n_points(0)
    assert banks["pnode"].n_antipoints(0) == banks["predicted"].n_antipoints(0)
    np.testing.assert_array_equal(
        banks["pnode"].raw_predict(np.full(10, 0.3, np.float32)),
        banks["predicted"].raw_predict(np.full(10, 0.3, np.float32)),
    )


def test_predicted_rule_skips_a_well_read_antipoint_and_unknown_rules_raise() -> None:
    """A class trained to read a state as outside: an antipoint there lowers its confidence
    under the reference's rule and leaves it under ``"predicted"``; a misspelt rule raises."""
    confidences = {}
    for rule in PNODE_RULES:
        bank = ClassifierBank(PerceptionConfig(history=4), seed=0)
        k = bank.add_class()
        inside, outside = np.ones(10, np.float32), np.zeros(10, np.float32)
        for _ in range(6):
            bank.add_sample(k, inside, True, history=rule)
            bank.add_sample(k, outside, False, history=rule)
            bank.train_pending()
        for _ in range(4):
            bank.add_sample(k, inside, True, history=rule)
        assert float(bank.raw_predict(outside)[k]) < 0.2
        bank.add_sample(k, outside, False, history=rule)
        confidences[rule] = bank.confidence_of(k)
    assert confidences == {"pnode": pytest.approx(3 / 4), "predicted": pytest.approx(1.0)}
    bank = ClassifierBank()
    with pytest.raises(ValueError, match="history"):
        bank.add_sample(bank.add_class(), np.zeros(10), True, history="pnodes")


@settings(max_examples=40, deadline=None)
@given(
    samples=st.lists(st.tuples(st.integers(0, 3), st.booleans()), min_size=1, max_size=60),
    seed=st.integers(0, 2**16),
)
def test_skip_contradicted_marks_all_but_the_states_held_with_the_other_label(
    samples: list[tuple[int, bool]], seed: int
) -> None:
    """With ``skip_contradicted``, a sample marks its class exactly when the reference's rule
    would and its FIFO does not hold the same state with the other label; everything else
    (FIFO, confidence) is the same. Four states, so contradictions are common; no training,
    so the two banks' predictions stay equal."""
    states = np.random.default_rng(seed).random((4, 10), dtype=np.float32)
    banks = [ClassifierBank(PerceptionConfig(buffer_size=16), seed=seed) for _ in range(2)]
    for bank in banks:
        bank.add_class()
    reference, skipping = banks
    for index, label in samples:
        marked = reference.add_sample(0, states[index], label)
        skipped = skipping.add_sample(0, states[index], label, skip_contradicted=True)
        held, labels = skipping.samples(0)
        other = np.any(np.all(held == states[index], axis=1) & (labels != label))
        assert skipped == (marked and not other)
        np.testing.assert_array_equal(held, reference.samples(0)[0])
        assert skipping.confidence_of(0) == reference.confidence_of(0)


def test_a_class_fitted_to_both_labels_of_a_state_keeps_disagreeing_there() -> None:
    """Why the skip: a class trained on one state with both labels reads it near 0.5, so
    the reference's rule marks it again on every later sample of that state, with or without
    training; with the skip those samples mark nothing, and a new state still does."""
    bank = ClassifierBank(seed=0)
    k = bank.add_class()
    state = np.full(10, 0.5, np.float32)
    beside = state + np.float32(1e-3)  # a state of its own, read as the first is
    for _ in range(20):
        bank.add_sample(k, state, True)
        bank.add_sample(k, state, False)
        bank.train_pending()
    assert 0.2 < float(bank.raw_predict(state)[k]) < 0.8
    assert bank.add_sample(k, state, False) and bank.add_sample(k, state, True)
    bank.train_pending()
    assert not bank.add_sample(k, state, False, skip_contradicted=True)
    assert not bank.add_sample(k, state, True, skip_contradicted=True)
    assert bank.pending == []
    assert float(bank.raw_predict(beside)[k]) > 0.2
    assert bank.add_sample(k, beside, False, skip_contradicted=True)
