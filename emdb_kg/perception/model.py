"""What a classifier model is to the bank: the networks of all classes behind one protocol.

:class:`~emdb_kg.perception.bank.ClassifierBank` keeps the e-MDB rules (samples,
when to train, activation, confidence) and leaves the networks to a
:class:`ClassModel`: add a class from a seed, give logits, train the classes it
is told to on the FIFO contents it is given, save and restore its state. Models
are found by name (``PerceptionConfig.model``), as Gymnasium finds environments:

>>> from emdb_kg.perception.model import model_names
>>> model_names()[:1]
('torch-mlp',)

The bank compares its thresholds on logits (``z < logit_of(0.8)``), so a model
promises that a class's logit for a state has the same bits whichever and
however many other classes are evaluated with it: then whether the bank served
a prediction from its cache or asked the model again never changes a decision.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np
import torch

if TYPE_CHECKING:
    from emdb_kg.perception.config import PerceptionConfig

__all__ = [
    "ClassModel",
    "ModelFactory",
    "grown",
    "logit_of",
    "make_model",
    "model_names",
    "register_model",
]


class ClassModel(Protocol):
    """The networks of all K classes of a bank, indexed 0..K-1 in the order they were added.

    Arrays are numpy: states float32 (B, D), logits float32 (n, B). The bank
    checks class indices before it calls; a model may trust them.
    """

    def __len__(self) -> int:
        """The number of classes K."""
        ...

    def add_class(self, seed: int) -> int:
        """Add an untrained class whose every random draw comes from ``seed``; returns its index.

        Equal seeds give equal classes, whatever the model's other classes.
        """
        ...

    def copy_class(self, k: int) -> int:
        """Add a class that is class k as it is now (weights, optimiser state, generator);
        returns its index. From then on the two learn apart."""
        ...

    def logits(self, states: np.ndarray, indices: np.ndarray | None = None) -> np.ndarray:
        """The outputs before the sigmoid of the classes ``indices`` (default: all) for ``states``.

        ``states`` (B, D) float32; ``indices`` (n,) int64; returns a new
        (n, B) float32 array. Any B must fit in memory (evaluate in chunks).
        """
        ...

    def train(
        self, classes: Sequence[int], xs: np.ndarray, ys: np.ndarray, counts: np.ndarray
    ) -> None:
        """One training event of every class in ``classes`` (ascending) on its FIFO.

        Row j of ``xs`` (n, S, D) float32 and ``ys`` (n, S) float32 (1.0 a
        point, 0.0 an antipoint) is the FIFO of ``classes[j]``: its first
        ``counts[j]`` slots hold the samples, in the bank's storage order (a
        ring, so not oldest first once full). The rows are the model's to
        read, never to keep.
        """
        ...

    def class_parameters(self, k: int) -> list[torch.Tensor]:
        """Copies of class k's ``[W1, b1, ...]``: W (fan_in, fan_out), b (fan_out,), float32.

        Every model is an MLP of ``PerceptionConfig.layer_dims``; the bank
        builds an ordinary torch network from these for cross-checks.
        """
        ...

    def state_dict(self) -> dict[str, Any]:
        """Everything that decides the model's future, as tensors, lists and numbers only.

        ``torch.save`` must write it and ``torch.load(..., weights_only=True)``
        read it back.
        """
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Replace the whole state with one from :meth:`state_dict` (same config)."""
        ...


ModelFactory = Callable[["PerceptionConfig"], ClassModel]
"""Builds a model of all classes from the perception constants."""

_MODELS: dict[str, str | ModelFactory] = {
    "torch-mlp": "emdb_kg.perception.mlp:TorchMLP",
    "sklearn-mlp": "emdb_kg.perception.sklearn_mlp:SklearnMLP",
}


def register_model(name: str, entry_point: str | ModelFactory) -> None:
    """Make ``PerceptionConfig(model=name)`` build its classes with ``entry_point``.

    ``entry_point`` is a factory taking the :class:`PerceptionConfig`, or
    ``"module:attribute"`` naming one (imported on first use). A name is
    registered once.
    """
    if name in _MODELS:
        raise ValueError(f"a classifier model named {name!r} is already registered")
    _MODELS[name] = entry_point


def model_names() -> tuple[str, ...]:
    """The registered model names, in the order they were registered."""
    return tuple(_MODELS)


def make_model(config: PerceptionConfig) -> ClassModel:
    """A new, empty model of the kind ``config.model`` names."""
    entry = _MODELS[config.model]
    if isinstance(entry, str):
        module, _, attribute = entry.partition(":")
        entry = getattr(importlib.import_module(module), attribute)
        _MODELS[config.model] = entry
    return entry(config)


def logit_of(p: float) -> float:
    """The logit of probability ``p`` (-inf at 0, +inf at 1): where thresholds are compared."""
    if p <= 0.0:
        return -math.inf
    if p >= 1.0:
        return math.inf
    return math.log(p / (1.0 - p))


Rows = TypeVar("Rows", torch.Tensor, np.ndarray)


def grown(old: Rows, capacity: int, keep: int) -> Rows:
    """A per-class array reallocated to ``capacity`` rows: the first ``keep`` copied, the
    rest zero (the bank and the models double their capacity this way)."""
    if isinstance(old, torch.Tensor):
        new_t = torch.zeros((capacity, *old.shape[1:]), dtype=old.dtype)
        new_t[:keep] = old[:keep]
        return new_t
    new = np.zeros((capacity, *old.shape[1:]), dtype=old.dtype)
    new[:keep] = old[:keep]
    return new
