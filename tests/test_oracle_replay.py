"""The oracle as a fourth driver of a replay: rows in the results table, `drivers.oracle` in the
metrics, `comparison.optimality_gap`, figures and its own Rerun entity; a failing oracle never
spoils the other drivers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest
from rerun.chunk import RrdReader

from jobs.replay_job import ReplayOptions, replay_drive, run_info_for
from metrics.summary import compute_metrics
from planner.energy import trace_energy
from planner.vehicle import load_vehicle
from replay.logs.reader import read_drive
from test_closed_loop import write_log

ROOT = Path(__file__).resolve().parents[1]
URBAN = ROOT / "sample_logs" / "urban_udds.mcap"
VEH = load_vehicle("bolt_2020")
DOUBLES = dict(planner_factory="test_closed_loop:make_double", keep_plans="none", workers=1)


def _metrics(drive, result, options):
    return compute_metrics(result.table, run_info_for(drive, VEH, options, result), VEH)


def test_oracle_is_a_fourth_driver_matched_to_the_baseline(tmp_path: Path) -> None:
    drive = read_drive(write_log(tmp_path / "d.mcap", duration=40.0, red=(100.0, 12.0)))
    opts = ReplayOptions(oracle=True, oracle_match="baseline", **DOUBLES)
    res = replay_drive(drive, VEH, opts)
    assert set(res.table["driver"].unique()) == {"ehmpp", "baseline", "logged", "oracle"}
    assert res.oracle["ok"] and res.oracle["match"] == "baseline"
    m = _metrics(drive, res, opts)
    assert set(m["drivers"]["oracle"]) == set(m["drivers"]["baseline"])
    o, b = m["drivers"]["oracle"], m["drivers"]["baseline"]
    assert o["progress"]["duration_s"] == pytest.approx(b["progress"]["duration_s"], abs=1e-6)
    assert o["progress"]["distance_m"] == pytest.approx(b["progress"]["distance_m"], rel=1e-6)
    assert o["safety"]["red_violations"] == 0 and o["safety"]["collisions"] == 0
    gap = m["comparison"]["optimality_gap"]
    assert 0.0 <= gap["baseline"] < 100.0  # the double obeys every constraint: the oracle is below it
    # the EHMPP double drove a different distance in the same time: not comparable, and why
    if gap["ehmpp"] is None:
        assert "not comparable" in m["comparison"]["optimality"]["reasons"]["ehmpp"]
    assert m["comparison"]["optimality"]["clairvoyant"] is True
    # the gap is the normalised energy per km, recomputed by hand
    part = res.table.filter(pl.col("driver") == "baseline")
    e = trace_energy(part["t"].to_numpy(), part["v"].to_numpy(), None, part["grade"].to_numpy(), VEH)
    from planner.end_state import normalised_net_kwh
    e_b = normalised_net_kwh(e.net_kwh, float(part["v"][-1]), VEH) / e.distance_m
    e_o = res.oracle["summary"]["normalised_net_kwh"] / res.oracle["summary"]["distance_m"]
    assert gap["baseline"] == pytest.approx(100 * (e_b - e_o) / e_b, rel=1e-3)


def test_a_failing_oracle_never_spoils_the_other_drivers(tmp_path: Path, monkeypatch) -> None:
    import replay.sim.oracle as oracle_mod

    def boom(*_a, **_k):
        raise RuntimeError("boom")

    monkeypatch.setattr(oracle_mod, "solve_oracle", boom)
    drive = read_drive(write_log(tmp_path / "d.mcap", duration=15.0))
    opts = ReplayOptions(oracle=True, **DOUBLES)
    res = replay_drive(drive, VEH, opts)
    assert set(res.table["driver"].unique()) == {"ehmpp", "baseline", "logged"}
    assert not res.oracle["ok"] and "boom" in res.oracle["reason"]
    m = _metrics(drive, res, opts)
    assert m["comparison"]["optimality_gap"] == {"ehmpp": None, "baseline": None, "logged": None}
    assert all("boom" in r for r in m["comparison"]["optimality"]["reasons"].values())
    assert m["drivers"]["baseline"]["energy"]["net_kwh"] > 0


def _ehmpp(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONHASHSEED="0")
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True,
                          timeout=900, env=env, cwd=ROOT)


def test_cli_replay_with_oracle_writes_everything(tmp_path: Path) -> None:
    r = _ehmpp("replay", str(URBAN), "--start", "195", "--end", "220", "--planners", "baseline",
               "--oracle", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "clairvoyant" in r.stdout and "Optimality gap" in r.stdout
    out = tmp_path / "urban_udds"
    m = json.loads((out / "metrics.json").read_text())
    assert "oracle" in m["drivers"]
    assert 0.0 <= m["comparison"]["optimality_gap"]["baseline"] < 100.0
    run = json.loads((out / "run.json").read_text())
    assert run["oracle"]["ok"] and run["options"]["oracle"] is True
    table = pl.read_parquet(out / "results.parquet")
    orc = table.filter(pl.col("driver") == "oracle")
    assert orc.height > 0 and not orc["red_violation"].any()
    ents = {ch.entity_path for ch in RrdReader(out / "replay.rrd").stream().to_chunks()}
    assert any(e.startswith("/oracle") for e in ents)
    assert "clairvoyant" in (out / "report.md").read_text()


@pytest.mark.parametrize("args, words", [
    (["--oracle", "--oracle-match", "fancy"], "--oracle-match"),
    (["--oracle", "--oracle-match", "ehmpp", "--planners", "baseline"], "not among"),
])
def test_cli_bad_oracle_options(tmp_path: Path, args: list[str], words: str) -> None:
    r = _ehmpp("replay", str(URBAN), "--end", "5", "--out", str(tmp_path), *args)
    assert r.returncode == 2
    assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1
