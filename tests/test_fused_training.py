"""The fused training kernel against the reference ``_AdamRun``, on real training events.

Every event here is built by ``ClassifierBank._train`` itself (its schedule:
epoch orders, class weights, the steps each class takes), recorded while the
bank trains with the reference kernel, and then replayed through both kernels
from the same inputs.

Tolerance, and why. Per step the two kernels differ only inside the matrix
products and reductions (another summation order, FMAs) and the sigmoid
(libm's ``expf`` against torch's SIMD ``exp``): a few float32 roundings, a
relative ~1e-6 of each gradient. Adam's step ``lr m / (sqrt(v) + eps)`` does
not depend on the gradient's scale, so that moves a parameter by ~2e-6 lr per
step, ~8e-7 over the <= 400 steps of an event. Hence a class agrees when its
parameters are within ``PARAM_ATOL`` = 1e-5 (a hundredth of one Adam step of
lr 1e-3) and its moments within ``MOMENT_RTOL`` = 1e-4 of their largest
magnitude; step counts agree exactly. Measured: a median class is within
~3e-7.

But training itself is chaotic: when a ReLU's input lies within rounding of
0, a last-bit difference decides whether the unit passes that sample's
gradient, and the two trajectories part for good. The reference does this to
itself: run again from initial weights and FIFO states moved by one float32
ulp, ~30 % of its classes end beyond the tolerance, up to 0.4 away; the
fused kernel parts from it in ~10 % of the classes, and where it does it
lands where such perturbed references land (measured on 256 classes). No
parameter tolerance can hold for such a class, whatever the kernel. So each
class must agree or, having parted, stay finite and within ``CHAOS_BOUND``;
and over a population the median class must agree to a tenth of the
tolerance, with no more classes parted than one ulp parts the reference
from itself. Adam's moments are torch's fused Adam's bits, its step within a
few ulps of torch's (checked where Adam alone decides).
"""

from __future__ import annotations

import dataclasses
import platform
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from emdb_kg.errors import ConfigError
from emdb_kg.perception import ClassifierBank, PerceptionConfig
from emdb_kg.perception import fused as fused_training
from emdb_kg.perception import mlp as perception

pytestmark = pytest.mark.skipif(
    not fused_training.available(), reason="no C++ compiler to build the fused kernel"
)

PARAM_ATOL = 1e-5
MOMENT_RTOL = 1e-4
CHAOS_BOUND = 1.0
"""How far (max abs) a class that took another branch may end from the reference."""


@dataclasses.dataclass
class Event:
    """One training event's inputs, as ``_train`` hands them to the kernel."""

    config: PerceptionConfig
    layout: Any
    state: tuple[torch.Tensor, ...]  # flat, m, v, steps
    schedule: tuple[torch.Tensor, ...]  # buf_x, buf_y, slot_of, weight
    total: list[int]

    def run(self, kernel: type) -> tuple[torch.Tensor, ...]:
        """The event through ``kernel``, from copies of its inputs: (flat, m, v, steps)."""
        flat, m, v, steps = (t.clone() for t in self.state)
        with perception._one_thread(), perception._flushing_denormals():
            kernel(self.config, self.layout, flat, m, v, steps).run(*self.schedule, self.total)
        return flat, m, v, steps


def recorded_events(
    monkeypatch: pytest.MonkeyPatch,
    sizes: list[int],
    seed: int,
    *,
    rounds: int = 1,
    point_share: float | None = None,
    config: PerceptionConfig | None = None,
) -> list[Event]:
    """Train a bank whose classes hold ``sizes`` samples, ``rounds`` times; record every event.

    A sample is a point when it lies in its class's random box (a region of
    state space, as the agent's classes are), or, given ``point_share``, at
    random with that probability (noise to fit, or a single kind).
    """
    events: list[Event] = []

    class Recorder(perception._AdamRun):
        def run(
            self,
            buf_x: torch.Tensor,
            buf_y: torch.Tensor,
            slot_of: torch.Tensor,
            weight: torch.Tensor,
            total: list[int],
        ) -> None:
            state = tuple(t.clone() for t in (self.flat, self.m, self.v, self.steps))
            schedule = tuple(t.clone() for t in (buf_x, buf_y, slot_of, weight))
            layout = bank.model._layout  # type: ignore[attr-defined]
            events.append(Event(self.config, layout, state, schedule, list(total)))
            super().run(buf_x, buf_y, slot_of, weight, total)

    monkeypatch.setattr(perception, "_AdamRun", Recorder)
    cfg = dataclasses.replace(
        config or PerceptionConfig(store_rejected_antipoints=True), kernel="reference"
    )
    bank = ClassifierBank(cfg, seed=seed)
    rng = np.random.default_rng(seed)
    for j, n in enumerate(sizes):
        bank.add_class()
        low = rng.random(cfg.input_dim) * 0.6
        high = low + 0.2 + rng.random(cfg.input_dim) * 0.6
        for x in rng.random((n, cfg.input_dim), dtype=np.float32):
            if point_share is None:
                point = bool(np.all((x[:3] >= low[:3]) & (x[:3] <= high[:3])))
            else:
                point = bool(rng.random() < point_share)
            bank.add_sample(j, x, point)
    for _ in range(rounds):
        bank._pending = set(range(len(sizes)))
        bank.train_pending()
    monkeypatch.undo()
    return events


