"""Benchmark of classifier training against this core's practical fp32 peak, on one thread.

Run ``python bench/train_bench.py`` (``--quick`` for a smoke run). In one
invocation it measures:

1. the practical peak: a large sgemm (``torch.mm``, MKL), and a tight loop over
   exactly the matrix products of one training step (batch 50 through
   10-128-64-32-1, forward and backward) with nothing else in it, once with
   the fused kernel's own products and once with MKL's sgemm called from
   native code for each product (the better of the two is the peak for these
   shapes); for scale, the same products as one torch call each;
2. training throughput on real training events: a ``ClassifierBank`` with K
   = 1, 4, 16 classes whose FIFOs hold 400 or 200 random points and
   antipoints, all marked, timed through ``train_pending`` with the
   reference kernel (``_AdamRun``) and the fused one, side by side;
3. with ``--whole-run TRIALS``, a whole run of the combined method (seed 0)
   with each kernel: seconds per iteration, and whether the trial series
   (iterations per trial) is the same.

Throughput is ``FLOP_PER_SAMPLE x samples x epochs / seconds`` (see
:func:`flop_count`). The machine is shared: every figure is the best of
several repeats, and the two kernels are timed alternately, so ratios
measured in one run are what to compare.
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import itertools
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from emdb_kg.config import preset
from emdb_kg.machine import cpu_name, has_avx512
from emdb_kg.perception import ClassifierBank, PerceptionConfig
from emdb_kg.perception import fused as fused_training
from emdb_kg.runs.experiments import run_one

DIMS = (10, 128, 64, 32, 1)
BATCH = 50
CLASSES = (1, 4, 16)
FIFOS = (400, 200)


def flop_count(dims: tuple[int, ...] = DIMS) -> dict[str, int]:
    """FLOPs of one sample through one training step (forward and backward), by part.

    A product of an (in x out) layer costs 2 in out per sample (a multiply and
    an add per weight; the forward's bias add is the last of the ``in``
    adds). Backward: the weight gradient 2 in out, the bias gradient ``out``
    adds, and the gradient at the layer's input 2 in out for every layer but
    the first. Elementwise: ReLU forward and backward, one operation per
    hidden unit each, and the loss gradient ``w (sigmoid(z) - y)``, six
    (negate, exp, add, divide, subtract, multiply). Adam's ~13 FLOPs per
    parameter are per step, not per sample, and are left out.
    """
    pairs = list(itertools.pairwise(dims))
    forward = sum(2 * a * b for a, b in pairs)
    weight_grads = sum(2 * a * b for a, b in pairs)
    bias_grads = sum(b for _, b in pairs)
    input_grads = sum(2 * a * b for a, b in pairs[1:])
    hidden = sum(dims[1:-1])
    elementwise = 2 * hidden + 6
    return {
        "forward": forward,
        "weight_grads": weight_grads,
        "input_grads": input_grads,
        "bias_grads": bias_grads,
        "elementwise": elementwise,
        "matmul": forward + weight_grads + input_grads,
        "total": forward + weight_grads + input_grads + bias_grads + elementwise,
    }


FLOPS = flop_count()
FLOP_PER_SAMPLE = FLOPS["total"]


def best_of(fn: Callable[[], object], repeats: int) -> float:
    """The fastest of ``repeats`` calls, in seconds (after one warm-up call)."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


# ------------------------------------------------------------------ peak


def sgemm_peak(n: int, repeats: int) -> float:
    """GFLOP/s of one n x n x n torch.mm (MKL sgemm) on one thread."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    c = torch.empty(n, n)
    seconds = best_of(lambda: torch.mm(a, b, out=c), repeats)
    return 2 * n**3 / seconds / 1e9


def mkl_sgemm() -> int | None:
    """The address of the Fortran ``sgemm_`` in torch's own MKL, if it exports one."""
    lib_dir = Path(torch.__file__).parent / "lib"
    for name in ("libtorch_cpu.so", "libtorch_cpu.dylib"):
        path = lib_dir / name
        if path.exists():
            try:
                fn = ctypes.CDLL(str(path)).sgemm_
            except (OSError, AttributeError):
                return None
            return ctypes.cast(fn, ctypes.c_void_p).value
    return None


