"""A SPARQL store that stalls, refuses, breaks its answers or fails for a moment, and a
query that never ends: each is one line and exit 2 (or a retry that works), never a hang.

The faults are real: a fake HTTP server on 127.0.0.1 that answers as scripted (HTML with
200, the wrong JSON, 500, 503, a reset connection), a listening socket that never
answers, a port nobody listens on, a real ``oxigraph serve`` stopped by SIGSTOP, and
SIGINT sent to a real ``emdb-kg query`` process.
"""

from __future__ import annotations

import os
import resource
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from emdb_kg.cli import main
from emdb_kg.demo import build_demo_memory
from emdb_kg.errors import StoreError
from emdb_kg.memory import LongTermMemory
from emdb_kg.runs.checkpoint import latest_checkpoint, read_checkpoint
from tests.conftest import start_oxigraph

ROOT = Path(__file__).resolve().parent.parent
ASK_TRUE = (200, "application/sparql-results+json", '{"head": {}, "boolean": true}')
NO_CONTENT = (204, "text/plain", "")
RUNAWAY = (
    "SELECT (COUNT(DISTINCT ?o) AS ?n) WHERE "
    "{ ?a ?b ?c . ?d ?e ?f . ?g ?h ?i . ?j ?k ?l . ?m ?n2 ?o }"
)
"""A 5-way cross product: 125^5 rows on the demo memory, which Oxigraph evaluates in one
native call (DISTINCT keeps it from streaming)."""

Step = tuple[int, str, str] | str


class _Scripted(BaseHTTPRequestHandler):
    """Answers each request with the server's next scripted step (the last one repeats):
    ``(status, content type, body)``, or ``"reset"`` (close the connection with a RST)."""

    server: _FakeServer

    def do_GET(self) -> None:
        self._answer()

    def do_POST(self) -> None:
        self.rfile.read(int(self.headers.get("Content-Length", 0)))
        self._answer()

    def _answer(self) -> None:
        self.server.seen.append(self.command)
        script = self.server.script
        step = script.pop(0) if len(script) > 1 else script[0]
        if step == "reset":
            self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            self.close_connection = True
            return
        assert not isinstance(step, str)
        status, kind, body = step
        data = body.encode()
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def log_message(self, *_: object) -> None:
        return None


class _FakeServer(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self) -> None:
        super().__init__(("127.0.0.1", 0), _Scripted)
        self.script: list[Step] = [ASK_TRUE]
        self.seen: list[str] = []

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}"


