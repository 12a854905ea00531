"""The transfer choice pull (``bench/transfer_choice_pull.py``) starts DoorKey from a run's
memory and says, for each choice of a policy, which goal's C-Node carried it and where
that goal's activation came from."""

from __future__ import annotations

import re
from pathlib import Path

from emdb_kg.config import preset
from emdb_kg.runs.experiments import run_one
from emdb_kg.runs.worlds import make_world
from tests.helpers import bench_module, file_digests

transfer_choice_pull = bench_module("transfer_choice_pull")


def test_every_choice_of_the_policy_is_counted_once_by_goal_and_by_source(
    tmp_path: Path,
) -> None:
    """A short lifelong run in Unlock with DoorKey's objects, then the pull over pick_up:
    the heading's count of pick_up choices is the sum of the counts by goal, and the counts
    by goal and source, and by whole chain, sum to those with a C-Node; the carried run's
    files keep their bytes."""
    world = make_world(
        "minigrid:MiniGrid-Unlock-v0", trials=40, options={"objects": "key,door,goal"}
    )
    run_one(preset("lifelong"), 0, trials=40, world=world, folder=tmp_path, checkpoint_every=40)
    before = file_digests(tmp_path)
    lines = transfer_choice_pull.pull(tmp_path, 0, 5, "pick_up", chain=True)
    heading = re.fullmatch(
        r"5 DoorKey episodes \(success [01]\.\d\d\): (\d+) of (\d+) choices are pick_up", lines[0]
    )
    assert heading is not None
    chosen, total = int(heading[1]), int(heading[2])
    assert 0 < chosen <= total
    by_goal = [line for line in lines[1:] if line.startswith("  by ")]
    chains = [line for line in lines[1:] if line.startswith("  chain: ")]
    by_source = [line for line in lines[1:] if " <- " in line and line not in chains]
    assert len(by_goal) + len(by_source) + len(chains) == len(lines) - 1

    def count(line: str) -> int:
        return int(line.rsplit(": ", 1)[1])

    assert sum(map(count, by_goal)) == chosen
    with_cnode = sum(count(line) for line in by_goal if transfer_choice_pull.NONE not in line)
    assert sum(map(count, by_source)) == with_cnode
    assert sum(map(count, chains)) == with_cnode  # every chain ends at what feeds its root
    ends = ("its drive", "its floor", "nothing")
    assert all(line.rsplit(": ", 1)[0].endswith(ends) for line in chains)
    assert file_digests(tmp_path) == before


def test_without_a_memory_the_pull_starts_from_an_empty_one() -> None:
    """No source: the run starts empty, as the transfer's baseline runs do, and its choices
    are counted the same way (its first choices are the softmax's: no C-Node yet)."""
    lines = transfer_choice_pull.pull(None, 0, 5, "pick_up")
    heading = re.fullmatch(
        r"5 DoorKey episodes \(success [01]\.\d\d\): (\d+) of (\d+) choices are pick_up", lines[0]
    )
    assert heading is not None and 0 < int(heading[1]) <= int(heading[2])
    by_goal = sum(int(line.rsplit(": ", 1)[1]) for line in lines[1:] if line.startswith("  by "))
    assert by_goal == int(heading[1])
