"""The ``emdb-kg`` command line.

``main(argv)`` returns an exit code, so tests call it in-process. Every error
the toolkit raises on purpose (:class:`~emdb_kg.errors.EmdbError`) becomes one
line on stderr and exit code 2; a SHACL violation found by ``validate`` is
exit code 1.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import logging
import re
import sys
import traceback
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import NoReturn

from rdflib import Literal, URIRef
from rdflib.term import Node

from emdb_kg import __version__, durable
from emdb_kg.abandon import abandonable, leave
from emdb_kg.errors import (
    BusyError,
    ConfigError,
    EmdbError,
    InputError,
    OutputError,
    QueryError,
    WorldError,
)
from emdb_kg.memory import BACKENDS, LongTermMemory, QueryResult
from emdb_kg.memory.oxterms import check_iri
from emdb_kg.memory.remote import DEFAULT_RETRIES, DEFAULT_TIMEOUT
from emdb_kg.runs.pool import BACKENDS as RUN_BACKENDS

__all__ = ["console_main", "main", "parse_binding"]

_VAR = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_INT = re.compile(r"^[+-]?\d+$")
_FLOAT = re.compile(r"^[+-]?(\d+\.\d*|\.\d+|\d+)([eE][+-]?\d+)?$")
_CURIE = re.compile(r"^([A-Za-z][A-Za-z0-9_-]*):([A-Za-z0-9_./#-]*)$")


def parse_binding(text: str, memory: LongTermMemory) -> tuple[str, Node]:
    """Parse ``name=value`` from the command line into a variable and an RDF term.

    ``<...>`` is an IRI, ``prefix:local`` a prefixed IRI (``emdb:``, ``mem:``
    and the graph's other prefixes), a number a typed literal, ``"..."`` a
    string; anything else is a plain string literal. The value is always
    bound, never spliced into the query text.
    """
    name, sep, value = text.partition("=")
    if not sep or not _VAR.match(name):
        raise QueryError(f"binding {text!r} is not of the form name=value")
    if value.startswith("<"):
        if not value.endswith(">") or len(value) < 3:
            raise QueryError(f"binding {name!r}: {value!r} is not a well-formed <IRI>")
        return name, _checked_iri(name, value[1:-1])
    match = _CURIE.match(value)
    if match:
        namespaces = dict(memory.graph.namespace_manager.namespaces())
        base = namespaces.get(match.group(1))
        if base is None:
            raise QueryError(f"binding {name!r}: unknown prefix {match.group(1)!r}")
        return name, _checked_iri(name, str(base) + match.group(2))
    try:
        if _INT.match(value):
            return name, Literal(int(value))
        if _FLOAT.match(value):
            return name, Literal(float(value))
    except (ValueError, OverflowError) as exc:
        raise QueryError(
            f"binding {name!r}: {value[:20]}... is not a usable number ({exc})"
        ) from exc
    if len(value) >= 2 and value[0] == value[-1] == '"':
        return name, Literal(value[1:-1])
    return name, Literal(value)


def _checked_iri(name: str, iri: str) -> URIRef:
    """``iri`` as a term, if a store can hold it (as the query would find out, later)."""
    try:
        check_iri(iri)
    except ValueError as exc:
        raise QueryError(f"binding {name!r}: {exc}") from None
    return URIRef(iri)


# ---------------------------------------------------------------- output


def _short(term: Node | None, memory: LongTermMemory) -> str:
    """A term for a table cell: IRIs as ``prefix:local`` where a bound prefix fits."""
    if term is None:
        return ""
    if isinstance(term, URIRef):
        text = str(term)
        best = ""
        for prefix, base in memory.graph.namespace_manager.namespaces():
            if text.startswith(str(base)) and len(str(base)) > len(best):
                best, name = str(base), prefix
        local = text[len(best) :]
        if best and _CURIE.match(f"{name}:{local}"):
            return f"{name}:{local}"
        return f"<{text}>"
    return str(term)


def _render(result: QueryResult, fmt: str, memory: LongTermMemory) -> str:
    if fmt == "json":
        return json.dumps(result.values(), indent=2, default=str)
    if fmt == "csv":
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(result.columns)
        writer.writerows(["" if t is None else str(t) for t in row] for row in result.rows)
        return buffer.getvalue().rstrip("\n")
    cells = [[_short(t, memory) for t in row] for row in result.rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(result.columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(result.columns, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    lines.append(f"({len(cells)} row{'s' if len(cells) != 1 else ''})")
    return "\n".join(line.rstrip() for line in lines)


# ---------------------------------------------------------------- commands


def _load(args: argparse.Namespace) -> LongTermMemory:
    path = Path(args.file)
    if not path.is_file():
        raise InputError(f"no such file: {path}")
    return LongTermMemory.load(path, backend=args.backend)


def _cmd_query(args: argparse.Namespace) -> int:
    if args.timeout < 0:
        raise ConfigError("--timeout must be >= 0 seconds (0: no limit)")
    memory = _load(args)
    bindings = dict(parse_binding(b, memory) for b in args.bind)
    result = abandonable(
        lambda: memory.query(args.query, **bindings),
        seconds=args.timeout or None,
        what="the query",
    )
    print(_render(result, args.format, memory))
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    report = _load(args).validate()
    if report.conforms:
        print(f"{args.file}: conforms to the e-MDB shapes")
        return 0
    print(report.text)
    return 1


def _cmd_info(args: argparse.Namespace) -> int:
    memory = _load(args)
    result = memory.query("node_counts")
    print(f"{args.file}: {len(memory)} triples, run {memory.run_id!r}")
    print(_render(result, "table", memory))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from emdb_kg.demo import build_demo_memory

    out = Path(args.out)
    memory = build_demo_memory(backend=args.backend)
    path = memory.save(out / "ltm.ttl")
    report = memory.validate()
    print(f"wrote {path} ({len(memory)} triples); SHACL conforms: {report.conforms}")
    print(_render(memory.query("goals"), "table", memory))
    print(_render(memory.query("goal_tree"), "table", memory))
    return 0 if report.conforms else 1


def _run_memory(
    args: argparse.Namespace, run_id: str, identity: str, held: ExitStack
) -> LongTermMemory:
    """The memory a run writes to: embedded by default, or on an endpoint the graph named
    by the run's ``identity``, claimed for this process until ``held`` closes."""
    from emdb_kg.runs.ownership import GraphClaim

    if args.store == "sparql":
        if not args.endpoint:
            raise ConfigError("--store sparql needs --endpoint URL")
        memory = LongTermMemory(
            "sparql",
            endpoint=args.endpoint,
            run_id=run_id,
            graph=identity,
            timeout=args.store_timeout,
            retries=args.store_retries,
        )
        held.enter_context(GraphClaim(memory, identity))
        return memory
    if args.endpoint:
        raise ConfigError("--endpoint goes with --store sparql")
    return LongTermMemory(args.store, run_id=run_id)


def _report(bar: object, label: str, result: object, folder: Path) -> None:
    trials = result.trials  # type: ignore[attr-defined]
    tail = trials[-min(100, len(trials)) :]
    mean = sum(r.iterations for r in tail) / len(tail)
    bar.write(  # type: ignore[attr-defined]
        f"{label}: {mean:.2f} iterations per trial over the last {len(tail)} trials -> {folder}"
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from emdb_kg.config import load_config, preset
    from emdb_kg.runs.experiments import resume_run, run_is_written, run_one, write_run
    from emdb_kg.runs.ownership import RunLock, new_run_id, run_folder

    if args.runs < 1 or args.trials < 1:
        raise ConfigError("--runs and --trials must be at least 1")
    if args.checkpoint_every < 0:
        raise ConfigError("--checkpoint-every must be >= 0")
    if args.resume:
        given = Path(args.resume)
        # given a checkpoint: its run is two levels up
        folder = given.parent.parent if (given / "manifest.json").is_file() else given
        if not folder.is_dir():
            raise InputError(f"no usable checkpoint in {given}")
        with ExitStack() as held:
            held.enter_context(RunLock(folder))
            bar = held.enter_context(tqdm(unit="trial", desc="resume"))

            def open_memory(run_id: str, identity: str) -> LongTermMemory:
                return _run_memory(args, run_id, identity, held)

            try:
                result = resume_run(
                    given,
                    progress=lambda _r: bar.update(1),
                    checkpoint_every=args.checkpoint_every,
                    open_memory=open_memory if args.store == "sparql" else None,
                    world_modules=tuple(args.world_module),
                )
                if not run_is_written(result, folder):  # a complete run is read, not rewritten
                    write_run(result, folder)
                durable.remove(folder / "FAILED")
                durable.remove(folder / "error.log")
            except EmdbError:
                _mark_failed(folder)
                raise
            _report(bar, f"resumed {folder}", result, folder)
        return 0
    config = load_config(args.config, base=args.method) if args.config else preset(args.method)
    options = dict(_option(text) for text in args.world_option)
    if args.curriculum is not None:
        options["curriculum"] = args.curriculum
    out = durable.check_writable(args.out)  # before the first trial, not at the first write
    with tqdm(total=args.runs * args.trials, unit="trial", desc=config.name) as bar:
        for k in range(args.runs):
            seed = args.seed + k
            folder = run_folder(out, config.name, seed)
            identity = new_run_id(config.name, seed)
            with ExitStack() as held:
                ltm = _run_memory(args, f"{config.name}-{seed}", identity, held)
                held.enter_context(RunLock(folder, identity))
                try:
                    result = run_one(
                        config,
                        seed,
                        trials=args.trials,
                        world=args.world,
                        world_options=options,
                        world_modules=tuple(args.world_module),
                        progress=lambda _r: bar.update(1),
                        ltm=ltm,
                        folder=folder,
                        checkpoint_every=args.checkpoint_every,
                        from_memory=args.from_memory,
                        identity=identity,
                    )
                    write_run(result, folder)
                except EmdbError:
                    _mark_failed(folder)
                    raise
                durable.remove(folder / "FAILED")
                durable.remove(folder / "error.log")  # an earlier failure's
            _report(bar, f"{config.name} run {k} (seed {seed})", result, folder)
    return 0


def _option(text: str) -> tuple[str, str]:
    """``KEY=VALUE`` of ``--world-option``."""
    key, sep, value = text.partition("=")
    if not sep or not _VAR.match(key):
        raise ConfigError(f"--world-option {text!r} is not of the form KEY=VALUE")
    return key, value


def _cmd_worlds(args: argparse.Namespace) -> int:
    from emdb_kg.runs.worlds import import_modules, world_names

    import_modules(args.world_module)
    for name in world_names():
        print(name)
    return 0


def _mark_failed(folder: Path) -> None:
    """Leave a visible marker in a run folder whose run stopped on an error, if the disk
    lets it be written (the error itself is what the user reads); not in one that was
    refused a graph another run holds: it never started."""
    error = sys.exc_info()[1]
    if isinstance(error, BusyError):
        return
    _log_world_error(folder, error)
    if folder.is_dir():
        with contextlib.suppress(OutputError):
            durable.write_text(folder / "FAILED", f"{error}\n")


def _log_world_error(folder: Path, error: BaseException | None) -> None:
    """Write what a world raised, with its traceback, to ``error.log`` in its run folder
    (made if the world failed before the run began): the terminal gets one line, that names
    the file."""
    if not isinstance(error, WorldError) or error.__cause__ is None:
        return
    log = folder / "error.log"
    try:
        durable.make_folder(folder)
        durable.write_text(log, "".join(traceback.format_exception(error)))
    except OutputError:
        return
    error.log = log


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from emdb_kg.runs.reproduce import reproduce

    summary = reproduce(
        args.out,
        runs=args.runs,
        trials=args.trials,
        seed=args.seed,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        methods=[m for m in args.methods.split(",") if m],
        redraw=args.redraw,
    )
    print(
        f"{'method':<10} {'last 100 trials':>16} {'across runs':>12} {'/ oracle':>9} {'paper':>6}"
    )
    paper = summary["_meta"]["paper"]
    for method, row in summary.items():
        if method.startswith("_"):
            continue
        print(
            f"{method:<10} {row['last100_mean']:>16.2f} {row['last100_std']:>12.2f} "
            f"{row['oracle_ratio'] or float('nan'):>9.2f} {paper.get(method, '-'):>6}"
        )
    print(f"wrote {args.out}/figure4.png, summary.json, table2.md, goal-tree-*.html")
    return 0


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from emdb_kg.runs.benchmark import BenchmarkConfig, redraw_curves, run_benchmark

    if args.redraw:
        print(f"wrote {redraw_curves(args.out)}")
        return 0
    if args.world is None:
        raise ConfigError("name a world: --world NAME (or --redraw an earlier --out)")

    config = BenchmarkConfig(
        world=args.world,
        runs=args.runs,
        steps=args.steps,
        seed=args.seed,
        methods=tuple(m.strip() for m in args.methods.split(",") if m.strip()),
        world_options=dict(_option(text) for text in args.world_option),
        world_modules=tuple(args.world_module),
        from_memory=args.from_memory,
    )
    run_benchmark(
        config, args.out, workers=args.workers, backend=args.backend, address=args.address
    )
    print((Path(args.out) / "table.md").read_text(encoding="utf-8"))
    print(f"wrote {args.out}/curves.png, table.md, table.json, episodes/, emdb/")
    return 0


def _cmd_viz(args: argparse.Namespace) -> int:
    from emdb_kg.viz import goal_tree_html

    if Path(args.out).resolve() == Path(args.file).resolve():
        raise InputError(f"--out {args.out} would overwrite the memory it draws")
    memory = _load(args)
    counts = goal_tree_html(memory, args.out, title=f"Goal tree of {args.file}")
    handovers = f", {counts['handovers']} measured hand-overs" if "handovers" in counts else ""
    print(
        f"wrote {args.out}: {counts['nodes']} goals, {counts['edges']} links "
        f"({counts['bottom_up']} bottom-up){handovers}"
    )
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="emdb-kg",
        description="A robot's lifelong memory as a knowledge graph, with sub-goal discovery.",
    )
    parser.add_argument("--version", action="version", version=f"emdb-kg {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def file_command(
        name: str, help_text: str, handler: Callable[..., int]
    ) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("file", metavar="FILE", help="a saved memory (.ttl or .nt)")
        p.add_argument(
            "--backend", choices=[b for b in BACKENDS if b != "sparql"], default="oxigraph"
        )
        p.set_defaults(handler=handler, abandonable=True)  # Ctrl-C works inside Oxigraph
        return p

    q = file_command("query", "run a SPARQL query over a saved memory", _cmd_query)
    q.add_argument(
        "query", metavar="QUERY", help="a named query (goals, goal_tree, ...), a .rq file or text"
    )
    q.add_argument(
        "--bind",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="bind a query variable: <iri>, prefix:local, a number or a string",
    )
    q.add_argument("--format", choices=["table", "csv", "json"], default="table")
    q.add_argument(
        "--timeout",
        type=float,
        default=60.0,
        metavar="S",
        help="give up on a query still running after S seconds (default 60; 0: no limit)",
    )
    file_command("validate", "check a saved memory against the e-MDB SHACL shapes", _cmd_validate)
    file_command("info", "count a saved memory's nodes by class", _cmd_info)

    r = sub.add_parser("run", help="run one method of the paper's experiments in a world")
    r.add_argument(
        "--method",
        default="combined",
        help="baseline, top-down, combined or lifelong (or an ablation: only-links, ...)",
    )
    r.add_argument("--runs", type=int, default=1, help="how many runs (seeds S, S+1, ...)")
    r.add_argument("--trials", type=int, default=750, help="trials per run (the paper: 750)")
    r.add_argument("--seed", type=int, default=0, help="the first run's seed")
    r.add_argument("--out", default="results", help="writes OUT/<method>/seed-<seed>/")
    r.add_argument(
        "--config", default=None, metavar="FILE.toml", help="override the method's values"
    )
    r.add_argument(
        "--world",
        default="fruit-shop",
        metavar="NAME",
        help="a registered world (emdb-kg worlds lists them), e.g. gym:ENV_ID",
    )
    r.add_argument(
        "--world-module",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE first (it may register Gymnasium envs or worlds)",
    )
    r.add_argument(
        "--world-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option of the world's factory",
    )
    r.add_argument(
        "--curriculum",
        choices=["paper", "classify"],
        default=None,
        help="the fruit shop's curriculum: the paper's four phases, or the classify mission alone",
    )
    r.add_argument(
        "--checkpoint-every",
        type=int,
        default=50,
        metavar="N",
        help="write a checkpoint every N trials and at the end (0: never)",
    )
    r.add_argument(
        "--resume",
        default=None,
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR from its newest good checkpoint",
    )
    r.add_argument(
        "--from-memory",
        default=None,
        metavar="CHECKPOINT",
        help="start from an earlier run's memory (a checkpoint or run folder)",
    )
    r.add_argument(
        "--store",
        choices=list(BACKENDS),
        default="oxigraph",
        help="where the memory lives while the run goes on",
    )
    r.add_argument(
        "--endpoint", default=None, metavar="URL", help="the SPARQL endpoint (--store sparql)"
    )
    r.add_argument(
        "--store-timeout",
        type=float,
        default=DEFAULT_TIMEOUT,
        metavar="S",
        help=f"seconds a request to the endpoint may wait for it (default {DEFAULT_TIMEOUT:g})",
    )
    r.add_argument(
        "--store-retries",
        type=int,
        default=DEFAULT_RETRIES,
        metavar="N",
        help="tries again a request the endpoint failed, with backoff, up to N times "
        f"(default {DEFAULT_RETRIES})",
    )
    r.set_defaults(handler=_cmd_run)

    w = sub.add_parser("worlds", help="list the registered worlds")
    w.add_argument("--world-module", action="append", default=[], metavar="MODULE")
    w.set_defaults(handler=_cmd_worlds)

    def pool_options(p: argparse.ArgumentParser) -> None:
        """Where a command's independent runs go (:func:`emdb_kg.runs.pool.run_tasks`)."""
        p.add_argument(
            "--backend",
            choices=RUN_BACKENDS,
            default="process",
            help="process: a local process pool of --workers; ray: Ray tasks, on a local Ray "
            "of --workers CPUs or the cluster at --address",
        )
        p.add_argument("--address", default=None, help="an existing Ray cluster (ray backend)")

    rp = sub.add_parser(
        "reproduce", help="the paper's experiments: Figure 4, Table 2 and the goal trees"
    )
    rp.add_argument("--out", default="results", help="output folder")
    rp.add_argument("--runs", type=int, default=10, help="runs per method (the paper: 10)")
    rp.add_argument("--trials", type=int, default=750, help="trials per run (the paper: 750)")
    rp.add_argument("--seed", type=int, default=0, help="run k of each method uses seed+k")
    rp.add_argument("--workers", type=int, default=None, help="parallel runs (default: 2)")
    pool_options(rp)
    rp.add_argument(
        "--methods",
        default="baseline,top-down,combined,lifelong",
        help="comma-separated methods (or ablations such as only-fade)",
    )
    rp.add_argument(
        "--redraw", action="store_true", help="redraw the figure and tables from the runs in OUT"
    )
    rp.set_defaults(handler=_cmd_reproduce)

    b = sub.add_parser(
        "benchmark", help="e-MDB against PPO and DQN in one world, on one budget of env steps"
    )
    b.add_argument("--world", metavar="NAME", help="a registered world")
    b.add_argument("--runs", type=int, default=2, help="runs per method (seeds S, S+1, ...)")
    b.add_argument("--steps", type=int, default=30_000, help="primitive env steps per run")
    b.add_argument("--seed", type=int, default=0, help="the first run's seed")
    b.add_argument(
        "--methods",
        default="combined,top-down,lifelong,ppo,dqn,random",
        help="comma-separated methods",
    )
    b.add_argument("--out", default="results/benchmark", help="output folder")
    b.add_argument("--workers", type=int, default=1, help="runs at once (default 1)")
    pool_options(b)
    b.add_argument(
        "--from-memory",
        metavar="FOLDER",
        help="an earlier benchmark's output: each e-MDB run starts from the memory "
        "its method and seed left there",
    )
    b.add_argument(
        "--redraw", action="store_true", help="draw --out's curves again from its episodes"
    )
    b.add_argument("--world-module", action="append", default=[], metavar="MODULE")
    b.add_argument("--world-option", action="append", default=[], metavar="KEY=VALUE")
    b.set_defaults(handler=_cmd_benchmark)

    v = file_command("viz", "draw a saved memory's goal tree as an HTML page", _cmd_viz)
    v.add_argument("--out", required=True, metavar="FILE.html", help="the page to write")

    d = sub.add_parser("demo", help="build, validate and query a small example memory")
    d.add_argument("--out", default="results/demo", help="output folder")
    d.add_argument("--backend", choices=[b for b in BACKENDS if b != "sparql"], default="oxigraph")
    d.set_defaults(handler=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; return the exit code: 0 ok, 1 a finding (SHACL violations), 2 an error."""
    # rdflib logs ill-typed literals (valid RDF) with a traceback; the CLI's messages suffice
    logging.getLogger("rdflib").setLevel(logging.ERROR)
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on usage errors, 0 on --help
        return int(exc.code or 0)
    try:
        if getattr(args, "abandonable", False):
            return int(abandonable(lambda: args.handler(args)))
        return int(args.handler(args))
    except EmdbError as exc:  # one line, with the run it came from if a worker's
        notes = getattr(exc, "__notes__", None) or []
        where = f" ({'; '.join(notes)})" if notes else ""
        print(f"emdb-kg: error: {exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("emdb-kg: interrupted", file=sys.stderr)
        return 130


def console_main() -> NoReturn:
    """The ``emdb-kg`` program: :func:`main` on ``sys.argv``, then exit with its code (at
    once if a query was abandoned, so Ctrl-C or ``--timeout`` end it within a second)."""
    leave(main())


if __name__ == "__main__":  # pragma: no cover
    console_main()
