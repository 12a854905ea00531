"""The benchmark: e-MDB against stable-baselines3's PPO and DQN in one world, on equal terms.

``emdb-kg benchmark --world minigrid:MiniGrid-DoorKey-5x5-v0 --runs 2 --steps 30000``
runs, for each seed ``S, S+1, ...``:

- **e-MDB**, the ``combined`` and ``top-down`` presets, through
  :func:`~emdb_kg.runs.experiments.run_one` in the world built by name and
  wrapped in a :class:`~emdb_kg.runs.metering.MeteredWorld`, stopped when its
  budget of environment steps is spent;
- **PPO and DQN** (:mod:`emdb_kg.runs.peers`) in the same world shown as a
  Gymnasium env: the same perception as the observation, the same policies
  as the actions, the same budget, the same seed (and so the same series of
  tasks where the world draws at resets only);
- **random**: uniformly random policies, metered alike, the floor.

The budget is in environment steps: each policy step is charged its
**primitive steps** (the env's own actions; a world of macro policies
reports how many each took), and at least one (a macro that does nothing
still costs its decision). **Policy steps** (one per decision) are counted
apart. Every method's runs stop when the budget is spent; the episode cut
short there is left out.

Writes into the output folder:

- ``curves.png``: primitive and policy steps per episode, their ratio to the
  oracle's fewest primitive steps (successful episodes), and the success
  rate, against the budget spent (each run a moving average over
  :attr:`BenchmarkConfig.smooth` episodes; the mean over runs, with their
  range);
- ``table.md`` and ``table.json``: per method, over the last
  :attr:`BenchmarkConfig.window` (100) episodes, the steps per episode,
  their ratio to the oracle over the successful ones, the success rate; the
  budget spent until
  the success rate over the last 100 episodes first reached 95 %; the wall
  time; for e-MDB the goals discovered and their precision and recall
  against the world's known sub-goals (:mod:`emdb_kg.runs.subgoals`);
- ``episodes/<method>-seed<S>.csv``: every run's episodes;
- ``emdb/<method>/seed-<S>/``: e-MDB's memory (``ltm.ttl``), its trials
  (``trials.csv``) and its goal tree (``goal-tree.html``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from emdb_kg import durable
from emdb_kg.config import ABLATIONS, preset
from emdb_kg.errors import ConfigError, InputError
from emdb_kg.loop.world import World
from emdb_kg.machine import cpu_name
from emdb_kg.runs.checkpoint import checkpoint_folders
from emdb_kg.runs.experiments import run_one, write_run
from emdb_kg.runs.metering import Episode, Meter, MeteredWorld, RunSeries
from emdb_kg.runs.pool import check_backend, naming_run, run_tasks
from emdb_kg.runs.subgoals import discovered_goals, score_goals
from emdb_kg.runs.worlds import import_modules, make_world

__all__ = [
    "EMDB_METHODS",
    "METHODS",
    "BenchmarkConfig",
    "RunSeries",
    "cpu_name",
    "read_episodes",
    "redraw_curves",
    "run_benchmark",
    "steps_to_success",
    "summarize",
]

EMDB_METHODS = ("combined", "top-down", "lifelong", *ABLATIONS)
PEER_METHODS = ("ppo", "dqn")
METHODS = (*EMDB_METHODS, *PEER_METHODS, "random")
SUCCESS_TARGET = 0.95


@dataclass(frozen=True)
class BenchmarkConfig:
    """One benchmark: a world, the methods, the runs and the budget."""

    world: str
    """A registered world (``minigrid:MiniGrid-DoorKey-5x5-v0``, ``taxi``)."""
    runs: int = 2
    """Runs per method, with seeds ``seed``, ``seed + 1``, ..."""
    steps: int = 30_000
    """The budget of each run, in environment steps (see the module docstring)."""
    seed: int = 0
    methods: tuple[str, ...] = METHODS
    world_options: Mapping[str, str] = field(default_factory=dict)
    """``--world-option`` pairs (``actions=primitive``)."""
    world_modules: tuple[str, ...] = ()
    window: int = 100
    """Episodes of the table's "last episodes" and of the rolling success rate."""
    smooth: int = 50
    """Episodes of the curves' moving average."""
    from_memory: str | None = None
    """An earlier benchmark's folder: each e-MDB run starts from the memory its method and
    seed left there (``emdb/<method>/seed-<S>``) instead of an empty one (transfer)."""

    def __post_init__(self) -> None:
        if self.runs < 1 or self.steps < 1:
            raise ConfigError("a benchmark needs at least one run and one step")
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown or not self.methods:
            raise ConfigError(
                f"methods are among {', '.join(METHODS)}, not {', '.join(unknown) or 'none'}"
            )


