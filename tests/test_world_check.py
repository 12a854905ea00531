"""A world is checked at every reset and step: what breaks the World protocol stops the run.

A plain World (no Gymnasium behind it) that perceives NaN, inf or 7.0, perceives the wrong
number of values, reads a non-finite drive input or progress, or raises, stops the run
with one line naming the world, the trial, the iteration and the value: exit 2, ``FAILED``
in the run folder, the checkpoints before intact, and the bank as it was before the bad
step (no NaN in it). What a world raises, at import too, goes to the run folder's
``error.log``, not to the terminal. The faults are injected by the world itself.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from importlib.metadata import EntryPoint
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from emdb_kg import Mission, StepOutcome, TrialStart
from emdb_kg.cli import main
from emdb_kg.config import preset
from emdb_kg.errors import WorldError
from emdb_kg.loop.agent import Agent
from emdb_kg.runs import worlds
from emdb_kg.runs.checkpoint import latest_checkpoint, read_checkpoint

FAULT_TRIAL = 3
"""The trial in which the world goes wrong (two good checkpoints come before it)."""


class Lamp:
    """A plain World: press twice to light the lamp; ``fault`` goes wrong at ``at_step`` of
    trial :data:`FAULT_TRIAL` (step 0: its reset), after calling ``before_fault``."""

    name = "lamp"
    label = "A lamp"
    perception_names = ("light", "time")
    policy_names = ("press", "wait")
    missions = (Mission("light_on", "Lamp lit", terminal=True),)
    trial_length = 8

    def __init__(self, fault: str = "none", at_step: int = 1) -> None:
        self.fault = fault
        self.at_step = at_step
        self.before_fault: Callable[[], None] = lambda: None
        self.trial = 0
        self.steps = 0
        self.light = 0.0

    def seed(self, sequence: np.random.SeedSequence) -> None:
        self.rng = np.random.default_rng(sequence)

    def _seen(self) -> tuple[np.ndarray, dict[str, float], dict[str, float]]:
        perception = np.array([self.light, self.steps / self.trial_length])
        drives = {"light_on": self.light}
        progress = {"light_on": self.light}
        if self.trial == FAULT_TRIAL and self.steps == self.at_step:
            self.before_fault()
            if self.fault == "raise":
                raise ZeroDivisionError("the lamp divided by zero")
            value = {"nan": np.nan, "inf": np.inf, "seven": 7.0}.get(self.fault)
            if value is not None:
                perception[0] = value
            elif self.fault == "short":
                perception = perception[:1]
            elif self.fault == "drive-nan":
                drives["light_on"] = float("nan")
            elif self.fault == "progress-inf":
                progress["light_on"] = float("inf")
        return perception, drives, progress

    def reset(self, trial: int, *, missions: frozenset[str]) -> TrialStart:
        self.trial, self.steps, self.presses, self.light = trial, 0, 0, 0.0
        perception, drives, progress = self._seen()
        if self.fault == "gym-reset" and trial == FAULT_TRIAL:
            return (perception, {})  # type: ignore[return-value]  # what a Gymnasium env gives
        return TrialStart(perception, drives, progress=progress)

    def step(self, policy: int) -> StepOutcome:
        self.steps += 1
        self.presses += int(policy == 0 and self.rng.random() < 0.8)
        self.light = float(self.presses >= 2)
        perception, drives, progress = self._seen()
        return StepOutcome(perception, drives, terminal=self.light == 1.0, progress=progress)

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]

    def optimum(self) -> int:
        return 2


def make_lamp(arg: str | None = None, *, trials: int, fault: str = "none", step: str = "1") -> Lamp:
    """The lamp by its registered name, its fault from ``--world-option``."""
    if fault == "factory":
        raise ValueError("no lamp today")
    return Lamp(fault, int(step))


FAULTS = [
    ("nan", 1, "perception[0] ('light') = nan"),
    ("inf", 1, "perception[0] ('light') = inf"),
    ("seven", 1, "perception[0] ('light') = 7.0, not in [0, 1]"),
    ("short", 1, "a perception of shape (1,), not the (2,)"),
    ("drive-nan", 1, "drive input 'light_on' = nan, not a finite number"),
    ("progress-inf", 1, "progress 'light_on' = inf, not a finite number"),
    ("nan", 0, "perception[0] ('light') = nan"),
    ("gym-reset", 0, "a tuple, not a TrialStart or a StepOutcome"),
    ("raise", 1, "its step raised ZeroDivisionError: the lamp divided by zero"),
    ("raise", 0, "its reset raised ZeroDivisionError: the lamp divided by zero"),
]


def _where(step: int) -> str:
    if step == 0:
        return f"world 'lamp' at the reset of trial {FAULT_TRIAL}: "
    return f"world 'lamp' at trial {FAULT_TRIAL}, iteration "


def _arrays(state: object) -> Iterator[np.ndarray]:
    """Every tensor and number in a bank's state, as arrays."""
    if isinstance(state, dict):
        for value in state.values():
            yield from _arrays(value)
    elif isinstance(state, list | tuple):
        for value in state:
            yield from _arrays(value)
    elif isinstance(state, torch.Tensor):
        yield state.detach().cpu().numpy().copy()
    elif isinstance(state, int | float):
        yield np.array(state)


