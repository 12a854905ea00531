"""Independent runs on several cores: in this process, a local process pool, or Ray.

Both the reproduction and the benchmark are lists of runs, each a pure
function of its arguments (method, seed, length), so where a run executes
changes nothing in its result; :func:`run_tasks` only decides where.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

from emdb_kg.errors import ConfigError

__all__ = ["BACKENDS", "run_tasks"]

BACKENDS = ("process", "ray")

_R = TypeVar("_R")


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
    """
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
            finished(ray.get(ready[0]))
        return results
    if backend != "process":
        raise ConfigError(f"unknown backend {backend!r}; choose {' or '.join(BACKENDS)}")
    if workers <= 1:
        for a in arguments:
            finished(task(*a))
        return results
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(task, *a) for a in arguments]
        for future in as_completed(futures):
            finished(future.result())
    return results
