"""Runs split by whether one C-Node's P-Node became a goal: what a missing goal costs.

For every run of a benchmark folder (``emdb/<method>/seed-N/ltm.ttl``), this looks for
the C-Node of the goal labelled ``--goal`` with the policy ``--policy``, its P-Node's
confidence at the end, and whether top-down discovery made that P-Node a goal of its own
(a goal ``emdb:derivedFrom`` it). It prints each run's line and then the two groups' end
figures: the last 100 episodes' success, primitive and policy steps per episode, the
worst 100-episode window's success, and how many C-Nodes of ``--policy`` (of any goal)
have a P-Node confident enough to become a goal (``TopDownConfig.min_confidence``).

The C-Node this was written for is the DoorKey door's (``--goal "Door opened or closed"
--policy toggle``). Its P-Node holds the states where toggling opens the door, with the
key in hand and facing the door. The goal made from it is the one with a ``go_to_door``
C-Node for the states with the key in hand. Without it, only novelty takes the robot
from the key to the door.

Run: ``python bench/pnode_goal_split.py results/benchmarks/doorkey-5x5``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import cast

from rdflib import Graph, Literal

from emdb_kg.loop.topdown import TopDownConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lifelong_report import WINDOW, episodes

QUERY = """
PREFIX emdb: <https://w3id.org/emdb-kg/ontology#>
PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>
SELECT ?confidence (COUNT(?derived) AS ?goals) WHERE {
  ?cnode emdb:hasGoal ?goal ; emdb:hasPNode ?pnode ; emdb:hasPolicy ?policy .
  ?goal rdfs:label ?label .
  FILTER (STR(?label) = STR(?wanted) && STRENDS(STR(?policy), CONCAT("/", ?name)))
  OPTIONAL { ?pnode emdb:confidence ?confidence }
  OPTIONAL { ?derived emdb:derivedFrom ?pnode }
} GROUP BY ?cnode ?confidence ORDER BY ?cnode
"""


CONFIDENT = """
PREFIX emdb: <https://w3id.org/emdb-kg/ontology#>
SELECT (COUNT(?cnode) AS ?n) WHERE {
  ?cnode emdb:hasPNode ?pnode ; emdb:hasPolicy ?policy .
  ?pnode emdb:confidence ?confidence .
  FILTER (STRENDS(STR(?policy), CONCAT("/", ?name)) && ?confidence >= ?least)
}
"""


def confident_cnodes(graph: Graph, policy: str) -> int:
    """How many C-Nodes of ``policy`` have a P-Node at top-down's confidence or more."""
    least = Literal(TopDownConfig().min_confidence)
    rows = list(graph.query(CONFIDENT, initBindings={"name": Literal(policy), "least": least}))
    return int(cast(tuple[Literal], rows[0])[0])


def pnode_goal(graph: Graph, goal: str, policy: str) -> tuple[float | None, bool] | None:
    """The first such C-Node's P-Node's confidence and whether a goal was made from that
    P-Node; None when the run has no such C-Node."""
    bindings = {"wanted": Literal(goal), "name": Literal(policy)}
    for row in graph.query(QUERY, initBindings=bindings):
        confidence, goals = cast(tuple[Literal | None, Literal], row)
        return (None if confidence is None else float(confidence)), int(goals) > 0
    return None


def split(folder: Path, method: str, goal: str, policy: str) -> list[str]:
    """The lines for one benchmark folder (module docstring)."""
    table = json.loads((folder / "table.json").read_text())
    groups: dict[str, list[tuple[float, ...]]] = {"with": [], "without": []}
    lines = []
    for run in table["methods"][method]["runs"]:
        seed = run["seed"]
        graph = Graph()
        graph.parse(folder / "emdb" / method / f"seed-{seed}" / "ltm.ttl")
        found = pnode_goal(graph, goal, policy)
        confident = confident_cnodes(graph, policy)
        data = episodes(folder, method, run)
        success = [float(r["success"]) for r in data]
        primitive = [float(r["primitive_steps"]) for r in data]
        steps = [float(r["policy_steps"]) for r in data]
        windows = [
            statistics.fmean(success[i : i + WINDOW])
            for i in range(0, max(1, len(success) - WINDOW + 1), WINDOW)
        ]
        figures = (
            statistics.fmean(success[-WINDOW:]),
            statistics.fmean(primitive[-WINDOW:]),
            statistics.fmean(steps[-WINDOW:]),
            min(windows),
            confident,
        )
        made = found is not None and found[1]
        groups["with" if made else "without"].append(figures)
        confidence = "-" if found is None or found[0] is None else f"{found[0]:.2f}"
        lines.append(
            f"seed {seed}: P-Node confidence {confidence}, "
            f"{'a goal' if made else 'no goal'}; last 100 success {figures[0]:.2f}, "
            f"{figures[2]:.2f} policy steps; {confident} confident {policy} C-Nodes"
        )
    for name, rows in groups.items():
        if not rows:
            continue
        lines.append(
            f"{name} the goal: {len(rows)} runs; last 100 success "
            f"{statistics.fmean(r[0] for r in rows):.3f}, "
            f"{statistics.fmean(r[1] for r in rows):.2f} primitive and "
            f"{statistics.fmean(r[2] for r in rows):.2f} policy steps per episode; "
            f"worst 100-episode window {min(r[3] for r in rows):.2f} "
            f"(mean over the runs {statistics.fmean(r[3] for r in rows):.3f}); "
            f"{statistics.fmean(r[4] for r in rows):.2f} confident {policy} C-Nodes a run"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folder", type=Path, help="an emdb-kg benchmark --out folder")
    parser.add_argument("--method", default="lifelong")
    parser.add_argument("--goal", default="Door opened or closed")
    parser.add_argument("--policy", default="toggle")
    args = parser.parse_args()
    for line in split(args.folder, args.method, args.goal, args.policy):
        print(line)


if __name__ == "__main__":
    main()
