"""Batch replay of many logs: in parallel, resumable, with a fleet summary.

`expand_logs` turns folders and glob patterns into logs; `run_batch` replays them through a
backend (`jobs.backends`): each log's planners are separate tasks in one pool (so two planners
of one log, or planners of different logs, fill the workers alike), and a log's finishing task
(table, metrics, report, recording) is submitted as soon as its planners are done. A single log
on the local pool is read once by this process while the workers start (or the fork server that
forks them loads, `jobs.backends.local.start_fork_server`), and finished here
(`_execute`): nothing else would run on the machine by then, and a fresh worker would first
spend ~1.5 s starting.

Resumable: a log whose output folder is complete for the same log content and options
(`jobs.resume`) is skipped as up to date; ``force`` redoes it. Folders are written atomically,
so a batch stopped at any point leaves only complete folders, and the next run resumes with the
logs that have none. A folder that exists for other content or options, or that is not a
replay's, is refused before any work unless ``force``.

A log that fails (unreadable, invalid, a planner error) does not stop the others; it is listed
in the summary with its one-line error. ``OUT/summary.{json,md,parquet}`` and the savings
figure are written by `jobs.summary`.
"""

from __future__ import annotations

import contextlib
import glob
import json
import math
import os
import shutil
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from jobs.backends import get_backend, make_executor
from jobs.backends.local import stop_fork_server
from jobs.output_check import check_rrd_path, check_target, prepare_output_root, remove_if_empty
from jobs.output_lock import output_lock
from jobs.resume import Hashes, file_sha256, folder_state, options_sha256
from jobs.figure_writer import FigureWriter
from jobs.memory import release_memory
from jobs.prefetch import METRICS_MODULES, OUTPUT_MODULES, RECORDING_MODULES, Prefetch
from jobs.task_progress import TaskProgress, read_task, task_file
from jobs.tasks import (FINISH_TASK, LogJob, LogOutcome, PlannerOutput, cache_job_log, drive_cache_lock,
                        drive_cache_path, error_line, finish_log, logged_table, plan_log)
from planner.errors import UserError
from planner.vehicle import load_vehicle
from jobs.replay_job import ReplayOptions

WORK_DIR = ".ehmpp-work"  # per-batch scratch (plan spools) inside the output root
POLL_S = 1.0  # how often the reporter hears from the loop while tasks run
# What a single-log batch does aside while its last planner runs (the logged driver's rows of the
# table here, the figures in a process of their own, jobs.figure_writer) it does only for a drive
# of up to this size (its cache file; the 1369 s sample log's is 17 MB, ~50 MB is about an hour):
# for a 3-hour log the drive loaded here beside the last planner, and the figure process's copy
# of the table beside the recording, would pass the 600 MB peak `benchmarks/bench_memory.py`
# holds the batch to. Beyond it the finishing step makes both, one after the other, as before.
ASIDE_MAX_DRIVE_BYTES = 48 * 2**20
# ... and of up to this many replay ticks: the table grows with the ticks, and a long drive with
# little in it (a 3-hour ego-only log's cache is ~10 MB) passed that peak with the figure process
# and the logged rows aside (bench_memory.py at 785bf98: 650 MiB of PSS). ~1.1 h at 10 Hz.
ASIDE_MAX_TICKS = 40_000
# A single log of more ticks than this is planned by spawned workers, not by workers forked from
# the local pool's fork server: the server's pages (~150 MiB of PSS beside one worker, since a
# worker's writes copy what it shares) would pass that peak too, and a long log's planning makes
# the ~1 s the server saves at the start irrelevant.
FORKED_MAX_TICKS = 40_000
FINISH_WEIGHT = 0.1  # a finishing task's share of a log's work, for the ETA


class Reporter(Protocol):
    """What a batch tells its user (the CLI renders it; `None` = silent)."""

    def start(self, total: int, to_run: int, skipped: list[str]) -> None: ...
    def log_done(self, outcome: LogOutcome, done: int, total: int) -> None: ...
    def tick(self, done: int, total: int, fraction: float) -> None: ...
    def tasks(self, states: dict[str, dict[str, Any]]) -> None: ...  # optional: tasks' own progress
    def close(self) -> None: ...


