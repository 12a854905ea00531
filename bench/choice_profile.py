"""Where the iterations go: what chose each action in the last trials of a run, and why.

For each method it runs a seeded run (``--seed``) in the fruit shop (``--trials`` trials)
or in Taxi (``--world taxi``: a budget of ``--budget`` environment steps, as the
benchmark meters it) and, over the last 100 trials, counts the iterations by what the
softmax picked (a domain policy through its C-Nodes, novelty, or one of the internal
discovery policies) and the mean activation of the picked domain policies.

With ``--steps`` it also splits each method's last 100 trials by the step of the task
the agent stood at, named by the world's next policy on a shortest path (the fruit
shop's oracle: pick, change hands, place, test, accept, discard, ask; Taxi: drive to
the passenger, pick up, drive to the destination, drop off), and says for each step how
often that policy was picked, how often novelty or another policy took the iteration,
and why the right policy could lose there:

- **no C-Node**: no C-Node has the right policy;
- **P-Node silent**: C-Nodes of it exist, but none of their P-Nodes is active here;
- **goal dormant**: a P-Node is active, but none of its C-Nodes' goals is;
- **weak**: a C-Node is active, at most ``novelty weight`` (it then loses to novelty
  often); the mean depth of its goal below a mission says how much attenuation
  (0.7 per level) cost (a goal no chain of graph links joins to a mission, active by its
  floor or a measured hand-over, is counted apart);
- **lost the draw**: a C-Node of it is active above that, and the softmax drew another
  policy all the same.

With ``--winners N`` it also names, per step, the N commonest winners of the draws the
right policy lost: the policy drawn and the goal of its most active C-Node (with that
goal's depth below a mission), so a loss can be traced to the nodes that took it; and,
beside them, the goals through which the right policy itself was active in those draws.

The goals read are those the method chooses by (``lifelong``'s valued activations; the
paper's for the others). The probes read the bank without touching the agent's own
forward, so the run is the one the benchmark makes.

Run: ``python bench/choice_profile.py [--steps] [--world taxi] [--methods lifelong]``.
"""

from __future__ import annotations

import argparse
from collections import Counter, defaultdict
from typing import Any

import numpy as np
import torch
from rdflib import RDFS

from emdb_kg.config import METHODS, preset
from emdb_kg.loop.agent import Agent
from emdb_kg.loop.policies import INTERNAL_POLICIES as PLUGINS
from emdb_kg.runs.metering import Meter, MeteredWorld
from emdb_kg.runs.worlds import make_world
from sim.oracle import GoalUnreachableError, expert_policy
from sim.taxi_world import TaxiWorld
from sim.world import FruitShopWorld

INTERNAL_POLICIES = tuple(p.name for p in PLUGINS)
REASONS = ("no C-Node", "P-Node silent", "goal dormant", "weak", "lost the draw")


def _why_not(
    agent: Agent, policy: str, acts: dict[str, float]
) -> tuple[str, tuple[int | None] | None]:
    """Why ``policy``, the right one here, could lose this iteration (module docstring).

    Reads the bank directly (a full forward of this state, which its cache serves) and the
    goals the method chooses by, so the agent's own forward of the iteration stays as it
    was."""
    view = agent.view
    index = agent.domain.index(policy)
    mine = np.flatnonzero(view.cnode_policy == index) if view.cnodes else np.zeros(0, int)
    if mine.size == 0:
        return "no C-Node", None
    thr = agent.config.activation_threshold
    classes = agent.bank.activations(agent.state)
    fires = [c for c in mine.tolist() if classes[view.pnode_class[view.cnode_pnode[c]]] > thr]
    if not fires:
        return "P-Node silent", None
    goals = agent.valued_goal_activations(classes)
    live = [c for c in fires if goals[view.cnode_goal[c]] > thr]
    if not live:
        return "goal dormant", None
    best = _most_active(agent, live, goals, classes)
    depth = (_depth(agent, int(view.cnode_goal[best])),)  # (None,): no link to a mission
    if acts[policy] <= agent.internal["novelty"].weight:
        return "weak", depth
    return "lost the draw", depth


def _most_active(agent: Agent, cnodes: list[int], goals: np.ndarray, classes: np.ndarray) -> int:
    """The C-Node of ``cnodes`` most active in this state: its goal's activation times its
    P-Node's class."""
    view = agent.view
    return max(
        cnodes,
        key=lambda c: goals[view.cnode_goal[c]] * classes[view.pnode_class[view.cnode_pnode[c]]],
    )


