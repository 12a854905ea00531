"""The benchmark: step budgets, the peers' env, goal scoring, and short runs end to end."""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from emdb_kg.cli import main
from emdb_kg.config import preset
from emdb_kg.errors import ConfigError, InputError
from emdb_kg.memory import LongTermMemory
from emdb_kg.runs.benchmark import BenchmarkConfig, run_benchmark, steps_to_success
from emdb_kg.runs.experiments import run_one
from emdb_kg.runs.metering import Episode, Meter, MeteredWorld
from emdb_kg.runs.subgoals import DiscoveredGoal, KnownSubgoal, score_goals, stages
from sim.taxi_world import TaxiWorld

pytest.importorskip("minigrid")

DOORKEY = "minigrid:MiniGrid-DoorKey-5x5-v0"


class _Stub:
    """Just enough of a world for a meter: the primitive steps of its last step."""

    last_primitive_steps = 0


def test_the_meter_charges_every_decision_at_least_one_step() -> None:
    """Primitive and policy steps are counted apart; the budget is charged at least one per
    policy step; an episode cut short by the budget is left out."""
    meter, world = Meter(budget=10), _Stub()
    meter.start(world)
    for steps in (3, 0, 4):
        world.last_primitive_steps = steps
        meter.count(world)
    assert (meter.primitive, meter.policy, meter.charged) == (7, 3, 8)
    meter.finish(True)
    meter.start(world)
    world.last_primitive_steps = 5
    meter.count(world)
    assert meter.spent
    meter.close()
    assert [(e.primitive_steps, e.policy_steps, e.success, e.spent) for e in meter.episodes] == [
        (7, 3, True, 8)
    ]


def test_emdb_stops_when_its_budget_is_spent() -> None:
    """run_one in a metered world stops after the trial that spends the budget; the trial
    cut short is the only one left out of the episodes."""
    meter = Meter(budget=400)
    result = run_one(
        preset("top-down"),
        0,
        trials=1000,
        world=MeteredWorld(TaxiWorld(), meter),
        stop=lambda _record: meter.spent,
    )
    meter.close()
    assert meter.spent and meter.charged < 400 + 20  # one macro of Taxi past the budget at most
    assert len(result.trials) < 1000 and len(meter.episodes) in (
        len(result.trials),
        len(result.trials) - 1,
    )
    assert result.bank is not None and len(result.bank) > 0
    assert result.memory.validate().conforms


def test_steps_to_success_reads_the_rolling_rate() -> None:
    """The budget spent when the rolling success rate first reaches 95 %, or None."""
    episodes = [Episode(success=i >= 3, spent=10 * i) for i in range(1, 11)]
    assert steps_to_success(episodes, window=4) == 60
    assert steps_to_success(episodes[:5], window=4) is None
    assert steps_to_success(episodes[:2], window=4) is None


def test_goals_are_matched_to_the_stage_their_samples_share() -> None:
    """A goal matches the sub-goal at whose stage 90 % of its samples are; precision and
    recall count goals and the sub-goals before the terminal one."""
    known = [
        KnownSubgoal("a", "A", lambda x: x[:, 0] > 0.5),
        KnownSubgoal("b", "B", lambda x: x[:, 1] > 0.5),
        KnownSubgoal("done", "Done", lambda x: x[:, 2] > 0.5, terminal=True),
    ]
    assert stages(known, np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 1]])).tolist() == [
        0, 1, 2, 3,
    ]  # fmt: skip
    goals = [
        DiscoveredGoal("G1", "", "mission", np.array([[1, 1, 1.0]])),
        DiscoveredGoal("G2", "", "environment-effect", np.array([[1, 0, 0.0]] * 9 + [[0, 0, 0]])),
        DiscoveredGoal("G3", "", "top-down", np.array([[1, 0, 0.0]] * 8 + [[0, 0, 0]] * 2)),
        DiscoveredGoal("G4", "", "top-down", np.array([[0, 1, 0.0], [1, 1, 0]])),
    ]
    score = score_goals(goals, known)
    assert score.matches == {"G2": "a", "G3": None, "G4": "b"}
    assert score.found == {"a": ["G2"], "b": ["G4"], "done": []}
    assert score.precision == pytest.approx(2 / 3) and score.recall == 1.0


