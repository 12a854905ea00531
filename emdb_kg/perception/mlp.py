"""The stacked torch MLP, the default model: the networks of all classes in one set of tensors.

The classifier of the paper's section 3: an MLP of 128-64-32 ReLU units and a
sigmoid output, trained with binary cross-entropy and Adam on the class's FIFO.
:class:`TorchMLP` is the default model of a
:class:`~emdb_kg.perception.bank.ClassifierBank` (``PerceptionConfig.model =
"torch-mlp"``): the weights of all K classes are stacked, so the cognitive loop
evaluates all of them with one batched forward per iteration and trains the
classes that need it in one batched step.

What is taken from the reference (GII/emdb_cognitive_nodes_gii, ``space.py``
``ANNSpace``), and why:

* **Training**: 50 epochs, batch 50, Adam with Keras' defaults (learning rate
  1e-3, betas 0.9/0.999, epsilon 1e-7), Glorot-uniform weights and zero biases
  (Keras' ``Dense`` defaults), class weights ``N / (2 n_c)`` over the FIFO (1.0
  for an absent class), the order reshuffled every epoch, the last partial batch
  kept. The loss is computed from the logit (numerically stable; Keras clips
  probabilities instead), and a batch's loss is the weighted sum over its
  samples divided by the batch's size, as Keras does with class weights.

Every class owns a ``torch.Generator`` seeded when it is added, which draws its
initial weights and its epoch shuffles; so a class trains exactly as it would
alone, and independently of the order in which classes were added.

Exactness and speed. A class among others gives the same bits as alone, batched
or not: the batches of one training step are contiguous per class, the
one-unit output layer is a multiply-and-sum (bmm picks its kernel for such thin
matrices by the batch count), and the sigmoid is padded so that SIMD and
scalar ``exp`` never mix (:func:`_sigmoid`). The model's operations run on one
torch thread (its tensors are far too small to gain from more, and waiting
OpenMP threads on a busy machine cost orders of magnitude) and training
flushes denormal floats (late gradients and Adam moments fall below 1e-38,
where x86 arithmetic is ~15 times slower); both settings are restored after.
Gradients are written by hand (four layers, no autograd graph) and Adam is
torch's fused CPU kernel, one tensor per class so each keeps its own step
count; ``tests/test_perception.py`` checks both against autograd and
``torch.optim.Adam``. The steps of one training event run in
:class:`_AdamRun`, which a faster kernel can replace given the same inputs.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from emdb_kg.perception import fused
from emdb_kg.perception.config import PerceptionConfig
from emdb_kg.perception.model import grown

__all__ = ["TorchMLP", "epoch_orders"]

_DTYPE = torch.float32
_MIN_CAPACITY = 4
# States per chunk of a batched evaluation: bounds memory (K x 128 x 128
# floats of hidden activations) and, being fixed, keeps a state's chunk
# independent of how many classes are evaluated (measured: 64 to 655 states
# per chunk run at the same ~80 GFLOP/s).
_CHUNK_STATES = 128
# Steps of one training event whose samples are gathered at a time.
_TRAIN_CHUNK_STEPS = 64
# Elementwise transcendental functions are padded to a multiple of this (see _sigmoid).
_LANES = 64


@dataclass(frozen=True)
class _Layout:
    """Where each weight and bias of one class sits in its flat parameter row."""

    shapes: tuple[tuple[int, int], ...]  # [W1, b1, W2, b2, ...]; a bias is (1, fan_out)
    offsets: tuple[int, ...] = field(init=False)
    size: int = field(init=False)

    def __post_init__(self) -> None:
        offsets = [0]
        for rows, cols in self.shapes:
            offsets.append(offsets[-1] + rows * cols)
        object.__setattr__(self, "offsets", tuple(offsets))
        object.__setattr__(self, "size", offsets[-1])

    def views(self, flat: torch.Tensor) -> list[torch.Tensor]:
        """Per-layer (k, rows, cols) views on the rows of a (k, size) tensor."""
        k = flat.shape[0]
        return [
            flat[:, self.offsets[i] : self.offsets[i + 1]].view(k, rows, cols)
            for i, (rows, cols) in enumerate(self.shapes)
        ]


def _logits(params: Sequence[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """The networks' pre-sigmoid outputs: params ``[W1, b1, ...]`` of k classes, x (k, B, D).

    Returns (k, B). The one-unit output layer is a multiply-and-sum rather than
    a bmm: for such thin matrices bmm picks its kernel by the batch count, and
    a class must give the same bits alone as among K others.
    """
    h = x
    last = len(params) // 2 - 1
    for i in range(last):
        h = torch.baddbmm(params[2 * i + 1], h, params[2 * i]).relu_()
    w_out = params[2 * last].transpose(1, 2)  # (k, 1, fan_in)
    return torch.mul(h, w_out).sum(2).add_(params[2 * last + 1][:, :, 0])


def _sigmoid(z: torch.Tensor) -> torch.Tensor:
    """The logistic function, computed so that an element's value never depends on its neighbours.

    torch evaluates ``exp`` with SIMD code in blocks of vector width and with
    scalar code on the remainder, and the two differ in the last bit. Padding
    the flat tensor to a multiple of 64 sends every element through the SIMD
    path, so a class trains to the same bits alone or among others. (It costs
    ~6 µs a call; evaluation skips it and compares thresholds on logits.)
    """
    n = z.numel()
    buf = torch.zeros(-(-n // _LANES) * _LANES, dtype=z.dtype)
    buf[:n] = z.reshape(-1)
    return buf.sigmoid_()[:n].view(z.shape)


@contextmanager
def _one_thread() -> Iterator[None]:
    """Run torch on one thread inside the block, then restore the previous count.

    The model's tensors are tiny (a 50 x 128 batch, a 46 KB network): more
    threads gain nothing, and on a busy machine OpenMP's threads waiting for
    each other slow one training event from ~70 ms to ~12 s (measured on the
    2-core target machines). Setting the count costs well under a microsecond.
    """
    threads = torch.get_num_threads()
    if threads != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if threads != 1:
            torch.set_num_threads(threads)


@contextmanager
def _flushing_denormals() -> Iterator[None]:
    """Flush denormal floats to zero inside the block, then restore the previous mode.

    Late in training many gradients and Adam moments of well-classified
    samples fall below 1e-38, and arithmetic on such denormal floats is about
    15 times slower on x86; flushing them changes nothing of meaning (Adam's
    epsilon is 1e-7). torch has no getter for the mode, so it is probed.
    """
    was_on = bool((torch.tensor([1.1754944e-38]) * 0.5).item() == 0.0)
    if not was_on:
        torch.set_flush_denormal(True)
    try:
        yield
    finally:
        if not was_on:
            torch.set_flush_denormal(False)


def epoch_orders(generator: torch.Generator, epochs: int, n: int) -> torch.Tensor:
    """The sample order of every epoch of one training event: (epochs, n) int64.

    One call draws all epochs' permutations from the class's generator; the
    batches of an epoch are consecutive slices of its row (the last one may be
    short), as in Keras' ``fit(shuffle=True)``.
    """
    keys = torch.rand((epochs, n), generator=generator)
    return torch.from_numpy(_argsort_rows(keys))


def _argsort_rows(keys: torch.Tensor) -> np.ndarray:
    """``keys.argsort(dim=1)`` of uniform keys in [0, 1), exactly, at a fraction of its time.

    A non-negative float32 orders like its bit pattern, so ``bits << shift | index`` is
    a unique int64 per key whose sort (numpy's, vectorised) gives the keys' order.
    Keys that are equal (about one row in 200 at n = 400) have an order that only
    torch's own unstable sort defines, so such rows are sorted by torch itself.
    """
    n = keys.shape[1]
    shift = max(1, (n - 1).bit_length())
    bits = keys.numpy().view(np.int32).astype(np.int64)
    packed = np.sort((bits << shift) | np.arange(n, dtype=np.int64), axis=1)
    order = packed & ((1 << shift) - 1)
    ordered = packed >> shift
    tied = np.flatnonzero((ordered[:, 1:] == ordered[:, :-1]).any(axis=1))
    if tied.size:
        order[tied] = keys[torch.from_numpy(tied)].argsort(dim=1).numpy()
    return order


def _glorot(generator: torch.Generator, fan_in: int, fan_out: int) -> torch.Tensor:
    """Glorot-uniform weights (Keras' ``Dense`` default, which the reference uses)."""
    limit = math.sqrt(6.0 / (fan_in + fan_out))
    return (torch.rand((fan_in, fan_out), generator=generator, dtype=_DTYPE) * 2 - 1) * limit


class _AdamRun:
    """One training event of k classes: manual backprop and a per-class fused Adam.

    Parameters, Adam moments and step counts are (k, P) / (k,) tensors whose
    rows are the classes, sorted so that the classes still training at any
    step form a prefix (``live``). Every per-step list of views depends only
    on ``live`` and is built once per value of it, which keeps the Python work
    of a step to the ~30 tensor operations of the step itself.
    """

    def __init__(
        self,
        config: PerceptionConfig,
        layout: _Layout,
        flat: torch.Tensor,
        m: torch.Tensor,
        v: torch.Tensor,
        steps: torch.Tensor,
    ) -> None:
        self.config = config
        self.flat, self.m, self.v, self.steps = flat, m, v, steps
        self.params = layout.views(flat)
        k = flat.shape[0]
        # gradients: contiguous per layer, then gathered into one (k, P) row per class
        self.grads = [torch.zeros((k, r, c), dtype=_DTYPE) for r, c in layout.shapes]
        self.grad_flat = torch.zeros_like(flat)
        self.n_layers = len(layout.shapes) // 2
        self._live = -1
        self._plan: tuple[Any, ...] = ()

    def _plan_for(self, live: int) -> tuple[Any, ...]:
        """The views a step over the first ``live`` classes uses."""
        if live != self._live:
            p = [t[:live] for t in self.params]
            g = [t[:live] for t in self.grads]
            back = [p[2 * i].transpose(1, 2) for i in range(self.n_layers)]
            g_rows = [t.view(live, -1) for t in g]
            fan_in = self.grads[-2].shape[1]
            g_out = g[-2].view(live, 1, fan_in)  # the output layer's (fan_in, 1) weights, as a row
            rows = (
                [self.flat[j] for j in range(live)],
                [self.grad_flat[j] for j in range(live)],
                [self.m[j] for j in range(live)],
                [self.v[j] for j in range(live)],
                [self.steps[j : j + 1].view(()) for j in range(live)],
            )
            self._plan = (p, g, back, g_rows, g_out, self.grad_flat[:live], self.steps[:live], rows)
            self._live = live
        return self._plan

    def run(
        self,
        buf_x: torch.Tensor,
        buf_y: torch.Tensor,
        slot_of: torch.Tensor,
        weight: torch.Tensor,
        total: list[int],
    ) -> None:
        """Run every step of the schedule (``slot_of``/``weight``: (k, steps, B))."""
        cfg = self.config
        beta1, beta2 = cfg.adam_betas
        last = self.n_layers - 1
        steps, batch = slot_of.shape[1], slot_of.shape[2]
        dim = buf_x.shape[2]
        threshold_backward = torch.ops.aten.threshold_backward
        with torch.no_grad():
            for start in range(0, steps, _TRAIN_CHUNK_STEPS):
                stop = min(steps, start + _TRAIN_CHUNK_STEPS)
                live = sum(1 for t in total if t > start)
                slots = slot_of[:live, start:stop].reshape(live, -1)
                # step-major and contiguous, so each step's batch is a contiguous
                # (live, B, D) block: bmm takes another kernel for strided batches
                xs = torch.gather(buf_x[:live], 1, slots[..., None].expand(-1, -1, dim))
                xs = xs.view(live, stop - start, batch, dim).transpose(0, 1).contiguous()
                ys = torch.gather(buf_y[:live], 1, slots).view(live, stop - start, batch, 1)
                ys = ys.transpose(0, 1).contiguous()
                ws = weight[:live, start:stop, :, None].transpose(0, 1).contiguous()
                for s in range(start, stop):
                    while total[live - 1] <= s:
                        live -= 1
                    p, g, back, g_rows, g_out, grad_flat, step_count, rows = self._plan_for(live)
                    j = s - start
                    x, y, w = xs[j, :live], ys[j, :live], ws[j, :live]
                    hs = [x]
                    h = x
                    for i in range(last):
                        h = torch.baddbmm(p[2 * i + 1], h, p[2 * i]).relu_()
                        hs.append(h)
                    # The output layer (one unit) as multiply-and-sum, not bmm: bmm
                    # picks its kernel by the batch count for such thin matrices, and
                    # a class must train bit for bit as it would alone.
                    z = torch.mul(h, back[last]).sum(2, keepdim=True).add_(p[-1])
                    # d(weighted BCE)/d(logit) = w (sigmoid(logit) - y)
                    dz = _sigmoid(z).sub_(y).mul_(w)
                    torch.sum(torch.mul(h, dz), dim=1, keepdim=True, out=g_out)
                    torch.sum(dz, dim=1, keepdim=True, out=g[-1])
                    dz = threshold_backward(torch.bmm(dz, back[last]), h, 0)
                    for i in range(last - 1, -1, -1):
                        torch.bmm(hs[i].transpose(1, 2), dz, out=g[2 * i])
                        torch.sum(dz, dim=1, keepdim=True, out=g[2 * i + 1])
                        if i:
                            dz = threshold_backward(torch.bmm(dz, back[i]), hs[i], 0)
                    torch.cat(g_rows, dim=1, out=grad_flat)
                    step_count.add_(1)
                    torch._fused_adam_(
                        rows[0],
                        rows[1],
                        rows[2],
                        rows[3],
                        [],
                        rows[4],
                        lr=cfg.learning_rate,
                        beta1=beta1,
                        beta2=beta2,
                        weight_decay=0.0,
                        eps=cfg.adam_eps,
                        amsgrad=False,
                        maximize=False,
                    )


class TorchMLP:
    """The networks of all classes of a bank, their weights stacked for batched use.

    Args:
        config: the widths and the training constants.

    Storage: layer ``i``'s weights of all classes are one float32 tensor of
    shape (capacity, fan_in, fan_out) (biases (capacity, 1, fan_out)); the
    capacity doubles when full, so adding a class costs amortised O(1) copies.
    Adam's moments are (capacity, P) rows of P parameters per class, with a
    step count per class, so a class trained in a batch with others follows
    exactly the updates it would get alone.
    """

    def __init__(self, config: PerceptionConfig) -> None:
        self.config = config
        shapes: list[tuple[int, int]] = []
        for fan_in, fan_out in itertools.pairwise(config.layer_dims):
            shapes += [(fan_in, fan_out), (1, fan_out)]
        self._layout = _Layout(tuple(shapes))
        self._k = 0
        self._capacity = 0
        self._layers: list[torch.Tensor] = []
        self._adam_m = torch.zeros(0, self._layout.size, dtype=_DTYPE)
        self._adam_v = torch.zeros(0, self._layout.size, dtype=_DTYPE)
        self._adam_steps = torch.zeros(0, dtype=_DTYPE)
        self._generators: list[torch.Generator] = []
        self._views: list[torch.Tensor] | None = None
        self._fused_forward = fused.use_fused(config.kernel) and fused.FusedLogits.fits(
            config.layer_dims
        )
        self._forward: fused.FusedLogits | None = None
        self._fused_training = fused.use_fused(config.kernel) and fused.trains(config.layer_dims)
        self._stacks: fused.Stacks | None = None  # the kernel's view of the storage

    def __len__(self) -> int:
        """The number of classes K."""
        return self._k

    def _grow(self, capacity: int) -> None:
        """Reallocate every per-class tensor to ``capacity`` rows, keeping the first K."""
        k = self._k
        if not self._layers:
            self._layers = [torch.zeros(0, r, c, dtype=_DTYPE) for r, c in self._layout.shapes]
        self._layers = [grown(t, capacity, k) for t in self._layers]
        self._adam_m, self._adam_v = (
            grown(self._adam_m, capacity, k),
            grown(self._adam_v, capacity, k),
        )
        self._adam_steps = grown(self._adam_steps, capacity, k)
        self._capacity = capacity
        self._views = None
        self._forward = None  # it reads the old tensors
        self._stacks = None  # so do these

    def add_class(self, seed: int) -> int:
        """Add a class with Glorot-uniform weights and zero biases drawn from ``seed``."""
        if self._k == self._capacity:
            self._grow(max(_MIN_CAPACITY, 2 * self._capacity))
        k = self._k
        generator = torch.Generator().manual_seed(int(seed))
        for i, (rows, cols) in enumerate(self._layout.shapes):
            if i % 2 == 0:
                self._layers[i][k] = _glorot(generator, rows, cols)
            else:
                self._layers[i][k] = 0.0
        self._adam_m[k] = 0.0
        self._adam_v[k] = 0.0
        self._adam_steps[k] = 0.0
        self._generators.append(generator)
        self._k += 1
        self._views = None
        return k

    def copy_class(self, k: int) -> int:
        """Add a class that is class k as it is now: its weights, Adam moments and step count,
        and its generator's state."""
        if self._k == self._capacity:
            self._grow(max(_MIN_CAPACITY, 2 * self._capacity))
        j = self._k
        for t in self._layers:
            t[j] = t[k]
        self._adam_m[j] = self._adam_m[k]
        self._adam_v[j] = self._adam_v[k]
        self._adam_steps[j] = self._adam_steps[k]
        generator = torch.Generator()
        generator.set_state(self._generators[k].get_state())
        self._generators.append(generator)
        self._k += 1
        self._views = None
        return j

    def _active_views(self) -> list[torch.Tensor]:
        """The first-K views of every layer tensor, cached until the model grows."""
        if self._views is None:
            self._views = [t[: self._k] for t in self._layers]
        return self._views

    # ------------------------------------------------------------ evaluation

    def logits(self, states: np.ndarray, indices: np.ndarray | None = None) -> np.ndarray:
        """The networks' logits (K or len(indices), B) at ``states`` (B, D): with the fused
        kernel in one native call, else through torch in chunks of a fixed number of
        states (see ``_CHUNK_STATES``). Through torch, a class keeps its bits among others
        where its weight blocks are whole 64-byte lines (the paper's widths are): MKL may
        round a block that starts elsewhere in a line differently."""
        if self._forward is None and self._fused_forward:
            self._forward = fused.FusedLogits(self.config.layer_dims, self._layers)
        if self._forward is not None:
            return self._forward(states, self._k, indices)
        x = torch.from_numpy(states)
        threads = torch.get_num_threads()  # _one_thread, inlined: the loop's hot path
        if threads != 1:
            torch.set_num_threads(1)
        try:
            with torch.inference_mode():
                if indices is None:
                    params = self._active_views()
                elif len(indices) == 1:
                    k = int(indices[0])
                    params = [t[k : k + 1] for t in self._layers]
                else:
                    idx = torch.from_numpy(np.ascontiguousarray(indices, dtype=np.int64))
                    params = [t.index_select(0, idx) for t in self._layers]
                n, b = params[0].shape[0], x.shape[0]
                if 0 < b <= _CHUNK_STATES and n:
                    out = _logits(params, x.expand(n, -1, -1))
                else:
                    out = torch.empty((n, b), dtype=_DTYPE)
                    if n:
                        for start in range(0, b, _CHUNK_STATES):
                            part = x[start : start + _CHUNK_STATES]
                            out[:, start : start + part.shape[0]] = _logits(
                                params, part.expand(n, -1, -1)
                            )
        finally:
            if threads != 1:
                torch.set_num_threads(threads)
        return out.numpy()

    # ------------------------------------------------------------ training

    def train(
        self, classes: Sequence[int], xs: np.ndarray, ys: np.ndarray, counts: np.ndarray
    ) -> None:
        """One training event of ``classes``, each exactly as if it were trained alone.

        Each class runs ``epochs`` epochs over its FIFO in mini-batches of
        ``batch_size`` (class-balanced BCE, Adam): its parameters, Adam moments
        and step count change as they would alone. Classes with fewer samples
        take fewer steps; the batch shrinks as they finish.
        """
        picked = [int(k) for k in classes]
        held = [int(n) for n in counts]
        if self._fused_training:
            # in place on the stacks, one class after another (the kernel sets its own
            # float mode and runs on this thread)
            slot_of, weight, total = self._schedule(picked, ys, held)
            fused.train_event(
                self.config,
                self._kernel_stacks(),
                np.array(picked, dtype=np.int64),
                torch.from_numpy(xs),
                torch.from_numpy(ys),
                slot_of,
                weight,
                total,
            )
            return
        with _one_thread(), _flushing_denormals():
            self._train(picked, torch.from_numpy(xs), torch.from_numpy(ys), held)

    def _kernel_stacks(self) -> fused.Stacks:
        """The storage as the fused kernel reads it, taken once per allocation."""
        if self._stacks is None:
            views = self._layout.views
            self._stacks = fused.Stacks(
                self.config.layer_dims,
                self._layers,
                views(self._adam_m),
                views(self._adam_v),
                self._adam_steps,
            )
        return self._stacks

    def _schedule(
        self, classes: list[int], labels_of: np.ndarray, held: list[int]
    ) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """The schedule of one event: for each class and step, B slots into its FIFO and
        their loss weights (k, steps, B), and each class's number of steps.

        Padding past a FIFO's last sample keeps slot 0 and weight 0. Each class draws its
        epochs' orders from its own generator, so its schedule is the same whatever
        classes it trains with and in whichever order.
        """
        cfg = self.config
        batch, epochs = cfg.batch_size, cfg.epochs
        n_batches = [math.ceil(n / batch) for n in held]
        total = [epochs * nb for nb in n_batches]
        kk, steps = len(classes), max(total, default=0)
        slot_of = np.zeros((kk, steps, batch), dtype=np.int64)
        weight = np.zeros((kk, steps, batch), dtype=np.float32)
        if steps == 0:  # nothing to train: no generator draws either
            return slot_of, weight, total
        for j, k in enumerate(classes):
            n, nb = held[j], n_batches[j]
            orders = epoch_orders(self._generators[k], epochs, n).numpy()
            labels = labels_of[j, :n]
            n1 = int(labels.sum())
            n0 = n - n1
            if cfg.class_balanced:
                w1 = n / (2.0 * n1) if n1 else 1.0
                w0 = n / (2.0 * n0) if n0 else 1.0
            else:
                w1 = w0 = 1.0
            # each sample's weight over the size of the batch it falls in, by position
            sizes = np.minimum(batch, n - np.arange(n) // batch * batch).astype(np.float32)
            w = np.where(labels > 0.5, np.float32(w1), np.float32(w0))[orders] / sizes
            slot_of[j, : total[j]].reshape(epochs, nb * batch)[:, :n] = orders
            weight[j, : total[j]].reshape(epochs, nb * batch)[:, :n] = w
        return slot_of, weight, total

    def _train(
        self, classes: list[int], xs: torch.Tensor, ys: torch.Tensor, held: list[int]
    ) -> None:
        """The event through torch (``_AdamRun``): the classes sorted longest first, so
        that those still training at any step are a prefix, on gathered copies of their
        parameters."""
        batch = self.config.batch_size
        n_batches = [math.ceil(n / batch) for n in held]
        order = sorted(range(len(classes)), key=lambda j: (-n_batches[j], classes[j]))
        classes = [classes[j] for j in order]
        held = [held[j] for j in order]
        if not classes or held[0] == 0:  # nothing to train
            return
        idx = torch.as_tensor(classes)
        rows = torch.as_tensor(order)
        buf_x = xs.index_select(0, rows)
        buf_y = ys.index_select(0, rows)
        slot_of, weight, total = self._schedule(classes, buf_y.numpy(), held)
        flat = torch.cat(
            [t.index_select(0, idx).reshape(len(classes), -1) for t in self._layers], dim=1
        )
        m = self._adam_m.index_select(0, idx)
        v = self._adam_v.index_select(0, idx)
        step_count = self._adam_steps.index_select(0, idx)
        _AdamRun(self.config, self._layout, flat, m, v, step_count).run(
            buf_x, buf_y, torch.from_numpy(slot_of), torch.from_numpy(weight), total
        )
        params = self._layout.views(flat)
        for i, t in enumerate(self._layers):
            t.index_copy_(0, idx, params[i])
        self._adam_m.index_copy_(0, idx, m)
        self._adam_v.index_copy_(0, idx, v)
        self._adam_steps.index_copy_(0, idx, step_count)

    # ------------------------------------------------------------ weights and state

    def class_parameters(self, k: int) -> list[torch.Tensor]:
        """Copies of class k's ``[W1, b1, W2, b2, ...]``; W is (fan_in, fan_out), b (fan_out,)."""
        return [t[k].clone() if i % 2 == 0 else t[k, 0].clone() for i, t in enumerate(self._layers)]

    def state_dict(self) -> dict[str, Any]:
        """Weights, Adam moments and step counts, and every class's generator state."""
        k = self._k
        return {
            "n_classes": k,
            "layers": [t[:k].clone() for t in self._layers],
            "adam_m": self._adam_m[:k].clone(),
            "adam_v": self._adam_v[:k].clone(),
            "adam_steps": self._adam_steps[:k].clone(),
            "class_generators": [g.get_state() for g in self._generators],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Replace the whole state with one from :meth:`state_dict`."""
        k = int(state["n_classes"])
        self._k = 0
        self._capacity = 0
        self._layers = []
        self._grow(max(_MIN_CAPACITY, k))
        self._k = k
        for t, saved in zip(self._layers, state["layers"], strict=True):
            t[:k] = saved
        self._adam_m[:k] = state["adam_m"]
        self._adam_v[:k] = state["adam_v"]
        self._adam_steps[:k] = state["adam_steps"]
        self._generators = []
        for g_state in state["class_generators"]:
            g = torch.Generator()
            g.set_state(g_state)
            self._generators.append(g)
        self._views = None
