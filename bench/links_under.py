"""Why bottom-up discovery linked (or did not link) goals under one goal, memory by memory.

Bottom-up discovery links a learned goal G under the goal U of a C-Node when their classes
say that one lies inside the other: G's class and the C-Node's P-Node's. The pass that
first walks such a pair records it if the estimate passes (every stored positive accepted,
``ProspectionConfig.min_score``), and otherwise discards it for good. For the goal labelled
``--goal`` (default "Agent turned", the effect goal whose bottom-up links pulled the
transfer's slow runs, ``docs/results/contradiction/transfer-slow-runs.txt``), this prints,
for each saved memory:

- the goal's C-Nodes' P-Nodes;
- the bottom-up links under it;
- every pair under it that a pass discarded, with the estimate at that moment and when;
- the latest stored containment estimates between those P-Nodes and goals.

This tells a link that formed from one that was never tested, and from one discarded when
its estimate fell short by a few samples.

Run: ``python bench/links_under.py RUN/emdb/lifelong/seed-N ...`` (folders holding
``ltm.ttl``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rdflib import URIRef

from emdb_kg.loop.compiled import local_name
from emdb_kg.memory import LongTermMemory


def _short(iri: object) -> str:
    """An IRI's last segment (a query cell or its text)."""
    return local_name(URIRef(str(iri)))


def trace(memory: LongTermMemory, label: str) -> list[str]:
    """The lines :func:`main` prints for one memory (empty if it has no such goal)."""
    labels = {str(r["goal"]): str(r.get("label") or "") for r in memory.query("goals").values()}
    goals = [g for g, text in labels.items() if text == label]
    if not goals:
        return []
    goal = goals[0]

    def named(iri: object) -> str:
        text = labels.get(str(iri), "")
        return f"{_short(iri)} ({text})" if text else _short(iri)

    pnodes = {str(r["pnode"]) for r in memory.query("cnodes").values() if str(r["goal"]) == goal}
    lines = [
        f"  {label} is {_short(goal)}; its C-Nodes' P-Nodes: "
        + (", ".join(sorted(_short(p) for p in pnodes)) or "none")
    ]
    linked = [
        named(r["child"])
        for r in memory.query("goal_tree").values()
        if str(r["parent"]) == goal and local_name(r["origin"]) == "BottomUp"
    ]
    lines.append("  bottom-up links under it: " + ("; ".join(linked) or "none"))
    for r in memory.query("discarded_links").values():
        if str(r["upstream"]) == goal and r.get("evidence") is not None:
            lines.append(
                f"  discarded: {named(r['goal'])} at iteration {r['iteration']},"
                f" {local_name(r['reason'])}, estimate {float(r['score']):.3f}"
                f" ({local_name(r['evidence'])})"
            )
    for r in memory.query("containments").values():
        subset, superset = str(r["subset"]), str(r["superset"])
        if subset in pnodes or superset in pnodes:
            lines.append(
                f"  estimate now: {named(subset)} in {named(superset)}:"
                f" {float(r['score']):.3f} of {r['support']} positives"
            )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="folders holding ltm.ttl")
    parser.add_argument("--goal", default="Agent turned", help="the goal's label")
    args = parser.parse_args()
    for run in args.runs:
        lines = trace(LongTermMemory.load(run / "ltm.ttl"), args.goal)
        print(f"{run}:")
        print("\n".join(lines) if lines else f"  no goal labelled {args.goal!r}")


if __name__ == "__main__":
    main()
