"""Runs of the e-MDB loop: one method, one seed, one world, from start to end.

The paper (section 4) runs each method 10 times for 750 trials of at most 20
iterations in the fruit shop and reports the iterations per trial.
:func:`run_one` is one such run, in any registered world
(:mod:`emdb_kg.runs.worlds`) or a World object; :func:`write_run` stores it as
``ltm.ttl`` (the memory) and ``trials.csv``
(``trial,phase,iterations,success,optimal_steps``).

Every run has an identity, ``<method>-<seed>-<8 hex>``
(:func:`~emdb_kg.runs.ownership.new_run_id`), that its checkpoints and
``run.json`` record and that a resume keeps.

A run folder never shows an earlier run's files as this one's: a run started
into it first writes a ``run.json`` that says ``"status": "running"``, then
removes the earlier memory, series, ``FAILED`` and checkpoints; ``run.json``
says ``"complete"`` only once the memory and the series are written. Every
file goes through :mod:`emdb_kg.durable` (atomic, durable, one line on a disk
error).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar, get_type_hints

from emdb_kg import durable
from emdb_kg.config import MethodConfig
from emdb_kg.errors import ConfigError, InputError
from emdb_kg.loop.agent import Agent, TrialRecord
from emdb_kg.loop.world import World
from emdb_kg.memory import LongTermMemory
from emdb_kg.perception import ClassifierBank
from emdb_kg.runs.checkpoint import KEEP, Checkpoint, latest_checkpoint, write_checkpoint
from emdb_kg.runs.ownership import new_run_id
from emdb_kg.runs.worlds import import_modules, make_world

__all__ = [
    "DEFAULT_WORLD",
    "RunResult",
    "agent_at",
    "config_from_dict",
    "read_run_seconds",
    "read_trials",
    "resume_run",
    "run_is_written",
    "run_one",
    "write_run",
    "write_trials",
]

_D = TypeVar("_D")

TRIAL_COLUMNS = ("trial", "phase", "iterations", "success", "optimal_steps")
DEFAULT_WORLD = "fruit-shop"
"""The world a run lives in unless told otherwise: the paper's task."""


@dataclass(frozen=True)
class RunResult:
    """One run: its method, seed, per-trial series, final memory and wall time."""

    method: str
    seed: int
    trials: list[TrialRecord]
    memory: LongTermMemory
    seconds: float
    iterations: int
    bank: ClassifierBank | None = None
    """The perceptual classes at the end (what the goals' and P-Nodes' classes hold)."""
    identity: str | None = None
    """The run's identity, ``<method>-<seed>-<8 hex>`` (None: a run of an older version)."""


@dataclass(frozen=True)
class WorldSpec:
    """How to build a run's world again: its registered name, options and modules."""

    name: str
    options: dict[str, str]
    modules: tuple[str, ...]

    def build(self, trials: int) -> World:
        """Import the modules, then build the world by name."""
        import_modules(self.modules)
        return make_world(self.name, trials=trials, options=self.options)