@dataclass
class BatchResult:
    """The outcome of every log (in input order) and where the summary went (if written)."""

    outcomes: list[LogOutcome]
    summary_path: Path | None = None
    summary: dict[str, Any] | None = None  # summary.json, when written

    @property
    def failed(self) -> list[LogOutcome]:
        """The logs that failed."""
        return [o for o in self.outcomes if o.status == "failed"]


def expand_logs(inputs: list[str | Path]) -> list[Path]:
    """Logs named by ``inputs``: files as given, folders' ``*.mcap`` files (sorted), glob
    patterns' matches (sorted, ``**`` recursive); duplicates dropped. `UserError` for a path
    that does not exist, a folder without logs or a pattern that matches nothing."""
    out: list[Path] = []
    seen: set[Path] = set()
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.glob("*.mcap") if q.is_file())
            if not found:
                raise UserError(p, "folder holds no .mcap logs")
        elif p.exists():
            found = [p]
        elif glob.has_magic(str(item)):
            found = sorted(Path(q) for q in glob.glob(str(item), recursive=True) if Path(q).is_file())
            if not found:
                raise UserError(str(item), "the pattern matches no file")
        else:
            raise UserError(p, "log not found")
        for q in found:
            key = q.resolve()
            if key not in seen:
                seen.add(key)
                out.append(q)
    return out


def default_jobs() -> int:
    """One task per core."""
    return max(1, os.cpu_count() or 1)


def _load_metrics(folder: Path) -> dict[str, Any] | None:
    try:
        return json.loads((folder / "metrics.json").read_text())
    except (OSError, ValueError):
        return None


def _plan_jobs(logs: list[Path], out_root: Path, options: ReplayOptions, settings: Any, *,
               force: bool, rrd: bool, rrd_path: Path | None
               ) -> tuple[list[LogJob], dict[str, LogOutcome]]:
    """The logs to replay and the ones already up to date; `UserError` (before any work) for an
    output folder that is in the way."""
    names = [p.stem for p in logs]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})[0]
        raise UserError(None, f"two logs are named {dup!r}; their output folders would collide")
    vehicle = load_vehicle(options.vehicle)
    opt_hash = options_sha256(options, vehicle, settings)
    jobs: list[LogJob] = []
    skipped: dict[str, LogOutcome] = {}
    work = out_root / WORK_DIR
    for p in logs:
        hashes = Hashes(file_sha256(p), opt_hash)
        target = out_root / p.stem
        state, why = folder_state(target, hashes, rrd=rrd and rrd_path is None)
        if state == "up_to_date" and not force and rrd_path is None:
            metrics = _load_metrics(target)
            if metrics is not None:
                skipped[p.stem] = LogOutcome(str(p), p.stem, "up_to_date", metrics=metrics,
                                             out_dir=str(target))
                continue
        if (target.exists() or target.is_symlink()) and not target.is_dir():
            check_target(target, force)  # a file in the folder's place: say what it is
        if state in ("stale", "foreign") and not force:
            raise UserError(target, f"output folder already exists ({why}); use --force to overwrite it")
        jobs.append(LogJob(log=str(p), name=p.stem, out_dir=str(target), work_dir=str(work / p.stem),
                           options=options, hashes=hashes, settings=settings, rrd=rrd,
                           rrd_path=str(rrd_path) if rrd_path is not None else None,
                           replace=state != "missing"))
    return jobs, skipped


def _failed(job: LogJob, failures: list[PlannerOutput]) -> LogOutcome:
    first = failures[0]
    return LogOutcome(job.log, job.name, "failed", error=first.error, user_error=first.user_error)


