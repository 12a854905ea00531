"""What holds each run's mission up: its direct sub-goals, and when its effect goals were learned.

``python bench/mission_links.py results/benchmarks/taxi [--method lifelong]`` reads every
run of a benchmark folder (``emdb/<method>/seed-<S>/ltm.ttl`` and ``trials.csv``, or the
benchmark's ``episodes/<method>-seed<S>.csv``) and prints one row per run: its success over
the first and the last 100 episodes, the goals linked directly under a mission (the
``goal_tree`` query), and every environment-effect goal with the iteration its class was
learned at (``learned_classes``) and whether a chain of sub-goal links leads from it to a
mission.

Why: an effect goal that is not learned yet pulls through its exploration floor; once it is
learned the paper's rule takes the floor away, and from then on it pulls only through its
links. A step the mission needs (Taxi's pick-up) whose effect goal bottom-up discovery never
linked under the mission is then pulled by nothing but novelty.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from emdb_kg.loop.compiled import local_name
from emdb_kg.memory import LongTermMemory


def _success(path: Path) -> tuple[float, float]:
    """First-100 and last-100 success of an episodes CSV."""
    with path.open(encoding="utf-8") as handle:
        success = [int(row["success"]) for row in csv.DictReader(handle)]
    return sum(success[:100]) / 100, sum(success[-100:]) / 100


def _run(memory: LongTermMemory) -> tuple[list[str], list[tuple[str, str, bool]]]:
    """The mission's direct sub-goals (labels), and per effect goal (label, learned at,
    whether links lead from it to a mission)."""
    goals = {row["goal"]: row for row in memory.query("goals").values()}
    label = {g: str(row.get("label") or local_name(g)) for g, row in goals.items()}
    missions = {g for g, row in goals.items() if local_name(row["origin"]) == "Mission"}
    parents: dict[object, set[object]] = {}
    for row in memory.query("goal_tree").values():
        parents.setdefault(row["child"], set()).add(row["parent"])
    learned = {
        row["node"]: str(row["iteration"]) for row in memory.query("learned_classes").values()
    }

    def reaches_mission(goal: object) -> bool:
        seen, frontier = {goal}, [goal]
        while frontier:
            nxt = [p for g in frontier for p in parents.get(g, ()) if p not in seen]
            if any(p in missions for p in nxt):
                return True
            seen.update(nxt)
            frontier = nxt
        return False

    under = sorted(label[c] for c, ups in parents.items() if ups & missions)
    effects = [
        (label[g], learned.get(g, "-"), reaches_mission(g))
        for g, row in goals.items()
        if local_name(row["origin"]) == "EnvironmentEffect"
    ]
    return under, effects


def report(folder: Path, method: str) -> str:
    """The table as Markdown."""
    lines = [
        f"# What holds the mission up: {folder} ({method})",
        "",
        "| seed | success first / last 100 | under the mission | effect goals: learned at "
        "iteration, linked to a mission |",
        "|---|---|---|---|",
    ]
    for run in sorted((folder / "emdb" / method).glob("seed-*"), key=lambda p: int(p.name[5:])):
        seed = run.name[5:]
        episodes = folder / "episodes" / f"{method}-seed{seed}.csv"
        first, last = _success(episodes if episodes.exists() else run / "trials.csv")
        under, effects = _run(LongTermMemory.load(run / "ltm.ttl"))
        effect_text = "; ".join(
            f"{name}: {at}, {'linked' if linked else 'not linked'}" for name, at, linked in effects
        )
        lines.append(
            f"| {seed} | {first:.2f} / {last:.2f} | {', '.join(under) or 'none'} | {effect_text} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the table of one benchmark folder."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("folder", type=Path, help="a benchmark's output folder")
    parser.add_argument("--method", default="lifelong")
    args = parser.parse_args(argv)
    print(report(args.folder, args.method))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
