"""The two tasks a batch runs for each log, in worker processes (any backend): replay one
planner (`plan_log`) and, once every planner of the log is done, assemble, measure and write
the log's output folder (`finish_log`).

Tasks never raise for a bad log: they return the error as one line (`error_line`), so one bad
log cannot take a batch down and every backend reports failures the same way. Plans go to a
`PlanSpool` file in the batch's work folder, and each planner's trace to a file beside it
(`SavedOutput`), not through the pool: neither the parent nor the pool's pipes hold a log's
plans or traces (a 3-hour log's two traces are ~35 MB, pickled twice on the way through the
parent), and the finishing task frees each stage's memory before the next (`release_memory`).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

from jobs.memory import release_memory
from jobs.resume import Hashes
from jobs.task_progress import TaskProgress, task_file
from planner.errors import UserError
from planner.vehicle import load_vehicle
from jobs.replay_job import ReplayOptions, assemble_result, finish_run, read_log, run_planner, write_outputs
from replay.sim.results import driver_table, logged_trace
from replay.sim.plan_spool import PlanSpool


FINISH_TASK = "finish"  # the progress file name of a log's finishing task


@dataclass(frozen=True)
class LogJob:
    """Everything a worker needs to replay one log of a batch (picklable)."""

    log: str
    name: str
    out_dir: str
    work_dir: str
    options: ReplayOptions
    hashes: Hashes
    settings: Any = None  # replay.adapters.mapping.AdapterSettings in force for the read
    rrd: bool = True
    rrd_path: str | None = None
    replace: bool = False  # an output folder exists and --force replaces it


@dataclass(frozen=True)
class SavedOutput:
    """`run_planner`'s tuple for one planner, kept in the file ``path``; its plans stay in their
    `PlanSpool` file ``spool`` (only the spool's path and offsets are in ``path``); its rows of
    the results table (`replay.sim.results.driver_table`), when made, in the file ``table``."""

    path: str
    spool: str | None = None
    table: str | None = None

    @staticmethod
    def save(path: str | Path, output: tuple, table_part: Any = None) -> "SavedOutput":
        """Write ``output`` (and ``table_part``, beside it) to ``path`` atomically (temp then
        rename)."""
        path = Path(path)
        table = None
        if table_part is not None:
            table = path.with_name(f"{path.stem}-table.pkl")
            _dump(table_part, table)
        _dump(output, path)
        spool = output[1] if isinstance(output[1], PlanSpool) else None
        return SavedOutput(str(path), str(spool.path) if spool is not None else None,
                           str(table) if table is not None else None)

    def load(self) -> tuple:
        """The tuple as `run_planner` returned it."""
        with open(self.path, "rb") as f:
            return pickle.load(f)

    def load_table(self) -> Any:
        """The planner's rows of the results table, or None if they were not made."""
        if self.table is None:
            return None
        with open(self.table, "rb") as f:
            return pickle.load(f)

    def remove(self) -> None:
        """Delete the files and the plan spool."""
        for p in (self.path, self.spool, self.table):
            if p is not None:
                Path(p).unlink(missing_ok=True)


def _dump(obj: Any, path: Path) -> None:
    """Pickle ``obj`` to ``path`` atomically (temp, then rename)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)


@dataclass
class PlannerOutput:
    """One planner's replay of a log: ``result`` is its `SavedOutput` (or `run_planner`'s
    tuple itself), or ``error``."""

    planner: str
    result: SavedOutput | tuple | None = None
    error: str | None = None
    user_error: bool = False  # the error is the input's fault (a `UserError`), not a bug
    wall_s: float = 0.0


@dataclass
class LogOutcome:
    """What became of one log: ``status`` is ``done``, ``up_to_date`` or ``failed``."""

    log: str
    name: str
    status: str
    error: str | None = None
    user_error: bool = False
    metrics: dict[str, Any] | None = None
    out_dir: str | None = None
    wall_s: float = 0.0
    timing_s: dict[str, float] = field(default_factory=dict)


def error_line(err: BaseException) -> str:
    """One line for a failed task: a `UserError`'s own line, else the exception's type and
    first line (a bug, but still one line in the summary)."""
    if isinstance(err, UserError):
        return err.one_line()
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0]}" if text else type(err).__name__


@contextlib.contextmanager
def _read_settings(job: LogJob) -> Iterator[None]:
    """The adapter settings of the CLI run, made current in this worker for the read."""
    if job.settings is None:
        yield
        return
    from replay.logs.adapters.mapping import use_settings

    with use_settings(job.settings):
        yield


def drive_cache_path(job: LogJob) -> Path:
    """Where `read_job_log` keeps the `Drive` of ``job`` (named by the log's and options' hashes)."""
    return Path(job.work_dir) / f"drive-{job.hashes.log_sha256[:16]}-{job.hashes.options_sha256[:16]}.pkl"


@contextlib.contextmanager
def drive_cache_lock(job: LogJob, *, exclusive: bool) -> Iterator[None]:
    """An ``flock`` beside the drive cache of ``job``: the batch's parent holds it exclusively
    while it reads the log ahead of its planner workers (`jobs.fleet`), and `read_job_log`
    takes it shared, so a worker that starts meanwhile waits for the cache instead of reading
    the log as well. Without fcntl (Windows), or where the lock file cannot be made, nothing
    waits: a worker may read the log itself."""
    fd = None
    if fcntl is not None:
        path = drive_cache_path(job).with_suffix(".lock")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        except OSError:  # a convenience, not a condition: go on without it
            if fd is not None:
                os.close(fd)
            fd = None
    try:
        yield
    finally:
        if fd is not None:
            os.close(fd)  # drops the lock


def read_job_log(job: LogJob) -> Any:
    """The `Drive` of ``job``: read once per batch and kept in the work folder as a pickle (named
    by the log's and the options' hashes), so the log's other tasks load ~10 MB instead of
    reading the log again (a 3-hour log: 5 s, and ~70 MiB the reader's garbage leaves
    resident in each task)."""
    with contextlib.suppress(OSError, EOFError, pickle.UnpicklingError):
        with drive_cache_lock(job, exclusive=False), open(drive_cache_path(job), "rb") as f:
            return pickle.load(f)
    return cache_job_log(job)


def cache_job_log(job: LogJob) -> Any:
    """Read the log of ``job`` and keep its `Drive` in the work folder (atomically: temp, then
    rename); returns the drive. A cache: if it cannot be written, the next task reads the log."""
    with _read_settings(job):
        drive = read_log(job.log, job.options)
    path = drive_cache_path(job)
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            pickle.dump(drive, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    return drive


def _spool(job: LogJob, planner: str) -> PlanSpool | None:
    if job.options.keep_plans == "none" or not (job.rrd or job.rrd_path):
        return None
    spool = PlanSpool(Path(job.work_dir) / f"plans-{planner}.pkl")
    spool.remove()  # a leftover of an interrupted run
    return spool


def _warm_up() -> None:
    """Import the built-in planners and set the compiled kernels' compiler up (~0.6 s of a
    worker's start that does not need the drive)."""
    import planner.pipeline  # noqa: F401 - the import is the point
    from planner import kernels

    kernels.warm_up()


