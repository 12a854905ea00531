"""Lifelong memory: checkpoints, resume after SIGKILL, damaged checkpoints, reuse of a
memory in a new task, and a memory on a real triple store."""

from __future__ import annotations

import itertools
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rdflib import XSD, Graph, Literal, URIRef
from rdflib.compare import isomorphic

from emdb_kg.cli import main
from emdb_kg.config import preset
from emdb_kg.errors import InputError
from emdb_kg.memory import LongTermMemory
from emdb_kg.memory.vocab import EMDB
from emdb_kg.runs.checkpoint import checkpoint_folders, latest_checkpoint, read_checkpoint
from emdb_kg.runs.experiments import read_trials, resume_run, run_one, write_run
from tests.conftest import start_oxigraph

TRIALS = 30


def _snapshot(ltm: LongTermMemory) -> Graph:
    """A detached copy of a memory's graph with one form for equal terms.

    Stores differ in how they hand back a plain string literal (``"x"`` or
    ``"x"^^xsd:string``, the same term in RDF 1.1), so memories on different
    stores are compared through such copies.
    """
    copy = Graph(bind_namespaces="none")
    for s, p, o in ltm.graph:
        if isinstance(o, Literal) and o.datatype == XSD.string:
            o = Literal(str(o))
        copy.add((s, p, o))
    return copy


def _graph_of(folder: Path) -> str:
    """The name of the graph a run folder's run kept its memory in on a SPARQL store."""
    return str(json.loads((folder / "run.json").read_text())["id"])


