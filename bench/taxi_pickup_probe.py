"""What a finished Taxi run would do where picking the passenger up is right.

Loads the newest checkpoint of an e-MDB run in Taxi (a benchmark's
``emdb/METHOD/seed-N`` folder) and puts its agent, as it ended, in each of the twelve
pick-up states (the taxi at the landmark where the passenger waits, each destination),
without stepping the world. For each it prints the pick-up's activation and the most
active other policy, whether a rule of ``lifelong`` chose (``exploit`` or the returns:
then only the chosen policy is active), and the activation of the P-Node of each of the
pick-up's C-Nodes, with that C-Node's goal: a landmark where the C-Node of the
mission-linked goal is silent is one the pick-up has to win by the softmax's draw.

The probe reads the agent's activations as the loop computes them (its caches, not its
memory or its bank, are touched), so the run's folder is left as it was.

Run: ``python bench/taxi_pickup_probe.py results/benchmarks/taxi-200k/emdb/lifelong/seed-0``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rdflib.namespace import RDFS

from emdb_kg.runs.checkpoint import latest_checkpoint
from emdb_kg.runs.experiments import agent_at
from emdb_kg.runs.worlds import make_world

LANDMARKS = "RGYB"


def probe(folder: Path) -> list[str]:
    """One line per pick-up state (see the module docstring)."""
    checkpoint = latest_checkpoint(folder)
    if checkpoint is None:
        raise SystemExit(f"no checkpoint in {folder}")
    world = make_world("taxi", trials=1)
    agent = agent_at(checkpoint, world)
    memory = agent.ltm
    agent.refresh_view()
    view = agent.view
    labels = {s: str(o) for s, o in memory.graph.subject_objects(RDFS.label)}
    taxi = world.taxi  # type: ignore[attr-defined]
    pick = agent.domain.index("pick_up")
    mine = [c for c in range(len(view.cnodes)) if int(view.cnode_policy[c]) == pick]
    lines = []
    for passenger in range(4):
        for destination in range(4):
            if destination == passenger:
                continue
            row, col = taxi.locs[passenger]
            agent.perceive(world.perceive(taxi.encode(row, col, passenger, destination)))  # type: ignore[attr-defined]
            agent.skipped.clear()
            acts = agent.policy_activations()
            classes = agent.class_activations()
            other = max((a, n) for n, a in acts.items() if n != "pick_up")
            pnodes = ", ".join(
                f"{labels.get(view.goals[int(view.cnode_goal[c])], '?')}: "
                f"{float(classes[int(view.pnode_class[view.cnode_pnode[c]])]):.2f}"
                for c in mine
                if float(classes[int(view.pnode_class[view.cnode_pnode[c]])]) > 0.05
            )
            lines.append(
                f"passenger at {LANDMARKS[passenger]}, to {LANDMARKS[destination]}: "
                f"pick_up {acts['pick_up']:.2f}, best other {other[1]} {other[0]:.2f}"
                f"{', chosen by a rule' if agent.exploited else ''}; "
                f"pick-up C-Nodes' P-Nodes active: {pnodes or 'none'}"
            )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folder", type=Path, help="an e-MDB run's folder in Taxi")
    args = parser.parse_args()
    print("\n".join(probe(args.folder)))


if __name__ == "__main__":
    main()
