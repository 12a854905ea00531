"""Pictures of a memory: the goal tree (pyvis) and the learning curve (matplotlib).

The goal tree follows the paper's Figures 5 and 6: goals coloured by where they
came from (environment effects light blue, top-down sub-goals red, missions),
top-down links in grey and bottom-up links in blue, thick and dashed, so they
stand out; upstream goals above their sub-goals (a hierarchical layout). The
HTML has vis-network inlined (``cdn_resources="in_line"``), so it renders with
no network. pyvis stays behind :func:`goal_tree_html`; nothing else imports it.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from emdb_kg.errors import InputError
from emdb_kg.memory import LongTermMemory
from emdb_kg.memory.vocab import EMDB

__all__ = ["ORIGIN_COLOURS", "goal_tree_html", "learning_curve", "smooth"]

ORIGIN_COLOURS: dict[str, str] = {
    str(EMDB.EnvironmentEffect): "#9fd8f5",  # light blue, as in the paper
    str(EMDB.TopDown): "#e45756",  # red
    str(EMDB.Mission): "#f2b701",  # gold: the missions the robot was given
    str(EMDB.BottomUp): "#1f5fbf",
}
LINK_STYLES: dict[str, dict[str, object]] = {
    str(EMDB.TopDown): {"color": "#8c8c8c", "width": 1.5, "dashes": False},
    str(EMDB.BottomUp): {"color": "#1f5fbf", "width": 4, "dashes": True},
}
RETIRED_STYLE: dict[str, object] = {"color": "#c8c8c8", "dashes": [2, 7]}
"""A retired link (the lifelong method): light and dotted, still drawn."""
HANDOVER_STYLE: dict[str, object] = {"color": "#2ca02c", "dashes": [10, 5]}
"""A measured link (the lifelong method's ``emdb:HandOver``): green, long dashes, as wide
as its share; not a sub-goal link, so it does not set the goals' levels."""


def value_width(value: float) -> float:
    """The width of a link worth ``value`` (in [0, 1]): 1 for nothing, 7 for the whole."""
    return 1.0 + 6.0 * min(1.0, max(0.0, value))


_ORIGIN_NAMES = {
    str(EMDB.EnvironmentEffect): "environment effect",
    str(EMDB.TopDown): "top-down sub-goal",
    str(EMDB.Mission): "mission",
    str(EMDB.BottomUp): "bottom-up",
}


def _levels(edges: Sequence[tuple[str, str]], nodes: Sequence[str]) -> dict[str, int]:
    """Depth of each goal below its topmost upstream goal (the longest path from a root).

    Iterative (Kahn's order), so chains of any length draw; goals caught in a loop,
    which a valid memory never has, keep level 0.
    """
    known = set(nodes)
    parents: dict[str, list[str]] = {n: [] for n in nodes}
    children: dict[str, list[str]] = {n: [] for n in nodes}
    for child, parent in edges:
        if child in known and parent in known and child != parent:
            parents[child].append(parent)
            children[parent].append(child)
    waiting = {n: len(parents[n]) for n in nodes}
    level = {n: 0 for n in nodes}
    ready = [n for n in nodes if waiting[n] == 0]
    while ready:
        node = ready.pop()
        for child in children[node]:
            level[child] = max(level[child], level[node] + 1)
            waiting[child] -= 1
            if waiting[child] == 0:
                ready.append(child)
    return level


def goal_tree_html(ltm: LongTermMemory, path: str | Path, *, title: str = "") -> dict[str, int]:
    """Write the memory's goal tree as a self-contained HTML page.

    Returns the counts drawn: ``{"nodes": ..., "edges": ..., "bottom_up": ...}``, and
    ``"handovers"`` when the memory holds measured links (the lifelong method).
    """
    from pyvis.network import Network

    goals = ltm.query("goals").values()
    edges = ltm.query("goal_tree").values()
    rows = ltm.query("goal_values").values()
    valued = {(row["goal"], row["upstream"]): row for row in rows if row["kind"] == "link"}
    handovers = [row for row in rows if row["kind"] == "handover"]
    ids = [row["goal"] for row in goals]
    level = _levels([(e["child"], e["parent"]) for e in edges], ids)
    net = Network(
        height="760px",
        width="100%",
        directed=True,
        cdn_resources="in_line",
        bgcolor="#ffffff",
    )
    for row in goals:
        name = row["goal"].rsplit("/", 1)[-1]
        origin = row["origin"]
        net.add_node(
            row["goal"],
            label=f"{name}\n{row['label'] or ''}",
            title=(
                f"{name}: {row['label']}\norigin: {_ORIGIN_NAMES.get(origin, origin)}\n"
                f"created in trial {row['trial']}"
            ),
            color=ORIGIN_COLOURS.get(origin, "#cccccc"),
            shape="box",
            level=level.get(row["goal"], 0),
        )
    bottom_up = 0
    drawn_ids = set(ids)
    edges = [e for e in edges if e["child"] in drawn_ids and e["parent"] in drawn_ids]
    for edge in edges:
        style = dict(LINK_STYLES.get(edge["origin"] or "", {"color": "#444444", "width": 1.5}))
        title = _ORIGIN_NAMES.get(edge["origin"] or "", "link")
        value = valued.get((edge["child"], edge["parent"]))
        if value is not None:  # a valued link: its width says what it brings
            style["width"] = value_width(float(value["value"]))
            title += (
                f"\nvalue {float(value['value']):.2f} over {float(value['evidence']):.1f} trials"
            )
            if value["retired"] in (True, "true", "True"):
                style.update(RETIRED_STYLE)
                title += f"\nretired at trial {value['retiredAtTrial']}"
        bottom_up += edge["origin"] == str(EMDB.BottomUp)
        # drawn from the upstream goal down to its sub-goal, as in the paper's figures
        net.add_edge(edge["parent"], edge["child"], title=title, **style)
    handovers = [h for h in handovers if h["goal"] in drawn_ids and h["upstream"] in drawn_ids]
    for row in handovers:
        share = float(row["value"])
        net.add_edge(
            row["upstream"],
            row["goal"],
            title=f"measured hand-over: share {share:.2f} of {float(row['evidence']):.1f} reaches",
            width=value_width(share),
            **HANDOVER_STYLE,
        )
    net.set_options(
        json.dumps(
            {
                "layout": {
                    "hierarchical": {
                        "enabled": True,
                        "direction": "UD",
                        "sortMethod": "directed",
                        "levelSeparation": 130,
                        "nodeSpacing": 210,
                    }
                },
                "physics": {"enabled": False},
                "edges": {"arrows": {"to": {"enabled": True, "scaleFactor": 0.6}}},
                "nodes": {
                    "font": {"size": 14, "multi": False},
                    "widthConstraint": {"maximum": 200},
                },
            }
        )
    )
    html = _offline(net.generate_html(notebook=False))
    legend = _legend(title, valued=bool(valued), handovers=bool(handovers))
    html = html.replace("<body>", "<body>\n" + legend, 1)
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(html, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write {out}: {exc.strerror or exc}") from exc
    counts = {"nodes": len(goals), "edges": len(edges), "bottom_up": int(bottom_up)}
    if handovers:
        counts["handovers"] = len(handovers)
    return counts


_EXTERNAL = re.compile(
    r"<script[^>]*\ssrc=[\"'][^\"']*[\"'][^>]*>\s*</script>|<link[^>]*\shref=[\"'][^\"']*[\"'][^>]*>",
    re.IGNORECASE,
)


def _offline(html: str) -> str:
    """Drop the page's references to files elsewhere (pyvis's template links Bootstrap from a
    CDN for menus this page does not use); vis-network itself is inlined."""
    return _EXTERNAL.sub("", html)


def _legend(title: str, *, valued: bool = False, handovers: bool = False) -> str:
    """A heading and a colour key above the network (static HTML, no scripts)."""
    from html import escape

    keys = [
        (ORIGIN_COLOURS[str(EMDB.Mission)], "mission goal"),
        (ORIGIN_COLOURS[str(EMDB.EnvironmentEffect)], "environment-effect goal"),
        (ORIGIN_COLOURS[str(EMDB.TopDown)], "top-down sub-goal"),
    ]
    swatches = "".join(
        f'<span style="display:inline-block;width:14px;height:14px;background:{colour};'
        f'border:1px solid #555;margin:0 4px 0 14px;vertical-align:middle"></span>{text}'
        for colour, text in keys
    )
    links = (
        '<span style="margin-left:18px;color:#8c8c8c">&#8212;&#8212; top-down link</span>'
        '<span style="margin-left:18px;color:#1f5fbf;font-weight:bold">- - - bottom-up link</span>'
    )
    if valued:
        links += (
            '<span style="margin-left:18px;color:#999999">&middot; &middot; &middot; retired link'
            "</span>; a link's width is its value"
        )
    if handovers:
        links += (
            '<span style="margin-left:18px;color:#2ca02c">&#8212; &#8212; measured hand-over'
            "</span> (its width is its share)"
        )
    heading = f"<h3 style='margin:6px 10px'>{escape(title)}</h3>" if title else ""
    return (
        f"{heading}<div style='font:14px sans-serif;margin:4px 10px 8px'>"
        f"{swatches}{links}; upstream goals above their sub-goals</div>\n"
    )


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """A centred moving average over ``window`` points (fewer at the ends)."""
    values = np.asarray(values, dtype=float)
    n = values.size
    if window <= 1 or n == 0:
        return values.copy()
    sums = np.concatenate([[0.0], np.cumsum(values)])
    at = np.arange(n)
    lo = np.maximum(0, at - window // 2)
    hi = np.minimum(n, at - window // 2 + window)
    return (sums[hi] - sums[lo]) / (hi - lo)


def learning_curve(
    series: Mapping[str, np.ndarray],
    path: str | Path,
    *,
    window: int = 15,
    phase_ends: Sequence[int] = (),
    floor: float | None = None,
    title: str = "Iterations per trial",
) -> Path:
    """Plot iterations per trial for several methods (runs x trials arrays) into a PNG.

    Each run is smoothed over ``window`` trials; each method is drawn as the
    mean of its smoothed runs with a band of one standard deviation across
    them; the phase boundaries are dashed lines and the oracle's optimum
    ``floor`` a dotted one.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {
        "baseline": "#4c78a8",
        "top-down": "#e45756",
        "combined": "#54a24b",
        "lifelong": "#b279a2",
    }
    fig, ax = plt.subplots(figsize=(9, 4.8), dpi=130)
    for method, runs in series.items():
        data = np.atleast_2d(np.asarray(runs, dtype=float))
        trials = np.arange(1, data.shape[1] + 1)
        runs_smoothed = np.array([smooth(run, window) for run in data])
        mean = runs_smoothed.mean(axis=0)
        spread = runs_smoothed.std(axis=0)
        colour = colours.get(method)
        ax.plot(trials, mean, label=f"{method} ({data.shape[0]} runs)", color=colour, lw=1.8)
        ax.fill_between(trials, mean - spread, mean + spread, color=colour, alpha=0.18, lw=0)
    for end in phase_ends:
        ax.axvline(end + 0.5, color="#999999", ls="--", lw=0.9)
    if floor is not None:
        ax.axhline(floor, color="black", ls=":", lw=1.2, label=f"oracle optimum ({floor:.2f})")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"iterations per trial (moving average, {window} trials)")
    ax.set_title(title)
    ax.set_ylim(0, 21)
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.25)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
