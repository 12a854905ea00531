"""Recorded trial series: a change to the code that is not meant to move a number moves none.

``tests/data/series/<method>-<seed>/`` holds the ``trials.csv`` and the memory
(``ltm.nt``) of an 80-trial run of each of the paper's methods on seeds 0-2,
recorded before the loop was moved behind the ``World`` interface (commit
8e5ce05). Every later run of the same method and seed, with the settings of
that time (:func:`legacy`: prospection until empty, containment on the FIFO,
effects within 0.01, live goal confidence, the torch training kernel), must write
the same bytes of
``trials.csv`` and an isomorphic memory graph.

``lifelong-0`` holds the same for the lifelong method, with today's mechanisms and
the torch kernel (:func:`portable`), over 200 trials (long enough for its measured
links to change a choice, and for its returns to choose), recorded when its mechanisms
last changed (``confidence``: a P-Node's confidence misses only the antipoints its class
predicted inside): a refactor of its plug-in moves none of its numbers either.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from rdflib import Graph
from rdflib.compare import graph_diff, isomorphic, to_isomorphic

from emdb_kg.config import PAPER_METHODS, MethodConfig, load_config, preset
from emdb_kg.runs.experiments import run_one, write_trials

SERIES = Path(__file__).parent / "data" / "series"
TRIALS = 80
LIFELONG_TRIALS = 200


def legacy(config: MethodConfig) -> MethodConfig:
    """``config`` with the mechanisms' settings before they followed the reference."""
    prospection = config.prospection
    return config.replace(
        prospection=dataclasses.replace(
            prospection,
            schedule="until-empty",
            discards=False,
            goal_confidence="live",
            containment=dataclasses.replace(prospection.containment, stored_points=False),
        ),
        external_effectance=dataclasses.replace(config.external_effectance, tolerance=0.01),
        perception=dataclasses.replace(config.perception, kernel="reference"),
    )


@pytest.mark.parametrize(
    "seed", [0, *(pytest.param(s, marks=pytest.mark.slow) for s in (1, 2))]
)  # seeds 1 and 2 in make test-slow: the default suite stays within its minutes
@pytest.mark.parametrize("method", PAPER_METHODS)
def test_recorded_series_is_reproduced(method: str, seed: int, tmp_path: Path) -> None:
    """The run writes the recorded trials.csv byte for byte and an isomorphic memory."""
    recorded = SERIES / f"{method}-{seed}"
    result = run_one(legacy(preset(method)), seed, trials=TRIALS)
    trials = write_trials(result.trials, tmp_path / "trials.csv")
    assert trials.read_bytes() == (recorded / "trials.csv").read_bytes()
    expected = Graph().parse(recorded / "ltm.nt", format="nt")
    got = Graph().parse(result.memory.save(tmp_path / "ltm.nt"), format="nt")
    if not isomorphic(expected, got):
        _, only_expected, only_got = graph_diff(to_isomorphic(expected), to_isomorphic(got))
        missing = sorted(map(str, only_expected))[:5]
        extra = sorted(map(str, only_got))[:5]
        pytest.fail(f"memory differs: missing {missing}, extra {extra}")


def portable(config: MethodConfig) -> MethodConfig:
    """``config`` trained by the torch kernel, whose bits do not depend on the CPU."""
    return config.replace(perception=dataclasses.replace(config.perception, kernel="reference"))


def test_recorded_lifelong_series_is_reproduced(tmp_path: Path) -> None:
    """The lifelong run writes its recorded trials.csv byte for byte and an isomorphic memory
    (values, retirements and all)."""
    recorded = SERIES / "lifelong-0"
    result = run_one(portable(preset("lifelong")), 0, trials=LIFELONG_TRIALS)
    trials = write_trials(result.trials, tmp_path / "trials.csv")
    assert trials.read_bytes() == (recorded / "trials.csv").read_bytes()
    expected = Graph().parse(recorded / "ltm.nt", format="nt")
    got = Graph().parse(result.memory.save(tmp_path / "ltm.nt"), format="nt")
    assert isomorphic(expected, got)


@pytest.mark.parametrize("method", PAPER_METHODS)
def test_the_benchmarks_earlier_config_is_the_recorded_one(method: str) -> None:
    """bench/earlier.toml, which times the refactor alone, is exactly these settings."""
    earlier = Path(__file__).parent.parent / "bench" / "earlier.toml"
    assert load_config(earlier, base=method) == legacy(preset(method))
