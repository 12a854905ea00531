"""Put one method's runs from another benchmark into a benchmark's folder.

When a change moves one method's numbers and no other's (the others' recorded series
pass byte for byte, so running them again writes the same episodes), rerunning every
method of every world costs hours for rows that cannot change; and the other way round, a
method whose runs still stand can join a table the others were run again for. This copies
``--method``'s episodes, run folders and table entry from ``SOURCE`` into ``DEST`` (the
same world, budget and seeds, checked), writes ``DEST``'s ``table.md`` from the merged
table, redraws its curves, and says in the table which invocation each row came from.
A ``DEST`` that keeps only its table (a folder of ``docs/results``, whose runs were not
committed) gets the table entry alone, and its note says the curves are the earlier ones.

Run: ``python bench/merge_benchmark.py SOURCE DEST --method lifelong``.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from emdb_kg.runs.benchmark import _markdown, redraw_curves

SAME = ("world", "world_options", "runs", "steps", "seeds", "window")
"""What the two benchmarks must share (``from_memory`` may name another copy of the same
earlier benchmark; ``DEST``'s stays)."""


def merge(source: Path, dest: Path, method: str, note: str) -> None:
    """Replace ``dest``'s runs of ``method`` by ``source``'s (see the module docstring)."""
    new = json.loads((source / "table.json").read_text(encoding="utf-8"))
    old = json.loads((dest / "table.json").read_text(encoding="utf-8"))
    differ = [k for k in SAME if new.get(k) != old.get(k)]
    if differ:
        raise SystemExit(f"{source} and {dest} differ in {', '.join(differ)}")
    if method not in new["methods"]:
        raise SystemExit(f"{source} has no runs of {method}")
    kept = (dest / "episodes").is_dir()  # else a committed table alone (docs/results/...)
    if not kept:
        note += "; DEST keeps no episodes, so its curves.png still draws the earlier runs"
    for seed in new["seeds"] if kept else ():
        name = f"{method}-seed{seed}.csv"
        shutil.copyfile(source / "episodes" / name, dest / "episodes" / name)
        runs = dest / "emdb" / method / f"seed-{seed}"
        if (source / "emdb" / method).is_dir():
            shutil.rmtree(runs, ignore_errors=True)
            shutil.copytree(source / "emdb" / method / f"seed-{seed}", runs)
    methods = dict(old["methods"])
    methods[method] = new["methods"][method]
    old["methods"] = methods
    old.setdefault("merged", {})[method] = note
    (dest / "table.json").write_text(json.dumps(old, indent=2) + "\n", encoding="utf-8")
    merged = "".join(f"- {m}: {n}\n" for m, n in old["merged"].items())
    (dest / "table.md").write_text(
        _markdown(old)
        + "\nRows from another invocation than the rest of the table (each note says which):\n\n"
        + merged,
        encoding="utf-8",
    )
    if kept:
        redraw_curves(dest)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path)
    parser.add_argument("dest", type=Path)
    parser.add_argument("--method", required=True)
    parser.add_argument("--note", required=True, help="which commit and machine ran SOURCE")
    args = parser.parse_args()
    merge(args.source, args.dest, args.method, args.note)
    print(f"merged {args.method} from {args.source} into {args.dest}")


if __name__ == "__main__":
    main()
