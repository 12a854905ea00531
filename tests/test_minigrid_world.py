"""MiniGrid worlds: perception, macro policies, the oracle, seeding, and e-MDB in them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from emdb_kg import World
from emdb_kg.config import preset
from emdb_kg.errors import ConfigError, InputError
from emdb_kg.loop.world import check_world
from emdb_kg.runs.checkpoint import checkpoint_folders
from emdb_kg.runs.experiments import resume_run, run_one
from emdb_kg.runs.worlds import make_world
from tests.helpers import rollout

pytest.importorskip("minigrid")

from sim.minigrid_world import MACROS, PRIMITIVES, MiniGridWorld, make_minigrid_world

DOORKEY = "MiniGrid-DoorKey-5x5-v0"
ALL = frozenset({"success"})
SOLUTION = ("go_to_key", "pick_up", "go_to_door", "toggle", "go_to_goal")

WORLDS = {
    "doorkey-5x5": lambda: make_minigrid_world(DOORKEY, trials=10),
    "doorkey-5x5-primitive": lambda: make_minigrid_world(DOORKEY, trials=10, actions="primitive"),
    "doorkey-7x7-unregistered": lambda: make_minigrid_world("MiniGrid-DoorKey-7x7-v0", trials=10),
    "unlock": lambda: make_minigrid_world("MiniGrid-Unlock-v0", trials=10),
}


def _seeded(name: str, seed: int = 7) -> MiniGridWorld:
    world = WORLDS[name]()
    world.seed(np.random.SeedSequence(seed))
    return world


def _rollout(world: World, plan: list[int], first_trial: int) -> list[np.ndarray]:
    return rollout(world, plan, first_trial, ALL)


def test_minigrid_is_registered_by_name(checkout_worlds: dict[str, str]) -> None:
    """pyproject.toml registers the factory as ``minigrid``; a name builds the world."""
    assert checkout_worlds["minigrid"] == "sim.minigrid_world:make_minigrid_world"
    world = make_world(f"minigrid:{DOORKEY}", trials=10, options={"actions": "primitive"})
    assert isinstance(world, MiniGridWorld) and world.policy_names == PRIMITIVES
    with pytest.raises(ConfigError, match="name the env"):
        make_world("minigrid", trials=10)
    with pytest.raises(ConfigError, match="its options: actions, macros"):
        make_world(f"minigrid:{DOORKEY}", trials=10, options={"speed": "2"})


def test_the_worlds_name_their_values_and_policies() -> None:
    """DoorKey perceives twelve named values and has the six macros; Unlock has no goal."""
    doorkey = WORLDS["doorkey-5x5"]()
    assert doorkey.policy_names == MACROS
    assert doorkey.perception_names == (
        "agent_x", "agent_y", "agent_dir", "carrying_key", "door_open", "door_locked",
        "key_dx", "key_dy", "door_dx", "door_dy", "goal_dx", "goal_dy",
    )  # fmt: skip
    assert doorkey.trial_length == 20
    unlock = WORLDS["unlock"]()
    assert "go_to_goal" not in unlock.policy_names and "goal_dx" not in unlock.perception_names
    assert [k.name for k in unlock.known_subgoals()] == ["carrying_key", "door_open"]
    primitive = WORLDS["doorkey-5x5-primitive"]()
    assert primitive.trial_length == primitive.env.unwrapped.max_steps == 250


@pytest.mark.parametrize("name", sorted(WORLDS))
def test_world_invariants(name: str) -> None:
    """Perception in [0, 1]; the same seed gives the same series, also after a JSON round
    trip of the world's state between trials."""
    world = _seeded(name)
    assert check_world(world) == []
    rng = np.random.default_rng(3)
    plan = [int(rng.integers(len(world.policy_names))) for _ in range(80)]
    first = _rollout(world, plan, 1)
    assert all(v.shape == (len(world.perception_names),) for v in first)
    assert all(np.all((v >= 0.0) & (v <= 1.0)) for v in first)
    assert all(
        np.array_equal(a, b) for a, b in zip(first, _rollout(_seeded(name), plan, 1), strict=True)
    )
    saved = json.loads(json.dumps(world.state_dict()))
    after = _rollout(world, plan, 30)
    restored = _seeded(name, seed=99)
    restored.load_state_dict(saved)
    assert all(
        np.array_equal(a, b) for a, b in zip(after, _rollout(restored, plan, 30), strict=True)
    )
    other = _rollout(_seeded(name, seed=8), plan, 1)
    assert any(not np.array_equal(a, b) for a, b in zip(first, other, strict=False))


