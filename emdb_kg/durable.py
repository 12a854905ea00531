"""Atomic, durable writes: a file or a folder appears under its name whole, or not at all.

Every file a run leaves (its memory, series, facts, tables, figures,
checkpoints, ``FAILED``) is written here, the one way that survives a crash
or a power cut: under a temporary name beside its target, flushed and
``fsync``-ed, renamed over the target, and then the folder itself is
``fsync``-ed so that the rename is on disk too. A temporary name is unique to
the process that owns it (``.tmp-<pid>-<host>-<name>``), so two processes
never write into each other's temporary files, and :func:`remove_leftovers`
removes only those of processes that are gone.

An ``OSError`` (a full disk, a read-only one, no permission) becomes an
:class:`~emdb_kg.errors.OutputError` naming the path and the cause in one line.

:data:`fault` is the seam for fault injection (as SQLite's test VFS is): when
set, it is called before every write, fsync, rename, mkdir and removal with
the operation's name and its path, and may raise there or end the process.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import socket
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import BinaryIO

from emdb_kg.errors import OutputError

__all__ = [
    "check_writable",
    "fault",
    "make_folder",
    "new_folder",
    "remove",
    "remove_leftovers",
    "temp_path",
    "write_bytes",
    "write_text",
    "writing",
    "written_at",
]

fault: Callable[[str, Path], None] | None = None
"""Called, when set, before each I/O operation with its name and path (tests only)."""

_HOST = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]
_TEMP = re.compile(r"^\.tmp-(\d+)-([0-9a-f]{8})-")
_EARLIER = re.compile(r"^\.tmp-trial-\d{6}-(\d+)$")
"""The temporary checkpoint folders of earlier versions (no host in their names)."""


def _at(operation: str, path: Path) -> None:
    if fault is not None:
        fault(operation, path)


@contextmanager
def _reported(path: Path) -> Iterator[None]:
    """Turn an OSError inside the block into one line naming ``path`` and the cause."""
    try:
        yield
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from exc


def temp_path(target: str | os.PathLike[str]) -> Path:
    """This process's temporary name for ``target``, beside it, ending as it ends."""
    path = Path(target)
    return path.with_name(f".tmp-{os.getpid()}-{_HOST}-{path.name}")


def _sync_folder(folder: Path) -> None:
    _at("fsync", folder)
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _publish(tmp: Path, target: Path) -> None:
    """Rename ``tmp`` (on disk already) to ``target``, then make the rename durable."""
    _at("rename", target)
    os.replace(tmp, target)
    _sync_folder(target.parent)


def _discard(tmp: Path) -> None:
    """Remove a temporary file or folder after a failure (what cannot go stays a leftover)."""
    if tmp.is_dir():
        shutil.rmtree(tmp, ignore_errors=True)
    else:
        with suppress(OSError):
            tmp.unlink(missing_ok=True)