def _execute(jobs: list[LogJob], options: ReplayOptions, *, backend: str, n_jobs: int,
             address: str | None, reporter: Reporter | None, done0: int, total: int
             ) -> dict[str, LogOutcome]:
    """Run every job's planner tasks and then its finishing task; outcomes by log name."""
    outcomes: dict[str, LogOutcome] = {}
    if not jobs:
        return outcomes
    planners = options.drivers  # built-ins and users' planners (--planner)
    units = len(jobs) * (len(planners) + FINISH_WEIGHT)
    credit = 0.0
    executor = make_executor(backend, n_jobs, address=address)
    pending: dict[Future, tuple[str, LogJob, str | None]] = {}
    outputs: dict[str, dict[str, PlannerOutput]] = {j.name: {} for j in jobs}
    # Planner tasks go in only as workers free up, and a log's finishing task goes in as soon as
    # its planners are done: logs complete one after another (an interrupted batch keeps them),
    # and only the logs in flight have planner results held here, however large the fleet.
    queue = deque((job, name) for job in jobs for name in planners)
    capacity = max(1, int(getattr(executor, "capacity", n_jobs)))
    # One log on this machine's pool: its finishing task runs here, in this process, which only
    # waits while the planners run and imports the outputs' modules meanwhile. In the pool it
    # would first wait ~1.5 s for a fresh worker (one task per worker) to spawn and import.
    # A fleet keeps it in the pool, where it overlaps the next logs' planners.
    finish_here = len(jobs) == 1 and getattr(executor, "runs_here", False)
    prefetch: Prefetch | None = None
    # With a recording to write there, its figures and report are drawn by a process of their own
    # meanwhile (jobs.figure_writer), started as soon as a core is free (the first planner done).
    figures_aside = finish_here and jobs[0].rrd and not jobs[0].rrd_path
    figure_writer: FigureWriter | None = None
    logged_rows = None  # the logged driver's rows of the table, made while the last planner runs
    core_free = False  # once a core is free (after the read-ahead): made them, started the writer
    aside = False  # whether they are made aside at all (a short enough drive, once read ahead)

    def fill() -> None:
        while queue and sum(1 for k, _, _ in pending.values() if k == "plan") < capacity:
            job, name = queue.popleft()
            pending[executor.submit(plan_log, job, name)] = ("plan", job, name)

    try:
        if finish_here:
            # Forked workers start loaded, but only once the fork server has loaded, which a
            # submit waits for: this process reads the log first (spawned ones import meanwhile).
            read_first = getattr(executor, "preloaded", False)
            ticks = None
            if read_first:
                with drive_cache_lock(jobs[0], exclusive=True):
                    ticks = _read_ahead(jobs[0])
                if ticks is not None and ticks > FORKED_MAX_TICKS:  # a long log: memory first
                    executor = _spawning_instead(executor, backend, n_jobs, address)
            read_later = _start_single_log(executor, jobs[0], fill, queue, read_ahead=not read_first)
            ticks = ticks if read_first else read_later
            aside = ticks is not None and ticks <= ASIDE_MAX_TICKS and _drive_bytes(jobs[0]) <= ASIDE_MAX_DRIVE_BYTES
            modules = METRICS_MODULES + RECORDING_MODULES if figures_aside else OUTPUT_MODULES
            if not aside:  # a long log: the figures' and recording's modules (~70 MiB, Rerun and
                modules = METRICS_MODULES  # pyarrow) are imported by the finish, not held beside the planners
                release_memory()  # and the log reader's garbage goes back to the OS first
            prefetch = Prefetch(modules, freeze=True).start()
        else:
            fill()
        while pending:
            if finish_here and not core_free and not queue and len(pending) < (os.cpu_count() or 1):
                # a core is free: the logged driver's rows, and the figure process, which imports
                # meanwhile (not for a long log: peak memory, ASIDE_MAX_DRIVE_BYTES / _TICKS)
                core_free = True
                if aside:
                    logged_rows = logged_table(jobs[0])
                    if figures_aside:
                        figure_writer = _start_figure_writer()
            polled = list(pending.values())
            done, _ = wait(list(pending), timeout=POLL_S, return_when=FIRST_COMPLETED)
            if reporter is not None and hasattr(reporter, "tasks"):  # before the logs they finish
                reporter.tasks(_task_states(polled, planners))
            for fut in done:
                kind, job, name = pending.pop(fut)
                err = fut.exception()
                if kind == "plan":
                    credit += 1.0
                    out = fut.result() if err is None else PlannerOutput(name, error=error_line(err))
                    got = outputs[job.name]
                    got[out.planner] = out
                    if len(got) < len(planners):
                        continue
                    failures = [got[p] for p in planners if got[p].error]
                    if failures:
                        outcomes[job.name] = _failed(job, failures)
                        credit += FINISH_WEIGHT
                    else:
                        results = {p: got[p].result for p in planners}
                        if prefetch is None:
                            pending[executor.submit(finish_log, job, results)] = ("finish", job, None)
                            continue
                        # The pool has no more work: close it first. Unless it stopped spawning
                        # (above), it replaces each worker that exits after its task, and a stop
                        # during the finish would kill such an idle replacement inside the task
                        # queue's lock, where the next one would wait for ever. Its fork server
                        # goes too: it would hold its ~180 MiB beside the finish's peak.
                        executor.shutdown(wait=True)
                        if getattr(executor, "preloaded", False):
                            stop_fork_server()
                        prefetch.join()
                        credit += FINISH_WEIGHT
                        outcomes[job.name] = finish_log(job, results, stages=_ReportedStages(job, reporter),
                                                        figure_writer=figure_writer, logged_rows=logged_rows)
                else:
                    credit += FINISH_WEIGHT
                    outcomes[job.name] = fut.result() if err is None else _failed(
                        job, [PlannerOutput("", error=error_line(err))])
                outputs.pop(job.name, None)
                if reporter is not None:
                    reporter.log_done(outcomes[job.name], done0 + len(outcomes), total)
            fill()
            if reporter is not None:
                reporter.tick(done0 + len(outcomes), total, credit / units)
    except BaseException:
        executor.terminate()  # type: ignore[attr-defined] - every backend's executor has it
        raise
    finally:
        if figure_writer is not None:
            figure_writer.close()
    executor.shutdown(wait=True)
    return outcomes