def test_the_solution_succeeds_and_reports_primitive_steps() -> None:
    """go_to_key, pick_up, go_to_door, toggle, go_to_goal solves every DoorKey layout; each
    macro reports its primitive steps; the oracle's optimum is at most these five."""
    world = _seeded("doorkey-5x5")
    for trial in range(1, 21):
        world.reset(trial, missions=ALL)
        optimum, primitive_optimum = world.optimum(), world.optimum_primitive()
        assert optimum is not None and 1 <= optimum <= 5
        total = 0
        for macro in SOLUTION:
            outcome = world.step(world.policy_names.index(macro))
            total += world.last_primitive_steps
            if macro in ("pick_up", "toggle"):
                assert world.last_primitive_steps == 1
        assert outcome.terminal and outcome.drives["success"] == 1.0
        assert primitive_optimum is not None and primitive_optimum <= total
        facts = world.facts(outcome.perception)
        assert facts["at_goal"][0] and facts["door_open"][0] and facts["carrying_key"][0]


def test_a_macro_without_its_target_does_nothing() -> None:
    """A macro whose target is missing, or that would change nothing, takes no step."""
    world = _seeded("doorkey-5x5")
    start = world.reset(1, missions=ALL).perception
    for macro in ("toggle", "drop"):  # no door in front; nothing carried
        outcome = world.step(world.policy_names.index(macro))
        assert world.last_primitive_steps == 0
        assert np.array_equal(outcome.perception, start)
    world.step(world.policy_names.index("go_to_key"))
    world.step(world.policy_names.index("pick_up"))
    held = world.step(world.policy_names.index("go_to_key")).perception  # the key is carried
    assert world.last_primitive_steps == 0 and held[world.perception_names.index("carrying_key")]
    world.step(world.policy_names.index("go_to_door"))
    world.step(world.policy_names.index("go_to_door"))  # already facing it
    assert world.last_primitive_steps == 0


def test_a_locked_door_needs_its_key() -> None:
    """Toggling the locked door without the key does nothing; with it, the door opens."""
    world = _seeded("doorkey-5x5")
    world.reset(1, missions=ALL)
    world.step(world.policy_names.index("go_to_door"))
    world.step(world.policy_names.index("toggle"))
    assert world.last_primitive_steps == 0
    for macro in ("go_to_key", "pick_up", "go_to_door", "toggle"):
        outcome = world.step(world.policy_names.index(macro))
    names = world.perception_names
    assert outcome.perception[names.index("door_open")] == 1.0
    assert outcome.perception[names.index("door_locked")] == 0.0


@pytest.mark.parametrize("name", ["doorkey-5x5", "doorkey-5x5-primitive", "unlock"])
def test_the_oracle_is_never_beaten_by_random_rollouts(name: str) -> None:
    """No random series of policies reaches success in fewer steps than the oracle says."""
    world = _seeded(name, seed=1)
    rng = np.random.default_rng(0)
    successes = 0
    for trial in range(1, 61):
        world.reset(trial, missions=ALL)
        optimum, primitive_optimum = world.optimum(), world.optimum_primitive()
        assert optimum is not None and primitive_optimum is not None
        steps, primitive = 0, 0
        for _ in range(world.trial_length):
            outcome = world.step(int(rng.integers(len(world.policy_names))))
            steps += 1
            primitive += world.last_primitive_steps
            if outcome.terminal or outcome.truncated:
                break
        if outcome.terminal:
            successes += 1
            assert steps >= optimum and primitive >= primitive_optimum
    assert name.endswith("primitive") or successes > 0