def steps_to_success(
    episodes: Sequence[Episode], *, window: int = 100, target: float = SUCCESS_TARGET
) -> int | None:
    """The budget spent when the success rate over the last ``window`` episodes first
    reached ``target`` (None: never).

    >>> steps_to_success([Episode(success=True, spent=5 * i) for i in range(1, 4)], window=2)
    10
    """
    wins = np.array([e.success for e in episodes], dtype=float)
    if wins.size < window:
        return None
    rolling = np.convolve(wins, np.ones(window), mode="valid") / window
    reached = np.flatnonzero(rolling >= target - 1e-12)
    return None if reached.size == 0 else int(episodes[int(reached[0]) + window - 1].spent)


# ---------------------------------------------------------------- runs


def _build(config: BenchmarkConfig) -> World:
    import_modules(config.world_modules)
    return make_world(config.world, trials=config.steps, options=dict(config.world_options))


def _run_emdb(
    method: str, config: BenchmarkConfig, seed: int, out: Path, tick: Callable[[int], None]
) -> RunSeries:
    world = _build(config)
    meter = Meter(config.steps)
    told = 0

    def progress(_record: object) -> None:
        nonlocal told
        tick(meter.charged - told)
        told = meter.charged

    folder = out / "emdb" / method / f"seed-{seed}"
    source = None
    if config.from_memory is not None:
        source = Path(config.from_memory) / "emdb" / method / f"seed-{seed}"
    start = time.perf_counter()
    result = run_one(
        preset(method),
        seed,
        trials=config.steps,
        world=MeteredWorld(world, meter),
        progress=progress,
        stop=lambda _record: meter.spent,
        folder=folder,
        checkpoint_every=config.steps,  # one checkpoint, at the end: a later task's start
        keep_checkpoints=1,
        from_memory=source,
    )
    seconds = time.perf_counter() - start
    meter.close()
    write_run(result, folder)
    from emdb_kg.viz import goal_tree_html

    with durable.written_at(folder / "goal-tree.html") as page:
        goal_tree_html(result.memory, page, title=f"{method}, seed {seed}: {world.label}")
    goals = None
    known_subgoals = getattr(world, "known_subgoals", None)
    if result.bank is not None:
        found = discovered_goals(result.memory, result.bank, world.policy_names)
        goals = {
            "goals": [{"name": g.name, "label": g.label, "origin": g.origin} for g in found],
            "discovered": sum(g.origin != "mission" for g in found),
        }
        if known_subgoals is not None:
            known = known_subgoals()
            goals["known"] = [
                {"name": k.name, "label": k.label, "terminal": k.terminal} for k in known
            ]
            goals.update(score_goals(found, known).as_dict())
    return RunSeries(method, seed, meter.episodes, meter.primitive, meter.policy, seconds, goals)


def _run_peer(
    method: str, config: BenchmarkConfig, seed: int, tick: Callable[[int], None]
) -> RunSeries:
    from emdb_kg.runs.peers import random_policy, train_peer

    if method == "random":
        return random_policy(_build(config), seed=seed, budget=config.steps, progress=tick)
    return train_peer(method, _build(config), seed=seed, budget=config.steps, progress=tick)


def _run_job(method: str, config: BenchmarkConfig, seed: int, out: str) -> RunSeries:
    """One run in a worker (progress is told when it ends): its series, its episodes file."""
    import torch

    torch.set_num_threads(1)
    with naming_run(method, seed):
        run = _run_method(method, config, seed, Path(out), lambda _steps: None)
        _write_episodes(run, Path(out) / "episodes" / f"{method}-seed{seed}.csv")
    return run


def _run_method(
    method: str, config: BenchmarkConfig, seed: int, out: Path, tick: Callable[[int], None]
) -> RunSeries:
    if method in EMDB_METHODS:
        return _run_emdb(method, config, seed, out, tick)
    return _run_peer(method, config, seed, tick)


