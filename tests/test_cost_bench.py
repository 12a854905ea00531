"""The cost benchmarks' clocks and counts (``bench/lifelong_bench.py``,
``bench/oracle_cost.py``): what they count, and that the clocks let go of what they patched."""

from __future__ import annotations

import time

from tests.helpers import bench_module

lifelong_bench = bench_module("lifelong_bench")


class _Busy:
    """Two methods that burn CPU time, one calling the other."""

    def inner(self, seconds: float) -> int:
        end = time.process_time() + seconds
        while time.process_time() < end:
            pass
        return 1

    def outer(self, seconds: float) -> int:
        return self.inner(seconds) + self.inner(seconds)


def test_a_clock_counts_a_nested_call_once_and_puts_the_methods_back() -> None:
    """Clocking both methods counts the outer call's time once (its two inner calls fall
    inside it), sees each outer result, and restores both methods on exit."""
    inner, outer = _Busy.inner, _Busy.outer
    seen: list[int] = []
    names: list[str] = []

    class Recording(lifelong_bench.CPUClock):
        def record(self, name: str, args: tuple[object, ...], result: object) -> None:
            assert isinstance(args[0], _Busy)
            names.append(name)
            seen.append(int(result))

    busy = _Busy()
    with Recording([(_Busy, "outer"), (_Busy, "inner")]) as clock:
        assert busy.outer(0.02) == 2
        busy.inner(0.01)
    assert seen == [2, 1]  # the outer call's result and the lone inner call's: no nested ones
    assert names == ["outer", "inner"]
    assert 0.05 <= clock.seconds < 1.0  # the busy loops, a little more
    assert _Busy.inner is inner and _Busy.outer is outer
    with lifelong_bench.CPUClock([]) as idle:
        busy.outer(0.01)
    assert idle.seconds == 0.0


def test_the_timed_world_clocks_its_oracle_and_lacks_what_the_world_lacks() -> None:
    """The oracle's answers pass through, their time counts as the world's; a world without
    an oracle still reads as one without it (the agent asks with ``getattr``)."""

    class Oracle:
        label = "oracle"

        def optimum(self) -> int:
            _Busy().inner(0.01)
            return 3

    timed = lifelong_bench._TimedWorld(Oracle())
    assert timed.optimum() == 3 and timed.seconds >= 0.01 and timed.label == "oracle"
    assert getattr(timed, "optimum_primitive", None) is None
    assert getattr(lifelong_bench._TimedWorld(object()), "optimum", None) is None


def test_the_oracle_cost_counts_resets_answers_and_distinct_starts() -> None:
    """Over a few DoorKey episodes the oracle's answers and the resets take some CPU time,
    and no more distinct reset states are counted than episodes were begun."""
    oracle_cost = bench_module("oracle_cost")
    got = oracle_cost.measure("minigrid:MiniGrid-DoorKey-5x5-v0", 6)
    assert got["oracle"] > 0.0 and got["reset"] > 0.0
    assert 1 <= got["starts"] <= 6
