"""Import, in a background thread, the modules a process will need later, while it would
otherwise only wait.

A single-log batch's parent process waits for its planner workers for the whole replay and then
writes the log's outputs itself (`jobs.fleet`). Writing them first imports Rerun, matplotlib,
the report modules and, where installed, pandas (through pyarrow, for the recording's
blueprint): about 1.5 s of CPU that is on the critical path if it is done after the planners,
and free while they run.

Importing in a thread is safe (each module has its own import lock); a module that fails to
import here is simply not imported: the code that needs it imports it again and reports the
error there. Call `Prefetch.join` before the modules are used, so that a half-done import in the
thread is never raced by the same import in the caller.
"""

from __future__ import annotations

import gc
import importlib
import threading
from typing import Iterable

# Not a dependency of ehmpp, but where it is installed pyarrow imports it (~0.3 s) the first time
# Rerun's blueprint converts a list: worth importing ahead then, nothing lost where it is absent.
OPTIONAL_MODULES: tuple[str, ...] = ("pandas",)

# What `jobs.tasks.finish_log` imports that the batch's parent has not: the metrics, ...
METRICS_MODULES: tuple[str, ...] = ("metrics.summary", "metrics.sweep_summary")
# ... the figures (matplotlib) and the report (drawn elsewhere where a
# `jobs.figure_writer.FigureWriter` does it), ...
FIGURE_MODULES: tuple[str, ...] = ("metrics.figures", "metrics.report")
# ... the recording (Rerun) and its world index (the reference line, with scipy), then
# `OPTIONAL_MODULES`.
RECORDING_MODULES: tuple[str, ...] = (
    "replay.sim.recording",
    "planner.reference_line",  # scipy.linalg / spatial: the recording's world index
    *OPTIONAL_MODULES,
)
OUTPUT_MODULES: tuple[str, ...] = METRICS_MODULES + FIGURE_MODULES + RECORDING_MODULES


class Prefetch:
    """A daemon thread importing ``modules`` in order (`start` begins it). With ``freeze`` it
    then collects the garbage and freezes what is left (`gc.freeze`): the modules' objects live
    as long as the process, and once out of the collector's generations every later full
    collection (`jobs.memory.release_memory`, between the finishing stages) scans only what
    was made since: ~0.01 s a collection instead of ~0.13 s (four of them) with Rerun,
    matplotlib and the planner stack loaded. Reference counting still frees frozen objects; only cyclic
    garbage among them would be kept."""

    def __init__(self, modules: Iterable[str] = OUTPUT_MODULES, *, freeze: bool = False) -> None:
        self.modules = tuple(modules)
        self.freeze = freeze
        self.failed: list[str] = []
        self._thread = threading.Thread(target=self._run, name="ehmpp-prefetch", daemon=True)

    def start(self) -> "Prefetch":
        """Begin importing; returns self."""
        self._thread.start()
        return self

    def _run(self) -> None:
        for name in self.modules:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001 - the real import, later, reports it
                self.failed.append(name)
        if self.freeze:
            gc.collect()
            gc.freeze()

    def join(self) -> None:
        """Wait until every import is done (at once if it never started)."""
        if self._thread.is_alive():
            self._thread.join()
