"""A second model of the perceptual classes: one scikit-learn ``MLPClassifier`` per class.

``PerceptionConfig(model="sklearn-mlp")`` gives the bank the same network as the
default (ReLU hidden layers of ``hidden`` units, a logistic output) trained by
an independent implementation, to see which results of a run belong to the
e-MDB rules and which to one training code. Each class is an ``MLPClassifier``
with Adam, ``batch_size`` and the config's learning rate, betas and epsilon; a
training event is ``epochs`` calls of ``partial_fit`` over the FIFO (one epoch
each, shuffled). Every random draw comes from the class's seed: its own
``numpy.random.RandomState`` (an MT19937 seeded from it) draws the initial
weights and every epoch's shuffle. Logits are computed from the classifiers'
``coefs_`` and ``intercepts_``, stacked, in one batched forward for all classes.
scikit-learn (1.7 or later, whose ``partial_fit`` takes ``sample_weight``) is
imported when such a model is built; the ``dev`` extra has it.

Where it differs from the torch MLP, and why:

* **Class weights** enter as ``partial_fit``'s ``sample_weight`` (``N / (2 n_c)``
  per sample, as the torch MLP weighs them), but scikit-learn divides a batch's
  weighted loss by the batch's sum of weights, not by its size as Keras does;
  with class-balanced weights the two agree on average, not per batch.
* **Initial weights**: scikit-learn's Glorot-uniform draw, biases included (it
  draws them from the same range; Keras and the torch MLP start them at 0).
  The class predicts before its first training from exactly the weights that
  training then starts from: they are drawn from a copy of its generator in
  the order ``MLPClassifier`` draws them (``tests/test_perception.py`` checks).
* **Adam** is scikit-learn's: the step ``lr_t = lr sqrt(1 - b2^t) / (1 - b1^t)``
  with epsilon added to ``sqrt(v)``, as Keras does; torch adds epsilon to the
  bias-corrected ``sqrt(v_hat)``. No L2 penalty (``alpha = 0``), as the reference.
* **Loss**: the log-loss of probabilities clipped to float32's epsilon, as
  Keras; the torch MLP computes it from the logit.
* **Batches**: ``batch_size`` is clipped to the FIFO's length while it is
  shorter (scikit-learn would warn and clip); the last partial batch is kept.
* **Bits**: a class's logit does not depend on the other classes evaluated
  with it (one BLAS product per class), as the bank requires; a class does not
  train to the same bits as the torch MLP, nor as ``MLPClassifier.predict_proba``
  computes in its own code.

The state (weights, Adam moments and step count, and the generator) is kept as
tensors; a classifier is rebuilt on loading by one ``partial_fit`` on two dummy
samples (with a throwaway generator) that creates scikit-learn's fitted
attributes, whose values are then overwritten. That relies on the Adam state
living in ``MLPClassifier._optimizer`` (``ms``, ``vs``, ``t``), as it does from
scikit-learn 1.7 to 1.9.
"""

from __future__ import annotations

import inspect
import itertools
from collections.abc import Sequence
from copy import deepcopy
from typing import Any, cast

import numpy as np
import torch

from emdb_kg.errors import ConfigError
from emdb_kg.perception.config import PerceptionConfig

__all__ = ["SklearnMLP"]

_MIN_CAPACITY = 4
_CLASSES = np.array([0, 1])
_MT_WORDS = 624  # MT19937's state words
_NEEDS = "PerceptionConfig.model 'sklearn-mlp' needs scikit-learn >= 1.7 (pip install scikit-learn)"


def _generator(seed: int) -> np.random.RandomState:
    """The class's generator: a legacy RandomState (what scikit-learn takes) on MT19937(seed)."""
    return np.random.RandomState(np.random.MT19937(int(seed)))


def _mt_state(rng: np.random.RandomState) -> tuple[str, np.ndarray, int, int, float]:
    """``rng.get_state()``: the name, the 624 key words, the position and the cached gaussian."""
    return cast(tuple[str, np.ndarray, int, int, float], rng.get_state(legacy=True))


def _numpy(value: Any) -> np.ndarray:
    """A saved tensor (or array) as a numpy array, without a copy where it can."""
    return torch.as_tensor(value).numpy()


def _copy_of(rng: np.random.RandomState) -> np.random.RandomState:
    """A generator in the same state as ``rng``, drawing independently from it."""
    copy = np.random.RandomState(np.random.MT19937(0))
    copy.set_state(rng.get_state())
    return copy


