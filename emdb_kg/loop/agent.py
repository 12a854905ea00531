"""The e-MDB cognitive loop: one iteration of perception, motivation, action and learning.

Implements the architecture of the paper's section 2 in any world behind the
:class:`~emdb_kg.loop.world.World` interface, with the rules of the authors'
public implementation (``docs/reference-loop.md``). One iteration:

1. **Activations.** All perceptual classes are evaluated on the current state
   in one batched forward. A goal's activation is the maximum over its inputs:
   its mission drive, its upstream goals at ``attenuation`` (0.7) times theirs,
   and the floors internal policies put under it (an unlearned
   environment-effect goal's). A C-Node's is world model x goal x P-Node (the
   one world model is always 1); a world policy's is the maximum over its
   C-Nodes. The internal policies (:mod:`emdb_kg.loop.internal`) have their
   weight while they have work.
2. **Selection.** A softmax with temperature 0.3 over the policies active
   above 0.01 picks one; novelty runs the next world policy of a shuffled cycle.
   The lifelong method chooses by valued activations instead
   (:mod:`emdb_kg.loop.value`: links weighted by their value, measured links
   where the graph brings a goal nothing, satisfied or retired goals closed,
   floors faded, a covering mission C-Node exploited); everything else reads the
   paper's, but for a goal only a measured link made active, which learns too.
3. **Learning** (:mod:`emdb_kg.loop.learning`): rewards, the goals' own classes,
   points and antipoints, new P-Nodes and C-Nodes.
4. **Discovery.** The internal policies look at the step and at what was
   learned: new environment effects, confident P-Nodes (top-down) and newly
   learned classes (bottom-up) change the structure of memory.

Structural changes go to the long-term memory graph with their provenance;
the loop reads the structure back through a compiled view that is rebuilt
only when the graph changed, never querying SPARQL per iteration.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from rdflib import URIRef

from emdb_kg.config import MethodConfig
from emdb_kg.errors import ConfigError
from emdb_kg.loop.compiled import MemoryView, compile_memory
from emdb_kg.loop.effectance import EffectRule, ExternalEffectance
from emdb_kg.loop.internal import InternalPolicy
from emdb_kg.loop.learning import Step, learn
from emdb_kg.loop.motivation import MissionDrive
from emdb_kg.loop.policies import build_internal_policies
from emdb_kg.loop.topdown import InternalEffectance
from emdb_kg.loop.value import GoalValues
from emdb_kg.loop.world import (
    Mission,
    StepOutcome,
    TrialStart,
    World,
    check_world,
    reset_world,
    step_world,
)
from emdb_kg.memory import LongTermMemory
from emdb_kg.perception import ClassifierBank

__all__ = ["Agent", "TrialRecord"]

_PREFIX = {"goal": "G", "pnode": "P", "cnode": "C"}


@dataclass(frozen=True)
class TrialRecord:
    """One trial: its curriculum phase, how many iterations it took, and the floor."""

    trial: int
    phase: int
    iterations: int
    success: bool
    optimal_steps: int | None


def run_seeds(seed: int) -> tuple[np.random.SeedSequence, np.random.Generator, int]:
    """The world's seed sequence, the agent's generator and the torch seed, all from ``seed``
    (a peer that meets the same tasks, or draws its own choices, takes them from here too)."""
    sequence = np.random.SeedSequence(int(seed))
    world, agent, torch_seq = sequence.spawn(3)
    torch_seed = int(torch_seq.generate_state(1, dtype=np.uint64)[0] % (2**62))
    return world, np.random.default_rng(agent), torch_seed


class Agent:
    """A robot running the e-MDB loop in a world under one method's config.

    Args:
        config: the method (see :mod:`emdb_kg.config`).
        world: the task, behind the :class:`~emdb_kg.loop.world.World` interface;
            the agent seeds it.
        seed: seeds every generator of the run (the world, the agent, torch).
        ltm: the long-term memory to write to (a new embedded one by default).
        run_id: names the memory's instances when ``ltm`` is not given.
    """

    def __init__(
        self,
        config: MethodConfig,
        world: World,
        *,
        seed: int = 0,
        ltm: LongTermMemory | None = None,
        run_id: str | None = None,
    ) -> None:
        problems = check_world(world)
        if problems:
            raise ConfigError(f"the world cannot serve the loop: {'; '.join(problems)}")
        self.config = config
        self.seed = seed
        self.world = world
        world_seed, self.rng, torch_seed = run_seeds(seed)
        world.seed(world_seed)
        # the classes read as many values as the world perceives
        perception = dataclasses.replace(config.perception, input_dim=len(world.perception_names))
        self.bank = ClassifierBank(perception, seed=torch_seed)
        self.ltm = (
            ltm if ltm is not None else LongTermMemory(run_id=run_id or f"{config.name}-{seed}")
        )
        self.domain: list[str] = list(world.policy_names)
        self.domain_index = {name: i for i, name in enumerate(self.domain)}
        """Each world policy's position in ``domain``."""
        self.missions: list[Mission] = [
            m for m in world.missions if m.terminal or not config.terminal_mission_only
        ]
        self._pursued = frozenset(m.name for m in self.missions)
        self.internal: dict[str, InternalPolicy] = build_internal_policies(config)
        self.values: GoalValues | None = (
            GoalValues(config.value, [m.name for m in self.missions]) if config.value.any else None
        )
        """What goals and links bring the mission (the lifelong method; None in the paper's)."""
        self.policies: list[str] = [
            *self.domain,
            *(name for name, p in self.internal.items() if p.enabled),
        ]
        self.drives: dict[str, MissionDrive] = {}
        self.trial_length = config.iterations_per_trial or world.trial_length
        self.iteration = 0
        self.trial = 0
        self.phase = 1
        self.skipped: set[str] = set()
        self.records: list[TrialRecord] = []
        self._truncated = False
        self._counts = {"goal": 0, "pnode": 0, "cnode": 0}
        self._drive_iris: dict[str, URIRef] = {}
        self.world_model = self.ltm.iri("world-model", world.name)
        self._setup_memory()
        self.view: MemoryView = compile_memory(self.ltm, self.domain)
        self._counts = {
            "goal": len(self.view.goals),
            "pnode": len(self.view.pnodes),
            "cnode": len(self.view.cnodes),
        }
        self.state = np.zeros(len(world.perception_names))
        self._classes = np.zeros(0)
        self._goals = np.zeros(0)
        self._cnodes = np.zeros(0)
        self._perceived = 0  # counts the states perceived, so each has its own key
        self._classes_key: tuple[int, int, bytes | None] | None = None
        # the last forward: its (state, bank revision), its mask (None: every class), its result
        self._evaluated: tuple[tuple[int, int], np.ndarray | None, np.ndarray] | None = None
        self._needed = np.zeros(0, dtype=bool)  # the classes the iteration reads
        # the last goal walk: its view, its inputs (drives' activations, floors), its result
        self._goals_view: MemoryView | None = None
        self._goals_key: tuple[tuple[tuple[str, float], ...], dict[int, float]] | None = None
        self._goals_walked = np.zeros(0)
        self._floors_now: dict[int, float] = {}  # the floors of the last walk
        self._valued_view: MemoryView | None = None  # the last valued walk, likewise
        self._valued_key: tuple[object, ...] | None = None
        self._valued_walked = np.zeros(0)
        # the walk's links with their weights multiplied out, for a view and its factors
        self._walk_weights: tuple[Any, ...] | None = None
        self.exploited = False
        """Whether the last choice was made from the mission's C-Nodes alone (lifelong)."""

    # ------------------------------------------------------------ set-up

    def _setup_memory(self) -> None:
        """Write the innate nodes (policies, the world model, needs, drives) where missing.

        A memory carried over from an earlier run keeps its nodes; only what
        this world and method add is written (a new task's world model, a policy
        or drive the earlier one lacked). The C-Nodes of an earlier world model
        keep counting: a C-Node's world-model factor is 1 for every world model
        (with one world per run, as in the reference, that is the current one).
        """
        cfg = self.config
        ltm = self.ltm
        if not ltm.exists(self.world_model):
            for name in self.domain:
                if not ltm.exists(ltm.iri("policy", name)):
                    ltm.add_policy(name)
            ltm.add_world_model(self.world.name, label=self.world.label)
        needs: list[tuple[str, float, Mission | None]] = [
            (m.name, cfg.mission_weight, m) for m in self.missions
        ]
        needs += [(name, p.weight, None) for name, p in self.internal.items() if p.enabled]
        for name, weight, mission in needs:
            drive = ltm.iri("drive", name)
            if not ltm.exists(drive):
                need = ltm.add_need(
                    name, weight=weight, label=mission.label if mission is not None else None
                )
                ltm.add_drive(
                    name,
                    weight=weight,
                    need=need,
                    label=f"{name} mission" if mission is not None else None,
                )
            self._drive_iris[name] = drive
            if mission is not None:
                self.drives[name] = MissionDrive(
                    name,
                    weight,
                    min_evaluation=cfg.drive_min_evaluation,
                    decay=cfg.drive_decay,
                )

    # ------------------------------------------------------------ structure

    def refresh_view(self) -> None:
        """Rebuild the compiled view if the memory's structure changed since."""
        if self.view.version != self.ltm.structure_version:
            self.view = compile_memory(self.ltm, self.domain)

    def _name(self, kind: str) -> str:
        """The next name of a kind: G1, G2, ... for goals, P1, ... and C1, ..."""
        self._counts[kind] += 1
        return f"{_PREFIX[kind]}{self._counts[kind]}"

    def new_goal(
        self,
        label: str,
        *,
        origin: str,
        own_class: bool = False,
        first_point: np.ndarray | None = None,
        **links: Any,
    ) -> URIRef:
        """Write a new goal; with ``own_class`` it gets a perceptual class of its own,
        seeded with ``first_point`` if given (a seed sample: no confidence entry)."""
        k = None
        if own_class:
            k = self.bank.add_class(history=self.config.goal_history)
            if first_point is not None:
                self.bank.add_sample(k, first_point, True, history=None)
        return self.ltm.add_goal(
            self._name("goal"),
            label=label,
            origin=origin,
            class_index=k,
            iteration=self.iteration,
            trial=self.trial,
            **links,
        )

    def new_pnode_and_cnode(self, goal: URIRef, policy: str, prior: np.ndarray) -> None:
        """A new P-Node seeded with the prior state, and its C-Node for ``goal`` and ``policy``."""
        k = self.bank.add_class()
        self.bank.add_sample(k, prior, True)
        pnode = self.ltm.add_pnode(
            self._name("pnode"), class_index=k, iteration=self.iteration, trial=self.trial
        )
        self.ltm.add_cnode(
            self._name("cnode"),
            goal=goal,
            pnode=pnode,
            policy=self.ltm.iri("policy", policy),
            world_model=self.world_model,
            iteration=self.iteration,
            trial=self.trial,
        )

    def new_mission_goal(self, mission: str, reached: np.ndarray) -> URIRef:
        """The goal of a mission drive that rewarded for the first time, seeded with the state."""
        label = next(m.label for m in self.missions if m.name == mission)
        return self.new_goal(
            label,
            origin="mission",
            own_class=True,
            first_point=reached,
            drive=self._drive_iris[mission],
        )

    def describe(self, points: np.ndarray) -> str:
        """What a set of states has in common, in the world's words ("" if it cannot say)."""
        describe = getattr(self.world, "describe", None)
        return str(describe(points)) if describe is not None else ""

    def describe_effect(self, dimension: int) -> str:
        """The label of the goal that recreates a jump of perceived value ``dimension``."""
        describe = getattr(self.world, "describe_effect", None)
        if describe is not None:
            return str(describe(dimension))
        names = self.world.perception_names
        name = names[dimension] if 0 <= dimension < len(names) else "?"
        return f"Effect on {name} recreated"

    @property
    def effect_rule(self) -> EffectRule:
        """What an environment effect is (external effectance's rule)."""
        return cast(ExternalEffectance, self.internal[ExternalEffectance.name]).rule

    @property
    def topdown_delta(self) -> float:
        """The rise of its P-Node's activation that rewards a top-down goal."""
        topdown = cast(InternalEffectance, self.internal[InternalEffectance.name])
        return float(topdown.config.threshold_delta)

    # ------------------------------------------------------------ activations

    def class_activations(self, needed: np.ndarray | None = None) -> np.ndarray:
        """Every class's activation in the current state (with a (K,) mask ``needed``,
        those classes', the others read 0): one batched forward, and none while neither
        the state, nor any class changed since the last one, nor the mask asks for a
        class that one did not evaluate."""
        mask = None if needed is None else needed.tobytes()
        key = (self._perceived, self.bank.revision, mask)
        if key == self._classes_key:
            return self._classes
        evaluated = self._evaluated
        if (
            needed is not None
            and evaluated is not None
            and evaluated[0] == key[:2]
            and len(evaluated[2]) == len(needed)
            and (evaluated[1] is None or not (needed & ~evaluated[1]).any())
        ):
            # a narrower mask than a forward of this state and bank had: a class's value is
            # the same bits whichever others are evaluated, so that forward's, the others 0
            classes = evaluated[2].copy()
            classes[~needed] = 0.0
            self._classes = classes
        elif len(self.bank):
            self._classes = self.bank.activations(self.state, needed)
            self._evaluated = (key[:2], None if needed is None else needed.copy(), self._classes)
        else:
            self._classes = np.zeros(0)
        self._classes_key = key
        return self._classes

    def _needed_classes(self, goals: np.ndarray) -> np.ndarray:
        """(K,) bool: the classes an iteration reads, given the goals' activations.

        A goal's activation decides which classes matter: the class of every goal above
        the threshold (its reward and its own class read it), and the P-Node class of
        every C-Node whose goal is active at all (a C-Node's activation is the product
        of the two, so an inactive goal's reads none; points and antipoints go only to
        C-Nodes of goals above the threshold). Evaluating only these halves the forward
        of a long run (about 15 of 28 classes).
        """
        view = self.view
        needed = np.zeros(len(self.bank), dtype=bool)
        if view.cnodes:
            needed[view.cnode_class[goals[view.cnode_goal] > 0.0]] = True
        needed[view.goal_class[goals > self.config.activation_threshold]] = True
        return needed

    def perceive(self, perception: np.ndarray) -> None:
        """Take ``perception`` as the current state (a step's or a reset's; a probe's, to
        read the agent in a state of its choosing): what depends on the state is read
        afresh."""
        self.state = perception
        self._perceived += 1

    def _floors(self) -> dict[int, float]:
        """The least activation the internal policies put under goals now."""
        floors: dict[int, float] = {}
        for policy in self.internal.values():
            for g, floor in policy.goal_floors(self).items():
                floors[g] = max(floors.get(g, floor), floor)
        return floors

    def goal_activations(self) -> np.ndarray:
        """Every goal's activation: the maximum over its drive, its attenuated upstream
        goals and the floors the internal policies put under it."""
        view = self.view
        floors = self._floors()
        self._floors_now = floors
        # the walk below is over every goal: skipped while none of its inputs changed
        key = (tuple((m, d.activation) for m, d in self.drives.items()), floors)
        if view is self._goals_view and key == self._goals_key:
            return self._goals_walked.copy()
        acts = self._walk(floors)
        self._goals_view, self._goals_key, self._goals_walked = view, key, acts.copy()
        return acts

    def _walk(
        self,
        floors: dict[int, float],
        gates: tuple[bool, ...] | None = None,
        factors: list[list[float]] | None = None,
        handoffs: list[list[tuple[int, float]]] | None = None,
    ) -> np.ndarray:
        """The walk over every goal, upstream goals first: a goal takes the maximum of its
        drive, its upstream goals' activations at their links' attenuation (times each
        link's factor, if given) and its floor; a goal whose gate is closed takes none.

        ``handoffs``: per goal, measured links (goal, share), which a goal uses only where
        its drive and graph links bring it nothing (after the first sweep); they take the
        attenuation too, and since they need not follow the graph's order the walk is
        repeated until nothing changes (a maximum of products below 1: at most one sweep
        per goal).

        The walk runs on Python floats with each link's weight (attenuation times factor)
        multiplied out once per view and set of factors (:meth:`_walk_links`): the products
        are formed in the same order as ``attenuation * factor * upstream``, so every
        activation is the same double."""
        view = self.view
        n = len(view.goals)
        links, measured = self._walk_links(factors, handoffs)
        start = [0.0] * n
        for g, drive in view.drive_goals:
            if drive in self.drives:
                start[g] = self.drives[drive].activation
        order = view.order if gates is None else [g for g in view.order if gates[g]]
        acts = [0.0] * n
        graph = [0.0] * n
        own: list[bool] | None = None
        for _ in range(n if handoffs else 1):
            before = acts.copy()
            for g in order:
                value = start[g]
                for parent, weight in links[g]:
                    carried = weight * acts[parent]
                    if carried > value:  # max(value, carried), as the builtin decides it
                        value = carried
                if own is None:
                    graph[g] = value
                elif measured is not None and own[g]:
                    for other, weight in measured[g]:
                        carried = weight * acts[other]
                        if carried > value:
                            value = carried
                floor = floors.get(g)
                if floor is not None and floor > value:
                    value = floor
                acts[g] = value
            if own is None:
                own = [v <= 0.0 for v in graph]
                if measured is None or not any(measured[g] for g in range(n) if own[g]):
                    break  # no goal takes a measured link: the first sweep is the walk
            elif acts == before:
                break
        return np.array(acts, dtype=np.float64)

    def _walk_links(
        self,
        factors: list[list[float]] | None,
        handoffs: list[list[tuple[int, float]]] | None,
    ) -> tuple[list[list[tuple[int, float]]], list[list[tuple[int, float]]] | None]:
        """Per goal, its upstream links as (goal, weight) and its measured links likewise,
        the weight multiplied out (attenuation x factor, attenuation x share); kept while
        the view and the factors' and measured links' lists are the same objects (the
        value module keeps them per version). The paper's walk, with neither, reads the
        view's links as they are, and leaves the kept ones to the valued walk that comes
        after it."""
        view = self.view
        if factors is None and handoffs is None:
            return view.goal_parents, None
        kept = self._walk_weights
        if kept is not None and kept[0] is view and kept[1] is factors and kept[2] is handoffs:
            return kept[3], kept[4]
        links: list[list[tuple[int, float]]]
        if factors is None:
            links = view.goal_parents
        else:
            links = [
                [
                    (parent, attenuation * factor)
                    for (parent, attenuation), factor in zip(ups, factors[g], strict=True)
                ]
                for g, ups in enumerate(view.goal_parents)
            ]
        measured = None
        if handoffs is not None:
            attenuation = self.config.attenuation
            measured = [[(h, attenuation * share) for h, share in edges] for edges in handoffs]
        self._walk_weights = (view, factors, handoffs, links, measured)
        return links, measured

    def valued_goal_activations(self, classes: np.ndarray | None = None) -> np.ndarray:
        """The goal activations the lifelong method chooses by (the paper's without it).

        A link carries its value's share of the upstream activation, a closed goal
        (retired, or satisfied in this state) takes none, and an effect goal's floor is
        scaled by its learning progress; a goal also takes, from each goal it hands the
        state over to, a measured link's share. They steer the choice only: rewards,
        points and the discovery mechanisms read :meth:`goal_activations`, as in the
        paper.
        ``classes``: the classes' activations in this state, those the gates read among
        them (evaluated here if not given).
        """
        values = self.values
        if values is None:
            return self.goal_activations()
        if classes is None:  # called on its own: the paper's walk first (its floors)
            self.goal_activations()
            mask = np.zeros(len(self.bank), dtype=bool)
            mask[values.needed_classes(self)] = True
            classes = self.class_activations(mask)
        view = self.view
        gates = values.gates(self, classes)
        scales = values.floor_scales(self)
        floors = {g: f * scales[g] for g, f in self._floors_now.items()}
        # skipped, as the paper's walk is, while none of its inputs changed
        key = (
            tuple((m, d.activation) for m, d in self.drives.items()),
            floors,
            gates,
            values.version,
        )
        if view is self._valued_view and key == self._valued_key:
            return self._valued_walked.copy()
        acts = self._walk(floors, gates, values.link_factors(self), values.handoffs(self))
        self._valued_view, self._valued_key, self._valued_walked = view, key, acts.copy()
        return acts

    def _cnode_activations(self, classes: np.ndarray, goals: np.ndarray) -> np.ndarray:
        view = self.view
        if not view.cnodes:
            return np.zeros(0)
        return goals[view.cnode_goal] * classes[view.cnode_class]

    def policy_activations(self) -> dict[str, float]:
        """The activation of every available policy in the current state."""
        self.refresh_view()
        goals = self.goal_activations()
        self._needed = self._needed_classes(goals)
        if self.values is not None:  # and those the value gates read, in the same forward
            self._needed[self.values.needed_classes(self)] = True
        classes = self.class_activations(self._needed)
        cnodes = self._cnode_activations(classes, goals)
        self._goals, self._cnodes = goals, cnodes  # the iteration's "before" activations
        chosen = None
        if self.values is not None:  # the lifelong method chooses by the valued goals
            valued = self.valued_goal_activations(classes)
            learned = np.maximum(goals, valued)
            if (learned > goals).any():  # a measured link made a goal active: it learns too
                wider = self._needed | self._needed_classes(learned)
                if (wider != self._needed).any():
                    self._needed = wider
                    classes = self.class_activations(wider)
                self._goals = learned
                self._cnodes = self._cnode_activations(classes, learned)
            cnodes = self._cnode_activations(classes, valued)
            chosen = self.values.exploiting(self, valued, classes)
            if chosen is None:  # else a clearly best return, if any
                chosen = self.values.best_by_return(self, cnodes, classes)
        self.exploited = chosen is not None
        domain = np.zeros(len(self.domain))
        if cnodes.size:
            if chosen is None:
                np.maximum.at(domain, self.view.cnode_policy, cnodes)
            else:  # a mission's C-Node covers the state, or one's return is clearly best
                np.maximum.at(domain, self.view.cnode_policy[chosen], cnodes[chosen])
        acts = {name: float(domain[i]) for i, name in enumerate(self.domain)}
        for name, policy in self.internal.items():
            if policy.enabled:
                acts[name] = policy.activation(self) if chosen is None else 0.0
        return acts

    def select_policy(self, acts: dict[str, float]) -> str:
        """Softmax over the available policies active above the threshold."""
        cfg = self.config
        names = [n for n in self.policies if n not in self.skipped]
        pool = [n for n in names if acts[n] > cfg.activation_threshold] or names or self.policies
        values = np.array([acts[n] for n in pool]) / cfg.softmax_temperature
        weights = np.exp(values - values.max())
        # Generator.choice(len(pool), p=...) step by step, without its argument checks:
        # the same cumulative sums, the same one draw, the same index
        cdf = (weights / weights.sum()).cumsum()
        cdf /= cdf[-1]
        return pool[int(cdf.searchsorted(self.rng.random(), side="right"))]

    # ------------------------------------------------------------ the loop

    def drive_input(self, mission: str, seen: TrialStart | StepOutcome) -> float:
        """What a mission drive reads at a reset or after a step (the progress measure when
        the method rewards every step of progress and the world measures it)."""
        if self.config.progress_reward and mission in seen.progress:
            return float(seen.progress[mission])
        return float(seen.drives[mission])

    def start_trial(self) -> int | None:
        """Begin the next trial with the world's reset.

        Returns the world's optimum: the fewest iterations that reach the
        terminal goal from the reset state (None if the world cannot say).
        """
        self.trial += 1
        start = reset_world(self.world, self.trial, missions=self._pursued)
        self.phase = start.phase
        self.perceive(start.perception)
        self._truncated = False
        self.skipped.clear()  # the reset changed the perception: every policy is worth a try
        for mission, drive in self.drives.items():
            drive.reset(self.drive_input(mission, start))
        optimum = getattr(self.world, "optimum", None)
        return None if optimum is None else optimum()

    def iterate(self) -> bool:
        """One iteration of the loop; returns whether the terminal goal was reached."""
        self.iteration += 1
        acts = self.policy_activations()
        policy = self.select_policy(acts)
        step = Step(
            before=self.state,
            classes_before=self._classes,
            goals_before=self._goals,
            cnodes_before=self._cnodes,
            drives_before={m: d.activation for m, d in self.drives.items()},
            executed=policy,
        )
        internal = self.internal.get(policy)
        if internal is not None:
            step.executed = internal.run(self) or policy
        terminal = False
        index = self.domain_index.get(step.executed)
        if index is not None:
            outcome = step_world(self.world, index, trial=self.trial, iteration=self.iteration)
            self.perceive(outcome.perception)
            step.after = self.state
            # the classes of the goals before the step (the mask they gave): what learning
            # reads, and what the next iteration reads here unless a goal's activation
            # moved; a class an internal policy added since is read by neither
            needed = self._needed
            if len(needed) < len(self.bank):
                needed = np.pad(needed, (0, len(self.bank) - len(needed)))
            step.classes_after = self.class_activations(needed)
            learn(self, step, outcome)
            if self.values is not None:
                self.values.observe(self, step)
            terminal = outcome.terminal
            self._truncated = outcome.truncated
        else:
            step.after = self.state
        if self.config.skip_unchanged_policies:
            moved = np.max(np.abs(step.after - step.before)) > self.config.change_tolerance
            if moved:
                self.skipped.clear()
            else:
                self.skipped.add(step.executed)
        return terminal

    def run_trial(self) -> TrialRecord:
        """Run one trial to its end (the terminal goal, the world's end of the trial, or
        :attr:`trial_length` iterations)."""
        optimum = self.start_trial()
        success = False
        iterations = 0
        while iterations < self.trial_length:
            iterations += 1
            with self.ltm.batch():  # the iteration's writes reach the store together
                reached = self.iterate()
            if reached:
                success = True
                break
            if self._truncated:
                break
        if self.values is not None:
            self.values.end_trial(self)
        return TrialRecord(self.trial, self.phase, iterations, success, optimum)

    def run(
        self,
        trials: int,
        *,
        progress: Callable[[TrialRecord], None] | None = None,
        checkpoint: Callable[[Agent], None] | None = None,
        checkpoint_every: int = 0,
    ) -> list[TrialRecord]:
        """Run the trials left until trial ``trials``.

        ``checkpoint(agent)`` is called every ``checkpoint_every`` trials and
        after the last one. Returns every trial record of the run so far.
        """
        while self.trial < trials:
            record = self.run_trial()
            self.records.append(record)
            if progress is not None:
                progress(record)
            if checkpoint is not None and checkpoint_every and self.trial % checkpoint_every == 0:
                checkpoint(self)
        self.finish()
        if checkpoint is not None and not (checkpoint_every and self.trial % checkpoint_every == 0):
            checkpoint(self)
        return self.records

    # ------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict[str, Any]:
        """The agent's state besides the memory graph and the bank, as JSON-ready values.

        Taken between trials: the drives' evaluations are then irrelevant (the
        next reset re-reads them), and so is the world's current scene; the
        world's own state (its generators, its curriculum) travels under
        ``"world"``.
        """
        return {
            "method": self.config.name,
            "config": dataclasses.asdict(self.config),
            "seed": self.seed,
            "run_id": self.ltm.run_id,
            "iteration": self.iteration,
            "trial": self.trial,
            "agent_rng": self.rng.bit_generator.state,
            "internal": {name: p.state_dict() for name, p in self.internal.items()},
            "value": None if self.values is None else self.values.state_dict(),
            "counts": dict(self._counts),
            "world": self.world.state_dict(),
            "perception": list(self.world.perception_names),
            "policies": list(self.domain),
        }

    def load_state_dict(self, state: dict[str, Any], bank: dict[str, Any]) -> None:
        """Continue exactly where :meth:`state_dict` (and the bank's state) left off."""
        self.bank.load_state_dict(bank)
        self.iteration = int(state["iteration"])
        self.trial = int(state["trial"])
        self.rng.bit_generator.state = state["agent_rng"]
        for name, policy in self.internal.items():
            policy.load_state_dict(state["internal"][name])
        if self.values is not None and state.get("value") is not None:
            self.values.load_state_dict(state["value"])
        self._counts = {k: int(v) for k, v in state["counts"].items()}
        self.world.load_state_dict(state["world"])

    def adopt_memory(self, bank: dict[str, Any], *, iteration: int) -> None:
        """Carry over an earlier run's knowledge (its memory is ``self.ltm``) into a new task.

        The classifiers come from ``bank`` (with ``keep_carried_meanings``, each top-down
        goal gets a copy of its P-Node's class as its own; with ``hold_carried_inputs``, the
        carried classes read what the old task never varied at its old value); what the
        internal policies know
        (learned classes, effects already seen, effect goals already learned)
        is read from the graph and the classes' confidence. The lifelong
        iteration clock goes on from ``iteration``; trials count from 1.
        """
        self.bank.load_state_dict(bank)
        if self.config.keep_carried_meanings:  # before holding: the copies are carried classes
            self._keep_goal_meanings()
        if self.config.hold_carried_inputs:
            self.bank.hold_unvaried_inputs()
        self.iteration = int(iteration)
        for policy in self.internal.values():
            policy.adopt(self)
        if self.values is not None:
            self.values.adopt(self)

    def _keep_goal_meanings(self) -> None:
        """Every top-down goal of the carried memory gets a copy of its P-Node's class as its
        own (``MethodConfig.keep_carried_meanings``)."""
        self.refresh_view()
        view = self.view
        kept = [
            (view.goals[g], self.bank.copy_class(int(view.pnode_class[p])))
            for g, p in enumerate(view.goal_derived)
            if p is not None and not view.goal_own_class[g]
        ]
        with self.ltm.batch():
            for goal, k in kept:
                self.ltm.set_class_index(goal, k)
        self.refresh_view()

    def finish(self) -> None:
        """Write every perceptual class's current confidence into the memory, as one batch."""
        self.refresh_view()
        confidence = self.bank.confidence()
        view = self.view
        with self.ltm.batch():
            for g, iri in enumerate(view.goals):
                if view.goal_own_class[g]:
                    self.ltm.set_confidence(iri, float(confidence[view.goal_class[g]]))
            for p, iri in enumerate(view.pnodes):
                self.ltm.set_confidence(iri, float(confidence[view.pnode_class[p]]))
            if self.values is not None:
                self.values.write(self)
