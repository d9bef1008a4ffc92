"""How a task running in another process tells the parent how far it got: one small JSON file
per task (the protocol every pool uses: a batch's planner and finishing tasks, a sweep's runs).

A file works for every backend whose workers share the parent's disk (the local pool, Ray on
this machine) and needs nothing to be picklable beyond its path. The worker writes
``{"done", "total", "fraction", "stage", "stages"}`` (``stages``: every stage so far, so
that a parent polling once a second misses none) through `TaskProgress`: ticks at most every
`WRITE_EVERY_S` (the planning loop pays a clock read per tick, nothing more), a stage at once,
each write atomic (temp then rename) so the parent never reads half a file. The parent reads
them with `read_task`; a missing or unreadable file is "no news yet".

The heartbeat of plain progress lines (`heartbeat_s`) is `DEFAULT_HEARTBEAT_S`, or the
``EHMPP_PROGRESS_EVERY_S`` environment variable (tests use a small one).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator

WRITE_EVERY_S = 0.5
DEFAULT_HEARTBEAT_S = 15.0  # plain lines at least this often: the promise is 30 s
HEARTBEAT_ENV = "EHMPP_PROGRESS_EVERY_S"


def heartbeat_s() -> float:
    """Seconds between plain progress lines: `HEARTBEAT_ENV` if set to a number > 0, else
    `DEFAULT_HEARTBEAT_S`."""
    try:
        v = float(os.environ.get(HEARTBEAT_ENV, ""))
    except ValueError:
        return DEFAULT_HEARTBEAT_S
    return v if math.isfinite(v) and v > 0 else DEFAULT_HEARTBEAT_S


def task_file(folder: str | Path, task: str) -> Path:
    """Where task ``task`` (a planner name, ``finish``) of a log reports, in ``folder``."""
    return Path(folder) / f"progress-{task}.json"


class TaskProgress:
    """Worker side: `ticks` (rate-limited) and `stage` (at once) into the task's file. Also a
    `jobs.progress.Progress` (``update``/``stage``/``log``/``close``), so it can be handed to
    code that reports to one; and ``callback(driver)`` gives the engines' ``(done, total,
    fraction)`` function."""

    def __init__(self, path: str | Path, clock: Callable[[], float] = time.monotonic,
                 label: str | None = None) -> None:
        self.path = Path(path)
        self.clock = clock
        self.last = -math.inf
        self.state: dict[str, Any] = {"done": 0, "total": 0, "fraction": 0.0, "stage": None, "stages": [],
                                      "label": label}

    def _write(self) -> None:
        self.last = self.clock()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps(self.state))
            os.replace(tmp, self.path)
        except OSError:
            pass  # progress is a courtesy: a full disk must not fail the replay

    def ticks(self, done: int, total: int, fraction: float) -> None:
        """``done`` of ``total`` ticks, ``fraction`` of the drive (written at most every
        `WRITE_EVERY_S`, and always on the last tick)."""
        self.state.update(done=int(done), total=int(total), fraction=float(fraction))
        if done >= total or self.clock() - self.last >= WRITE_EVERY_S:
            self._write()

    def callback(self) -> Callable[[int, int, float], None]:
        """The engines' progress function."""
        return self.ticks

    # jobs.progress.Progress
    def update(self, driver: str, done: int, total: int, route_frac: float) -> None:
        self.ticks(done, total, route_frac)

    def stage(self, text: str) -> None:
        self.state["stage"] = text
        self.state["stages"].append(text)
        self._write()

    def log(self, path: Path, index: int, count: int) -> None:
        """Nothing: the parent knows which log a task belongs to."""

    def close(self) -> None:
        """Nothing to finish."""


def read_task(path: str | Path) -> dict[str, Any] | None:
    """The last state a task wrote (None before its first write)."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def read_folder(folder: str | Path) -> dict[str, dict[str, Any]]:
    """Every task's last state in ``folder``, by its label (or file name), in name order."""
    out: dict[str, dict[str, Any]] = {}
    for p in sorted(Path(folder).glob("progress-*.json")):
        st = read_task(p)
        if st is not None:
            out[st.get("label") or p.stem.removeprefix("progress-")] = st
    return out


@contextlib.contextmanager
def watch(folder: str | Path, show: Callable[[dict[str, dict[str, Any]]], None],
          every_s: float = 1.0) -> Iterator[None]:
    """While the block runs (a pool's blocking wait in this thread), a daemon thread hands
    `read_folder` to ``show`` every ``every_s``, and once more at the end."""
    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(every_s):
            show(read_folder(folder))

    thread = threading.Thread(target=loop, name="ehmpp-progress", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        show(read_folder(folder))
