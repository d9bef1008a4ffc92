"""How a batch feeds its backend (`jobs.fleet`): planner tasks only as workers free up, a log's
finishing task as soon as its planners are done, so logs complete one after another and only
the logs in flight are held in memory. Checked with a recording in-process backend."""

from __future__ import annotations

import threading
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from pathlib import Path

import jobs.backends as backends
from jobs.fleet import run_batch
from jobs.replay_job import ReplayOptions
from test_closed_loop import write_log

EVENTS: list[tuple[str, str, str]] = []  # (event, kind, log) in order
LOCK = threading.Lock()


class Recording(Executor):
    """One worker thread; records every submit and completion and the plan tasks in flight."""

    most_seen = 0  # most planner tasks handed over and not yet done, over every instance

    def __init__(self, jobs: int) -> None:
        self.pool = ThreadPoolExecutor(1)
        self.capacity = 1
        self.in_flight = 0
        self.most = 0

    def submit(self, fn, /, *args, **kwargs) -> Future:
        kind = "plan" if fn.__name__ == "plan_log" else "finish"
        with LOCK:
            EVENTS.append(("submit", kind, args[0].name))
            if kind == "plan":
                self.in_flight += 1
                self.most = max(self.most, self.in_flight)
                Recording.most_seen = max(Recording.most_seen, self.most)

        def run():
            try:
                return fn(*args, **kwargs)
            finally:
                with LOCK:
                    EVENTS.append(("done", kind, args[0].name))
                    if kind == "plan":
                        self.in_flight -= 1
        return self.pool.submit(run)

    def terminate(self) -> None:
        self.pool.shutdown(cancel_futures=True)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self.pool.shutdown(wait=wait, cancel_futures=cancel_futures)


def executor(jobs: int, *, address: str | None = None) -> Executor:
    return Recording(jobs)


def test_logs_finish_one_after_another_with_one_worker(tmp_path, monkeypatch):
    monkeypatch.setitem(backends.BACKENDS, "recording", __name__)
    EVENTS.clear()
    Recording.most_seen = 0
    logs = [write_log(tmp_path / f"log{i}.mcap", duration=4.0) for i in range(3)]
    opts = ReplayOptions(planner_factory="test_closed_loop:make_double")
    res = run_batch(logs, tmp_path / "out", opts, backend="recording", jobs=1, rrd=False)
    assert [o.status for o in res.outcomes] == ["done"] * 3
    assert Recording.most_seen == 1  # never more planner tasks handed over than it runs at once
    finished = [log for ev, kind, log in EVENTS if ev == "done" and kind == "finish"]
    assert finished == ["log0", "log1", "log2"]
    # log0's folder is complete before log2's planners start: an interruption keeps it
    first_done = EVENTS.index(("done", "finish", "log0"))
    assert EVENTS.index(("submit", "plan", "log2")) > first_done
    assert all(Path(tmp_path / "out" / f"log{i}" / "metrics.json").is_file() for i in range(3))
