"""What a run owns: its identity, its folder under a lock, its own graph on a shared store.

The faults are real: processes run at once into one folder or one server, a lock's
holder is killed with SIGKILL, a claim on a graph is held by another live process.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import urllib.parse
import urllib.request
from pathlib import Path

import pytest
from rdflib import Literal
from rdflib.compare import isomorphic

from emdb_kg.cli import main
from emdb_kg.config import preset
from emdb_kg.errors import BusyError
from emdb_kg.memory import LongTermMemory
from emdb_kg.runs.checkpoint import checkpoint_folders, read_checkpoint
from emdb_kg.runs.experiments import read_trials, resume_run, run_one
from emdb_kg.runs.ownership import (
    HOLDER_FILE,
    HOLDERS_GRAPH,
    GraphClaim,
    RunLock,
    holder_record,
)
from tests.conftest import start_oxigraph
from tests.test_lifelong import _snapshot

ROOT = Path(__file__).resolve().parent.parent
IDENTITY = re.compile(r"^combined-0-[0-9a-f]{8}$")


def _errors(err: str) -> list[str]:
    """The lines of stderr the CLI wrote itself (not the progress bar's)."""
    return [line for line in err.splitlines() if line.startswith("emdb-kg:")]


def _files(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _identity(folder: Path) -> str:
    return str(json.loads((folder / "run.json").read_text())["id"])


def _command(*args: str) -> list[str]:
    return [sys.executable, "-m", "emdb_kg", "run", "--trials", "5", *args]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def test_a_run_has_an_identity_that_changes_nothing(tmp_path: Path) -> None:
    """Each run gets its own `<method>-<seed>-<8 hex>`, recorded in run.json and in every
    checkpoint and kept by a resume; two runs of one seed differ in it alone."""
    assert main(["run", "--trials", "6", "--checkpoint-every", "3", "--out", str(tmp_path)]) == 0
    folder = tmp_path / "combined" / "seed-0"
    first = _identity(folder)
    assert IDENTITY.match(first)
    assert [read_checkpoint(c).state["run"]["id"] for c in checkpoint_folders(folder)] == [
        first,
        first,
    ]
    again = run_one(preset("combined"), 0, trials=6)
    assert IDENTITY.match(str(again.identity)) and again.identity != first
    assert again.trials == read_trials(folder / "trials.csv")
    assert isomorphic(again.memory.graph, LongTermMemory.load(folder / "ltm.ttl").graph)
    assert again.memory.run_id == "combined-0"  # the instances' namespace stays <method>-<seed>
    (folder / "checkpoints" / "trial-000006").rename(folder / "later")
    assert resume_run(folder).identity == first


def test_runs_of_two_seeds_into_one_out_both_survive(tmp_path: Path) -> None:
    """Two `emdb-kg run` at once into one --out, seeds 0 and 1: each keeps its own folder."""
    out = tmp_path / "out"
    runs = [
        subprocess.Popen(
            _command("--seed", str(seed), "--out", str(out)),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(),
        )
        for seed in (0, 1)
    ]
    for run in runs:
        _, err = run.communicate(timeout=120)
        assert run.returncode == 0, err[-2000:]
    for seed in (0, 1):
        folder = out / "combined" / f"seed-{seed}"
        facts = json.loads((folder / "run.json").read_text())
        assert facts["seed"] == seed and facts["trials"] == 5
        assert (
            read_trials(folder / "trials.csv") == run_one(preset("combined"), seed, trials=5).trials
        )
        assert not (folder / "FAILED").exists()
        assert not list(folder.rglob("*.tmp")) and not list(folder.rglob(".tmp-*"))


def test_a_second_writer_is_refused_naming_the_holder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run into a folder another run holds exits 2 with one line naming the holder (its
    pid, host and start) and touches nothing there; so does a resume of it."""
    assert main(["run", "--trials", "4", "--out", str(tmp_path)]) == 0
    folder = tmp_path / "combined" / "seed-0"
    before = _files(folder)
    capsys.readouterr()
    with RunLock(folder, "combined-0-0badcafe"):
        held = _files(folder)
        for argv in (
            ["run", "--trials", "4", "--out", str(tmp_path)],
            ["run", "--resume", str(folder)],
        ):
            assert main(argv) == 2
            lines = _errors(capsys.readouterr().err)
            assert len(lines) == 1
            assert f"{folder} is in use by run combined-0-0badcafe (pid {os.getpid()}" in lines[0]
            assert f"on host {socket.gethostname()}, since " in lines[0]
            assert _files(folder) == held
    assert _files(folder) == before  # the holder file went with the lock


_HOLD = textwrap.dedent(
    """
    import sys, time
    from emdb_kg.runs.ownership import RunLock
    with RunLock(sys.argv[1], "combined-0-deadbeef"):
        print("held", flush=True)
        time.sleep(600)
    """
)


def test_a_dead_holders_lock_is_taken_over(tmp_path: Path) -> None:
    """A run killed with SIGKILL while it holds its folder leaves its holder file behind; the
    next run takes the folder over and runs."""
    folder = tmp_path / "combined" / "seed-0"
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(folder)], stdout=subprocess.PIPE, text=True, env=_env()
    )
    assert holder.stdout is not None and holder.stdout.readline() == "held\n"
    with pytest.raises(BusyError, match=f"pid {holder.pid} "):
        RunLock(folder).__enter__()
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    assert json.loads((folder / HOLDER_FILE).read_text())["pid"] == holder.pid
    assert main(["run", "--trials", "4", "--out", str(tmp_path)]) == 0
    assert len(read_trials(folder / "trials.csv")) == 4
    assert not (folder / HOLDER_FILE).exists()


@pytest.mark.server
@pytest.mark.slow  # eight interpreters importing torch: about 15 s on two idle cores
def test_eight_runs_on_one_server_each_keep_their_memory(tmp_path: Path) -> None:
    """Eight runs at once on one Oxigraph server, two of each seed: every one succeeds, in its
    own graph, with the memory of the same seed's embedded run."""
    server, url = start_oxigraph()
    seeds = [0, 0, 1, 1, 2, 2, 3, 3]
    store = ["--store", "sparql", "--endpoint", url, "--checkpoint-every", "2"]
    try:
        runs = [
            subprocess.Popen(
                _command("--seed", str(seed), "--out", str(tmp_path / f"o{i}"), *store),
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                env=_env(),
            )
            for i, seed in enumerate(seeds)
        ]
        for run in runs:
            _, err = run.communicate(timeout=300)
            assert run.returncode == 0, err[-2000:]
        embedded = {
            s: _snapshot(run_one(preset("combined"), s, trials=5).memory) for s in (0, 1, 2, 3)
        }
        graphs = set()
        for i, seed in enumerate(seeds):
            identity = _identity(tmp_path / f"o{i}" / "combined" / f"seed-{seed}")
            graphs.add(identity)
            remote = LongTermMemory(
                "sparql", endpoint=url, run_id=f"combined-{seed}", graph=identity
            )
            assert isomorphic(_snapshot(remote), embedded[seed]), (i, seed)
        assert len(graphs) == 8
        query = f"SELECT * WHERE {{ GRAPH <{HOLDERS_GRAPH}> {{ ?s ?p ?o }} }}"
        asked = urllib.request.Request(
            f"{url}/query?{urllib.parse.urlencode({'query': query})}",
            headers={"Accept": "application/sparql-results+json"},
        )
        with urllib.request.urlopen(asked, timeout=10) as answer:
            assert json.load(answer)["results"]["bindings"] == []  # every claim was given back
    finally:
        server.kill()
        server.wait()


@pytest.mark.server
def test_a_resume_on_a_server_goes_on_in_its_own_graph(
    oxigraph_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A resume on a SPARQL store continues in the graph of the run's identity (not in one
    all resumes share) and ends with the uninterrupted run's memory; while another live
    process claims that graph, a resume is refused in one line and the folder stays as it
    was; a claim left by a process that is gone is taken over."""
    store = ["--store", "sparql", "--endpoint", oxigraph_url]
    argv = ["run", "--trials", "6", "--seed", "4", "--checkpoint-every", "2", "--out"]
    assert main([*argv, str(tmp_path), *store]) == 0
    folder = tmp_path / "combined" / "seed-4"
    identity = _identity(folder)
    for late in checkpoint_folders(folder)[1:]:
        late.rename(tmp_path / late.name)  # the run now ends at its trial-2 checkpoint
    memory = LongTermMemory("sparql", endpoint=oxigraph_url, run_id="combined-4", graph=identity)
    before = _files(folder)
    capsys.readouterr()
    with GraphClaim(memory, identity):
        assert main(["run", "--resume", str(folder), *store]) == 2
        lines = _errors(capsys.readouterr().err)
        assert len(lines) == 1 and f"the graph <{memory.graph.identifier}> is in use" in lines[0]
        assert f"pid {os.getpid()} on host {socket.gethostname()}" in lines[0]
    assert _files(folder) == before
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    stale = GraphClaim(memory, identity)
    stale.token = Literal(json.dumps({**holder_record(identity), "pid": gone.pid}))
    stale._update("INSERT DATA", stale.token)
    assert main(["run", "--resume", str(folder), *store]) == 0
    assert _identity(folder) == identity
    whole = run_one(preset("combined"), 4, trials=6).memory
    assert isomorphic(_snapshot(memory), _snapshot(whole))
    assert stale.token not in stale._holders()
    shared = LongTermMemory("sparql", endpoint=oxigraph_url, run_id="resumed")
    assert len(shared) == 0
