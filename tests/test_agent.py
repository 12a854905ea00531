"""The cognitive loop: determinism, provenance, SHACL, and the paper's three methods."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rdflib.compare import isomorphic

from emdb_kg.cli import main
from emdb_kg.config import METHODS, preset
from emdb_kg.memory.vocab import EMDB
from emdb_kg.runs.experiments import read_trials, run_one, write_run


@pytest.fixture(scope="module")
def short_runs() -> dict[str, object]:
    """One short run (60 trials) of every method, seed 1."""
    return {name: run_one(preset(name), 1, trials=60) for name in METHODS}


def test_same_seed_same_run() -> None:
    """The same seed gives an identical trial series and an isomorphic memory."""
    a = run_one(preset("combined"), 3, trials=30)
    b = run_one(preset("combined"), 3, trials=30)
    assert a.trials == b.trials
    assert isomorphic(a.memory.graph, b.memory.graph)


def test_other_seed_other_run() -> None:
    """Another seed gives another trial series (the seed reaches the world and the agent)."""
    a = run_one(preset("combined"), 3, trials=30)
    c = run_one(preset("combined"), 4, trials=30)
    assert [r.optimal_steps for r in a.trials] != [r.optimal_steps for r in c.trials]


def test_trial_records_are_well_formed(short_runs: dict[str, object]) -> None:
    """Every trial lasts 1-20 iterations and only a classify-phase trial can succeed."""
    for result in short_runs.values():
        for record in result.trials:  # type: ignore[attr-defined]
            assert 1 <= record.iterations <= 20
            if record.success:
                assert record.phase == 4
            if record.iterations < 20:
                assert record.success
            assert (record.optimal_steps is not None) == (
                record.phase == 4
            ) or record.optimal_steps is None


def test_memory_after_any_run_conforms(short_runs: dict[str, object]) -> None:
    """The memory of every method's run passes the SHACL shapes."""
    for result in short_runs.values():
        report = result.memory.validate()  # type: ignore[attr-defined]
        assert report.conforms, report.text


def test_top_down_run_has_no_bottom_up_link(short_runs: dict[str, object]) -> None:
    """Without prospection no link has origin BottomUp and no containment is stored."""
    graph = short_runs["top-down"].memory.graph  # type: ignore[attr-defined]
    assert (None, EMDB.origin, EMDB.BottomUp) not in graph
    assert (None, None, EMDB.Containment) not in graph


def test_baseline_has_only_its_mission_goal(short_runs: dict[str, object]) -> None:
    """The baseline has no discovery: its only goals are mission goals."""
    ltm = short_runs["baseline"].memory  # type: ignore[attr-defined]
    origins = {row["origin"] for row in ltm.query("goals").values()}
    assert origins <= {str(EMDB.Mission)}


def test_every_structural_node_has_provenance(short_runs: dict[str, object]) -> None:
    """Every goal, P-Node and C-Node records its origin, trial and iteration."""
    graph = short_runs["combined"].memory.graph  # type: ignore[attr-defined]
    for cls in (EMDB.Goal, EMDB.PNode, EMDB.CNode):
        for node in graph.subjects(None, cls):
            assert graph.value(node, EMDB.origin) is not None
            assert graph.value(node, EMDB.createdAtTrial) is not None
            assert graph.value(node, EMDB.createdAtIteration) is not None


def test_run_command_writes_memory_and_series(tmp_path: Path) -> None:
    """`emdb-kg run` writes ltm.ttl and trials.csv per run, which validate and read back."""
    assert (
        main(
            [
                "run",
                "--method",
                "baseline",
                "--runs",
                "2",
                "--trials",
                "12",
                "--seed",
                "5",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    for k in (0, 1):
        folder = tmp_path / "baseline" / f"seed-{5 + k}"
        header = (folder / "trials.csv").read_text().splitlines()[0]
        assert header == "trial,phase,iterations,success,optimal_steps"
        assert len(read_trials(folder / "trials.csv")) == 12
        assert main(["validate", str(folder / "ltm.ttl")]) == 0


def test_written_series_round_trips(tmp_path: Path) -> None:
    """trials.csv holds exactly the run's trial records."""
    result = run_one(preset("top-down"), 2, trials=15)
    folder = write_run(result, tmp_path / "run")
    assert read_trials(folder / "trials.csv") == result.trials


@pytest.mark.slow
def test_seed0_combined_links_scale_goal_under_classify_and_beats_top_down() -> None:
    """Seed 0, 750 trials: a bottom-up link puts the scale-activation goal under the
    classify mission, combined needs clearly fewer iterations than top-down, and neither
    memory holds a goal of the fruit's size."""
    combined = run_one(preset("combined"), 0, trials=750)
    top_down = run_one(preset("top-down"), 0, trials=750)
    ltm = combined.memory
    rows = ltm.query(
        """
        PREFIX emdb: <https://w3id.org/emdb-kg/ontology#>
        SELECT ?scale ?mission WHERE {
            ?scale emdb:origin emdb:EnvironmentEffect ; emdb:effectDimension 6 .
            ?mission emdb:origin emdb:Mission ; emdb:drivenBy ?drive .
            FILTER(STRENDS(STR(?drive), "/drive/classify"))
            ?scale emdb:subGoalOf+ ?mission .
        }"""
    )
    assert len(rows) == 1
    scale, mission = rows.rows[0]
    # the path needs a bottom-up link: without them the scale goal is not below the mission
    graph = ltm.graph
    top_down_edges = {
        (graph.value(link, EMDB.linkFrom), graph.value(link, EMDB.linkTo))
        for link in graph.subjects(EMDB.origin, EMDB.TopDown)
        if (link, None, EMDB.SubGoalLink) in graph
    }
    frontier, seen = [scale], {scale}
    while frontier:
        node = frontier.pop()
        for child, parent in top_down_edges:
            if child == node and parent not in seen:
                seen.add(parent)
                frontier.append(parent)
    assert mission not in seen
    last = lambda r: np.mean([t.iterations for t in r.trials[-100:]])  # noqa: E731
    assert last(combined) < 0.75 * last(top_down)
    for run in (combined, top_down):  # an exact jump of one: no vanishing fruit's size
        labels = [str(row["label"]) for row in run.memory.query("goals").values()]
        assert labels and not any("fruit_size" in label for label in labels)


def test_the_goal_walk_is_repeated_only_for_the_same_inputs() -> None:
    """At every iteration of a combined run, the goal activations equal a fresh walk over
    every goal (the remembered walk is reused only while its inputs are unchanged), and a
    caller writing into the array it got changes nothing the agent remembers."""
    from tests.helpers import fruit_shop_agent

    agent = fruit_shop_agent(preset("combined"), seed=1, trials=60)
    walk = agent.goal_activations
    reused = 0

    def checked() -> np.ndarray:
        nonlocal reused
        before = agent._goals_walked
        acts = walk()
        reused += int(agent._goals_walked is before)
        remembered = (agent._goals_view, agent._goals_key, agent._goals_walked)
        agent._goals_view = None  # forget the walk: the next call walks every goal
        fresh = walk()
        agent._goals_view, agent._goals_key, agent._goals_walked = remembered
        assert np.array_equal(acts, fresh)
        acts[:] = -1.0  # the caller's copy
        return fresh

    agent.goal_activations = checked  # type: ignore[method-assign]
    while agent.trial < 60:
        agent.run_trial()
    assert reused > 0 and len(agent.view.goals) > 3
