"""How well novelty's exploration does alone in a world: shuffled cycles of its policies.

``python bench/novelty_cycle.py --world minigrid:MiniGrid-DoorKey-5x5-v0`` plays
``--episodes`` trials of the world with no learning at all, choosing each policy as
e-MDB's novelty policy orders them (every policy once, in a shuffled order, then a new
shuffle), and beside it uniformly random policies; prints the success rate of each. It
says how much of e-MDB's early success exploration alone explains.
"""

from __future__ import annotations

import argparse

import numpy as np

from emdb_kg.loop.novelty import NoveltyCycle
from emdb_kg.runs.worlds import make_world


def success_rate(world_name: str, episodes: int, seed: int, *, shuffled: bool) -> float:
    """The share of ``episodes`` trials that end at the terminal mission."""
    world = make_world(world_name, trials=episodes)
    world.seed(np.random.SeedSequence(seed))
    rng = np.random.default_rng(seed + 1)
    missions = frozenset(m.name for m in world.missions)
    n = len(world.policy_names)
    names = [str(i) for i in range(n)]
    cycle = NoveltyCycle()  # the novelty policy's own cycle
    wins = 0
    for trial in range(1, episodes + 1):
        world.reset(trial, missions=missions)
        for _ in range(world.trial_length):
            policy = int(cycle.next_policy(names, rng)) if shuffled else int(rng.integers(n))
            outcome = world.step(policy)
            if outcome.terminal or outcome.truncated:
                break
        wins += bool(outcome.terminal)
    return wins / episodes


def main() -> None:
    """Print both success rates."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--world", default="minigrid:MiniGrid-DoorKey-5x5-v0")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{args.world}, {args.episodes} episodes, seed {args.seed}")
    for label, shuffled in (("shuffled cycles (novelty)", True), ("uniformly random", False)):
        rate = success_rate(args.world, args.episodes, args.seed, shuffled=shuffled)
        print(f"  {label:<26} success {rate:.2f}")


if __name__ == "__main__":
    main()
