"""Local backend: a pool of spawned processes on this machine.

Spawn, not fork: polars and the planners' solver state are not fork-safe, and a spawned worker
starts from the same imports the CLI would. Workers ignore SIGINT: Ctrl-C reaches the whole
process group, and the parent alone decides (it stops the workers, see `terminate`), so an
interrupted batch prints one line, not a traceback per worker.

Each task gets a fresh worker (``max_tasks_per_child=1``): a planner task leaves its solver
caches, compiled kernels and a fragmented heap behind, and a log's finishing task (table,
metrics, figures, recording) run on top of that peaked ~170 MiB higher on a 3-hour log than in a
fresh process. A new worker costs its imports (about 1.5 s of CPU) per task, against tasks of
tens of seconds to minutes. The pool replaces each worker as it exits; `stop_spawning` ends that
once every task of a batch has its worker (a single log's planners), so that the batch does not
spawn workers only to shut them down.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from concurrent.futures import Executor, ProcessPoolExecutor

from jobs.memory import prompt_allocator_env


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalExecutor(ProcessPoolExecutor):
    """A spawn `ProcessPoolExecutor` that can be stopped at once (`terminate`)."""

    def __init__(self, jobs: int) -> None:
        prompt_allocator_env()  # the workers hand freed memory back at once (jobs.memory)
        super().__init__(max_workers=jobs, mp_context=mp.get_context("spawn"), initializer=_ignore_sigint,
                         max_tasks_per_child=1)
        self.capacity = jobs
        self.runs_here = True  # its workers share this machine (and disk) with the caller
        self.spawning = True  # see stop_spawning

    def stop_spawning(self) -> None:
        """Start no more workers: one that exits after its task is not replaced. Call it only when
        every task submitted so far got a worker of its own when it was submitted (as many tasks
        as workers, submitted to a fresh pool), and submit nothing after it."""
        self.spawning = False

    def _adjust_process_count(self) -> None:
        # ProcessPoolExecutor calls this on each submit and whenever a worker exits after its
        # task (max_tasks_per_child): the replacement would be spawned, import, and be shut down.
        if self.spawning:
            super()._adjust_process_count()

    def terminate(self) -> None:
        """Kill the workers (running tasks are lost) and shut the pool down."""
        for p in list((getattr(self, "_processes", None) or {}).values()):
            if p.is_alive():
                p.terminate()
        self.shutdown(wait=True, cancel_futures=True)


def executor(jobs: int, *, address: str | None = None) -> Executor:
    """A `LocalExecutor` of ``jobs`` spawned workers (``address`` is unused here)."""
    return LocalExecutor(jobs)
