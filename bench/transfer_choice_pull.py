"""What pulls a policy in a transfer run: the goal behind each choice of it, and that
goal's source of activation.

Starts DoorKey-5x5 (DoorKey's objects, as the transfer benchmark sees it) from a run's
memory (``FROM``, an ``emdb/lifelong/seed-N`` folder of an Unlock benchmark; without it,
from an empty memory, as the transfer's baseline runs) and runs
``--episodes`` episodes of ``lifelong`` with ``--seed``. Every time the agent chooses
``--policy`` (default ``drop``, the half of the pick-up-and-drop loop that traps the
transfer's failing runs), it takes, among that policy's C-Nodes, the one most active by
the valued goal activations the choice was made by (``Agent.valued_goal_activations``), and
counts:

- that C-Node's goal (or none: the policy has no C-Node yet, and the softmax over every
  policy chose it);
- where that goal's activation came from: the upstream goal whose link carries the most
  (its activation times the link's attenuation and value), or its drive or floor.

The counts show whether a loop is pulled by a carried goal that stays unsatisfied where
it holds (its class misreading the new task), or by something else. With ``--chain`` each
choice is also counted by its whole chain of sources, up to the first goal no link carries,
and what feeds that one (its drive, its exploration floor, or nothing).

Run: ``python bench/transfer_choice_pull.py --seed 6 --episodes 100
results/benchmarks/unlock-as-doorkey/emdb/lifelong/seed-6``.
"""

from __future__ import annotations

import argparse
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rdflib import URIRef
from rdflib.namespace import RDFS

from emdb_kg.config import preset
from emdb_kg.loop.agent import Agent
from emdb_kg.runs.experiments import RunResult, run_one
from emdb_kg.runs.worlds import make_world

WORLD = "minigrid:MiniGrid-DoorKey-5x5-v0"
OPTIONS = {"objects": "key,door,goal"}
NONE = "by no C-Node: the policy has none"


def _upstream(
    agent: Agent, g: int, valued: np.ndarray, walk: tuple[Any, Any]
) -> tuple[int | None, str]:
    """The upstream goal whose link carries goal ``g``'s valued activation, by the weights
    the valued walk used (``Agent._walk_links``: attenuation x value, and the measured
    links' attenuation x share), and " (measured)" for a measured link; None when no link
    carries as much (its drive or floor does)."""
    links, measured = walk
    carried = [(w * float(valued[up]), up, "") for up, w in links[g]]
    if measured is not None:
        carried += [(w * float(valued[up]), up, " (measured)") for up, w in measured[g]]
    if carried:
        most, up, kind = max(carried)
        if most > 0.0 and most >= float(valued[g]):
            return up, kind
    return None, ""


def _walk(agent: Agent) -> tuple[Any, Any]:
    values = agent.values
    assert values is not None, "the lifelong method values its links"
    return agent._walk_links(values.link_factors(agent), values.handoffs(agent))


def _source_of(agent: Agent, g: int, valued: np.ndarray, walk: tuple[Any, Any]) -> str:
    """Where goal ``g``'s valued activation comes from: the upstream goal whose link carries
    it (:func:`_upstream`), its label, or "its drive or floor"."""
    up, kind = _upstream(agent, g, valued, walk)
    return "its drive or floor" if up is None else _label(agent, agent.view.goals[up]) + kind


def _chain_of(agent: Agent, g: int, valued: np.ndarray, walk: tuple[Any, Any]) -> str:
    """Goal ``g``'s sources up to the first goal no link carries, and what feeds that one:
    "its drive", "its floor" (an unlearned effect goal's exploration floor) or nothing."""
    floors = agent.internal["external_effectance"].goal_floors(agent)
    parts, seen = [_label(agent, agent.view.goals[g])], {g}
    while True:
        up, kind = _upstream(agent, g, valued, walk)
        if up is None or up in seen:
            break
        parts.append(_label(agent, agent.view.goals[up]) + kind)
        seen.add(up)
        g = up
    if agent.view.goal_drive[g] is not None:
        parts.append("its drive")
    elif g in floors:
        parts.append("its floor")
    else:
        parts.append("nothing")
    return " <- ".join(parts)


