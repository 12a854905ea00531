"""What the lifelong method costs per iteration, against ``combined``, side by side.

For each world it runs ``combined`` and ``lifelong`` in turn, ``--repeats`` times each
(A B A B ...), in this one process and thread, and times each run's CPU time
(``time.process_time``, which another process's load moves less than the wall clock) and
its iterations (policy steps). It prints, per world, the best CPU milliseconds per
iteration of each method and their ratio, twice: the whole run, and the agent alone (the
CPU time spent inside the world's ``reset`` and ``step``, and in its oracle, taken out).
The second is what the method costs: a world's reset is paid once an episode, so a method
whose episodes are shorter pays more of it per iteration. The runs are the same seeds the
benchmarks use, shorter: the fruit shop's first ``--trials`` trials, DoorKey-5x5's first
``--episodes``; or, with ``--steps``, DoorKey-5x5 for the benchmark's budget of environment
steps (metered as ``emdb-kg benchmark`` meters it), so that both methods are timed over the
same budget: a method that learns in fewer iterations does its training in fewer of them,
and over the first episodes alone it pays more of it per iteration (``--trials 750 --steps
30000``: the fruit shop's reproduction and DoorKey's benchmark, whole).

``--methods`` adds other presets to the comparison (``only-explain`` and the other
``only-*`` presets: each of ``lifelong``'s mechanisms alone, to see which one costs what);
every ratio is against ``combined``. Beside the times it prints what each run's memory
holds at its end (goals, C-Nodes, perceptual classes), since an iteration's forward,
points and learning scale with them, and how many training events (a class trained once)
the run met: a class trains when its prediction disagrees with a label, so a method's
training per iteration follows what its runs live, not only its code.

A method's cost per iteration follows what its run lives (how many classes it makes, how
often they err), so one seed's ratio is one trajectory's: ``--seeds 0,1,2`` times each
seed so (the best of its repeats), and prints the ratios' mean over the seeds with their
range. The last row, per trial, is the whole run's CPU milliseconds per trial (an episode in
DoorKey): a method whose trials take fewer iterations pays less per trial for what it
spends per iteration.

``--value-module`` splits the rest of ``lifelong``'s iteration in two: the value module
(:data:`VALUE_METHODS`: what the choice reads of it, and its bookkeeping) and the others
(the paper's loop over the memory the method learns), so that what its mechanisms cost
stands beside what the larger memory costs; its clock adds a few calls an iteration to
the runs of a method that has the module, so the headline rows are best read without it.

Run: ``python bench/lifelong_bench.py`` (about three minutes on one core, a seed).
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import torch

from emdb_kg.config import preset
from emdb_kg.loop.agent import Agent
from emdb_kg.loop.value import GoalValues
from emdb_kg.machine import cpu_name
from emdb_kg.perception.bank import ClassifierBank
from emdb_kg.runs.experiments import run_one
from emdb_kg.runs.metering import Meter, MeteredWorld
from emdb_kg.runs.worlds import make_world


class _TimedWorld:
    """A world whose ``reset`` and ``step``, and its oracle (``optimum``, ``optimum_primitive``,
    where it has one: what a run records beside the agent's steps), add their CPU time to
    ``seconds``; everything else is the wrapped world's."""

    _ORACLE = ("optimum", "optimum_primitive")

    def __init__(self, world: Any) -> None:
        self.world = world
        self.seconds = 0.0

    def __getattr__(self, name: str) -> Any:
        if name == "world":
            raise AttributeError(name)
        found = getattr(self.world, name)
        if name in self._ORACLE:
            return lambda: self._clocked(found)
        return found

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


class CPUClock:
    """While entered, each of ``methods`` ((class, name) pairs) adds the CPU time of its
    calls to ``seconds`` (a call made inside another clocked call counts once, in the
    outer one); :meth:`record` sees each outermost call, its arguments and its result. The
    methods are put back on exit. The runs build their objects inside, so their classes
    are what can be clocked."""

    def __init__(self, methods: list[tuple[type, str]]) -> None:
        self.methods = methods

    def record(self, name: str, args: tuple[Any, ...], result: Any) -> None:
        """What a subclass counts of a clocked call to method ``name`` (nothing here);
        ``args`` are its positional arguments, the instance first."""

    def __enter__(self) -> CPUClock:
        self.seconds = 0.0
        self._depth = 0
        self._originals = [(owner, name, getattr(owner, name)) for owner, name in self.methods]
        for owner, name, original in self._originals:
            setattr(owner, name, self._clocked(name, original))
        return self

    def _clocked(self, name: str, original: Callable[..., Any]) -> Callable[..., Any]:
        def clocked(*args: Any, **kwargs: Any) -> Any:
            if self._depth:
                return original(*args, **kwargs)
            self._depth += 1
            start = time.process_time()
            try:
                result = original(*args, **kwargs)
                self.record(name, args, result)
                return result
            finally:
                self.seconds += time.process_time() - start
                self._depth -= 1

        return clocked

    def __exit__(self, *exc: object) -> None:
        for owner, name, original in self._originals:
            setattr(owner, name, original)


class TrainingClock(CPUClock):
    """While entered, ``ClassifierBank.train_pending`` adds its CPU time to ``seconds`` and
    the classes it trained to ``events`` (per class); ``also`` clocks further methods
    beside it, for a subclass to count."""

    def __init__(self, also: list[tuple[type, str]] | None = None) -> None:
        super().__init__([(ClassifierBank, "train_pending"), *(also or [])])

    def __enter__(self) -> TrainingClock:
        self.events: Counter[int] = Counter()
        super().__enter__()
        return self

    def record(self, name: str, args: tuple[Any, ...], result: Any) -> None:
        if name == "train_pending":
            self.events.update(result)


VALUE_METHODS: list[tuple[type, str]] = [
    (Agent, "valued_goal_activations"),
    *(
        (GoalValues, name)
        for name in ("needed_classes", "exploiting", "best_by_return", "observe", "end_trial")
    ),
    (GoalValues, "write"),
]
"""Where the lifelong method's value module runs: the valued activations the choice reads
(their walk down the links, gates, factors and measured links), its exploitation and
returns, its bookkeeping after each step and trial, and its writes at the run's end."""


def _memory_size(result: Any) -> dict[str, int]:
    """What a run's memory holds at its end: goals, C-Nodes and perceptual classes."""
    counts = {
        str(row["class"]).rsplit("#", 1)[-1]: int(row["count"])
        for row in result.memory.query("node_counts").values()
    }
    return {
        "goals": counts.get("Goal", 0),
        "cnodes": counts.get("CNode", 0),
        "classes": 0 if result.bank is None else len(result.bank),
    }


def _timed(
    method: str,
    world_name: str,
    trials: int,
    seed: int = 0,
    budget: int = 0,
    value_module: bool = False,
) -> dict[str, float]:
    """CPU seconds of the run, of the world within it and of the training within it (and,
    with ``value_module``, of the value module, :data:`VALUE_METHODS`), the iterations,
    and what the memory holds at the end (:func:`_memory_size`). With a ``budget``, the run
    lasts that many environment steps (``trials`` being then the most it may last), as a
    benchmark's run does."""
    world = _TimedWorld(make_world(world_name, trials=trials))
    agent_world: Any = world
    stop = None
    if budget:
        meter = Meter(budget)
        agent_world = MeteredWorld(world, meter)

        def stop(_record: object) -> bool:
            return meter.spent

    # the earlier runs' garbage (their memories' object graphs) is collected now, not by
    # a collection that happens to fall inside this run: runs of one seed allocate alike,
    # so such a collection would land in the same method's run in every repeat
    gc.collect()
    with TrainingClock() as training, CPUClock(VALUE_METHODS if value_module else []) as value:
        start = time.process_time()
        result = run_one(preset(method), seed, trials=trials, world=agent_world, stop=stop)
        seconds = time.process_time() - start
    return {
        "run": seconds,
        "world": world.seconds,
        "training": training.seconds,
        "value": value.seconds,
        "events": sum(training.events.values()),
        "iterations": sum(r.iterations for r in result.trials),
        "trials": len(result.trials),
        **_memory_size(result),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=400, help="fruit-shop trials per run")
    parser.add_argument("--episodes", type=int, default=800, help="DoorKey episodes per run")
    parser.add_argument(
        "--steps",
        type=int,
        default=0,
        help="DoorKey runs for this budget of environment steps instead of --episodes",
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--seeds",
        default="0",
        help="comma-separated seeds; ratios are per seed, then their mean (and range)",
    )
    parser.add_argument(
        "--value-module",
        action="store_true",
        help="also time the value module within the rest (its clock adds a few calls an"
        " iteration to the methods that have one)",
    )
    parser.add_argument(
        "--methods",
        default="lifelong",
        help="comma-separated presets to time against combined (default: lifelong)",
    )
    args = parser.parse_args()
    methods = ["combined", *(m for m in args.methods.split(",") if m and m != "combined")]
    for method in methods:
        preset(method)  # an unknown name fails here, before any run
    torch.set_num_threads(1)
    seeds = [int(s) for s in args.seeds.split(",")]
    split = bool(args.value_module)
    worlds: dict[str, Callable[[str, int], dict[str, float]]] = {
        "fruit shop": lambda m, s: _timed(m, "fruit-shop", args.trials, s, 0, split),
    }
    doorkey = "minigrid:MiniGrid-DoorKey-5x5-v0"
    if args.steps:
        budget = args.steps
        worlds[f"DoorKey {budget // 1000}k"] = lambda m, s: _timed(
            m, doorkey, budget, s, budget, split
        )
    else:
        worlds["DoorKey-5x5"] = lambda m, s: _timed(m, doorkey, args.episodes, s, 0, split)
    print(
        f"CPU: {cpu_name()}; seeds {args.seeds}, best of {args.repeats} alternating runs of"
        " each, CPU ms per iteration (per trial in the last row; the mean over the seeds), ratios"
        " per seed, their mean"
        " (and range)"
    )
    print(
        f"{'world':<14} {'measured':<12}"
        + "".join(f" {m:>13}" for m in methods)
        + "".join(f" {m + '/c':>17}" for m in methods[1:])
    )
    parts = (
        ("run", "whole run"),
        ("agent", "agent alone"),
        ("training", "  training"),
        ("rest", "  the rest"),
        *((("value", "    value"), ("others", "    others")) if split else ()),
        ("trial", "per trial"),
    )
    held: dict[str, dict[tuple[int, str], dict[str, float]]] = {}
    for name, run in worlds.items():
        held[name] = {}
        bests = []  # per seed: method -> part -> its best ms per iteration (or trial)
        for seed in seeds:
            best = {m: {part: float("inf") for part, _ in parts} for m in methods}
            for _ in range(args.repeats):
                for method, times in best.items():
                    got = run(method, seed)
                    held[name][seed, method] = got
                    per = 1e3 / max(1.0, got["iterations"])
                    agent = got["run"] - got["world"]
                    measured = {  # ms per iteration, but the last: ms per trial (episode)
                        "run": got["run"],
                        "agent": agent,
                        "training": got["training"],
                        "rest": agent - got["training"],
                        "value": got["value"],
                        "others": agent - got["training"] - got["value"],
                    }
                    measured = {part: seconds * per for part, seconds in measured.items()}
                    measured["trial"] = 1e3 * got["run"] / max(1, got["trials"])
                    for part, _ in parts:  # each part's best run on its own
                        times[part] = min(times[part], measured[part])
            bests.append(best)
        for part, label in parts:
            ms = [statistics.fmean(b[m][part] for b in bests) for m in methods]
            row = f"{name:<14} {label:<12}" + "".join(f" {v:>13.3f}" for v in ms)
            for m in methods[1:]:
                if not all(b["combined"][part] for b in bests):  # combined has no value module
                    row += f" {'-':>17}"
                    continue
                ratios = [b[m][part] / b["combined"][part] for b in bests]
                spread = f" ({min(ratios):.2f}-{max(ratios):.2f})" if len(ratios) > 1 else ""
                row += f" {statistics.fmean(ratios):>5.2f}{spread:>12}"
            print(row)
    print()
    print("what each run holds at its end, and its training events (the same in every repeat)")
    print(
        f"{'world':<14} {'seed':>4} {'method':<14} {'iterations':>10} {'goals':>6}"
        f" {'C-Nodes':>8} {'classes':>8} {'events':>7} {'per 1k its':>10}"
    )
    for name, runs in held.items():
        for (seed, method), got in runs.items():
            print(
                f"{name:<14} {seed:>4} {method:<14} {int(got['iterations']):>10}"
                f" {int(got['goals']):>6} {int(got['cnodes']):>8} {int(got['classes']):>8}"
                f" {int(got['events']):>7}"
                f" {1e3 * got['events'] / max(1.0, got['iterations']):>10.1f}"
            )


if __name__ == "__main__":
    main()
