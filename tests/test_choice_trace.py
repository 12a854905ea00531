"""The choice trace (``bench/choice_trace.py``) prints one line for every choice of the
episodes it is asked to show, and nothing for the others."""

from __future__ import annotations

import re
from collections import Counter

from emdb_kg.config import preset
from emdb_kg.runs.experiments import run_one
from emdb_kg.runs.worlds import make_world
from tests.helpers import bench_module

choice_trace = bench_module("choice_trace")
pull = bench_module("transfer_choice_pull")

LINE = re.compile(
    r"(\d+) at \(\d,\d\) facing [0-3], carrying (key|-), door (open|locked|closed|-) -> "
    r"(\w+) \((kept|softmax)\) \| (\w+ \d\.\d\d ?){1,4} \|.*"
)


def test_one_line_per_choice_of_the_shown_episodes_and_their_outcomes() -> None:
    """Episodes 2-3 of a 3-episode run: as many lines per episode as the run's own record
    gives it iterations (the same seed, the same run), each line in the documented shape,
    and the outcomes line agrees with the record."""
    lines = choice_trace.trace(None, 0, 3, (2, 3), ["Key"])
    world = make_world(pull.WORLD, trials=3, options=pull.OPTIONS)
    record = run_one(preset("lifelong"), 0, trials=3, world=world).trials
    steps = lines[:-1]
    matches = [LINE.fullmatch(line) for line in steps]
    assert all(matches), [line for line, m in zip(steps, matches, strict=True) if not m]
    per_episode = Counter(int(m[1]) for m in matches if m)
    assert per_episode == {2: record[1].iterations, 3: record[2].iterations}
    outcomes = " ".join("ok" if r.success else "failed" for r in record[1:3])
    assert lines[-1] == f"episodes 2-3: {outcomes}"
    assert all("| Key picked up or dropped: " in line for line in steps)  # a watched goal
