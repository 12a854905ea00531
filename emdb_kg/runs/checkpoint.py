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

It is written into a hidden temporary folder that is renamed into place only
when complete, so a crash never leaves a half-written checkpoint under a real
name; a damaged one (a file missing, truncated or altered) fails its manifest
check and the previous one is used instead.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from emdb_kg.errors import InputError

__all__ = [
    "Checkpoint",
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


def _fsync(path: Path) -> None:
    with path.open("rb") as handle:
        os.fsync(handle.fileno())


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

    ``write_memory`` and ``write_trials`` write their files to the path given.
    Older checkpoints beyond the newest ``keep`` are removed afterwards.
    """
    base = Path(root) / "checkpoints"
    base.mkdir(parents=True, exist_ok=True)
    final = base / f"trial-{trial:06d}"
    tmp = base / f".tmp-{final.name}-{os.getpid()}-{secrets.token_hex(4)}"  # this process's own
    tmp.mkdir()
    try:
        write_memory(tmp / "ltm.nt")
        torch.save(bank_state, tmp / "bank.pt")
        (tmp / "state.json").write_text(json.dumps(state, indent=1), encoding="utf-8")
        write_trials(tmp / "trials.csv")
        manifest = {
            "format": FORMAT,
            "trial": trial,
            "files": {
                name: {"bytes": (tmp / name).stat().st_size, "sha256": _digest(tmp / name)}
                for name in FILES
            },
        }
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1), encoding="utf-8")
        for name in (*FILES, "manifest.json"):
            _fsync(tmp / name)
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for old in checkpoint_folders(root)[:-keep] if keep > 0 else []:
        shutil.rmtree(old, ignore_errors=True)
    return final


def checkpoint_folders(root: str | Path) -> list[Path]:
    """The checkpoint folders of a run, oldest first (temporary folders excluded)."""
    base = Path(root) / "checkpoints"
    if not base.is_dir():
        return []
    return sorted(p for p in base.iterdir() if p.is_dir() and p.name.startswith("trial-"))


def read_checkpoint(folder: str | Path) -> Checkpoint:
    """Read and verify one checkpoint; a damaged one raises InputError saying what is wrong."""
    path = Path(folder)
    try:
        manifest = json.loads((path / "manifest.json").read_text(encoding="utf-8"))
        files = manifest["files"]
        if manifest.get("format") != FORMAT:
            raise InputError(f"checkpoint {path.name}: unknown format {manifest.get('format')!r}")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"checkpoint {path.name}: unreadable manifest ({exc})") from exc
    for name in FILES:
        entry = files.get(name) if isinstance(files, dict) else None
        target = path / name
        if not isinstance(entry, dict) or not target.is_file():
            raise InputError(f"checkpoint {path.name}: {name} is missing")
        if target.stat().st_size != entry.get("bytes") or _digest(target) != entry.get("sha256"):
            raise InputError(f"checkpoint {path.name}: {name} is damaged (checksum mismatch)")
    try:
        state = json.loads((path / "state.json").read_text(encoding="utf-8"))
        bank = torch.load(path / "bank.pt", weights_only=True)
    except Exception as exc:  # a verified file that still does not parse
        raise InputError(f"checkpoint {path.name}: cannot be read ({exc})") from exc
    return Checkpoint(path, state, bank)


def latest_checkpoint(
    root: str | Path, *, warn: Callable[[str], None] | None = None
) -> Checkpoint | None:
    """The newest checkpoint of a run that passes its checks, or None if there is none.

    Each damaged checkpoint met on the way is reported through ``warn`` in one
    line, and the one before it is tried.
    """
    root = Path(root)
    if (root / "manifest.json").is_file():  # the path names a checkpoint itself
        return read_checkpoint(root)
    for folder in reversed(checkpoint_folders(root)):
        try:
            return read_checkpoint(folder)
        except InputError as exc:
            if warn is not None:
                warn(f"{exc}; trying the previous checkpoint")
    return None
