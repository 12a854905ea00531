"""One training event of the classifier bank as one native call.

:class:`emdb_kg.perception.mlp._AdamRun` runs a training event as ~40 small torch
calls per Adam step; their dispatch makes a step cost 150-400 µs, several
times its arithmetic (~3.4 MFLOP for a batch of 50 through 10-128-64-32-1,
~30 µs at this machine's rate for such shapes; ``bench/train_bench.py``).
:func:`train_event` runs the same event, with the same mechanism, in one
call into a small C++ kernel (``fused.cpp`` beside this file), in place on the
bank's own per-layer storage (:class:`Stacks`), so an event copies no
parameters in or out; :class:`FusedAdamRun` is the same call on flat rows, with
``_AdamRun``'s interface, which the tests compare:

* the same schedule, built outside the kernel by ``ClassifierBank._train``:
  per class and step the FIFO slots of the batch and their loss weights
  (``slot_of``, ``weight``; a weight of 0 marks padding, which contributes
  exactly nothing to any gradient) and the number of steps each class takes
  (``total``), so epochs, batch orders, class weights and the classes that
  finish early are those of the reference;
* the same network and loss: ReLU layers, a one-unit output, the gradient
  of the weighted BCE taken from the logit, ``w (sigmoid(z) - y)``, and the
  same hand-written backward pass;
* Adam as torch's fused CPU kernel computes it (bias corrections in double,
  ``lerp`` as an FMA, every constant rounded to float as torch rounds it; the
  moments bit for bit), one step count per class; only the step's two
  divisions, which bound it, are products here (by ``1 / sqrt(1 - beta2^t)``
  and, with AVX-512, by a Newton-refined reciprocal estimate), each within
  about an ulp of torch's quotient.

Only rounding differs from the reference (another summation order in the
matrix products, FMAs, libm's ``expf``, Adam's step within a few ulps);
``tests/test_fused_training.py`` bounds the difference, and shows
why over a whole event some classes part from the reference all the same
(training is chaotic: one ulp of input parts the reference from itself as
often). So a run's trial series can differ from one trained by the
reference from the first class that parts on; the same machine gives the
same series. Each class
is trained start to finish on its own on one thread, so the same inputs give
the same bits, and a class gives the same bits alone as among others.

The kernel is compiled on first use with the machine's C++ compiler (``$CXX``,
else ``g++``, ``c++``, ``clang++``; about two seconds) for the host CPU
(``-march=native``), at its vector width (16 floats with AVX-512, 8 with AVX2,
4 elsewhere) with register blocks sized for its register file, and cached under
``$EMDB_KG_CACHE_DIR`` (default ``~/.cache/emdb_kg``) by a key of the source,
the compiler's version, the flags and the CPU, so a shared home directory never
serves one CPU's build to another. Without a working compiler the bank keeps the
reference kernel and says so once with a warning.

``PerceptionConfig.kernel`` chooses it (``"fused"``, the default, or
``"reference"``).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import itertools
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from emdb_kg.perception.config import PerceptionConfig
    from emdb_kg.perception.mlp import _Layout

__all__ = [
    "KERNELS",
    "FusedAdamRun",
    "FusedLogits",
    "Stacks",
    "available",
    "library",
    "train_event",
    "trains",
    "use_fused",
]

KERNELS = ("fused", "reference")
"""The training kernels ``PerceptionConfig.kernel`` names."""

MAX_LAYERS = 32
"""Weight layers the kernel takes (``kMaxLayers``); deeper networks train with the reference."""

_SOURCE_NAME = "fused.cpp"
_COMPILERS = ("g++", "c++", "clang++")
_FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-ffp-contract=fast", "-shared", "-fPIC")
"""``-fno-math-errno`` lets sqrt vectorise; contraction into FMAs is wanted in the
matrix products, and Adam's moments are written as the explicit FMAs torch computes."""


def _flags() -> list[str]:
    flags = list(_FLAGS)
    if platform.machine() in {"x86_64", "AMD64"}:
        # GCC's tuning for AVX-512 CPUs prefers 256-bit vectors in loops it vectorises
        # itself; the kernel's explicit vectors are 512-bit anyway.
        flags.append("-mprefer-vector-width=512")
    return flags


def _source() -> bytes:
    return resources.files("emdb_kg.perception").joinpath(_SOURCE_NAME).read_bytes()