def run_benchmark(
    config: BenchmarkConfig,
    out: str | Path,
    *,
    show_progress: bool = True,
    workers: int = 1,
    backend: str = "process",
    address: str | None = None,
) -> dict[str, Any]:
    """Run every method of ``config`` for every seed; write the curves, the table, the runs.

    The runs go where the reproduction's go (:func:`~emdb_kg.runs.pool.run_tasks`):
    with ``workers`` > 1 to a local process pool, with ``backend="ray"`` to Ray
    tasks (a local Ray of ``workers`` CPUs, or the cluster at ``address``, whose
    nodes must see ``out``); progress then counts whole runs. Every run is a pure
    function of its method and seed, one torch thread each, so the results do not
    depend on ``workers`` or ``backend``. Returns the table as written to ``table.json``.
    """
    from tqdm import tqdm

    check_backend(backend, address)
    folder = durable.check_writable(out)  # before the first run, not at the first write
    if any(m in PEER_METHODS for m in config.methods):
        try:
            import stable_baselines3  # noqa: F401
        except ImportError as exc:
            raise ConfigError(
                "the peers (ppo, dqn) need stable-baselines3: pip install -e .[peers], "
                "or leave them out with --methods combined,top-down"
            ) from exc
    jobs = [
        (m, config, config.seed + k, str(folder))
        for m in config.methods
        for k in range(config.runs)
    ]
    if config.from_memory is not None:  # every memory there before any run starts
        missing = [
            f"{m}/seed-{seed}"
            for m, _, seed, _ in jobs
            if m in EMDB_METHODS
            and not checkpoint_folders(Path(config.from_memory) / "emdb" / m / f"seed-{seed}")
        ]
        if missing:
            raise InputError(
                f"{config.from_memory} holds no memory of {', '.join(missing)} "
                "(the output of a benchmark with the same methods and seeds)"
            )
    series: list[RunSeries] = []
    with tqdm(
        total=config.steps * len(jobs), unit="step", disable=not show_progress, desc=config.world
    ) as bar:
        if workers > 1 or backend != "process":

            def done(run: RunSeries) -> None:
                bar.update(config.steps)
                bar.set_postfix_str(f"{run.method} seed {run.seed} done")

            series = run_tasks(
                _run_job, jobs, workers=workers, backend=backend, address=address, done=done
            )
        else:
            for method, _, seed, _ in jobs:
                bar.set_postfix_str(f"{method} seed {seed}")
                before = bar.n
                with naming_run(method, seed):  # as _run_job: the run and its episodes
                    run = _run_method(method, config, seed, folder, bar.update)
                    _write_episodes(run, folder / "episodes" / f"{method}-seed{seed}.csv")
                bar.update(max(0, before + config.steps - bar.n))  # a run may stop short
                series.append(run)
    order = {(m, s): i for i, (m, _, s, _) in enumerate(jobs)}
    series.sort(key=lambda r: order[(r.method, r.seed)])
    table = summarize(series, config, _build(config).policy_names)
    durable.write_text(folder / "table.json", json.dumps(table, indent=2) + "\n")
    durable.write_text(folder / "table.md", _markdown(table))
    plot_curves(series, folder / "curves.png", config=config)
    return table


def _write_episodes(run: RunSeries, path: Path) -> None:
    names = [f.name for f in fields(Episode) if f.name != "uses"]
    buffer = io.StringIO(newline="")
    writer = csv.writer(buffer)
    writer.writerow(["episode", *names, "uses"])
    for i, episode in enumerate(run.episodes, start=1):
        row = asdict(episode)
        uses = " ".join(f"{p}:{n}" for p, n in sorted(episode.uses.items()))
        writer.writerow([i, *("" if row[n] is None else int(row[n]) for n in names), uses])
    durable.write_text(path, buffer.getvalue())