def test_a_tiny_benchmark_of_emdb(tmp_path: Path, checkout_worlds: dict[str, str]) -> None:
    """A few hundred steps of both e-MDB presets in DoorKey write the curves, the table,
    the episodes, the memories (which pass SHACL) and the goal trees."""
    config = BenchmarkConfig(world=DOORKEY, runs=1, steps=300, methods=("combined", "top-down"))
    table = run_benchmark(config, tmp_path, show_progress=False)
    assert (tmp_path / "curves.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "table.json").read_text()) == table
    assert "| combined |" in (tmp_path / "table.md").read_text()
    for method in ("combined", "top-down"):
        row = table["methods"][method]
        run = row["runs"][0]
        assert run["episodes"] > 5 and 0.0 <= run["last_success_rate"] <= 1.0
        goals = run["goals"]
        assert [k["name"] for k in goals["known"]] == ["carrying_key", "door_open", "at_goal"]
        for key in ("precision", "recall"):
            assert goals[key] is None or 0.0 <= goals[key] <= 1.0
        folder = tmp_path / "emdb" / method / "seed-0"
        assert LongTermMemory.load(folder / "ltm.ttl").validate().conforms
        assert "vis-network" in (folder / "goal-tree.html").read_text()
        with (tmp_path / "episodes" / f"{method}-seed0.csv").open() as handle:
            rows = list(csv.DictReader(handle))
        assert len(rows) == run["episodes"]
        assert all(int(r["spent"]) <= 300 for r in rows)
    assert table["cpu"]


def test_the_peers_run_on_the_same_terms(tmp_path: Path, checkout_worlds: dict[str, str]) -> None:
    """PPO and DQN train on the world's perception and policies for the same budget, and
    meet the same series of layouts as e-MDB with the same seed."""
    pytest.importorskip("stable_baselines3")
    from gymnasium.utils.env_checker import check_env

    from emdb_kg.runs.peers import WorldEnv
    from sim.minigrid_world import MiniGridWorld

    env = WorldEnv(MiniGridWorld("MiniGrid-DoorKey-5x5-v0"), seed=0)
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (12,) and int(env.action_space.n) == 6

    config = BenchmarkConfig(world=DOORKEY, runs=1, steps=400, methods=("top-down", "ppo", "dqn"))
    table = run_benchmark(config, tmp_path, show_progress=False)
    optima = {}
    for method in ("top-down", "ppo", "dqn"):
        run = table["methods"][method]["runs"][0]
        assert run["episodes"] > 5
        assert (run["goals"] is None) == (method != "top-down")
        with (tmp_path / "episodes" / f"{method}-seed0.csv").open() as handle:
            optima[method] = [r["optimum_primitive"] for r in csv.DictReader(handle)]
    n = min(len(v) for v in optima.values())
    assert optima["ppo"][:n] == optima["top-down"][:n] == optima["dqn"][:n]


def test_the_benchmark_command(
    tmp_path: Path, checkout_worlds: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    """emdb-kg benchmark runs a world by name and prints the table; bad methods are refused."""
    out = tmp_path / "bench"
    argv = ["benchmark", "--world", "taxi", "--runs", "1", "--steps", "150"]
    assert main([*argv, "--methods", "top-down", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| top-down |" in printed and (out / "curves.png").is_file()
    assert main([*argv, "--methods", "top-down,sarsa", "--out", str(out)]) == 2
    assert "sarsa" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="at least one run"):
        BenchmarkConfig(world="taxi", runs=0)


def _without_wall_time(table: dict[str, Any]) -> dict[str, Any]:
    """``table`` without its wall times, the only figures that differ between two runs."""
    for row in table["methods"].values():
        row.pop("seconds")
        for run in row["runs"]:
            run.pop("seconds")
    return table


def test_a_pool_of_workers_gives_the_same_table(
    tmp_path: Path, checkout_worlds: dict[str, str]
) -> None:
    """Runs in a process pool give the same episodes and the same table as run here."""
    config = BenchmarkConfig(world="taxi", runs=2, steps=120, methods=("top-down",))
    here = run_benchmark(config, tmp_path / "here", show_progress=False)
    pooled = run_benchmark(config, tmp_path / "pool", show_progress=False, workers=2)
    assert _without_wall_time(pooled) == _without_wall_time(here)
    for seed in (0, 1):
        name = f"episodes/top-down-seed{seed}.csv"
        assert (tmp_path / "pool" / name).read_text() == (tmp_path / "here" / name).read_text()


@pytest.mark.slow  # 17 s on 2 idle cores, 13 s of it a local Ray's start and workers' imports
def test_ray_gives_the_process_pools_table(
    tmp_path: Path, checkout_worlds: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    """emdb-kg benchmark --backend ray runs every run as a Ray task on a local Ray and writes
    the table.json and the episodes of the process pool (all but the wall times)."""
    pytest.importorskip("ray")
    argv = ["benchmark", "--world", "taxi", "--runs", "2", "--steps", "200", "--workers", "2"]
    argv += ["--methods", "top-down,random"]
    for backend in ("process", "ray"):
        assert main([*argv, "--backend", backend, "--out", str(tmp_path / backend)]) == 0
    capsys.readouterr()
    pooled, rayed = (
        _without_wall_time(json.loads((tmp_path / b / "table.json").read_text()))
        for b in ("process", "ray")
    )
    assert rayed == pooled and set(rayed["methods"]) == {"top-down", "random"}
    assert [r["seed"] for r in rayed["methods"]["random"]["runs"]] == [0, 1]
    for name in ("top-down-seed0", "top-down-seed1", "random-seed0", "random-seed1"):
        episodes = f"episodes/{name}.csv"
        assert (tmp_path / "ray" / episodes).read_text() == (
            tmp_path / "process" / episodes
        ).read_text()


@pytest.mark.slow  # a local Ray's start: 35 s on 2 busy cores; under a second on a started Ray
def test_ray_gives_a_tasks_error_in_one_line(
    tmp_path: Path, checkout_worlds: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    """A run that fails in a Ray task (a world that is not registered) is one line and
    exit 2, as in the process pool: the task's own error, naming the run it came from
    (either of the two, whichever Ray reports first), not Ray's traceback of it."""
    pytest.importorskip("ray")
    argv = ["benchmark", "--world", "no-such-world", "--runs", "2", "--steps", "50"]
    argv += ["--methods", "random", "--workers", "2", "--out", str(tmp_path)]
    assert main([*argv, "--backend", "ray"]) == 2
    err = capsys.readouterr().err
    known = ", ".join(sorted(checkout_worlds))
    assert err.splitlines()[-1] in {
        f"emdb-kg: error: unknown world 'no-such-world'; registered worlds: {known}"
        f" (in the run of random, seed {seed})"
        for seed in (0, 1)
    }
    assert "Traceback" not in err and "ray::" not in err


def test_the_backend_is_checked_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An --address without --backend ray, and an unknown backend, are refused in one line
    before the output folder is made."""
    argv = ["benchmark", "--world", "taxi", "--methods", "random", "--out", str(tmp_path / "b")]
    assert main([*argv, "--address", "127.0.0.1:6379"]) == 2
    assert capsys.readouterr().err == (
        "emdb-kg: error: --address 127.0.0.1:6379 is a Ray cluster's: add --backend ray\n"
    )
    with pytest.raises(ConfigError, match="unknown backend 'slurm'; choose process or ray"):
        run_benchmark(BenchmarkConfig(world="taxi"), tmp_path / "b", backend="slurm")
    assert not (tmp_path / "b").exists()


def test_a_benchmark_starts_from_an_earlier_ones_memories(
    tmp_path: Path, checkout_worlds: dict[str, str]
) -> None:
    """Unlock's e-MDB runs leave their memories; DoorKey's runs start from them (the same
    method and seed) and report their first episodes."""
    objects = {"objects": "key,door,goal"}
    source = BenchmarkConfig(
        world="minigrid:MiniGrid-Unlock-v0", runs=1, steps=200, methods=("top-down",),
        world_options=objects,
    )  # fmt: skip
    run_benchmark(source, tmp_path / "unlock", show_progress=False)
    config = BenchmarkConfig(
        world=DOORKEY, runs=1, steps=150, methods=("top-down",), world_options=objects,
        from_memory=str(tmp_path / "unlock"),
    )  # fmt: skip
    table = run_benchmark(config, tmp_path / "doorkey", show_progress=False)
    assert table["from_memory"] == str(tmp_path / "unlock")
    assert table["methods"]["top-down"]["first_success_rate"]["mean"] is not None
    assert "started from its memory" in (tmp_path / "doorkey" / "table.md").read_text()
    memory = LongTermMemory.load(tmp_path / "doorkey" / "emdb" / "top-down" / "seed-0" / "ltm.ttl")
    models = memory.query("SELECT ?m WHERE { ?m a emdb:WorldModel }")
    assert len(models) == 2 and memory.validate().conforms
    later = dataclasses.replace(config, runs=2)  # seed 1 has no memory there: nothing runs
    with pytest.raises(InputError, match="no memory of top-down/seed-1"):
        run_benchmark(later, tmp_path / "refused", show_progress=False)
    assert not (tmp_path / "refused" / "episodes").exists()


def test_the_random_floor_is_seeded_and_metered_alike(
    tmp_path: Path, checkout_worlds: dict[str, str]
) -> None:
    """Random policies spend the same budget, meet the same tasks as e-MDB with the same
    seed, and give the same episodes again for the same seed."""
    config = BenchmarkConfig(world=DOORKEY, runs=1, steps=300, methods=("random", "top-down"))
    tables = [run_benchmark(config, tmp_path / str(i), show_progress=False) for i in (0, 1)]
    first = (tmp_path / "0" / "episodes" / "random-seed0.csv").read_text()
    assert first == (tmp_path / "1" / "episodes" / "random-seed0.csv").read_text()
    rows = {
        method: list(csv.DictReader((tmp_path / "0" / "episodes" / f"{method}-seed0.csv").open()))
        for method in ("random", "top-down")
    }
    n = min(len(r) for r in rows.values())
    assert n > 5
    assert [r["optimum_primitive"] for r in rows["random"][:n]] == [
        r["optimum_primitive"] for r in rows["top-down"][:n]
    ]
    assert all(int(r["spent"]) <= 300 for r in rows["random"])
    assert tables[0]["methods"]["random"]["runs"][0]["goals"] is None


def test_the_curves_are_drawn_again_from_the_episodes(
    tmp_path: Path, checkout_worlds: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    """--redraw reads every run's episodes back exactly and draws the curves without a run;
    a folder without a benchmark is a one-line error."""
    config = BenchmarkConfig(world="taxi", runs=1, steps=150, methods=("top-down", "random"))
    run_benchmark(config, tmp_path, show_progress=False)
    from emdb_kg.runs.benchmark import _write_episodes, read_episodes

    for method in ("top-down", "random"):
        path = tmp_path / "episodes" / f"{method}-seed0.csv"
        again = tmp_path / "again.csv"
        _write_episodes(read_episodes(path, method, 0), again)
        assert again.read_text() == path.read_text()
    (tmp_path / "curves.png").unlink()
    assert main(["benchmark", "--redraw", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "curves.png").stat().st_size > 10_000
    assert main(["benchmark", "--redraw", "--out", str(tmp_path / "none")]) == 2
    assert "cannot redraw" in capsys.readouterr().err


def _bench_module(name: str) -> Any:
    """``bench/<name>.py``, imported from its path (bench is no package)."""
    path = Path(__file__).parent.parent / "bench" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _merge_module() -> Any:
    """``bench/merge_benchmark.py``."""
    return _bench_module("merge_benchmark")


def test_the_mission_report_lists_what_the_goal_tree_links_under_the_mission(
    tmp_path: Path,
) -> None:
    """bench/mission_links.py on the recorded lifelong memory (tests/data/series): the
    mission's direct sub-goals are exactly the mission's children in the goal tree, each
    effect goal has the iteration it was learned at, and it is called linked exactly when
    a chain of links leads from it to the mission; the report has one row per run."""
    module = _bench_module("mission_links")
    recorded = Path(__file__).parent / "data" / "series" / "lifelong-0"
    memory = LongTermMemory.load(recorded / "ltm.nt")
    under, effects = module._run(memory)
    tree = list(memory.query("goal_tree").values())
    missions = {
        str(g["label"])
        for g in memory.query("goals").values()
        if str(g["origin"]).endswith("Mission")
    }
    assert under == sorted(str(t["childLabel"]) for t in tree if str(t["parentLabel"]) in missions)
    assert under, "the recorded run links goals under its mission"
    learned = {
        str(row["node"]): int(row["iteration"]) for row in memory.query("learned_classes").values()
    }
    parents: dict[str, set[str]] = {}
    for t in tree:
        parents.setdefault(str(t["childLabel"]), set()).add(str(t["parentLabel"]))

    def up(label: str) -> set[str]:
        found: set[str] = set()
        frontier = {label}
        while frontier:
            frontier = {p for f in frontier for p in parents.get(f, set())} - found
            found |= frontier
        return found

    assert {linked for _, _, linked in effects} == {True, False}
    for name, at, linked in effects:
        assert linked == bool(up(name) & missions)
        assert at == "-" or int(at) in learned.values()
    folder = tmp_path / "emdb" / "lifelong" / "seed-0"
    folder.mkdir(parents=True)
    memory.save(folder / "ltm.ttl")
    shutil.copy(recorded / "trials.csv", folder / "trials.csv")
    rows = [r for r in module.report(tmp_path, "lifelong").splitlines() if r.startswith("| 0 ")]
    assert len(rows) == 1 and ", ".join(under) in rows[0]


def test_a_merge_into_a_folder_copies_the_runs_and_into_a_table_the_entry_alone(
    tmp_path: Path, checkout_worlds: dict[str, str]
) -> None:
    """The merged method's episodes and table entry land in a whole benchmark folder, whose
    curves are drawn again; a folder that keeps only its table (as docs/results does) gets
    the entry, keeps its curves, and its note says the curves are the earlier runs'."""
    merge = _merge_module().merge
    dest_config = BenchmarkConfig(world=DOORKEY, runs=1, steps=200, methods=("combined",))
    source_config = BenchmarkConfig(world=DOORKEY, runs=1, steps=200, methods=("top-down",))
    run_benchmark(dest_config, tmp_path / "dest", show_progress=False)
    source = run_benchmark(source_config, tmp_path / "source", show_progress=False)
    docs = tmp_path / "docs"
    docs.mkdir()
    for name in ("table.json", "table.md", "curves.png"):
        shutil.copyfile(tmp_path / "dest" / name, docs / name)
    curves = (docs / "curves.png").read_bytes()

    merge(tmp_path / "source", tmp_path / "dest", "top-down", "from the test")
    merged = json.loads((tmp_path / "dest" / "table.json").read_text())
    assert merged["methods"]["top-down"] == source["methods"]["top-down"]
    assert (tmp_path / "dest" / "episodes" / "top-down-seed0.csv").is_file()
    assert "- top-down: from the test\n" in (tmp_path / "dest" / "table.md").read_text()

    merge(tmp_path / "source", docs, "top-down", "from the test")
    table = json.loads((docs / "table.json").read_text())
    assert set(table["methods"]) == {"combined", "top-down"}
    assert table["methods"]["top-down"] == source["methods"]["top-down"]
    assert not (docs / "episodes").exists() and (docs / "curves.png").read_bytes() == curves
    assert "still draws the earlier runs" in (docs / "table.md").read_text()