def _compiler() -> str | None:
    wanted = os.environ.get("CXX")
    for name in ((wanted,) if wanted else ()) + _COMPILERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def _cpu_identity() -> str:
    """What ``-march=native`` depends on: the CPU's model and feature flags."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return platform.processor() or platform.machine()
    keep = [
        line
        for line in text.splitlines()
        if line.split(":")[0].strip() in {"model name", "flags", "Features", "CPU part"}
    ]
    return "\n".join(sorted(set(keep)))


def _cache_dir() -> Path:
    configured = os.environ.get("EMDB_KG_CACHE_DIR")
    if configured:
        return Path(configured)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "emdb_kg"


def _build(compiler: str, source: bytes, target: Path) -> None:
    """Compile ``source`` to the shared library ``target``, atomically (a temp file, renamed)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        src = Path(tmp) / _SOURCE_NAME
        src.write_bytes(source)
        out = Path(tmp) / target.name
        subprocess.run(
            [compiler, *_flags(), "-o", str(out), str(src)],
            check=True,
            capture_output=True,
            text=True,
        )
        os.replace(out, target)


@functools.cache
def library() -> ctypes.CDLL | None:
    """The compiled kernel, built and cached on first use; None (with a warning) if it cannot be."""
    try:
        compiler = _compiler()
        if compiler is None:
            raise RuntimeError("no C++ compiler found (set CXX, or install g++)")
        source = _source()
        version = subprocess.run(
            [compiler, "--version"], check=True, capture_output=True, text=True
        ).stdout
        key = hashlib.sha256(
            b"\0".join(
                [
                    source,
                    version.encode(),
                    " ".join(_flags()).encode(),
                    platform.machine().encode(),
                    _cpu_identity().encode(),
                ]
            )
        ).hexdigest()[:20]
        target = _cache_dir() / f"fused_training-{key}.so"
        if not target.exists():
            _build(compiler, source, target)
        lib = ctypes.CDLL(str(target))
    except (OSError, RuntimeError, subprocess.CalledProcessError) as exc:
        detail = getattr(exc, "stderr", "") or ""
        reason = f"{exc}: {detail[-500:]}" if detail else str(exc)
        warnings.warn(
            f"the fused training kernel is unavailable ({reason}); training uses the reference",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    fn = lib.emdb_train_event
    ptr, i64 = ctypes.c_void_p, ctypes.c_int64
    # n_layers, dims, k, classes, par/m/v (addresses, strides), steps, buf_x, buf_y,
    # buf_size, slot_of, weight, n_steps, batch, total, lr, beta1, beta2, eps
    fn.argtypes = [
        *(ctypes.c_int, ptr, i64, ptr, ptr, ptr, ptr, ptr, ptr, ptr, ptr, ptr, ptr, i64),
        *(ptr, ptr, i64, i64, ptr),
        *(ctypes.c_double,) * 4,
    ]
    fn.restype = ctypes.c_int
    # n_layers, dims, layers (addresses), k, classes, S, x, out
    lib.emdb_logits.argtypes = [ctypes.c_int, ptr, ptr, i64, ptr, i64, ptr, ptr]
    lib.emdb_logits.restype = ctypes.c_int
    return lib


def available() -> bool:
    """Whether the compiled kernel can be used on this machine (compiling it if needed)."""
    return library() is not None


def use_fused(kernel: str) -> bool:
    """Whether a bank configured for ``kernel`` trains with :class:`FusedAdamRun`: it asks
    for it and the kernel could be built here."""
    if kernel not in KERNELS:
        raise ValueError(f"the training kernel must be one of {', '.join(KERNELS)}: {kernel!r}")
    return kernel == "fused" and available()


def _ptr(t: torch.Tensor, dtype: torch.dtype, name: str) -> ctypes.c_void_p:
    if t.dtype != dtype or not t.is_contiguous() or t.device.type != "cpu":
        raise ValueError(f"{name} must be a contiguous CPU {dtype} tensor")
    return ctypes.c_void_p(t.data_ptr())


class FusedLogits:
    """The bank's batched forward as one native call (``emdb_logits`` in ``fused.cpp``).

    Reads the per-layer tensors of the bank (``layers``: ``[W1, b1, ...]``,
    (capacity, fan_in, fan_out) and (capacity, 1, fan_out), contiguous) in
    place; each class is evaluated on its own, so its logits are the same bits
    alone as among others. A forward through torch costs ~5 calls per layer and
    grows with the classes by its dispatch; this one costs one call and the
    arithmetic. Used only where every hidden width is a multiple of 16
    (:meth:`fits`); it rounds otherwise than torch's ``baddbmm`` (the same
    kernel as the training's, so inference and training agree with each other).
    """

    def __init__(self, dims: Sequence[int], layers: Sequence[torch.Tensor]) -> None:
        self.dims = np.array(dims, dtype=np.int64)
        for t in layers:
            _ptr(t, torch.float32, "a layer")
        self._layers = layers  # kept alive: the addresses below point into them
        self._addresses = np.array([t.data_ptr() for t in layers], dtype=np.int64)
        self._lib = library()
        self._fixed = (self.dims.ctypes.data, self._addresses.ctypes.data)  # kept by self

    @staticmethod
    def fits(dims: Sequence[int]) -> bool:
        """Whether a network of these widths can be evaluated here."""
        return len(dims) - 1 <= MAX_LAYERS and all(d % 16 == 0 for d in dims[1:-1])

    def __call__(self, states: np.ndarray, count: int, indices: np.ndarray | None) -> np.ndarray:
        """The logits (n, B) of the first ``count`` classes (or of ``indices``) at ``states``
        (B, D) float32."""
        lib = self._lib
        if lib is None:
            raise RuntimeError("the fused kernel is unavailable (see the warning)")
        x = np.ascontiguousarray(states, dtype=np.float32)
        picked = None if indices is None else np.ascontiguousarray(indices, dtype=np.int64)
        n = count if picked is None else picked.shape[0]
        out = np.empty((n, x.shape[0]), dtype=np.float32)
        if n == 0 or x.shape[0] == 0:
            return out
        # plain integer addresses: ctypes passes them as pointers at a fraction of the
        # cost of pointer objects (this call is on the loop's path, once an iteration)
        code = lib.emdb_logits(
            len(self.dims) - 1,
            *self._fixed,
            n,
            None if picked is None else picked.ctypes.data,
            x.shape[0],
            x.ctypes.data,
            out.ctypes.data,
        )
        if code != 0:
            raise ValueError(f"the fused forward refused its arguments (code {code})")
        return out


def _layered(tensors: Sequence[torch.Tensor], dims: Sequence[int], name: str) -> np.ndarray:
    """The addresses and class strides (2, 2L) of per-layer tensors ``[W1, b1, ...]`` of
    shapes (n, fan_in, fan_out) and (n, 1, fan_out), each class's block row-major: the
    form ``emdb_train_event`` reads and writes in place (any class stride)."""
    shapes = [s for a, b in itertools.pairwise(dims) for s in ((a, b), (1, b))]
    if len(tensors) != len(shapes):
        raise ValueError(f"{name}: expected {len(shapes)} layer tensors, got {len(tensors)}")
    out = np.empty((2, len(shapes)), dtype=np.int64)
    for i, (t, (rows, cols)) in enumerate(zip(tensors, shapes, strict=True)):
        if (
            t.dtype != torch.float32
            or t.device.type != "cpu"
            or t.dim() != 3
            or tuple(t.shape[1:]) != (rows, cols)
            or t.stride(2) != 1
            or (rows > 1 and t.stride(1) != cols)
            or t.stride(0) < rows * cols
        ):
            raise ValueError(f"{name}: layer tensor {i} is not a float32 ({rows}, {cols}) stack")
        out[:, i] = (t.data_ptr(), t.stride(0))
    return out


def trains(dims: Sequence[int]) -> bool:
    """Whether the kernel can train a network of these widths (deeper ones train with the
    reference)."""
    return len(dims) - 1 <= MAX_LAYERS


class Stacks:
    """Where the classes' parameters, Adam moments and step counts live, for the kernel.

    ``params``, ``m`` and ``v``: per-layer stacks ``[W1, b1, ...]`` of shapes (n, fan_in,
    fan_out) and (n, 1, fan_out), any class stride (the bank's storage, or views on flat
    (k, P) rows); ``steps``: a float32 step count per stacked class. Checked and their
    addresses taken once; valid while the tensors are (they are kept alive here).
    """

    def __init__(
        self,
        dims: Sequence[int],
        params: Sequence[torch.Tensor],
        m: Sequence[torch.Tensor],
        v: Sequence[torch.Tensor],
        steps: torch.Tensor,
    ) -> None:
        if not trains(dims):
            raise ValueError(f"the fused kernel takes at most {MAX_LAYERS} layers")
        groups = ((params, "params"), (m, "m"), (v, "v"))
        self.dims = np.array(dims, dtype=np.int64)
        # (3, 2, 2L): per group its addresses and its class strides
        self.layered = np.stack([_layered(t, dims, name) for t, name in groups])
        if steps.dim() != 1:
            raise ValueError("steps must be one count per stacked class")
        self._steps = _ptr(steps, torch.float32, "steps")
        self.count = min(steps.shape[0], *(t.shape[0] for group in groups for t in group[0]))
        self._alive = (params, m, v, steps)
        self._pointers = [
            ctypes.c_void_p(self.layered[g, r].ctypes.data) for g in range(3) for r in range(2)
        ]

    def arguments(self) -> list[ctypes.c_void_p]:
        """The six address/stride arrays and the step counts, as the kernel takes them."""
        return [*self._pointers, self._steps]


def train_event(
    config: PerceptionConfig,
    stacks: Stacks,
    classes: np.ndarray,
    buf_x: torch.Tensor,
    buf_y: torch.Tensor,
    slot_of: np.ndarray,
    weight: np.ndarray,
    total: Sequence[int],
) -> None:
    """One training event of ``classes`` (indices into ``stacks``) in one native call, in
    place: ``buf_x`` (k, buffer, D) and ``buf_y`` (k, buffer) hold each class's FIFO in
    the order of ``classes``; ``slot_of`` and ``weight`` (k, steps, B), contiguous, and
    ``total`` (k,) are the schedule."""
    lib = library()
    if lib is None:
        raise RuntimeError("the fused training kernel is unavailable (see the warning)")
    dims = config.layer_dims
    if tuple(stacks.dims) != tuple(dims):
        raise ValueError("the stacks are of other widths")
    picked = np.ascontiguousarray(classes, dtype=np.int64)
    k = picked.shape[0]
    if tuple(buf_x.shape) != (k, config.buffer_size, dims[0]) or tuple(buf_y.shape) != (
        k,
        config.buffer_size,
    ):
        raise ValueError("buffers do not match the classes")
    if slot_of.shape != weight.shape or slot_of.ndim != 3 or slot_of.shape[0] != k:
        raise ValueError("slot_of and weight must both be (k, steps, batch)")
    if slot_of.dtype != np.int64 or weight.dtype != np.float32:
        raise ValueError("slot_of must be int64 and weight float32")
    if not (slot_of.flags.c_contiguous and weight.flags.c_contiguous):
        raise ValueError("slot_of and weight must be contiguous")
    if len(total) != k:
        raise ValueError("total needs one entry per class")
    if k and (picked.min() < 0 or picked.max() >= stacks.count):
        raise ValueError("a class index is outside the stacks")
    totals = np.array(total, dtype=np.int64)
    beta1, beta2 = config.adam_betas
    code = lib.emdb_train_event(
        len(dims) - 1,
        stacks.dims.ctypes.data,
        k,
        picked.ctypes.data,
        *stacks.arguments(),
        _ptr(buf_x, torch.float32, "buf_x"),
        _ptr(buf_y, torch.float32, "buf_y"),
        buf_x.shape[1],
        slot_of.ctypes.data,
        weight.ctypes.data,
        slot_of.shape[1],
        slot_of.shape[2],
        totals.ctypes.data,
        float(config.learning_rate),
        float(beta1),
        float(beta2),
        float(config.adam_eps),
    )
    if code != 0:
        raise ValueError(f"the fused training kernel refused its arguments (code {code})")


class FusedAdamRun:
    """One training event of k classes in one call; the interface of ``_AdamRun``.

    ``flat`` (k, P), ``m``, ``v`` (k, P) and ``steps`` (k,) float32 are updated
    in place: the parameters in the bank's flat layout (``layout``), Adam's
    moments and the per-class step counts.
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
        self.layout = layout
        self.flat, self.m, self.v, self.steps = flat, m, v, steps

    def run(
        self,
        buf_x: torch.Tensor,
        buf_y: torch.Tensor,
        slot_of: torch.Tensor,
        weight: torch.Tensor,
        total: Sequence[int],
    ) -> None:
        """Run every step of the schedule (``slot_of``/``weight``: (k, steps, B))."""
        if not trains(self.config.layer_dims):
            from emdb_kg.perception.mlp import _AdamRun

            run = _AdamRun(self.config, self.layout, self.flat, self.m, self.v, self.steps)
            run.run(buf_x, buf_y, slot_of, weight, list(total))
            return
        if self.m.shape != self.flat.shape or self.v.shape != self.flat.shape:
            raise ValueError("Adam's moments must have the parameters' shape")
        if self.steps.shape != self.flat.shape[:1]:
            raise ValueError("steps needs one entry per class")
        views = self.layout.views
        train_event(
            self.config,
            Stacks(
                self.config.layer_dims, views(self.flat), views(self.m), views(self.v), self.steps
            ),
            np.arange(self.flat.shape[0], dtype=np.int64),
            buf_x,
            buf_y,
            slot_of.numpy(),
            weight.numpy(),
            total,
        )
