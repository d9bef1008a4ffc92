"""A single-log batch on the local pool: the log is read once, before the planner workers start
(they load the drive cache), and the finishing task runs in the batch's own process, which has
imported the outputs' modules while the planners ran (`jobs.prefetch`). A fleet keeps its
finishing tasks in the pool."""

from __future__ import annotations

import gc
import json
import os
import sys
import threading
import time
from pathlib import Path

import polars as pl
import pytest

import jobs.fleet as fleet
import jobs.tasks as tasks
from jobs.fleet import run_batch
from jobs.prefetch import OPTIONAL_MODULES, OUTPUT_MODULES, Prefetch
from jobs.replay_job import ReplayOptions, run_replay
from jobs.resume import Hashes
from jobs.tasks import FINISH_TASK, LogJob, cache_job_log, drive_cache_lock, read_job_log
from test_closed_loop import write_log


class Stages:
    """A batch reporter that keeps the finishing task's stages it is told about."""

    def __init__(self) -> None:
        self.finish_stages: list[str] = []

    def start(self, total, to_run, skipped): ...
    def log_done(self, outcome, done, total): ...
    def tick(self, done, total, fraction): ...
    def close(self): ...

    def tasks(self, states):
        for per_task in states.values():
            st = per_task.get(FINISH_TASK) or {}
            if st.get("stage") and st["stage"] not in self.finish_stages:
                self.finish_stages.append(st["stage"])


_FINISH_PIDS: list[int] = []


def _spy_finish(*args, **kwargs):
    """`finish_log`, noting the pid it runs in (module-level: a pool worker unpickles it by
    name and notes its own pid in its own copy of the list)."""
    _FINISH_PIDS.append(os.getpid())
    return tasks.finish_log(*args, **kwargs)


@pytest.fixture
def finishes(monkeypatch):
    """The pids of this process that `jobs.fleet` called `finish_log` in."""
    _FINISH_PIDS.clear()
    monkeypatch.setattr(fleet, "finish_log", _spy_finish)
    yield _FINISH_PIDS
    gc.unfreeze()  # a single-log batch froze this (pytest's) process's objects: not the next tests'


def test_prefetch_with_freeze_takes_the_objects_out_of_the_collector():
    gc.unfreeze()
    try:
        Prefetch(["json"], freeze=True).start().join()
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
    Prefetch(["json"]).start().join()
    assert gc.get_freeze_count() == 0


def test_prefetch_imports_in_a_thread_and_keeps_going_past_a_failure():
    name = "json.tool"
    sys.modules.pop(name, None)
    p = Prefetch(["no_such_module_for_ehmpp", name]).start()
    p.join()
    assert p.failed == ["no_such_module_for_ehmpp"]
    assert name in sys.modules
    Prefetch([]).join()  # never started: returns at once


def test_output_modules_are_importable():
    """Every module the finishing step needs imports; only the optional ones (pandas, not a
    dependency) may be missing."""
    p = Prefetch(OUTPUT_MODULES).start()
    p.join()
    assert set(p.failed) <= set(OPTIONAL_MODULES), p.failed


def test_single_log_batch_finishes_in_this_process_and_reports_its_stages(tmp_path, finishes):
    log = tmp_path / "drive.mcap"
    write_log(log, duration=6.0)
    stages = Stages()
    res = run_batch([log], tmp_path / "out", ReplayOptions(), rrd=False, jobs=2, reporter=stages)
    assert [o.status for o in res.outcomes] == ["done"], res.outcomes
    assert finishes == [os.getpid()]
    assert (tmp_path / "out" / "drive" / "metrics.json").is_file()
    assert "writing figures and report.md" in stages.finish_stages


