"""The process pool of independent runs: results as they finish, and a task's error raised
at once, with the tasks not yet started cancelled."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from emdb_kg.runs.pool import run_tasks


def _task(index: int, folder: str) -> int:
    """Task 0 fails at once; every other one takes a while and leaves a mark that it ran."""
    if index == 0:
        raise ValueError("task 0 failed")
    time.sleep(1.0)
    (Path(folder) / f"ran-{index}").touch()
    return index


def test_every_result_arrives_once(tmp_path: Path) -> None:
    """Without a failure every task runs once and every result comes back."""
    seen: list[int] = []
    got = run_tasks(_task, [(i, str(tmp_path)) for i in range(1, 5)], workers=2, done=seen.append)
    assert sorted(got) == [1, 2, 3, 4] and sorted(seen) == [1, 2, 3, 4]


def test_a_failed_task_stops_the_tasks_not_yet_started(tmp_path: Path) -> None:
    """Task 0 fails while the others wait: its error is raised as the task raised it, and
    only the tasks already handed to the workers run (the two running and the pool's call
    queue of three, refilled once as the failed worker takes its next task before the
    error is seen: at most six); a pool left to drain runs all eleven first."""
    with pytest.raises(ValueError, match="task 0 failed"):
        run_tasks(_task, [(i, str(tmp_path)) for i in range(12)], workers=2, done=lambda _: None)
    ran = len(list(tmp_path.glob("ran-*")))
    assert ran <= 6, f"{ran} of 11 tasks ran after the failure"
