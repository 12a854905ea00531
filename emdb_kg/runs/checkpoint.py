"""Checkpoints: a run's whole state on disk, written atomically, checked on reading.

A robot's memory must outlive the process that wrote it (the paper's lifelong
learning). A checkpoint, taken between two trials, is a folder
``checkpoints/trial-NNNNNN`` holding:

- ``ltm.nt``: the long-term memory graph (N-Triples: exact, line-oriented);
- ``bank.pt``: the classifier bank's weights, Adam state, buffers, histories and
  generators (``torch.save`` of tensors and lists; read with ``weights_only``);
- ``state.json``: under ``agent``, the agent's counters, generator state, the
  internal policies' bookkeeping (novelty cycle, effects, learned classes), the
  world's state (its generators, its curriculum) and the method's
  configuration; under ``run``, how to build the world again (its registered
  name, options and modules) and the run's length;
- ``trials.csv``: the trial series so far;
- ``manifest.json``: the size and SHA-256 of each of these files.

It is written into a temporary folder that is renamed into place only when
complete (:func:`emdb_kg.durable.new_folder`), so a crash never leaves a
half-written checkpoint under a real name, and a checkpoint of a trial that
has one already takes a new name (``trial-NNNNNN-2``), so the old one stays
until the new one is in place. A damaged one (a file missing, truncated or
altered) fails its manifest check and the previous one is used instead.

A checkpoint is data, never code: every field of ``state.json`` is
type-checked on reading and its trial counter must match its series; a
checkpoint that passes its checksums but not these checks is refused in one
line naming the field (it was edited, or written by another version), never
skipped.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from emdb_kg import durable
from emdb_kg.errors import InputError

__all__ = [
    "Checkpoint",
    "DamagedCheckpointError",
    "checkpoint_folders",
    "latest_checkpoint",
    "read_checkpoint",
    "write_checkpoint",
]

FORMAT = 2
"""2: the state names its world (format 1 was the fruit shop's alone)."""
FILES = ("ltm.nt", "bank.pt", "state.json", "trials.csv")
KEEP = 3
"""How many checkpoints a run keeps (the newest ones)."""


class DamagedCheckpointError(InputError):
    """A checkpoint whose files do not match its manifest (missing, truncated, altered)."""


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint read back and verified."""

    folder: Path
    state: dict[str, Any]
    bank: dict[str, Any]

    @property
    def memory_file(self) -> Path:
        """The saved memory graph."""
        return self.folder / "ltm.nt"

    @property
    def trials_file(self) -> Path:
        """The trial series up to this checkpoint."""
        return self.folder / "trials.csv"


def _digest(path: Path) -> str:
    sha = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            sha.update(block)
    return sha.hexdigest()


def write_checkpoint(
    root: str | Path,
    *,
    trial: int,
    write_memory: Callable[[Path], object],
    bank_state: dict[str, Any],
    state: dict[str, Any],
    write_trials: Callable[[Path], object],
    keep: int = KEEP,
) -> Path:
    """Write one checkpoint under ``root/checkpoints`` atomically; return its folder.

    ``write_memory`` and ``write_trials`` write their files to the path given
    (durably, as :mod:`emdb_kg.durable` does). Older checkpoints beyond the
    newest ``keep`` are removed afterwards, never before the new one is in place.
    """
    base = durable.make_folder(Path(root) / "checkpoints")
    final = _free_name(base, f"trial-{trial:06d}")
    with durable.new_folder(final) as tmp:
        write_memory(tmp / "ltm.nt")
        buffer = io.BytesIO()
        torch.save(bank_state, buffer)
        durable.write_bytes(tmp / "bank.pt", buffer.getvalue())
        durable.write_text(tmp / "state.json", json.dumps(state, indent=1))
        write_trials(tmp / "trials.csv")
        manifest = {
            "format": FORMAT,
            "trial": trial,
            "files": {
                name: {"bytes": (tmp / name).stat().st_size, "sha256": _digest(tmp / name)}
                for name in FILES
            },
        }
        durable.write_text(tmp / "manifest.json", json.dumps(manifest, indent=1))
    for old in checkpoint_folders(root)[:-keep] if keep > 0 else []:
        durable.remove(old)
    return final


def _free_name(base: Path, name: str) -> Path:
    """``base/name``, or ``base/name-2``, ``-3``... if taken (names sort in writing order)."""
    path, k = base / name, 1
    while path.exists():
        k += 1
        path = base / f"{name}-{k}"
    return path


def checkpoint_folders(root: str | Path) -> list[Path]:
    """The checkpoint folders of a run, oldest first (temporary folders excluded)."""
    base = Path(root) / "checkpoints"
    if not base.is_dir():
        return []
    found = [p for p in base.iterdir() if p.is_dir() and _NAME.match(p.name)]
    return sorted(found, key=_order)


_NAME = re.compile(r"^trial-(\d{6,})(?:-(\d+))?$")


def _order(folder: Path) -> tuple[int, int]:
    match = _NAME.match(folder.name)
    assert match is not None
    return int(match[1]), int(match[2] or 1)


def read_checkpoint(folder: str | Path) -> Checkpoint:
    """Read and verify one checkpoint.

    A damaged one raises DamagedCheckpointError; one whose files match their
    checksums but whose state does not hold together raises InputError naming
    the field. Either says what is wrong in one line.
    """
    path = Path(folder)
    try:
        manifest = json.loads((path / "manifest.json").read_text(encoding="utf-8"))
        files = manifest["files"]
        if manifest.get("format") != FORMAT:
            raise DamagedCheckpointError(
                f"checkpoint {path.name}: unknown format {manifest.get('format')!r}"
            )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DamagedCheckpointError(
            f"checkpoint {path.name}: unreadable manifest ({exc})"
        ) from exc
    for name in FILES:
        entry = files.get(name) if isinstance(files, dict) else None
        target = path / name
        if not isinstance(entry, dict) or not target.is_file():
            raise DamagedCheckpointError(f"checkpoint {path.name}: {name} is missing")
        if target.stat().st_size != entry.get("bytes") or _digest(target) != entry.get("sha256"):
            raise DamagedCheckpointError(
                f"checkpoint {path.name}: {name} is damaged (checksum mismatch)"
            )
    try:
        state = json.loads((path / "state.json").read_text(encoding="utf-8"))
        bank = torch.load(path / "bank.pt", weights_only=True)
        with (path / "trials.csv").open(newline="", encoding="utf-8") as handle:
            numbers = [row[0] for row in csv.reader(handle)][1:]
    except Exception as exc:  # a verified file that still does not parse
        raise InputError(f"checkpoint {path.name}: cannot be read ({exc})") from exc
    problem = _state_problem(state) or _series_problem(state, numbers)
    if problem:
        raise InputError(f"checkpoint {path.name}: state.json {problem}")
    return Checkpoint(path, state, bank)


_INT, _STR, _DICT, _LIST = "an integer", "a string", "an object", "a list"
_SCHEMA: dict[str, tuple[str, ...]] = {
    "run": (_DICT,),
    "run.trials": (_INT,),
    "run.world": (_STR, "null"),
    "run.world_options": (_DICT,),
    "run.world_modules": (_LIST,),
    "agent": (_DICT,),
    "agent.method": (_STR,),
    "agent.config": (_DICT,),
    "agent.seed": (_INT,),
    "agent.run_id": (_STR,),
    "agent.iteration": (_INT,),
    "agent.trial": (_INT,),
    "agent.agent_rng": (_DICT,),
    "agent.internal": (_DICT,),
    "agent.counts": (_DICT,),
    "agent.world": (_DICT,),
    "agent.perception": (_LIST,),
    "agent.policies": (_LIST,),
}
"""Each field of ``state.json`` and the kinds of JSON value it may hold. What is
inside ``config``, ``agent_rng``, ``internal`` and ``world`` is checked by the
code that reads it back (a MethodConfig, numpy, the policies, the world)."""
_ITEMS = {
    "run.world_options": _STR,
    "run.world_modules": _STR,
    "agent.internal": _DICT,
    "agent.counts": _INT,
    "agent.perception": _STR,
    "agent.policies": _STR,
}
"""The kind of the values inside a field's object or list (JSON keys are strings)."""


def _kind(value: object) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    return {int: _INT, str: _STR, dict: _DICT, list: _LIST}.get(type(value), type(value).__name__)


def _state_problem(state: object) -> str | None:
    """What is wrong with the types of ``state``'s fields (None: nothing)."""
    if not isinstance(state, dict):
        return f"holds {_kind(state)}, not an object"
    for field, kinds in _SCHEMA.items():
        parent, _, name = field.rpartition(".")
        holder = state.get(parent) if parent else state
        assert isinstance(holder, dict)  # its parent was checked first
        if name not in holder:
            return f"has no field {field}"
        value = holder[name]
        if _kind(value) not in kinds:
            return f"field {field} is {_kind(value)}, not {' or '.join(kinds)}"
        inner = _ITEMS.get(field)
        if inner is None:
            continue
        for key, item in value.items() if isinstance(value, dict) else enumerate(value):
            if _kind(item) != inner:
                return f"field {field}[{key!r}] is {_kind(item)}, not {inner}"
    return None


def _series_problem(state: dict[str, Any], numbers: list[str]) -> str | None:
    """What is wrong between the trial counter and the series (None: nothing)."""
    trial, trials = state["agent"]["trial"], state["run"]["trials"]
    if not 0 <= trial <= trials:
        return f"field agent.trial is {trial}, outside 0..run.trials ({trials})"
    if numbers != [str(k) for k in range(1, trial + 1)]:
        return (
            f"field agent.trial is {trial}, but trials.csv holds {len(numbers)} rows "
            f"(it must hold trials 1..{trial}, in order)"
        )
    if state["agent"]["iteration"] < 0:
        return f"field agent.iteration is {state['agent']['iteration']}, below 0"
    return None


def latest_checkpoint(
    root: str | Path, *, warn: Callable[[str], None] | None = None
) -> Checkpoint | None:
    """The newest checkpoint of a run that passes its checks, or None if there is none.

    Each damaged checkpoint met on the way is reported through ``warn`` in one
    line, and the one before it is tried; one that is whole but does not hold
    together (edited by hand) raises InputError.
    """
    root = Path(root)
    if (root / "manifest.json").is_file():  # the path names a checkpoint itself
        return read_checkpoint(root)
    for folder in reversed(checkpoint_folders(root)):
        try:
            return read_checkpoint(folder)
        except DamagedCheckpointError as exc:
            if warn is not None:
                warn(f"{exc}; trying the previous checkpoint")
    return None
