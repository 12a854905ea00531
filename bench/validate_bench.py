"""Big memories: ``emdb-kg info``, ``query goals`` and ``validate`` at 10^5 and 10^6 triples.

The memory is a real one: a 750-trial ``combined`` run (seed 0) gives about 1,600 triples
(goals, P-Nodes, C-Nodes, links, discarded links, containments, drives, needs); its
N-Triples are copied with every instance IRI renamed (``mem:goal/G1`` -> ``mem:goal/G1.7``)
until the memory holds the size asked for, and saved as Turtle by ``LongTermMemory.save``.

Each command runs as the user runs it, ``python -m emdb_kg ...`` in a process of its own;
its wall time and CPU time (user + system, which a busy machine does not inflate) are
printed. ``validate (pySHACL)`` is the engine ``validate`` had before: pySHACL on the
memory's rdflib graph with the ontology mixed in, stopped at the cap (``--cap``, 240 s).

Run: ``python bench/validate_bench.py [--sizes 100000 1000000] [--cap 240]``.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from emdb_kg.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable


def run_memory(trials: int = 750) -> tuple[str, str]:
    """The N-Triples of a ``combined`` run's memory, and the run's memory namespace."""
    from emdb_kg.config import preset
    from emdb_kg.runs.experiments import run_one

    memory = run_one(preset("combined"), seed=0, trials=trials).memory
    with tempfile.TemporaryDirectory() as tmp:
        path = memory.save(Path(tmp) / "ltm.nt")
        return path.read_text(encoding="utf-8"), str(memory.ns)


def replicate(ntriples: str, namespace: str, triples: int, out: Path) -> int:
    """Write to ``out`` (Turtle) a memory of at least ``triples`` triples: copies of
    ``ntriples`` whose instance IRIs carry the copy's number. Returns its size."""
    from emdb_kg.memory import LongTermMemory

    lines = ntriples.count("\n")
    instance = re.compile(rf"<({re.escape(namespace)}[^/>]+/[^>]+)>")
    copies = -(-triples // lines)
    text = "".join(
        instance.sub(lambda m, k=k: f"<{m.group(1)}.{k}>", ntriples)  # type: ignore[misc]
        for k in range(copies)
    )
    nt = out.with_suffix(".nt")
    nt.write_text(text, encoding="utf-8")
    memory = LongTermMemory.load(nt)
    memory.save(out)
    nt.unlink()
    return len(memory)


def old_validate(path: str) -> int:
    """``validate`` as it was: pySHACL over the memory's rdflib graph (exit 0/1)."""
    import pyshacl
    from rdflib import Graph

    from emdb_kg.memory import LongTermMemory
    from emdb_kg.memory.resources import ontology_graph, shapes_graph

    data = Graph()
    data += LongTermMemory.load(path).graph
    conforms, _, _ = pyshacl.validate(
        data, shacl_graph=shapes_graph(), ont_graph=ontology_graph(), inference="none"
    )
    return 0 if conforms else 1


def timed(command: list[str], cap: float) -> tuple[str, str]:
    """The wall and CPU seconds of ``command`` as a child process, or ``> cap``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    try:
        subprocess.run(command, check=False, timeout=cap, env=env, capture_output=True)
    except subprocess.TimeoutExpired:
        return f"> {cap:.0f}", "-"
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return f"{wall:.1f}", f"{cpu:.1f}"


def main() -> None:
    """Build each size's memory and print one table of the commands' times."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    parser.add_argument("--cap", type=float, default=240.0, help="seconds for each command")
    args = parser.parse_args()
    print(f"CPU: {cpu_name()}; load average {os.getloadavg()[0]:.1f}")
    ntriples, namespace = run_memory()
    cli = [PYTHON, "-m", "emdb_kg"]
    header = f"{'command':<22} {'triples':>10} {'MB':>6} {'wall s':>8} {'CPU s':>7}"
    print(header)
    print("-" * len(header))
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            path = Path(tmp) / f"ltm-{size}.ttl"
            triples = replicate(ntriples, namespace, size, path)
            megabytes = path.stat().st_size / 1e6
            commands = {
                "info": [*cli, "info", str(path)],
                "query goals": [*cli, "query", str(path), "goals"],
                "validate": [*cli, "validate", str(path)],
                "validate (pySHACL)": [PYTHON, __file__, "--old-validate", str(path)],
            }
            for name, command in commands.items():
                wall, cpu = timed(command, args.cap)
                print(f"{name:<22} {triples:>10,} {megabytes:>6.0f} {wall:>8} {cpu:>7}")
    print("wall: elapsed seconds; CPU: user + system seconds of the command's process")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--old-validate":
        sys.exit(old_validate(sys.argv[2]))
    main()
