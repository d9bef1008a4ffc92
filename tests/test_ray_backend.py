"""The Ray backend gives what the local backend gives: 3 short logs through `run_batch` on a
local Ray (2 CPUs) and on the local process pool; metrics and results tables equal apart from
the timing fields. Skipped when the optional extra is not installed (pip install -e ".[ray]")."""

from __future__ import annotations

import json
from pathlib import Path

import polars as pl
import pytest

ray = pytest.importorskip("ray", reason='Ray is optional: pip install -e ".[ray]" to run this test')

from jobs.fleet import run_batch  # noqa: E402
from jobs.replay_job import ReplayOptions  # noqa: E402
from metrics.summary import strip_timing  # noqa: E402
from replay.sim.results import TIMING_COLUMNS  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
LOGS = [ROOT / "sample_logs" / f"{n}.mcap" for n in ("urban_udds", "hilly_wltc", "aggressive_us06")]


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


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
