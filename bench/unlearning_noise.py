"""The unlearning test's noise floor: how often a run that never changes fails it.

The unlearning test (``bench/lifelong_report.py``) sets a run's last 100 episodes against
its *best* earlier 100-episode window. The best of many windows lies above the run's rate
by chance, so a run whose every episode comes from one distribution can fail it too: at a
success rate of 0.95 the sd of a 100-episode window is 0.022, and the best of some
hundred overlapping windows lies about two of them above the rate.

For each run this measures that floor on the run itself. Its *null* is the run's own
second half, resampled episode by episode (with replacement, an episode's success and
steps together) to the run's full length, ``--samples`` times (seeded by ``--seed``, the
folder's name and the run's, so a run's null is the same whichever folders come before): a
run with the same late rate and spread that never changes. Per run it prints the test,
the null's pass rate (how often such a run passes), and a p-value: the share of null runs
whose last window lies at least as far below their best window, in success, as the run's
own (with the add-one rule). Per world, the passes the null expects (the sum of the pass
rates) stand beside the passes observed: a world whose failures are what the null expects
has not shown unlearning; a run with a small p-value has.

A small p-value says the last window lies lower than a run without change would put it,
not whether the run declines or only dips: runs whose episodes are correlated (a stretch
of worse choices, then a recovery) fall beyond the null too. So each run's *trend* stands
beside it: the least-squares slope of success over its second half, per 1,000 episodes,
with the standard error that independent episodes would give it (correlated episodes
widen it, so read it as a lower bound on the uncertainty). A run that unlearns declines
over its second half; one that dips at its end while its trend stays near 0 has a late
rate of the second half's, which its last window missed by chance or by a dip.

Run: ``python bench/unlearning_noise.py FOLDER...`` with benchmark folders (a
``table.json`` and ``episodes/``) or reproductions (``METHOD/seed-N/trials.csv``).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lifelong_report import STRIDE, WINDOW, episodes, unlearning


@dataclass(frozen=True)
class Run:
    """One run's episodes: success (0 or 1) and steps, in order."""

    name: str
    success: np.ndarray
    steps: np.ndarray


def window_tests(success: np.ndarray, steps: np.ndarray) -> dict[str, np.ndarray]:
    """The unlearning test of many runs at once: ``success`` and ``steps`` of shape (B, n)
    give, per run, its last window's and best earlier window's success and steps and
    whether it passes, the same windows and rule as :func:`lifelong_report.unlearning`."""
    n = success.shape[1]
    starts = np.arange(0, max(0, n - 2 * WINDOW + 1), STRIDE)

    def means(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        total = np.concatenate([np.zeros((values.shape[0], 1)), values.cumsum(axis=1)], axis=1)
        last = (total[:, n] - total[:, n - WINDOW]) / WINDOW
        earlier = (total[:, starts + WINDOW] - total[:, starts]) / WINDOW
        return last, earlier

    last_s, earlier_s = means(success)
    last_t, earlier_t = means(steps)
    best_s = earlier_s.max(axis=1) if starts.size else last_s
    best_t = earlier_t.min(axis=1) if starts.size else last_t
    return {
        "last_success": last_s,
        "best_success": best_s,
        "last_steps": last_t,
        "best_steps": best_t,
        "passed": (last_s >= best_s - 0.05) | (last_t <= 1.1 * best_t),
    }


def trend(success: np.ndarray) -> tuple[float, float]:
    """The least-squares slope of success over the run's second half, per 1,000 episodes,
    and its standard error under independent episodes (0, 0 for fewer than 3 episodes)."""
    late = np.asarray(success, dtype=float)[success.size // 2 :]
    n = late.size
    if n < 3:
        return 0.0, 0.0
    x = np.arange(n, dtype=float) / 1000.0
    x -= x.mean()
    sxx = float(x @ x)
    slope = float(x @ (late - late.mean())) / sxx
    residual = late - late.mean() - slope * x
    error = float(np.sqrt(float(residual @ residual) / (n - 2) / sxx))
    return slope, error


def null_of(run: Run, samples: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The test over ``samples`` runs resampled from the run's second half."""
    n = run.success.size
    late = np.arange(n // 2, n)
    picked = rng.choice(late, size=(samples, n), replace=True)
    return window_tests(run.success[picked].astype(float), run.steps[picked].astype(float))


def assess(run: Run, samples: int, rng: np.random.Generator) -> dict[str, float | bool]:
    """The run's own test, the null's pass rate, and the p-value of its success deficit."""
    own = unlearning(run.success.tolist(), run.steps.tolist())
    null = null_of(run, samples, rng)
    deficit = own["best_success"] - own["last_success"]
    null_deficit = null["best_success"] - null["last_success"]
    slope, error = trend(run.success)
    return {
        **own,
        "late_success": float(run.success[run.success.size // 2 :].mean()),
        "trend": slope,
        "trend_error": error,
        "null_pass": float(null["passed"].mean()),
        "p_value": float((1 + np.count_nonzero(null_deficit >= deficit - 1e-12)) / (samples + 1)),
    }


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


def load(folder: Path, method: str) -> list[Run]:
    """The runs of ``method`` in a benchmark folder or a reproduction folder."""
    if (folder / "table.json").is_file():
        table = json.loads((folder / "table.json").read_text())
        runs = []
        for entry in table["methods"].get(method, {}).get("runs", []):
            rows = episodes(folder, method, entry)
            runs.append(
                Run(
                    f"seed {entry['seed']}",
                    np.array([float(r["success"]) for r in rows]),
                    np.array([float(r["primitive_steps"]) for r in rows]),
                )
            )
        return runs
    runs = []
    for seed in sorted((folder / method).glob("seed-*"), key=lambda p: int(p.name[5:])):
        if (seed / "trials.csv").is_file():
            rows = _csv(seed / "trials.csv")
            runs.append(
                Run(
                    seed.name.replace("-", " "),
                    np.array([float(r["success"]) for r in rows]),
                    np.array([float(r["iterations"]) for r in rows]),
                )
            )
    return runs


def run_rng(seed: int, folder: Path, run: str) -> np.random.Generator:
    """The generator of one run's null: from the seed, the folder's name and the run's."""
    return np.random.default_rng([seed, zlib.crc32(f"{folder.name}/{run}".encode())])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--method", default="lifelong")
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for folder in args.folders:
        runs = load(folder, args.method)
        if not runs:
            print(f"\n{folder}: no runs of {args.method}")
            continue
        print(
            f"\n### {folder} ({args.method}, null: {args.samples} resamples of each run's "
            "second half)\n"
        )
        print(
            "| run | last 100 success | best earlier | last steps | best steps | passes "
            "| null pass rate | p-value | second half | trend / 1,000 episodes |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        expected, observed = 0.0, 0
        for run in runs:
            got = assess(run, args.samples, run_rng(args.seed, folder, run.name))
            expected += float(got["null_pass"])
            observed += bool(got["passed"])
            print(
                f"| {run.name} | {got['last_success']:.2f} | {got['best_success']:.2f} "
                f"| {got['last_steps']:.2f} | {got['best_steps']:.2f} "
                f"| {'yes' if got['passed'] else 'no'} | {got['null_pass']:.2f} "
                f"| {got['p_value']:.3f} | {got['late_success']:.3f} "
                f"| {got['trend']:+.3f} ± {got['trend_error']:.3f} |"
            )
        print(
            f"\npasses: {observed}/{len(runs)} observed, {expected:.1f} expected of runs "
            "that never change"
        )


if __name__ == "__main__":
    main()
