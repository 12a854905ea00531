"""The lifelong method's report: each world's end, its best earlier window, and the ablation.

Reads what ``emdb-kg reproduce`` (the fruit shop) and ``emdb-kg benchmark`` (MiniGrid,
Taxi, the transfer) wrote under ``--results`` and prints Markdown tables:

- per world and method: the last 100 episodes (steps, or success rate where the world
  has failures), mean and sd over the runs, and the *unlearning test* of each run: its
  last 100 episodes against its best earlier 100-episode window (the windows start every
  10 episodes and end before the last 100 begin); a run passes when its last success rate
  is at least the best minus 0.05, or its last steps per episode at most 1.1 times the
  best; the column says how many runs passed;
- the first 100 episodes, for the claim that lifelong still starts well;
- the time per iteration (or per policy step) of each e-MDB method, from its runs' own
  wall times, as a ratio to ``combined``'s measured in the same invocation.

Run: ``python bench/lifelong_report.py --results results/lifelong > report.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from pathlib import Path
from typing import Any

WINDOW, STRIDE = 100, 10


def _windows(values: list[float]) -> tuple[float, float]:
    """The last window's mean and the best (per ``better``: max) earlier window's mean."""
    last = statistics.fmean(values[-WINDOW:])
    earlier = [
        statistics.fmean(values[i : i + WINDOW])
        for i in range(0, max(0, len(values) - 2 * WINDOW + 1), STRIDE)
    ]
    return last, (max(earlier) if earlier else last)


def unlearning(success: list[float], steps: list[float]) -> dict[str, Any]:
    """The test of one run: last 100 episodes against the best earlier window."""
    last_s, best_s = _windows(success)
    last_t, best_t = _windows([-s for s in steps])  # fewer steps is better
    last_t, best_t = -last_t, -best_t
    passed = last_s >= best_s - 0.05 or last_t <= 1.1 * best_t
    return {
        "last_success": last_s,
        "best_success": best_s,
        "last_steps": last_t,
        "best_steps": best_t,
        "passed": passed,
    }


def _fmt(values: list[float], digits: int = 2) -> str:
    if not values:
        return "-"
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.fmean(values):.{digits}f} ± {sd:.{digits}f}"


def episodes(folder: Path, method: str, run: dict[str, Any]) -> list[dict[str, str]]:
    """The episodes of one run (an entry of ``table.json``'s ``runs``) of a benchmark
    folder, as the rows of its CSV."""
    with (folder / "episodes" / f"{method}-seed{run['seed']}.csv").open() as handle:
        return list(csv.DictReader(handle))


def benchmark_rows(folder: Path) -> list[dict[str, Any]]:
    """One row per method of a benchmark folder."""
    table = json.loads((folder / "table.json").read_text())
    rows = []
    for method, entry in table["methods"].items():
        tests, firsts, seconds, steps_total = [], [], [], []
        for run in entry["runs"]:
            data = episodes(folder, method, run)
            success = [float(r["success"]) for r in data]
            steps = [float(r["primitive_steps"]) for r in data]
            tests.append(unlearning(success, steps))
            firsts.append(statistics.fmean(success[:WINDOW]))
            seconds.append(float(run["seconds"]))
            steps_total.append(float(run["policy_steps"]))
        rows.append(
            {
                "method": method,
                "last_success": [r["last_success_rate"] for r in entry["runs"]],
                "last_steps": [r["last_primitive_per_episode"] for r in entry["runs"]],
                "first_success": firsts,
                "to_95": [r["steps_to_95"] for r in entry["runs"] if r["steps_to_95"]],
                "passed": sum(t["passed"] for t in tests),
                "runs": len(tests),
                "ms_per_step": [1e3 * s / n for s, n in zip(seconds, steps_total, strict=True)],
                "seconds": seconds,
            }
        )
    return rows


def fruit_rows(folder: Path) -> list[dict[str, Any]]:
    """One row per method of a reproduction folder."""
    rows = []
    for method_folder in sorted(p for p in folder.iterdir() if p.is_dir()):
        lasts, ratios, tests, ms = [], [], [], []
        for run in sorted(method_folder.glob("seed-*")):
            if not (run / "run.json").is_file() or not (run / "trials.csv").is_file():
                continue  # a run not written (yet)
            with (run / "trials.csv").open() as handle:
                data = list(csv.DictReader(handle))
            its = [float(r["iterations"]) for r in data]
            optimum = [float(r["optimal_steps"]) for r in data[-WINDOW:] if r["optimal_steps"]]
            success = [float(r["success"]) for r in data]
            test = unlearning(success, its)
            lasts.append(test["last_steps"])
            ratios.append(test["last_steps"] / statistics.fmean(optimum))
            tests.append(test)
            facts = json.loads((run / "run.json").read_text())
            if facts.get("seconds"):
                ms.append(1e3 * facts["seconds"] / facts["iterations"])
        if lasts:
            rows.append(
                {
                    "method": method_folder.name,
                    "last_steps": lasts,
                    "ratio": ratios,
                    "passed": sum(t["passed"] for t in tests),
                    "runs": len(tests),
                    "best_steps": [t["best_steps"] for t in tests],
                    "ms_per_step": ms,
                }
            )
    return rows


def _ratio_to_combined(rows: list[dict[str, Any]]) -> dict[str, str]:
    base = {r["method"]: r for r in rows}.get("combined")
    out = {}
    for r in rows:
        if base is None or not r["ms_per_step"] or not base["ms_per_step"]:
            out[r["method"]] = "-"
            continue
        ratio = statistics.fmean(r["ms_per_step"]) / statistics.fmean(base["ms_per_step"])
        out[r["method"]] = f"{ratio:.2f}"
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--results", default="results/lifelong")
    args = parser.parse_args()
    root = Path(args.results)
    for name in ("fruit", "fruit-ablation", "fruit-3000", "fresh-fruit"):
        folder = root / name
        if not folder.is_dir():
            continue
        rows = fruit_rows(folder)
        ratios = _ratio_to_combined(rows)
        print(f"\n### {name}: iterations per trial, last 100 trials\n")
        print(
            "| method | runs | last 100 | median | / oracle | best earlier 100 | never unlearns "
            "| ms/it vs combined |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            median = statistics.median(r["last_steps"])
            print(
                f"| {r['method']} | {r['runs']} | {_fmt(r['last_steps'])} | {median:.2f} "
                f"| {_fmt(r['ratio'])} "
                f"| {_fmt(r['best_steps'])} | {r['passed']}/{r['runs']} | {ratios[r['method']]} |"
            )
    for folder in sorted(p for p in root.iterdir() if (p / "table.json").is_file()):
        rows = benchmark_rows(folder)
        ratios = _ratio_to_combined(rows)
        print(f"\n### {folder.name}: last 100 episodes\n")
        print(
            "| method | success | primitive steps | first 100 success | steps to 95 % "
            "| never unlearns | wall s / run | ms/step vs combined |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            reached = f"{_fmt(r['to_95'], 0)} ({len(r['to_95'])}/{r['runs']})"
            print(
                f"| {r['method']} | {_fmt(r['last_success'])} | {_fmt(r['last_steps'])} "
                f"| {_fmt(r['first_success'])} | {reached} | {r['passed']}/{r['runs']} "
                f"| {_fmt(r['seconds'], 1)} | {ratios[r['method']]} |"
            )


if __name__ == "__main__":
    main()
