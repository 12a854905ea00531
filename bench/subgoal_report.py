"""Which known sub-goals became goals in a benchmark's e-MDB runs, and how they were linked.

``python bench/subgoal_report.py results/benchmarks/doorkey-5x5`` reads the
benchmark's ``table.json`` (each run's goals matched against the world's known
sub-goals) and each run's memory (``emdb/<method>/seed-<S>/ltm.ttl``, its
``goal_tree`` query), and prints, per method, for every known sub-goal:

- in how many runs some goal matched it, and the origins of those goals
  (top-down, environment effect, ...);
- how the matching goals were linked into the tree: a sub-goal link that
  makes them a child of another goal, by the link's origin (top-down,
  bottom-up), or not linked at all.

Then, per method, the goals that match no known sub-goal, by origin.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

from emdb_kg.loop.compiled import local_name
from emdb_kg.memory import LongTermMemory


def _links(memory: LongTermMemory) -> dict[str, list[tuple[str, str]]]:
    """child goal -> [(parent goal, link origin)] from the memory's goal tree."""
    out: dict[str, list[tuple[str, str]]] = {}
    for row in memory.query("goal_tree").values():
        child, parent, origin = (local_name(row[key]) for key in ("child", "parent", "origin"))
        out.setdefault(child, []).append((parent, origin))
    return out


def report(folder: Path) -> str:
    """The report as text."""
    table = json.loads((folder / "table.json").read_text(encoding="utf-8"))
    lines = [f"# Known sub-goals in {table['world']} ({folder})", ""]
    for method, row in table["methods"].items():
        runs = [r for r in row["runs"] if r.get("goals")]
        if not runs:
            continue
        known = [k["name"] for k in runs[0]["goals"].get("known", [])]
        found: dict[str, Counter[str]] = {k: Counter() for k in known}
        linked: dict[str, Counter[str]] = {k: Counter() for k in known}
        unmatched: Counter[str] = Counter()
        for run in runs:
            goals: dict[str, Any] = run["goals"]
            origins = {g["name"]: g["origin"] for g in goals["goals"]}
            matches = goals.get("matches", {})
            memory = LongTermMemory.load(
                folder / "emdb" / method / f"seed-{run['seed']}" / "ltm.ttl"
            )
            links = _links(memory)
            for name, origin in origins.items():
                if origin == "mission":
                    continue
                target = matches.get(name)
                if target is None:
                    unmatched[origin] += 1
                    continue
                found[target][origin] += 1
                parents = links.get(name, [])
                for parent, how in parents:
                    parent_match = matches.get(parent) or origins.get(parent, "?")
                    linked[target][f"{how} under {parent_match}"] += 1
                if not parents:
                    linked[target]["not linked"] += 1
        lines.append(f"## {method} ({len(runs)} runs)")
        lines.append("")
        lines.append("| known sub-goal | runs with a match | matching goals by origin | links |")
        lines.append("|---|---|---|---|")
        for name in known:
            with_match = sum(bool(run["goals"].get("found", {}).get(name)) for run in runs)
            origins_text = ", ".join(f"{o} {n}" for o, n in found[name].most_common()) or "-"
            links_text = ", ".join(f"{h} ({n})" for h, n in linked[name].most_common()) or "-"
            lines.append(f"| {name} | {with_match}/{len(runs)} | {origins_text} | {links_text} |")
        rest = ", ".join(f"{o} {n}" for o, n in unmatched.most_common()) or "none"
        lines += ["", f"Goals matching no known sub-goal, by origin: {rest}.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the report of one benchmark folder."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("folder", type=Path, help="a benchmark's output folder")
    args = parser.parse_args(argv)
    print(report(args.folder))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
