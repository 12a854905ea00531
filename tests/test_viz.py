"""Goal trees in pyvis and learning curves in matplotlib."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from rdflib import URIRef

from emdb_kg.cli import main
from emdb_kg.demo import build_demo_memory
from emdb_kg.viz import goal_tree_html, learning_curve, smooth, value_width


def test_goal_tree_is_offline_and_complete(tmp_path: Path) -> None:
    """The page inlines vis-network (no CDN) and holds one node per goal, one edge per link."""
    ltm = build_demo_memory()
    counts = goal_tree_html(ltm, tmp_path / "tree.html")
    html = (tmp_path / "tree.html").read_text()
    assert counts == {"nodes": 3, "edges": 2, "bottom_up": 1}
    assert not re.search(r"<script[^>]+src=[\"']https?://", html)
    assert not re.search(r"<link[^>]+href=[\"']https?://", html)
    assert "vis.Network" in html or "new vis.Network" in html
    assert html.count('"shape": "box"') == 3
    assert '"dashes": true' in html  # the bottom-up link stands out


def test_viz_command(tmp_path: Path) -> None:
    """`emdb-kg viz FILE --out PAGE` draws any saved memory."""
    saved = build_demo_memory().save(tmp_path / "ltm.ttl")
    assert main(["viz", str(saved), "--out", str(tmp_path / "page.html")]) == 0
    assert (tmp_path / "page.html").stat().st_size > 10_000


def test_smooth_keeps_constants() -> None:
    """The moving average of a constant series is that constant, ends included."""
    assert np.allclose(smooth(np.full(30, 4.0), 15), 4.0)


def test_learning_curve_writes_png(tmp_path: Path) -> None:
    """The learning curve is written as a PNG."""
    runs = np.random.default_rng(0).integers(3, 20, size=(2, 40))
    path = learning_curve({"combined": runs}, tmp_path / "f.png", phase_ends=[5, 10], floor=3.3)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_goal_tree_draws_value_as_width_and_retired_links_dashed(tmp_path: Path) -> None:
    """A valued link is as wide as its value says; a retired one is drawn dotted and light,
    and says since when in its tooltip."""
    ltm = build_demo_memory()
    links = ltm.query("goal_tree").values()
    (kept, retired) = (links[0], links[1])
    for row, value in ((kept, 0.9), (retired, 0.05)):
        link = ltm.link_iri(URIRef(row["child"]), URIRef(row["parent"]))
        ltm.set_value(link, value=value, evidence=12.0)
    gone = ltm.link_iri(URIRef(retired["child"]), URIRef(retired["parent"]))
    ltm.add_retirement(gone, ordinal=1, value=0.05, evidence=12.0, iteration=300, trial=40)
    goal_tree_html(ltm, tmp_path / "tree.html")
    html = (tmp_path / "tree.html").read_text()
    assert f'"width": {value_width(0.9)}' in html
    assert f'"width": {value_width(0.05)}' in html
    assert '"dashes": [2, 7]' in html
    assert "retired at trial 40" in html
    assert "retired link" in html  # the legend says so


def test_goal_tree_draws_measured_hand_overs_apart_from_links(tmp_path: Path) -> None:
    """A hand-over is drawn green and long-dashed, from the mission down to the goal, as
    wide as its share, with its share in its tooltip; the graph's links are drawn as
    before."""
    ltm = build_demo_memory()
    links = ltm.query("goal_tree").values()
    child, parent = URIRef(links[0]["child"]), URIRef(links[0]["parent"])
    ltm.set_handover(child, parent, value=0.4, evidence=7.5)
    counts = goal_tree_html(ltm, tmp_path / "tree.html")
    html = (tmp_path / "tree.html").read_text()
    assert counts == {"nodes": 3, "edges": 2, "bottom_up": 1, "handovers": 1}
    assert '"dashes": [10, 5]' in html
    assert f'"width": {value_width(0.4)}' in html
    assert "measured hand-over: share 0.40 of 7.5 reaches" in html
    assert "measured hand-over</span>" in html  # the legend says so
