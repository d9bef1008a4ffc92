"""Local backend: a pool of spawned processes on this machine.

Spawn, not fork: polars and the planners' solver state are not fork-safe, and a spawned worker
starts from the same imports the CLI would. Workers ignore SIGINT: Ctrl-C reaches the whole
process group, and the parent alone decides (it stops the workers, see `terminate`), so an
interrupted batch prints one line, not a traceback per worker.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from concurrent.futures import Executor, ProcessPoolExecutor


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalExecutor(ProcessPoolExecutor):
    """A spawn `ProcessPoolExecutor` that can be stopped at once (`terminate`)."""

    def __init__(self, jobs: int) -> None:
        super().__init__(max_workers=jobs, mp_context=mp.get_context("spawn"), initializer=_ignore_sigint)
        self.capacity = jobs

    def terminate(self) -> None:
        """Kill the workers (running tasks are lost) and shut the pool down."""
        for p in list((getattr(self, "_processes", None) or {}).values()):
            if p.is_alive():
                p.terminate()
        self.shutdown(wait=True, cancel_futures=True)


def executor(jobs: int, *, address: str | None = None) -> Executor:
    """A `LocalExecutor` of ``jobs`` spawned workers (``address`` is unused here)."""
    return LocalExecutor(jobs)
