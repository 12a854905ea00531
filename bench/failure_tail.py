"""How a benchmark's runs fail late: at the cap of policy steps, from the tail of lost draws.

A run whose success stays below 1.00 can fail in two ways: a step it cannot take (a
policy missing, a class never learned), or a path it takes too long over, until its
trial's cap of policy steps ends it. The second leaves a mark in the successes too:
their policy steps beyond the episode's optimum have a tail, and the failures are that
tail cut off at the cap. This measures both over each run's second half (a run's late
behaviour, as :mod:`unlearning_noise` takes it):

- the failures, and how many of them ran to the cap (the most policy steps any episode
  of the run took: a world's trial length);
- the successes' mean policy steps beyond the optimum, and their share at the optimum;
- the tail: past two extra steps, an episode's extra steps are fitted as geometric, each
  further step taken with the probability ``r`` (the maximum-likelihood estimate with the
  failures censored at the cap: ``r = S / (S + m)``, ``S`` the extra steps past two of
  the successes and failures that got that far, the failures' counted up to the cap,
  ``m`` the successes among them);
- the failure rate that tail predicts at each episode's own distance from the cap
  (``P(extra >= 2) * r ** (cap - optimum - 1)``), against the observed one.

Where the prediction meets the observation, the late failures are what the tail of
draws lost off the optimal path gives at the cap, and nothing else: so the success rate
can climb only as the draws off the path get better, not by a step being learned.

Run: ``python bench/failure_tail.py FOLDER... [--method lifelong]`` with benchmark
folders (a ``table.json`` and ``episodes/``).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lifelong_report import episodes

PAST = 2
"""The tail is fitted past this many extra policy steps (the first few extra steps are a
turn or two off the path; what lasts beyond them is a draw lost again and again)."""


@dataclass(frozen=True)
class Tail:
    """One run's late failures and the tail of its policy steps beyond the optimum."""

    episodes: int
    failures: int
    at_cap: int
    extra_mean: float
    optimal_share: float
    ratio: float
    predicted_failures: float


def tail(success: np.ndarray, policy_steps: np.ndarray, optimum: np.ndarray) -> Tail:
    """The late-failure measures of one run's episodes (all three arrays of one length;
    the run's second half is taken here). Episodes without an optimum are left out."""
    half = success.size // 2
    won = success[half:].astype(bool)
    steps = policy_steps[half:].astype(int)
    best = optimum[half:].astype(int)
    known = best > 0
    won, steps, best = won[known], steps[known], best[known]
    cap = int(steps.max()) if steps.size else 0
    extra = steps - best
    far = extra >= PAST
    past = np.where(far, extra - PAST, 0)
    # successes past PAST end their tail; failures are cut off at the cap
    successes_far = int(np.count_nonzero(far & won))
    total = float(past[far].sum())
    ratio = total / (total + successes_far) if total + successes_far > 0 else 0.0
    reach = float(np.count_nonzero(far)) / max(1, extra.size)
    predicted = float(np.sum(reach * ratio ** np.maximum(0, cap - best - PAST + 1)))
    return Tail(
        episodes=int(won.size),
        failures=int(np.count_nonzero(~won)),
        at_cap=int(np.count_nonzero(~won & (steps >= cap))),
        extra_mean=float(extra[won].mean()) if won.any() else float("nan"),
        optimal_share=float(np.mean(extra[won] <= 0)) if won.any() else float("nan"),
        ratio=ratio,
        predicted_failures=predicted,
    )


def _runs(folder: Path, method: str) -> list[tuple[str, Tail]]:
    table = json.loads((folder / "table.json").read_text())
    got = []
    for entry in table["methods"].get(method, {}).get("runs", []):
        rows = episodes(folder, method, entry)
        got.append(
            (
                f"seed {entry['seed']}",
                tail(
                    np.array([int(r["success"]) for r in rows]),
                    np.array([int(r["policy_steps"]) for r in rows]),
                    np.array([int(r["optimum"] or 0) for r in rows]),
                ),
            )
        )
    return got


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--method", default="lifelong")
    args = parser.parse_args()
    for folder in args.folders:
        runs = _runs(folder, args.method)
        if not runs:
            print(f"\n{folder}: no runs of {args.method}")
            continue
        print(f"\n### {folder} ({args.method}, each run's second half)\n")
        print(
            "| run | episodes | failures | at the cap | successes: extra policy steps "
            "| at the optimum | tail ratio r | failures the tail predicts |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for name, got in runs:
            print(
                f"| {name} | {got.episodes} | {got.failures} | {got.at_cap} "
                f"| {got.extra_mean:.2f} | {got.optimal_share:.2f} | {got.ratio:.2f} "
                f"| {got.predicted_failures:.0f} |"
            )


if __name__ == "__main__":
    main()
