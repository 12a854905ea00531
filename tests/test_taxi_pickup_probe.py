"""The Taxi pick-up probe (``bench/taxi_pickup_probe.py``) reads a finished run's agent in
the twelve pick-up states and leaves the run's folder as it was."""

from __future__ import annotations

from pathlib import Path

from emdb_kg.config import preset
from emdb_kg.runs.experiments import run_one
from tests.helpers import bench_module, file_digests

taxi_pickup_probe = bench_module("taxi_pickup_probe")


def test_the_probe_reads_every_pick_up_state_and_writes_nothing(tmp_path: Path) -> None:
    """A short lifelong run in Taxi with its checkpoint: one line per pick-up state (four
    landmarks, three destinations each), each naming the pick-up's activation; the run's
    files keep their bytes."""
    run_one(preset("lifelong"), 0, trials=30, world="taxi", folder=tmp_path, checkpoint_every=30)
    before = file_digests(tmp_path)
    lines = taxi_pickup_probe.probe(tmp_path)
    assert len(lines) == 12
    starts = {line.split(":")[0] for line in lines}
    assert starts == {f"passenger at {p}, to {d}" for p in "RGYB" for d in "RGYB" if p != d}
    assert all("pick_up " in line for line in lines)
    assert file_digests(tmp_path) == before