def _winner(agent: Agent, policy: str, labels: dict[str, str]) -> str:
    """The goal of ``policy``'s most active C-Node in this state (by the goals the method
    chooses by, times its P-Node), named by its label and its depth below a mission;
    ``labels`` caches the labels read from the memory."""
    view = agent.view
    index = agent.domain.index(policy)
    mine = np.flatnonzero(view.cnode_policy == index) if view.cnodes else np.zeros(0, int)
    if mine.size == 0:
        return f"{policy} (no C-Node)"
    classes = agent.bank.activations(agent.state)
    goals = agent.valued_goal_activations(classes)
    g = int(view.cnode_goal[_most_active(agent, mine.tolist(), goals, classes)])
    key = str(view.goals[g])
    if key not in labels:
        label = agent.ltm.graph.value(view.goals[g], RDFS.label)
        labels[key] = str(label) if label is not None else key.rsplit("/", 1)[-1]
    depth = _depth(agent, g)
    where = "no link to a mission" if depth is None else f"depth {depth}"
    return f"{policy} via '{labels[key]}' ({where})"


def _depth(agent: Agent, g: int) -> int | None:
    """Links from goal ``g`` up to a goal with a drive (its distance from a mission), or
    None when no chain of graph links leads to one (the goal's activation then comes from
    its floor or a measured hand-over)."""
    view = agent.view
    frontier, seen, depth = [g], {g}, 0
    while frontier:
        if any(view.goal_drive[x] is not None for x in frontier):
            return depth
        frontier = [p for x in frontier for p, _ in view.goal_parents[x] if p not in seen]
        seen.update(frontier)
        depth += 1
    return None


def _right_policy(world: Any) -> str | None:
    """The policy a shortest path runs next from the world's state (None: no path)."""
    if isinstance(world, FruitShopWorld):
        try:
            return expert_policy(world.shop.state, config=world.config)
        except GoalUnreachableError:
            return None
    if isinstance(world, TaxiWorld):
        return world.next_macro()
    return None


def _agent(
    method: str, world_name: str, seed: int, trials: int, budget: int
) -> tuple[Agent, Any, Meter | None]:
    """The agent, its world and, outside the fruit shop, the meter of its budget, as the
    benchmarks make them."""
    if world_name == "fruit-shop":
        world = make_world("fruit-shop", trials=trials)
        return Agent(preset(method), world, seed=seed), world, None
    world = make_world(world_name, trials=budget)
    meter = Meter(budget)
    return Agent(preset(method), MeteredWorld(world, meter), seed=seed), world, meter


def profile(
    method: str,
    seed: int,
    *,
    world_name: str,
    trials: int,
    budget: int,
    steps: bool = False,
    winners: bool = False,
) -> dict[str, Any]:
    """Counts of the pickers over the last 100 trials and, with ``steps``, the split by step
    (with ``winners``, what won the draws the right policy lost, by step)."""
    agent, world, meter = _agent(method, world_name, seed, trials, budget)
    per_trial: dict[int, dict[str, Any]] = defaultdict(
        lambda: {
            "counts": Counter(),
            "picked": [],
            "steps": defaultdict(Counter),
            "depths": [],
            "winners": [],
        }
    )
    labels: dict[str, str] = {}
    pick = agent.select_policy

    def recording(acts: dict[str, float]) -> str:
        choice = pick(acts)
        row = per_trial[agent.trial]
        row["counts"][choice if choice in INTERNAL_POLICIES else "domain"] += 1
        if choice not in INTERNAL_POLICIES:
            row["picked"].append(acts[choice])
        right = _right_policy(world) if steps else None
        if right is None:
            return choice
        cell = row["steps"][right]
        cell["trials"] = 1  # the trials that reached this step, once each (summed below)
        cell["iterations"] += 1
        cell["exploited"] += int(agent.exploited)
        if choice == right:
            cell["right policy"] += 1
            return choice
        kind = (
            "novelty"
            if choice == "novelty"
            else ("internal" if choice in INTERNAL_POLICIES else "other policy")
        )
        cell[kind] += 1
        reason, depth = _why_not(agent, right, acts)
        cell[f"{kind}: {reason}"] += 1
        if depth is not None:
            row["depths"].append((right, depth[0]))
        if winners and kind == "other policy" and reason == "lost the draw":
            row["winners"].append((right, _winner(agent, choice, labels)))
            row["winners"].append((right, "(right) " + _winner(agent, right, labels)))
        return choice

    agent.select_policy = recording  # type: ignore[method-assign, unused-ignore]
    records = []
    while not meter.spent if meter is not None else agent.trial < trials:
        records.append(agent.run_trial())
    agent.finish()
    if meter is not None:  # an episode the budget cut short is left out, as the benchmark does
        meter.close()
        records = records[: len(meter.episodes)]
    last = [r.trial for r in records[-100:]]
    counts: Counter[str] = Counter()
    picked: list[float] = []
    by_step: dict[str, Counter[str]] = defaultdict(Counter)
    depths: dict[str, list[int | None]] = defaultdict(list)
    won: dict[str, Counter[str]] = defaultdict(Counter)
    for t in last:
        row = per_trial[t]
        counts.update(row["counts"])
        picked.extend(row["picked"])
        for step, cell in row["steps"].items():
            by_step[step].update(cell)
        for step, depth in row["depths"]:
            depths[step].append(depth)
        for step, winner in row["winners"]:
            won[step][winner] += 1
    return {
        "counts": counts,
        "activation": sum(picked) / len(picked) if picked else float("nan"),
        "per_trial": sum(r.iterations for r in records[-100:]) / len(last),
        "success": sum(r.success for r in records[-100:]) / len(last),
        "by_step": by_step,
        "depths": depths,
        "winners": won,
    }


