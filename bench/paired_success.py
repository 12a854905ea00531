"""Two versions' runs compared seed by seed: first- and last-100 success, paired.

A screen of a change runs the same seeds from the same memories under two versions of the
code; the seeds' spread is several times any change worth keeping, so the comparison that
says something is the paired one. ``A`` and ``B`` are comma-separated benchmark folders
(each with ``episodes/METHOD-seedN.csv``, as ``emdb-kg benchmark --out`` writes them;
several folders make one version's seeds, e.g. ``--seed 0`` and ``--seed 10``). For the
seeds both hold it prints each version's mean and standard deviation of the first 100
episodes' success, the mean of the last 100 and the worst, how many runs start below 0.85,
then the mean paired difference A - B with its standard error and how many seeds are
better and worse, and every seed's pair.

Run: ``python bench/paired_success.py r/new/transfer-doorkey-0,r/new/transfer-doorkey-10
r/old/transfer-doorkey-0,r/old/transfer-doorkey-10``.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from emdb_kg.runs.benchmark import read_episodes

WINDOW = 100
LOW = 0.85


def successes(folders: list[Path], method: str) -> dict[int, tuple[float, float]]:
    """Per seed, the success over a run's first and last ``WINDOW`` episodes."""
    out: dict[int, tuple[float, float]] = {}
    for folder in folders:
        for path in sorted((folder / "episodes").glob(f"{method}-seed*.csv")):
            seed = int(path.stem.rsplit("seed", 1)[1])
            won = [float(e.success) for e in read_episodes(path, method, seed).episodes]
            if not won:
                continue
            first, last = won[:WINDOW], won[-WINDOW:]
            out[seed] = (sum(first) / len(first), sum(last) / len(last))
    return out


def _spread(values: list[float]) -> float:
    return statistics.stdev(values) if len(values) > 1 else 0.0


def paired(a: list[Path], b: list[Path], method: str = "lifelong") -> list[str]:
    """The lines of the comparison (module docstring)."""
    runs = {"A": successes(a, method), "B": successes(b, method)}
    seeds = sorted(set(runs["A"]) & set(runs["B"]))
    if not seeds:
        raise SystemExit(f"no seed of {method} is in both A and B")
    lines = [f"{len(seeds)} seeds in both: {', '.join(map(str, seeds))}"]
    for name, got in runs.items():
        first = [got[s][0] for s in seeds]
        last = [got[s][1] for s in seeds]
        lines.append(
            f"{name}: first {WINDOW} {statistics.mean(first):.3f} ± {_spread(first):.3f},"
            f" last {WINDOW} {statistics.mean(last):.3f} (worst {min(last):.2f}),"
            f" {sum(v < LOW for v in first)} below {LOW}"
        )
    diff = [runs["A"][s][0] - runs["B"][s][0] for s in seeds]
    error = _spread(diff) / len(diff) ** 0.5
    lines.append(
        f"A - B, first {WINDOW}: {statistics.mean(diff):+.3f} ± {error:.3f} (standard error),"
        f" A better in {sum(d > 0 for d in diff)}, worse in {sum(d < 0 for d in diff)}"
    )
    lines.append(
        "per seed, A / B: "
        + " ".join(f"{s}:{runs['A'][s][0]:.2f}/{runs['B'][s][0]:.2f}" for s in seeds)
    )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("a", help="version A's benchmark folders, comma-separated")
    parser.add_argument("b", help="version B's benchmark folders, comma-separated")
    parser.add_argument("--method", default="lifelong")
    args = parser.parse_args()

    def folders(text: str) -> list[Path]:
        return [Path(p) for p in text.split(",") if p]

    for line in paired(folders(args.a), folders(args.b), args.method):
        print(line)


if __name__ == "__main__":
    main()
