"""Data missing from a (recovered) log is stated, and events across a hole are not counted."""

from __future__ import annotations

import numpy as np

from conftest import T0_NS, good_route, write_raw_log
from replay.logs.coverage import coverage, data_warnings, ranges_and_gaps


def test_ranges_gaps_and_a_shortened_window_by_hand() -> None:
    t = np.concatenate([np.arange(580.0, 595.45, 0.1)])
    d = coverage(t, (580.0, 640.0), "truncated log recovered by a linear pass: 155 messages")
    assert d["salvaged_s"] == [[580.0, float(t[-1])]] and d["gaps_s"] == []
    assert d["window_shortened"].startswith(f"the requested window 580.0-640.0 s became 580.0-{t[-1]:.1f} s")
    assert "damaged or cut off" in d["window_shortened"]
    t2 = np.concatenate([np.arange(0.0, 10.05, 0.1), np.arange(148.0, 160.05, 0.1)])
    ranges, gaps = ranges_and_gaps(t2)
    assert [[round(a, 1), round(b, 1)] for a, b in ranges] == [[0.0, 10.0], [148.0, 160.0]]
    assert [[round(a, 1), round(b, 1)] for a, b in gaps] == [[10.0, 148.0]]
    lines = data_warnings(coverage(t2, (None, None), "log recovered by a linear pass"))
    assert len(lines) == 1 and "DATA MISSING" in lines[0] and "10.0-148.0 s (138.0 s)" in lines[0]
    assert data_warnings(coverage(np.arange(0.0, 5.0, 0.1), (None, 5.0), None)) == []


def _signal_log(path, hole: bool):
    """Ego at 10 m/s toward a stop line at s=400 whose signal is red all along; with ``hole``
    the ego samples between x=390 and x=410 are missing (a salvaged log)."""
    msgs = [("/route", T0_NS, good_route())]
    for i in range(60):
        t = T0_NS + i * 100_000_000
        x = 370.0 + i * 1.0
        msgs.append(("/signals", t, {"signals": [{"id": "s1", "s_m": 400.0, "state": "red"}]}))
        if hole and 390.0 < x < 420.0:
            continue
        msgs.append(("/ego/state", t, {"x": x, "y": 0.0, "yaw": 0.0, "v": 10.0, "a": 0.0}))
    return write_raw_log(path, msgs)


def test_a_jump_across_a_hole_is_not_a_red_violation(tmp_path) -> None:
    from planner.vehicle import load_vehicle
    from replay.logs.reader import read_drive
    from replay.sim.results import logged_trace, red_violations

    veh = load_vehicle(None)
    for hole, expected in ((False, 1), (True, 0)):
        drive = read_drive(_signal_log(tmp_path / f"h{hole}.mcap", hole))
        tr = logged_trace(drive)
        assert int(red_violations(drive, tr.t, tr.s, veh).sum()) == expected, hole


def test_replay_states_the_gap_in_metrics_report_and_console(tmp_path) -> None:
    import json
    import os
    import subprocess
    import sys

    from conftest import ROOT

    log = _signal_log(tmp_path / "holey.mcap", True)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "ehmpp_cli", "replay", str(log), "--out", str(out), "--no-rrd",
                           "--end", "600"], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "holey" / "metrics.json").read_text())
    assert len(m["data"]["gaps_s"]) == 1 and m["data"]["window_shortened"].startswith("the requested window")
    assert m["drivers"]["logged"]["safety"]["red_violations"] == 0
    md = (out / "holey" / "report.md").read_text()
    for text in (md, proc.stdout):
        assert "DATA MISSING" in text and "no data in 2.0-5.0 s" in text and "WINDOW SHORTENED" in text


# ---------------------------------------------------------------------------------------------
# Nothing that straddles a hole is counted (metrics.gaps), for every driver


