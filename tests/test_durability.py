"""Disk faults: every write of a run is atomic and durable, every failure is one line.

The crash-point tests enumerate the I/O operations (write, fsync, rename, mkdir,
removal) of a short run and of its resume, through :data:`emdb_kg.durable.fault`,
and make the N-th one fail (an injected ``OSError(ENOSPC)``) or end the process
there (``os._exit`` in a child, marked slow), for every N. A full disk (a small
tmpfs) and a read-only disk (a read-only bind mount) are real where the tests run
as root and may mount.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from emdb_kg import durable
from emdb_kg.cli import main
from emdb_kg.errors import OutputError
from emdb_kg.memory import LongTermMemory
from emdb_kg.runs.checkpoint import checkpoint_folders, latest_checkpoint, read_checkpoint
from emdb_kg.runs.experiments import read_trials

TRIALS, EVERY = 2, 1
_FIRST, _LAST = f"trial-{EVERY:06d}", f"trial-{TRIALS:06d}"
RUN = [
    "run",
    "--trials",
    str(TRIALS),
    "--checkpoint-every",
    str(EVERY),
    "--seed",
    "3",
    "--curriculum",
    "classify",
]
Point = tuple[str, Path]


def _run(out: Path) -> int:
    return main([*RUN, "--out", str(out)])


def _folder(out: Path) -> Path:
    return out / "combined" / "seed-3"


def _points(action: Callable[[], object]) -> list[Point]:
    """The I/O points ``action`` passes, in order."""
    seen: list[Point] = []
    durable.fault = lambda op, path: seen.append((op, path))
    try:
        action()
    finally:
        durable.fault = None
    return seen


def _fail_at(n: int, action: Callable[[], int], code: int = errno.ENOSPC) -> int:
    """Run ``action`` with its ``n``-th I/O point failing (and only that one)."""
    count = 0

    def fault(_op: str, path: Path) -> None:
        nonlocal count
        count += 1
        if count == n:
            raise OSError(code, os.strerror(code), str(path))

    durable.fault = fault
    try:
        return action()
    finally:
        durable.fault = None


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Point]]:
    """The uninterrupted run, and the I/O points it passed."""
    out = tmp_path_factory.mktemp("reference")
    points = _points(lambda: _run(out))
    assert (_folder(out) / "run.json").is_file()
    return _folder(out), points


@pytest.fixture(scope="module")
def interrupted(
    tmp_path_factory: pytest.TempPathFactory, reference: tuple[Path, list[Point]]
) -> tuple[Path, list[Point]]:
    """A run stopped by a full disk at its last checkpoint, and the points its resume passes."""
    _, points = reference
    last = next(k for k, (op, path) in enumerate(points, 1) if op == "mkdir" and _LAST in path.name)
    out = tmp_path_factory.mktemp("interrupted")
    assert _fail_at(last, lambda: _run(out)) == 2
    scratch = tmp_path_factory.mktemp("scratch")
    shutil.copytree(out, scratch, dirs_exist_ok=True)
    resumed = _points(lambda: main(["run", "--resume", str(_folder(scratch))]))
    return out, resumed


def _assert_whole(folder: Path) -> None:
    """No file under a real name is half written: each parses, each checkpoint verifies."""
    if (folder / "run.json").exists():
        facts = json.loads((folder / "run.json").read_text())
        assert facts["status"] in ("running", "complete")
    if (folder / "trials.csv").exists():
        read_trials(folder / "trials.csv")
    if (folder / "ltm.ttl").exists():
        LongTermMemory.load(folder / "ltm.ttl")
    for checkpoint in checkpoint_folders(folder):
        read_checkpoint(checkpoint)


def _leftovers(out: Path) -> list[Path]:
    return [p for p in out.rglob(".tmp-*")]


def _recover(out: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Resume (or, with no checkpoint yet, start again) and expect success."""
    if not _folder(out).is_dir() or main(["run", "--resume", str(_folder(out))]) != 0:
        assert "no usable checkpoint" in capsys.readouterr().err or not _folder(out).is_dir()
        assert _run(out) == 0
    capsys.readouterr()


