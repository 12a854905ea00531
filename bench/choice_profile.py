"""Where the iterations go: what chose each action in the last trials of a run, and why.

For each method it runs ``--trials`` trials (seed ``--seed``) in the fruit shop
and, over the last 100 trials, counts the iterations by what the softmax
picked (a domain policy through its C-Nodes, novelty, or one of the internal
discovery policies) and the mean activation of the picked domain policies.

With ``--steps`` it also splits ``combined``'s last 100 trials by the step of
the task the robot stood at, named by the oracle's next policy (the first
policy of a shortest plan to a correct sort from that state: pick, change
hands, place, test, accept, discard, ask), and says for each step how often
that policy was picked through its C-Nodes, how often novelty took the
iteration, and why novelty could win there:

- **no C-Node**: no C-Node has the oracle's policy;
- **P-Node silent**: C-Nodes of it exist, but none of their P-Nodes is active here;
- **goal dormant**: a P-Node is active, but none of its C-Nodes' goals is;
- **weak**: a C-Node is active, at most ``novelty weight`` (it then loses to novelty
  often); the mean depth of its goal below a mission says how much attenuation
  (0.7 per level) cost;
- **lost the draw**: the oracle's policy was the most active, and the softmax drew
  novelty all the same.

Run: ``python bench/choice_profile.py [--steps]``.
"""

from __future__ import annotations

import argparse
from collections import Counter, defaultdict
from typing import Any

import numpy as np
import torch

from emdb_kg.config import METHODS, preset
from emdb_kg.loop.agent import Agent
from emdb_kg.loop.policies import INTERNAL_POLICIES as PLUGINS
from emdb_kg.runs.worlds import make_world
from sim.oracle import GoalUnreachableError, expert_policy
from sim.world import FruitShopWorld

INTERNAL_POLICIES = tuple(p.name for p in PLUGINS)
REASONS = ("no C-Node", "P-Node silent", "goal dormant", "weak", "lost the draw")


def _why_novelty(agent: Agent, policy: str, acts: dict[str, float]) -> tuple[str, int | None]:
    """Why novelty could take an iteration at which the oracle would run ``policy``."""
    view = agent.view
    index = agent.domain.index(policy)
    mine = np.flatnonzero(view.cnode_policy == index) if view.cnodes else np.zeros(0, int)
    if mine.size == 0:
        return "no C-Node", None
    thr = agent.config.activation_threshold
    classes = agent.class_activations()
    fires = [c for c in mine if classes[view.pnode_class[view.cnode_pnode[c]]] > thr]
    if not fires:
        return "P-Node silent", None
    goals = agent.goal_activations()
    live = [c for c in fires if goals[view.cnode_goal[c]] > thr]
    if not live:
        return "goal dormant", None
    best = max(
        live,
        key=lambda c: goals[view.cnode_goal[c]] * classes[view.pnode_class[view.cnode_pnode[c]]],
    )
    depth = _depth(agent, int(view.cnode_goal[best]))
    if acts[policy] <= agent.internal["novelty"].weight:
        return "weak", depth
    return "lost the draw", depth


def _depth(agent: Agent, g: int) -> int:
    """Links from goal ``g`` up to a goal with a drive (its distance from a mission)."""
    view = agent.view
    frontier, seen, depth = [g], {g}, 0
    while frontier:
        if any(view.goal_drive[x] is not None for x in frontier):
            return depth
        frontier = [p for x in frontier for p, _ in view.goal_parents[x] if p not in seen]
        seen.update(frontier)
        depth += 1
    return depth


def profile(method: str, seed: int, trials: int, steps: bool = False) -> dict[str, Any]:
    """Counts of the pickers over the last 100 trials and, with ``steps``, the split by step."""
    world = make_world("fruit-shop", trials=trials)
    agent = Agent(preset(method), world, seed=seed)
    counts: Counter[str] = Counter()
    picked: list[float] = []
    by_step: dict[str, Counter[str]] = defaultdict(Counter)
    depths: dict[str, list[int]] = defaultdict(list)
    pick = agent.select_policy
    last = trials - min(100, trials)

    def recording(acts: dict[str, float]) -> str:
        choice = pick(acts)
        if agent.trial <= last:
            return choice
        counts[choice if choice in INTERNAL_POLICIES else "domain"] += 1
        if choice not in INTERNAL_POLICIES:
            picked.append(acts[choice])
        if steps and isinstance(world, FruitShopWorld):
            try:
                step = expert_policy(world.shop.state, config=world.config)
            except GoalUnreachableError:
                return choice
            row = by_step[step]
            row["iterations"] += 1
            if choice == step:
                row["oracle's policy"] += 1
            elif choice == "novelty":
                row["novelty"] += 1
                reason, depth = _why_novelty(agent, step, acts)
                row[reason] += 1
                if depth is not None:
                    depths[step].append(depth)
            elif choice in INTERNAL_POLICIES:
                row["internal"] += 1
            else:
                row["other policy"] += 1
        return choice

    agent.select_policy = recording  # type: ignore[method-assign, unused-ignore]
    records = agent.run(trials)
    tail = records[last:]
    return {
        "counts": counts,
        "activation": sum(picked) / len(picked) if picked else float("nan"),
        "per_trial": sum(r.iterations for r in tail) / len(tail),
        "by_step": by_step,
        "depths": depths,
    }


def main() -> None:
    """Print one row per method and, with --steps, the split of combined by step."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=750)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", action="store_true", help="split combined by task step")
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated methods")
    args = parser.parse_args()
    torch.set_num_threads(1)
    names = ["domain", *INTERNAL_POLICIES]
    print(
        f"{'method':<10} {'it/trial':>8} "
        + " ".join(f"{n:>20}" for n in names)
        + f" {'picked activation':>18}"
    )
    results = {}
    for method in args.methods.split(","):
        results[method] = r = profile(method, args.seed, args.trials, args.steps)
        total = sum(r["counts"].values())
        shares = " ".join(f"{100 * r['counts'][n] / total:>19.1f}%" for n in names)
        print(f"{method:<10} {r['per_trial']:>8.2f} {shares} {r['activation']:>18.3f}")
    if not args.steps:
        return
    r = results["combined"]
    columns = ("oracle's policy", "novelty", *REASONS, "other policy", "internal")
    print(
        "\ncombined, last 100 trials, by the oracle's next policy (share of the step's iterations)"
    )
    print(f"{'step':<14} {'iterations':>10} " + " ".join(f"{c:>15}" for c in columns) + "  depth")
    for step, row in sorted(r["by_step"].items(), key=lambda kv: -kv[1]["iterations"]):
        n = row["iterations"]
        cells = " ".join(f"{100 * row[c] / n:>14.1f}%" for c in columns)
        depth = r["depths"].get(step)
        mean_depth = f"{np.mean(depth):.2f}" if depth else "-"
        print(f"{step:<14} {n:>10} {cells}  {mean_depth}")


if __name__ == "__main__":
    main()
