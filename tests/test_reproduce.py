"""The reproduction pipeline at a tiny size: its files, its figures, its backends."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from emdb_kg.errors import ConfigError
from emdb_kg.runs.reproduce import reproduce, stable_trial


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    """A reproduction of 2 runs x 14 trials per method, on one worker."""
    out = tmp_path_factory.mktemp("repro")
    return out, reproduce(out, runs=2, trials=14, workers=1, progress=False)


def test_reproduction_writes_every_artefact(tiny: tuple[Path, dict[str, object]]) -> None:
    """figure4.png, summary.json, table2.md, the goal trees and every run's folder exist."""
    out, _ = tiny
    assert (out / "figure4.png").read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((out / "summary.json").read_text())
    for method in ("baseline", "top-down", "combined"):
        row = summary[method]
        assert set(row) >= {
            "last100_mean",
            "last100_std",
            "oracle_ratio",
            "stable_trial",
            "runs",
            "trials",
            "seconds",
        }
        assert row["runs"] == 2 and row["trials"] == 14
        assert (out / f"goal-tree-{method}.html").is_file()
        for k in (0, 1):
            assert (out / method / f"seed-{k}" / "trials.csv").is_file()
    table = (out / "table2.md").read_text()
    assert "## top-down" in table and "## combined" in table


def test_summary_matches_the_run_files(tiny: tuple[Path, dict[str, object]]) -> None:
    """last100_mean is the mean of the runs' trials.csv, recomputed independently."""
    out, summary = tiny
    for method in ("baseline", "combined"):
        means = []
        for k in (0, 1):
            lines = (out / method / f"seed-{k}" / "trials.csv").read_text().splitlines()[1:]
            means.append(np.mean([int(line.split(",")[2]) for line in lines]))
        assert summary[method]["last100_mean"] == pytest.approx(np.mean(means), abs=1e-3)  # type: ignore[index]


def test_pool_gives_the_same_results(tmp_path: Path, tiny: tuple[Path, dict[str, object]]) -> None:
    """Two worker processes give exactly the results of one."""
    _, summary = tiny
    again = reproduce(tmp_path, runs=2, trials=14, workers=2, progress=False, methods=("combined",))
    assert again["combined"]["per_run_last100"] == summary["combined"]["per_run_last100"]  # type: ignore[index]


def test_ray_gives_the_same_results(tmp_path: Path, tiny: tuple[Path, dict[str, object]]) -> None:
    """Runs as Ray tasks on a local Ray give exactly the process pool's results."""
    pytest.importorskip("ray")
    _, summary = tiny
    again = reproduce(
        tmp_path, runs=2, trials=14, workers=2, backend="ray", progress=False, methods=("top-down",)
    )
    assert again["top-down"]["per_run_last100"] == summary["top-down"]["per_run_last100"]  # type: ignore[index]


def test_the_backend_is_checked_before_anything_is_written(tmp_path: Path) -> None:
    """An unknown backend, or an address without the ray backend, is refused before the
    output folder is made, a redraw's too."""
    with pytest.raises(ConfigError, match="unknown backend 'slurm'"):
        reproduce(tmp_path / "a", backend="slurm", progress=False)
    with pytest.raises(ConfigError, match="is a Ray cluster's: add --backend ray"):
        reproduce(tmp_path / "a", address="127.0.0.1:6379", redraw=True, progress=False)
    assert not (tmp_path / "a").exists()


def test_stable_trial() -> None:
    """The stable trial is the first after which the curve stays within 10% of its end."""
    curve = np.concatenate([np.full(50, 20.0), np.full(200, 5.0)])
    assert stable_trial(curve) == 51
    assert stable_trial(np.full(150, 5.0)) == 1


def test_redraw_keeps_each_run_its_own_time(
    tmp_path: Path, tiny: tuple[Path, dict[str, object]]
) -> None:
    """Every run's seconds are its own; a redraw reads them back, and writes null for a run
    whose time it does not know, never a copy of another's."""
    summary = tiny[1]
    out = tmp_path / "copy"
    shutil.copytree(tiny[0], out)
    seconds = summary["combined"]["per_run_seconds"]  # type: ignore[index]
    assert all(isinstance(s, float) and s > 0 for s in seconds)
    redrawn = reproduce(out, runs=2, trials=14, redraw=True, progress=False)
    assert redrawn["combined"]["per_run_seconds"] == seconds  # type: ignore[index]
    (out / "combined" / "seed-1" / "run.json").unlink()
    again = reproduce(out, runs=2, trials=14, redraw=True, progress=False)
    assert again["combined"]["per_run_seconds"] == [seconds[0], None]  # type: ignore[index]
    assert again["combined"]["seconds"] is None  # type: ignore[index]