def shape_loop(mode: int, batch: int, iters: int, sgemm: int | None) -> tuple[float, np.ndarray]:
    """Seconds per step of the step's matrix products alone, and the last gradients.

    ``mode`` 0 runs the fused kernel's own products, 1 MKL's sgemm for each.
    """
    lib = fused_training.library()
    if lib is None:
        raise RuntimeError("the fused training kernel is unavailable")
    dims = (ctypes.c_int64 * len(DIMS))(*DIMS)
    size_fn = lib.emdb_padded_size
    size_fn.argtypes = [ctypes.c_int, ctypes.c_void_p]
    size_fn.restype = ctypes.c_int64
    size = int(size_fn(len(DIMS) - 1, dims))
    out = np.zeros(size, dtype=np.float32)
    fn = lib.emdb_shape_loop
    fn.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64, ctypes.c_int]
    fn.argtypes += [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64]
    fn.restype = ctypes.c_int

    def call() -> None:
        code = fn(len(DIMS) - 1, dims, batch, iters, mode, sgemm, out.ctypes.data, size)
        if code != 0:
            raise RuntimeError(f"emdb_shape_loop failed ({code})")

    warm_until = time.perf_counter() + 0.3  # a core that has idled runs slow at first
    while time.perf_counter() < warm_until:
        call()
    seconds = best_of(call, 5)
    return seconds / iters, out.copy()


def adam_loop(iters: int) -> float:
    """Seconds per step of the kernel's Adam update alone (one class, all parameters)."""
    lib = fused_training.library()
    if lib is None:
        raise RuntimeError("the fused training kernel is unavailable")
    dims = (ctypes.c_int64 * len(DIMS))(*DIMS)
    fn = lib.emdb_adam_loop
    fn.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_int64]
    fn.restype = ctypes.c_int

    def call() -> None:
        if fn(len(DIMS) - 1, dims, iters) != 0:
            raise RuntimeError("emdb_adam_loop failed")

    call()
    return best_of(call, 5) / iters


def torch_shape_loop(batch: int, iters: int) -> float:
    """Seconds per step of the same products as one torch call each (call-bound)."""
    pairs = list(itertools.pairwise(DIMS))
    ws = [torch.randn(a, b) * 0.1 for a, b in pairs]
    x = torch.rand(batch, DIMS[0])
    hs = [x] + [torch.empty(batch, b) for _, b in pairs]
    gs = [torch.empty(a, b) for a, b in pairs]
    ds = [torch.empty(batch, a) for a, _ in pairs] + [torch.rand(batch, 1)]

    def loop() -> None:
        for _ in range(iters):
            for i, w in enumerate(ws):
                torch.mm(hs[i], w, out=hs[i + 1])
            for i in range(len(ws) - 1, -1, -1):
                torch.mm(hs[i].T, ds[i + 1], out=gs[i])
                if i:
                    torch.mm(ds[i + 1], ws[i].T, out=ds[i])

    with torch.no_grad():
        return best_of(loop, 3) / iters