def class_error(ref: tuple[torch.Tensor, ...], got: tuple[torch.Tensor, ...], j: int) -> float:
    """Class j's distance in units of the tolerance: <= 1 when it agrees (module docstring)."""
    flat_err = float((ref[0][j] - got[0][j]).abs().max()) / PARAM_ATOL
    moment_errs = [
        float((a[j] - b[j]).abs().max()) / (MOMENT_RTOL * (float(a[j].abs().max()) or 1.0))
        for a, b in ((ref[1], got[1]), (ref[2], got[2]))
    ]
    return max(flat_err, *moment_errs)


def one_ulp(t: torch.Tensor, seed: int) -> torch.Tensor:
    """``t`` with every element moved one float32 ulp up or down (a coin per element)."""
    up = torch.rand(t.shape, generator=torch.Generator().manual_seed(seed)) < 0.5
    inf = torch.full_like(t, float("inf"))
    return torch.where(up, torch.nextafter(t, inf), torch.nextafter(t, -inf))


def assert_events_agree(events: list[Event]) -> list[float]:
    """Every event: deterministic, the same step counts, each class agreeing or on another branch.

    A class beyond the tolerance must still be finite and within
    ``CHAOS_BOUND``: whether such classes are as rare as chaos makes them is
    :func:`test_the_kernels_part_less_often_than_one_ulp_parts_the_reference`'s
    question. Returns every class's error (units of the tolerance).
    """
    assert events
    errors = []
    for event in events:
        fused = event.run(fused_training.FusedAdamRun)
        again = event.run(fused_training.FusedAdamRun)
        for a, b in zip(fused, again, strict=True):
            assert torch.equal(a, b), "two runs of the same event differ"
        ref = event.run(perception._AdamRun)
        assert torch.equal(ref[3], fused[3]), "step counts differ"
        for t in fused:
            assert bool(torch.isfinite(t).all())
        distance = float((ref[0] - fused[0]).abs().max())
        assert distance <= CHAOS_BOUND, f"a class ends {distance:.3g} from the reference"
        errors += [class_error(ref, fused, j) for j in range(len(event.total))]
    return errors


@settings(max_examples=8)
@given(
    sizes=st.lists(st.integers(1, 400), min_size=1, max_size=5),
    seed=st.integers(0, 2**31 - 1),
    point_share=st.sampled_from([0.0, 0.2, 0.5, 1.0]),
)
def test_random_events_match_the_reference(sizes: list[int], seed: int, point_share: float) -> None:
    """Any number of classes, FIFOs of 1..400 (so classes finish at different steps)."""
    with pytest.MonkeyPatch.context() as mp:
        assert_events_agree(recorded_events(mp, sizes, seed, point_share=point_share))


@pytest.mark.parametrize(
    "sizes",
    [[400], [1], [49, 50, 51], [400, 200, 100, 37, 1], [400] * 4, [2, 3, 5, 7, 11, 13]],
)
def test_edge_sizes_and_a_second_event(monkeypatch: pytest.MonkeyPatch, sizes: list[int]) -> None:
    """Full, one-sample and batch-boundary FIFOs; the second event starts from Adam state."""
    events = recorded_events(monkeypatch, sizes, seed=len(sizes), rounds=2)
    assert len(events) == 2 and float(events[1].state[3].min()) > 0
    assert_events_agree(events)


