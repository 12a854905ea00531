"""The classifier bank: every perceptual class of a run, under the e-MDB rules.

Implements the perceptual classes of the paper's section 2 (P-Nodes and goal
classes): each is a classifier over the 10 perceived values, fed points and
antipoints online, kept on a FIFO of its last 400 samples and trained only when
a prediction disagrees with its label. The confidence measure C of section 2
("based on classification history") is the reference implementation's success
rate.

:class:`ClassifierBank` holds the rules and the samples; the networks are a
:class:`~emdb_kg.perception.model.ClassModel` that ``PerceptionConfig.model``
names (by default :class:`~emdb_kg.perception.mlp.TorchMLP`, the classifier of
section 3). The bank asks the model for logits of all classes at once (one
batched forward per iteration) and tells it which classes to train on which
FIFO contents (one batched step); it never sees a weight.

What is taken from the reference (GII/emdb_cognitive_nodes_gii, ``space.py``
``ANNSpace`` and ``pnode.py`` ``PNode``), and why:

* **When it trains**: the reference compares the label (+1 or -1) with the
  prediction mapped to [-1, 1] and trains when they differ by more than 0.4,
  that is a point predicted below 0.8 or an antipoint predicted above 0.2. The
  prediction is the network's, taken *before* the sample is stored, and only
  once the class has both points and antipoints.
* **Activation rules**: with no point yet, 0 (the reference also answers 0 for
  a class that has only antipoints); with points but no antipoints, 1.0 (the
  class has learned no boundary yet and accepts everything); otherwise the
  network's output, read as 0 below 0.01.
* **Rejected antipoints**: the reference stores an antipoint only if the class
  activates for it (activation above 0), so an antipoint the class already
  rejects outright takes no place in the FIFO. It still counts in the
  confidence history. This is the default here too (``store_rejected_antipoints``).
* **Confidence** (``PNode.update_history``): each sample, stored or not,
  appends one entry to a window of ``history`` entries (100 for P-Nodes; goals
  use 300): True when it is a point and the class has already stored an
  antipoint. The confidence is the count of True entries divided by the window
  *size*, not by the entries so far, so it starts low and needs ``history``
  samples to reach 1. ``add_sample(..., history=...)`` lets a caller append
  its own outcome instead (a goal judging its own successes) or nothing.

Where this differs from the reference, and why:

* Training is deferred: :meth:`ClassifierBank.add_sample` stores the sample and
  marks the class; :meth:`ClassifierBank.train_pending` (called by the loop once
  per iteration, after all samples of the iteration) trains every marked class
  in one batched step. The reference trains inside each ``add_point``; with at
  most one sample per class and iteration the two agree.
* The "has points / has antipoints" conditions of the rules and the confidence
  mean *has ever stored one* (the reference's flags and its store of every
  sample); the FIFO and therefore :meth:`ClassifierBank.positives` hold only
  the last ``buffer_size`` samples (the reference keeps every sample for
  containment checks, but trains on the last 400 too).
* The reference sets its "has antipoints" flag even for an antipoint it then
  does not store; here the flags follow what was stored.

Every class gets a seed when it is added (drawn from the bank's generator, or
an explicit ``seed=``), from which the model draws all of that class's
randomness (initial weights, epoch shuffles); so a class trains exactly as it
would alone in a bank, and independently of the order in which classes were
added.

Thresholds are compared on logits, and the logits of the last two states the
bank evaluated are kept until the weights change: the loop adds samples of the
state it has just evaluated, so a sample's prediction rarely costs a forward.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import asdict
from typing import Any

import numpy as np
import torch

from emdb_kg.errors import ConfigError
from emdb_kg.perception.config import PerceptionConfig
from emdb_kg.perception.held import HeldInputs, unvaried
from emdb_kg.perception.model import ClassModel, grown, logit_of, make_model

__all__ = ["ClassifierBank"]

_DTYPE = torch.float32
_MIN_CAPACITY = 4
_STATE_VERSION = 3
"""2: the model's state is one entry, ``"model"``; 1 had the torch MLP's keys at the top."""
_V1_MODEL_KEYS = ("layers", "adam_m", "adam_v", "adam_steps", "class_generators")
PNODE_RULES = ("pnode", "predicted")
"""The P-Node confidence rules :meth:`ClassifierBank.add_sample` knows by name."""


class ClassifierBank:
    """All perceptual classes of a run: their samples, confidence and activation rules.

    Args:
        config: the constants (defaults: the reference's); ``config.model``
            names the model that holds the networks.
        seed: seeds the bank's ``torch.Generator``, from which each new class
            draws its own seed unless ``add_class`` is given one.

    Storage: the FIFO of each class is a ring of ``buffer_size`` samples in a
    (capacity, buffer_size, input_dim) tensor; the capacity doubles when full,
    so adding a class costs amortised O(1) copies.
    """

    def __init__(self, config: PerceptionConfig | None = None, *, seed: int = 0) -> None:
        self.config = config if config is not None else PerceptionConfig()
        self.seed = int(seed)
        self._generator = torch.Generator().manual_seed(self.seed)
        self._model = make_model(self.config)
        self._k = 0
        self._capacity = 0
        self._version = 0  # bumped whenever any weights change
        self._trained_at = np.zeros(0, dtype=np.int64)  # the version each class's weights date from
        self._revision = 0  # bumped whenever any class's activation may have changed
        size, dim = self.config.buffer_size, self.config.input_dim
        # the FIFOs as numpy arrays: a sample's write is a few element stores, not torch calls
        self._buf_x = np.zeros((0, size, dim), dtype=np.float32)
        self._buf_y = np.zeros((0, size), dtype=np.float32)
        self._buf_n = np.zeros(0, dtype=np.int64)  # samples held (<= buffer_size)
        self._buf_head = np.zeros(0, dtype=np.int64)  # next slot to write
        self._n_points = np.zeros(0, dtype=np.int64)  # points held in the FIFO
        self._has_points = np.zeros(0, dtype=bool)  # has ever stored a point
        self._has_antipoints = np.zeros(0, dtype=bool)  # has ever stored an antipoint
        self._hist_size = np.zeros(0, dtype=np.int64)
        self._hist_sum = np.zeros(0, dtype=np.int64)
        self._confidence: np.ndarray | None = None  # confidence() until a history changes
        self._histories: list[deque[bool]] = []
        self._class_seeds: list[int] = []
        self._stores: list[PointStore] = []  # every point of each class, for containment
        self._pending: set[int] = set()
        # activation rules as two vectors: use the network, else this value
        self._use_net = np.zeros(0, dtype=bool)
        self._fallback = np.zeros(0, dtype=np.float32)
        self._rules_needed = False  # some class does not use its network
        # (state bytes, weights version, logits (K,), which are known: None for all)
        self._logit_cache: list[tuple[bytes, int, np.ndarray, np.ndarray | None]] = []
        self._state_shape = (self.config.input_dim,)
        # the thresholds as logits: p < t  <=>  z < log(t / (1 - t))
        self._z_point = logit_of(self.config.point_threshold)
        self._z_antipoint = logit_of(self.config.antipoint_threshold)
        self._z_floor = logit_of(self.config.activation_floor)

    @property
    def model(self) -> ClassModel:
        """The networks of the classes (the model ``config.model`` names)."""
        return self._model

    # ------------------------------------------------------------ growth

    def __len__(self) -> int:
        """The number of classes K."""
        return self._k

    def _grow(self, capacity: int) -> None:
        """Reallocate every per-class array to ``capacity`` rows, keeping the first K."""
        k = self._k
        self._buf_x, self._buf_y = grown(self._buf_x, capacity, k), grown(self._buf_y, capacity, k)
        self._use_net = grown(self._use_net, capacity, k)
        self._trained_at = grown(self._trained_at, capacity, k)
        self._fallback = grown(self._fallback, capacity, k)
        self._buf_n = grown(self._buf_n, capacity, k)
        self._buf_head = grown(self._buf_head, capacity, k)
        self._n_points = grown(self._n_points, capacity, k)
        self._has_points = grown(self._has_points, capacity, k)
        self._has_antipoints = grown(self._has_antipoints, capacity, k)
        self._hist_size = grown(self._hist_size, capacity, k)
        self._hist_sum = grown(self._hist_sum, capacity, k)
        self._capacity = capacity

    def add_class(self, *, history: int | None = None, seed: int | None = None) -> int:
        """Add an untrained class and return its index k (0, 1, 2, ...).

        Args:
            history: its confidence window (default ``config.history``; goals use 300).
            seed: seeds all of the class's randomness in the model (initial
                weights, epoch shuffles); by default drawn from the bank's
                generator. Equal seeds give equal classes whatever the bank and
                the order.
        """
        history = self.config.history if history is None else int(history)
        if history < 1:
            raise ConfigError(f"a class's history must be a positive integer: {history}")
        if seed is None:
            seed = int(torch.randint(0, 2**62, (1,), generator=self._generator).item())
        if self._k == self._capacity:
            self._grow(max(_MIN_CAPACITY, 2 * self._capacity))
        k = self._k
        if self._model.add_class(int(seed)) != k:
            raise RuntimeError("the classifier model lost step with the bank's classes")
        self._buf_x[k] = 0.0
        self._buf_y[k] = 0.0
        self._buf_n[k] = self._buf_head[k] = self._n_points[k] = 0
        self._has_points[k] = self._has_antipoints[k] = False
        self._hist_size[k], self._hist_sum[k] = history, 0
        self._confidence = None
        self._histories.append(deque(maxlen=history))
        self._stores.append(PointStore(self.config.point_store, self.config.input_dim))
        self._class_seeds.append(int(seed))
        self._use_net[k] = False
        self._fallback[k] = 0.0
        self._rules_needed = True
        self._revision += 1
        self._k += 1
        return k

    def copy_class(self, k: int) -> int:
        """Add a class that is class k as it is now, and return its index: its network (the
        model's :meth:`~emdb_kg.perception.model.ClassModel.copy_class`), its FIFO, point
        store, flags and classification history; from then on the two learn apart (a
        carried goal keeps the class it was carried with while its P-Node learns the new
        task: ``MethodConfig.keep_carried_meanings``)."""
        k = self._check(k)
        if self._k == self._capacity:
            self._grow(max(_MIN_CAPACITY, 2 * self._capacity))
        j = self._k
        if self._model.copy_class(k) != j:
            raise RuntimeError("the classifier model lost step with the bank's classes")
        for rows in (
            self._buf_x, self._buf_y, self._buf_n, self._buf_head, self._n_points,
            self._has_points, self._has_antipoints, self._hist_size, self._hist_sum,
            self._use_net, self._fallback, self._trained_at,
        ):  # fmt: skip
            rows[j] = rows[k]
        self._histories.append(deque(self._histories[k], maxlen=self._histories[k].maxlen))
        store = PointStore(self.config.point_store, self.config.input_dim)
        for point in self._stores[k].points():
            store.add(point)
        self._stores.append(store)
        self._class_seeds.append(self._class_seeds[k])
        if k in self._pending:
            self._pending.add(j)
        self._confidence = None
        self._revision += 1
        self._k += 1
        return j

    def _check(self, k: int) -> int:
        if not 0 <= k < self._k:
            raise IndexError(f"no class {k} (the bank has {self._k})")
        return int(k)

    def _update_rule(self, k: int) -> None:
        """Recompute class k's activation rule from its flags."""
        if self._has_points[k] and self._has_antipoints[k]:
            self._use_net[k], self._fallback[k] = True, 0.0
        elif self._has_points[k]:
            self._use_net[k], self._fallback[k] = False, self.config.only_points_activation
        else:
            self._use_net[k], self._fallback[k] = False, 0.0
        self._rules_needed = not bool(self._use_net[: self._k].all())
        self._revision += 1

    # ------------------------------------------------------------ evaluation

    def _as_states(self, x: Any) -> tuple[np.ndarray, bool]:
        """x as a float32 (B, D) array (what the model and the FIFOs take), and whether it
        was a single state."""
        if isinstance(x, np.ndarray) and x.shape == self._state_shape:  # the loop's case
            if x.dtype != np.float32:  # rounds to nearest, as torch.as_tensor would
                x = x.astype(np.float32)
            return x.reshape(1, -1), True
        t = torch.as_tensor(x, dtype=_DTYPE)
        single = t.dim() == 1
        t = t.reshape(1, -1) if single else t
        if t.dim() != 2 or t.shape[1] != self.config.input_dim:
            raise ValueError(
                f"expected states of {self.config.input_dim} values, got shape {tuple(t.shape)}"
            )
        return t.numpy(), single

    def activations(self, x: Any, needed: np.ndarray | None = None) -> np.ndarray:
        """Every class's activation for state(s) ``x``, with one batched forward.

        ``x`` of shape (D,) gives (K,); ``x`` of shape (B, D) gives (K, B);
        float32. The activation rules apply (module docstring): 0 for a class
        without points, ``only_points_activation`` for a class without
        antipoints, else the network's output with values below
        ``activation_floor`` read as 0.

        ``needed`` ((K,) bool, one state only): evaluate only those classes and read
        the others as 0, for a caller that reads no other (the loop reads only the
        classes of its active goals). A class's value is the same bits either way.
        """
        states, single = self._as_states(x)
        k = self._k
        if k == 0:
            return np.zeros((0,) if single else (0, states.shape[0]), dtype=np.float32)
        if needed is not None and (not single or needed.shape != (k,)):
            raise ValueError(f"needed must be a ({k},) mask, for one state")
        known: np.ndarray | None = None  # None: every logit is this state's
        if single:
            key = states.tobytes()
            cached = self._cached_logits(key, states, needed)
            if cached is not None:
                # the same state as one of the last two (a policy that changed nothing, or
                # the state again after learning: only what is missing is evaluated)
                logits, known = cached
            else:
                if needed is None:
                    logits = self._model.logits(states)[:, 0]
                else:
                    known = needed.copy()
                    logits = np.zeros(k, dtype=np.float32)
                    picked = np.flatnonzero(known)
                    if picked.size:
                        logits[picked] = self._model.logits(states, picked)[:, 0]
                # the logits of the last two states, for add_sample's prediction and a
                # repeated state (arrays of the cache are replaced, never written to)
                self._logit_cache = [(key, self._version, logits, known), *self._logit_cache[:1]]
        else:
            logits = self._model.logits(states)
        threads = torch.get_num_threads()  # one thread, as the logits were computed
        if threads != 1:
            torch.set_num_threads(1)
        try:  # (the logits need no autograd: they come from numpy; each element's sigmoid
            # depends only on its value and its position, so the array keeps every class,
            # the ones not evaluated holding some finite value, read as 0 below)
            out = torch.sigmoid(torch.from_numpy(logits)).numpy()
        finally:
            if threads != 1:
                torch.set_num_threads(threads)
        out[out < self.config.activation_floor] = 0.0
        if self._rules_needed:
            hidden = ~self._use_net[:k]
            out[hidden] = self._fallback[:k][hidden] if single else self._fallback[:k][hidden, None]
        if needed is not None:
            out[~needed] = 0.0
        return out

    def activation(self, k: int, x: Any) -> float:
        """Class k's activation for one state ``x`` (the rules of :meth:`activations`)."""
        k = self._check(k)
        if not self._has_points[k]:
            return 0.0
        if not self._has_antipoints[k]:
            return float(self.config.only_points_activation)
        states, single = self._as_states(x)
        if not single:
            raise ValueError("expected one state")
        z = self._logit_one(k, states)
        if z < self._z_floor:
            return 0.0
        return float(torch.sigmoid(torch.tensor(z, dtype=_DTYPE)))

    def _cached_logits(
        self, key: bytes, states: np.ndarray, needed: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None] | None:
        """The logits (K,) at the state with bytes ``key`` (``states``, (1, D)) and which of
        them are known (None: all), if it is one of the last two states evaluated.

        The saved logits, less those of classes trained since, with what ``needed`` asks
        for (None: every class) and is not known evaluated now; a class's logit is the
        same bits alone as among others, so the result is that of a full forward.
        """
        for i, (cached_key, version, logits, known) in enumerate(self._logit_cache):
            if cached_key != key:
                continue
            n, k = logits.shape[0], self._k
            current = version == self._version and n == k
            if current and (
                known is None or (known.all() if needed is None else known[needed].all())
            ):
                return logits, known
            have = np.zeros(k, dtype=bool)
            have[:n] = True if known is None else known
            if version != self._version:
                have[:n] &= self._trained_at[:n] <= version
            missing = ~have if needed is None else needed & ~have
            redo = np.flatnonzero(missing)
            fresh = np.zeros(k, dtype=np.float32)
            fresh[:n] = logits
            if redo.size:
                fresh[redo] = self._model.logits(states, redo)[:, 0]
                have[redo] = True
            state = None if have.all() else have
            self._logit_cache[i] = (key, self._version, fresh, state)
            return fresh, state
        return None

    def _logit_one(self, k: int, states: np.ndarray) -> float:
        """Class k's network output for one state (``states``: (1, D), as
        :meth:`_as_states` gives it), as a logit (before the sigmoid).

        Served from the logits of the last two states :meth:`activations` saw
        (the loop adds samples of the state it has just evaluated; a class trained
        since, or not evaluated there, is evaluated now), else one single-class
        forward; a model gives the same bits either way
        (:mod:`emdb_kg.perception.model`), so whether the cache hit never changes
        a decision.
        """
        if self._logit_cache:
            one = np.zeros(self._k, dtype=bool)
            one[k] = True
            cached = self._cached_logits(states.tobytes(), states, one)
            if cached is not None:
                return float(cached[0][k])
        return float(self._model.logits(states, np.array([k], dtype=np.int64))[0, 0])

    def raw_predict(self, x: Any, indices: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """The networks' outputs without the activation rules: (n, B) float32.

        ``x`` is (B, D) (or (D,), giving (n,)); ``indices`` selects the
        classes (default: all K, in order). The sigmoid of :meth:`raw_logits`.
        """
        logits = self.raw_logits(x, indices)
        with torch.inference_mode():
            return torch.sigmoid(torch.from_numpy(logits)).numpy()

    def raw_logits(self, x: Any, indices: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """The networks' logits (outputs before the sigmoid): the shapes of :meth:`raw_predict`.

        Thresholds are best compared on logits (``z >= log(t / (1 - t))``): a
        logit's bits do not depend on which or how many classes were evaluated
        with it, while the SIMD sigmoid's last bit does. Any number of states
        fits in memory (the model evaluates them in chunks). Used by
        :mod:`emdb_kg.perception.containment`.
        """
        states, single = self._as_states(x)
        idx = None if indices is None else self._indices(indices)
        result = self._model.logits(states, idx)
        return result[:, 0] if single else result

    # ------------------------------------------------------------ samples
    def add_sample(
        self,
        k: int,
        x: Any,
        label: bool,
        *,
        history: bool | str | None = "pnode",
        skip_contradicted: bool = False,
    ) -> bool:
        """Store a point (``label`` True) or an antipoint (False) of class k.

        ``history`` says what the sample appends to k's confidence window: by
        default (``"pnode"``) the P-Node rule below; ``"predicted"`` the same
        rule, except that an antipoint the class predicted at or below
        ``antipoint_threshold`` appends nothing (it read the state as outside
        already, so it is no miss; ``lifelong``'s ``confidence``); True or False
        to append that outcome (a goal's class judges its own successes); None
        for nothing (a seed sample).

        Appends to k's confidence history, stores the sample in k's FIFO
        (except an antipoint k rejects outright, see the module docstring) and
        marks k for :meth:`train_pending` when k has both points and antipoints
        and its network's prediction, taken before storing, disagrees with the
        label (a point below ``point_threshold``, an antipoint above
        ``antipoint_threshold``). With ``skip_contradicted``, a disagreeing sample
        whose state k's FIFO also holds with the other label marks nothing: no
        training can part a state from itself, and a class fitted to both labels
        of one state sits near 0.5 there, so without the skip every later sample of
        that state would train it again (``lifelong``'s ``contradiction``). Does
        not train. Returns whether k was marked.
        """
        k = self._check(k)
        label = bool(label)
        cfg = self.config
        states, single = self._as_states(x)
        if not single:
            raise ValueError("add_sample takes one state")
        if isinstance(history, str) and history not in PNODE_RULES:
            raise ValueError(f"add_sample's history must be one of {PNODE_RULES}: {history!r}")
        has_points = bool(self._has_points[k]) or label
        has_antipoints = bool(self._has_antipoints[k]) or not label
        both = has_points and has_antipoints
        # the prediction, compared on the logit (see raw_logits)
        z = self._logit_one(k, states) if both else None
        # confidence: a point while the class already has antipoints
        if history in PNODE_RULES:  # "predicted": an antipoint read outside is no miss
            if history == "pnode" or label or z is None or z > self._z_antipoint:
                self._push_history(k, label and bool(self._has_antipoints[k]))
        elif history is not None:
            self._push_history(k, bool(history))
        rejected = z is None or z < self._z_floor  # its activation is 0
        if not label and rejected and not cfg.store_rejected_antipoints:
            return False
        self._store(k, states[0], label)
        if z is None:
            return False
        disagrees = z < self._z_point if label else z > self._z_antipoint
        if disagrees and skip_contradicted and self._holds_other_label(k, states[0], label):
            return False
        if disagrees:
            self._pending.add(k)
        return disagrees

    def _holds_other_label(self, k: int, x: np.ndarray, label: bool) -> bool:
        """Whether k's FIFO holds state ``x`` with the label other than ``label``."""
        n = int(self._buf_n[k])  # a ring fills its slots from 0: slots [0, n) are held
        other = (self._buf_y[k, :n] > 0.5) != label
        return bool(np.any(other & np.all(self._buf_x[k, :n] == x, axis=1)))

    def hold_unvaried_inputs(self) -> np.ndarray:
        """From now on, every class the bank has reads, and learns from, each state with the
        dimensions that no sample in any class's FIFO varies in held at the value they all
        have (:mod:`emdb_kg.perception.held`); classes added later read states as they are.
        For a memory carried into a new task. Returns the (D,) mask of those dimensions."""
        k = self._k
        held, values = unvaried(
            [self._buf_x[c][: int(self._buf_n[c])] for c in range(k)], self.config.input_dim
        )
        if held.any():
            inner = self._model.inner if isinstance(self._model, HeldInputs) else self._model
            self._model = HeldInputs(inner, held, values, np.ones(k, dtype=bool))
            self._logit_cache = []  # their logits are another model's now
            self._version += 1
        return held

    def _push_history(self, k: int, hit: bool) -> None:
        history = self._histories[k]
        if len(history) == history.maxlen and history[0]:
            self._hist_sum[k] -= 1
        history.append(hit)
        self._hist_sum[k] += int(hit)
        self._confidence = None

    def _store(self, k: int, x: np.ndarray, label: bool) -> None:
        """Write one sample into k's ring, evicting the oldest when full."""
        size = self.config.buffer_size
        slot = int(self._buf_head[k])
        if self._buf_n[k] == size:  # evict the oldest (at the head)
            self._n_points[k] -= int(self._buf_y[k, slot] > 0.5)
        else:
            self._buf_n[k] += 1
        self._buf_x[k, slot] = x
        self._buf_y[k, slot] = 1.0 if label else 0.0
        if label:
            self._stores[k].add(x)
        self._n_points[k] += int(label)
        self._buf_head[k] = (slot + 1) % size
        flags = self._has_points if label else self._has_antipoints
        if not flags[k]:
            flags[k] = True
            self._update_rule(k)

    def _order(self, k: int) -> np.ndarray:
        """Ring slots of k's FIFO from oldest to newest."""
        n, size = int(self._buf_n[k]), self.config.buffer_size
        if n < size:
            return np.arange(n)
        return (int(self._buf_head[k]) + np.arange(size)) % size

    def samples(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """k's FIFO, oldest first: states (n, D) and labels (n,) bool."""
        k = self._check(k)
        order = self._order(k)
        xs = self._buf_x[k][order]
        ys = self._buf_y[k][order] > 0.5
        return xs, ys

    def positives(self, k: int) -> np.ndarray:
        """The points in k's FIFO, oldest first: (n_points, D) float32."""
        xs, ys = self.samples(k)
        return xs[ys]

    def n_points(self, k: int) -> int:
        """Points in k's FIFO."""
        return int(self._n_points[self._check(k)])

    def n_antipoints(self, k: int) -> int:
        """Antipoints in k's FIFO."""
        k = self._check(k)
        return int(self._buf_n[k] - self._n_points[k])

    def sample_flags(self) -> tuple[np.ndarray, np.ndarray]:
        """Whether each class has ever stored a point, and an antipoint: two (K,) bool arrays."""
        return self._has_points[: self._k].copy(), self._has_antipoints[: self._k].copy()

    def stacked_positives(
        self, indices: Sequence[int] | np.ndarray | None = None, *, stored: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The points of the selected classes, stacked for one batched evaluation.

        The FIFO's points by default; with ``stored``, every point each class
        stored since it was created (up to ``config.point_store``, oldest first).
        Returns ``(points, owner, support)``: points (M, D) float32 grouped by
        class in the order of ``indices`` (the FIFO's within a class in ring
        order, not oldest first), owner (M,) int64 (the position in ``indices``
        each point belongs to, so non-decreasing) and support (n,) int64 (points
        per class). Default ``indices``: all K classes.
        """
        chosen = self._indices(indices)
        if stored:
            parts = [self._stores[int(k)].points() for k in chosen]
            support_stored = np.array([len(p) for p in parts], dtype=np.int64)
            owner_stored = np.repeat(np.arange(len(parts), dtype=np.int64), support_stored)
            dim = self.config.input_dim
            stack = np.concatenate(parts) if parts else np.zeros((0, dim), np.float32)
            return stack, owner_stored, support_stored
        held = self._buf_n[chosen]
        slots = np.arange(self.config.buffer_size)
        mask = (slots[None, :] < held[:, None]) & (self._buf_y[chosen] > 0.5)
        points = self._buf_x[chosen][mask]
        owner = np.nonzero(mask)[0].astype(np.int64)
        support = mask.sum(axis=1).astype(np.int64)
        return points, owner, support

    def stored_points(self, k: int) -> np.ndarray:
        """Every point class k stored since it was created (up to ``point_store``), oldest
        first: (n, D) float32."""
        return self._stores[self._check(k)].points()

    def _indices(self, indices: Sequence[int] | np.ndarray | None) -> np.ndarray:
        """``indices`` (default: all classes) as an int64 array, checked against K."""
        if indices is None:
            return np.arange(self._k, dtype=np.int64)
        idx = np.array(indices, dtype=np.int64).reshape(-1)
        if idx.size and (int(idx.min()) < 0 or int(idx.max()) >= self._k):
            raise IndexError(f"class indices out of range 0..{self._k - 1}")
        return idx

    # ------------------------------------------------------------ confidence

    def confidence(self) -> np.ndarray:
        """Every class's confidence (K,) float64: hits in its window / window size.

        Read-only, and the same array until some class's history changes: the loop's
        internal policies ask for it several times an iteration.
        """
        if self._confidence is None:
            k = self._k
            self._confidence = self._hist_sum[:k] / self._hist_size[:k]
            self._confidence.flags.writeable = False
        return self._confidence

    def confidence_of(self, k: int) -> float:
        """Class k's confidence (see :meth:`confidence`)."""
        k = self._check(k)
        return float(self._hist_sum[k] / self._hist_size[k])

    def history_size(self, k: int) -> int:
        """Class k's confidence window."""
        return int(self._hist_size[self._check(k)])

    # ------------------------------------------------------------ training

    @property
    def pending(self) -> list[int]:
        """The classes marked for training, ascending."""
        return sorted(self._pending)

    def train_pending(self, only: Iterable[int] | None = None) -> list[int]:
        """Train every marked class (or the marked ones among ``only``) in one batched step.

        The model runs one training event of each on its FIFO (for the torch
        MLP: ``epochs`` epochs in mini-batches of ``batch_size``, class-balanced
        BCE, Adam, each class exactly as if trained alone). Returns the trained
        indices, ascending, and clears their marks.
        """
        chosen = self._pending if only is None else self._pending & {int(k) for k in only}
        if not chosen:
            return []
        trained = sorted(chosen)
        self._pending -= chosen
        self._model.train(trained, self._buf_x[trained], self._buf_y[trained], self._buf_n[trained])
        self._version += 1
        self._trained_at[trained] = self._version
        self._revision += 1
        return trained

    @property
    def revision(self) -> int:
        """A counter that changes whenever any class's activation for some state may have
        changed: a class added, trained, a rule switched (its first point or antipoint), a
        state loaded. Equal revisions give equal :meth:`activations` for equal states."""
        return self._revision

    # ------------------------------------------------------------ weights

    def class_parameters(self, k: int) -> list[torch.Tensor]:
        """Copies of class k's ``[W1, b1, W2, b2, ...]``; W is (fan_in, fan_out), b (fan_out,)."""
        return self._model.class_parameters(self._check(k))

    def class_module(self, k: int, *, sigmoid: bool = True) -> torch.nn.Sequential:
        """Class k as an ordinary torch MLP holding a copy of its weights.

        An independent forward path (``torch.nn.Linear`` layers), for
        cross-checks against the bank and for using one class elsewhere.
        """
        params = self.class_parameters(k)
        layers: list[torch.nn.Module] = []
        for i in range(0, len(params), 2):
            w, b = params[i], params[i + 1]
            linear = torch.nn.Linear(w.shape[0], w.shape[1])
            with torch.no_grad():
                linear.weight.copy_(w.T)
                linear.bias.copy_(b)
            layers += [linear, torch.nn.ReLU()]
        layers.pop()
        if sigmoid:
            layers.append(torch.nn.Sigmoid())
        return torch.nn.Sequential(*layers).eval()

    def class_seed(self, k: int) -> int:
        """The seed all of class k's randomness in the model comes from."""
        return self._class_seeds[self._check(k)]

    # ------------------------------------------------------------ state

    def state_dict(self) -> dict[str, Any]:
        """Everything that decides the bank's future behaviour, as tensors and plain values.

        FIFOs, flags, histories, marks, seeds and the bank's generator, with
        the model's own state (weights, optimiser state, generators) under
        ``"model"``; tensors, lists and numbers only, so ``torch.save`` writes
        it and ``torch.load(..., weights_only=True)`` reads it back. A bank
        built with the same config and given it by :meth:`load_state_dict`
        behaves identically from then on.
        """
        k = self._k
        return {
            "version": _STATE_VERSION,
            "config": asdict(self.config),
            "seed": self.seed,
            "generator": self._generator.get_state(),
            "n_classes": k,
            "buffer_x": torch.from_numpy(self._buf_x[:k].copy()),
            "buffer_y": torch.from_numpy(self._buf_y[:k].copy()),
            "buffer_n": torch.from_numpy(self._buf_n[:k].copy()),
            "buffer_head": torch.from_numpy(self._buf_head[:k].copy()),
            "has_points": torch.from_numpy(self._has_points[:k].copy()),
            "has_antipoints": torch.from_numpy(self._has_antipoints[:k].copy()),
            "history_sizes": torch.from_numpy(self._hist_size[:k].copy()),
            "histories": [list(h) for h in self._histories],
            "class_seeds": list(self._class_seeds),
            "pending": sorted(self._pending),
            "point_stores": [torch.from_numpy(p.points().copy()) for p in self._stores],
            "model": self._model.state_dict(),
            **(
                {"held_inputs": self._model.hold_state()}
                if isinstance(self._model, HeldInputs)
                else {}
            ),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Replace this bank's whole state with one from :meth:`state_dict` (any version)."""
        state = _upgraded(state)
        saved = dict(state["config"])
        saved["hidden"] = tuple(saved["hidden"])
        saved["adam_betas"] = tuple(saved["adam_betas"])
        saved["kernel"] = self.config.kernel  # a state may be trained on with either kernel
        if PerceptionConfig(**saved) != self.config:
            raise ConfigError("the saved classifier bank was built with another PerceptionConfig")
        k = int(state["n_classes"])
        if isinstance(self._model, HeldInputs):
            self._model = self._model.inner
        self._model.load_state_dict(state["model"])
        held = state.get("held_inputs")
        if held is not None:  # a state saved before copies marks its first n_held classes
            carried = held.get("carried", np.arange(k) < int(held.get("n_held", 0)))
            self._model = HeldInputs(
                self._model,
                np.asarray(held["held"], dtype=bool),
                np.asarray(held["values"], dtype=np.float32),
                np.asarray(carried, dtype=bool),
            )
        if len(self._model) != k:
            raise ConfigError("the saved classifier bank's model holds another number of classes")
        self._k = 0
        self._capacity = 0
        self._grow(max(_MIN_CAPACITY, k))
        self._k = k
        self._buf_x[:k] = np.asarray(state["buffer_x"], dtype=np.float32)
        self._buf_y[:k] = np.asarray(state["buffer_y"], dtype=np.float32)
        self._buf_n[:k] = np.asarray(state["buffer_n"])
        self._buf_head[:k] = np.asarray(state["buffer_head"])
        self._has_points[:k] = np.asarray(state["has_points"])
        self._has_antipoints[:k] = np.asarray(state["has_antipoints"])
        self._hist_size[:k] = np.asarray(state["history_sizes"])
        self._histories = [
            deque((bool(b) for b in h), maxlen=int(n))
            for h, n in zip(state["histories"], self._hist_size[:k], strict=True)
        ]
        self._hist_sum[:k] = [sum(h) for h in self._histories]
        self._confidence = None
        held = self._buf_y[:k] > 0.5
        valid = np.arange(self.config.buffer_size)[None, :] < self._buf_n[:k, None]
        self._n_points[:k] = (held & valid).sum(axis=1)
        self.seed = int(state["seed"])
        self._generator = torch.Generator()
        self._generator.set_state(state["generator"])
        self._class_seeds = [int(s) for s in state["class_seeds"]]
        self._pending = {int(j) for j in state["pending"]}
        self._stores = []
        for j in range(k):
            store = PointStore(self.config.point_store, self.config.input_dim)
            if "point_stores" in state:
                saved_points = np.asarray(state["point_stores"][j], dtype=np.float32)
            else:  # a state of version 2 kept no store: start it from the FIFO's points
                fifo = self._buf_x[j, : int(self._buf_n[j])]
                saved_points = fifo[self._buf_y[j, : int(self._buf_n[j])] > 0.5]
            for point in saved_points:
                store.add(point)
            self._stores.append(store)
        for j in range(k):
            self._update_rule(j)
        self._logit_cache = []
        self._version += 1


class PointStore:
    """Every point one class stored since it was created, up to a capacity, then the newest.

    The reference's containment test sends every stored point of the contained
    class (its point store holds 15,000); the FIFO keeps only the last 400
    samples for training. Grows by doubling, so adding a point is amortised O(1).
    """

    def __init__(self, capacity: int, dim: int) -> None:
        self.capacity = int(capacity)
        self._data = np.zeros((min(64, self.capacity), dim), dtype=np.float32)
        self._added = 0  # points ever added

    def __len__(self) -> int:
        return min(self._added, self.capacity)

    def add(self, point: np.ndarray) -> None:
        """Keep one point (the oldest goes once the store is full)."""
        n = self._added
        if n < self.capacity and n == self._data.shape[0]:
            grown = np.zeros((min(2 * n, self.capacity), self._data.shape[1]), np.float32)
            grown[:n] = self._data
            self._data = grown
        self._data[n % self.capacity] = point
        self._added += 1

    def points(self) -> np.ndarray:
        """The kept points, oldest first: (n, D) float32."""
        n = len(self)
        if self._added <= self.capacity:
            return self._data[:n]
        head = self._added % self.capacity
        return np.concatenate([self._data[head:], self._data[:head]])


def _upgraded(state: dict[str, Any]) -> dict[str, Any]:
    """``state`` in the current layout: version 1 (the torch MLP's keys at the top) is moved;
    version 2 had no point stores (they start from the FIFO's points)."""
    version = state.get("version")
    if version == 1:
        state = dict(state)
        model = {"n_classes": state["n_classes"]}
        for key in _V1_MODEL_KEYS:
            model[key] = state.pop(key)
        state["model"] = model
    elif version not in (2, _STATE_VERSION):
        raise ConfigError(f"unknown classifier bank state version {version!r}")
    return state