def _holey_table():
    """A results table by hand: ``logged`` at 10 m/s on 0-10 s and 148-160 s (a 138 s hole), a
    contact whose first tick is the first sample after the hole, a jump in acceleration across
    it; ``ehmpp`` ticks on through the hole at 10 m/s and crosses a (stale) red inside it."""
    import polars as pl

    from replay.sim.results import SCHEMA

    def rows(driver, t, a, coll_at=None, red_at=None):
        n = t.size
        col = np.zeros(n, bool)
        red = np.zeros(n, bool)
        if coll_at is not None:
            col[(t >= coll_at) & (t < coll_at + 0.35)] = True
        if red_at is not None:
            red[np.argmin(abs(t - red_at))] = True
        jerk = np.zeros(n)
        jerk[1:] = np.diff(a) / np.diff(t)
        s = 10.0 * (t - t[0])
        z = np.zeros(n)
        return pl.DataFrame({
            "driver": [driver] * n, "tick": np.arange(n), "t": t, "s": s, "l": z, "x": s, "y": z, "yaw": z,
            "v": np.full(n, 10.0), "a": a, "jerk": jerk, "grade": z, "phase": ["cruise"] * n,
            "traction_w": z, "regen_w": z, "friction_w": z, "aux_w": z, "battery_w": z,
            "gap_m": np.where(col, -1.0, 30.0), "ttc_s": np.full(n, np.nan), "clearance_m": np.where(col, 0.0, 30.0),
            "collision": col,
            "collision_at_fault": col, "red_violation": red, "fallback_rung": np.zeros(n, np.int64),
            "cycle_ms": np.ones(n), "path_dp_ms": z, "path_qp_ms": z, "speed_dp_ms": z, "speed_qp_ms": z,
        }, schema=SCHEMA).with_columns(pl.col("ttc_s").fill_nan(None))

    t_log = np.round(np.concatenate([np.arange(0.0, 10.05, 0.1), np.arange(148.0, 160.05, 0.1)]), 6)
    a_log = np.where(t_log < 100, 0.0, 0.0)
    t_ego = np.round(np.arange(0.0, 160.05, 0.1), 6)
    ehmpp = rows("ehmpp", t_ego, np.zeros(t_ego.size), coll_at=60.0, red_at=80.0)
    logged = rows("logged", t_log, a_log, coll_at=148.0)
    return pl.concat([ehmpp, logged]), t_log


def test_metrics_count_nothing_across_a_hole() -> None:
    from metrics.summary import compute_metrics
    from planner.energy import trace_energy
    from planner.vehicle import load_vehicle

    veh = load_vehicle(None)
    table, t_log = _holey_table()
    info = {"drivers": {}, "data": coverage(t_log, (None, None), "log recovered by a linear pass")}
    assert info["data"]["gaps_s"] == [[10.0, 148.0]]
    m = compute_metrics(table, info, veh)
    lg, eh = m["drivers"]["logged"], m["drivers"]["ehmpp"]
    # distance and time: the two stretches only (10 s + 12 s at 10 m/s), not 160 s / 1600 m
    for d in (lg, eh):
        assert abs(d["progress"]["distance_m"] - 220.0) < 1e-6
        assert abs(d["progress"]["duration_s"] - 22.0) < 1e-6
        assert abs(d["energy"]["duration_s"] - 22.0) < 1e-6
        assert abs(d["energy"]["distance_m"] - 220.0) < 1e-6
    # energy: the sum of the two pieces, by hand
    pieces = [trace_energy(tt, np.full(tt.size, 10.0), None, np.zeros(tt.size), veh)
              for tt in (t_log[t_log <= 10.0], t_log[t_log >= 148.0])]
    want = sum(p.net_kwh for p in pieces)
    assert abs(lg["energy"]["net_kwh"] - want) < 1e-12 and abs(eh["energy"]["net_kwh"] - want) < 1e-9
    assert abs(m["drivers"]["logged"]["energy"]["scoring"]["paper"]["net_kwh"] - want) < 1e-12
    # contact that began unseen in the hole, a red crossed (and a contact) against a stale world
    assert lg["safety"]["collisions"] == 0 and lg["safety"]["collision_events"] == 0
    assert eh["safety"]["red_violations"] == 0 and eh["safety"]["collisions"] == 0
    assert eh["safety"]["min_gap_m"] == 30.0  # the overlap inside the hole is not a gap either
    ex = m["data"]["excluded"]
    assert ex["logged"]["collision_events"] == 1 and ex["ehmpp"]["red_violations"] == 1
    assert ex["ehmpp"]["collision_events"] == 1 and ex["ehmpp"]["rows"] == 1379
    assert abs(ex["logged"]["time_s"] - 138.0) < 1e-6 and abs(ex["ehmpp"]["time_s"] - 138.0) < 1e-6
    assert abs(ex["logged"]["route_progress_m"] - 1380.0) < 1e-6 and ex["logged"]["net_kwh"] is None
    assert abs(ex["ehmpp"]["distance_m"] - 1380.0) < 1e-6 and ex["ehmpp"]["net_kwh"] > 0
    assert m["comparison"]["same_distance"]["time_s"]["logged"] < 22.0 + 1e-6
    # planner health still counts every planning tick
    assert eh["health"]["cycles"] == table.filter(table["driver"] == "ehmpp").height