def read_episodes(path: Path, method: str, seed: int) -> RunSeries:
    """A run's series read back from its ``episodes/<method>-seed<S>.csv``."""
    episodes = []
    with path.open(newline="", encoding="utf-8") as handle:
        for row in csv.DictReader(handle):
            uses = dict(
                (int(p), int(n)) for p, n in (item.split(":") for item in row["uses"].split())
            )

            def number(name: str, row: dict[str, str] = row) -> int | None:
                return None if row[name] == "" else int(row[name])

            episodes.append(
                Episode(
                    primitive_steps=int(row["primitive_steps"]),
                    policy_steps=int(row["policy_steps"]),
                    success=bool(int(row["success"])),
                    optimum=number("optimum"),
                    optimum_primitive=number("optimum_primitive"),
                    spent=int(row["spent"]),
                    idle_steps=int(row["idle_steps"]),
                    uses=uses,
                )
            )
    primitive = sum(e.primitive_steps for e in episodes)
    policy = sum(e.policy_steps for e in episodes)
    return RunSeries(method, seed, episodes, primitive, policy, float("nan"))


def redraw_curves(out: str | Path) -> Path:
    """Draw ``curves.png`` of a benchmark folder again from its ``table.json`` and episodes
    (nothing is run)."""
    folder = Path(out)
    try:
        table = json.loads((folder / "table.json").read_text(encoding="utf-8"))
        config = BenchmarkConfig(
            world=table["world"],
            runs=int(table["runs"]),
            steps=int(table["steps"]),
            seed=int(table["seeds"][0]),
            methods=tuple(table["methods"]),
            window=int(table["window"]),
        )
        series = [
            read_episodes(folder / "episodes" / f"{m}-seed{s}.csv", m, s)
            for m in config.methods
            for s in table["seeds"]
        ]
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise InputError(f"cannot redraw {folder}: {exc}") from exc
    return plot_curves(series, folder / "curves.png", config=config)


# ---------------------------------------------------------------- the table


def _mean(values: Sequence[float]) -> float | None:
    kept = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.mean(kept)) if kept else None


def _run_figures(run: RunSeries, window: int, policy_names: Sequence[str]) -> dict[str, Any]:
    last = run.episodes[-window:]
    first = run.episodes[:window]
    decisions = sum(e.policy_steps for e in last)
    uses: dict[int, int] = {}
    for e in last:
        for p, n in e.uses.items():
            uses[p] = uses.get(p, 0) + n
    won = [e for e in last if e.success]
    ratios = [e.primitive_steps / e.optimum_primitive for e in won if e.optimum_primitive]
    policy_ratios = [e.policy_steps / e.optimum for e in won if e.optimum]
    return {
        "seed": run.seed,
        "episodes": len(run.episodes),
        "primitive_steps": run.primitive_steps,
        "policy_steps": run.policy_steps,
        "last_primitive_per_episode": _mean([e.primitive_steps for e in last]),
        "last_policy_per_episode": _mean([e.policy_steps for e in last]),
        "last_oracle_ratio": _mean(ratios),
        "last_policy_oracle_ratio": _mean(policy_ratios),
        "last_success_rate": _mean([float(e.success) for e in last]),
        "first_primitive_per_episode": _mean([e.primitive_steps for e in first]),
        "first_policy_per_episode": _mean([e.policy_steps for e in first]),
        "first_success_rate": _mean([float(e.success) for e in first]),
        "steps_to_95": steps_to_success(run.episodes, window=window),
        "last_idle_share": sum(e.idle_steps for e in last) / decisions if decisions else None,
        "last_policy_share": {
            name: uses.get(p, 0) / decisions if decisions else None
            for p, name in enumerate(policy_names)
        },
        "seconds": run.seconds,
        "goals": run.goals,
    }


def _spread(values: Sequence[float | None]) -> dict[str, float | None]:
    kept = np.array([v for v in values if v is not None], dtype=float)
    if kept.size == 0:
        return {"mean": None, "sd": None}
    sd = float(kept.std(ddof=1)) if kept.size > 1 else 0.0
    return {"mean": float(kept.mean()), "sd": sd}


