"""The late-failure tail (``bench/failure_tail.py``): its censored geometric fit finds the
rate of a tail it is given, and predicts the failures that tail makes at the cap."""

from __future__ import annotations

import numpy as np

from tests.helpers import bench_module

failure_tail = bench_module("failure_tail")


def _episodes(
    rng: np.random.Generator, n: int, ratio: float, cap: int, optimum: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Episodes whose extra steps are 0 or 1 (half of them) or 2 plus a geometric tail of
    ``ratio``; an episode the tail carries past the cap fails there."""
    extra = np.where(
        rng.random(n) < 0.5, rng.integers(0, 2, n), 2 + rng.geometric(1.0 - ratio, n) - 1
    )
    steps = optimum + extra
    success = steps <= cap
    return success.astype(int), np.minimum(steps, cap), np.full(n, optimum)


def test_the_fit_finds_the_tail_and_predicts_the_failures_at_the_cap() -> None:
    """A geometric tail of 0.8, cut at a cap 16 steps past the optimum: the fit's ratio is
    within 0.02 of it, every failure is at the cap, and the predicted failures are within
    a fifth of the observed."""
    rng = np.random.default_rng(0)
    success, steps, optimum = _episodes(rng, 40_000, 0.8, cap=20, optimum=4)
    got = failure_tail.tail(success, steps, optimum)
    assert abs(got.ratio - 0.8) < 0.02
    assert got.failures > 0 and got.at_cap == got.failures
    assert abs(got.predicted_failures - got.failures) < 0.2 * got.failures


def test_a_run_on_its_optimum_has_no_tail() -> None:
    """Every episode at its optimum: no failure, ratio 0, nothing predicted."""
    n = 100
    got = failure_tail.tail(np.ones(n, int), np.full(n, 4), np.full(n, 4))
    assert (got.failures, got.ratio, got.predicted_failures) == (0, 0.0, 0.0)
    assert got.optimal_share == 1.0 and got.extra_mean == 0.0