def _assert_same_run(folder: Path, reference: Path) -> None:
    assert (folder / "trials.csv").read_bytes() == (reference / "trials.csv").read_bytes()
    assert json.loads((folder / "run.json").read_text())["status"] == "complete"
    assert not (folder / "FAILED").exists()
    memory, expected = (set(LongTermMemory.load(f / "ltm.ttl").graph) for f in (folder, reference))
    assert memory == expected  # no blank nodes in a memory: equal sets are equal graphs


def _error_lines(capsys: pytest.CaptureFixture[str]) -> list[str]:
    return [line for line in capsys.readouterr().err.splitlines() if "emdb-kg:" in line]


# ------------------------------------------------------------------ the module


def test_a_write_goes_write_fsync_rename_fsync_folder(tmp_path: Path) -> None:
    """A file is written under this process's temp name, fsync-ed, renamed, and its folder
    fsync-ed after the rename."""
    target = tmp_path / "facts.json"
    points = _points(lambda: durable.write_text(target, "{}"))
    tmp = durable.temp_path(target)
    assert str(os.getpid()) in tmp.name and tmp.name.endswith(target.name)
    assert points == [("write", tmp), ("fsync", tmp), ("rename", target), ("fsync", tmp_path)]
    assert target.read_text() == "{}" and not _leftovers(tmp_path)


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EACCES])
def test_a_failed_write_keeps_the_old_file_and_is_one_line(tmp_path: Path, code: int) -> None:
    target = tmp_path / "table.md"
    target.write_text("old")

    def write() -> int:
        durable.write_text(target, "new")
        return 0

    for n in range(1, 5):
        with pytest.raises(OutputError) as caught:
            _fail_at(n, write, code)
        assert str(caught.value) == f"cannot write {target}: {os.strerror(code)}"
        if n < 4:  # the last point (the folder's fsync) comes after the rename
            assert target.read_text() == "old"
        assert not _leftovers(tmp_path)