def summarize(
    series: Sequence[RunSeries], config: BenchmarkConfig, policy_names: Sequence[str]
) -> dict[str, Any]:
    """The table: each run's figures and, per method, their mean and sd over the runs."""
    methods: dict[str, Any] = {}
    for method in config.methods:
        runs = [_run_figures(r, config.window, policy_names) for r in series if r.method == method]
        if not runs:
            continue
        row: dict[str, Any] = {"runs": runs}
        for key in (
            "episodes",
            "last_primitive_per_episode",
            "last_policy_per_episode",
            "last_oracle_ratio",
            "last_policy_oracle_ratio",
            "last_success_rate",
            "first_primitive_per_episode",
            "first_policy_per_episode",
            "first_success_rate",
            "steps_to_95",
            "seconds",
        ):
            row[key] = _spread([r[key] for r in runs])
        row["reached_95"] = sum(r["steps_to_95"] is not None for r in runs)
        row["last_idle_share"] = _spread([r["last_idle_share"] for r in runs])
        row["last_policy_share"] = {
            name: _spread([r["last_policy_share"][name] for r in runs]) for name in policy_names
        }
        scored = [r["goals"] for r in runs if r["goals"] is not None]
        if scored:
            row["discovered_goals"] = _spread([g["discovered"] for g in scored])
            row["precision"] = _spread([g.get("precision") for g in scored])
            row["recall"] = _spread([g.get("recall") for g in scored])
        methods[method] = row
    return {
        "world": config.world,
        "world_options": dict(config.world_options),
        "runs": config.runs,
        "steps": config.steps,
        "seeds": [config.seed + k for k in range(config.runs)],
        "window": config.window,
        "from_memory": config.from_memory,
        "policies": list(policy_names),
        "cpu": cpu_name(),
        "methods": methods,
    }


def _cell(stat: Mapping[str, float | None] | None, digits: int = 2) -> str:
    if stat is None or stat.get("mean") is None:
        return "-"
    mean, sd = stat["mean"], stat["sd"]
    assert mean is not None
    return f"{mean:.{digits}f} ± {sd or 0.0:.{digits}f}"