def plan_log(job: LogJob, planner: str) -> PlannerOutput:
    """Replay ``planner`` through the log of ``job`` (read in this worker)."""
    t0 = time.perf_counter()
    try:
        _warm_up()  # while the batch's parent may still be reading the log (read_job_log waits)
        drive = read_job_log(job)
        vehicle = load_vehicle(job.options.vehicle)
        spool = _spool(job, planner)
        ticks = TaskProgress(task_file(job.work_dir, planner))  # read by the parent (jobs.fleet)
        out = run_planner(drive, vehicle, planner, job.options, logged_trace(drive),
                          progress=ticks.callback(), plans=spool if spool is not None else [])
        if spool is not None:
            spool.close()
        elif job.options.keep_plans != "none":
            out = (out[0], [], out[2], out[3])  # no recording asked for: nothing to carry back
        # This driver's rows of the results table, here in parallel with the other planners,
        # not one after the other in the log's finishing task.
        part = driver_table(out[0], drive, vehicle)
        saved = SavedOutput.save(Path(job.work_dir) / f"output-{planner}.pkl", out, table_part=part)
        return PlannerOutput(planner, result=saved, wall_s=time.perf_counter() - t0)
    except Exception as err:  # noqa: BLE001 - reported as the log's one-line error
        return PlannerOutput(planner, error=error_line(err), user_error=isinstance(err, UserError),
                             wall_s=time.perf_counter() - t0)


