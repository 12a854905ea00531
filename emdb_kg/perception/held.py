"""Carried classes that read what their old task never varied at the value it always had.

A class learns from the samples its task gives it. A dimension that never varied in any
of them (the goal square's offsets in Unlock, which has no goal square) taught the class
nothing, yet its network still reads it: in a new task where that dimension takes other
values, the network extrapolates, and a class whose every point describes the state it
is in can read 0.00 there (``docs/results/transfer-screens/``). So when a memory is
carried into a new task (``MethodConfig.hold_carried_inputs``, the ``lifelong`` method),
the classes it brings read, and learn from, every state with those dimensions held at
their old value; the classes made in the new task read the states as they are.

:class:`HeldInputs` is that rule as a :class:`~emdb_kg.perception.model.ClassModel`
around the bank's own: the carried classes (those the bank had when it was carried, and
copies made of them since) see held states, the others the states given. A class's
logit is still the same bits whichever others are evaluated with it, as the bank's cache
needs. The samples that decide what is held are those the
classes' FIFOs hold when the memory is carried (the last 400 of each class), and a held
class's parameters (``class_parameters``) are those of a network that reads held states.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from emdb_kg.errors import ConfigError
from emdb_kg.perception.model import ClassModel

__all__ = ["HeldInputs", "unvaried"]


def unvaried(samples: Sequence[np.ndarray], dim: int) -> tuple[np.ndarray, np.ndarray]:
    """The (D,) mask of the dimensions no sample varied in, and their values ((D,) float32;
    0 where a dimension varied). ``samples``: arrays of (n, D) states; with none, nothing
    is held."""
    rows = [s for s in samples if len(s)]
    if not rows:
        return np.zeros(dim, dtype=bool), np.zeros(dim, dtype=np.float32)
    stacked = np.concatenate(rows).astype(np.float32, copy=False)
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    held = low == high
    return held, np.where(held, low, 0.0).astype(np.float32)


class HeldInputs:
    """A model whose ``carried`` classes (a (K,) mask: the bank's classes when it was
    carried, and the copies made of them since) read and learn from states with the
    ``held`` dimensions set to ``values`` (module docstring); everything else is
    ``inner``'s."""

    def __init__(
        self, inner: ClassModel, held: np.ndarray, values: np.ndarray, carried: np.ndarray
    ):
        self.inner = inner
        self.held = np.asarray(held, dtype=bool)
        self.values = np.asarray(values, dtype=np.float32)
        self.carried = np.asarray(carried, dtype=bool).copy()
        if len(self.carried) != len(inner):
            raise ConfigError(
                f"the hold names {len(self.carried)} classes, the model holds {len(inner)}"
            )

    def _held_states(self, states: np.ndarray) -> np.ndarray:
        out = np.array(states, dtype=np.float32, copy=True)
        out[..., self.held] = self.values[self.held]
        return out

    def _append(self, j: int, carried: bool) -> int:
        self.carried = np.append(self.carried, carried)  # classes come seldom: O(K) is cheap
        return j

    def __len__(self) -> int:
        return len(self.inner)

    def add_class(self, seed: int) -> int:
        return self._append(self.inner.add_class(seed), False)

    def copy_class(self, k: int) -> int:
        """A copy of class k reads states as class k does (held if k is held)."""
        return self._append(self.inner.copy_class(k), bool(self.carried[k]))

    def logits(self, states: np.ndarray, indices: np.ndarray | None = None) -> np.ndarray:
        picked = np.arange(len(self.inner)) if indices is None else np.asarray(indices)
        carried = self.carried[picked]
        if not carried.any():
            return self.inner.logits(states, indices)
        if carried.all():
            return self.inner.logits(self._held_states(states), indices)
        out = np.empty((len(picked), len(states)), dtype=np.float32)
        out[carried] = self.inner.logits(self._held_states(states), picked[carried])
        out[~carried] = self.inner.logits(states, picked[~carried])
        return out

    def train(
        self, classes: Sequence[int], xs: np.ndarray, ys: np.ndarray, counts: np.ndarray
    ) -> None:
        rows = [i for i, k in enumerate(classes) if self.carried[k]]
        if rows:
            xs = np.array(xs, copy=True)
            xs[rows] = self._held_states(xs[rows])
        self.inner.train(classes, xs, ys, counts)

    def class_parameters(self, k: int) -> list[torch.Tensor]:
        return self.inner.class_parameters(k)

    def state_dict(self) -> dict[str, Any]:
        return self.inner.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.inner.load_state_dict(state)

    def hold_state(self) -> dict[str, Any]:
        """What is held, for the bank's state: the mask, the values, the carried classes."""
        return {
            "held": torch.from_numpy(self.held.copy()),
            "values": torch.from_numpy(self.values.copy()),
            "carried": torch.from_numpy(self.carried.copy()),
        }