def _markdown(table: Mapping[str, Any]) -> str:
    window = table["window"]
    lines = [
        f"# Benchmark: {table['world']}",
        "",
        f"{table['runs']} runs per method (seeds {', '.join(map(str, table['seeds']))}), "
        f"a budget of {table['steps']:,} environment steps each; CPU: {table['cpu']}. "
        f"Mean ± sd over the runs; last {window} episodes of each run.",
        "",
        "| method | episodes | primitive steps / episode | policy steps / episode "
        "| / oracle (primitive, successes) | success rate | steps to 95 % success "
        "| wall time (s) "
        "| goals | precision | recall |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for method, row in table["methods"].items():
        reached = f"{_cell(row['steps_to_95'], 0)} ({row['reached_95']}/{len(row['runs'])} runs)"
        lines.append(
            f"| {method} | {_cell(row['episodes'], 0)} "
            f"| {_cell(row['last_primitive_per_episode'])} "
            f"| {_cell(row['last_policy_per_episode'])} | {_cell(row['last_oracle_ratio'])} "
            f"| {_cell(row['last_success_rate'])} | {reached} | {_cell(row['seconds'], 1)} "
            f"| {_cell(row.get('discovered_goals'), 1)} | {_cell(row.get('precision'))} "
            f"| {_cell(row.get('recall'))} |"
        )
    origin = table.get("from_memory")
    lines += [
        "",
        f"First {window} episodes of each run"
        + (f", every e-MDB run started from its memory in `{origin}`:" if origin else ":"),
        "",
        "| method | primitive steps / episode | policy steps / episode | success rate |",
        "|---|---|---|---|",
    ]
    for method, row in table["methods"].items():
        lines.append(
            f"| {method} | {_cell(row['first_primitive_per_episode'])} "
            f"| {_cell(row['first_policy_per_episode'])} | {_cell(row['first_success_rate'])} |"
        )
    policies = table["policies"]
    lines += [
        "",
        f"Where the policy steps go, last {window} episodes (share of each method's policy "
        "steps; idle: steps that moved nothing, a macro with nothing to do):",
        "",
        "| method | " + " | ".join(policies) + " | idle |",
        "|---|" + "---|" * (len(policies) + 1),
    ]
    for method, row in table["methods"].items():
        shares = [row["last_policy_share"][p]["mean"] for p in policies]
        idle = row["last_idle_share"]["mean"]
        lines.append(
            f"| {method} | "
            + " | ".join("-" if v is None else f"{100 * v:.0f} %" for v in [*shares, idle])
            + " |"
        )
    lines += [
        "",
        "Budget: each policy step is charged its primitive steps, at least one. / oracle: "
        "primitive steps over the oracle's fewest, in the successful episodes. "
        "Steps to 95 % success: the budget spent when the success rate over the "
        f"last {window} episodes first reached 95 % (the mean over the runs that reached it). "
        "Goals: e-MDB's goals other than its missions; a goal matches a known sub-goal when "
        "at least 90 % of its perceptual class's positive samples are at that sub-goal's "
        "stage (the latest sub-goal of the chain met); precision: matched goals / goals; "
        "recall: known sub-goals before the terminal one with a match / those sub-goals.",
        "",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------- the curves


def _curve(run: RunSeries, values: Sequence[float], grid: np.ndarray, smooth: int) -> np.ndarray:
    """A run's moving average over ``smooth`` episodes, read at each point of ``grid``."""
    ends = np.array([e.spent for e in run.episodes], dtype=float)
    data = np.asarray(values, dtype=float)
    out = np.full(grid.size, np.nan)
    if data.size == 0:
        return out
    sums = np.concatenate([[0.0], np.nancumsum(data)])
    counts = np.concatenate([[0], np.cumsum(~np.isnan(data))])
    done = np.searchsorted(ends, grid, side="right")  # episodes finished by each point
    lo = np.maximum(0, done - smooth)
    n = counts[done] - counts[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(n > 0, (sums[done] - sums[lo]) / np.maximum(n, 1), np.nan)
    return out


def _steps_label(value: float, _position: int) -> str:
    """A tick of the budget axis: 5000 as 5k, 1500000 as 1.5M."""
    if abs(value) >= 1e6:
        return f"{value / 1e6:g}M"
    return f"{value / 1e3:g}k" if abs(value) >= 1e3 else f"{value:g}"


def plot_curves(series: Sequence[RunSeries], path: Path, *, config: BenchmarkConfig) -> Path:
    """Draw the learning curves of every method into a PNG (see the module docstring)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter

    colours = {
        "combined": "#54a24b",
        "top-down": "#e45756",
        "lifelong": "#b279a2",
        "ppo": "#4c78a8",
        "dqn": "#f58518",
        "random": "#9d9d9d",
    }
    grid = np.linspace(0, config.steps, 200)
    panels: list[tuple[str, Callable[[Episode], float]]] = [
        ("primitive steps per episode", lambda e: e.primitive_steps),
        ("policy steps per episode", lambda e: e.policy_steps),
        (
            "primitive steps / oracle's fewest (successful episodes)",
            lambda e: (
                e.primitive_steps / e.optimum_primitive
                if e.success and e.optimum_primitive
                else np.nan
            ),
        ),
        ("success rate", lambda e: float(e.success)),
    ]
    figure = Figure(figsize=(11, 7.5), dpi=120)
    FigureCanvasAgg(figure)
    axes = figure.subplots(2, 2)
    for ax, (title, value) in zip(axes.flat, panels, strict=True):
        for method in config.methods:
            runs = [r for r in series if r.method == method]
            if not runs:
                continue
            curves = np.array(
                [_curve(r, [value(e) for e in r.episodes], grid, config.smooth) for r in runs]
            )
            with np.errstate(all="ignore"):
                have = ~np.all(np.isnan(curves), axis=0)
                mean = np.full(grid.size, np.nan)
                low, high = mean.copy(), mean.copy()
                mean[have] = np.nanmean(curves[:, have], axis=0)
                low[have] = np.nanmin(curves[:, have], axis=0)
                high[have] = np.nanmax(curves[:, have], axis=0)
            colour = colours.get(method)
            ax.plot(grid, mean, color=colour, lw=1.6, label=f"{method} ({len(runs)} runs)")
            ax.fill_between(grid, low, high, color=colour, alpha=0.15, lw=0)
        if title.startswith("primitive steps /"):
            ax.axhline(1.0, color="black", ls=":", lw=1.0, label="oracle")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("budget spent (environment steps)")
        ax.xaxis.set_major_formatter(FuncFormatter(_steps_label))
        ax.grid(alpha=0.25)
    axes[0, 0].legend(fontsize=8)
    figure.suptitle(
        f"{config.world}: moving average over {config.smooth} episodes "
        "(mean over runs, band: their range)",
        fontsize=11,
    )
    figure.tight_layout()
    with durable.written_at(path) as target:
        figure.savefig(target)
    return path
