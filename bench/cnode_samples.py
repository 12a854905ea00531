"""Where a policy's C-Nodes get their points and antipoints in a DoorKey run.

Runs ``--episodes`` episodes of ``lifelong`` in DoorKey-5x5 with DoorKey's objects (the
transfer's baseline, from an empty memory, or from ``FROM``) and counts every sample the
learning rules add to a perceptual class on the steps that ran ``--policy``. It prints one
line per C-Node of that policy: its goal, the points and antipoints its P-Node's class
took, and that class's confidence at the end. A P-Node's confidence is its share of
points among its recent samples, and top-down discovery makes a goal of it only from
0.84. Then, for the C-Node of the goal labelled ``--goal``, it prints its samples by
where the robot was before the step (``choice_trace.where``, and what is in front of it).

It was written for the door's C-Node ("Door opened or closed", ``toggle``). Its P-Node
stays under 0.84 in a third of the DoorKey runs, and this shows which states its
antipoints come from.

Run: ``python bench/cnode_samples.py --seed 27 --episodes 1700``.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from rdflib.namespace import RDFS

from emdb_kg.loop.agent import Agent
from emdb_kg.perception.bank import ClassifierBank

sys.path.insert(0, str(Path(__file__).resolve().parent))
from choice_trace import where
from transfer_choice_pull import run_arguments, run_watched


def samples(source: Path | None, seed: int, episodes: int, policy: str, goal: str) -> list[str]:
    """The lines for one run (module docstring)."""
    seen: dict[str, Any] = {"policy": None, "where": "", "agent": None}
    counts: Counter[tuple[int, bool]] = Counter()
    places: Counter[tuple[int, bool, str]] = Counter()

    def watch(agent: Agent, acts: dict[str, float], chosen: str) -> None:
        world: Any = agent.world  # a MiniGrid world, whose env is the gymnasium one
        env = world.env.unwrapped
        ahead = env.grid.get(*env.front_pos)
        place = f"{where(env)}, in front: {ahead.type if ahead is not None else 'nothing'}"
        seen.update(policy=chosen, where=place, agent=agent)

    add = ClassifierBank.add_sample

    def counted(self: ClassifierBank, k: int, x: Any, label: bool, **kw: Any) -> bool:
        if seen["policy"] == policy:
            counts[(int(k), bool(label))] += 1
            places[(int(k), bool(label), str(seen["where"]))] += 1
        return add(self, k, x, label, **kw)

    ClassifierBank.add_sample = counted  # type: ignore[method-assign]
    try:
        run_watched(watch, source, seed, episodes)
    finally:
        ClassifierBank.add_sample = add  # type: ignore[method-assign]
    agent: Agent = seen["agent"]
    view = agent.view
    confidence = agent.bank.confidence()
    lines, chosen = [], None
    for c in range(len(view.cnodes)):
        if agent.domain[int(view.cnode_policy[c])] != policy:
            continue
        k = int(view.pnode_class[view.cnode_pnode[c]])
        label = str(agent.ltm.graph.value(view.goals[int(view.cnode_goal[c])], RDFS.label))
        lines.append(
            f"{label}: points {counts[(k, True)]}, antipoints {counts[(k, False)]}, "
            f"confidence {float(confidence[k]):.2f}"
        )
        if chosen is None and label == goal:
            chosen = k
    if chosen is not None:
        lines.append(f"{goal}, by where the robot was:")
        lines += [
            f"  {'point' if positive else 'antipoint'}, {place}: {n}"
            for (k, positive, place), n in places.most_common()
            if k == chosen
        ]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    run_arguments(parser, "a run's emdb/lifelong/seed-N folder (none: an empty memory)")
    parser.add_argument("--policy", default="toggle")
    parser.add_argument("--goal", default="Door opened or closed")
    args = parser.parse_args()
    for line in samples(args.source, args.seed, args.episodes, args.policy, args.goal):
        print(line)


if __name__ == "__main__":
    main()