def test_jerk_and_accel_at_the_edges_of_a_hole() -> None:
    from metrics.summary import compute_metrics
    from planner.vehicle import load_vehicle

    table, t_log = _holey_table()
    # logged speeds up by 1 m/s over each stretch: a = 0.1 m/s^2 inside both, and the log has
    # no acceleration of its own on one side of the hole; a jump of 0.5 m/s^2 across it
    import polars as pl

    a = np.where(t_log <= 10.0, 0.1, 0.6)
    lg = table.filter(pl.col("driver") == "logged").with_columns(pl.Series("a", a),
                                                                  pl.Series("jerk", np.r_[0.0, np.diff(a) / np.diff(t_log)]))
    table = pl.concat([table.filter(pl.col("driver") != "logged"), lg])
    m = compute_metrics(table, {"drivers": {}, "data": coverage(t_log, (None, None), None)}, load_vehicle(None))
    assert m["drivers"]["logged"]["comfort"]["max_abs_jerk"] == 0.0  # not 0.5 / 138


def test_logged_acceleration_is_not_differentiated_across_a_hole(tmp_path) -> None:
    from replay.logs.reader import read_drive
    from replay.sim.results import logged_trace

    msgs = [("/route", T0_NS, good_route(3000.0))]
    for i in range(200):
        t = i * 0.1 if i < 100 else 130.0 + (i - 100) * 0.1
        v = 10.0 if i < 100 else 20.0  # cruising at 10 m/s, then at 20 m/s after the hole
        x = v * t if i < 100 else 100.0 + 20.0 * (t - 130.0)
        msgs.append(("/ego/state", T0_NS + int(round(t * 1e9)), {"x": x, "y": 0.0, "yaw": 0.0, "v": v}))
    drive = read_drive(write_raw_log(tmp_path / "g.mcap", msgs))
    tr = logged_trace(drive)
    assert np.all(np.abs(tr.a) < 1e-9), tr.a[95:105]  # central differences across: 10 / 120.1 m/s^2


def test_replay_of_a_holey_log_excludes_the_hole_and_says_so(tmp_path) -> None:
    import json
    import os
    import subprocess
    import sys

    from conftest import ROOT

    log = _signal_log(tmp_path / "holey.mcap", True)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "ehmpp_cli", "replay", str(log), "--out", str(out), "--no-rrd"], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "holey" / "metrics.json").read_text())
    ex = m["data"]["excluded"]
    assert set(ex) >= {"ehmpp", "baseline", "logged"} and m["data"]["excluded_rule"]
    assert abs(ex["logged"]["time_s"] - 3.0) < 1e-6 and abs(ex["logged"]["route_progress_m"] - 30.0) < 0.5
    # the logged ego drove 5.9 s at 10 m/s; 3 s of them are the hole
    lg = m["drivers"]["logged"]["progress"]
    assert abs(lg["duration_s"] - 2.9) < 1e-6 and abs(lg["distance_m"] - 29.0) < 1e-6
    md = (out / "holey" / "report.md").read_text()
    for text in (md, proc.stdout):
        assert "EXCLUDED ACROSS GAPS" in text and "logged 3.0 s" in text