def test_the_kernels_part_less_often_than_one_ulp_parts_the_reference(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """32 classes: the median agrees to a tenth of the tolerance, and few part ways.

    The reference run again from initial weights and FIFO states moved by
    one ulp is the yardstick: its classes beyond the tolerance are the ones
    chaos alone parts (measured ~30 %); the fused kernel may part no more of
    them (measured ~10 %), give or take two for the luck of the draw.
    """
    sizes = [400] * 12 + [200] * 12 + [int(n) for n in np.linspace(1, 390, 8)]
    (event,) = recorded_events(monkeypatch, sizes, seed=11)
    errors = assert_events_agree([event])
    ref = event.run(perception._AdamRun)
    moved = dataclasses.replace(
        event,
        state=(one_ulp(event.state[0], 0), *event.state[1:]),
        schedule=(one_ulp(event.schedule[0], 1), *event.schedule[1:]),
    )
    itself = moved.run(perception._AdamRun)
    parted_itself = sum(class_error(ref, itself, j) > 1.0 for j in range(len(sizes)))
    parted = sum(e > 1.0 for e in errors)
    assert float(np.median(errors)) <= 0.1
    assert parted <= parted_itself + 2, (parted, parted_itself)


@pytest.mark.parametrize(
    "config",
    [
        PerceptionConfig(input_dim=3, hidden=(20, 7), batch_size=16, epochs=3, buffer_size=60),
        PerceptionConfig(hidden=(40,), epochs=4, adam_betas=(0.4, 0.99)),
        PerceptionConfig(input_dim=17, hidden=(33, 16, 48, 5), epochs=2, class_balanced=False),
    ],
    ids=["narrow", "one-layer-beta1-0.4", "deep-odd"],
)
def test_other_shapes_and_constants(
    monkeypatch: pytest.MonkeyPatch, config: PerceptionConfig
) -> None:
    """Widths that are not multiples of 16, other depths, Adam's other lerp branch (beta1 < 0.5)."""
    config = dataclasses.replace(config, store_rejected_antipoints=True)
    sizes = [config.buffer_size, config.buffer_size // 2 + 1, 5]
    assert_events_agree(recorded_events(monkeypatch, sizes, seed=7, rounds=2, config=config))


def test_adam_is_torchs_fused_adam_to_the_ulp(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the gradient is exactly 0 in both kernels, Adam alone decides: the moments are
    torch's bits, each parameter's step within a few ulps of torch's quotient (its
    denominator, with the bias correction as a product, within about 1.5 ulps of torch's;
    the reciprocal and the product within about 1.5 more), most within one.

    With every weight 0 every hidden unit is dead, so every gradient is
    exactly 0 but the output bias's (a sum over the batch, rounded
    differently). With nonzero moments and step count, the Adam step then
    moves every other parameter and moment by its arithmetic alone.
    """
    config = PerceptionConfig(store_rejected_antipoints=True, epochs=1)
    (event,) = recorded_events(monkeypatch, [7], seed=3, config=config)
    assert event.total == [1]
    flat, m, v, steps = (t.clone() for t in event.state)
    flat.zero_()
    flat[:, -1] = 0.3
    m.uniform_(-1e-3, 1e-3, generator=torch.Generator().manual_seed(0))
    v.uniform_(0, 1e-6, generator=torch.Generator().manual_seed(1))
    steps.fill_(5.0)
    event.state = (flat, m, v, steps)
    ref = event.run(perception._AdamRun)
    got = event.run(fused_training.FusedAdamRun)
    assert torch.equal(ref[3], got[3])
    assert not torch.equal(ref[0][:, :-1], flat[:, :-1]), "Adam moved nothing"
    for a, b in zip(ref[1:3], got[1:3], strict=True):
        assert torch.equal(a[:, :-1], b[:, :-1])
    theirs, ours = ref[0][:, :-1].numpy(), got[0][:, :-1].numpy()
    ulps = np.abs(ours - theirs) / np.spacing(np.abs(theirs))
    assert float(ulps.max()) <= 4.0, float(ulps.max())
    assert float(ulps.mean()) <= 1.0, float(ulps.mean())
    assert class_error(ref, got, 0) <= 1.0


def test_the_bank_trains_with_the_chosen_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    """PerceptionConfig.kernel selects the kernel the bank trains with."""
    used: list[str] = []

    train_event = fused_training.train_event

    def fused_event(*args: Any) -> None:
        used.append("fused")
        train_event(*args)

    class Reference(perception._AdamRun):
        def run(self, *args: Any) -> None:
            used.append("reference")
            super().run(*args)

    monkeypatch.setattr(fused_training, "train_event", fused_event)
    monkeypatch.setattr(perception, "_AdamRun", Reference)
    states: dict[str, dict[str, Any]] = {}
    for kernel in ("reference", "fused"):
        config = PerceptionConfig(store_rejected_antipoints=True, kernel=kernel)
        bank = ClassifierBank(config, seed=5)
        rng = np.random.default_rng(5)
        k = bank.add_class()
        for x in rng.random((120, 10), dtype=np.float32):
            bank.add_sample(k, x, bool(x[0] > 0.5))
        bank._pending = {k}
        assert bank.train_pending() == [k]
        states[kernel] = bank.state_dict()
    assert used == ["reference", "fused"]
    steps = [states[k]["model"]["adam_steps"] for k in ("reference", "fused")]
    assert torch.equal(*steps)
    with pytest.raises(ValueError, match="kernel"):
        fused_training.use_fused("neither")
    with pytest.raises(ConfigError, match="kernel"):
        PerceptionConfig(kernel="neither")


def test_bad_arguments_are_refused_before_anything_changes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A slot outside the FIFO, or more steps than the schedule has: ValueError, inputs intact."""
    (event,) = recorded_events(monkeypatch, [60, 20], seed=1)
    flat, m, v, steps = (t.clone() for t in event.state)
    buf_x, buf_y, slot_of, weight = event.schedule
    bad_slots = slot_of.clone()
    bad_slots[1, 3, 0] = event.config.buffer_size
    kernel = fused_training.FusedAdamRun(event.config, event.layout, flat, m, v, steps)
    with pytest.raises(ValueError, match="refused"):
        kernel.run(buf_x, buf_y, bad_slots, weight, event.total)
    with pytest.raises(ValueError, match="refused"):
        kernel.run(buf_x, buf_y, slot_of, weight, [slot_of.shape[1] + 1, 1])
    with pytest.raises(ValueError, match="contiguous"):
        kernel.run(buf_x, buf_y, slot_of.transpose(1, 2), weight.transpose(1, 2), event.total)
    for a, b in zip((flat, m, v, steps), event.state, strict=True):
        assert torch.equal(a, b)


def test_a_network_deeper_than_the_kernel_takes_trains_with_the_reference(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Beyond MAX_LAYERS weight layers the fused kernel hands the event to _AdamRun."""
    config = PerceptionConfig(
        hidden=(4,) * fused_training.MAX_LAYERS, epochs=1, store_rejected_antipoints=True
    )
    (event,) = recorded_events(monkeypatch, [30, 9], seed=2, config=config)
    for a, b in zip(
        event.run(perception._AdamRun), event.run(fused_training.FusedAdamRun), strict=True
    ):
        assert torch.equal(a, b)


@settings(max_examples=12, deadline=None)
@given(
    classes=st.integers(1, 9),
    states=st.integers(1, 130),
    widths=st.sampled_from([(10, 128, 64, 32, 1), (6, 16, 1), (3, 32, 48, 16, 1), (5, 20, 7, 1)]),
    seed=st.integers(0, 2**16),
)
def test_the_fused_forward_matches_torchs(
    classes: int, states: int, widths: tuple[int, ...], seed: int
) -> None:
    """The native forward gives torch's logits within float rounding, and a class's logits
    the same bits alone, among others, or picked by index (and, natively, a state's the
    same bits alone or among others); widths it does not fit fall back to torch."""
    if not fused_training.available():
        pytest.skip("no C++ compiler here")
    pair = [
        perception.TorchMLP(
            PerceptionConfig(input_dim=widths[0], hidden=widths[1:-1], kernel=kernel)
        )
        for kernel in ("fused", "reference")
    ]
    generator = torch.Generator().manual_seed(seed)
    for k in range(classes):
        for model in pair:
            model.add_class(seed + k)
    for ours, theirs in zip(pair[0]._layers, pair[1]._layers, strict=True):
        theirs.copy_(torch.randn(theirs.shape, generator=generator) * 0.4)
        ours.copy_(theirs)
    x = np.random.default_rng(seed).random((states, widths[0]), dtype=np.float32)
    fused, reference = (model.logits(x) for model in pair)
    assert fused.shape == reference.shape == (classes, states)
    scale = max(1.0, float(np.abs(reference).max()))
    assert np.abs(fused - reference).max() <= 2e-6 * scale * widths[1]
    last = np.array([classes - 1])
    if fused_training.FusedLogits.fits(widths) or _blocks_of_64_bytes(widths):
        assert np.array_equal(pair[0].logits(x, last), fused[last])
    if fused_training.FusedLogits.fits(widths):  # torch's bmm rounds by the batch's size
        assert np.array_equal(pair[0].logits(x[-1:], last), fused[last][:, -1:])


def _blocks_of_64_bytes(widths: tuple[int, ...]) -> bool:
    """Whether every class's weight and bias blocks are whole numbers of 64-byte lines
    (every hidden width a multiple of 16 floats).

    Where it is not, a class's block starts at a different alignment in each position of
    torch's bmm batch, and MKL may round it differently there (seen on AMD EPYC: 20 -> 7,
    at batch position 0 against 1): the torch forward keeps a class's bits among others
    only for blocks that all start alike. The paper's 10-128-64-32-1 does.
    """
    return all(width % 16 == 0 for width in widths[1:-1])


def test_a_bank_that_grows_reads_its_new_layers() -> None:
    """The native forward follows the bank's storage when it is reallocated."""
    if not fused_training.available():
        pytest.skip("no C++ compiler here")
    model = perception.TorchMLP(PerceptionConfig())
    x = np.random.default_rng(0).random((3, 10), dtype=np.float32)
    seen = []
    for k in range(9):  # past two doublings of the capacity
        model.add_class(k)
        seen.append(model.logits(x))
    reference = perception.TorchMLP(PerceptionConfig(kernel="reference"))
    for k in range(9):
        reference.add_class(k)
    assert np.allclose(seen[-1], reference.logits(x), atol=1e-5)
    assert all(np.array_equal(a, seen[-1][: len(a)]) for a in seen)


# x86-64 levels by the vector width the kernel takes there: 4 floats (SSE2), 8 (AVX2), 16
_LEVELS = {"x86-64": set(), "x86-64-v3": {"avx2", "fma"}, "x86-64-v4": {"avx512f", "avx512bw"}}


@pytest.mark.parametrize("level", list(_LEVELS))
def test_every_vector_width_this_cpu_runs_agrees_with_the_reference(
    monkeypatch: pytest.MonkeyPatch, level: str
) -> None:
    """The kernel built for 4, 8 and 16 floats per vector (each x86-64 level this CPU can
    run) trains as the reference does and gives torch's logits: a machine with AVX-512
    otherwise never builds the narrower forms, nor one without it the wider."""
    flags = set(fused_training._cpu_identity().split())  # its flags line's words among them
    if platform.machine() not in {"x86_64", "AMD64"} or not _LEVELS[level] <= flags:
        pytest.skip(f"this CPU does not run {level}")
    if not fused_training.available():
        pytest.skip("no C++ compiler here")
    native = fused_training._flags
    monkeypatch.setattr(
        fused_training,
        "_flags",
        lambda: [f"-march={level}" if f == "-march=native" else f for f in native()],
    )
    fused_training.library.cache_clear()
    try:
        assert fused_training.library() is not None
        narrow = PerceptionConfig(input_dim=3, hidden=(20, 7), batch_size=16, epochs=3)
        for config, sizes in ((PerceptionConfig(), [400, 51, 1]), (narrow, [60, 31, 5])):
            with pytest.MonkeyPatch.context() as mp:  # (recorded_events undoes its patches)
                events = recorded_events(mp, sizes, seed=3, config=config)
            assert float(np.median(assert_events_agree(events))) <= 0.1
        pair = [perception.TorchMLP(PerceptionConfig(kernel=k)) for k in ("fused", "reference")]
        for model in pair:
            for k in range(3):
                model.add_class(k)
        x = np.random.default_rng(0).random((7, 10), dtype=np.float32)
        fused, reference = (model.logits(x) for model in pair)
        assert np.abs(fused - reference).max() <= 2e-6 * 128 * max(1.0, np.abs(reference).max())
    finally:
        fused_training.library.cache_clear()  # the native build again for the tests after