def test_known_subgoals_follow_the_task() -> None:
    """Carrying the key, the door open, at the goal: each holds once its step is done."""
    world = _seeded("doorkey-5x5")
    known = world.known_subgoals()
    assert [(k.name, k.terminal) for k in known] == [
        ("carrying_key", False), ("door_open", False), ("at_goal", True),
    ]  # fmt: skip
    states = [world.reset(1, missions=ALL).perception]
    for macro in SOLUTION:
        states.append(world.step(world.policy_names.index(macro)).perception)
    held = np.array([k.holds(np.array(states)) for k in known])
    assert held[:, 0].tolist() == [False, False, False]
    assert held[:, 2].tolist() == [True, False, False]  # after pick_up
    assert held[:, 4].tolist() == [True, True, False]  # after toggle
    assert held[:, 5].tolist() == [True, True, True]
    assert world.describe(np.array(states[2:3])) == "key carried, door locked"


def test_bad_arguments_are_one_line_errors() -> None:
    """An unknown action mode, macro or DoorKey size is a ConfigError."""
    with pytest.raises(ConfigError, match="actions must be"):
        MiniGridWorld(DOORKEY, actions="teleport")
    with pytest.raises(ConfigError, match="macros are a choice"):
        MiniGridWorld(DOORKEY, macros=["fly"])
    with pytest.raises(ConfigError, match="square"):
        MiniGridWorld("MiniGrid-DoorKey-4x4-v0")
    only = make_minigrid_world(DOORKEY, trials=1, macros="go_to_key, pick_up")
    assert only.policy_names == ("go_to_key", "pick_up")


def test_emdb_runs_in_doorkey_and_its_memory_conforms() -> None:
    """Forty trials of e-MDB in DoorKey-5x5: it succeeds, and its memory passes SHACL."""
    result = run_one(preset("combined"), 0, trials=40, world=WORLDS["doorkey-5x5"]())
    assert len(result.trials) == 40
    assert sum(t.success for t in result.trials) >= 20
    assert all(t.optimal_steps is not None and t.optimal_steps <= 5 for t in result.trials)
    assert result.memory.validate().conforms
    labels = {row["label"] for row in result.memory.query("goals").values()}
    assert f"{DOORKEY} solved" in labels


def test_a_run_resumed_between_trials_gives_the_same_series(
    tmp_path: Path, checkout_worlds: dict[str, str]
) -> None:
    """A DoorKey run resumed from its checkpoint at trial 10 ends as the run without a break."""
    spec = f"minigrid:{DOORKEY}"
    whole = run_one(preset("top-down"), 2, trials=20, world=spec)
    folder = tmp_path / "run"
    run_one(preset("top-down"), 2, trials=20, world=spec, folder=folder, checkpoint_every=10)
    for late in checkpoint_folders(folder)[1:]:
        shutil.rmtree(late)
    assert resume_run(folder).trials == whole.trials


def test_leaving_drop_out_of_the_primitive_search_keeps_the_optimum() -> None:
    """With one object to pick up, the oracle's search without drop finds the same fewest
    primitive steps as the search over every action."""
    from sim.minigrid_world import _Search

    world = _seeded("doorkey-5x5", seed=4)
    every_action = [lambda env, a=a: [a] for a in range(len(PRIMITIVES))]
    for trial in range(1, 9):
        world.reset(trial, missions=ALL)
        full = _Search(world.env.unwrapped).fewest(every_action, 250)
        assert full is not None and world.optimum_primitive() == full