def measure_peaks(sgemm: int | None, repeats: int, iters: int) -> dict[str, float]:
    """GFLOP/s of the large sgemm and of the step's products (own, MKL, torch calls)."""
    matmul = FLOPS["matmul"] * BATCH
    out = {"sgemm": sgemm_peak(2048, repeats)}
    own_s, own_g = shape_loop(0, BATCH, iters, None)
    out["own"] = matmul / own_s / 1e9
    if sgemm is not None:
        mkl_s, mkl_g = shape_loop(1, BATCH, iters, sgemm)
        if not np.allclose(own_g, mkl_g, rtol=1e-4, atol=1e-3):
            raise SystemExit("MKL's products disagree with the kernel's: the loop is wrong")
        out["mkl"] = matmul / mkl_s / 1e9
    out["calls"] = matmul / torch_shape_loop(BATCH, max(50, iters // 20)) / 1e9
    return out


# ------------------------------------------------------------------ training


def filled_bank(k: int, fifo: int, seed: int = 0) -> ClassifierBank:
    """K untrained classes, each FIFO holding ``fifo`` random samples, half of them points."""
    bank = ClassifierBank(PerceptionConfig(store_rejected_antipoints=True), seed=seed)
    rng = np.random.default_rng(seed)
    for j in range(k):
        bank.add_class()
        labels = np.arange(fifo) % 2 == 0
        for x, label in zip(rng.random((fifo, DIMS[0]), dtype=np.float32), labels, strict=True):
            bank.add_sample(j, x, bool(label))
    return bank


def train_seconds(k: int, fifo: int, repeats: int) -> dict[str, float]:
    """Best seconds of one train_pending of all K classes, per kernel, timed alternately.

    Each repeat starts from the same saved state, so every timing runs the
    same event.
    """
    state = filled_bank(k, fifo).state_dict()
    state["pending"] = list(range(k))
    best = {"reference": float("inf"), "fused": float("inf")}
    banks = {
        kernel: ClassifierBank(PerceptionConfig(store_rejected_antipoints=True, kernel=kernel))
        for kernel in best
    }
    for rep in range(repeats + 1):
        for kernel, bank in banks.items():
            if kernel == "reference" and rep > max(1, repeats // 2):
                continue  # the reference is slow and steady: fewer repeats
            bank.load_state_dict(state)
            start = time.perf_counter()
            bank.train_pending()
            seconds = time.perf_counter() - start
            if rep:  # the first round warms up
                best[kernel] = min(best[kernel], seconds)
    return best


def whole_run(trials: int) -> None:
    """A run of the combined method with each kernel, side by side; prints the comparison."""
    results = {}
    for kernel in ("reference", "fused"):
        base = preset("combined")
        config = base.replace(perception=dataclasses.replace(base.perception, kernel=kernel))
        results[kernel] = run_one(config, 0, trials=trials)
    print(f"\nwhole run: combined, seed 0, {trials} trials")
    per_iteration = {}
    for kernel, r in results.items():
        per_iteration[kernel] = r.seconds / r.iterations
        print(
            f"  {kernel:<9}: {r.seconds:7.2f} s, {r.iterations} iterations,"
            f" {per_iteration[kernel] * 1e3:.3f} ms per iteration"
        )
    print(f"  speed-up: {per_iteration['reference'] / per_iteration['fused']:.2f}x")
    ref = [t.iterations for t in results["reference"].trials]
    fused = [t.iterations for t in results["fused"].trials]
    if ref == fused:
        print("  trial series (iterations per trial): identical")
    else:
        pairs = enumerate(zip(ref, fused, strict=False))
        first = next((i for i, (a, b) in pairs if a != b), min(len(ref), len(fused)))
        same = sum(a == b for a, b in zip(ref, fused, strict=False))
        print(f"  trial series differ from trial {first} on ({same} of {len(ref)} trials equal)")
        print(f"    reference: {ref[first : first + 10]}")
        print(f"    fused    : {fused[first : first + 10]}")


# ------------------------------------------------------------------ report


def main(argv: list[str] | None = None) -> int:
    """Measure and print the table; returns 0."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    parser.add_argument(
        "--whole-run", type=int, default=0, metavar="TRIALS", help="also compare a whole run"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if not fused_training.available():
        raise SystemExit("the fused training kernel cannot be built on this machine")
    repeats = 2 if args.quick else 5
    iters = 2000 if args.quick else 4000
    avx512 = "yes" if has_avx512() else "no"
    print(f"CPU: {cpu_name()} (AVX-512: {avx512}); torch {torch.__version__}, 1 thread")
    f = FLOPS
    print(
        f"FLOP per sample and step through {'-'.join(map(str, DIMS))}: forward {f['forward']:,},"
        f" weight gradients {f['weight_grads']:,}, input gradients {f['input_grads']:,}"
        f" (matrix products {f['matmul']:,}), bias gradients {f['bias_grads']:,},"
        f" elementwise {f['elementwise']:,}: {f['total']:,} in all"
    )
    print(f"  (throughput below = {FLOP_PER_SAMPLE:,} x samples x epochs / seconds)\n")

    sgemm = mkl_sgemm()
    # the peak is measured before and after the training rows and the better kept, so a
    # burst of other work on the shared machine lowers neither the peak nor a ratio to it
    peaks = [measure_peaks(sgemm, repeats, iters)]
    epochs = PerceptionConfig().epochs
    timings = {(k, fifo): train_seconds(k, fifo, repeats) for fifo in FIFOS for k in CLASSES}
    peaks.append(measure_peaks(sgemm, repeats, iters))
    best = {label: max(p[label] for p in peaks) for label in peaks[0]}
    peak = max(best["own"], best.get("mkl", 0.0))
    labels = {
        "sgemm": "sgemm 2048^3 (torch.mm, MKL)",
        "own": "step shapes, batch 50: fused kernel products",
        "mkl": "step shapes, batch 50: MKL sgemm per product",
        "calls": "step shapes, batch 50: one torch.mm call each",
    }
    print(f"{'practical peak (best of two rounds)':<52} {'GFLOP/s':>8} {'of peak':>8}")
    for key, rate in best.items():
        share = "" if key == "sgemm" else f"{rate / peak:.0%}"
        print(f"{labels[key]:<52} {rate:>8.1f} {share:>8}")
    big = best["sgemm"]
    print(f"peak for the step's shapes: {peak:.1f} GFLOP/s ({peak / big:.0%} of the large sgemm)\n")

    header = (
        f"{'K':>3} {'FIFO':>5} {'steps':>6} | {'reference':>10} {'of peak':>8} | "
        f"{'fused':>10} {'of peak':>8} | {'speed-up':>8}"
    )
    print("training events (train_pending; GFLOP/s)")
    print(header)
    print("-" * len(header))
    for (k, fifo), secs in timings.items():
        work = FLOP_PER_SAMPLE * k * fifo * epochs
        ref, fused = (work / secs[n] / 1e9 for n in ("reference", "fused"))
        steps = epochs * -(-fifo // BATCH)
        print(
            f"{k:>3} {fifo:>5} {steps:>6} | {ref:>10.1f} {ref / peak:>8.0%} | "
            f"{fused:>10.1f} {fused / peak:>8.0%} | {secs['reference'] / secs['fused']:>7.1f}x"
        )
    # one step of a full-FIFO event, split: its matrix products at the kernel's own rate,
    # and Adam's update measured alone; the rest is gathers, sums and the output unit
    k_full = max(CLASSES)
    fifo = max(FIFOS)
    step = timings[(k_full, fifo)]["fused"] / (k_full * epochs * -(-fifo // BATCH))
    products = FLOPS["matmul"] * BATCH / (best["own"] * 1e9)
    adam = adam_loop(iters)
    print(
        f"\none step of the fused kernel ({k_full} classes, FIFO {fifo}): {step * 1e6:.1f} µs ="
        f" products {products * 1e6:.1f} µs ({products / step:.0%}) + Adam {adam * 1e6:.1f} µs"
        f" ({adam / step:.0%}) + the rest {(step - products - adam) * 1e6:.1f} µs;"
        f" with this Adam a step reaches at most {products / (products + adam):.0%} of the peak"
    )
    if args.whole_run:
        whole_run(args.whole_run)
    cache = os.environ.get("EMDB_KG_CACHE_DIR", "~/.cache/emdb_kg")
    print(f"\n(kernel built with {' '.join(fused_training._flags())}; cached in {cache})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
