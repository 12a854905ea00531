"""The unlearning test's noise floor (``bench/unlearning_noise.py``): its batched test is
the report's test, and its null tells a run that never changes from one that fell."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers import bench_module

noise = bench_module("unlearning_noise")
report = bench_module("lifelong_report")


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(min_value=100, max_value=600),
    rate=st.floats(min_value=0.0, max_value=1.0),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
)
def test_the_batched_test_is_the_reports_test(n: int, rate: float, seed: int) -> None:
    """Over random runs (success 0/1, integer steps), every field and the verdict of the
    batched windows equal :func:`lifelong_report.unlearning`'s, run by run."""
    rng = np.random.default_rng(seed)
    success = (rng.random((5, n)) < rate).astype(float)
    steps = rng.integers(1, 60, size=(5, n)).astype(float)
    batched = noise.window_tests(success, steps)
    for b in range(5):
        one = report.unlearning(success[b].tolist(), steps[b].tolist())
        for key in ("last_success", "best_success", "last_steps", "best_steps"):
            assert batched[key][b] == one[key]
        assert bool(batched["passed"][b]) == one["passed"]


def _steps(success: np.ndarray) -> np.ndarray:
    """Steps of episodes: a success in 20, a failure runs to a timeout of 50."""
    return np.where(success > 0, 20.0, 50.0)


def test_runs_that_never_change_are_what_their_null_expects() -> None:
    """Forty runs at 0.95 throughout: their p-values fall under 0.05 about as often as
    chance has it (at most 6 of 40, against 2 expected), and their passes are about
    what their nulls' pass rates add up to."""
    rng = np.random.default_rng(0)
    p_values, passes, expected = [], 0, 0.0
    for _ in range(40):
        success = (rng.random(1000) < 0.95).astype(float)
        got = noise.assess(noise.Run("steady", success, _steps(success)), 300, rng)
        p_values.append(got["p_value"])
        passes += bool(got["passed"])
        expected += got["null_pass"]
    assert sum(p < 0.05 for p in p_values) <= 6
    assert abs(passes - expected) <= 8  # a binomial sd of about 3 runs


def test_a_run_that_fell_has_a_small_p_value() -> None:
    """A run at 0.95 whose last 150 episodes fall to 0.6 fails the test, and its null (its
    own second half, the fall in it too) puts its last window far below what it expects."""
    rng = np.random.default_rng(0)
    n = 1500
    fell = (rng.random(n) < 0.95).astype(float)
    fell[-150:] = (rng.random(150) < 0.6).astype(float)
    got = noise.assess(noise.Run("fell", fell, _steps(fell)), 500, rng)
    assert not got["passed"]
    assert got["p_value"] < 0.01


def test_a_perfect_run_always_passes_its_null() -> None:
    """Every episode a success in the same steps: every resample passes, p-value 1."""
    run = noise.Run("perfect", np.ones(400), np.full(400, 7.0))
    got = noise.assess(run, 200, np.random.default_rng(0))
    assert got["passed"] and got["null_pass"] == 1.0 and got["p_value"] == 1.0


def test_the_trend_tells_a_decline_from_a_steady_run() -> None:
    """A run whose success falls from 0.98 to 0.78 over its second half has a slope near
    the fall's (-0.2 per its 1,000 late episodes), many standard errors below 0; a steady
    run's slope lies within three of its standard errors of 0."""
    rng = np.random.default_rng(1)
    rate = np.concatenate([np.full(1000, 0.98), np.linspace(0.98, 0.78, 1000)])
    falling = (rng.random(2000) < rate).astype(float)
    slope, error = noise.trend(falling)
    assert -0.3 < slope < -0.1
    assert slope < -5 * error
    steady = (rng.random(2000) < 0.95).astype(float)
    slope, error = noise.trend(steady)
    assert abs(slope) < 3 * error
    assert noise.trend(np.ones(2)) == (0.0, 0.0)


def test_a_runs_null_depends_on_its_names_not_on_the_folders_before_it() -> None:
    """Each run draws its null from its own generator (the seed, its folder's name and its
    own): the same names give the same draws, another run or another folder others."""
    first = noise.run_rng(0, Path("a/fruit"), "seed 1").random(4)
    again = noise.run_rng(0, Path("b/fruit"), "seed 1").random(4)
    assert first.tolist() == again.tolist()
    assert first.tolist() != noise.run_rng(0, Path("a/fruit"), "seed 2").random(4).tolist()
    assert first.tolist() != noise.run_rng(0, Path("a/taxi"), "seed 1").random(4).tolist()
    assert first.tolist() != noise.run_rng(1, Path("a/fruit"), "seed 1").random(4).tolist()


def test_a_folders_rows_are_the_same_alone_and_after_another_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The script over a folder alone prints that folder's rows as it prints them after
    another folder's (one generator for the whole invocation drew the second folder's
    nulls from where the first left it)."""
    rng = np.random.default_rng(3)
    for world in ("fruit", "taxi"):
        for seed in range(2):
            run = tmp_path / world / "lifelong" / f"seed-{seed}"
            run.mkdir(parents=True)
            success = (rng.random(400) < 0.9).astype(int)
            lines = ["success,iterations"] + [f"{s},{20 - 10 * s}" for s in success]
            (run / "trials.csv").write_text("\n".join(lines) + "\n")

    def rows_of(*folders: str) -> list[str]:
        argv = ["unlearning_noise.py", "--samples", "200", *(str(tmp_path / f) for f in folders)]
        monkeypatch.setattr(sys, "argv", argv)
        noise.main()
        out = capsys.readouterr().out
        section = out[out.index(f"### {tmp_path / 'taxi'}") :]
        return [line for line in section.splitlines() if line.startswith("| seed")]

    alone = rows_of("taxi")
    assert len(alone) == 2
    assert rows_of("fruit", "taxi") == alone
