"""The Ray backend gives what the local backend gives: 3 short logs through `run_batch` on a
local Ray (2 CPUs) and on the local process pool; metrics and results tables equal apart from
the timing fields. Skipped when the optional extra is not installed (pip install -e ".[ray]")."""

from __future__ import annotations

import json
import os
from pathlib import Path

import polars as pl
import pytest

ray = pytest.importorskip("ray", reason='Ray is optional: pip install -e ".[ray]" to run this test')

from jobs.fleet import run_batch  # noqa: E402
from jobs.memory import ALLOCATOR_ENV  # noqa: E402
from jobs.replay_job import ReplayOptions  # noqa: E402
from metrics.summary import strip_timing  # noqa: E402
from replay.sim.results import TIMING_COLUMNS  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
LOGS = [ROOT / "sample_logs" / f"{n}.mcap" for n in ("urban_udds", "hilly_wltc", "aggressive_us06")]


@pytest.fixture(scope="module")
def local_ray():
    """A Ray started by the caller, like a cluster's nodes: without the CLI's allocator settings
    in its environment (jobs.memory), so the tasks must bring them."""
    saved = {k: os.environ.pop(k) for k in ALLOCATOR_ENV if k in os.environ}
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    finally:
        os.environ.update(saved)
    try:
        yield
    finally:
        ray.shutdown()


def test_tasks_on_a_ray_started_elsewhere_get_the_allocator_settings(local_ray):
    from jobs.backends.ray import RayExecutor

    ex = RayExecutor(2)
    # os.getenv: a function the worker can import (this test module is not on its path)
    seen = {k: ex.submit(os.getenv, k).result(timeout=120) for k in ALLOCATOR_ENV}
    # polars, once loaded in a worker, puts its own defaults first: ours must be the last word
    assert all((seen[k] or "").endswith(v) for k, v in ALLOCATOR_ENV.items()), seen


def test_ray_outputs_equal_local(local_ray, tmp_path):
    opts = ReplayOptions(start_s=195.0, end_s=201.0)
    on_ray = run_batch(LOGS, tmp_path / "ray", opts, backend="ray", jobs=2, rrd=False)
    local = run_batch(LOGS, tmp_path / "local", opts, backend="local", jobs=2, rrd=False)
    assert [o.status for o in on_ray.outcomes] == ["done"] * 3 == [o.status for o in local.outcomes]
    assert ray.is_initialized()  # the batch used the Ray this test started and left it running
    for log in LOGS:
        a = json.loads((tmp_path / "ray" / log.stem / "metrics.json").read_text())
        b = json.loads((tmp_path / "local" / log.stem / "metrics.json").read_text())
        assert a["drivers"]["ehmpp"]["progress"]["distance_m"] > 10.0
        assert strip_timing(a) == strip_timing(b)
        ta = pl.read_parquet(tmp_path / "ray" / log.stem / "results.parquet").drop(TIMING_COLUMNS)
        tb = pl.read_parquet(tmp_path / "local" / log.stem / "results.parquet").drop(TIMING_COLUMNS)
        assert ta.equals(tb)
        ra = json.loads((tmp_path / "ray" / log.stem / "run.json").read_text())
        rb = json.loads((tmp_path / "local" / log.stem / "run.json").read_text())
        assert ra["hashes"] == rb["hashes"]
    sa = json.loads((tmp_path / "ray" / "summary.json").read_text())
    sb = json.loads((tmp_path / "local" / "summary.json").read_text())
    for s in (sa, sb):
        s.pop("wall_s")
        for row in s["logs"]:
            row.pop("log_path")
    assert sa == sb


def test_ray_sweep_equals_local(local_ray, tmp_path):
    """A short sweep (20 s of urban_udds, 195-215 s, 2 settings plus each planner's default: 5 runs) as Ray
    tasks gives the local backend's rows and sweep.json."""
    from jobs.sweep import SweepOptions, run_sweep, write_sweep

    log = ROOT / "sample_logs" / "urban_udds.mcap"
    base = dict(settings=("40", "limit"), start_s=195.0, end_s=215.0, jobs=2)
    on_ray = run_sweep(log, SweepOptions(**base, backend="ray"))
    local = run_sweep(log, SweepOptions(**base, backend="local"))
    assert ray.is_initialized()  # the sweep used the Ray this test started and left it running
    assert on_ray.rows.height == 5
    assert set(zip(on_ray.rows["planner"], on_ray.rows["cruise"])) == {
        ("ehmpp", "40"), ("ehmpp", "limit"), ("ehmpp", "v_opt"), ("baseline", "40"), ("baseline", "limit")}
    assert (on_ray.rows["distance_m"] > 20.0).all()
    assert on_ray.rows.equals(local.rows)
    assert on_ray.summary == local.summary
    a = write_sweep(on_ray, tmp_path / "ray" / "sweep")
    b = write_sweep(local, tmp_path / "local" / "sweep")
    assert json.loads((a / "sweep.json").read_text()) == json.loads((b / "sweep.json").read_text())
    assert pl.read_parquet(a / "pareto.parquet").equals(pl.read_parquet(b / "pareto.parquet"))