def test_a_world_made_from_an_id_steps_without_images_and_moves_alike(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A world that made its env from an id never renders the env's image observation; a
    world given an env steps it through its wrappers (each of them sees every primitive
    step, and the env renders its images); both perceive the same states along a plan."""
    import gymnasium as gym
    from minigrid.minigrid_env import MiniGridEnv

    class Counted(gym.Wrapper[Any, Any, Any, Any]):
        steps = 0

        def step(self, action: Any) -> Any:
            Counted.steps += 1
            return self.env.step(action)

    made = _seeded("doorkey-5x5", seed=5)
    given = MiniGridWorld(Counted(gym.make(DOORKEY)))
    given.seed(np.random.SeedSequence(5))
    renders = [0]
    render = MiniGridEnv.gen_obs

    def counted(env: Any) -> Any:
        renders[0] += 1
        return render(env)

    monkeypatch.setattr(MiniGridEnv, "gen_obs", counted)
    plan = [int(p) for p in np.random.default_rng(2).integers(len(made.policy_names), size=120)]
    seen_made = _rollout(made, plan, 1)
    assert renders == [0]
    seen_given = _rollout(given, plan, 1)
    assert len(seen_made) == len(seen_given)
    assert all(np.array_equal(a, b) for a, b in zip(seen_made, seen_given, strict=True))
    assert Counted.steps > 0
    assert renders == [Counted.steps + len(seen_given) - len(plan)]  # each step and reset


@pytest.mark.parametrize("name", ["doorkey-5x5-primitive", "unlock"])
def test_no_step_moves_a_wall_so_the_oracle_may_skip_their_cells(name: str) -> None:
    """The oracle's snapshots look only at the cells without a wall at the reset
    (``_Search.open_cells``): along random primitive and macro steps, through resets, the
    walls stay where they were."""
    world = _seeded(name, seed=6)
    rng = np.random.default_rng(1)

    def walls() -> set[int]:
        env: Any = world.env.unwrapped
        return {i for i, o in enumerate(env.grid.grid) if o is not None and o.type == "wall"}

    for trial in range(1, 16):
        world.reset(trial, missions=ALL)
        at_reset = walls()
        for _ in range(40):
            outcome = world.step(int(rng.integers(len(world.policy_names))))
            assert walls() == at_reset
            if outcome.terminal or outcome.truncated:
                break


def _layout_key(world: MiniGridWorld) -> str:
    env: Any = world.env.unwrapped
    return str(env.hash(size=32))


def test_the_oracle_copies_the_env_only_for_an_answer_it_does_not_know(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A reset copies nothing; the first question about a layout copies the env once, a
    layout seen again is answered from memory (before or after a step), and a question the
    world cannot answer once the reset state is gone is a one-line error."""
    import sim.minigrid_world as module

    copies = []
    search = module._Search

    def counted(env: object) -> module._Search:
        copies.append(env)
        return search(env)

    monkeypatch.setattr(module, "_Search", counted)
    world = _seeded("doorkey-5x5", seed=3)
    world.reset(1, missions=ALL)
    assert copies == []
    first = world.optimum()
    assert len(copies) == 1 and world.optimum_primitive() is not None and len(copies) == 1
    layouts = {_layout_key(world): first}
    world.step(0)
    assert world.optimum() == first and len(copies) == 1
    for trial in range(2, 40):
        world.reset(trial, missions=ALL)
        key = _layout_key(world)
        before = len(copies)
        answer = world.optimum()
        assert len(copies) == before + (key not in layouts)
        assert layouts.setdefault(key, answer) == answer
    assert len(layouts) < 38  # some layout came back, and was answered without a copy
    # the policy optimum of every layout so far is known, the primitive one of trial 1's only
    trial = 40
    while True:  # a layout not seen yet: after a step, neither answer can be given
        world.reset(trial, missions=ALL)
        if _layout_key(world) not in layouts:
            break
        trial += 1
    world.step(0)
    with pytest.raises(ConfigError, match="before the episode's first step"):
        world.optimum()


def test_tasks_with_the_same_objects_perceive_and_act_alike() -> None:
    """Unlock perceiving key, door and goal has DoorKey's values and policies; the goal it
    lacks reads 0, its macro does nothing, and its own sub-goals stay Unlock's."""
    unlock = make_minigrid_world("MiniGrid-Unlock-v0", trials=1, objects="key,door,goal")
    doorkey = make_minigrid_world(DOORKEY, trials=1)
    assert unlock.perception_names == doorkey.perception_names
    assert unlock.policy_names == doorkey.policy_names
    unlock.seed(np.random.SeedSequence(3))
    start = unlock.reset(1, missions=ALL).perception
    goal = [unlock.perception_names.index(n) for n in ("goal_dx", "goal_dy")]
    assert start[goal].tolist() == [0.0, 0.0]
    assert not unlock.facts(start[None])["at_goal"][0]
    after = unlock.step(unlock.policy_names.index("go_to_goal"))
    assert unlock.last_primitive_steps == 0 and np.array_equal(after.perception, start)
    assert [(k.name, k.terminal) for k in unlock.known_subgoals()] == [
        ("carrying_key", False), ("door_open", True),
    ]  # fmt: skip
    with pytest.raises(ConfigError, match="objects are a choice"):
        make_minigrid_world(DOORKEY, trials=1, objects="key,lava")


def test_one_extent_makes_a_cells_step_read_alike_in_tasks_of_two_sizes() -> None:
    """By its own grid, the door one cell from the agent reads another offset in Unlock
    (11 x 6) than in DoorKey-5x5; measured against one extent, it reads the same, and the
    facts read from the states (facing the door) stay true in both."""

    def facing_door(world: MiniGridWorld) -> np.ndarray:
        world.seed(np.random.SeedSequence(1))
        world.reset(1, missions=ALL)
        world.step(world.policy_names.index("go_to_key"))
        world.step(world.policy_names.index("pick_up"))
        state = world.step(world.policy_names.index("go_to_door")).perception
        assert world.facts(state[None])["facing_door"][0]
        return state

    def door_offset(world: MiniGridWorld, state: np.ndarray) -> float:
        names = world.perception_names
        dx, dy = (float(state[names.index(n)]) - 0.5 for n in ("door_dx", "door_dy"))
        return max(abs(dx), abs(dy))  # the door lies one cell along one axis

    own = {
        spec: make_minigrid_world(spec, trials=1, objects="key,door,goal")
        for spec in ("MiniGrid-Unlock-v0", DOORKEY)
    }
    shared = {
        spec: make_minigrid_world(spec, trials=1, objects="key,door,goal", extent="11x6")
        for spec in own
    }
    by_own = {spec: door_offset(w, facing_door(w)) for spec, w in own.items()}
    by_shared = {spec: door_offset(w, facing_door(w)) for spec, w in shared.items()}
    assert by_own[DOORKEY] == pytest.approx(1 / 8)
    assert by_own["MiniGrid-Unlock-v0"] in (pytest.approx(1 / 20), pytest.approx(1 / 10))
    assert by_shared[DOORKEY] == pytest.approx(by_shared["MiniGrid-Unlock-v0"])
    assert shared[DOORKEY].size == (5, 5) and shared[DOORKEY].extent == (11, 6)
    with pytest.raises(ConfigError, match="does not hold the env's grid"):
        make_minigrid_world("MiniGrid-Unlock-v0", trials=1, extent="5x5")
    with pytest.raises(ConfigError, match="WIDTHxHEIGHT"):
        make_minigrid_world(DOORKEY, trials=1, extent="big")


def test_a_memory_passes_to_a_task_that_perceives_alike(tmp_path: Path) -> None:
    """A memory learned in Unlock starts DoorKey when both perceive the same objects; from
    a world that perceives otherwise it is refused in one line."""
    source = tmp_path / "unlock"
    world = make_minigrid_world("MiniGrid-Unlock-v0", trials=15, objects="key,door,goal")
    run_one(preset("top-down"), 0, trials=15, world=world, folder=source, checkpoint_every=15)
    carried = run_one(
        preset("top-down"), 0, trials=5, world=WORLDS["doorkey-5x5"](), from_memory=source
    )
    assert len(carried.trials) == 5 and carried.memory.validate().conforms
    learned = run_one(preset("top-down"), 0, trials=15, world=WORLDS["unlock"]())
    assert len(learned.bank or []) > 0
    with pytest.raises(InputError, match=r"perceives agent_x.*this one perceives"):
        run_one(preset("top-down"), 0, trials=5, world=WORLDS["unlock"](), from_memory=source)
