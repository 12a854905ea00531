"""What a world's reset and its oracle cost per episode, beside one another.

A benchmark asks every episode's optimum twice at its start (``optimum``, the fewest
policy steps, and ``optimum_primitive``, the fewest primitive steps), for the "/ oracle"
columns; a run asks the first. A MiniGrid world answers a layout once (breadth-first
search over a copy of its env) and remembers it, so what an episode pays for its oracle
depends on how often its layouts come back: DoorKey-5x5 has few, Unlock a new one almost
every episode. This prints, per world, the CPU milliseconds per episode of the reset and
of the oracle's two answers over ``--episodes`` episodes (seed 0), and how many layouts
it perceived distinct: the part of every method's wall time a benchmark spends on measuring.

Run: ``python bench/oracle_cost.py`` (a few seconds).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from emdb_kg.machine import cpu_name
from emdb_kg.runs.worlds import make_world

WORLDS = ("minigrid:MiniGrid-DoorKey-5x5-v0", "minigrid:MiniGrid-Unlock-v0", "taxi")


def measure(name: str, episodes: int) -> dict[str, float]:
    """CPU seconds per episode of the reset and of the oracle's two answers, and the
    layouts searched, over ``episodes`` resets of world ``name`` (seed 0)."""
    world = make_world(name, trials=episodes)
    world.seed(np.random.SeedSequence(0))
    missions = frozenset(m.name for m in world.missions)
    reset = oracle = 0.0
    starts = set()
    for trial in range(1, episodes + 1):
        start = time.process_time()
        begun = world.reset(trial, missions=missions)
        reset += time.process_time() - start
        starts.add(begun.perception.tobytes())
        start = time.process_time()
        for ask in ("optimum", "optimum_primitive"):
            answer = getattr(world, ask, None)
            if answer is not None:
                answer()
        oracle += time.process_time() - start
    return {
        "reset": reset / episodes,
        "oracle": oracle / episodes,
        "starts": float(len(starts)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--worlds", default=",".join(WORLDS), help="comma-separated worlds")
    args = parser.parse_args()
    print(f"CPU: {cpu_name()}; {args.episodes} episodes a world, seed 0, CPU ms per episode")
    print(f"{'world':<34} {'reset':>8} {'oracle':>8} {'oracle/reset':>12} {'distinct starts':>15}")
    for name in args.worlds.split(","):
        got = measure(name, args.episodes)
        print(
            f"{name:<34} {1e3 * got['reset']:>8.2f} {1e3 * got['oracle']:>8.2f}"
            f" {got['oracle'] / got['reset']:>12.1f} {int(got['starts']):>15}"
        )


if __name__ == "__main__":
    main()