def _label(agent: Agent, iri: URIRef) -> str:
    return str(agent.ltm.graph.value(iri, RDFS.label))


def pull(
    source: Path | None,
    seed: int,
    episodes: int,
    policy: str,
    options: dict[str, str] | None = None,
    *,
    chain: bool = False,
) -> list[str]:
    """The lines for one run (module docstring); with ``chain``, also each choice's whole
    chain of sources (:func:`_chain_of`)."""
    goals: Counter[str] = Counter()
    chains: Counter[str] = Counter()
    sources: Counter[tuple[str, str]] = Counter()
    choices: Counter[str] = Counter()

    def counted(agent: Agent, acts: dict[str, float], chosen: str) -> None:
        choices[chosen] += 1
        if chosen != policy or chosen not in agent.domain:
            return
        view = agent.view
        mine = np.flatnonzero(view.cnode_policy == agent.domain.index(policy))
        if not len(mine):
            goals[NONE] += 1
            return
        valued = agent.valued_goal_activations(agent._classes)
        act = valued[view.cnode_goal[mine]] * agent._classes[view.cnode_class[mine]]
        g = int(view.cnode_goal[mine[int(np.argmax(act))]])
        label = _label(agent, view.goals[g])
        goals[label] += 1
        walk = _walk(agent)
        sources[(label, _source_of(agent, g, valued, walk))] += 1
        if chain:
            chains[_chain_of(agent, g, valued, walk)] += 1

    result = run_watched(counted, source, seed, episodes, options=options)
    success = sum(r.success for r in result.trials) / max(1, len(result.trials))
    total = sum(choices.values())
    lines = [
        f"{episodes} DoorKey episodes (success {success:.2f}): {choices[policy]} of {total}"
        f" choices are {policy}",
    ]
    lines += [
        f"  {label if label == NONE else 'by the C-Node of ' + label}: {n}"
        for label, n in goals.most_common()
    ]
    lines += [f"  {goal} <- {via}: {n}" for (goal, via), n in sources.most_common()]
    lines += [f"  chain: {c}: {n}" for c, n in chains.most_common()]
    return lines


def run_watched(
    watch: Callable[[Agent, dict[str, float], str], None],
    source: Path | None,
    seed: int,
    episodes: int,
    method: str = "lifelong",
    options: dict[str, str] | None = None,
) -> RunResult:
    """``episodes`` episodes of ``method`` in DoorKey (``options``: DoorKey's objects), from
    the memory ``source`` or an empty one, calling ``watch(agent, activations, chosen)``
    after every choice the agent makes."""
    select = Agent.select_policy

    def watched(agent: Agent, acts: dict[str, float]) -> str:
        chosen = select(agent, acts)
        watch(agent, acts, chosen)
        return chosen

    world = make_world(WORLD, trials=episodes, options=options or OPTIONS)
    Agent.select_policy = watched  # type: ignore[method-assign,assignment]
    try:
        return run_one(preset(method), seed, trials=episodes, world=world, from_memory=source)
    finally:
        Agent.select_policy = select  # type: ignore[method-assign]


def run_arguments(parser: argparse.ArgumentParser, source: str) -> None:
    """The arguments of a watched run: its memory (``source``: the help), seed, episodes."""
    parser.add_argument("source", type=Path, nargs="?", default=None, help=source)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    run_arguments(parser, "an Unlock run's emdb/lifelong/seed-N folder (none: an empty memory)")
    parser.add_argument("--policy", default="drop")
    parser.add_argument(
        "--chain", action="store_true", help="also each choice's sources up to a drive or floor"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    for line in pull(args.source, args.seed, args.episodes, args.policy, chain=args.chain):
        print(line)


if __name__ == "__main__":
    main()
