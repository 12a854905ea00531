"""The split of runs by whether a C-Node's P-Node became a goal
(``bench/pnode_goal_split.py``) reads each run's memory and episodes."""

from __future__ import annotations

import json
from pathlib import Path

from rdflib import Graph, Literal, Namespace
from rdflib.namespace import RDFS

from emdb_kg.memory.vocab import EMDB
from tests.helpers import bench_module, write_episodes

split = bench_module("pnode_goal_split")
MEM = Namespace("https://example.org/mem/")


def _run(
    folder: Path, seed: int, won: list[int], steps: int, confidence: float, made: bool
) -> None:
    """A run's episodes and a memory with the door's toggle C-Node; its P-Node has the
    confidence given and, if ``made``, a top-down goal derived from it."""
    write_episodes(folder, seed, won, steps=steps)
    graph = Graph()
    graph.add((MEM.door, RDFS.label, Literal("Door opened or closed")))
    graph.add((MEM.c1, EMDB.hasGoal, MEM.door))
    graph.add((MEM.c1, EMDB.hasPNode, MEM.p1))
    graph.add((MEM.c1, EMDB.hasPolicy, MEM["policy/toggle"]))
    graph.add((MEM.p1, EMDB.confidence, Literal(confidence)))
    graph.add((MEM.c2, EMDB.hasGoal, MEM.door))  # another policy's C-Node: not read
    graph.add((MEM.c2, EMDB.hasPNode, MEM.p2))
    graph.add((MEM.c2, EMDB.hasPolicy, MEM["policy/go_to_door"]))
    if made:
        graph.add((MEM.g2, EMDB.derivedFrom, MEM.p1))
    run = folder / "emdb" / "lifelong" / f"seed-{seed}"
    run.mkdir(parents=True)
    graph.serialize(run / "ltm.ttl", format="turtle")


def test_runs_are_grouped_by_whether_the_pnode_became_a_goal(tmp_path: Path) -> None:
    """Seed 1 made the goal and ends at 1.00 in 5 steps; seed 2 did not (confidence 0.40)
    and ends at 0.50 in 9, its worst window 0.25."""
    _run(tmp_path, 1, [1] * 200, 5, 1.0, True)
    _run(tmp_path, 2, [0, 0, 0, 1] * 25 + [0, 1] * 50, 9, 0.4, False)
    runs = [{"seed": 1}, {"seed": 2}]
    (tmp_path / "table.json").write_text(json.dumps({"methods": {"lifelong": {"runs": runs}}}))
    lines = split.split(tmp_path, "lifelong", "Door opened or closed", "toggle")
    assert lines[0] == (
        "seed 1: P-Node confidence 1.00, a goal; last 100 success 1.00, 5.00 policy steps; "
        "1 confident toggle C-Nodes"
    )
    assert lines[1] == (
        "seed 2: P-Node confidence 0.40, no goal; last 100 success 0.50, 9.00 policy steps; "
        "0 confident toggle C-Nodes"
    )
    assert lines[2].startswith("with the goal: 1 runs; last 100 success 1.000, 5.00 primitive")
    assert lines[3] == (
        "without the goal: 1 runs; last 100 success 0.500, 9.00 primitive and 9.00 policy "
        "steps per episode; worst 100-episode window 0.25 (mean over the runs 0.250); "
        "0.00 confident toggle C-Nodes a run"
    )
