"""Progress of a replay (or a batch of them), for a person at a terminal and for a log file.

One interface, two displays:

* `PlainProgress` (stdout is not a terminal: CI, ``> run.log``, a batch scheduler): plain lines,
  one when a log starts, one at least every ``every_s`` seconds while planners run
  (``progress: ehmpp 1200/13700 ticks (12% of the drive), baseline ... 45 s``) and one per
  stage (reading, metrics, each output being written).
* `BarProgress` (a terminal): one redrawn line on stderr, a bar per driver measuring the share
  of the DRIVE done: a closed-loop drive ends at the route's end or the log's, whichever comes
  first, so the bar is the larger of route progress and log time (a planner that arrives before
  the log ends fills its bar steadily instead of jumping from 69% to 100%), then the current
  stage while outputs are written.

Engines call ``update(driver, ticks_done, ticks_total, drive_fraction)``; orchestration calls
``log(path, i, n)``, ``stage(text)`` and ``close()``. `make_progress` picks the display.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from typing import Callable, Protocol, TextIO

from jobs.task_progress import DEFAULT_HEARTBEAT_S as PLAIN_EVERY_S  # lines at least this often (the promise is 30 s)


class Progress(Protocol):
    """What a replay reports while it runs."""

    def log(self, path: Path, index: int, count: int) -> None:
        """Log ``index`` (1-based) of ``count`` starts."""

    def update(self, driver: str, done: int, total: int, route_frac: float) -> None:
        """``driver`` has replayed ``done`` of ``total`` ticks, ``route_frac`` of its drive (the larger
        of route progress and log time: the drive ends at whichever end comes first)."""

    def stage(self, text: str) -> None:
        """A stage begins (``reading LOG``, ``writing results.parquet``)."""

    def close(self) -> None:
        """The run is over (finish the line of a bar)."""


def drive_text(state: dict[str, tuple[int, int, float]]) -> str:
    """``ehmpp 1200/13700 ticks (12% of the drive), baseline ...`` of (done, total, fraction)."""
    return ", ".join(f"{d} {k}/{n} ticks ({f * 100:.0f}% of the drive)" for d, (k, n, f) in state.items())


def bars_text(state: dict[str, tuple[int, int, float]]) -> str:
    """``ehmpp [#####...] 45.0%  baseline [...]`` of (done, total, fraction)."""
    return "  ".join(f"{d} [{'#' * int(f * 20):<20}] {f * 100:5.1f}%" for d, (_, _, f) in state.items())


class PlainProgress:
    """Plain lines for a log file: see the module docstring."""

    def __init__(self, stream: TextIO | None = None, every_s: float = PLAIN_EVERY_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = stream
        self.every_s = every_s
        self.clock = clock
        self.state: dict[str, tuple[int, int, float]] = {}
        self.t0 = clock()
        self.last = self.t0

    def _line(self, text: str) -> None:
        stream = self.stream if self.stream is not None else sys.stdout
        stream.write(f"{text}\n")
        stream.flush()
        self.last = self.clock()

    def _elapsed(self) -> str:
        return f"{self.clock() - self.t0:.0f} s"

    def log(self, path: Path, index: int, count: int) -> None:
        self.state = {}
        self._line(f"replaying {Path(path).name}" + (f" ({index}/{count})" if count > 1 else ""))

    def update(self, driver: str, done: int, total: int, route_frac: float) -> None:
        first = driver not in self.state
        was_done = not first and self.state[driver][0] >= self.state[driver][1]
        self.state[driver] = (done, total, route_frac)
        finished = done >= total and not was_done
        if first or finished or self.clock() - self.last >= self.every_s:
            self._line(f"progress: {drive_text(self.state)}, {self._elapsed()}")

    def stage(self, text: str) -> None:
        self._line(f"  {text} ({self._elapsed()})")

    def close(self) -> None:
        """Nothing to finish: every line is complete."""


class BarProgress:
    """A redrawn line on a terminal (stderr): route bars per driver, then the stage."""

    def __init__(self, stream: TextIO | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = stream
        self.clock = clock
        self.state: dict[str, tuple[int, int, float]] = {}
        self.stage_text = ""
        self.t0 = clock()
        self.last = 0.0
        self.open = False

    def _out(self) -> TextIO:
        return self.stream if self.stream is not None else sys.stderr

    def _draw(self) -> None:
        parts = [bars_text(self.state)] if self.state else []
        if self.stage_text:
            parts.append(self.stage_text)
        line = "  ".join(parts) + f"  {self.clock() - self.t0:5.0f} s"
        self._out().write("\r" + line + "\033[K")
        self._out().flush()
        self.open = True
        self.last = self.clock()

    def log(self, path: Path, index: int, count: int) -> None:
        self.close()
        self.state, self.stage_text = {}, ""
        self._out().write(f"replaying {Path(path).name}" + (f" ({index}/{count})" if count > 1 else "") + "\n")

    def update(self, driver: str, done: int, total: int, route_frac: float) -> None:
        new = driver not in self.state
        self.state[driver] = (done, total, route_frac)
        if new or done >= total or self.clock() - self.last >= 0.2:
            self._draw()

    def stage(self, text: str) -> None:
        self.stage_text = text
        self._draw()

    def close(self) -> None:
        if self.open:
            self._out().write("\n")
            self._out().flush()
        self.open = False


class NoProgress:
    """``--quiet``: nothing."""

    def log(self, path: Path, index: int, count: int) -> None:
        """Nothing."""

    def update(self, driver: str, done: int, total: int, route_frac: float) -> None:
        """Nothing."""

    def stage(self, text: str) -> None:
        """Nothing."""

    def close(self) -> None:
        """Nothing."""


def make_progress(*, quiet: bool = False, stdout_is_data: bool = False) -> Progress:
    """The display for this process: none with ``quiet``; plain lines when stdout is not a
    terminal (on stderr when stdout carries data, e.g. ``--json``); a bar on a terminal."""
    if quiet:
        return NoProgress()
    if not sys.stdout.isatty():
        return PlainProgress(sys.stderr if stdout_is_data else None)
    return BarProgress() if sys.stderr.isatty() else NoProgress()


class _CallableProgress(NoProgress):
    """A plain ``f(driver, done, total)`` callable (the older progress interface) as a `Progress`."""

    def __init__(self, fn: Callable[[str, int, int], None]) -> None:
        self.fn = fn

    def update(self, driver: str, done: int, total: int, route_frac: float) -> None:
        self.fn(driver, done, total)


def as_progress(progress: "Progress | Callable[[str, int, int], None] | None") -> Progress:
    """``progress`` as a `Progress`: None -> `NoProgress`, a bare callable ``(driver, done,
    total)`` wrapped, a `Progress` as it is."""
    if progress is None:
        return NoProgress()
    if hasattr(progress, "update") and hasattr(progress, "stage"):
        return progress  # type: ignore[return-value]
    return _CallableProgress(progress)  # type: ignore[arg-type]


class TaskDisplay:
    """What tasks in other processes report (`jobs.task_progress`), shown as the module
    docstring says: ``show(states)`` with ``{label: {task: state}}`` (a log's name and its
    planners' and finishing task's states; a sweep's runs) is called by the pool's poll loop.

    Plain (``tty`` False): a ``progress:`` line when a task starts or finishes and at least every
    ``every_s`` while tasks run, and one line per new stage (``LABEL: writing replay.rrd (12 s)``).
    Terminal: the redrawn bars of the running tasks (share of the drive) and the stage."""

    def __init__(self, stream: TextIO, tty: bool, every_s: float | None = None,
                 clock: Callable[[], float] = time.monotonic, show_stages: bool = True) -> None:
        from jobs.task_progress import heartbeat_s

        self.stream, self.tty, self.clock, self.show_stages = stream, tty, clock, show_stages
        self.every_s = heartbeat_s() if every_s is None else every_s
        self.t0 = clock()
        self.last = self.t0
        self.seen: dict[tuple[str, str], tuple[int, int]] = {}
        self.stages: dict[str, str] = {}  # the latest stage of each label
        self.printed: dict[tuple[str, str], int] = {}  # stages already shown per task
        self.drawn = False
        self.prefix = ""  # drawn before the bars on a terminal (a batch's logs done / total)
        self.lock = threading.RLock()  # a watcher thread and the main thread both report

    def _elapsed(self) -> str:
        return f"{self.clock() - self.t0:.0f} s"

    def line(self, text: str) -> None:
        """A whole line (a redrawn bar is cleared first)."""
        with self.lock:
            self._line(text)

    def _line(self, text: str) -> None:
        if self.drawn:
            self.stream.write("\r\033[K")
            self.drawn = False
        self.stream.write(text + "\n")
        self.stream.flush()
        self.last = self.clock()

    def show(self, states: dict[str, dict[str, dict]]) -> None:
        """The latest states (see the class docstring)."""
        with self.lock:
            self._show(states)

    def _show(self, states: dict[str, dict[str, dict]]) -> None:
        ticks: dict[str, dict[str, tuple[int, int, float]]] = {}
        news = False
        for label, tasks in states.items():
            for task, st in tasks.items():
                if not st:
                    continue
                history = st.get("stages") or ([st["stage"]] if st.get("stage") else [])
                for text in history[self.printed.get((label, task), 0):]:
                    self.stages[label] = text
                    if not self.tty and self.show_stages:
                        self.line(f"{label}: {text} ({self._elapsed()})")
                self.printed[(label, task)] = len(history)
                if st.get("total"):
                    done, total = int(st["done"]), int(st["total"])
                    ticks.setdefault(label, {})[task] = (done, total, float(st.get("fraction") or 0.0))
                    prev = self.seen.get((label, task))
                    if prev is None or (done >= total and prev[0] < total):
                        news = True
                    self.seen[(label, task)] = (done, total)
        if self.tty:
            self._draw(ticks, states)
        elif ticks and (news or self.clock() - self.last >= self.every_s):
            running = "; ".join(f"{label}: {drive_text(t)}" if len(states) > 1 else drive_text(t)
                                for label, t in ticks.items())
            self.line(f"progress: {running}, {self._elapsed()}")

    def _draw(self, ticks: dict[str, dict[str, tuple[int, int, float]]], states: dict[str, dict]) -> None:
        parts = []
        for label in states:
            head = f"{label}: " if len(states) > 1 else ""
            body = bars_text(ticks.get(label, {}))
            if self.stages.get(label) and all(d >= n for d, n, _ in ticks.get(label, {}).values()):
                body = (body + "  " if body else "") + self.stages[label]
            if body:
                parts.append(head + body)
        if not parts:
            return
        self.stream.write("\r\033[K" + (self.prefix + "  |  " if self.prefix else "")
                          + "  |  ".join(parts) + f"  {self._elapsed()}")
        self.stream.flush()
        self.drawn = True

    def close(self) -> None:
        """Finish a redrawn line."""
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False
