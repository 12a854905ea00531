"""What the lifelong method costs per iteration, against ``combined``, side by side.

For each world it runs ``combined`` and ``lifelong`` in turn, ``--repeats`` times each
(A B A B ...), in this one process and thread, and times each run's CPU time
(``time.process_time``, which another process's load moves less than the wall clock) and
its iterations (policy steps). It prints, per world, the best CPU milliseconds per
iteration of each method and their ratio. The runs are the same seeds the benchmarks use,
shorter: the fruit shop's first ``--trials`` trials, DoorKey-5x5's first ``--episodes``.

Run: ``python bench/lifelong_bench.py`` (about two minutes on one core).
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import torch

from emdb_kg.config import preset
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


def _fruit(method: str, trials: int) -> tuple[float, int]:
    start = time.process_time()
    result = run_one(preset(method), 0, trials=trials)
    return time.process_time() - start, sum(r.iterations for r in result.trials)


def _doorkey(method: str, episodes: int) -> tuple[float, int]:
    world = make_world("minigrid:MiniGrid-DoorKey-5x5-v0", trials=episodes)
    start = time.process_time()
    result = run_one(preset(method), 0, trials=episodes, world=world)
    return time.process_time() - start, sum(r.iterations for r in result.trials)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=400, help="fruit-shop trials per run")
    parser.add_argument("--episodes", type=int, default=800, help="DoorKey episodes per run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    worlds: dict[str, Callable[[str], tuple[float, int]]] = {
        "fruit shop": lambda m: _fruit(m, args.trials),
        "DoorKey-5x5": lambda m: _doorkey(m, args.episodes),
    }
    print(f"CPU: {_cpu()}; best of {args.repeats} alternating runs, CPU ms per iteration")
    print(f"{'world':<14} {'combined':>10} {'lifelong':>10} {'ratio':>7}")
    for name, run in worlds.items():
        best = {"combined": float("inf"), "lifelong": float("inf")}
        for _ in range(args.repeats):
            for method in best:
                seconds, iterations = run(method)
                best[method] = min(best[method], 1e3 * seconds / max(1, iterations))
        ratio = best["lifelong"] / best["combined"]
        print(f"{name:<14} {best['combined']:>10.3f} {best['lifelong']:>10.3f} {ratio:>7.2f}")


if __name__ == "__main__":
    main()