@contextmanager
def writing(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """A file to write into; when the block ends, its content becomes ``path`` durably.

    If the block (or the disk) fails, ``path`` keeps what it held before. In
    a folder of :func:`new_folder` (temporary itself, published by its own
    rename) the file is written in place and ``fsync``-ed, with no rename.
    """
    target = Path(path)
    staged = bool(_TEMP.match(target.parent.name)) and _owner(target.parent.name) == os.getpid()
    tmp = target if staged else temp_path(target)
    with _reported(target):
        make_folder(target.parent)
        try:
            _at("write", tmp)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
            with os.fdopen(fd, "wb") as handle:
                yield handle
                handle.flush()
                _at("fsync", tmp)
                os.fsync(handle.fileno())
            if not staged:
                _publish(tmp, target)
        except BaseException:
            _discard(tmp)
            raise


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` as the whole content of ``path``, atomically and durably."""
    with writing(path) as handle:
        handle.write(data)
    return Path(path)


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) as the whole content of ``path``, atomically and durably."""
    return write_bytes(path, text.encode("utf-8"))


@contextmanager
def written_at(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path for a writer that wants a path (matplotlib's ``savefig``).

    What the writer leaves there becomes ``path`` durably when the block ends.
    The temporary name ends as ``path`` does, so a writer that reads the format
    from the suffix sees the right one.
    """
    target = Path(path)
    tmp = temp_path(target)
    with _reported(target):
        make_folder(target.parent)
        try:
            yield tmp
            _at("fsync", tmp)
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            _publish(tmp, target)
        except BaseException:
            _discard(tmp)
            raise


@contextmanager
def new_folder(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary folder to fill; when the block ends it becomes ``path``, which must
    not exist yet, in one rename.

    Fill it with :func:`write_bytes` and its kin (they write straight into it
    and ``fsync`` each file); the folder is ``fsync``-ed before the rename and
    its parent after.
    If the block fails, the temporary folder is removed and ``path`` never appears.
    """
    target = Path(path)
    tmp = temp_path(target)
    with _reported(target):
        make_folder(target.parent)
        if tmp.exists():  # a leftover of an earlier process with this pid
            _discard(tmp)
        try:
            _at("mkdir", tmp)
            tmp.mkdir()
            yield tmp
            _sync_folder(tmp)
            _at("rename", target)
            os.rename(tmp, target)  # never over an existing folder (a non-empty one refuses)
            _sync_folder(target.parent)
        except BaseException:
            _discard(tmp)
            raise


def make_folder(path: str | os.PathLike[str]) -> Path:
    """``path`` as a folder, made (with its parents) if missing; a file in the way is refused."""
    target = Path(path)
    if target.is_dir():
        return target
    if target.exists() or target.is_symlink():
        raise OutputError(f"cannot write {target}: it is a file, not a folder")
    make_folder(target.parent)
    with _reported(target):
        _at("mkdir", target)
        target.mkdir(exist_ok=True)
        _sync_folder(target.parent)
    return target


def check_writable(path: str | os.PathLike[str]) -> Path:
    """``path`` as a folder this process can write in (made if missing), or OutputError."""
    folder = make_folder(path)
    probe = temp_path(folder / "probe")
    with _reported(folder):
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600))
        probe.unlink()
    return folder


def remove(path: str | os.PathLike[str]) -> None:
    """Remove a file or a folder if it is there, durably.

    A folder is first renamed to a temporary name, so a removal cut short never
    leaves a half-emptied folder under its real name.
    """
    target = Path(path)
    if not target.exists() and not target.is_symlink():
        return
    with _reported(target):
        if target.is_dir() and not target.is_symlink():
            doomed = temp_path(target)
            _at("rename", doomed)
            os.rename(target, doomed)
            _sync_folder(target.parent)
            try:
                _at("remove", doomed)
                shutil.rmtree(doomed)
            except BaseException:
                shutil.rmtree(doomed, ignore_errors=True)
                raise
        else:
            _at("remove", target)
            target.unlink()
            _sync_folder(target.parent)


def remove_leftovers(folder: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files and folders in ``folder`` whose processes are gone.

    Those of live processes, and of other hosts (whose processes cannot be
    checked from here), are kept. Best effort: what cannot be removed stays.
    Returns what was removed.
    """
    try:
        entries = sorted(Path(folder).iterdir())
    except OSError:
        return []
    removed = []
    for entry in entries:
        owner = _owner(entry.name)
        if owner is None or _alive(owner):
            continue
        try:
            if entry.is_dir() and not entry.is_symlink():
                _at("remove", entry)
                shutil.rmtree(entry)
            else:
                _at("remove", entry)
                entry.unlink()
        except OSError:
            continue
        removed.append(entry)
    return removed


def _owner(name: str) -> int | None:
    """The pid of the process on this host that owns a temporary name (None: not ours)."""
    match = _TEMP.match(name)
    if match is not None:
        return int(match[1]) if match[2] == _HOST else None
    match = _EARLIER.match(name)
    return int(match[1]) if match is not None else None


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True
