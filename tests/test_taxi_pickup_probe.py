"""The Taxi pick-up probe (``bench/taxi_pickup_probe.py``) reads a finished run's agent in
the twelve pick-up states and leaves the run's folder as it was."""

from __future__ import annotations

import hashlib
import importlib.util
import sys
from pathlib import Path

from emdb_kg.config import preset
from emdb_kg.runs.experiments import run_one

BENCH = Path(__file__).resolve().parent.parent / "bench"
_spec = importlib.util.spec_from_file_location("taxi_pickup_probe", BENCH / "taxi_pickup_probe.py")
assert _spec is not None and _spec.loader is not None
taxi_pickup_probe = importlib.util.module_from_spec(_spec)
sys.modules["taxi_pickup_probe"] = taxi_pickup_probe
_spec.loader.exec_module(taxi_pickup_probe)


def _digests(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_the_probe_reads_every_pick_up_state_and_writes_nothing(tmp_path: Path) -> None:
    """A short lifelong run in Taxi with its checkpoint: one line per pick-up state (four
    landmarks, three destinations each), each naming the pick-up's activation; the run's
    files keep their bytes."""
    run_one(preset("lifelong"), 0, trials=30, world="taxi", folder=tmp_path, checkpoint_every=30)
    before = _digests(tmp_path)
    lines = taxi_pickup_probe.probe(tmp_path)
    assert len(lines) == 12
    starts = {line.split(":")[0] for line in lines}
    assert starts == {f"passenger at {p}, to {d}" for p in "RGYB" for d in "RGYB" if p != d}
    assert all("pick_up " in line for line in lines)
    assert _digests(tmp_path) == before