def run_one(
    config: MethodConfig,
    seed: int,
    *,
    trials: int = 750,
    world: str | World = DEFAULT_WORLD,
    world_options: dict[str, str] | None = None,
    world_modules: tuple[str, ...] = (),
    run_id: str | None = None,
    progress: Callable[[TrialRecord], None] | None = None,
    ltm: LongTermMemory | None = None,
    folder: str | Path | None = None,
    checkpoint_every: int = 0,
    keep_checkpoints: int = KEEP,
    from_memory: str | Path | None = None,
    stop: Callable[[TrialRecord], bool] | None = None,
    identity: str | None = None,
) -> RunResult:
    """Run one method for one seed in a world; the same seed gives the same run.

    ``world`` is a registered world's name (built with ``world_options`` after
    importing ``world_modules``; see :mod:`emdb_kg.runs.worlds`) or a World
    object. With ``folder`` and ``checkpoint_every``, a checkpoint is written
    there every that many trials and at the end, the newest ``keep_checkpoints``
    kept (0: all; see :mod:`emdb_kg.runs.checkpoint`); a world given as an object must then be
    given again to :func:`resume_run`. With ``from_memory`` (a checkpoint or a
    run folder), the run starts from that run's memory and classifiers instead
    of an empty memory. With ``stop``, the run ends after the first trial for
    which ``stop(record)`` holds (a budget of environment steps spent, say),
    ``trials`` being then the most it may last. ``identity`` is the run's identity
    (a new one by default; see :mod:`emdb_kg.runs.ownership`); ``run_id`` names the
    memory's instances (``<method>-<seed>`` by default). A caller that gives
    ``folder`` owns it: :class:`~emdb_kg.runs.ownership.RunLock` keeps others out.
    """
    if trials < 1:
        raise ConfigError(f"a run needs at least one trial, not {trials}")
    spec = None
    if isinstance(world, str):
        spec = WorldSpec(world, dict(world_options or {}), tuple(world_modules))
        world = spec.build(trials)
    earlier = None
    if from_memory is not None:
        earlier = latest_checkpoint(from_memory, warn=_warn)
        if earlier is None:
            raise InputError(f"no usable checkpoint in {from_memory}")
        _check_fits(earlier.state["agent"], world, from_memory)
        ltm = _load_memory(earlier, ltm, run_id=str(earlier.state["agent"]["run_id"]))
    agent = Agent(config, world, seed=seed, ltm=ltm, run_id=run_id or f"{config.name}-{seed}")
    if earlier is not None:
        agent.adopt_memory(earlier.bank, iteration=int(earlier.state["agent"]["iteration"]))
    identity = identity or new_run_id(config.name, seed)
    if folder is not None:
        facts = {"id": identity, "method": config.name, "seed": seed, "trials": trials}
        _start_folder(Path(folder), facts)
    return _run(
        agent, trials, spec, identity, progress, folder, checkpoint_every, keep_checkpoints, stop
    )


def _start_folder(folder: Path, facts: dict[str, Any]) -> None:
    """Make ``folder`` this run's: ``run.json`` says running, the earlier run's files go."""
    durable.make_folder(folder)
    durable.remove_leftovers(folder)
    durable.remove_leftovers(folder / "checkpoints")
    durable.write_text(folder / "run.json", _facts_text({**facts, "status": "running"}))
    for name in ("FAILED", "ltm.ttl", "trials.csv", "checkpoints"):
        durable.remove(folder / name)


def _facts_text(facts: dict[str, Any]) -> str:
    return json.dumps(facts, indent=1) + "\n"


def _check_fits(state: dict[str, Any], world: World, source: str | Path) -> None:
    """Refuse a memory learned in a world that perceived or acted otherwise than ``world``."""
    for key, names, verb in (
        ("perception", world.perception_names, "perceives"),
        ("policies", world.policy_names, "acts with"),
    ):
        theirs = state.get(key)
        if theirs is not None and list(theirs) != list(names):
            raise InputError(
                f"the memory in {source} comes from a world that {verb} {', '.join(theirs)}; "
                f"this one {verb} {', '.join(names)} (give both the same perception and policies)"
            )


def resume_run(
    folder: str | Path,
    *,
    progress: Callable[[TrialRecord], None] | None = None,
    checkpoint_every: int = 0,
    keep_checkpoints: int = KEEP,
    open_memory: Callable[[str, str], LongTermMemory] | None = None,
    world: World | None = None,
    world_modules: Sequence[str] = (),
    warn: Callable[[str], None] | None = None,
) -> RunResult:
    """Continue the run whose checkpoints are in ``folder`` from its newest good checkpoint.

    The remaining trials are exactly those an uninterrupted run would have had, and
    the run keeps its identity. ``open_memory(run_id, identity)`` opens the memory
    to continue in (a memory on another store, emptied and given the checkpoint's
    graph), from the namespace of the run's instances and the run's identity (which
    names its graph on a shared store); by default the run goes on in an embedded
    memory. ``world`` is needed only when the run's world was given as an object. The
    modules the checkpoint's world needs are imported only if ``world_modules``
    names them (a checkpoint is data: it never chooses code to run). A run that
    is complete already is read back, and nothing is written.
    """
    checkpoint = latest_checkpoint(folder, warn=warn or _warn)
    if checkpoint is None:
        raise InputError(f"no usable checkpoint in {folder}")
    state = checkpoint.state["agent"]
    run = checkpoint.state["run"]
    config = config_from_dict(state["config"])
    trials = int(run["trials"])
    spec = None
    if run["world"] is not None:
        spec = WorldSpec(run["world"], dict(run["world_options"]), tuple(run["world_modules"]))
    if world is None:
        if spec is None:
            raise InputError(f"the run in {folder} lived in a world given as an object: pass it")
        unnamed = [m for m in spec.modules if m not in world_modules]
        if unnamed:
            raise InputError(
                f"the run in {folder} needs the world modules {', '.join(unnamed)}; "
                "a checkpoint never imports code: name them again with --world-module"
            )
        world = spec.build(trials)
    identity = str(run.get("id") or new_run_id(config.name, int(state["seed"])))
    namespace = str(state["run_id"])
    target = None if open_memory is None else open_memory(namespace, identity)
    agent = agent_at(checkpoint, world, target)
    agent.records = read_trials(checkpoint.trials_file)
    run_folder = Path(folder)
    if (run_folder / "manifest.json").is_file():  # given a checkpoint: its run is two levels up
        run_folder = run_folder.parent.parent
    durable.remove_leftovers(run_folder)
    durable.remove_leftovers(run_folder / "checkpoints")
    if agent.trial >= trials:  # complete: read back, write nothing
        return _run(agent, trials, spec, identity, progress, None, 0, keep_checkpoints)
    return _run(
        agent, trials, spec, identity, progress, run_folder, checkpoint_every, keep_checkpoints
    )