def logged_table(job: LogJob) -> Any:
    """The logged driver's rows of the results table of ``job`` (what the finishing task would
    make; a single-log batch makes them while its last planner runs), from the drive cache, or
    None if that fails (the finishing task then meets the error)."""
    try:
        drive = read_job_log(job)
        return driver_table(logged_trace(drive), drive, load_vehicle(job.options.vehicle))
    except Exception:  # noqa: BLE001 - see the docstring
        return None


def finish_log(job: LogJob, outputs: dict[str, SavedOutput | tuple],
               stages: TaskProgress | None = None, figure_writer: Any = None,
               logged_rows: Any = None) -> LogOutcome:
    """Assemble the planners' ``outputs`` (`SavedOutput` files or `run_planner` tuples) with the
    logged driver, compute the metrics and write the log's folder atomically (run.json carries
    ``job.hashes``). ``stages``: where the stages are reported (default: the task's progress
    file, which the parent polls). ``figure_writer``: a started `jobs.figure_writer.FigureWriter`,
    which draws the figures and the report meanwhile (`jobs.replay_job.write_outputs`).
    ``logged_rows``: the logged driver's rows of the table made already (`logged_table`)."""
    t0 = time.perf_counter()
    if stages is None:
        stages = TaskProgress(task_file(job.work_dir, FINISH_TASK))  # read by the parent (jobs.fleet)
    try:
        timing: dict[str, float] = {}
        stages.stage("assembling the results table")
        drive = read_job_log(job)
        timing["read_s"] = time.perf_counter() - t0
        vehicle = load_vehicle(job.options.vehicle)
        loaded = {p: o.load() if isinstance(o, SavedOutput) else o for p, o in outputs.items()}
        parts = {p: o.load_table() for p, o in outputs.items() if isinstance(o, SavedOutput) and o.table}
        logged = logged_trace(drive)
        if logged_rows is not None:
            parts[logged.driver] = logged_rows
        release_memory()  # the reader's garbage
        result = assemble_result(drive, vehicle, job.options, logged, loaded, timing, table_parts=parts)
        del loaded  # the traces are in the table now
        release_memory()
        stages.stage("computing metrics")
        run = finish_run(drive, vehicle, job.options, result, timing)
        release_memory()
        run.run_info["hashes"] = job.hashes.to_dict()
        write_outputs(run, Path(job.out_dir), force=job.replace, rrd=job.rrd,
                      rrd_path=Path(job.rrd_path) if job.rrd_path else None, progress=stages,
                      figure_writer=figure_writer)
        return LogOutcome(job.log, job.name, "done", metrics=run.metrics, out_dir=job.out_dir,
                          wall_s=time.perf_counter() - t0, timing_s=dict(run.timing_s))
    except Exception as err:  # noqa: BLE001 - reported as the log's one-line error
        return LogOutcome(job.log, job.name, "failed", error=error_line(err),
                          user_error=isinstance(err, UserError), wall_s=time.perf_counter() - t0)
    finally:
        for out in outputs.values():
            if isinstance(out, SavedOutput):
                out.remove()
            elif isinstance(out[1], PlanSpool):
                out[1].remove()
