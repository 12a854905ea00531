"""How a carried goal's class reads the new task's states, before and after the new task
has labelled it.

Starts DoorKey-5x5 (DoorKey's objects, as the transfer benchmark sees it) from a run's
memory (``FROM``, an ``emdb/lifelong/seed-N`` folder of an Unlock benchmark) and runs
``--episodes`` episodes of ``lifelong`` with ``--seed``, once per count given. After each
it walks a fresh episode of the world along ``--path`` (policies by name) and prints, for
every goal whose class has samples:

- the class's activation in the state reached (what the satisfied gate reads), and the
  rule behind it: a class with points and no antipoint reads the only-points constant,
  whatever the state; once it has both, the network decides;
- its points and antipoints, and how many of them came from states like the one reached
  in the goal dimensions the probe names (``--dims``: the key carried, the door locked),
  so a class that has points there and still reads 0 is one whose network separates its
  old points from the new task's few antipoints by something else;
- the antipoints the new task gave it in such states, by the learning rule that gave them
  (the function that called ``ClassifierBank.add_sample``: ``_points`` for a C-Node whose
  policy did not bring its goal, ``_update_goal_class`` for a goal's own class).

The probe's runs are its own (the world built as ``make_world`` builds it, no budget
meter), so their episodes are not the benchmark's, seed for seed; their success over the
episodes run is printed beside, to show whether this seed's run loops too.

Run: ``python bench/transfer_class_probe.py --seed 3 --episodes 1,100
results/benchmarks/unlock-as-doorkey/emdb/lifelong/seed-3``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
import torch
from rdflib.namespace import RDFS

from emdb_kg.config import preset
from emdb_kg.loop.agent import Agent
from emdb_kg.perception.bank import ClassifierBank
from emdb_kg.runs.checkpoint import latest_checkpoint
from emdb_kg.runs.experiments import agent_at, run_one
from emdb_kg.runs.worlds import make_world

WORLD = "minigrid:MiniGrid-DoorKey-5x5-v0"
OPTIONS = {"objects": "key,door,goal"}


def _agent_after(
    source: Path, seed: int, episodes: int, options: dict[str, str]
) -> tuple[Agent, float, list[tuple[int, str, np.ndarray]]]:
    """The agent after ``episodes`` DoorKey episodes from ``source``'s memory (read back from
    the run's last checkpoint, in a folder of its own that is removed after), their success
    rate, and every antipoint the run gave: (class, the function that gave it, the state)."""
    given: list[tuple[int, str, np.ndarray]] = []
    add_sample = ClassifierBank.add_sample

    def record(bank: ClassifierBank, k: int, x: object, label: bool, **kwargs: object) -> bool:
        if not label:
            caller = sys._getframe(1).f_code.co_name
            given.append((int(k), caller, np.array(x, dtype=np.float32)))
        return add_sample(bank, k, x, label, **kwargs)  # type: ignore[arg-type]

    world = make_world(WORLD, trials=episodes + 1, options=options)
    with tempfile.TemporaryDirectory() as folder:
        ClassifierBank.add_sample = record  # type: ignore[method-assign,assignment]
        try:
            result = run_one(
                preset("lifelong"),
                seed,
                trials=episodes,
                world=world,
                from_memory=source,
                folder=folder,
                checkpoint_every=episodes,
            )
        finally:
            ClassifierBank.add_sample = add_sample  # type: ignore[method-assign]
        checkpoint = latest_checkpoint(folder)
        assert checkpoint is not None, "a run with checkpoint_every writes one at its end"
        agent = agent_at(checkpoint, world)
    success = sum(r.success for r in result.trials) / max(1, len(result.trials))
    return agent, success, given


def probe(
    source: Path,
    seed: int,
    episodes: int,
    path: list[str],
    dims: list[str],
    options: dict[str, str] | None = None,
) -> list[str]:
    """The lines for one count of episodes (module docstring); ``options``: the world's
    (default: DoorKey's objects, as the transfer benchmark sees them)."""
    agent, success, given = _agent_after(source, seed, episodes, options or OPTIONS)
    world = agent.world
    names = list(world.policy_names)
    unknown = [p for p in path if p not in names]
    if unknown:
        raise SystemExit(f"no policy {unknown[0]!r}; the world's are {', '.join(names)}")
    perception = list(world.perception_names)
    at = [perception.index(d) for d in dims]
    agent.start_trial()
    for policy in path:
        agent.perceive(world.step(names.index(policy)).perception)
    state = np.asarray(agent.state, dtype=np.float32)
    bank, view = agent.bank, agent.view
    labels = {str(s): str(o) for s, o in agent.ltm.graph.subject_objects(RDFS.label)}
    reading = bank.activations(state)
    lines = [
        f"after {episodes} DoorKey episodes (success {success:.2f}), then {' -> '.join(path)}:",
        "  " + ", ".join(f"{d} {float(state[i]):.2f}" for d, i in zip(dims, at, strict=True)),
    ]
    for g, iri in enumerate(view.goals):
        k = int(view.goal_class[g])
        points, antipoints = bank.n_points(k), bank.n_antipoints(k)
        if points + antipoints == 0:
            continue
        xs, ys = bank.samples(k)
        alike = np.all(np.abs(xs[:, at] - state[at]) < 0.5, axis=1)
        rule = "network" if points and antipoints else "only points" if points else "no points"
        by = Counter(
            caller for c, caller, x in given if c == k and np.all(np.abs(x[at] - state[at]) < 0.5)
        )
        lines.append(
            f"  {labels.get(str(iri), str(iri))[:56]:<56} reads {float(reading[k]):.2f}"
            f" ({rule}); points {points} ({int((alike & ys).sum())} alike),"
            f" antipoints {antipoints} ({int((alike & ~ys).sum())} alike)"
            + (
                "; given alike in the run by "
                + ", ".join(f"{caller} {n}" for caller, n in sorted(by.items()))
                if by
                else ""
            )
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("source", type=Path, help="an Unlock run's emdb/lifelong/seed-N folder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", default="1,100", help="comma-separated episode counts")
    parser.add_argument("--path", default="go_to_key,pick_up", help="policies to walk")
    parser.add_argument("--dims", default="carrying_key,door_locked", help="dimensions compared")
    parser.add_argument("--extent", help="DoorKey's extent option (11x6: Unlock's grid)")
    args = parser.parse_args()
    options = dict(OPTIONS) | ({"extent": args.extent} if args.extent else {})
    torch.set_num_threads(1)
    for count in (int(c) for c in args.episodes.split(",")):
        for line in probe(
            args.source, args.seed, count, args.path.split(","), args.dims.split(","), options
        ):
            print(line)


if __name__ == "__main__":
    main()
