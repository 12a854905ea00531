"""``bench/links_under.py``: what it reads of a memory about the links under one goal."""

from __future__ import annotations

from emdb_kg.memory import LongTermMemory
from tests.helpers import bench_module

links_under = bench_module("links_under")


def test_the_trace_tells_a_link_from_a_discarded_pair_and_an_untested_one() -> None:
    """Under the goal "Agent turned" (its C-Node's P-Node P1), goal A was linked on the
    estimate P1 in A, goal B was discarded on P1 in B at 0.966, and goal C only has an
    estimate: the trace names each, with the estimates and the discard's iteration."""
    ltm = LongTermMemory(run_id="trace")
    ltm.add_policy("turn")
    model = ltm.add_world_model("w")
    turned = ltm.add_goal("G1", label="Agent turned", origin="environment-effect", class_index=0)
    a, b, c = (
        ltm.add_goal(name, label=f"Reach {name}", origin="top-down", class_index=i)
        for i, name in ((1, "A"), (2, "B"), (3, "C"))
    )
    pnode = ltm.add_pnode("P1", class_index=4)
    ltm.add_cnode(
        "C1", goal=turned, pnode=pnode, policy=ltm.iri("policy", "turn"), world_model=model
    )
    in_a = ltm.set_containment(subset=pnode, superset=a, score=1.0, support=87)
    ltm.add_subgoal_link(a, turned, origin="bottom-up", evidence=in_a)
    in_b = ltm.set_containment(subset=pnode, superset=b, score=0.9655, support=90)
    ltm.add_discarded_link(
        b, turned, reason="not-contained", score=0.9655, evidence=in_b, iteration=5979
    )
    ltm.set_containment(subset=pnode, superset=c, score=0.5, support=12)
    lines = links_under.trace(ltm, "Agent turned")
    assert lines[0] == "  Agent turned is G1; its C-Nodes' P-Nodes: P1"
    assert lines[1] == "  bottom-up links under it: A (Reach A)"
    assert "  discarded: B (Reach B) at iteration 5979, NotContained, estimate 0.966" in lines[2]
    assert sorted(lines[3:]) == [
        "  estimate now: P1 in A (Reach A): 1.000 of 87 positives",
        "  estimate now: P1 in B (Reach B): 0.966 of 90 positives",
        "  estimate now: P1 in C (Reach C): 0.500 of 12 positives",
    ]
    assert links_under.trace(ltm, "no such goal") == []