@pytest.fixture
def parts_used(monkeypatch):
    """The drivers whose rows of the results table `finish_log` was handed made already."""
    made: list[str] = []
    real = tasks.assemble_result

    def spy(*args, table_parts=None, **kwargs):
        made.extend(sorted(table_parts or {}))
        return real(*args, table_parts=table_parts, **kwargs)

    monkeypatch.setattr(tasks, "assemble_result", spy)
    return made


def test_the_tables_parts_made_aside_give_the_librarys_table(tmp_path, parts_used):
    """A single-log batch makes each planner's rows of the results table in its worker and the
    logged driver's while the planners run (`jobs.tasks.logged_table`): the table it writes is
    the library replay's (`run_replay`), the timing columns aside, and was assembled from those
    parts, not remade."""
    log = tmp_path / "drive.mcap"
    write_log(log, duration=12.0, red=(60.0, 8.0), parked=120.0)
    res = run_batch([log], tmp_path / "out", ReplayOptions(), rrd=False, jobs=2)
    gc.unfreeze()
    assert [o.status for o in res.outcomes] == ["done"], res.outcomes
    assert parts_used == ["baseline", "ehmpp", "logged"]
    batch = pl.read_parquet(tmp_path / "out" / "drive" / "results.parquet")
    library = run_replay(log, ReplayOptions(workers=1)).result.table
    keep = [c for c in batch.columns if not c.endswith("_ms")]
    assert batch.schema == library.schema
    assert batch.select(keep).equals(library.select(keep))


@pytest.mark.parametrize("max_bytes, max_ticks, aside", [(48 * 2**20, 40_000, True), (100, 40_000, False),
                                                         (48 * 2**20, 50, False)])
def test_work_is_done_aside_only_for_a_drive_up_to_a_size(tmp_path, monkeypatch, parts_used, max_bytes,
                                                          max_ticks, aside):
    """A single log with a recording: up to `ASIDE_MAX_DRIVE_BYTES` of drive and
    `ASIDE_MAX_TICKS` ticks (6 s here: 60), its figures come from the figure process (the parent
    waits for them, ``report_figures_wait_s``) and the logged driver's rows are made while the
    planners run; beyond either (peak memory) the finishing step makes both. The table is the
    same either way."""
    log = tmp_path / "drive.mcap"
    write_log(log, duration=6.0)
    monkeypatch.setattr(fleet, "ASIDE_MAX_DRIVE_BYTES", max_bytes)
    monkeypatch.setattr(fleet, "ASIDE_MAX_TICKS", max_ticks)
    res = run_batch([log], tmp_path / "out", ReplayOptions(), rrd=True, jobs=2)
    gc.unfreeze()
    assert [o.status for o in res.outcomes] == ["done"], res.outcomes
    wall = json.loads((tmp_path / "out" / "drive" / "metrics.json").read_text())["health"]["wall_s"]
    assert ("report_figures_wait_s" in wall) is aside
    assert ("logged" in parts_used) is aside and {"baseline", "ehmpp"} <= set(parts_used)
    assert (tmp_path / "out" / "drive" / "fig_speed.png").is_file()


def test_a_fleet_finishes_its_logs_in_the_pool(tmp_path, finishes):
    logs = []
    for name in ("a", "b"):
        logs.append(tmp_path / f"{name}.mcap")
        write_log(logs[-1], duration=6.0)
    res = run_batch(logs, tmp_path / "out", ReplayOptions(), rrd=False, jobs=2)
    assert [o.status for o in res.outcomes] == ["done", "done"], res.outcomes
    assert finishes == []  # in pool workers (each notes its pid in its own list)
    for name in ("a", "b"):
        assert (tmp_path / "out" / name / "metrics.json").is_file()


def _job(tmp_path, log):
    return LogJob(log=str(log), name="drive", out_dir=str(tmp_path / "out" / "drive"),
                  work_dir=str(tmp_path / "work"), options=ReplayOptions(), hashes=Hashes("a" * 64, "b" * 64))