class SklearnMLP:
    """The classes of a bank as scikit-learn ``MLPClassifier`` networks (module docstring).

    Args:
        config: the widths and the training constants.
    """

    def __init__(self, config: PerceptionConfig) -> None:
        try:
            from sklearn import config_context
            from sklearn.neural_network import MLPClassifier
        except ImportError as exc:  # pragma: no cover - the dev extra installs it
            raise ConfigError(_NEEDS) from exc
        if "sample_weight" not in inspect.signature(MLPClassifier.partial_fit).parameters:
            raise ConfigError(_NEEDS)  # pragma: no cover - scikit-learn before 1.7
        self._estimator_class = MLPClassifier
        self._config_context = config_context
        self.config = config
        self._shapes = list(itertools.pairwise(config.layer_dims))
        self._k = 0
        self._capacity = 0
        # every class's current weights, stacked: W (capacity, fan_in, fan_out),
        # b (capacity, 1, fan_out)
        self._weights: list[np.ndarray] = []
        self._biases: list[np.ndarray] = []
        self._estimators: list[Any] = []  # None until the class first trains
        self._rngs: list[np.random.RandomState] = []

    def __len__(self) -> int:
        """The number of classes K."""
        return self._k

    def _grow(self, capacity: int) -> None:
        """Reallocate the stacked weights to ``capacity`` rows, keeping the first K."""
        k = self._k

        def grown(old: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
            new = np.zeros((capacity, *shape), dtype=np.float32)
            if old is not None:
                new[:k] = old[:k]
            return new

        fresh = not self._weights
        self._weights = [
            grown(None if fresh else self._weights[i], shape)
            for i, shape in enumerate(self._shapes)
        ]
        self._biases = [
            grown(None if fresh else self._biases[i], (1, shape[1]))
            for i, shape in enumerate(self._shapes)
        ]
        self._capacity = capacity

    def add_class(self, seed: int) -> int:
        """Add a class whose generator starts from ``seed``; its weights are the ones its
        first ``partial_fit`` will start from."""
        if self._k == self._capacity:
            self._grow(max(_MIN_CAPACITY, 2 * self._capacity))
        k = self._k
        rng = _generator(seed)
        preview = _copy_of(rng)
        for i, (fan_in, fan_out) in enumerate(self._shapes):
            # MLPClassifier._init_coef for ReLU layers: uniform in +-sqrt(6 / (fan_in + fan_out))
            bound = np.sqrt(6.0 / (fan_in + fan_out))
            self._weights[i][k] = preview.uniform(-bound, bound, (fan_in, fan_out))
            self._biases[i][k, 0] = preview.uniform(-bound, bound, fan_out)
        self._estimators.append(None)
        self._rngs.append(rng)
        self._k += 1
        return k

    def copy_class(self, k: int) -> int:
        """Add a class that is class k as it is now: its weights, its classifier (with its Adam
        state) if it has trained, and its generator's state."""
        if self._k == self._capacity:
            self._grow(max(_MIN_CAPACITY, 2 * self._capacity))
        j = self._k
        for w, b in zip(self._weights, self._biases, strict=True):
            w[j], b[j] = w[k], b[k]
        rng = _copy_of(self._rngs[k])
        estimator = self._estimators[k]
        if estimator is not None:
            estimator = deepcopy(estimator)
            estimator.set_params(random_state=rng)
        self._estimators.append(estimator)
        self._rngs.append(rng)
        self._k += 1
        return j

    def _new_estimator(self, rng: np.random.RandomState) -> Any:
        cfg = self.config
        return self._estimator_class(
            hidden_layer_sizes=cfg.hidden,
            activation="relu",
            solver="adam",
            alpha=0.0,
            batch_size=cfg.batch_size,
            learning_rate_init=cfg.learning_rate,
            beta_1=cfg.adam_betas[0],
            beta_2=cfg.adam_betas[1],
            epsilon=cfg.adam_eps,
            shuffle=True,
            random_state=rng,
        )

    # ------------------------------------------------------------ evaluation

    def logits(self, states: np.ndarray, indices: np.ndarray | None = None) -> np.ndarray:
        """Logits from the stacked ``coefs_`` and ``intercepts_``: a product per class and layer."""
        pick: slice | np.ndarray = slice(0, self._k) if indices is None else indices
        weights = [w[pick] for w in self._weights]
        biases = [b[pick] for b in self._biases]
        n, b = weights[0].shape[0], states.shape[0]
        if n == 0 or b == 0:
            return np.zeros((n, b), dtype=np.float32)
        h = np.matmul(states.astype(np.float32, copy=False), weights[0])  # (n, B, fan_out)
        h += biases[0]
        for w, bias in zip(weights[1:], biases[1:], strict=True):
            np.maximum(h, 0.0, out=h)
            h = np.matmul(h, w)
            h += bias
        return np.ascontiguousarray(h[:, :, 0])

    # ------------------------------------------------------------ training

    def train(
        self, classes: Sequence[int], xs: np.ndarray, ys: np.ndarray, counts: np.ndarray
    ) -> None:
        """``epochs`` calls of ``partial_fit`` per class, each one shuffled epoch over its FIFO."""
        cfg = self.config
        for j, k in enumerate(classes):
            n = int(counts[j])
            if n == 0:
                continue
            x = np.ascontiguousarray(xs[j, :n], dtype=np.float32)
            y = (ys[j, :n] > 0.5).astype(np.int64)
            weight = None
            if cfg.class_balanced:
                n1 = int(y.sum())
                n0 = n - n1
                w1 = n / (2.0 * n1) if n1 else 1.0
                w0 = n / (2.0 * n0) if n0 else 1.0
                weight = np.where(y == 1, w1, w0)
            estimator = self._estimators[k]
            if estimator is None:
                estimator = self._estimators[k] = self._new_estimator(self._rngs[k])
            estimator.batch_size = min(cfg.batch_size, n)
            # the inputs are the bank's own finite float32 arrays: skip re-checking them each epoch
            with self._config_context(assume_finite=True, skip_parameter_validation=True):
                for _ in range(cfg.epochs):
                    estimator.partial_fit(x, y, sample_weight=weight, classes=_CLASSES)
            estimator.loss_curve_.clear()  # one entry per epoch: unbounded in a lifelong run
            self._copy_weights(k)

    def _copy_weights(self, k: int) -> None:
        """Class k's stacked weights from its classifier's ``coefs_`` and ``intercepts_``."""
        estimator = self._estimators[k]
        for i, (w, b) in enumerate(zip(estimator.coefs_, estimator.intercepts_, strict=True)):
            self._weights[i][k] = w
            self._biases[i][k, 0] = b

    # ------------------------------------------------------------ weights and state

    def class_parameters(self, k: int) -> list[torch.Tensor]:
        """Copies of class k's ``[W1, b1, ...]`` (``coefs_[i]``, ``intercepts_[i]``)."""
        out: list[torch.Tensor] = []
        for w, b in zip(self._weights, self._biases, strict=True):
            out += [torch.from_numpy(w[k].copy()), torch.from_numpy(b[k, 0].copy())]
        return out

    def state_dict(self) -> dict[str, Any]:
        """Weights, Adam moments and steps of every trained class, and every generator's state."""
        k = self._k
        layers: list[torch.Tensor] = []
        for w, b in zip(self._weights, self._biases, strict=True):
            layers += [torch.from_numpy(w[:k].copy()), torch.from_numpy(b[:k].copy())]
        trained = [j for j in range(k) if self._estimators[j] is not None]
        moments: dict[str, list[list[torch.Tensor]]] = {"adam_m": [], "adam_v": []}
        steps = []
        for j in trained:
            optimizer = self._estimators[j]._optimizer
            moments["adam_m"].append([torch.from_numpy(m.copy()) for m in optimizer.ms])
            moments["adam_v"].append([torch.from_numpy(v.copy()) for v in optimizer.vs])
            steps.append(int(optimizer.t))
        rng_states = [_mt_state(rng) for rng in self._rngs]
        return {
            "n_classes": k,
            "layers": layers,
            "trained": trained,
            **moments,
            "adam_steps": steps,
            "rng_keys": torch.from_numpy(
                np.array([s[1] for s in rng_states], dtype=np.int64).reshape(k, _MT_WORDS)
            ),
            "rng_positions": [int(s[2]) for s in rng_states],
            "rng_gauss": [[int(s[3]), float(s[4])] for s in rng_states],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Replace the whole state; trained classes get a classifier rebuilt (module docstring)."""
        k = int(state["n_classes"])
        self._k = 0
        self._capacity = 0
        self._weights, self._biases = [], []
        self._grow(max(_MIN_CAPACITY, k))
        self._k = k
        layers = state["layers"]
        for i in range(len(self._shapes)):
            self._weights[i][:k] = _numpy(layers[2 * i])
            self._biases[i][:k] = _numpy(layers[2 * i + 1])
        keys = _numpy(state["rng_keys"]).astype(np.uint32)
        self._rngs = []
        for j in range(k):
            has_gauss, gauss = state["rng_gauss"][j]
            rng = np.random.RandomState(np.random.MT19937(0))
            rng.set_state(("MT19937", keys[j], int(state["rng_positions"][j]), has_gauss, gauss))
            self._rngs.append(rng)
        self._estimators = [None] * k
        for pos, j in enumerate(state["trained"]):
            self._estimators[j] = self._rebuilt(
                j, state["adam_m"][pos], state["adam_v"][pos], int(state["adam_steps"][pos])
            )

    def _rebuilt(self, k: int, ms: list[Any], vs: list[Any], steps: int) -> Any:
        """A classifier of class k with its saved weights and Adam state, drawing from its rng."""
        estimator = self._new_estimator(np.random.RandomState(np.random.MT19937(0)))
        estimator.batch_size = 2
        dummy = np.zeros((2, self.config.input_dim), dtype=np.float32)
        estimator.partial_fit(dummy, _CLASSES, classes=_CLASSES)  # creates the fitted attributes
        estimator.loss_curve_.clear()
        estimator.set_params(random_state=self._rngs[k])
        for i in range(len(self._shapes)):
            estimator.coefs_[i][...] = self._weights[i][k]
            estimator.intercepts_[i][...] = self._biases[i][k, 0]
        optimizer = estimator._optimizer
        # as saved: scikit-learn keeps the biases' moments in float64
        optimizer.ms = [_numpy(m).copy() for m in ms]
        optimizer.vs = [_numpy(v).copy() for v in vs]
        optimizer.t = steps
        return estimator
