"""`ehmpp sweep` end to end (CLI subprocess, outputs read back with polars/json) and its bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from metrics.pareto import non_dominated

COLUMNS = ["planner", "cruise", "trip_time_s", "distance_m", "mean_speed_mps", "net_kwh",
           "net_kwh_normalised", "wh_per_km", "wh_per_km_normalised", "completed", "collisions",
           "red_violations"]


def ehmpp(*args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONHASHSEED="0")
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture(scope="module")
def flat_log(tmp_path_factory) -> Path:
    """90 s on a straight 90 km/h road: launch to 60 km/h in 15 s, then cruise (no traffic)."""
    d = tmp_path_factory.mktemp("flat")
    t = np.arange(0.0, 90.01, 1.0)
    v = np.minimum(t / 15.0, 1.0) * 60 / 3.6
    csv = d / "trace.csv"
    np.savetxt(csv, np.column_stack([t, v]), delimiter=",", header="time_s,speed_mps", comments="", fmt="%.4f")
    r = ehmpp("convert", str(csv), str(d / "flat.mcap"), "--speed-limit", "90", "--no-infer-stops")
    assert r.returncode == 0, r.stderr
    return d / "flat.mcap"


@pytest.fixture(scope="module")
def swept(flat_log, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    r = ehmpp("sweep", str(flat_log), "--cruise", "50,70,limit", "--jobs", "2", "--out", str(out), "--oracle")
    assert r.returncode == 0, r.stderr
    return out, r


def test_oracle_frontier(swept):
    """--oracle: one clairvoyant solve per completed run's trip time over the same distance; the
    oracle is a lower bound of every completed run (they satisfy its constraints on this flat,
    empty road), and each gap is computed from the two energies as the replay's gap is."""
    out, r = swept
    d = out / "flat" / "sweep"
    s = json.loads((d / "sweep.json").read_text())
    done = [x for x in s["runs"] if x["completed"]]
    times = sorted({round(x["trip_time_s"], 1) for x in done})
    assert [p["time_s"] for p in s["oracle_frontier"]] == pytest.approx(times)
    assert s["oracle"]["clairvoyant"] is True and s["oracle"]["distance_m"] == pytest.approx(s["trip_distance_m"])
    gaps = {(g["planner"], g["cruise"]): g for g in s["oracle_gaps"]}
    assert len(gaps) == len(s["runs"])
    for x in s["runs"]:
        g = gaps[(x["planner"], x["cruise"])]
        if not x["completed"]:
            assert g["gap_pct"] is None and "did not reach" in g["reason"]
            continue
        e, eo = x["wh_per_km_normalised"], g["oracle_wh_per_km_normalised"]
        assert eo <= e * 1.005, (x, g)
        assert g["gap_pct"] == pytest.approx(100 * (e - eo) / e)
    # slower trips need less: the frontier falls with trip time
    ys = [p["normalised_wh_per_km"] for p in s["oracle_frontier"]]
    assert all(b <= a + 0.5 for a, b in zip(ys, ys[1:]))
    assert "## The oracle's frontier" in (d / "sweep.md").read_text()
    assert "optimality gap" in r.stdout


def test_outputs(swept):
    out, r = swept
    d = out / "flat" / "sweep"
    rows = pl.read_parquet(d / "pareto.parquet")
    assert set(COLUMNS) <= set(rows.columns)
    # 3 settings x 2 planners, plus EHMPP's default (v_opt) which was not in the list
    assert rows.height == 7
    assert sorted(rows.filter(pl.col("planner") == "ehmpp")["cruise"].to_list()) == ["50", "70", "limit", "v_opt"]
    assert rows.filter(pl.col("default"))["cruise"].sort().to_list() == ["limit", "v_opt"]
    assert rows["collisions"].sum() == 0 and rows["red_violations"].sum() == 0
    s = json.loads((d / "sweep.json").read_text())
    assert (d / "pareto.png").stat().st_size > 10_000 and (d / "pareto.png").read_bytes()[:4] == b"\x89PNG"
    assert "## Speed-matched" in (d / "sweep.md").read_text()
    # 50 km/h cannot reach where the recorded driver (60 km/h) got to within the log
    assert not rows.filter(pl.col("cruise") == "50")["completed"].any()
    assert rows.filter(pl.col("cruise") != "50")["completed"].all()
    # trips end at the same station: every completed run covers the same distance
    done = rows.filter(pl.col("completed"))
    assert done["distance_m"].max() - done["distance_m"].min() < 2.5
    # normalised energy: the final kinetic energy's regen return is taken off
    assert (rows["net_kwh_normalised"] < rows["net_kwh"]).all()
    assert s["logged"]["trip_time_s"] == pytest.approx(90.0, abs=0.15)
    assert s["time_matched"]["reference"] == "baseline@limit"
    # the console leads with the time-matched sentence
    assert summary_lines(r.stdout)[1].startswith("At equal trip time")


