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


def test_a_failed_benchmark_run_names_its_method_and_seed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Among many runs, the error a run raises says which run it came from, across the
    process pool (two workers) and in the command's one-line error (one process)."""
    from emdb_kg.cli import main
    from emdb_kg.errors import OutputError
    from emdb_kg.runs import benchmark

    def broken(method: str, config: object, seed: int, *_: object) -> None:
        if seed == 3:
            raise OutputError(f"cannot write the run of {method}")
        time.sleep(0.2)

    monkeypatch.setattr(benchmark, "_run_method", broken)  # the forked workers inherit it
    config = benchmark.BenchmarkConfig(world="taxi", runs=1, steps=100, methods=("combined",))
    jobs = [("combined", config, seed, str(tmp_path)) for seed in (2, 3)]
    (tmp_path / "episodes").mkdir()
    with pytest.raises(OutputError) as caught:
        run_tasks(benchmark._run_job, jobs, workers=2, done=lambda _: None)
    assert caught.value.__notes__ == ["in the run of combined, seed 3"]

    argv = ["benchmark", "--world", "taxi", "--runs", "1", "--seed", "3", "--steps", "100"]
    code = main([*argv, "--methods", "combined", "--out", str(tmp_path / "cli")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1] == (
        "emdb-kg: error: cannot write the run of combined (in the run of combined, seed 3)"
    )
