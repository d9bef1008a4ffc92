"""Where batch tasks run. One module per backend, one signature, one registry (qpsolvers' shape).

Every backend module exposes ``executor(jobs: int, *, address: str | None = None) ->
concurrent.futures.Executor``: ``submit(fn, *args)`` returns a standard
`concurrent.futures.Future`, so the batch (`jobs.fleet`) and the sweep drive every backend with
the same `concurrent.futures.wait` loop. ``fn`` and its arguments must be picklable and
importable by module path in the worker (top-level functions of an installed package).

Executors also have ``terminate()``: stop now, running tasks included (an interrupted batch),
and ``capacity``: how many tasks run at once (a batch keeps that many in flight).

* ``local``: a `ProcessPoolExecutor` of ``jobs`` processes on this machine (spawned, or forked
  from a fork server that loaded the planners once: `jobs.backends.local.start_fork_server`).
* ``ray``: Ray tasks on a local or existing Ray cluster (optional extra ``pip install
  "ehmpp[ray]"``); ``address`` is the cluster (``ray://host:10001`` or ``auto``).
"""

from __future__ import annotations

import importlib
from concurrent.futures import Executor, as_completed
from typing import Any, Callable, Sequence, TypeVar

from planner.errors import UserError
from replay.atomic import signals_deferred

T = TypeVar("T")

# name -> module (imported on first use: the ray module must not import ray until asked)
BACKENDS: dict[str, str] = {"local": "jobs.backends.local", "ray": "jobs.backends.ray"}


def backend_names() -> tuple[str, ...]:
    """Names of the registered backends."""
    return tuple(BACKENDS)


def get_backend(name: str) -> Callable[..., Executor]:
    """The ``executor`` factory of backend ``name`` (`UserError` for an unknown name)."""
    if name not in BACKENDS:
        raise UserError("--backend", f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    return importlib.import_module(BACKENDS[name]).executor


def make_executor(name: str, jobs: int, *, address: str | None = None) -> Executor:
    """An executor of backend ``name`` running up to ``jobs`` tasks at once."""
    if jobs < 1:
        raise UserError("--jobs", f"must be >= 1, got {jobs}")
    if address is not None and name != "ray":
        raise UserError("--ray-address", "only applies with --backend ray")
    return get_backend(name)(jobs, address=address)


def run_tasks(fn: Callable[[Any], T], tasks: Sequence[Any], jobs: int, *, backend: str = "local",
              address: str | None = None,
              on_result: Callable[[int, int, int, T], None] | None = None) -> list[T]:
    """``fn(task)`` for every task, results in task order: in this process for one local job (or
    one task), else one backend task each on ``jobs`` workers. ``on_result(done, total, index,
    result)`` hears each result as it arrives. An exception (a task's, or an interrupt) stops
    every worker at once and propagates."""
    results: list[Any] = [None] * len(tasks)
    if backend == "local" and (jobs == 1 or len(tasks) <= 1):
        for i, task in enumerate(tasks):
            results[i] = fn(task)
            if on_result is not None:
                on_result(i + 1, len(tasks), i, results[i])
        return results
    ex = make_executor(backend, min(jobs, len(tasks)) if backend == "local" else jobs, address=address)
    try:
        with signals_deferred():  # submit spawns the workers: let them get their start-up data
            futs = {ex.submit(fn, task): i for i, task in enumerate(tasks)}
        for done, f in enumerate(as_completed(futs), 1):
            results[futs[f]] = f.result()
            if on_result is not None:
                on_result(done, len(tasks), futs[f], results[futs[f]])
    except BaseException:
        ex.terminate()  # type: ignore[attr-defined] - every backend's executor has it
        raise
    ex.shutdown(wait=True)
    return results