def test_leftovers_of_dead_processes_go_and_live_ones_stay(
    reference: tuple[Path, list[Point]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Temp files and folders of gone processes (and the ``.tmp-trial-*`` folders of earlier
    versions) are removed at the next resume; a live process's are not touched."""
    folder = tmp_path / "run"
    shutil.copytree(reference[0], folder)
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    )
    dead_pid = int(dead.stdout)
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        stale = folder / "checkpoints" / f".tmp-trial-000050-{dead_pid}"
        stale.mkdir()
        (stale / "bank.pt").write_bytes(b"x" * 1000)
        host = durable.temp_path(folder / "x").name.split("-")[2]
        stale_file = folder / f".tmp-{dead_pid}-{host}-run.json"
        stale_file.write_text("{")
        kept = folder / "checkpoints" / f".tmp-{live.pid}-{host}-trial-000002"
        kept.mkdir()
        other_host = folder / f".tmp-{dead_pid}-00000000-trials.csv"
        other_host.write_text("")
        (folder / "trials.csv").unlink()  # so the resume has something to do
        assert main(["run", "--resume", str(folder)]) == 0
    finally:
        live.kill()
        live.wait()
    assert not stale.exists() and not stale_file.exists()
    assert kept.is_dir() and other_host.is_file()


def test_a_recheckpoint_never_deletes_the_old_one_first(
    reference: tuple[Path, list[Point]], tmp_path: Path
) -> None:
    """Resuming from an early checkpoint checkpoints a trial that has a good checkpoint
    already: if the new one cannot be put in place, the old one is still there."""
    folder = tmp_path / "run"
    shutil.copytree(reference[0], folder)
    early, newest = checkpoint_folders(folder)[-2:]
    real_rename, real_replace = os.rename, os.replace

    def refusing(real: Callable[[str, str], None]) -> Callable[[str, str], None]:
        def rename(src: str, dst: str) -> None:
            if Path(src).is_dir() and Path(dst).name.startswith("trial-"):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
            real(src, dst)

        return rename

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(os, "rename", refusing(real_rename))
        patch.setattr(os, "replace", refusing(real_replace))
        assert main(["run", "--resume", str(early)]) == 2
    assert read_checkpoint(newest).state["agent"]["trial"] == TRIALS


# ------------------------------------------------------------------ crash points

RUN_POINTS, RESUME_POINTS = 46, 28
"""The I/O points of the short run and of its resume from trial 2 (see ``reference``)."""


def test_the_crash_points_are_every_write_fsync_rename_and_mkdir(
    reference: tuple[Path, list[Point]], interrupted: tuple[Path, list[Point]]
) -> None:
    """The enumeration covers two checkpoints, the final files and a resume."""
    run, resume = reference[1], interrupted[1]
    assert (len(run), len(resume)) == (RUN_POINTS, RESUME_POINTS)
    assert {op for op, _ in run} == {"write", "fsync", "rename", "mkdir"}
    assert {op for op, _ in resume} == {"write", "fsync", "rename", "mkdir", "remove"}
    renamed = [path.name for op, path in run if op == "rename"]
    assert renamed == [
        "run.json",
        _FIRST,
        _LAST,
        "ltm.ttl",
        "trials.csv",
        "run.json",
    ]


def _after_a_failure(out: Path, capsys: pytest.CaptureFixture[str], reference: Path) -> None:
    """One line, nothing half written, FAILED where the folder is; then a resume (or a
    fresh start) gives the uninterrupted run."""
    errors = _error_lines(capsys)
    assert len(errors) == 1, errors
    assert errors[0].startswith("emdb-kg: error: cannot write ")
    assert errors[0].endswith(os.strerror(errno.ENOSPC))
    folder = _folder(out)
    assert not _leftovers(out)
    if folder.is_dir():
        _assert_whole(folder)
        assert (folder / "FAILED").is_file()
    _recover(out, capsys)
    _assert_same_run(folder, reference)


@pytest.mark.parametrize("n", range(1, RUN_POINTS + 1))
def test_a_run_failing_at_any_io_point_loses_nothing(
    n: int, reference: tuple[Path, list[Point]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    assert _fail_at(n, lambda: _run(tmp_path)) == 2
    _after_a_failure(tmp_path, capsys, reference[0])


@pytest.mark.parametrize("n", range(1, RESUME_POINTS + 1))
def test_a_resume_failing_at_any_io_point_loses_nothing(
    n: int,
    reference: tuple[Path, list[Point]],
    interrupted: tuple[Path, list[Point]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    shutil.copytree(interrupted[0], tmp_path, dirs_exist_ok=True)
    capsys.readouterr()
    assert _fail_at(n, lambda: main(["run", "--resume", str(_folder(tmp_path))])) == 2
    _after_a_failure(tmp_path, capsys, reference[0])


_CHILD = """
import os, sys
from emdb_kg import durable
from emdb_kg.cli import main
n, count = int(sys.argv[1]), 0
def fault(op, path):
    global count
    count += 1
    if count == n:
        os._exit(99)
durable.fault = fault
sys.exit(main(sys.argv[2:]))
"""


def _killed_at(n: int, *args: str) -> None:
    """Run ``emdb-kg ARGS`` in a child that ends (as by SIGKILL) at its ``n``-th I/O point."""
    child = subprocess.run(
        [sys.executable, "-c", _CHILD, str(n), *args], capture_output=True, text=True, timeout=120
    )
    assert child.returncode == 99, child.stderr[-2000:]


@pytest.mark.slow
@pytest.mark.parametrize("n", range(1, RUN_POINTS + 1))
def test_a_run_killed_at_any_io_point_loses_nothing(
    n: int, reference: tuple[Path, list[Point]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _killed_at(n, *RUN, "--out", str(tmp_path))
    if _folder(tmp_path).is_dir():
        _assert_whole(_folder(tmp_path))
    _recover(tmp_path, capsys)
    _assert_same_run(_folder(tmp_path), reference[0])
    assert not _leftovers(tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("n", range(1, RESUME_POINTS + 1))
def test_a_resume_killed_at_any_io_point_loses_nothing(
    n: int,
    reference: tuple[Path, list[Point]],
    interrupted: tuple[Path, list[Point]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    shutil.copytree(interrupted[0], tmp_path, dirs_exist_ok=True)
    _killed_at(n, "run", "--resume", str(_folder(tmp_path)))
    _assert_whole(_folder(tmp_path))
    _recover(tmp_path, capsys)
    _assert_same_run(_folder(tmp_path), reference[0])
    assert not _leftovers(tmp_path)


# ------------------------------------------------------------------ real disks


@pytest.fixture
def mount(tmp_path: Path) -> Iterator[Callable[..., Path]]:
    """``mount(*options, source=...)`` mounts on a new folder and returns it; skips where
    mounting is not allowed; everything is unmounted afterwards."""
    done: list[Path] = []

    def mount_(*options: str, source: str = "none") -> Path:
        target = tmp_path / f"mount-{len(done)}"
        target.mkdir()
        made = subprocess.run(["mount", *options, source, str(target)], capture_output=True)
        if made.returncode != 0:
            pytest.skip(f"cannot mount here: {made.stderr.decode().strip()}")
        done.append(target)
        return target

    yield mount_
    for target in reversed(done):
        subprocess.run(["umount", "-l", str(target)], check=False)


def _read_only(mount: Callable[..., Path], source: Path) -> Path:
    target = mount("--bind", source=str(source))
    made = subprocess.run(["mount", "-o", "remount,bind,ro", str(target)], capture_output=True)
    if made.returncode != 0:
        pytest.skip(f"cannot remount read-only: {made.stderr.decode().strip()}")
    return target


def _size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def test_a_full_disk_at_a_checkpoint_is_one_line_and_loses_nothing(
    reference: tuple[Path, list[Point]],
    mount: Callable[..., Path],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A real full disk (a tmpfs with room for the first checkpoint, not the second): one
    line naming the path, exit 2, the first checkpoint intact; with room again, the resume
    gives the uninterrupted run."""
    first, second = checkpoint_folders(reference[0])
    room = (_size(first) + _size(second) // 2) // 1024 + 64
    disk = mount("-t", "tmpfs", "-o", f"size={room}k", source="tmpfs")
    capsys.readouterr()
    assert _run(disk) == 2
    errors = _error_lines(capsys)
    assert len(errors) == 1 and str(disk) in errors[0], errors
    assert errors[0].endswith("No space left on device")
    checkpoint = latest_checkpoint(_folder(disk))
    assert checkpoint is not None and checkpoint.state["agent"]["trial"] == EVERY
    assert json.loads((_folder(disk) / "run.json").read_text())["status"] == "running"
    subprocess.run(["mount", "-o", "remount,size=64m", str(disk)], check=True)
    assert main(["run", "--resume", str(_folder(disk))]) == 0
    _assert_same_run(_folder(disk), reference[0])


def test_a_read_only_out_is_one_line_before_the_first_trial(
    mount: Callable[..., Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = tmp_path / "source"
    source.mkdir()
    disk = _read_only(mount, source)
    capsys.readouterr()
    assert _run(disk) == 2
    errors = _error_lines(capsys)
    assert errors == [f"emdb-kg: error: cannot write {disk}: Read-only file system"]
    assert "trial/s" not in capsys.readouterr().err  # refused before any trial


def test_resuming_an_archived_complete_run_reads_and_writes_nothing(
    reference: tuple[Path, list[Point]],
    mount: Callable[..., Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    source = tmp_path / "archive"
    shutil.copytree(reference[0], source / "run")
    before = sorted((p, p.stat().st_mtime_ns) for p in source.rglob("*"))
    disk = _read_only(mount, source)
    capsys.readouterr()
    assert main(["run", "--resume", str(disk / "run")]) == 0
    assert f"resumed {disk / 'run'}" in capsys.readouterr().out
    assert sorted((p, p.stat().st_mtime_ns) for p in source.rglob("*")) == before


def test_an_out_that_is_a_file_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "results"
    out.write_text("notes")
    assert _run(out) == 2
    errors = _error_lines(capsys)
    assert errors == [f"emdb-kg: error: cannot write {out}: it is a file, not a folder"]
    assert out.read_text() == "notes"


# ------------------------------------------------------------------ stale files, edits


def test_an_earlier_runs_files_never_pass_as_the_new_runs(
    reference: tuple[Path, list[Point]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A longer earlier run in the folder, then a new run that fails at its final write:
    nothing says complete, no earlier series or checkpoint is left; the resume finishes it."""
    assert (
        main(
            [
                "run",
                "--trials",
                "6",
                "--checkpoint-every",
                "3",
                "--seed",
                "3",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    folder = _folder(tmp_path)

    def fault(op: str, path: Path) -> None:
        if op == "rename" and path.name == "ltm.ttl":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    durable.fault = fault
    try:
        assert _run(tmp_path) == 2
    finally:
        durable.fault = None
    facts = json.loads((folder / "run.json").read_text())
    assert facts["status"] == "running" and facts["trials"] == TRIALS
    assert not (folder / "trials.csv").exists() and not (folder / "ltm.ttl").exists()
    assert [f.name for f in checkpoint_folders(folder)] == [_FIRST, _LAST]
    capsys.readouterr()
    assert main(["run", "--resume", str(folder)]) == 0
    _assert_same_run(folder, reference[0])


def _edit_state(checkpoint: Path, edit: Callable[[dict[str, object]], None]) -> None:
    """Change ``state.json`` by hand and give it a valid checksum again."""
    import hashlib

    state = json.loads((checkpoint / "state.json").read_text())
    edit(state)
    data = json.dumps(state, indent=1).encode()
    (checkpoint / "state.json").write_bytes(data)
    manifest = json.loads((checkpoint / "manifest.json").read_text())
    manifest["files"]["state.json"] = {
        "bytes": len(data),
        "sha256": hashlib.sha256(data).hexdigest(),
    }
    (checkpoint / "manifest.json").write_text(json.dumps(manifest))


def _set(part: str, key: str, value: object) -> Callable[[dict[str, object]], None]:
    def edit(state: dict[str, object]) -> None:
        section = state[part]
        assert isinstance(section, dict)
        if value is _DELETE:
            del section[key]
        else:
            section[key] = value

    return edit


_DELETE = object()


@pytest.mark.parametrize(
    ("edit", "says"),
    [
        (_set("agent", "trial", 1), "field agent.trial is 1, but trials.csv holds 2 rows"),
        (_set("agent", "seed", "x"), "field agent.seed is a string, not an integer"),
        (_set("agent", "iteration", True), "field agent.iteration is a boolean, not an integer"),
        (_set("run", "world_modules", 5), "field run.world_modules is an integer, not a list"),
        (_set("agent", "counts", {"a": "b"}), "field agent.counts['a'] is a string"),
        (_set("agent", "internal", _DELETE), "has no field agent.internal"),
    ],
)
def test_a_checkpoint_edited_with_valid_checksums_is_refused_naming_the_field(
    reference: tuple[Path, list[Point]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    edit: Callable[[dict[str, object]], None],
    says: str,
) -> None:
    folder = tmp_path / "run"
    shutil.copytree(reference[0], folder)
    (folder / "trials.csv").unlink()
    _edit_state(checkpoint_folders(folder)[-1], edit)
    capsys.readouterr()
    assert main(["run", "--resume", str(folder)]) == 2
    errors = _error_lines(capsys)
    assert len(errors) == 1 and says in errors[0] and _LAST in errors[0], errors
    assert not (folder / "trials.csv").exists()


def test_a_checkpoints_world_modules_are_imported_only_when_named(
    reference: tuple[Path, list[Point]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "run"
    shutil.copytree(reference[0], folder)
    _edit_state(checkpoint_folders(folder)[-1], _set("run", "world_modules", ["this"]))
    sys.modules.pop("this", None)
    capsys.readouterr()
    assert main(["run", "--resume", str(folder)]) == 2
    errors = _error_lines(capsys)
    assert len(errors) == 1 and "world modules this" in errors[0], errors
    assert "--world-module" in errors[0] and "this" not in sys.modules
    assert main(["run", "--resume", str(folder), "--world-module", "this"]) == 0
    assert "this" in sys.modules