def _warn(message: str) -> None:
    print(f"emdb-kg: warning: {message}", file=sys.stderr)


def agent_at(checkpoint: Checkpoint, world: World, target: LongTermMemory | None = None) -> Agent:
    """The agent of a checkpoint, as it was then, in ``world``: its memory (a new embedded
    one, or ``target``, emptied first), its bank and its state. :func:`resume` goes on
    from it; a probe reads it without stepping the world."""
    state = checkpoint.state["agent"]
    memory = _load_memory(checkpoint, target, run_id=str(state["run_id"]))
    agent = Agent(config_from_dict(state["config"]), world, seed=int(state["seed"]), ltm=memory)
    try:
        agent.load_state_dict(state, checkpoint.bank)
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError) as exc:
        raise InputError(
            f"checkpoint {checkpoint.folder.name}: its state does not load "
            f"({type(exc).__name__}: {exc})"
        ) from exc
    return agent


def _load_memory(
    checkpoint: Checkpoint, target: LongTermMemory | None, *, run_id: str
) -> LongTermMemory:
    """The checkpoint's graph in a memory: a new embedded one, or ``target`` (emptied first)."""
    if target is None:
        return LongTermMemory.load(checkpoint.memory_file, run_id=run_id)
    target.replace_with(LongTermMemory.load(checkpoint.memory_file, backend="memory").graph)
    return target


def _run(
    agent: Agent,
    trials: int,
    spec: WorldSpec | None,
    identity: str,
    progress: Callable[[TrialRecord], None] | None,
    folder: str | Path | None,
    checkpoint_every: int,
    keep_checkpoints: int,
    stop: Callable[[TrialRecord], bool] | None = None,
) -> RunResult:
    run = {
        "id": identity,
        "trials": trials,
        "world": None if spec is None else spec.name,
        "world_options": {} if spec is None else spec.options,
        "world_modules": [] if spec is None else list(spec.modules),
    }

    def checkpoint(a: Agent) -> None:
        assert folder is not None
        write_checkpoint(
            folder,
            trial=a.trial,
            write_memory=a.ltm.save,
            bank_state=a.bank.state_dict(),
            state={"run": run, "agent": a.state_dict()},
            write_trials=lambda path: write_trials(a.records, path),
            keep=keep_checkpoints,
        )

    def report(record: TrialRecord) -> None:
        if progress is not None:
            progress(record)
        if stop is not None and stop(record):
            raise _StopRun

    keeping = folder is not None and checkpoint_every > 0
    start = time.perf_counter()
    done = len(agent.records)
    try:
        records = agent.run(
            trials,
            progress=report,
            checkpoint=checkpoint if keeping else None,
            checkpoint_every=checkpoint_every,
        )
    except _StopRun:  # what agent.run does after its last trial
        agent.finish()
        if keeping:
            checkpoint(agent)
        records = agent.records
    seconds = time.perf_counter() - start
    if done:
        seconds = float("nan")  # a resumed run's wall time covers only its second part
    return RunResult(
        agent.config.name,
        agent.seed,
        records,
        agent.ltm,
        seconds,
        agent.iteration,
        agent.bank,
        identity,
    )


class _StopRun(Exception):  # noqa: N818 - a signal to stop, not an error
    """Ends a run from its progress hook when its ``stop`` condition holds."""