def _run_command(*args: str) -> list[str]:
    """The `emdb-kg run` command line in a fresh interpreter, with ``args`` appended."""
    return [sys.executable, "-m", "emdb_kg", "run", *args]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted combined run (seed 2, 30 trials) with a checkpoint every 5 trials."""
    out = tmp_path_factory.mktemp("reference")
    result = run_one(preset("combined"), 2, trials=TRIALS, folder=out, checkpoint_every=5)
    write_run(result, out)
    return out


def test_checkpoints_are_complete_and_verified(reference: Path) -> None:
    """A checkpoint holds the memory, the bank, the state and the series, under a manifest."""
    folders = checkpoint_folders(reference)
    assert [f.name for f in folders] == ["trial-000020", "trial-000025", "trial-000030"]
    checkpoint = read_checkpoint(folders[-1])
    assert checkpoint.state["agent"]["trial"] == TRIALS
    assert checkpoint.state["run"]["world"] == "fruit-shop"
    assert len(read_trials(checkpoint.trials_file)) == TRIALS
    manifest = json.loads((folders[-1] / "manifest.json").read_text())
    assert set(manifest["files"]) == {"ltm.nt", "bank.pt", "state.json", "trials.csv"}
    assert not list((reference / "checkpoints").glob(".tmp-*"))


def test_resume_from_an_early_checkpoint_is_identical(reference: Path, tmp_path: Path) -> None:
    """Resuming from the trial-20 checkpoint gives exactly the uninterrupted series and memory."""
    (tmp_path / "checkpoints").mkdir()
    early = checkpoint_folders(reference)[0]
    os.symlink(early, tmp_path / "checkpoints" / early.name)
    result = resume_run(tmp_path)
    assert result.trials == read_trials(reference / "trials.csv")
    assert isomorphic(result.memory.graph, LongTermMemory.load(reference / "ltm.ttl").graph)


@pytest.mark.parametrize("damage", ["truncate", "flip", "delete"])
def test_damaged_checkpoint_falls_back_to_the_previous(
    reference: Path, tmp_path: Path, damage: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """A truncated, altered or incomplete newest checkpoint is reported in one line and the
    previous good one is used."""
    import shutil

    shutil.copytree(reference / "checkpoints", tmp_path / "checkpoints")
    newest = checkpoint_folders(tmp_path)[-1]
    target = newest / "bank.pt"
    if damage == "truncate":
        target.write_bytes(target.read_bytes()[:1000])
    elif damage == "flip":
        data = bytearray(target.read_bytes())
        data[len(data) // 2] ^= 0xFF
        target.write_bytes(bytes(data))
    else:
        target.unlink()
    warnings: list[str] = []
    checkpoint = latest_checkpoint(tmp_path, warn=warnings.append)
    assert checkpoint is not None and checkpoint.folder.name == "trial-000025"
    assert len(warnings) == 1 and "trial-000030" in warnings[0] and "\n" not in warnings[0]
    assert main(["run", "--resume", str(tmp_path)]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(err) == 1 and "trial-000030" in err[0]
    assert read_trials(tmp_path / "trials.csv") == read_trials(reference / "trials.csv")


def test_no_good_checkpoint_is_one_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """With no usable checkpoint, resume fails with exit code 2 and one line."""
    assert main(["run", "--resume", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("emdb-kg: error: no usable checkpoint")


def test_sigkill_then_resume_loses_nothing(reference: Path, tmp_path: Path) -> None:
    """A run killed with SIGKILL at a random moment resumes from its last checkpoint, and the
    resumed series equals the uninterrupted one."""
    out = tmp_path / "out"
    command = _run_command(
        "--method",
        "combined",
        "--seed",
        "2",
        "--trials",
        str(TRIALS),
        "--checkpoint-every",
        "5",
        "--out",
        str(out),
    )
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run_folder = out / "combined" / "seed-2"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not checkpoint_folders(run_folder):
        time.sleep(0.02)
    time.sleep(random.Random(7).uniform(0.0, 0.6))
    process.send_signal(signal.SIGKILL)
    process.wait()
    kept = latest_checkpoint(run_folder)
    assert kept is not None, "the run had written a checkpoint before it was killed"
    before = read_trials(kept.trials_file)
    assert main(["run", "--resume", str(run_folder)]) == 0
    resumed = read_trials(run_folder / "trials.csv")
    assert resumed[: len(before)] == before
    assert resumed == read_trials(reference / "trials.csv")


def test_memory_carries_over_into_a_new_task(reference: Path, tmp_path: Path) -> None:
    """A classify-only run from an earlier memory keeps its goals and classes and adds to them."""
    earlier = LongTermMemory.load(reference / "ltm.ttl")
    old_goals = {row["goal"] for row in earlier.query("goals").values()}
    result = run_one(
        preset("combined"),
        9,
        trials=10,
        world_options={"curriculum": "classify"},
        from_memory=reference,
    )
    now = {row["goal"] for row in result.memory.query("goals").values()}
    assert old_goals <= now
    assert result.memory.validate().conforms
    assert all(r.phase == 4 for r in result.trials)
    state = read_checkpoint(checkpoint_folders(reference)[-1]).state
    created = [int(v) for v in result.memory.graph.objects(None, EMDB.createdAtIteration)]
    assert max(created) >= 0
    assert result.iterations > state["agent"]["iteration"]  # the lifelong clock goes on


@pytest.mark.server
def test_run_on_a_shared_triple_store(tmp_path: Path) -> None:
    """Two runs share one Oxigraph server, each in its own named graph, equal to embedded runs."""
    server, url = start_oxigraph()
    try:
        for seed in (0, 1):
            code = main(
                [
                    "run",
                    "--method",
                    "baseline",
                    "--trials",
                    "8",
                    "--seed",
                    str(seed),
                    "--store",
                    "sparql",
                    "--endpoint",
                    url,
                    "--out",
                    str(tmp_path / f"s{seed}"),
                ]
            )
            assert code == 0
        remote = [
            LongTermMemory("sparql", endpoint=url, run_id=f"baseline-{s}", graph=_graph_of(folder))
            for s in (0, 1)
            for folder in [tmp_path / f"s{s}" / "baseline" / f"seed-{s}"]
        ]
        embedded = [run_one(preset("baseline"), s, trials=8).memory for s in (0, 1)]
        for mine, alone in zip(remote, embedded, strict=True):
            assert len(mine) > 0
            assert isomorphic(_snapshot(mine), _snapshot(alone))
        assert not isomorphic(_snapshot(remote[0]), _snapshot(remote[1]))
    finally:
        server.kill()
        server.wait()


def test_server_down_at_start_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run against an endpoint nobody answers fails at once with exit 2 and one line."""
    code = main(
        [
            "run",
            "--trials",
            "2",
            "--store",
            "sparql",
            "--endpoint",
            "http://127.0.0.1:9",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("emdb-kg: error: cannot reach the SPARQL endpoint")


@pytest.mark.server
def test_server_dying_mid_run_stops_cleanly(tmp_path: Path) -> None:
    """If the server dies mid-run, the run stops with one clear error, marks its folder FAILED,
    and its last checkpoint stays intact."""
    server, url = start_oxigraph()
    out = tmp_path / "out"
    command = _run_command(
        "--method",
        "combined",
        "--seed",
        "3",
        "--trials",
        "40",
        "--checkpoint-every",
        "2",
        "--store",
        "sparql",
        "--endpoint",
        url,
        "--out",
        str(out),
    )
    run = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    folder = out / "combined" / "seed-3"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not checkpoint_folders(folder):
            time.sleep(0.02)
    finally:
        server.kill()
        server.wait()
    _, err = run.communicate(timeout=120)
    assert run.returncode == 2, err[-2000:]
    lines = [line for line in err.splitlines() if line.startswith("emdb-kg:")]
    assert len(lines) == 1 and "store" in lines[0]
    assert "Traceback" not in err
    assert (folder / "FAILED").is_file()
    assert not (folder / "ltm.ttl").exists()
    kept = latest_checkpoint(folder)
    assert kept is not None
    read_checkpoint(kept.folder)  # intact: its manifest checks pass


def test_resume_rejects_a_foreign_folder(tmp_path: Path) -> None:
    """A folder with something that is not a checkpoint gives InputError, not a traceback."""
    bad = tmp_path / "checkpoints" / "trial-000001"
    bad.mkdir(parents=True)
    (bad / "manifest.json").write_text("{not json")
    with pytest.raises(InputError):
        resume_run(tmp_path, warn=lambda _m: None)
    assert URIRef  # the module's imports are used


def test_resume_between_a_discard_and_the_next_pass(tmp_path: Path) -> None:
    """A checkpoint taken after prospection discarded a pair and before its next pass
    resumes to the uninterrupted series, with the same discards and links."""
    total = 220
    whole = run_one(preset("combined"), 0, trials=total)
    ends = list(itertools.accumulate(t.iterations for t in whole.trials))
    discarded = sorted(int(r["iteration"]) for r in whole.memory.query("discarded_links").values())
    assert discarded, "the run discarded a pair"
    learned = [int(v) for v in whole.memory.graph.objects(None, EMDB.learnedAtIteration)]
    between = [
        t + 1
        for d in discarded
        for t, end in enumerate(ends)
        if d <= end < min([i for i in learned if i > d], default=ends[-1] + 1)
    ]
    assert between, "a trial ends between a discard and the next pass"
    folder = tmp_path / "run"
    run_one(
        preset("combined"), 0, trials=total, folder=folder, checkpoint_every=between[0],
        keep_checkpoints=0,
    )  # fmt: skip
    for other in checkpoint_folders(folder)[1:]:
        shutil.rmtree(other)  # resume from the checkpoint between the discard and the pass
    resumed = resume_run(folder)
    assert resumed.trials == whole.trials
    assert isomorphic(resumed.memory.graph, whole.memory.graph)