@pytest.mark.parametrize(("fault", "step", "said"), FAULTS)
def test_a_bad_world_stops_the_agent_before_the_bank(fault: str, step: int, said: str) -> None:
    """The agent raises WorldError at the bad step; the bank and the memory are as they were
    just before it, and no value in the bank is NaN."""
    world = Lamp(fault, step)
    agent = Agent(preset("combined"), world, seed=1)
    before: list[Any] = []
    world.before_fault = lambda: before.extend(
        [list(_arrays(agent.bank.state_dict())), len(agent.ltm)]
    )
    with pytest.raises(WorldError) as caught:
        agent.run(FAULT_TRIAL + 2)
    message = str(caught.value)
    assert message.startswith(_where(step)) and said in message, message
    assert "\n" not in message
    assert before, "the fault happened"
    after = list(_arrays(agent.bank.state_dict()))
    assert len(after) == len(before[0])
    assert all(np.array_equal(a, b) for a, b in zip(after, before[0], strict=True))
    assert all(np.isfinite(a).all() for a in after if a.dtype.kind == "f")
    assert len(agent.ltm) == before[1]


@pytest.fixture
def lamp_registered(monkeypatch: pytest.MonkeyPatch) -> dict[str, EntryPoint]:
    """``--world lamp`` names :func:`make_lamp`, as an installed package's entry point would;
    the registered worlds, to add more."""
    found = worlds._entry_points()
    found["lamp"] = EntryPoint("lamp", f"{__name__}:make_lamp", worlds.GROUP)
    monkeypatch.setattr(worlds, "_entry_points", lambda: found)
    return found


def _errors(err: str) -> list[str]:
    """The CLI's own lines on stderr (the progress bar writes there too)."""
    return [line for line in err.splitlines() if line.startswith("emdb-kg:")]


@pytest.mark.parametrize(("fault", "step", "said"), FAULTS)
@pytest.mark.usefixtures("lamp_registered")
def test_a_bad_world_fails_the_run_in_one_line(
    fault: str, step: int, said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``emdb-kg run`` in a bad world: one line, exit 2, FAILED, the checkpoints of the trials
    before intact and finite, no finished run's files; a raise's traceback in error.log."""
    out = tmp_path / "out"
    code = main(
        ["run", "--world", "lamp", "--world-option", f"fault={fault}", "--world-option",
         f"step={step}", "--trials", "6", "--checkpoint-every", "1", "--out", str(out)]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2, err
    lines = _errors(err)
    assert len(lines) == 1, err
    assert lines[0].startswith(f"emdb-kg: error: {_where(step)}") and said in lines[0]
    assert "Traceback" not in err
    folder = out / "combined" / "seed-0"
    assert (folder / "FAILED").is_file()
    assert not (folder / "ltm.ttl").exists()
    kept = latest_checkpoint(folder)
    assert kept is not None and kept.state["agent"]["trial"] == FAULT_TRIAL - 1
    read_checkpoint(kept.folder)
    bank = list(_arrays(kept.bank))
    assert all(np.isfinite(a).all() for a in bank if a.dtype.kind == "f")
    log = folder / "error.log"
    if fault == "raise":
        assert f"(its traceback: {log})" in lines[0]
        text = log.read_text(encoding="utf-8")
        assert "Traceback" in text and "ZeroDivisionError: the lamp divided by zero" in text
    else:
        assert not log.exists()


@pytest.mark.parametrize(
    ("how", "said"),
    [
        (["--world-module", "broken_lamp"], "world module 'broken_lamp' raised at import: "),
        (["--world", "broken"], "world 'broken' (broken_lamp:make) cannot be loaded: "),
    ],
)
def test_a_world_module_that_raises_at_import_fails_the_run(
    how: list[str],
    said: str,
    lamp_registered: dict[str, EntryPoint],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A ``--world-module``, or a registered world's module, whose code raises: one line
    naming the module and the error, exit 2, FAILED and error.log (with the traceback) in
    the run folder, nothing on the terminal."""
    modules = tmp_path / "modules"
    modules.mkdir()
    (modules / "broken_lamp.py").write_text('raise RuntimeError("no bulb in the lamp")\n')
    monkeypatch.syspath_prepend(str(modules))
    lamp_registered["broken"] = EntryPoint("broken", "broken_lamp:make", worlds.GROUP)
    out = tmp_path / "out"
    code = main(["run", *how, "--trials", "2", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    folder = out / "combined" / "seed-0"
    log = folder / "error.log"
    assert _errors(err) == [
        f"emdb-kg: error: {said}RuntimeError: no bulb in the lamp (its traceback: {log})"
    ], err
    assert "Traceback" not in err
    assert (folder / "FAILED").is_file()
    text = log.read_text(encoding="utf-8")
    assert "Traceback" in text and 'raise RuntimeError("no bulb in the lamp")' in text


@pytest.mark.usefixtures("lamp_registered")
def test_a_world_factory_that_raises_fails_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A registered world's factory that raises: one line, exit 2, its traceback in error.log."""
    out = tmp_path / "out"
    code = main(["run", "--world", "lamp", "--world-option", "fault=factory", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    log = out / "combined" / "seed-0" / "error.log"
    assert _errors(err) == [
        "emdb-kg: error: world 'lamp' raised as it was made: ValueError: no lamp today "
        f"(its traceback: {log})"
    ], err
    assert "ValueError: no lamp today" in log.read_text(encoding="utf-8")


@pytest.mark.usefixtures("lamp_registered")
def test_a_run_that_succeeds_clears_an_earlier_failure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run into the folder of one its world broke leaves neither FAILED nor error.log."""
    out = tmp_path / "out"
    command = ["run", "--world", "lamp", "--trials", "4", "--out", str(out)]
    assert main([*command, "--world-option", "fault=raise"]) == 2
    folder = out / "combined" / "seed-0"
    assert (folder / "error.log").is_file()
    assert main(command) == 0, capsys.readouterr().err
    assert not (folder / "FAILED").exists() and not (folder / "error.log").exists()
    assert (folder / "trials.csv").is_file()
