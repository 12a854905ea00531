"""The emdb-kg command line, called in-process through main(argv)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from emdb_kg.cli import main, parse_binding
from emdb_kg.demo import build_demo_memory
from emdb_kg.errors import QueryError
from emdb_kg.memory import LongTermMemory


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    """A saved copy of the demo memory."""
    return build_demo_memory().save(tmp_path / "ltm.ttl")


def test_query_table_lists_goals(saved: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`query FILE goals` prints one table row per goal."""
    assert main(["query", str(saved), "goals"]) == 0
    out = capsys.readouterr().out
    assert "Fruit classified properly" in out
    assert "(3 rows)" in out


def test_query_json_with_binding(saved: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A prefixed-name binding selects the chain below that goal, printed as JSON."""
    code = main(
        ["query", str(saved), "subgoal_chain", "--bind", "root=mem:goal/G1", "--format", "json"]
    )
    assert code == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["label"] for r in rows} == {"Weighing scale activated", "Good fruit tested"}


def test_query_csv(saved: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """CSV output has a header and one line per row."""
    assert main(["query", str(saved), "goal_tree", "--format", "csv"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("child,parent,origin")
    assert len(lines) == 3


def test_validate_conforming_and_not(
    saved: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """validate exits 0 on a conforming memory and 1 with the report on a violating one."""
    assert main(["validate", str(saved)]) == 0
    bad = tmp_path / "bad.ttl"
    text = saved.read_text()
    bad.write_text(
        text + "\n<https://w3id.org/emdb-kg/memory/demo/goal/G1> "
        "<https://w3id.org/emdb-kg/ontology#subGoalOf> "
        "<https://w3id.org/emdb-kg/memory/demo/goal/G1> .\n"
    )
    capsys.readouterr()
    assert main(["validate", str(bad)]) == 1
    assert "A goal must not be a sub-goal of itself." in capsys.readouterr().out


def test_info_counts_nodes(saved: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """info prints the node counts by class."""
    assert main(["info", str(saved)]) == 0
    out = capsys.readouterr().out
    assert "emdb:Policy" in out and "8" in out


@pytest.mark.parametrize(
    ("argv_tail", "needle"),
    [
        (["goals"], "no such file"),
        (["no_such_query"], "unknown query"),
        (["SELECT ?x WHERE {"], "the query"),
        (["goals", "--bind", "novalue"], "name=value"),
        (["goals", "--bind", "x=<not closed"], "IRI"),
        (["goals", "--bind", "x=nope:thing"], "unknown prefix"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    saved: Path, argv_tail: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each kind of bad input gives exit code 2 and one clear line on stderr."""
    file = str(saved.with_name("absent.ttl")) if needle == "no such file" else str(saved)
    assert main(["query", file, *argv_tail]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("emdb-kg: error:")
    assert needle in err


def test_malformed_file_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A file that is not Turtle is reported in one line, and left as it was."""
    bad = tmp_path / "bad.ttl"
    bad.write_bytes(b"this is { not turtle")
    for command in ("query", "validate", "info"):
        argv = [command, str(bad)] + (["goals"] if command == "query" else [])
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "not valid turtle" in err
    assert bad.read_bytes() == b"this is { not turtle"


def test_parse_binding_kinds() -> None:
    """IRIs, prefixed names, numbers and strings become the right RDF terms."""
    ltm = LongTermMemory(run_id="demo")
    assert str(parse_binding("x=<http://a/b>", ltm)[1]) == "http://a/b"
    assert str(parse_binding("x=emdb:Goal", ltm)[1]) == "https://w3id.org/emdb-kg/ontology#Goal"
    assert parse_binding("n=3", ltm)[1].toPython() == 3  # type: ignore[union-attr]
    assert parse_binding("f=0.5", ltm)[1].toPython() == 0.5  # type: ignore[union-attr]
    assert str(parse_binding('s="a b"', ltm)[1]) == "a b"
    with pytest.raises(QueryError):
        parse_binding("1x=3", ltm)


@pytest.mark.parametrize(
    "value",
    [
        "emdb:Goal#",  # a second '#': no IRI holds one (found by test_hostile's strategy)
        "<relative/iri>",  # no scheme
        "<http://a/b c>",  # a character that ends an IRI
        "<http://a/b\\c>",
    ],
)
def test_parse_binding_refuses_an_iri_no_store_holds(value: str) -> None:
    """A bound IRI is checked as a store checks it, so the query never fails on it later."""
    ltm = LongTermMemory(run_id="demo")
    with pytest.raises(QueryError, match="not an IRI an Oxigraph store holds"):
        parse_binding(f"x={value}", ltm)


def test_python_dash_m_works(saved: Path) -> None:
    """`python -m emdb_kg` runs the same CLI in a fresh process, with no traceback on errors."""
    done = subprocess.run(
        [sys.executable, "-m", "emdb_kg", "query", str(saved), "nope"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert "unknown query" in done.stderr


def test_demo_writes_a_valid_memory(tmp_path: Path) -> None:
    """The demo command writes a memory that conforms to the shapes."""
    assert main(["demo", "--out", str(tmp_path)]) == 0
    assert LongTermMemory.load(tmp_path / "ltm.ttl").validate().conforms
