"""The long-term memory API over the oxigraph, memory and sparql backends."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from rdflib import RDFS, Graph, Literal, URIRef
from rdflib.compare import isomorphic

from emdb_kg.errors import ConfigError, InputError, QueryError, StoreError
from emdb_kg.memory import BACKENDS, LongTermMemory, StoreOptions, backends, register_backend
from emdb_kg.memory.resources import query_names
from emdb_kg.memory.vocab import EMDB
from tests.strategies import MemorySpec, build_memory, memory_specs, write_memory

_RUNS = itertools.count()
NO_BINDINGS = [name for name in query_names() if name != "subgoal_chain"]


@pytest.mark.parametrize("suffix", [".ttl", ".nt"])
@pytest.mark.parametrize("backend", ["oxigraph", "memory"])
@given(spec=memory_specs())
def test_save_then_load_is_isomorphic(
    spec: MemorySpec, backend: str, suffix: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """Saving a random memory and loading it back gives an isomorphic graph."""
    ltm = build_memory(spec, backend)
    path = tmp_path_factory.mktemp("save") / f"ltm{suffix}"
    ltm.save(path)
    again = LongTermMemory.load(path, backend=backend)
    assert again.run_id == ltm.run_id
    assert isomorphic(ltm.graph, again.graph)


@pytest.mark.server
@given(spec=memory_specs(max_goals=4))
def test_save_then_load_is_isomorphic_on_sparql(
    spec: MemorySpec, oxigraph_url: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """On a real Oxigraph server too, save then load gives an isomorphic graph."""
    run = f"iso{next(_RUNS)}"
    ltm = build_memory(spec, "sparql", endpoint=oxigraph_url, run_id=run)
    path = tmp_path_factory.mktemp("save") / "ltm.ttl"
    ltm.save(path)
    again = LongTermMemory.load(path, backend="sparql", endpoint=oxigraph_url, run_id=run + "b")
    assert isomorphic(ltm.graph, again.graph)


@given(spec=memory_specs())
def test_named_queries_agree_between_backends(spec: MemorySpec) -> None:
    """Every named query gives the same rows on the oxigraph and memory backends."""
    ox, mem = build_memory(spec, "oxigraph"), build_memory(spec, "memory")
    for name in NO_BINDINGS:
        assert ox.query(name).rows == mem.query(name).rows, name
    for goal in ox.graph.subjects(None, EMDB.Goal):
        assert isinstance(goal, URIRef)
        a = ox.query("subgoal_chain", root=goal)
        b = mem.query("subgoal_chain", root=goal)
        assert a.rows == b.rows


def test_subgoal_chain_is_transitive() -> None:
    """subgoal_chain returns every goal below the root, through any number of links."""
    ltm = LongTermMemory("oxigraph")
    goals = [ltm.add_goal(f"G{i}", label=f"g{i}", origin="top-down") for i in range(5)]
    for child, parent in zip(goals[1:], goals[:-1], strict=True):
        ltm.add_subgoal_link(child, parent, origin="top-down")
    below = {row["goal"] for row in ltm.query("subgoal_chain", root=goals[0]).dicts()}
    assert below == set(goals[1:])
    assert ltm.query("subgoal_chain", root=goals[4]).rows == []


def test_binding_a_literal_cannot_change_the_query() -> None:
    """A value that looks like SPARQL is bound as a literal and matches nothing."""
    ltm = LongTermMemory("oxigraph")
    ltm.add_goal("G1", label="g", origin="mission")
    hostile = "x> . ?goal ?p ?o } #"
    assert ltm.query("subgoal_chain", root=hostile).rows == []
    assert ltm.query("subgoal_chain", root=Literal(hostile)).rows == []


@pytest.mark.parametrize("backend", ["oxigraph", "memory"])
def test_containment_is_updated_in_place(backend: str) -> None:
    """Setting a containment twice keeps one node with the newest score and support."""
    ltm = LongTermMemory(backend)
    a = ltm.add_pnode("P1")
    b = ltm.add_goal("G1", label="g", origin="mission")
    first = ltm.set_containment(subset=a, superset=b, score=0.5, support=3)
    second = ltm.set_containment(subset=a, superset=b, score=0.95, support=7)
    assert first == second
    rows = ltm.query("containments").values()
    assert [(r["score"], r["support"]) for r in rows] == [(0.95, 7)]
    ltm.remove_containment(subset=a, superset=b)
    assert ltm.query("containments").rows == []


@pytest.mark.parametrize("backend", ["oxigraph", "memory"])
def test_an_estimate_a_link_or_a_discard_rests_on_stays_with_its_latest_score(
    backend: str,
) -> None:
    """Removing an estimate forgets it unless a sub-goal link or a discarded pair gives it as
    evidence (queued in a batch or stored); then it stays, reading the latest score and
    support, and the memory still conforms to the shapes."""
    ltm = LongTermMemory(backend)
    g1 = ltm.add_goal("G1", label="g", origin="mission", class_index=0)
    g2 = ltm.add_goal("G2", label="h", origin="top-down", class_index=1)
    p1 = ltm.add_pnode("P1", class_index=2)
    under = ltm.set_containment(subset=p1, superset=g2, score=1.0, support=9)
    ltm.add_subgoal_link(g2, g1, origin="bottom-up", evidence=under)
    with ltm.batch():  # the discard still queued when its estimate is lowered
        kept = ltm.set_containment(subset=g1, superset=p1, score=0.6, support=4)
        ltm.add_discarded_link(g1, g2, reason="not-contained", score=0.6, evidence=kept)
        ltm.remove_containment(subset=g1, superset=p1, score=0.2, support=5)
    loose = ltm.set_containment(subset=g2, superset=p1, score=0.7, support=3)
    ltm.remove_containment(subset=p1, superset=g2, score=0.4, support=10)
    ltm.remove_containment(subset=g2, superset=p1, score=0.3, support=3)
    assert not ltm.exists(loose)
    rows = ltm.query("containments").values()
    found = {(URIRef(r["subset"]), URIRef(r["superset"])): (r["score"], r["support"]) for r in rows}
    assert found == {(p1, g2): (0.4, 10), (g1, p1): (0.2, 5)}
    assert ltm.validate().conforms


def test_version_counts_writes_and_structure_version_the_structural_ones() -> None:
    """Every write bumps version; only those that add or link nodes bump structure_version,
    and a view compiled after annotations alone equals the one compiled before them."""
    from emdb_kg.loop.compiled import compile_memory

    ltm = LongTermMemory()
    before, structure = ltm.version, ltm.structure_version
    goal = ltm.add_goal("G1", label="g", origin="mission", class_index=0)
    pnode = ltm.add_pnode("P1", class_index=1)
    assert (ltm.version, ltm.structure_version) == (before + 2, structure + 2)
    view = compile_memory(ltm, [])
    ltm.set_confidence(goal, 0.5)
    ltm.mark_learned(pnode, iteration=3, confidence=0.9)
    ltm.set_containment(subset=pnode, superset=goal, score=0.7, support=12)
    ltm.add_discarded_link(goal, goal, reason="would-loop", score=0.0)
    ltm.remove_containment(subset=pnode, superset=goal)
    assert (ltm.version, ltm.structure_version) == (before + 7, structure + 2)
    again = compile_memory(ltm, [])
    assert again.version == view.version
    assert (again.goals, again.pnodes, again.order) == (view.goals, view.pnodes, view.order)
    assert list(again.goal_class) == list(view.goal_class)
    other = ltm.add_goal("G2", label="h", origin="mission", class_index=2)
    ltm.add_subgoal_link(other, goal, origin="bottom-up", attenuation=0.7)
    assert ltm.structure_version == structure + 4


def test_duplicate_node_and_self_link_are_refused() -> None:
    """A node name cannot be reused and a goal cannot be its own sub-goal."""
    ltm = LongTermMemory()
    goal = ltm.add_goal("G1", label="g", origin="mission")
    with pytest.raises(ConfigError):
        ltm.add_goal("G1", label="again", origin="mission")
    with pytest.raises(ConfigError):
        ltm.add_subgoal_link(goal, goal, origin="top-down")
    with pytest.raises(ConfigError):
        ltm.add_goal("G 2", label="bad name", origin="mission")
    with pytest.raises(ConfigError):
        ltm.add_goal("G2", label="bad origin", origin="magic")


def test_bad_configurations_are_refused() -> None:
    """Unknown backends and mismatched options raise ConfigError."""
    with pytest.raises(ConfigError):
        LongTermMemory("berkeley")
    with pytest.raises(ConfigError):
        LongTermMemory("memory", path="/tmp/x")
    with pytest.raises(ConfigError):
        LongTermMemory("sparql")


def test_a_registered_backend_is_one_function(monkeypatch: pytest.MonkeyPatch) -> None:
    """A backend registered by name opens through its opener and answers like the built-ins."""
    monkeypatch.setattr(backends, "_OPENERS", dict(backends._OPENERS))
    opened: list[StoreOptions] = []

    def open_named(options: StoreOptions) -> Graph:
        opened.append(options)
        return Graph(identifier=options.identifier)

    register_backend("named", open_named)
    assert "named" in BACKENDS and list(BACKENDS)[-1] == "named"
    ltm = LongTermMemory("named", run_id="custom")
    assert opened == [StoreOptions(URIRef("https://w3id.org/emdb-kg/memory/custom/"))]
    ltm.add_goal("G1", label="g", origin="mission")
    reference = LongTermMemory("memory", run_id="custom")
    reference.add_goal("G1", label="g", origin="mission")
    assert ltm.query("goals").rows == reference.query("goals").rows


def test_unreachable_endpoint_is_a_store_error() -> None:
    """A SPARQL endpoint that does not answer raises StoreError at open."""
    with pytest.raises(StoreError):
        LongTermMemory("sparql", endpoint="http://127.0.0.1:9")


@pytest.mark.parametrize("text", ["SELEC ?x", "SELECT ?x WHERE { ?x ?y }", "PREFIX : <x SELECT"])
@pytest.mark.parametrize("backend", ["oxigraph", "memory"])
def test_syntax_errors_are_query_errors(text: str, backend: str) -> None:
    """A malformed query raises QueryError on every backend."""
    with pytest.raises(QueryError):
        LongTermMemory(backend).query(text)


def test_unknown_query_name_is_a_query_error() -> None:
    """An unknown query name lists the known ones."""
    with pytest.raises(QueryError, match="known queries"):
        LongTermMemory().query("no_such_query")


def test_query_from_file(tmp_path: Path) -> None:
    """A .rq path runs the query in that file."""
    path = tmp_path / "count.rq"
    path.write_text("SELECT (COUNT(*) AS ?n) WHERE { ?s ?p ?o }")
    ltm = LongTermMemory()
    ltm.add_goal("G1", label="g", origin="mission")
    assert ltm.query(str(path)).values() == [{"n": len(ltm)}]


def test_update_with_bindings() -> None:
    """SPARQL Update honours bound values and bumps the version."""
    ltm = LongTermMemory()
    g1 = ltm.add_goal("G1", label="g1", origin="mission")
    g2 = ltm.add_goal("G2", label="g2", origin="mission")
    version = ltm.version
    ltm.update(
        "PREFIX emdb: <https://w3id.org/emdb-kg/ontology#> "
        "INSERT { ?c emdb:subGoalOf ?p } WHERE { }",
        c=g2,
        p=g1,
    )
    assert (g2, EMDB.subGoalOf, g1) in ltm.graph
    assert ltm.version == version + 1


def test_on_disk_store_persists(tmp_path: Path) -> None:
    """An oxigraph store opened on a folder keeps its content after closing."""
    folder = tmp_path / "store"
    with LongTermMemory("oxigraph", path=folder) as ltm:
        ltm.add_goal("G1", label="g", origin="mission")
        size = len(ltm)
    with LongTermMemory("oxigraph", path=folder) as again:
        assert len(again) == size


@pytest.mark.parametrize(
    "content",
    [b"\xff\xfe not utf-8", b"@prefix : <x> . :a :b", b'<a> <b> "unterminated .', b""],
)
def test_loading_bad_files_is_an_input_error(content: bytes, tmp_path: Path) -> None:
    """Malformed, truncated or mis-encoded files raise InputError (empty is a valid empty graph)."""
    path = tmp_path / "bad.ttl"
    path.write_bytes(content)
    if content == b"":
        assert len(LongTermMemory.load(path)) == 0
        return
    with pytest.raises(InputError):
        LongTermMemory.load(path)


def test_missing_file_and_unknown_suffix_are_input_errors(tmp_path: Path) -> None:
    """A missing file or an unknown suffix raises InputError."""
    with pytest.raises(InputError):
        LongTermMemory.load(tmp_path / "absent.ttl")
    other = tmp_path / "memory.json"
    other.write_text("{}")
    with pytest.raises(InputError):
        LongTermMemory.load(other)


def test_interrupted_save_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """If a save dies before the rename, the previous file is untouched and no temp file stays."""
    ltm = LongTermMemory()
    ltm.add_goal("G1", label="g", origin="mission")
    path = ltm.save(tmp_path / "ltm.ttl")
    before = path.read_bytes()
    ltm.add_goal("G2", label="h", origin="mission")

    def crash(*args: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        ltm.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["ltm.ttl"]


@given(value=st.text(max_size=50))
def test_any_string_binding_is_safe(value: str) -> None:
    """Any string bound to a variable is a literal value: the query shape never changes."""
    ltm = LongTermMemory()
    ltm.add_goal("G1", label="g", origin="mission")
    assert ltm.query("subgoal_chain", root=value).rows == []


# ---------------------------------------------------------------- batches

_EDITS = st.lists(
    st.tuples(
        st.sampled_from(["confidence", "contain", "forget", "learned"]),
        st.integers(0, 3),
        st.integers(0, 3),
        st.floats(0.0, 1.0),
    ),
    max_size=20,
)


def _edit(ltm: LongTermMemory, edits: list[tuple[str, int, int, float]]) -> None:
    """Replace confidences, set and forget containments, mark classes learned."""
    nodes = [ltm.iri("goal", "G1"), ltm.iri("pnode", "P1"), ltm.iri("goal", "X"), ltm.iri("p", "Y")]
    for what, a, b, value in edits:
        if what == "confidence":
            ltm.set_confidence(nodes[a], value)
        elif what == "contain" and a != b:
            ltm.set_containment(subset=nodes[a], superset=nodes[b], score=value, support=a + 1)
        elif what == "forget":
            ltm.remove_containment(subset=nodes[a], superset=nodes[b])
        elif what == "learned":
            ltm.mark_learned(nodes[a], iteration=b, confidence=value)


@pytest.mark.parametrize("backend", ["oxigraph", "memory"])
@given(spec=memory_specs(), edits=_EDITS)
def test_a_batch_writes_what_single_writes_do(
    spec: MemorySpec, edits: list[tuple[str, int, int, float]], backend: str
) -> None:
    """Writes grouped in batches leave the same graph and version as the same writes alone."""
    alone = build_memory(spec, backend)
    _edit(alone, edits)
    grouped = LongTermMemory(backend)
    with grouped.batch():
        write_memory(grouped, spec)
        with grouped.batch():  # batches nest
            _edit(grouped, edits)
    assert isomorphic(alone.graph, grouped.graph)
    assert grouped.version == alone.version


@pytest.mark.parametrize("backend", ["oxigraph", "memory"])
def test_reads_inside_a_batch_see_its_writes(backend: str) -> None:
    """Inside a batch, exists, queries, len and the graph see every write made so far."""
    ltm = LongTermMemory(backend)
    with ltm.batch():
        goal = ltm.add_goal("G1", label="g", origin="mission")
        assert ltm.exists(goal)
        with pytest.raises(ConfigError):
            ltm.add_goal("G1", label="again", origin="mission")
        ltm.mark_learned(goal, iteration=3, confidence=0.5)
        ltm.mark_learned(goal, iteration=4, confidence=0.9)  # the first time only
        assert ltm.query("learned_classes").values() == [
            {"node": str(goal), "iteration": 3, "confidence": 0.5}
        ]
        ltm.set_confidence(goal, 0.7)
        assert list(ltm.graph.objects(goal, EMDB.confidence)) == [Literal(0.7)]
        assert len(ltm) == len(ltm.graph)


@pytest.mark.parametrize("backend", ["oxigraph", "memory"])
@given(label=st.text(alphabet=st.characters(exclude_categories=["Cs"]), max_size=30))
def test_any_label_is_stored_as_written(label: str, backend: str) -> None:
    """A label with quotes, backslashes, line breaks or any other character comes back whole."""
    ltm = LongTermMemory(backend)
    with ltm.batch():
        goal = ltm.add_goal("G1", label=label, origin="mission")
    assert str(ltm.graph.value(goal, RDFS.label)) == label


@pytest.mark.server
def test_a_batch_reaches_a_shared_store_at_its_end(oxigraph_url: str) -> None:
    """Another client of the endpoint sees none of a batch's writes before it ends, all after."""
    run = f"batch{next(_RUNS)}"
    ltm = LongTermMemory("sparql", endpoint=oxigraph_url, run_id=run)
    other = LongTermMemory("sparql", endpoint=oxigraph_url, run_id=run)
    with ltm.batch():
        g1 = ltm.add_goal("G1", label="g", origin="mission")
        ltm.add_goal("G2", label="h", origin="mission")
        ltm.add_subgoal_link(ltm.iri("goal", "G2"), g1, origin="top-down")
        assert ltm.exists(g1) and len(other) == 0
    assert len(other) == len(ltm) > 0


def test_the_run_id_comes_from_the_typed_nodes(tmp_path: Path) -> None:
    """A file naming another run before its nodes still loads under its nodes' run id."""
    path = tmp_path / "ltm.ttl"
    path.write_text(
        "# saved from https://w3id.org/emdb-kg/memory/other/ by hand\n"
        "<https://w3id.org/emdb-kg/memory/mine/goal/G1> a "
        "<https://w3id.org/emdb-kg/ontology#Goal> .\n"
    )
    ltm = LongTermMemory.load(path)
    assert ltm.run_id == "mine"
    assert ltm.exists(ltm.iri("goal", "G1"))


def test_memory_bench_runs_with_a_tiny_budget() -> None:
    """bench/memory_bench.py runs end to end and prints every figure with its ratio."""
    script = Path(__file__).resolve().parents[1] / "bench" / "memory_bench.py"
    out = subprocess.run(
        [sys.executable, str(script), "30"], capture_output=True, text=True, check=True
    ).stdout
    for operation in ("insert", "save", "load", "bottom_up"):
        assert any(line.startswith(operation) and line.endswith("x") for line in out.splitlines())
    assert out.startswith("CPU: ")
