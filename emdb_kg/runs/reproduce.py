"""The paper's section 4, end to end: Figure 4, Table 2 and the goal trees.

:func:`reproduce` runs the three methods for ``runs`` seeds each (run k of
every method uses seed ``seed + k``, so the methods meet the same worlds),
in parallel on a local process pool or as Ray tasks, and writes:

- ``figure4.png``: iterations per trial, mean over runs with a band of one
  standard deviation, smoothed over ``window`` trials, phase boundaries dashed,
  the oracle's optimum as the floor;
- ``summary.json``: per method ``last100_mean``, ``last100_std``,
  ``oracle_ratio``, ``stable_trial``, ``runs``, ``trials``, ``seconds``;
- ``table2.md``: the goals of a representative run of ``top-down`` and of
  ``combined`` (the ``goals`` SPARQL query);
- ``goal-tree-<method>.html``: that run's goal tree;
- ``<method>/seed-<seed>/``: each run's ``ltm.ttl``, ``trials.csv`` and ``run.json``,
  the folder held by its run while it writes (:class:`~emdb_kg.runs.ownership.RunLock`).

The results do not depend on the backend or the number of workers: every run
is a pure function of its method, seed and length.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from emdb_kg import durable
from emdb_kg.config import ABLATIONS
from emdb_kg.errors import ConfigError
from emdb_kg.memory import LongTermMemory
from emdb_kg.runs.experiments import run_one, write_run
from emdb_kg.runs.ownership import RunLock, new_run_id, run_folder
from emdb_kg.runs.pool import check_backend, naming_run, run_tasks

__all__ = ["METHOD_ORDER", "RunSummary", "reproduce", "stable_trial", "summarise", "table2"]

METHOD_ORDER = ("baseline", "top-down", "combined", "lifelong")
SMOOTHING = 15
"""Trials in the moving average of Figure 4 and of ``stable_trial``."""


@dataclass(frozen=True)
class RunSummary:
    """What the parent process keeps of one run (the memory stays on disk)."""

    method: str
    index: int
    seed: int
    iterations: list[int]
    optimal: list[int | None]
    phases: list[int]
    seconds: float | None
    folder: str


def _run_task(method: str, index: int, seed: int, trials: int, out: str) -> RunSummary:
    """One run, in a worker: run it, write its folder, return its series (with the wall time
    as ``run.json`` recorded it, so a redraw reads back exactly what the summary used)."""
    import torch

    from emdb_kg.config import preset
    from emdb_kg.runs.experiments import read_run_seconds

    torch.set_num_threads(1)
    identity = new_run_id(method, seed)
    with naming_run(method, seed), RunLock(run_folder(out, method, seed), identity) as lock:
        result = run_one(preset(method), seed, trials=trials, identity=identity)
        folder = write_run(result, lock.folder)
    return RunSummary(
        method,
        index,
        seed,
        [r.iterations for r in result.trials],
        [r.optimal_steps for r in result.trials],
        [r.phase for r in result.trials],
        read_run_seconds(folder),
        str(folder),
    )


def _read_runs(
    folder: Path, tasks: list[tuple[str, int, int, int, str]]
) -> tuple[list[RunSummary], float | None]:
    """The runs of an earlier reproduction in ``folder``, with the wall times it recorded."""
    from emdb_kg.runs.experiments import read_run_seconds, read_trials

    try:
        before = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        before = {}
    results = []
    for method, index, seed, trials, _ in tasks:
        path = run_folder(folder, method, seed) / "trials.csv"
        if not path.is_file():
            raise ConfigError(f"cannot redraw: {path} is missing")
        records = read_trials(path)
        if len(records) != trials:
            raise ConfigError(f"cannot redraw: {path} has {len(records)} trials, not {trials}")
        seconds = read_run_seconds(path.parent)  # None: the run's own time is not known
        results.append(
            RunSummary(
                method,
                index,
                seed,
                [r.iterations for r in records],
                [r.optimal_steps for r in records],
                [r.phase for r in records],
                seconds,
                str(path.parent),
            )
        )
    wall = before.get("_meta", {}).get("wall_seconds")
    return results, float(wall) if isinstance(wall, int | float) else None


def stable_trial(curve: np.ndarray, *, tolerance: float = 0.1) -> int | None:
    """The first trial (1-based) from which ``curve`` stays within ``tolerance`` of its end.

    The end value is the mean of the curve's last 100 points; None when the
    curve's very last point is already outside the band (it never settles).
    """
    final = float(np.mean(curve[-100:]))
    outside = np.flatnonzero(np.abs(curve - final) > tolerance * final)
    if outside.size and outside[-1] == curve.size - 1:
        return None
    return 1 if outside.size == 0 else int(outside[-1]) + 2


def summarise(runs: Sequence[RunSummary], *, trials: int) -> dict[str, Any]:
    """The per-method figures of ``summary.json`` from a method's runs."""
    from emdb_kg.viz import smooth

    data = np.array([r.iterations for r in sorted(runs, key=lambda r: r.index)], dtype=float)
    last = data[:, -min(100, trials) :].mean(axis=1)
    optima = [o for r in runs for o in r.optimal[-min(100, trials) :] if o is not None]
    oracle = float(np.mean(optima)) if optima else float("nan")
    curve = smooth(data.mean(axis=0), SMOOTHING)
    ordered = sorted(runs, key=lambda r: r.index)
    known = [r.seconds for r in ordered if r.seconds is not None]
    timed = sum(sum(r.iterations) for r in ordered if r.seconds is not None)
    all_known = len(known) == len(ordered)
    return {
        "last100_mean": round(float(last.mean()), 3),
        "last100_std": round(float(last.std()), 3),
        "oracle_mean": round(oracle, 3),
        "oracle_ratio": round(float(last.mean()) / oracle, 3) if optima else None,
        "stable_trial": stable_trial(curve),
        "runs": len(runs),
        "trials": trials,
        "seconds": round(sum(known), 1) if all_known else None,
        "ms_per_iteration": round(1000 * sum(known) / timed, 3) if known else None,
        "per_run_last100": [round(float(v), 3) for v in last],
        "per_run_seconds": [None if r.seconds is None else round(r.seconds, 1) for r in ordered],
    }