def test_read_ahead_fills_the_drive_cache_the_tasks_load(tmp_path):
    log = tmp_path / "drive.mcap"
    write_log(log, duration=6.0)
    job = _job(tmp_path, log)
    fleet._read_ahead(job)
    cached = list((tmp_path / "work").glob("drive-*.pkl"))
    assert len(cached) == 1
    log.unlink()  # the tasks now load the cache: the log itself is not read again
    assert read_job_log(job).ego.height > 2


def test_read_ahead_of_a_bad_log_leaves_the_error_to_the_tasks(tmp_path):
    log = tmp_path / "drive.mcap"
    log.write_bytes(b"not an mcap" * 20)
    job = _job(tmp_path, log)
    fleet._read_ahead(job)  # no exception here
    assert not list((tmp_path / "work").glob("drive-*.pkl"))
    res = run_batch([log], tmp_path / "out", ReplayOptions(), rrd=False, jobs=2)
    assert res.outcomes[0].status == "failed" and "drive.mcap" in res.outcomes[0].error


@pytest.mark.skipif(tasks.fcntl is None, reason="no flock: a task does not wait for the read-ahead")
def test_a_task_waits_for_the_read_ahead_and_loads_its_cache(tmp_path):
    log = tmp_path / "drive.mcap"
    write_log(log, duration=6.0)
    job = _job(tmp_path, log)
    got = []
    with drive_cache_lock(job, exclusive=True):  # the batch's parent, reading ahead
        task = threading.Thread(target=lambda: got.append(read_job_log(job)))
        task.start()
        time.sleep(0.5)
        assert task.is_alive() and not got  # waiting for the parent
        drive = cache_job_log(job)
        log.unlink()  # from here on only the cache can give the drive
    task.join(60)
    assert got and got[0].ego.height == drive.ego.height


def test_without_a_lock_file_a_task_reads_the_log_itself(tmp_path):
    log = tmp_path / "drive.mcap"
    write_log(log, duration=6.0)
    job = _job(tmp_path, log)
    (tmp_path / "work").write_text("a file where the work folder should be")
    with drive_cache_lock(job, exclusive=True):  # cannot lock: goes on without
        assert read_job_log(job).ego.height > 2  # read from the log, no cache


def _signals_delivered() -> None:
    """In the child before it runs the CLI: SIGTERM not blocked (a child inherits its parent's
    signal mask)."""
    import signal

    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})


def test_a_stop_while_the_parent_finishes_a_log_leaves_nothing(tmp_path):
    """A stop (SIGTERM: the CLI's own handler, the same unwinding as Ctrl-C, and unlike SIGINT
    not left ignored by whatever ran before in this process) once the finishing step has begun
    in the batch's own process: exit 143 with one line, no output folder, temporary or work
    file left, no hang. The signal goes as soon as the finishing step's progress file appears
    (polled every 5 ms): its first stage, with the table, metrics, figures and recording still
    ahead (~0.5 s at least for a 2-minute window). Should the run still end first, it is
    repeated once with a longer window."""
    import glob
    import signal
    import subprocess

    root = Path(__file__).resolve().parent.parent
    for end in ("120", "400"):
        out = tmp_path / f"out-{end}"
        proc = subprocess.Popen([sys.executable, "-m", "ehmpp_cli", "replay",
                                 str(root / "sample_logs" / "urban_udds.mcap"), "--out", str(out), "--end", end],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=root,
                                preexec_fn=_signals_delivered)
        deadline = time.monotonic() + 600
        while not glob.glob(str(out / ".ehmpp-work" / "*" / "progress-finish.json")):
            assert proc.poll() is None and time.monotonic() < deadline, "the replay ended before its finishing step"
            time.sleep(0.005)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)  # a hang fails here
        if proc.returncode != 0:
            break
    assert proc.returncode == 143, (proc.returncode, err)
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("ehmpp: terminated")
    assert not out.exists() or not any(out.iterdir()), list(out.rglob("*"))
