"""The paired comparison of two versions' runs (``bench/paired_success.py``) reads the
benchmark's episode files and pairs the seeds both versions ran."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import bench_module, write_episodes

paired_success = bench_module("paired_success")


def _episodes(folder: Path, seed: int, won: list[int], method: str = "lifelong") -> None:
    write_episodes(folder, seed, won, method=method)


def test_the_seeds_both_versions_ran_are_paired(tmp_path: Path) -> None:
    """A's seed 1 starts at 0.50 and B's at 1.00 over their first 100 episodes, seed 2 at
    1.00 both; A's seed 3 has no B run and is left out; B's second folder is read too."""
    a, b, b2 = tmp_path / "a", tmp_path / "b", tmp_path / "b2"
    _episodes(a, 1, [0, 1] * 50 + [1] * 100)
    _episodes(a, 2, [1] * 150)
    _episodes(a, 3, [0] * 150)
    _episodes(b, 1, [1] * 200)
    _episodes(b2, 2, [1] * 100 + [0] * 50)
    lines = paired_success.paired([a], [b, b2])
    assert lines[0] == "2 seeds in both: 1, 2"
    assert lines[1] == "A: first 100 0.750 ± 0.354, last 100 1.000 (worst 1.00), 1 below 0.85"
    assert lines[2] == "B: first 100 1.000 ± 0.000, last 100 0.750 (worst 0.50), 0 below 0.85"
    assert lines[3].startswith("A - B, first 100: -0.250 ± 0.250 (standard error)")
    assert lines[3].endswith("A better in 0, worse in 1")
    assert lines[4] == "per seed, A / B: 1:0.50/1.00 2:1.00/1.00"


def test_no_common_seed_is_an_error(tmp_path: Path) -> None:
    _episodes(tmp_path / "a", 1, [1] * 10)
    _episodes(tmp_path / "b", 2, [1] * 10)
    with pytest.raises(SystemExit, match="no seed of lifelong is in both"):
        paired_success.paired([tmp_path / "a"], [tmp_path / "b"])
