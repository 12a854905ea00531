"""What a run owns: its identity, its folder (under a lock) and its graph on a shared store.

A run is named ``<method>-<seed>-<8 hex>`` (:func:`new_run_id`): the method and
seed say what it is, the random tail tells apart two runs of the same method
and seed. ``run.json`` and every checkpoint record it, and on a SPARQL store
the run's memory lives in a named graph keyed by it. The tail comes from
:mod:`secrets`, never from the run's generators, so naming a run changes none of
its results. (The memory's instances keep the namespace ``<method>-<seed>``, so
that runs of one seed give the same IRIs.)

A run's folder is ``OUT/<method>/seed-<seed>`` (:func:`run_folder`) and a run
holds it under an advisory lock (:class:`RunLock`, an OS file lock through
``filelock``): a second writer is refused in one line naming the holder, read
from a small holder file beside the lock. The OS releases the lock of a
process that died, so a crashed run's folder is taken over by the next run
without any clean-up; the dead holder's file is then written over.

On a SPARQL store, a run also claims its graph (:class:`GraphClaim`) with a
record in the store's ``holders`` graph, since two folders (a run folder and
its copy) may name the same run: a claim held by a live run is refused in one
line, one left by a process gone from this host is taken over.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import tempfile
import time
from pathlib import Path
from types import TracebackType
from typing import Any

from filelock import FileLock, Timeout
from rdflib import Literal, URIRef
from rdflib.plugins.stores.sparqlstore import SPARQLUpdateStore

from emdb_kg.errors import BusyError
from emdb_kg.memory import LongTermMemory
from emdb_kg.memory.base import guard

__all__ = ["GraphClaim", "RunLock", "holder_record", "new_run_id", "run_folder"]

LOCK_FILE = ".lock"
HOLDER_FILE = ".lock.json"
HOLDERS_GRAPH = URIRef("https://w3id.org/emdb-kg/holders/")
"""The graph of a shared store that records which run holds which memory graph."""
HELD_BY = URIRef("https://w3id.org/emdb-kg/heldBy")


def new_run_id(method: str, seed: int) -> str:
    """A new run's identity: ``<method>-<seed>-<8 hex>``, the tail from :mod:`secrets`."""
    return f"{method}-{seed}-{secrets.token_hex(4)}"


def run_folder(out: str | Path, method: str, seed: int) -> Path:
    """Where a run of ``method`` and ``seed`` keeps its files: ``OUT/<method>/seed-<seed>``."""
    return Path(out) / method / f"seed-{seed}"


def holder_record(run: str | None = None) -> dict[str, Any]:
    """Who this process is, for a lock's holder file or a graph's claim."""
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "run": run,
    }


def _describe(holder: dict[str, Any] | None) -> str:
    """``run X (pid N on host H, since T)``, from what a holder record holds."""
    if not holder:
        return "another process"
    who = f"run {holder['run']} " if holder.get("run") else ""
    return (
        f"{who}(pid {holder.get('pid')} on host {holder.get('host')}, "
        f"since {holder.get('started')})"
    )