def write_trials(records: Sequence[TrialRecord], path: str | Path) -> Path:
    """Write trial records as CSV (``trial,phase,iterations,success,optimal_steps``)."""
    return durable.write_text(path, _trials_text(records))


def _trials_text(records: Sequence[TrialRecord]) -> str:
    buffer = io.StringIO(newline="")
    writer = csv.writer(buffer)
    writer.writerow(TRIAL_COLUMNS)
    for r in records:
        optimum = "" if r.optimal_steps is None else r.optimal_steps
        writer.writerow([r.trial, r.phase, r.iterations, int(r.success), optimum])
    return buffer.getvalue()


def write_run(result: RunResult, folder: str | Path) -> Path:
    """Write ``ltm.ttl``, ``trials.csv`` and ``run.json`` (the run's identity, method, seed,
    length, iterations, its own wall time, null when unknown, and ``"status":
    "complete"``) of a run into ``folder``; ``run.json`` says ``"running"`` until the
    other two are written."""
    out = durable.make_folder(folder)
    facts: dict[str, Any] = {
        "id": result.identity,
        "method": result.method,
        "seed": result.seed,
        "trials": len(result.trials),
    }
    if _read_facts(out).get("status") != "running":
        durable.write_text(out / "run.json", _facts_text({**facts, "status": "running"}))
    result.memory.save(out / "ltm.ttl")
    write_trials(result.trials, out / "trials.csv")
    seconds = None if result.seconds != result.seconds else round(result.seconds, 3)  # nan
    facts.update(iterations=result.iterations, seconds=seconds, status="complete")
    durable.write_text(out / "run.json", _facts_text(facts))
    return out


def run_is_written(result: RunResult, folder: str | Path) -> bool:
    """Whether ``folder`` holds ``result`` written completely already (its series, its
    memory and a ``run.json`` of the same run that is not ``running``)."""
    out = Path(folder)
    facts = _read_facts(out)
    same = (facts.get("method"), facts.get("seed"), facts.get("trials")) == (
        result.method,
        result.seed,
        len(result.trials),
    )
    try:
        series = (out / "trials.csv").read_bytes()
    except OSError:
        return False
    return (
        same
        and facts.get("status", "complete") == "complete"
        and series == _trials_text(result.trials).encode("utf-8")
        and (out / "ltm.ttl").is_file()
    )


def _read_facts(folder: Path) -> dict[str, Any]:
    """``run.json`` of ``folder`` ({} when it is missing or unreadable)."""
    try:
        facts = json.loads((folder / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return facts if isinstance(facts, dict) else {}


def read_run_seconds(folder: str | Path) -> float | None:
    """The wall time ``run.json`` recorded for a run folder (None when it is not known)."""
    try:
        seconds = json.loads((Path(folder) / "run.json").read_text(encoding="utf-8"))["seconds"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return float(seconds) if isinstance(seconds, int | float) else None


def config_from_dict(data: dict[str, Any]) -> MethodConfig:
    """Rebuild a MethodConfig from ``dataclasses.asdict`` output read back from JSON."""
    try:
        return _dataclass_from_dict(MethodConfig, data)
    except (TypeError, ValueError, KeyError, AttributeError) as exc:
        raise InputError(
            f"the checkpoint's configuration does not fit this version: {exc}"
        ) from exc


def _dataclass_from_dict(cls: type[_D], data: dict[str, Any]) -> _D:
    """``cls`` from its ``asdict`` form: nested dataclasses rebuilt, lists back to tuples."""
    hints = get_type_hints(cls)
    values: dict[str, Any] = {}
    for key, value in data.items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            values[key] = _dataclass_from_dict(hint, value)  # type: ignore[arg-type]
        else:
            values[key] = tuple(value) if isinstance(value, list) else value
    return cls(**values)


def read_trials(path: str | Path) -> list[TrialRecord]:
    """Read a ``trials.csv`` written by :func:`write_run`; a malformed one is InputError."""
    with Path(path).open(newline="", encoding="utf-8") as handle:
        rows: Sequence[dict[str, str]] = list(csv.DictReader(handle))
    try:
        return [
            TrialRecord(
                int(row["trial"]),
                int(row["phase"]),
                int(row["iterations"]),
                row["success"] == "1",
                int(row["optimal_steps"]) if row["optimal_steps"] else None,
            )
            for row in rows
        ]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{path} is not a series of trials ({type(exc).__name__}: {exc})") from exc
