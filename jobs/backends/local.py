"""Local backend: a pool of processes on this machine, spawned or forked from a fork server.

Spawn, not fork: polars and the planners' solver state are not fork-safe, and a spawned worker
starts from the same imports the CLI would. An application that plans (the CLI's replay and
sweep commands) calls `start_fork_server` first: the pool's workers are then forked from a
server process started at that moment, which loaded the planners, numba and the compiled
kernels once (`jobs.worker_preload`; not polars) while the application went on, instead of
each worker importing and loading them itself (~1.3 s of CPU each, both at once on two cores).

Workers ignore SIGINT: Ctrl-C reaches the whole process group, and the parent alone decides (it
stops the workers, see `terminate`), so an interrupted batch prints one line, not a traceback
per worker.

Each task gets a fresh worker (``max_tasks_per_child=1``): a planner task leaves its solver
caches, compiled kernels and a fragmented heap behind, and a log's finishing task (table,
metrics, figures, recording) run on top of that peaked ~170 MiB higher on a 3-hour log than in a
fresh process. A new worker costs its imports (about 1.5 s of CPU) per task, against tasks of
tens of seconds to minutes. The pool replaces each worker as it exits; `stop_spawning` ends that
once every task of a batch has its worker (a single log's planners), so that the batch does not
spawn workers only to shut them down.
"""

from __future__ import annotations

import atexit
import contextlib
import multiprocessing as mp
import os
import signal
import sys
from concurrent.futures import Executor, ProcessPoolExecutor

from jobs.memory import prompt_allocator_env

PRELOAD_MODULE = "jobs.worker_preload"
FORK_SERVER_ENV = "EHMPP_FORK_SERVER"  # "0": workers are spawned even where a fork server was asked for
_fork_server = {"started": False}


def start_fork_server() -> bool:
    """From now on, start this process's pools' workers from a fork server, and start it now:
    it loads `PRELOAD_MODULE` meanwhile. Returns whether it started (the platform may have no
    fork server: the pools then spawn, as before). Call it once the environment the workers
    should see is set: the server, and every worker forked from it, keeps the environment it
    was started with. It is stopped when this process exits. Linux only; ``EHMPP_FORK_SERVER=0``
    in the environment turns it off (the workers are spawned)."""
    if _fork_server["started"]:
        return True
    if os.environ.get(FORK_SERVER_ENV, "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    # Linux only: on macOS numpy's BLAS (Accelerate) runs on system threads that a fork does not
    # survive; Windows has no fork.
    if not sys.platform.startswith("linux") or "forkserver" not in mp.get_all_start_methods():
        return False
    from multiprocessing import forkserver

    prompt_allocator_env()  # the server's environment is the workers' (jobs.memory)
    forkserver.set_forkserver_preload([PRELOAD_MODULE])
    # Started with SIGINT blocked, as CPython starts its resource tracker: the server (and each
    # worker forked from it) never sees a terminal's Ctrl-C, which reaches the whole process
    # group, even while Python starts up there (before any handler could be set). Here, a
    # Ctrl-C meanwhile is delivered once the mask is restored.
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        forkserver.ensure_running()
    except Exception:  # noqa: BLE001 - an optimisation: the pools spawn without it
        return False
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
    _fork_server["started"] = True
    atexit.register(stop_fork_server)
    return True


def stop_fork_server() -> None:
    """End the fork server now, even while it is still loading: an early error exit would
    otherwise wait for it to finish (`ehmpp replay missing.mcap`: 2.15 s without this at exit,
    ~1.2 s with it, measured by hand); pools made after it spawn. Call it only
    when no worker forked from it is alive (it reports their exit): at exit, or once its pools
    are shut down."""
    from multiprocessing import forkserver

    server = forkserver._forkserver  # the module's singleton (no public handle)
    pid = getattr(server, "_forkserver_pid", None)
    with contextlib.suppress(Exception):
        if pid is not None:
            os.kill(pid, signal.SIGKILL)
        server._stop()
    _fork_server["started"] = False


def start_method() -> str:
    """How this process's pools start their workers: "forkserver" after `start_fork_server`,
    else "spawn"."""
    return "forkserver" if _fork_server["started"] else "spawn"


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalExecutor(ProcessPoolExecutor):
    """A spawn (or fork-server, `start_method`) `ProcessPoolExecutor` that can be stopped at
    once (`terminate`)."""

    def __init__(self, jobs: int) -> None:
        prompt_allocator_env()  # the workers hand freed memory back at once (jobs.memory)
        method = start_method()
        super().__init__(max_workers=jobs, mp_context=mp.get_context(method), initializer=_ignore_sigint,
                         max_tasks_per_child=1)
        self.capacity = jobs
        self.runs_here = True  # its workers share this machine (and disk) with the caller
        # A submit that starts a worker waits for the fork server to have loaded (a spawned worker
        # is started at once and imports on its own): a caller with work of its own does it first.
        self.preloaded = method == "forkserver"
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
    """A `LocalExecutor` of ``jobs`` workers (``address`` is unused here)."""
    return LocalExecutor(jobs)
