"""What the lifelong method costs per iteration, against ``combined``, side by side.

For each world it runs ``combined`` and ``lifelong`` in turn, ``--repeats`` times each
(A B A B ...), in this one process and thread, and times each run's CPU time
(``time.process_time``, which another process's load moves less than the wall clock) and
its iterations (policy steps). It prints, per world, the best CPU milliseconds per
iteration of each method and their ratio, twice: the whole run, and the agent alone (the
CPU time spent inside the world's ``reset`` and ``step`` taken out). The second is what
the method costs: a world's reset is paid once an episode, so a method whose episodes are
shorter pays more of it per iteration (in DoorKey a reset costs about as much as four
iterations of the agent). The runs are the same seeds the benchmarks use, shorter: the
fruit shop's first ``--trials`` trials, DoorKey-5x5's first ``--episodes``.

Run: ``python bench/lifelong_bench.py`` (about three minutes on one core).
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable
from typing import Any

import torch

from emdb_kg.config import preset
from emdb_kg.perception.bank import ClassifierBank
from emdb_kg.runs.experiments import run_one
from emdb_kg.runs.worlds import make_world


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


class _TimedWorld:
    """A world whose ``reset`` and ``step`` add their CPU time to ``seconds``; everything
    else is the wrapped world's."""

    def __init__(self, world: Any) -> None:
        self.world = world
        self.seconds = 0.0

    def __getattr__(self, name: str) -> Any:
        if name == "world":
            raise AttributeError(name)
        return getattr(self.world, name)

    def _clocked(self, call: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        start = time.process_time()
        try:
            return call(*args, **kwargs)
        finally:
            self.seconds += time.process_time() - start

    def reset(self, *args: Any, **kwargs: Any) -> Any:
        return self._clocked(self.world.reset, *args, **kwargs)

    def step(self, *args: Any, **kwargs: Any) -> Any:
        return self._clocked(self.world.step, *args, **kwargs)


class _TrainingClock:
    """While entered, ``ClassifierBank.train_pending`` adds its CPU time to ``seconds``
    (the bank is built inside the run, so its class is what can be clocked); the method
    is put back on exit."""

    def __enter__(self) -> _TrainingClock:
        self.seconds = 0.0
        self._original = original = ClassifierBank.train_pending

        def clocked(bank: ClassifierBank, *args: Any, **kwargs: Any) -> Any:
            start = time.process_time()
            try:
                return original(bank, *args, **kwargs)
            finally:
                self.seconds += time.process_time() - start

        ClassifierBank.train_pending = clocked  # type: ignore[method-assign,assignment]
        return self

    def __exit__(self, *exc: object) -> None:
        ClassifierBank.train_pending = self._original  # type: ignore[method-assign]


def _timed(method: str, world_name: str, trials: int) -> dict[str, float]:
    """CPU seconds of the run, of the world within it and of the training within it, and
    the iterations."""
    world = _TimedWorld(make_world(world_name, trials=trials))
    with _TrainingClock() as training:
        start = time.process_time()
        result = run_one(preset(method), 0, trials=trials, world=world)
        seconds = time.process_time() - start
    return {
        "run": seconds,
        "world": world.seconds,
        "training": training.seconds,
        "iterations": sum(r.iterations for r in result.trials),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=400, help="fruit-shop trials per run")
    parser.add_argument("--episodes", type=int, default=800, help="DoorKey episodes per run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    worlds: dict[str, Callable[[str], dict[str, float]]] = {
        "fruit shop": lambda m: _timed(m, "fruit-shop", args.trials),
        "DoorKey-5x5": lambda m: _timed(m, "minigrid:MiniGrid-DoorKey-5x5-v0", args.episodes),
    }
    print(f"CPU: {_cpu()}; best of {args.repeats} alternating runs, CPU ms per iteration")
    print(
        f"{'world':<14} {'measured':<12} {'combined':>10} {'lifelong':>10} {'ratio':>7}"
        f" {'iterations (combined, lifelong)':>32}"
    )
    parts = (
        ("run", "whole run"),
        ("agent", "agent alone"),
        ("training", "  training"),
        ("rest", "  the rest"),
    )
    for name, run in worlds.items():
        best = {m: {part: float("inf") for part, _ in parts} for m in ("combined", "lifelong")}
        counts = {}
        for _ in range(args.repeats):
            for method, times in best.items():
                got = run(method)
                counts[method] = int(got["iterations"])
                per = 1e3 / max(1.0, got["iterations"])
                agent = got["run"] - got["world"]
                measured = {
                    "run": got["run"],
                    "agent": agent,
                    "training": got["training"],
                    "rest": agent - got["training"],
                }
                for part, seconds in measured.items():  # each part's best run on its own
                    times[part] = min(times[part], seconds * per)
        for part, label in parts:
            a, b = best["combined"][part], best["lifelong"][part]
            its = f"{counts['combined']}, {counts['lifelong']}"
            print(f"{name:<14} {label:<12} {a:>10.3f} {b:>10.3f} {b / a:>7.2f} {its:>32}")


if __name__ == "__main__":
    main()