def _gone(holder: dict[str, Any]) -> bool:
    """Whether ``holder`` was a process of this host that no longer exists."""
    if holder.get("host") != socket.gethostname() or not isinstance(holder.get("pid"), int):
        return False
    try:
        os.kill(holder["pid"], 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, under another user
        return False
    return False


class RunLock:
    """Hold a run folder for one writer: ``with RunLock(folder, run_id): ...``.

    The folder is created if needed. A folder another live process holds raises
    :class:`~emdb_kg.errors.BusyError` naming that holder; nothing in the folder
    is touched then. A folder that cannot be written at all (a read-only
    archive) is entered without a lock: no writer can share it.
    """

    def __init__(self, folder: str | Path, run_id: str | None = None) -> None:
        self.folder = Path(folder)
        self.run_id = run_id
        self._lock = FileLock(self.folder / LOCK_FILE)
        self.held = False

    def __enter__(self) -> RunLock:
        self.folder.mkdir(parents=True, exist_ok=True)
        if not os.access(self.folder, os.W_OK):
            return self
        try:
            self._lock.acquire(blocking=False)
        except Timeout:
            raise BusyError(
                f"{self.folder} is in use by {_describe(self._holder())}; "
                "one run writes a folder at a time"
            ) from None
        try:
            self._write_holder(holder_record(self.run_id))
        except BaseException:
            self._lock.release()
            raise
        self.held = True
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        if not self.held:
            return
        try:
            (self.folder / HOLDER_FILE).unlink(missing_ok=True)
        finally:
            self._lock.release()
            self.held = False

    def _holder(self) -> dict[str, Any] | None:
        try:
            found = json.loads((self.folder / HOLDER_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return found if isinstance(found, dict) else None

    def _write_holder(self, record: dict[str, Any]) -> None:
        """Write the holder file whole (a temporary file of this process, then a rename)."""
        fd, tmp = tempfile.mkstemp(prefix=f"{HOLDER_FILE}.", suffix=".tmp", dir=self.folder)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as handle:
                json.dump(record, handle)
            os.replace(tmp, self.folder / HOLDER_FILE)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


class GraphClaim:
    """Claim a memory's graph on a SPARQL store for this process while a run writes it.

    ``with GraphClaim(memory): ...`` records this process in the store's
    :data:`HOLDERS_GRAPH` under the memory's graph name, and removes the record
    at the end. A graph another live run holds raises
    :class:`~emdb_kg.errors.BusyError` naming it; a record left by a process
    gone from this host is removed and the claim made again. Two claims made at
    the same moment may both be refused, never both granted: each looks for
    another record after writing its own.
    """

    def __init__(self, memory: LongTermMemory, run_id: str | None = None) -> None:
        self.memory = memory
        self.graph = URIRef(str(memory.graph.identifier))
        claim = {**holder_record(run_id), "claim": secrets.token_hex(4)}  # one per claim
        self.token = Literal(json.dumps(claim, sort_keys=True))
        self.held = False

    def __enter__(self) -> GraphClaim:
        for _ in range(2):
            self._update("INSERT DATA", self.token)
            others = [t for t in self._holders() if t != self.token]
            if not others:
                self.held = True
                return self
            self._update("DELETE DATA", self.token)
            records = [_parsed(t) for t in others]
            if not all(r is not None and _gone(r) for r in records):
                live = next((r for r in records if r is None or not _gone(r)), None)
                raise BusyError(
                    f"the graph <{self.graph}> is in use by {_describe(live)}; "
                    "wait for that run to end"
                )
            for gone in others:
                self._update("DELETE DATA", gone)
        raise BusyError(f"the graph <{self.graph}> could not be claimed; try again")

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        if self.held:
            self.held = False
            try:
                self._update("DELETE DATA", self.token)
            except Exception:  # a store gone: the record names a process that will be gone
                if exc is None:
                    raise

    def _store(self) -> SPARQLUpdateStore:
        store = self.memory.graph.store
        if not isinstance(store, SPARQLUpdateStore):
            raise TypeError("a graph is claimed on a SPARQL store only")
        return store

    def _holders(self) -> list[Literal]:
        query = f"SELECT ?h WHERE {{ GRAPH <{HOLDERS_GRAPH}> {{ <{self.graph}> <{HELD_BY}> ?h }} }}"
        with guard(True, "cannot read the store"):
            return [Literal(str(row[0])) for row in self._store().query(query)]  # type: ignore[index]

    def _update(self, verb: str, token: Literal) -> None:
        text = f"{verb} {{ GRAPH <{HOLDERS_GRAPH}> {{ <{self.graph}> <{HELD_BY}> {token.n3()} }} }}"
        store = self._store()
        with guard(True, "cannot write to the store"):
            store.update(text)
            store.commit()


def _parsed(token: Literal) -> dict[str, Any] | None:
    try:
        found = json.loads(str(token))
    except ValueError:
        return None
    return found if isinstance(found, dict) else None
