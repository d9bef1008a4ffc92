"""Bounded memory of a batch (issue 13, item 6): a planner's trace goes to a file of the work
folder, not through the parent; every local task runs in a fresh worker that hands freed memory
back at once; and the finishing task still writes the same folder from those files."""

from __future__ import annotations

import json
import os
import pickle

import numpy as np
import polars as pl
import pytest

from jobs.backends import make_executor
from jobs.memory import ALLOCATOR_ENV, prompt_allocator_env, release_memory
from jobs.replay_job import ReplayOptions
from jobs.resume import Hashes
from jobs.tasks import LogJob, SavedOutput, finish_log, plan_log
from replay.sim.plan_spool import PlanSpool
from test_closed_loop import write_log


def _pid() -> int:
    return os.getpid()


def _allocator_env() -> dict[str, str | None]:
    return {k: os.environ.get(k) for k in ALLOCATOR_ENV}


def test_local_backend_runs_each_task_in_a_fresh_worker():
    ex = make_executor("local", 1)
    try:
        pids = [ex.submit(_pid).result(timeout=120) for _ in range(3)]
        env = ex.submit(_allocator_env).result(timeout=120)
    finally:
        ex.shutdown(wait=True)
    assert len(set(pids)) == 3 and os.getpid() not in pids  # one worker, never reused
    for key, value in ALLOCATOR_ENV.items():  # polars' allocator in the workers hands freed pages back
        assert env[key].endswith(value)


def test_prompt_allocator_env_has_the_last_word_once():
    env = {"_RJEM_MALLOC_CONF": "dirty_decay_ms:500,muzzy_decay_ms:1000"}  # polars' defaults
    prompt_allocator_env(env)
    prompt_allocator_env(env)  # idempotent
    assert env == {"_RJEM_MALLOC_CONF": "dirty_decay_ms:500,muzzy_decay_ms:1000,dirty_decay_ms:0,muzzy_decay_ms:0"}
    env = {}
    prompt_allocator_env(env)
    assert env == ALLOCATOR_ENV
    release_memory()  # runs whatever the libc (garbage collection at least)


def test_saved_output_round_trip_and_removal(tmp_path):
    spool = PlanSpool(tmp_path / "plans-x.pkl")
    spool.append({"k": 1})
    spool.close()
    out = ({"trace": np.arange(1000.0)}, spool, None, 1.5)
    saved = SavedOutput.save(tmp_path / "output-x.pkl", out)
    assert saved.spool == str(spool.path)
    assert len(pickle.dumps(saved)) < 300  # what goes through the parent: two paths
    back = saved.load()
    assert np.array_equal(back[0]["trace"], out[0]["trace"]) and back[3] == 1.5
    assert list(back[1]) == [{"k": 1}]
    saved.remove()
    assert not (tmp_path / "output-x.pkl").exists() and not spool.path.exists()
    assert list(tmp_path.iterdir()) == []  # no temp file left behind


def test_batch_tasks_pass_files_and_the_folder_is_complete(tmp_path):
    log = tmp_path / "drive.mcap"
    write_log(log, duration=8.0)
    work = tmp_path / "work"
    job = LogJob(log=str(log), name="drive", out_dir=str(tmp_path / "out" / "drive"), work_dir=str(work),
                 options=ReplayOptions(), hashes=Hashes("a" * 64, "b" * 64), rrd=True)
    outs = {p: plan_log(job, p) for p in ("ehmpp", "baseline")}
    assert len(list(work.glob("drive-*.pkl"))) == 1  # read once, loaded by the log's other tasks
    for p, o in outs.items():
        assert o.error is None, o.error
        assert isinstance(o.result, SavedOutput)
        assert len(pickle.dumps(o)) < 1000  # the parent holds paths, not the trace
        trace, spool, _, _ = o.result.load()
        assert len(spool) == len(trace) - (trace.end_reason == "route_end")  # a plan per tick planned
    outcome = finish_log(job, {p: o.result for p, o in outs.items()})
    assert outcome.status == "done", outcome.error
    folder = tmp_path / "out" / "drive"
    table = pl.read_parquet(folder / "results.parquet")
    info = json.loads((folder / "run.json").read_text())
    for p, o in outs.items():
        assert table.filter(pl.col("driver") == p).height == info["drivers"][p]["ticks"] > 0
    assert (folder / "replay.rrd").stat().st_size > 0
    assert not any(work.glob("output-*.pkl")) and not any(work.glob("plans-*.pkl"))  # cleaned up


def test_finish_log_takes_the_tuples_a_library_caller_has(tmp_path):
    """`finish_log` still accepts `run_planner`'s tuples as they are (no files)."""
    log = tmp_path / "drive.mcap"
    write_log(log, duration=5.0)
    job = LogJob(log=str(log), name="drive", out_dir=str(tmp_path / "out" / "drive"),
                 work_dir=str(tmp_path / "work"), options=ReplayOptions(), hashes=Hashes("a" * 64, "b" * 64),
                 rrd=False)
    outs = {p: plan_log(job, p).result.load() for p in ("ehmpp", "baseline")}
    outcome = finish_log(job, outs)
    assert outcome.status == "done", outcome.error
    assert pytest.approx(outcome.metrics["drivers"]["ehmpp"]["progress"]["duration_s"], abs=0.11) == 5.0
