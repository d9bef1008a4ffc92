"""The figures and report.md of a single-log batch, drawn by a process of its own while the
batch's parent writes the log's Rerun recording.

A single-log batch on the local pool finishes the log in its own process (`jobs.fleet`): the
results table, the metrics, then results.parquet, the figures and report.md, then replay.rrd,
one after the other on one core while the other is idle. A `FigureWriter` is started as soon as
a core is free (when the first planner is done; for a drive of up to
`jobs.fleet.ASIDE_MAX_DRIVE_BYTES`) and imports matplotlib and the report modules while
the last planner runs. Once the table is written it is handed the figures (`submit`) and draws
them while the parent writes the recording (the longer of the two); `wait` returns when they
are written. Started with the planners at the lowest priority instead, it was starved for
seconds on a machine busy with other work. The files are those the parent would have drawn,
byte for byte: the same table (read back from results.parquet), metrics, vehicle and run
description.

The process ignores Ctrl-C (the parent decides, and `close` stops it) and exits when the parent
goes away (its end of the pipe closes).
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing as mp
import signal
import time
from pathlib import Path
from typing import Any

from planner.errors import UserError


class FigureWriterError(RuntimeError):
    """The figure process failed (its one-line error) or died."""


class FigureWriter:
    """A spawned process that writes the figures and report.md of one run: `start`, then
    `submit`, then `wait`; `close` in any case."""

    def __init__(self) -> None:
        ctx = mp.get_context("spawn")
        self._conn, self._child_end = ctx.Pipe()
        self._process = ctx.Process(target=_serve, args=(self._child_end,), name="ehmpp-figures", daemon=True)
        self._submitted = False

    @property
    def pid(self) -> int | None:
        """The process id (None before `start`)."""
        return self._process.pid

    def start(self) -> "FigureWriter":
        """Start the process (it imports at once); returns self."""
        self._process.start()
        self._child_end.close()  # the child holds the only other end now: its exit closes the pipe
        return self

    def submit(self, folder: str | Path, table_path: str | Path, metrics: dict[str, Any], vehicle: Any,
               run_info: dict[str, Any], sweep_sentence: str | None) -> None:
        """Draw the figures into ``folder`` and write its report.md (`metrics.figures.write_figures`,
        `metrics.report.render`); the results table is read back from the parquet file
        ``table_path``. The arguments are copied (pickled) now."""
        try:
            self._conn.send((str(folder), str(table_path), metrics, vehicle, run_info, sweep_sentence))
        except (OSError, ValueError):
            raise FigureWriterError(self._died()) from None
        self._submitted = True

    def wait(self) -> float:
        """Seconds the figures and the report took in the process, once they are written.
        Raises their `UserError`, or `FigureWriterError` with the one line of any other failure,
        or if the process died."""
        if not self._submitted:
            raise FigureWriterError("nothing was submitted to the figure process")
        try:
            status, value = self._conn.recv()
        except (EOFError, OSError):
            raise FigureWriterError(self._died()) from None
        finally:
            self._submitted = False
        if status == "ok":
            return float(value)
        raise value

    def close(self) -> None:
        """Stop the process (at once if it is still drawing) and release the pipe."""
        if self._process.is_alive() and not self._submitted:
            with contextlib.suppress(OSError, ValueError):
                self._conn.send(None)  # an idle process exits on it
            self._process.join(timeout=1.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout=5)
        self._conn.close()

    def _died(self) -> str:
        self._process.join(timeout=5)
        return f"the figure process died (exit code {self._process.exitcode})"


def _serve(conn: Any) -> None:
    """The process: imports, then one run's figures and report per request until None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the group: the parent decides
    failure: BaseException | None = None
    try:
        import polars as pl

        from metrics.figures import write_figures
        from metrics.report import render
        gc.collect()
        gc.freeze()  # what is loaded lives as long as the process: out of the collector's way
    except Exception as err:  # noqa: BLE001 - reported when the figures are asked for
        failure = err
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        if request is None:
            return
        t0 = time.perf_counter()
        try:
            if failure is not None:
                raise failure
            folder, table_path, metrics, vehicle, run_info, sweep_sentence = request
            figs = write_figures(pl.read_parquet(table_path), metrics, vehicle, run_info, Path(folder))
            (Path(folder) / "report.md").write_text(render(metrics, run_info, figs, "md",
                                                           sweep_sentence=sweep_sentence))
            reply: tuple = ("ok", time.perf_counter() - t0)
        except Exception as err:  # noqa: BLE001 - back to the parent as one line
            reply = ("error", err if isinstance(err, UserError) else FigureWriterError(_one_line(err)))
        try:
            conn.send(reply)
        except (OSError, ValueError):
            return


def _one_line(err: BaseException) -> str:
    """`jobs.tasks.error_line`, or the type and message if even that import failed."""
    try:
        from jobs.tasks import error_line
    except Exception:  # noqa: BLE001
        return f"{type(err).__name__}: {err}"
    return error_line(err)