def _representative(runs: Sequence[RunSummary]) -> RunSummary:
    """The run whose last-100 mean is closest to the method's median (ties: lowest index)."""
    means = np.array([np.mean(r.iterations[-100:]) for r in runs])
    median = float(np.median(means))
    return min(runs, key=lambda r: (abs(float(np.mean(r.iterations[-100:])) - median), r.index))


def table2(memories: dict[str, LongTermMemory]) -> str:
    """The paper's Table 2 (goals in memory, in creation order) as Markdown, by SPARQL."""
    lines = ["# Goals in the long-term memory after the experiments", ""]
    lines.append("Each row is a goal of the representative run's memory, from the `goals` query.")
    for method, ltm in memories.items():
        lines += ["", f"## {method}", "", "| goal | description | origin | trial created |"]
        lines.append("|---|---|---|---|")
        for row in ltm.query("goals").values():
            name = row["goal"].rsplit("/", 1)[-1]
            origin = row["origin"].rsplit("#", 1)[-1]
            label = (row["label"] or "").replace("|", "\\|")
            lines.append(f"| {name} | {label} | {origin} | {row['trial']} |")
    return "\n".join(lines) + "\n"


def reproduce(
    out: str | Path,
    *,
    runs: int = 10,
    trials: int = 750,
    seed: int = 0,
    workers: int | None = None,
    backend: str = "process",
    address: str | None = None,
    methods: Sequence[str] = METHOD_ORDER,
    progress: bool = True,
    redraw: bool = False,
) -> dict[str, Any]:
    """Run the paper's experiments and write its figure, table and goal trees to ``out``.

    With ``redraw``, nothing is run: the runs already in ``out`` (their
    ``trials.csv`` and ``ltm.ttl``) are summarised and drawn again.
    """
    from tqdm import tqdm

    from emdb_kg.viz import goal_tree_html, learning_curve

    if runs < 1 or trials < 1:
        raise ConfigError("runs and trials must be at least 1")
    known = (*METHOD_ORDER, *ABLATIONS)
    unknown = [m for m in methods if m not in known]
    if unknown:
        raise ConfigError(f"unknown method {unknown[0]!r}; choose from {', '.join(known)}")
    check_backend(backend, address)
    folder = durable.check_writable(out)  # before the first run, not at the first write
    workers = workers if workers is not None else max(1, min(os.cpu_count() or 1, 2))
    tasks = [(m, k, seed + k, trials, str(folder)) for m in methods for k in range(runs)]
    start = time.perf_counter()
    if redraw:
        results, wall = _read_runs(folder, tasks)
    else:
        with tqdm(total=len(tasks), unit="run", desc="reproduce", disable=not progress) as bar:

            def done(summary: RunSummary) -> None:
                bar.update(1)
                bar.set_postfix_str(f"{summary.method} run {summary.index}")

            results = run_tasks(
                _run_task, tasks, workers=workers, backend=backend, address=address, done=done
            )
        wall = time.perf_counter() - start

    by_method = {m: [r for r in results if r.method == m] for m in methods}
    summary: dict[str, Any] = {m: summarise(by_method[m], trials=trials) for m in methods}
    summary["_meta"] = {
        "seed": seed,
        "workers": workers,
        "backend": backend,
        "wall_seconds": None if wall is None else round(wall, 1),
        "smoothing_window": SMOOTHING,
        "paper": {"baseline": 4, "combined": 5, "top-down": 11},
    }
    durable.write_text(folder / "summary.json", json.dumps(summary, indent=2) + "\n")

    phases = results[0].phases if results else []
    optima = [o for rs in by_method.values() for r in rs for o in r.optimal if o is not None]
    with durable.written_at(folder / "figure4.png") as figure:
        learning_curve(
            {
                m: np.array([r.iterations for r in sorted(rs, key=lambda r: r.index)])
                for m, rs in by_method.items()
            },
            figure,
            window=SMOOTHING,
            phase_ends=[t for t in range(1, len(phases)) if phases[t] != phases[t - 1]],
            floor=float(np.mean(optima)) if optima else None,
            title=f"Iterations per trial ({runs} runs x {trials} trials per method)",
        )
    memories = {}
    for method, rs in by_method.items():
        chosen = _representative(rs)
        ltm = LongTermMemory.load(Path(chosen.folder) / "ltm.ttl")
        with durable.written_at(folder / f"goal-tree-{method}.html") as page:
            goal_tree_html(
                ltm, page, title=f"Goal tree: {method}, run {chosen.index} (seed {chosen.seed})"
            )
        if method != "baseline":
            memories[f"{method} (run {chosen.index}, seed {chosen.seed})"] = ltm
    if memories:
        durable.write_text(folder / "table2.md", table2(memories))
    return summary
