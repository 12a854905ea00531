"""Independent runs on several cores: in this process, a local process pool, or Ray.

Both the reproduction and the benchmark are lists of runs, each a pure
function of its arguments (method, seed, length), so where a run executes
changes nothing in its result; :func:`run_tasks` only decides where.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager, suppress
from typing import Any, TypeVar

from emdb_kg.errors import ConfigError

__all__ = ["BACKENDS", "check_backend", "naming_run", "run_tasks"]

BACKENDS = ("process", "ray")

_R = TypeVar("_R")


def check_backend(backend: str, address: str | None) -> None:
    """Refuse, before any run starts, a backend that is not one of :data:`BACKENDS` and an
    ``address`` (a Ray cluster's) without the ray backend."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; choose {' or '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ConfigError(f"--address {address} is a Ray cluster's: add --backend ray")


@contextmanager
def naming_run(method: str, seed: int) -> Iterator[None]:
    """An error raised inside says which run it came from (a note, which crosses the
    process pool with it), since it reaches the command among many runs."""
    try:
        yield
    except Exception as exc:
        exc.add_note(f"in the run of {method}, seed {seed}")
        raise


def run_tasks(
    task: Callable[..., _R],
    arguments: Sequence[tuple[Any, ...]],
    *,
    workers: int,
    done: Callable[[_R], None],
    backend: str = "process",
    address: str | None = None,
) -> list[_R]:
    """``task(*a)`` for every ``a`` of ``arguments``, ``done`` called on each result as it
    arrives; the results in the order they finished.

    ``task`` must be a module-level function (it is pickled to the workers).
    With ``workers <= 1`` and the process backend, everything runs here, in order.
    ``backend`` and ``address`` are checked by :func:`check_backend`. A task's error is
    raised here as the task raised it, on either backend, as soon as it arrives: the
    tasks not started are cancelled, and only those already running are waited for (a
    pool left to drain would run every queued task before the error is seen).
    """
    check_backend(backend, address)
    results: list[_R] = []

    def finished(result: _R) -> None:
        results.append(result)
        done(result)

    if backend == "ray":
        try:
            import ray
        except ImportError as exc:
            raise ConfigError(
                "the ray backend needs the 'distributed' extra (pip install ray)"
            ) from exc
        if not ray.is_initialized():
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, log_to_driver=False, include_dashboard=False)
        remote = ray.remote(num_cpus=1)(task)
        pending = [remote.remote(*a) for a in arguments]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            try:
                result = ray.get(ready[0])
            except ray.exceptions.RayTaskError as error:  # the task's own error, as a pool's
                for ref in pending:  # stopped and waited for: nothing runs on, nothing is logged
                    ray.cancel(ref)
                for ref in pending:
                    with suppress(ray.exceptions.RayError):
                        ray.get(ref)
                if error.cause is None:
                    raise
                raise error.cause from error
            finished(result)
        return results
    if workers <= 1:
        for a in arguments:
            finished(task(*a))
        return results
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(task, *a) for a in arguments]
        try:
            for future in as_completed(futures):
                finished(future.result())
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
    return results
