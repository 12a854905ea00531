"""Memory benchmark: LongTermMemory on its embedded Oxigraph store against bare pyoxigraph.

For N goals (each a sub-goal of a random earlier one, with a P-Node, a C-Node and a
containment estimate per goal) it times, at N = 10,000 and 100,000:

``insert``
    every node written through ``LongTermMemory`` in one ``batch()``, against one
    ``pyoxigraph.Store.extend`` of the same quads, built beforehand (torch, whose
    objects slow Python's garbage collector, is imported only after these timings);
``save``
    ``LongTermMemory.save`` (Turtle, through a temporary file, fsync'ed and renamed)
    against ``Store.dump`` of the same graph to a file;
``load``
    ``LongTermMemory.load`` of that file against ``Store.load`` of it;
``bottom_up``
    the ``bottom_up_links`` query with the default thresholds (what prospection runs,
    ``emdb_kg.discovery.bottom_up_links``) on a memory where every goal and P-Node is
    learned and each P-Node also lies, by an estimate, in a random other goal, against
    the same query text with the same bindings on a bare store of the same quads.

Each figure is the best of 5 runs (of 1 at 100,000 goals); each run times
LongTermMemory and bare pyoxigraph in turn, as a shared machine's speed drifts.

The ratio is LongTermMemory's time over bare pyoxigraph's (the performance budget:
load, save and bulk insert within 2x, the bottom-up query <= 200 ms at 10k goals).
Run: ``python bench/memory_bench.py [N ...]``.
"""

from __future__ import annotations

import gc
import random
import resource
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import pyoxigraph as ox
from rdflib import XSD, Literal, URIRef

from emdb_kg.machine import cpu_name
from emdb_kg.memory import LongTermMemory
from emdb_kg.memory.resources import query_text

SIZES = (10_000, 100_000)
RUN = "bench"
GRAPH = ox.NamedNode(f"https://w3id.org/emdb-kg/memory/{RUN}/")


def build(ltm: LongTermMemory, n: int, *, learned: bool = False, seed: int = 0) -> None:
    """Write ``n`` goals with their P-Nodes, C-Nodes, links and containments into ``ltm``.

    With ``learned``, every goal and P-Node is also marked learned, and each P-Node
    gets a second estimate, inside a random other goal, which passes the default
    thresholds (score 1.0) half of the time: the bottom-up query then has work to do.
    """
    rng = random.Random(seed)
    policy = ltm.add_policy("pick_fruit")
    world = ltm.add_world_model("fruit_shop")
    goals: list[URIRef] = []
    for i in range(n):
        goal = ltm.add_goal(f"G{i}", label=f"goal {i}", origin="top-down", class_index=2 * i)
        pnode = ltm.add_pnode(f"P{i}", class_index=2 * i + 1)
        ltm.add_cnode(f"C{i}", goal=goal, pnode=pnode, policy=policy, world_model=world)
        if goals:
            ltm.add_subgoal_link(goal, rng.choice(goals), origin="top-down")
        ltm.set_containment(subset=pnode, superset=goal, score=rng.random(), support=10)
        goals.append(goal)
        if learned:
            ltm.mark_learned(goal, iteration=2 * i, confidence=0.97)
            ltm.mark_learned(pnode, iteration=2 * i + 1, confidence=0.9)
    if learned:
        for i in range(n):
            other = rng.randrange(n - 1)
            other += other >= i
            score = 1.0 if rng.random() < 0.5 else rng.random()
            ltm.set_containment(
                subset=ltm.iri("pnode", f"P{i}"), superset=goals[other], score=score, support=10
            )


def best(run: Callable[[], int], repeat: int) -> tuple[float, int]:
    """The best wall time of ``repeat`` calls of ``run``, and what its last call returned."""
    fastest, result = float("inf"), 0
    for _ in range(repeat):
        start = time.perf_counter()
        result = run()
        fastest = min(fastest, time.perf_counter() - start)
    return fastest, result