def test_curves_are_non_dominated_and_time_match_is_bracketed(swept):
    out, _ = swept
    s = json.loads((out / "flat" / "sweep" / "sweep.json").read_text())
    runs = s["runs"]
    for p in ("ehmpp", "baseline"):
        pts = [r for r in runs if r["planner"] == p and r["completed"]]
        front = [pts[i] for i in non_dominated([r["trip_time_s"] for r in pts],
                                               [r["wh_per_km_normalised"] for r in pts])]
        assert [r["cruise"] for r in front] == s["non_dominated"][p]
        assert len(front) >= 2  # a real trade-off: faster costs more
        assert all(a["wh_per_km_normalised"] > b["wh_per_km_normalised"] for a, b in zip(front, front[1:]))
    # EHMPP accelerates more gently, so even at the limit it is a little slower than the baseline
    # default: that match would be an extrapolation, so it is null with the reason ...
    tm = s["time_matched"]
    if tm["saving_pct"] is None:
        assert "not extrapolated" in tm["reason"]
        tm = s["time_matched_ehmpp_default"]  # ... and the other way round is used
        curve_of = "baseline"
    else:
        curve_of = "ehmpp"
    assert tm["saving_pct"] is not None
    assert tm["saving_pct"] < 0  # the energy-aware planner does save at equal trip time
    if tm["time_offset_s"]:
        # equal trip time within the tolerance: the curve's end point, no interpolation
        from metrics.sweep_summary import time_tolerance

        assert abs(tm["time_offset_s"]) <= time_tolerance(tm["trip_time_s"])
        return
    # the settings whose trip times bracket the matched trip time, on the interpolated curve
    pts = sorted((r for r in runs if r["planner"] == curve_of and r["completed"]
                  and r["cruise"] in s["non_dominated"][curve_of]), key=lambda r: r["trip_time_s"])
    lo = max((r for r in pts if r["trip_time_s"] <= tm["trip_time_s"]), key=lambda r: r["trip_time_s"])
    hi = min((r for r in pts if r["trip_time_s"] >= tm["trip_time_s"]), key=lambda r: r["trip_time_s"])
    sm = {m["cruise"]: m["saving_pct"] for m in s["speed_matched"]}
    a, b = sm[lo["cruise"]], sm[hi["cruise"]]
    assert min(a, b) <= tm["saving_pct"] <= max(a, b)
    assert tm["saving_pct"] < 0  # the energy-aware planner does save at equal trip time


def test_replay_keeps_the_sweep_and_leads_with_it(swept, flat_log):
    out, _ = swept
    r = ehmpp("replay", str(flat_log), "--out", str(out), "--no-rrd")
    assert r.returncode == 0, r.stderr
    assert (out / "flat" / "sweep" / "sweep.json").is_file()  # the replay kept it
    assert summary_lines(r.stdout)[1].startswith("At equal trip time")
    report = (out / "flat" / "report.md").read_text()
    first = report.split("## Summary\n\n")[1].splitlines()[0]
    assert first.startswith("- At equal trip time")
    m = json.loads((out / "flat" / "metrics.json").read_text())
    for d in ("ehmpp", "baseline", "logged"):
        assert {"end_kinetic_kwh", "net_kwh_normalised", "wh_per_km_normalised"} <= set(m["drivers"][d]["energy"])
        assert "end_speed_mps" in m["drivers"][d]["progress"]


@pytest.mark.parametrize("args, needle", [
    (["--cruise", "fast"], "--cruise: unknown cruise setting 'fast'"),
    (["--cruise", ""], "--cruise: give at least one cruise setting"),
    (["--cruise", " , "], "--cruise: give at least one cruise setting"),
    (["--cruise", "50,200"], "above the vehicle's top speed"),
    (["--jobs", "0"], "--jobs: must be a whole number >= 1"),
    (["--cruise", "1.2 limit"], "never above the limit"),
    (["--planners", "oracle"], "unknown planner"),
    (["--backend", "dask"], "--backend: unknown backend 'dask'; choose one of local, ray"),
    (["--ray-address", "auto"], "--ray-address: only applies with --backend ray"),
])
def test_bad_input(flat_log, tmp_path, args, needle):
    out = tmp_path / "o"
    r = ehmpp("sweep", str(flat_log), "--out", str(out), *args, timeout=900)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr
    assert not out.exists()  # nothing written


def test_existing_sweep_needs_force(swept, flat_log):
    out, _ = swept
    r = ehmpp("sweep", str(flat_log), "--out", str(out), "--cruise", "50", timeout=900)
    assert r.returncode == 2 and "already exists; use --force" in r.stderr


def test_replay_cruise_option(flat_log, tmp_path):
    # both planners capped at 50 km/h on the 90 km/h road; the option is recorded in run.json
    r = ehmpp("replay", str(flat_log), "--out", str(tmp_path), "--no-rrd", "--cruise", "50")
    assert r.returncode == 0, r.stderr
    info = json.loads((tmp_path / "flat" / "run.json").read_text())
    assert info["options"]["cruise"] == "50"
    t = pl.read_parquet(tmp_path / "flat" / "results.parquet")
    # An explicit cruise speed is a hard cap of the speed QP: the executed speed stays within
    # 0.3 m/s of it (the tracking controller's overshoot), far below the road's 90 km/h limit.
    for d in ("ehmpp", "baseline"):
        assert t.filter(pl.col("driver") == d)["v"].max() <= 50 / 3.6 + 0.3
    bad = ehmpp("replay", str(flat_log), "--out", str(tmp_path / "x"), "--cruise", "warp", timeout=900)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "--cruise" in bad.stderr
    assert not (tmp_path / "x").exists()


def summary_lines(stdout: str) -> list[str]:
    """stdout from the result's first line (the log path) on: progress lines come before it."""
    lines = stdout.splitlines()
    return lines[next(i for i, ln in enumerate(lines) if ln.endswith(".mcap") and " " not in ln):]
