"""The samples of a policy's C-Nodes (``bench/cnode_samples.py``): per C-Node its points
and antipoints on the policy's steps, and the chosen C-Node's by where the robot was."""

from __future__ import annotations

import re

from tests.helpers import bench_module

cnode_samples = bench_module("cnode_samples")


def test_the_chosen_cnodes_samples_by_place_add_up_to_its_counts() -> None:
    """40 episodes of seed 27: the door's C-Node has toggle samples; its lines by place
    add up to its points and antipoints, and every place is a DoorKey description."""
    lines = cnode_samples.samples(None, 27, 40, "toggle", "Door opened or closed")
    head = [line for line in lines if line.startswith("Door opened or closed: ")]
    assert len(head) == 1
    got = re.fullmatch(
        r"Door opened or closed: points (\d+), antipoints (\d+), confidence [01]\.\d\d", head[0]
    )
    assert got is not None
    points, antipoints = int(got[1]), int(got[2])
    assert points > 0
    start = lines.index("Door opened or closed, by where the robot was:")
    places = lines[start + 1 :]
    shape = re.compile(
        r"  (point|antipoint), at \(\d,\d\) facing [0-3], carrying (key|-), "
        r"door (open|locked|closed), in front: \w+: (\d+)"
    )
    matched = [shape.fullmatch(line) for line in places]
    assert all(matched), places
    total = {"point": 0, "antipoint": 0}
    for m in matched:
        assert m is not None
        total[m[1]] += int(m[4])
    assert total == {"point": points, "antipoint": antipoints}