def main() -> None:
    """Print one row per method and, with --steps, each method's split by step."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--world", default="fruit-shop", choices=("fruit-shop", "taxi"))
    parser.add_argument("--trials", type=int, default=750, help="fruit-shop trials")
    parser.add_argument("--budget", type=int, default=60000, help="Taxi's environment steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", action="store_true", help="split each method by task step")
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated methods")
    parser.add_argument(
        "--winners", type=int, default=0, help="with --steps: name the N commonest winners"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    names = ["domain", *INTERNAL_POLICIES]
    print(
        f"{'method':<10} {'it/trial':>8} {'success':>8} "
        + " ".join(f"{n:>20}" for n in names)
        + f" {'picked activation':>18}"
    )
    results = {}
    for method in args.methods.split(","):
        results[method] = r = profile(
            method,
            args.seed,
            world_name=args.world,
            trials=args.trials,
            budget=args.budget,
            steps=args.steps,
            winners=args.winners > 0,
        )
        total = sum(r["counts"].values())
        shares = " ".join(f"{100 * r['counts'][n] / total:>19.1f}%" for n in names)
        print(
            f"{method:<10} {r['per_trial']:>8.2f} {r['success']:>8.2f} {shares}"
            f" {r['activation']:>18.3f}"
        )
    if not args.steps:
        return
    kinds = ("right policy", "novelty", "other policy", "internal", "exploited")
    for method, r in results.items():
        print(
            f"\n{method}, last 100 trials, by the next policy of a shortest path (share of the"
            " step's iterations; the reasons: why the right policy could lose, by what won)"
        )
        print(
            f"{'step':<14} {'trials':>6} {'iterations':>10} " + " ".join(f"{c:>13}" for c in kinds)
        )
        for step, row in sorted(r["by_step"].items(), key=lambda kv: -kv[1]["iterations"]):
            n = row["iterations"]
            cells = " ".join(f"{100 * row[c] / n:>12.1f}%" for c in kinds)
            depth = r["depths"].get(step)
            reasons = ", ".join(
                f"{k} {100 * row[f'{k}: {why}'] / n:.1f}% {why}"
                for k in ("novelty", "other policy")
                for why in REASONS
                if row[f"{k}: {why}"]
            )
            linked = [d for d in depth or [] if d is not None]
            mean_depth = f"; depth {np.mean(linked):.2f}" if linked else ""
            if depth and len(linked) < len(depth):
                mean_depth += (
                    f" ({len(depth) - len(linked)} of {len(depth)} not linked to a mission)"
                )
            print(
                f"{step:<14} {row['trials']:>6} {n:>10} {cells}\n{'':<32} {reasons or '-'}"
                f"{mean_depth}"
            )
            won = r["winners"][step]
            right_via = Counter({k: v for k, v in won.items() if k.startswith("(right) ")})
            for winner, count in (won - right_via).most_common(args.winners):
                print(f"{'':<32} lost to {winner}: {100 * count / n:.1f}%")
            for winner, count in right_via.most_common(args.winners):
                print(f"{'':<32} while {winner[8:]}: {100 * count / n:.1f}%")


if __name__ == "__main__":
    main()
