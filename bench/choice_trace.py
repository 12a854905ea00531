"""Step by step, what makes each choice in some episodes of a DoorKey run.

Runs ``--episodes`` episodes of ``lifelong`` (or ``--method``) in DoorKey-5x5, seen with
DoorKey's objects as the transfer benchmark sees it, from an empty memory or from a run's
memory (``FROM``, an ``emdb/<method>/seed-N`` folder), and prints one line for every
choice of the episodes ``--show`` names (``A-B``, 1-based, both included):

    <episode> <where the robot is> -> <chosen policy> (<how>) | <policy activations> | <goals>

- where the robot is: its cell and direction, what it carries, the door's state;
- how: ``kept`` when the value module chose the C-Nodes to choose from (a mission's C-Node
  covers the state, or one return is clearly the best), ``softmax`` otherwise;
- the four most active policies;
- for every goal whose label starts with one of ``--goals``: its valued activation (what
  the choice reads) and its P-Node's class activation.

A loop reads off these lines: the state it comes back to, the policy that undoes the step
before, and the goal whose activation keeps pulling it.

Run: ``python bench/choice_trace.py --seed 27 --episodes 1011 --show 1008-1011
--goals "Reach P6,Reach P11,Reach P5"``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from rdflib.namespace import RDFS

from emdb_kg.loop.agent import Agent

sys.path.insert(0, str(Path(__file__).resolve().parent))
from transfer_choice_pull import run_arguments, run_watched


def where(env: Any) -> str:
    """A MiniGrid robot's cell, direction, what it carries, and the first door's state."""
    x, y = (int(v) for v in env.agent_pos)
    doors = [o for o in env.grid.grid if o is not None and o.type == "door"]
    door = "-"
    if doors:
        door = "open" if doors[0].is_open else "locked" if doors[0].is_locked else "closed"
    carrying = env.carrying.type if env.carrying is not None else "-"
    return f"at ({x},{y}) facing {int(env.agent_dir)}, carrying {carrying}, door {door}"


def _goal_parts(agent: Agent, prefixes: list[str]) -> str:
    view = agent.view
    classes = agent._classes
    valued = agent.valued_goal_activations(classes)
    parts = []
    for prefix in prefixes:
        for g, iri in enumerate(view.goals):
            label = str(agent.ltm.graph.value(iri, RDFS.label))
            if label.startswith(prefix):
                k = int(view.goal_class[g])
                parts.append(f"{label}: {valued[g]:.2f} (class {float(classes[k]):.2f})")
    return "; ".join(parts)


def trace(
    source: Path | None,
    seed: int,
    episodes: int,
    show: tuple[int, int],
    goals: list[str],
    method: str = "lifelong",
) -> list[str]:
    """The lines for the episodes ``show`` of one run (module docstring)."""
    lines: list[str] = []
    first, last = show

    def traced(agent: Agent, acts: dict[str, float], chosen: str) -> None:
        if first <= agent.trial <= last:
            world: Any = agent.world  # a MiniGrid world, whose env is the gymnasium one
            env = world.env.unwrapped
            top = sorted(acts.items(), key=lambda kv: -kv[1])[:4]
            how = "kept" if agent.exploited else "softmax"
            lines.append(
                f"{agent.trial} {where(env)} -> {chosen} ({how}) | "
                + " ".join(f"{n} {a:.2f}" for n, a in top)
                + " | "
                + _goal_parts(agent, goals)
            )

    result = run_watched(traced, source, seed, episodes, method)
    shown = result.trials[first - 1 : last]
    lines.append(
        "episodes {}-{}: {}".format(
            first, last, " ".join("ok" if r.success else "failed" for r in shown)
        )
    )
    return lines


def _span(text: str) -> tuple[int, int]:
    a, _, b = text.partition("-")
    first, last = int(a), int(b or a)
    if not 1 <= first <= last:
        raise argparse.ArgumentTypeError(f"expected A-B with 1 <= A <= B, not {text!r}")
    return first, last


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    run_arguments(parser, "a run's emdb/<method>/seed-N folder (none: an empty memory)")
    parser.add_argument("--show", type=_span, required=True, help="episodes A-B (1-based)")
    parser.add_argument("--goals", default="", help="comma-separated label prefixes")
    parser.add_argument("--method", default="lifelong")
    args = parser.parse_args()
    if args.show[1] > args.episodes:
        parser.error("--show must end at or before --episodes")
    goals = [g for g in args.goals.split(",") if g]
    for line in trace(args.source, args.seed, args.episodes, args.show, goals, args.method):
        print(line)


if __name__ == "__main__":
    main()