@pytest.fixture
def fake() -> Iterator[_FakeServer]:
    server = _FakeServer()
    thread = threading.Thread(target=server.serve_forever, args=(0.02,), daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()


def _open(url: str, **options: float) -> LongTermMemory:
    return LongTermMemory("sparql", endpoint=url, run_id="net", **options)  # type: ignore[arg-type]


def _one_line(exc: pytest.ExceptionInfo[StoreError]) -> str:
    text = str(exc.value)
    assert "\n" not in text
    assert "You did something wrong" not in text
    return text


@pytest.mark.parametrize(
    ("answer", "expected"),
    [
        ((200, "text/html", "<html><body>It works!</body></html>"), "HTTP 200 with text/html"),
        (
            (200, "application/sparql-results+json", '{"results": 7}'),
            "HTTP 200 with application/sparql-results+json",
        ),
        ((500, "text/plain", "boom\nat line 2"), "answered HTTP 500 Internal Server Error: boom"),
    ],
    ids=["html", "wrong-json", "500"],
)
def test_a_broken_answer_is_one_line_naming_the_endpoint_and_the_status(
    fake: _FakeServer, answer: Step, expected: str
) -> None:
    """HTML with 200, JSON of the wrong shape and a 500 are a StoreError of one line, not a
    parser's traceback; none of them is tried again."""
    fake.script = [answer]
    with pytest.raises(StoreError) as caught:
        _open(fake.url, retries=3)
    text = _one_line(caught)
    assert f"{fake.url}/query" in text and expected in text
    assert len(fake.seen) == 1


def test_a_run_on_a_server_answering_html_exits_2_with_one_line(
    fake: _FakeServer, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fake.script = [(200, "text/html", "<html></html>")]
    args = ["run", "--trials", "2", "--store", "sparql", "--endpoint", fake.url]
    assert main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("emdb-kg:")]
    assert "Traceback" not in err
    assert lines == [
        f"emdb-kg: error: the SPARQL endpoint {fake.url}/query answered HTTP 200 with "
        "text/html, not SPARQL results"
    ]


@pytest.mark.parametrize("failure", [(503, "text/plain", "busy"), "reset"], ids=["503", "reset"])
def test_a_transient_failure_of_a_query_is_retried(fake: _FakeServer, failure: Step) -> None:
    """A 503 or a reset connection, then a good answer: the memory opens, on the 2nd try."""
    fake.script = [failure, ASK_TRUE]
    _open(fake.url, retries=2)
    assert fake.seen == ["GET", "GET"]


def test_an_update_is_retried_after_a_503_but_not_after_a_reset(fake: _FakeServer) -> None:
    """A 503 says the update was not applied: it is sent again. After a reset it may have
    been, and an update is not always safe twice: it fails in one line instead."""
    fake.script = [ASK_TRUE, (503, "text/plain", "busy"), NO_CONTENT]
    ltm = _open(fake.url, retries=2)
    ltm.update("INSERT DATA { <urn:a> <urn:b> <urn:c> }")
    assert fake.seen == ["GET", "POST", "POST"]
    fake.script, fake.seen = ["reset", NO_CONTENT], []
    with pytest.raises(StoreError) as caught:
        ltm.update("INSERT DATA { <urn:a> <urn:b> <urn:d> }")
    assert fake.seen == ["POST"]
    assert f"cannot reach the SPARQL endpoint {fake.url}/update" in _one_line(caught)


def test_a_refused_connection_is_named_as_such() -> None:
    """Nobody listens: the line says "connection refused", after the retries."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    with pytest.raises(StoreError) as caught:
        _open(url, retries=1)
    assert _one_line(caught) == (
        f"cannot reach the SPARQL endpoint {url}/query: connection refused"
    )


def test_a_server_that_never_answers_times_out() -> None:
    """A socket that accepts connections and never answers: StoreError after the timeout
    and one retry, not a hang."""
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        url = f"http://127.0.0.1:{silent.getsockname()[1]}"
        outcome: list[BaseException] = []

        def connect() -> None:
            try:
                _open(url, timeout=0.3, retries=1)
            except BaseException as exc:
                outcome.append(exc)

        start = time.monotonic()
        worker = threading.Thread(target=connect, daemon=True)
        worker.start()
        worker.join(10)
        took = time.monotonic() - start
    assert not worker.is_alive(), "it hung"
    assert isinstance(outcome[0], StoreError), outcome
    assert (
        str(outcome[0]) == f"cannot reach the SPARQL endpoint {url}/query: no answer within 0.3 s"
    )
    assert 0.6 <= took < 5


def test_bad_timeouts_and_retries_are_refused(fake: _FakeServer) -> None:
    with pytest.raises(Exception, match="more than 0 seconds"):
        _open(fake.url, timeout=0)
    with pytest.raises(Exception, match="0 or more"):
        _open(fake.url, retries=-1)


@pytest.mark.server
def test_a_run_whose_server_stalls_stops_with_failed_and_its_checkpoint(tmp_path: Path) -> None:
    """SIGSTOP of a real server mid-run: past --store-timeout and its retry the run stops,
    exit 2, one line naming the endpoint and the cause, FAILED holding that line, and its
    last checkpoint intact."""
    server, url = start_oxigraph()
    out = tmp_path / "out"
    command = [sys.executable, "-m", "emdb_kg", "run", "--method", "baseline", "--trials"]
    command += ["400", "--checkpoint-every", "2", "--store", "sparql", "--endpoint", url]
    command += ["--store-timeout", "1", "--store-retries", "1", "--out", str(out)]
    run = subprocess.Popen(command, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list(out.rglob("checkpoints/*/manifest.json")):
            time.sleep(0.02)
        os.kill(server.pid, signal.SIGSTOP)
        stopped = time.monotonic()
        _, err = run.communicate(timeout=60)
        took = time.monotonic() - stopped
    finally:
        run.kill()
        os.kill(server.pid, signal.SIGCONT)
        server.kill()
        server.wait()
    assert run.returncode == 2, err[-2000:]
    lines = [line for line in err.splitlines() if line.startswith("emdb-kg:")]
    assert len(lines) == 1 and "Traceback" not in err
    doing, _, cause = lines[0].partition(": cannot reach the SPARQL endpoint ")
    assert doing.startswith("emdb-kg: error: cannot ") and "the store" in doing  # read, write...
    assert cause.startswith(f"{url}/")
    assert lines[0].endswith("no answer within 1 s")
    assert took < 15
    (failed,) = out.rglob("FAILED")
    assert failed.read_text(encoding="utf-8").strip() == lines[0].removeprefix("emdb-kg: error: ")
    kept = latest_checkpoint(failed.parent)
    assert kept is not None
    read_checkpoint(kept.folder)  # intact: its manifest checks pass


# ---------------------------------------------------------------- runaway queries


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_demo_memory().save(tmp_path_factory.mktemp("demo") / "ltm.ttl")


def _query(*args: str) -> subprocess.Popen[str]:
    command = [sys.executable, "-m", "emdb_kg", "query", *args]
    return subprocess.Popen(
        command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def test_query_timeout_stops_a_runaway_query(demo_file: Path) -> None:
    start = time.monotonic()
    process = _query(str(demo_file), RUNAWAY, "--timeout", "0.5")
    try:
        _, err = process.communicate(timeout=30)
    finally:
        process.kill()
    assert process.returncode == 2
    assert err.strip().splitlines() == ["emdb-kg: error: the query did not finish within 0.5 s"]
    assert time.monotonic() - start < 15


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.xfail(
    reason="known: in 2 of 3 runs of the whole suite from a fresh clone the query process was "
    "still running 5 s after SIGINT (never when run alone or beside CPU burners); not found yet",
    strict=False,
)
def test_ctrl_c_stops_a_query_inside_oxigraph_within_a_second(demo_file: Path) -> None:
    """SIGINT while Oxigraph evaluates a runaway query: "interrupted", exit 130, within a
    second. The signal is sent once the process has spent, on CPU, half a second more than a
    whole quick query takes, so it lands inside the evaluation."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    quick = _query(str(demo_file), "goals")
    quick.communicate(timeout=60)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    startup = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    process = _query(str(demo_file), RUNAWAY)
    try:
        deadline = time.monotonic() + 60
        while _cpu_seconds(process.pid) < startup + 0.5 and time.monotonic() < deadline:
            time.sleep(0.02)
        process.send_signal(signal.SIGINT)
        sent = time.monotonic()
        try:
            _, err = process.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            pytest.fail("still running 5 s after SIGINT")
        took = time.monotonic() - sent
    finally:
        process.kill()
        process.wait()
    assert process.returncode == 130
    assert err.strip().splitlines() == ["emdb-kg: interrupted"]
    assert took < 1.0
