"""Loop benchmark: where the time of whole runs goes, and whether the overhead stays flat.

For each method it runs ``--trials`` trials (default 750, the paper's length)
in the fruit shop, on one torch thread, and splits the run's time by exclusive
timers into:

- **training**: the classifiers' training events (``ClassifierBank.train_pending``);
- **containment**: containment estimates between classes;
- **prospection**: the rest of the bottom-up policy's work;
- **graph**: writes to and queries of the memory graph, and rebuilding the
  loop's compiled view of it;
- **forward**: the batched evaluation of every class in the current state;
- **world**: the fruit shop's resets, steps and the oracle's optimum at each reset (a
  cost per trial more than per iteration: trials shorten as the robot learns);
- **remainder**: everything else (motivation, selection, learning rules).

It then prints, for the non-training time, the milliseconds per iteration over
the first and the last 100 trials of the classify phase, and their ratio: a
loop whose per-iteration overhead grows with its history shows a ratio above 1.
Run: ``python bench/loop_bench.py`` (``--trials 300`` for a quick look;
``--methods combined``; ``--repeats 5`` takes every figure's minimum over five
identical runs: a window of 100 trials is a few tenths of a second of
non-training time, and on a shared machine whose speed drifts by 1.5-2x a slow
spell over one window moves its figure by half).
"""

from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Callable
from typing import Any

import torch

from emdb_kg.config import METHODS, preset
from emdb_kg.loop import agent as agent_module
from emdb_kg.loop import prospection
from emdb_kg.loop.agent import Agent
from emdb_kg.machine import cpu_name
from emdb_kg.memory import LongTermMemory
from emdb_kg.perception import bank as bank_module
from emdb_kg.perception.mlp import TorchMLP
from emdb_kg.runs.worlds import make_world
from sim.world import FruitShopWorld

CATEGORIES = ("training", "containment", "prospection", "graph", "forward", "world")
WORK = ("samples added", "classes trained", "classes evaluated")
"""What an iteration does besides its fixed work, counted per window."""


class Timers:
    """Exclusive timers: time inside a nested timed call counts only for the inner one."""

    def __init__(self) -> None:
        self.total = dict.fromkeys(CATEGORIES, 0.0)
        self._nested: list[float] = []  # per open timed call: time in its timed callees
        self.counts = dict.fromkeys(WORK, 0)

    def counting(
        self, what: str, function: Callable[..., Any], amount: Callable[[Any], int]
    ) -> Callable[..., Any]:
        """``function`` with ``amount(result)`` of each call counted under ``what`` (not
        timed)."""

        @functools.wraps(function)
        def counted(*args: Any, **kwargs: Any) -> Any:
            result = function(*args, **kwargs)
            self.counts[what] += amount(result)
            return result

        return counted

    def wrap(self, category: str, function: Callable[..., Any]) -> Callable[..., Any]:
        """``function`` timed under ``category``."""

        @functools.wraps(function)
        def timed(*args: Any, **kwargs: Any) -> Any:
            self._nested.append(0.0)
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                spent = time.perf_counter() - start
                self.total[category] += spent - self._nested.pop()
                if self._nested:
                    self._nested[-1] += spent

        return timed


def _instrument(timers: Timers) -> list[tuple[Any, str, Any]]:
    """Patch the timed functions; returns what to restore."""
    patched: list[tuple[Any, str, Any]] = []

    def patch(owner: Any, name: str, category: str) -> None:
        original = getattr(owner, name)
        patched.append((owner, name, original))
        setattr(owner, name, timers.wrap(category, original))

    bank, model = bank_module.ClassifierBank, TorchMLP
    counted: tuple[tuple[Any, str, str, Callable[[Any], int]], ...] = (
        (bank, "add_sample", "samples added", lambda _marked: 1),
        (bank, "train_pending", "classes trained", len),  # it returns the classes it trained
        # the logits (n, states) of the loop's forwards at one state (not containment's)
        (model, "logits", "classes evaluated", lambda z: z.shape[0] if z.shape[1] == 1 else 0),
    )
    for owner, name, what, amount in counted:
        original = getattr(owner, name)
        patched.append((owner, name, original))
        setattr(owner, name, timers.counting(what, original, amount))
    patch(bank_module.ClassifierBank, "train_pending", "training")
    patch(bank_module.ClassifierBank, "activations", "forward")
    patch(prospection, "containment_scores", "containment")
    patch(prospection.Prospection, "after_learning", "prospection")
    patch(prospection.Prospection, "run", "prospection")
    patch(agent_module, "compile_memory", "graph")  # the loop's own reference to it
    for name in ("reset", "step", "optimum"):
        patch(FruitShopWorld, name, "world")
    for name in dir(LongTermMemory):
        attribute = getattr(LongTermMemory, name, None)
        if name.startswith("_") or not callable(attribute) or isinstance(attribute, type):
            continue
        if name in ("load", "iri", "exists"):
            continue
        patch(LongTermMemory, name, "graph")
    return patched


