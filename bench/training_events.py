"""Which perceptual classes train, and how often: one run's training events, class by class.

A class trains when a sample's label disagrees with its prediction (the reference's rule,
:meth:`~emdb_kg.perception.bank.ClassifierBank.add_sample`), and a training event is most of
an iteration's cost. This runs one method for one seed (a budget of environment steps,
metered as ``emdb-kg benchmark`` meters it, or ``--trials`` trials for the fruit shop) and
prints, per class (most events first): its training events (all, and those of the run's
second half), the points and antipoints it was given and how many of each marked it for
training (a disagreement, unless skipped), the nodes it belongs to (``emdb:classIndex``),
and what its FIFO holds at the end: its stored points and antipoints, how many distinct
states each, how many stored antipoints share their state with a stored point (a
contradiction no training can undo), and the class's mean prediction on its stored points.

Run: ``python bench/training_events.py --world minigrid:MiniGrid-DoorKey-5x5-v0 --steps 30000``
(``--method combined`` for the paper's method; ``--world taxi --steps 60000``;
``--world fruit-shop --trials 750``).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from emdb_kg.config import preset
from emdb_kg.perception.bank import ClassifierBank
from emdb_kg.runs.experiments import run_one
from emdb_kg.runs.metering import Meter, MeteredWorld
from emdb_kg.runs.worlds import make_world

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lifelong_bench import TrainingClock

_NODES = """PREFIX emdb: <https://w3id.org/emdb-kg/ontology#>
PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>
SELECT ?node ?type ?k ?label WHERE {
    ?node emdb:classIndex ?k ; a ?type .
    OPTIONAL { ?node rdfs:label ?label }
}"""


class _Tally(TrainingClock):
    """While entered, counts the training events per class (:class:`TrainingClock`), and
    the bank's samples and training marks per class and label (``add_sample`` clocked
    beside ``train_pending``); :meth:`mark_half` splits the events at the run's half."""

    def __init__(self) -> None:
        super().__init__(also=[(ClassifierBank, "add_sample")])

    def __enter__(self) -> _Tally:
        self.samples: Counter[tuple[int, bool]] = Counter()
        self.marked: Counter[tuple[int, bool]] = Counter()
        self._at_half: Counter[int] | None = None
        super().__enter__()
        return self

    def record(self, name: str, args: tuple[Any, ...], result: Any) -> None:
        if name == "add_sample":  # (bank, k, x, label)
            k, label = int(args[1]), bool(args[3])
            self.samples[k, label] += 1
            self.marked[k, label] += int(result)
        else:
            super().record(name, args, result)

    def mark_half(self) -> None:
        """The run's second half starts now (the first call counts)."""
        if self._at_half is None:
            self._at_half = self.events.copy()

    @property
    def late(self) -> Counter[int]:
        """The training events per class since :meth:`mark_half` (none before it)."""
        return self.events - self._at_half if self._at_half is not None else Counter()


def _fifo(bank: ClassifierBank, k: int) -> str:
    """What class k's FIFO holds: points and antipoints, their distinct states, the
    antipoints at a stored point's state, and the mean prediction on the points."""
    states, labels = bank.samples(k)
    points, antipoints = states[labels], states[~labels]
    distinct = [len(np.unique(s, axis=0)) if len(s) else 0 for s in (points, antipoints)]
    shared = sum(bool(np.all(points == a, axis=1).any()) for a in antipoints)
    read = f"{float(bank.raw_predict(points, [k]).mean()):.2f}" if len(points) else "-"
    return (
        f"{len(points):>4} ({distinct[0]:>3}) {len(antipoints):>4} ({distinct[1]:>3})"
        f" {shared:>6} {read:>5}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--method", default="lifelong")
    parser.add_argument("--world", default="minigrid:MiniGrid-DoorKey-5x5-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=0, help="a budget of environment steps")
    parser.add_argument("--trials", type=int, default=750, help="trials, without --steps")
    parser.add_argument("--top", type=int, default=12, help="classes listed")
    args = parser.parse_args()
    torch.set_num_threads(1)
    trials = args.steps or args.trials
    world: Any = make_world(args.world, trials=trials)
    meter = Meter(args.steps) if args.steps else None
    if meter is not None:
        world = MeteredWorld(world, meter)
    ended = 0
    with _Tally() as tally:

        def stop(_record: object) -> bool:
            """After each trial: whether the second half began; the budget's end."""
            nonlocal ended
            ended += 1
            if meter is None:
                if ended >= args.trials // 2:
                    tally.mark_half()
                return False
            if meter.charged > args.steps // 2:
                tally.mark_half()
            return meter.spent

        result = run_one(preset(args.method), args.seed, trials=trials, world=world, stop=stop)
    bank = result.bank
    assert bank is not None
    nodes: dict[int, list[str]] = defaultdict(list)
    for row in result.memory.query(_NODES).values():
        kind = str(row["type"]).rsplit("#", 1)[-1]
        name = str(row["node"]).rsplit("/", 1)[-1]
        label = row.get("label")
        nodes[int(row["k"])].append(f"{kind} {name}" + (f" '{label}'" if label else ""))
    iterations = sum(r.iterations for r in result.trials)
    total = sum(tally.events.values())
    print(
        f"{args.method}, {args.world}, seed {args.seed}: {iterations} iterations, {total}"
        f" training events ({1e3 * total / max(1, iterations):.1f} per 1k iterations),"
        f" {sum(tally.late.values())} in the second half; {len(bank)} classes"
    )
    print(
        f"{'class':>5} {'events':>6} {'late':>5} {'points':>6} {'marked':>6} {'anti':>6}"
        f" {'marked':>6} | FIFO: points (distinct) anti (distinct) shared  read | nodes"
    )
    for k, count in tally.events.most_common(args.top):
        print(
            f"{k:>5} {count:>6} {tally.late[k]:>5} {tally.samples[k, True]:>6}"
            f" {tally.marked[k, True]:>6} {tally.samples[k, False]:>6}"
            f" {tally.marked[k, False]:>6} | {_fifo(bank, k)}"
            f" | {'; '.join(nodes[k])}"
        )


if __name__ == "__main__":
    main()