def measure_io(n: int, folder: Path, repeat: int) -> list[tuple[str, int, float, float]]:
    """(operation, triples, LongTermMemory s, bare pyoxigraph s) of insert, save and load,
    each the best of ``repeat`` runs.

    Each run times LongTermMemory and bare pyoxigraph one after the other, so a slow
    spell of a shared machine falls on both sides rather than on one side's runs.
    """
    path = folder / f"ltm-{n}.ttl"
    quads: list[ox.Quad] = []
    prefixes: dict[str, str] = {}
    triples = 0
    t_insert = t_save = t_load = b_insert = b_save = b_load = float("inf")
    for _ in range(repeat):
        ltm = LongTermMemory(run_id=RUN)
        start = time.perf_counter()
        with ltm.batch():
            build(ltm, n)
        t_insert = min(t_insert, time.perf_counter() - start)
        start = time.perf_counter()
        ltm.save(path)
        t_save = min(t_save, time.perf_counter() - start)
        if not quads:  # the bare side's input: the same quads, built beforehand
            triples = len(ltm)
            prefixes = {p: str(ns) for p, ns in ltm.graph.namespaces()}
            quads = [
                ox.Quad(t.subject, t.predicate, t.object, GRAPH)
                for t in ox.parse(path=path, format=ox.RdfFormat.TURTLE)
            ]
        del ltm
        gc.collect()

        bare = ox.Store()
        start = time.perf_counter()
        bare.extend(quads)
        b_insert = min(b_insert, time.perf_counter() - start)
        start = time.perf_counter()
        bare.dump(folder / "bare.ttl", ox.RdfFormat.TURTLE, from_graph=GRAPH, prefixes=prefixes)
        b_save = min(b_save, time.perf_counter() - start)
        del bare
        gc.collect()

        start = time.perf_counter()
        ox.Store().load(path=path, format=ox.RdfFormat.TURTLE, to_graph=GRAPH)
        b_load = min(b_load, time.perf_counter() - start)
        gc.collect()
        start = time.perf_counter()
        LongTermMemory.load(path)
        t_load = min(t_load, time.perf_counter() - start)
        gc.collect()
    return [
        ("insert", triples, t_insert, b_insert),
        ("save", triples, t_save, b_save),
        ("load", triples, t_load, b_load),
    ]


def repeat(n: int) -> int:
    """How many runs each figure is the best of: 5, or 1 at 100,000 goals and more."""
    return 5 if n < 100_000 else 1


def measure_bottom_up(n: int, folder: Path, repeat: int) -> tuple[str, int, float, float]:
    """(operation, triples, LongTermMemory s, bare pyoxigraph s) of the bottom-up query,
    each the best of ``repeat`` runs; one store at a time is in memory."""
    from emdb_kg.config import MethodConfig  # imports torch: kept out of the timings above

    config = MethodConfig().prospection
    bindings = {
        "minScore": Literal(float(config.min_score), datatype=XSD.double),
        "minSupport": Literal(int(config.containment.min_support)),
    }
    learned = LongTermMemory(run_id=RUN)
    with learned.batch():
        build(learned, n, learned=True)
    triples = len(learned)
    nt = learned.save(folder / f"learned-{n}.nt")
    t_query, rows = best(partial(_count, learned, bindings), repeat)
    del learned
    gc.collect()

    bare = ox.Store()
    bare.load(path=nt, format=ox.RdfFormat.N_TRIPLES, to_graph=GRAPH)
    text = query_text("bottom_up_links")
    substitutions: dict[ox.Variable, Any] = {
        ox.Variable(name): ox.Literal(str(value), datatype=ox.NamedNode(str(value.datatype)))
        for name, value in bindings.items()
    }
    b_query, bare_rows = best(partial(_count_bare, bare, text, substitutions), repeat)
    if rows != bare_rows or rows == 0:
        raise RuntimeError(f"bottom_up_links: {rows} rows, bare {bare_rows}")
    return (f"bottom_up ({rows:,} rows)", triples, t_query, b_query)


def _count(ltm: LongTermMemory, bindings: dict[str, Literal]) -> int:
    return len(ltm.query("bottom_up_links", **bindings))


def _count_bare(store: ox.Store, text: str, substitutions: dict[ox.Variable, Any]) -> int:
    solutions = store.query(text, default_graph=GRAPH, substitutions=substitutions)
    assert isinstance(solutions, ox.QuerySolutions)
    return len(list(solutions))


def main(sizes: tuple[int, ...] = SIZES) -> None:
    """Print one table: every operation at every size, with its ratio to bare pyoxigraph."""
    print(f"CPU: {cpu_name()}; pyoxigraph {ox.__version__}")
    header = (
        f"{'operation':<26} {'N goals':>8} {'triples':>10} {'LTM s':>9} {'bare s':>9} {'ratio':>7}"
    )
    print(header)
    print("-" * len(header))
    with tempfile.TemporaryDirectory() as tmp:
        rows = [(n, row) for n in sizes for row in measure_io(n, Path(tmp), repeat(n))]
        rows += [(n, measure_bottom_up(n, Path(tmp), repeat(n))) for n in sizes]
        for n, (op, triples, ours, bare) in rows:
            print(f"{op:<26} {n:>8,} {triples:>10,} {ours:>9.3f} {bare:>9.3f} {ours / bare:>6.2f}x")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print(f"ratio = LongTermMemory seconds / bare pyoxigraph seconds; peak RSS {peak:.1f} GB")


if __name__ == "__main__":
    main(tuple(int(a) for a in sys.argv[1:]) or SIZES)