def profile_run(method: str, trials: int, seed: int) -> dict[str, Any]:
    """One run of ``method`` with its time split; per-trial non-training time kept."""
    timers = Timers()
    patched = _instrument(timers)
    try:
        agent = Agent(preset(method), make_world("fruit-shop", trials=trials), seed=seed)
        per_trial: list[tuple[int, int, dict[str, float]]] = []  # phase, iterations, split
        work: list[dict[str, int]] = []
        start = time.perf_counter()
        while agent.trial < trials:
            t0, before = time.perf_counter(), dict(timers.total)
            counted = dict(timers.counts)
            record = agent.run_trial()
            split = {c: timers.total[c] - before[c] for c in CATEGORIES}
            split["remainder"] = time.perf_counter() - t0 - sum(split.values())
            per_trial.append((record.phase, record.iterations, split))
            work.append({w: timers.counts[w] - counted[w] for w in WORK})
        seconds = time.perf_counter() - start
    finally:
        for owner, name, original in reversed(patched):
            setattr(owner, name, original)
    iterations = agent.iteration
    split = dict(timers.total)
    split["remainder"] = seconds - sum(split.values())
    last_phase = [t for t in per_trial if t[0] == per_trial[-1][0]]
    window = min(100, len(last_phase) // 2) or 1
    phase_work = work[len(per_trial) - len(last_phase) :]

    def work_per_iteration(
        rows: list[tuple[int, int, dict[str, float]]], done: list[dict[str, int]]
    ) -> dict[str, float]:
        n = max(1, sum(r[1] for r in rows))
        out = {w: sum(d[w] for d in done) / n for w in WORK}
        out["iterations per trial"] = n / max(1, len(rows))
        return out

    def ms_per_iteration(rows: list[tuple[int, int, dict[str, float]]]) -> dict[str, float]:
        n = max(1, sum(r[1] for r in rows))
        parts = {c: 1000 * sum(r[2][c] for r in rows) / n for c in (*CATEGORIES, "remainder")}
        parts["non-training"] = sum(v for c, v in parts.items() if c != "training")
        return parts

    def total_ms(rows: list[tuple[int, int, dict[str, float]]]) -> float:
        return 1000 * sum(sum(r[2].values()) for r in rows) / max(1, sum(r[1] for r in rows))

    return {
        "seconds": seconds,
        "iterations": iterations,
        "split": split,
        "first": ms_per_iteration(last_phase[:window]),
        "last": ms_per_iteration(last_phase[-window:]),
        "paper_end": total_ms(per_trial[650:750]) if len(per_trial) > 750 else None,
        "end": total_ms(per_trial[-100:]),
        "window": window,
        "work": {
            "first": work_per_iteration(last_phase[:window], phase_work[:window]),
            "last": work_per_iteration(last_phase[-window:], phase_work[-window:]),
        },
        "classes": len(agent.bank),
        "points": sum(len(agent.bank.stored_points(k)) for k in range(len(agent.bank))),
        "triples": len(agent.ltm),
    }


def _fastest_run(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One run's figures with every timing replaced by its minimum over ``runs``.

    The runs are of the same method and seed, so the same trials and the same work;
    only the clock differs, and a timing's minimum is that work's time with the least
    interference from the rest of the machine (as ``timeit`` reports it)."""
    if len(runs) == 1:
        return runs[0]
    if len({r["iterations"] for r in runs}) != 1:
        raise RuntimeError("repeated runs of one seed did different work")

    out = dict(runs[0])
    out["seconds"] = min(r["seconds"] for r in runs)
    out["split"] = {c: min(r["split"][c] for r in runs) for c in runs[0]["split"]}
    for window in ("first", "last"):
        out[window] = {c: min(r[window][c] for r in runs) for c in runs[0][window]}
    for key in ("paper_end", "end"):
        if runs[0][key] is not None:
            out[key] = min(r[key] for r in runs)
    return out


def main() -> None:
    """Print the split and the flatness table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=750)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="run each method this many times (the same seed: the same work) and take each "
        "figure's minimum over them, which steadies the 100-trial windows",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"cpu: {cpu_name()}; {args.trials} trials, seed {args.seed}, one torch thread, "
        f"best of {args.repeats} run(s)\n"
    )
    columns = (*CATEGORIES, "remainder")
    print(f"{'method':<10} {'ms/it':>7} " + " ".join(f"{c:>12}" for c in columns))
    results = {}
    for method in args.methods.split(","):
        r = _fastest_run([profile_run(method, args.trials, args.seed) for _ in range(args.repeats)])
        results[method] = r
        per = 1000 * r["seconds"] / r["iterations"]
        shares = " ".join(
            f"{1000 * r['split'][c] / r['iterations']:>6.3f} "
            f"{100 * r['split'][c] / r['seconds']:>3.0f}%"
            for c in columns
        )
        print(f"{method:<10} {per:>7.3f} {shares}")
    print("\n(ms per iteration, and share of the run, for each part)\n")
    parts = ("non-training", *CATEGORIES[1:], "remainder")
    loop_parts = ("containment", "prospection", "graph", "forward", "remainder")
    print(f"{'method':<10} {'':<6} " + " ".join(f"{c:>12}" for c in parts))
    for method, r in results.items():
        for row in ("first", "last"):
            print(f"{method:<10} {row:<6} " + " ".join(f"{r[row][c]:>12.3f}" for c in parts))
        ratio = r["last"]["non-training"] / r["first"]["non-training"]
        loop_first = sum(r["first"][c] for c in loop_parts)
        loop_last = sum(r["last"][c] for c in loop_parts)
        print(
            f"{method:<10} the loop's own (non-training, without the world) last/first: "
            f"{loop_last / loop_first:.3f}"
        )
        print(
            f"{method:<10} non-training last/first: {ratio:.3f}; at the end {r['classes']} "
            f"classes, {r['points']} stored points, {r['triples']} triples"
        )
        done = r["work"]
        print(
            f"{method:<10} what an iteration does, first -> last: "
            + "; ".join(
                f"{w} {done['first'][w]:.2f} -> {done['last'][w]:.2f}"
                for w in ("iterations per trial", *WORK)
            )
        )
        if r["paper_end"] is not None:
            print(
                f"{method:<10} all costs, ms per iteration: trials 651-750 {r['paper_end']:.3f}, "
                f"the last 100 {r['end']:.3f}, ratio {r['end'] / r['paper_end']:.3f}"
            )
    print(f"\n(first and last {results[next(iter(results))]['window']} trials of the last phase)")


if __name__ == "__main__":
    main()