def _start_single_log(executor: Any, job: LogJob, fill: Any, queue: deque, *, read_ahead: bool) -> float | None:
    """Submit a single log's planner tasks (``fill``) and, with ``read_ahead``, read its log
    meanwhile (`_read_ahead`, whose ticks it returns), under `drive_cache_lock`, which the
    workers wait for (`jobs.tasks.read_job_log`)."""
    with drive_cache_lock(job, exclusive=True):
        fill()
        if not queue and hasattr(executor, "stop_spawning"):
            executor.stop_spawning()  # each planner has its fresh worker: none to replace
        return _read_ahead(job) if read_ahead else None


def _spawning_instead(executor: Any, backend: str, n_jobs: int, address: str | None) -> Any:
    """A pool of spawned workers in place of ``executor`` (forked, and not used yet), whose fork
    server is stopped (`FORKED_MAX_TICKS`)."""
    executor.shutdown(wait=True)
    stop_fork_server()
    return make_executor(backend, n_jobs, address=address)


def _drive_bytes(job: LogJob) -> float:
    """The size of the drive cache of ``job`` (`jobs.tasks.drive_cache_path`); inf if unknown."""
    try:
        return float(drive_cache_path(job).stat().st_size)
    except OSError:
        return math.inf


def _start_figure_writer() -> FigureWriter | None:
    """A started `FigureWriter`, or None if no process could be started (the figures are then
    drawn in this process, as without one)."""
    try:
        return FigureWriter().start()
    except Exception:  # noqa: BLE001 - an optimisation: the finish works without it
        return None


def _read_ahead(job: LogJob) -> float | None:
    """Read the log of a single-log batch into its work folder's drive cache
    (`jobs.tasks.cache_job_log`) while its planner workers spawn and import (or, forked from
    the local pool's fork server, while that server loads), so that each then
    loads the cache (~0.05 s) instead of both reading the log at once (~1 s each, on the same
    cores). The caller holds `drive_cache_lock` meanwhile, which the workers wait for. Returns
    about how many ticks the replay has (the drive's duration times the options' rate), or None
    if the read failed: that is not reported here, the planner tasks meet it again and report it."""
    try:
        drive = cache_job_log(job)
        t = drive.ego["t"]
        return float(t.max() - t.min()) * float(job.options.hz) if len(t) else 0.0
    except Exception:  # noqa: BLE001 - see the docstring
        return None


class _ReportedStages(TaskProgress):
    """The progress of a finishing task run in the batch's own process: its file as usual, and
    each stage straight to the reporter (the loop that polls the files is busy running it)."""

    def __init__(self, job: LogJob, reporter: Reporter | None) -> None:
        super().__init__(task_file(job.work_dir, FINISH_TASK))
        self.log_name, self.reporter = job.name, reporter

    def _write(self) -> None:
        super()._write()
        if self.reporter is not None and hasattr(self.reporter, "tasks"):
            self.reporter.tasks({self.log_name: {FINISH_TASK: dict(self.state)}})


