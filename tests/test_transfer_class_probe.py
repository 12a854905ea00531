"""The transfer class probe (``bench/transfer_class_probe.py``) starts DoorKey from a
run's memory, reads every goal's class in the state its path reaches, and leaves the
memory's folder as it was."""

from __future__ import annotations

from pathlib import Path

from emdb_kg.config import preset
from emdb_kg.runs.experiments import run_one
from emdb_kg.runs.worlds import make_world
from tests.helpers import bench_module, file_digests

transfer_class_probe = bench_module("transfer_class_probe")


def test_the_probe_reads_every_goal_with_samples_and_writes_nothing(tmp_path: Path) -> None:
    """A short lifelong run in Unlock with DoorKey's objects, then the probe: a heading
    line, the state's dimensions, and one line per goal of the memory that has samples,
    each with its reading and the rule behind it; the carried run's files keep their
    bytes."""
    world = make_world(
        "minigrid:MiniGrid-Unlock-v0", trials=40, options={"objects": "key,door,goal"}
    )
    result = run_one(
        preset("lifelong"), 0, trials=40, world=world, folder=tmp_path, checkpoint_every=40
    )
    before = file_digests(tmp_path)
    lines = transfer_class_probe.probe(
        tmp_path, 0, 2, ["go_to_key", "pick_up"], ["carrying_key", "door_locked"]
    )
    assert lines[0].startswith("after 2 DoorKey episodes (success ")
    assert lines[1] == "  carrying_key 1.00, door_locked 1.00"  # the key is carried
    goals = lines[2:]
    assert goals and all(" reads " in line for line in goals)
    assert all(rule in line for line in goals for rule in ("points", "antipoints"))
    assert len(goals) <= len(result.memory.query("goals"))
    assert file_digests(tmp_path) == before