def _task_states(running: Any, planners: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """What the tasks still pending wrote (`jobs.task_progress`): ``{log: {task: state}}``,
    the planners' ticks and the finishing task's stage."""
    out: dict[str, dict[str, Any]] = {}
    for kind, job, _ in running:
        names = (FINISH_TASK,) if kind == "finish" else planners
        out.setdefault(job.name, {}).update({n: read_task(task_file(job.work_dir, n)) for n in names})
    return out


def _lock_outputs(out_root: Path, logs: list[Path]) -> contextlib.ExitStack:
    """The locks of every log's output folder (`jobs.output_lock`: one writer per folder; stale
    temporaries of killed runs cleared) and of the batch's scratch folder, all held until the
    returned stack closes. `UserError` naming the folder when another replay holds one."""
    stack = contextlib.ExitStack()
    try:
        for p in logs:
            stack.enter_context(output_lock(out_root / Path(p).stem))
        stack.enter_context(output_lock(out_root / WORK_DIR, busy=out_root))
    except BaseException:
        stack.close()
        raise
    return stack


def run_batch(logs: list[Path], out_root: str | Path, options: ReplayOptions, *,
              settings: Any = None, force: bool = False, rrd: bool = True,
              rrd_path: Path | None = None, backend: str = "local", jobs: int | None = None,
              address: str | None = None, summary: bool | None = None,
              reporter: Reporter | None = None) -> BatchResult:
    """Replay ``logs`` into ``out_root/<log name>/`` (see the module docstring). ``jobs``:
    tasks at once (default one per core); ``summary``: write the fleet summary (default: with
    more than one log). Before any work the output root is created and probed for writing,
    the ``--rrd`` path is checked, and every log's output folder is locked
    (`jobs.output_lock`) for the whole batch, so a second batch writing any of them refuses
    with one line."""
    options.validate()
    get_backend(backend)  # an unknown backend fails before any work
    if address is not None and backend != "ray":
        raise UserError("--ray-address", "only applies with --backend ray")
    if rrd_path is not None and len(logs) != 1:
        raise UserError("--rrd", "give --rrd with a single log only (each folder gets replay.rrd)")
    out_root = Path(out_root)
    n_jobs = jobs if jobs is not None else default_jobs()
    if n_jobs < 1:
        raise UserError("--jobs", f"must be >= 1, got {n_jobs}")
    names = [Path(p).stem for p in logs]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})[0]
        raise UserError(None, f"two logs are named {dup!r}; their output folders would collide")
    if rrd and rrd_path is not None:
        check_rrd_path(Path(rrd_path))
    created = prepare_output_root(out_root)
    try:
        return _locked_batch(logs, out_root, options, settings=settings, force=force, rrd=rrd,
                             rrd_path=rrd_path, backend=backend, n_jobs=n_jobs, address=address,
                             summary=summary, reporter=reporter)
    finally:
        if created:
            remove_if_empty(out_root)  # only if nothing was written (a refusal before any work)


def _locked_batch(logs: list[Path], out_root: Path, options: ReplayOptions, *, settings: Any,
                  force: bool, rrd: bool, rrd_path: Path | None, backend: str, n_jobs: int,
                  address: str | None, summary: bool | None, reporter: Reporter | None) -> BatchResult:
    """`run_batch` once the checks are done: under the output locks."""
    with _lock_outputs(out_root, logs):
        todo, skipped = _plan_jobs(logs, out_root, options, settings, force=force, rrd=rrd,
                                   rrd_path=rrd_path)
        work = out_root / WORK_DIR
        shutil.rmtree(work, ignore_errors=True)  # spools of an interrupted batch
        if reporter is not None:
            reporter.start(len(logs), len(todo), sorted(skipped))
        t0 = time.monotonic()
        try:
            done = _execute(todo, options, backend=backend, n_jobs=n_jobs, address=address,
                            reporter=reporter, done0=len(skipped), total=len(logs))
        finally:
            shutil.rmtree(work, ignore_errors=True)
            if reporter is not None:
                reporter.close()
        outcomes = [skipped.get(p.stem) or done[p.stem] for p in logs]
        result = BatchResult(outcomes)
        if summary if summary is not None else len(logs) > 1:
            from jobs.summary import write_fleet_summary

            result.summary_path, result.summary = write_fleet_summary(out_root, outcomes,
                                                                      wall_s=time.monotonic() - t0)
    return result
