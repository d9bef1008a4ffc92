"""Gap closed at equal trip time from a cruise sweep (metrics.sweep_gap) and its fleet row
(metrics.fleet), against values worked out by hand; per-planner cruise settings (jobs.sweep)."""

from __future__ import annotations

import pytest

from jobs.sweep import SweepOptions, parse_cruise_option, sweep_tasks
from metrics.fleet import log_row
from metrics.sweep_gap import gap_closed_markdown, gap_closed_sentence, time_matched_gap_closed
from planner.errors import UserError

DEFAULTS = {"ehmpp": "v_opt", "ehmpp_spat": "v_opt", "baseline": "limit"}
Q = 0.1


def run(planner: str, cruise: str, t: float, e: float, completed: bool = True) -> dict:
    return {"planner": planner, "cruise": cruise, "trip_time_s": t, "wh_per_km_normalised": e,
            "completed": completed}


def point(t: float, e: float | None, reason: str | None = None) -> dict:
    return {"time_s": t, "normalised_wh_per_km": e} if e is not None else {"time_s": t, "reason": reason}


BASE = [run("baseline", "limit", 200.0, 120.0), run("baseline", "60", 260.0, 90.0)]


def test_interpolated_at_the_baseline_default_trip_time():
    # ehmpp_spat's curve: 110 Wh/km at 190 s, 95 at 230 s -> at 200 s 110 - 15/4 = 106.25;
    # the oracle at 200 s 80: closed 100 (120 - 106.25) / (120 - 80) = 34.375 %
    rows = [*BASE, run("ehmpp_spat", "limit", 190.0, 110.0), run("ehmpp_spat", "v_opt", 230.0, 95.0)]
    g = time_matched_gap_closed(rows, [point(190.0, 78.0), point(200.0, 80.0), point(230.0, 70.0)],
                                DEFAULTS, quantum_s=Q)
    e = g["planners"]["ehmpp_spat"]
    assert g["reference"] == "baseline@limit" and g["trip_time_s"] == 200.0
    assert e["wh_per_km"] == pytest.approx(106.25) and e["oracle_wh_per_km"] == 80.0
    assert e["baseline_wh_per_km"] == 120.0 and e["at"] == "baseline@limit"
    assert e["pct"] == pytest.approx(34.375)
    assert e["matched_runs"] == ["limit", "v_opt"] and e["baseline_runs"] == ["limit"]
    assert e["time_offset_s"] == 0.0 and e["reason"] is None
    # the other reading, at ehmpp_spat@v_opt's 230 s: baseline 120 - 30/60 * 30 = 105, oracle 70:
    # 100 (105 - 95) / (105 - 70)
    assert e["pct_at_reference"] == pytest.approx(34.375) and e["pct_at_default"] == pytest.approx(100 * 10 / 35)
    assert "34.4% at baseline@limit's trip time" in gap_closed_sentence({"gap_closed_time_matched": g})
    md = "\n".join(gap_closed_markdown({"gap_closed_time_matched": g}))
    assert "## Gap closed at equal trip time" in md and "34.4" in md


def test_curve_end_within_the_tolerance_counts_as_equal_trip_time():
    # fastest ehmpp_spat run 0.8 s slower than the baseline (tolerance 1 s): its energy, offset +0.8
    rows = [*BASE, run("ehmpp_spat", "limit", 200.8, 100.0), run("ehmpp_spat", "v_opt", 230.0, 95.0)]
    g = time_matched_gap_closed(rows, [point(200.0, 80.0), point(200.8, 79.9), point(230.0, 70.0)],
                                DEFAULTS, quantum_s=Q)
    e = g["planners"]["ehmpp_spat"]
    assert e["pct"] == pytest.approx(50.0) and e["time_offset_s"] == pytest.approx(0.8)
    assert e["at"] == "baseline@limit"


def test_outside_the_curve_it_is_read_at_the_planner_default_trip_time():
    # ehmpp's fastest run (210 s) is slower than the baseline (200 s): not extrapolated. At
    # ehmpp@v_opt's 240 s the baseline's curve gives 120 - 40/60 * 30 = 100 Wh/km, ehmpp 96, the
    # oracle 75: 100 (100 - 96) / (100 - 75) = 16 %
    rows = [*BASE, run("ehmpp", "limit", 210.0, 112.0), run("ehmpp", "v_opt", 240.0, 96.0)]
    frontier = [point(200.0, 80.0), point(210.0, 78.0), point(240.0, 75.0), point(260.0, 72.0)]
    e = time_matched_gap_closed(rows, frontier, DEFAULTS, quantum_s=Q)["planners"]["ehmpp"]
    assert e["at"] == "ehmpp@v_opt" and e["trip_time_s"] == 240.0
    assert e["baseline_wh_per_km"] == pytest.approx(100.0) and e["baseline_runs"] == ["limit", "60"]
    assert e["pct"] == pytest.approx(16.0)
    assert e["pct_at_reference"] is None and e["pct_at_default"] == pytest.approx(16.0)
    assert "outside the curve's range" in e["reason_at_reference"] and "not extrapolated" in e["reason_at_reference"]


def test_the_oracle_of_the_run_matched_to_is_used():
    # two solves at 200 s, bounded by the cars different runs had ahead: the baseline@limit one counts
    rows = [*BASE, run("ehmpp_spat", "limit", 200.0, 100.0), run("ehmpp_spat", "v_opt", 230.0, 95.0)]
    frontier = [{**point(200.0, 90.0), "runs": [["ehmpp_spat", "limit"]]},
                {**point(200.0, 80.0), "runs": [["baseline", "limit"]]}]
    e = time_matched_gap_closed(rows, frontier, DEFAULTS, quantum_s=Q)["planners"]["ehmpp_spat"]
    assert e["oracle_wh_per_km"] == 80.0 and e["pct"] == pytest.approx(50.0)
    only_spat = frontier[:1]
    e = time_matched_gap_closed(rows, only_spat, DEFAULTS, quantum_s=Q)["planners"]["ehmpp_spat"]
    assert e["pct"] is None and "the oracle was not solved at 200.0 s for baseline@limit" in e["reason"]


def test_null_with_the_reason_where_no_curve_spans_the_time():
    # no baseline run slower than ehmpp, and ehmpp slower than the baseline: nothing to read
    rows = [run("baseline", "limit", 200.0, 120.0), run("ehmpp", "limit", 210.0, 112.0),
            run("ehmpp", "v_opt", 240.0, 96.0)]
    e = time_matched_gap_closed(rows, [point(200.0, 80.0), point(210.0, 78.0), point(240.0, 75.0)],
                                DEFAULTS, quantum_s=Q)["planners"]["ehmpp"]
    assert e["pct"] is None
    assert "ehmpp: trip time 200.0 s is outside the curve's range 210.0-240.0 s" in e["reason"]
    assert "baseline: trip time 240.0 s is outside the curve's range 200.0-200.0 s" in e["reason"]
    assert "n/a (" in gap_closed_sentence({"gap_closed_time_matched": {"planners": {"ehmpp": e}}})


def test_null_without_the_oracle_or_the_baseline_default():
    rows = [*BASE, run("ehmpp_spat", "limit", 190.0, 110.0), run("ehmpp_spat", "v_opt", 230.0, 95.0)]
    g = time_matched_gap_closed(rows, [point(200.0, None, "no profile covers it")], DEFAULTS, quantum_s=Q)
    assert g["planners"]["ehmpp_spat"]["pct"] is None
    assert "the oracle at 200.0 s: no profile covers it" in g["planners"]["ehmpp_spat"]["reason"]
    late = [run("baseline", "limit", 400.0, 120.0, completed=False), *rows[1:]]
    g = time_matched_gap_closed(late, [point(200.0, 80.0)], DEFAULTS, quantum_s=Q)
    assert g["planners"]["ehmpp_spat"] == {"pct": None, "reason": "baseline@limit did not reach the destination"}


def test_no_gap_to_close_when_the_baseline_is_at_the_oracle():
    rows = [*BASE, run("ehmpp_spat", "limit", 190.0, 110.0), run("ehmpp_spat", "v_opt", 230.0, 95.0)]
    e = time_matched_gap_closed(rows, [point(200.0, 121.0)], DEFAULTS, quantum_s=Q)["planners"]["ehmpp_spat"]
    assert e["pct"] is None and "no gap to close" in e["reason"]


def _metrics(closed: dict, reasons: dict) -> dict:
    def drv(s: float) -> dict:
        return {"energy": {"net_kwh": 1.0, "wh_per_km": 100.0},
                "progress": {"distance_m": 1e4, "duration_s": s, "completed": True},
                "safety": {"collisions": 0, "contacts_by_recorded_traffic": 0, "red_violations": 0}}
    return {"log": "x.mcap", "drivers": {d: drv(300.0) for d in ("ehmpp", "ehmpp_spat", "baseline", "oracle")},
            "comparison": {"optimality_gap": {}, "gap_closed": closed,
                           "optimality": {"gap_closed": {"reasons": reasons}}}}


def test_fleet_row_takes_the_sweep_where_the_replay_is_not_time_matched():
    why = "ehmpp_spat: not comparable: covered 4453 m, the oracle 5063 m (matched to baseline)"
    m = _metrics({"ehmpp": 74.0, "ehmpp_spat": None}, {"ehmpp_spat": why})
    sweep = {"gap_closed_time_matched": {"planners": {
        "ehmpp_spat": {"pct": 88.0, "at": "baseline@limit", "time_offset_s": 0.6, "baseline_time_offset_s": 0.0},
        "ehmpp": {"pct": 70.0, "at": "ehmpp@v_opt", "time_offset_s": 0.0, "baseline_time_offset_s": -0.5}}}}
    r = log_row("a", m, sweep)
    assert r["ehmpp_spat_gap_closed_pct"] == 88.0 and r["ehmpp_spat_gap_closed_source"] == "sweep"
    assert r["ehmpp_spat_gap_closed_at"] == "baseline@limit"
    assert r["ehmpp_spat_gap_closed_trip_delta_s"] == pytest.approx(0.6)
    assert r["ehmpp_spat_gap_closed_reason"] is None
    # the replay's own value wins where it has one; the sweep's stays in its own column
    assert r["ehmpp_gap_closed_pct"] == 74.0 and r["ehmpp_gap_closed_source"] == "replay"
    assert r["ehmpp_gap_closed_at"] is None and r["ehmpp_gap_closed_trip_delta_s"] == 0.0
    assert r["ehmpp_gap_closed_sweep_pct"] == 70.0 and r["ehmpp_gap_closed_sweep_trip_delta_s"] == pytest.approx(0.5)
    # no sweep: missing with the replay's reason, never zero
    r = log_row("b", m)
    assert r["ehmpp_spat_gap_closed_pct"] is None and r["ehmpp_spat_gap_closed_source"] is None
    assert r["ehmpp_spat_gap_closed_reason"] == why
    # a sweep without a value: both reasons
    sweep["gap_closed_time_matched"]["planners"]["ehmpp_spat"] = {"pct": None, "reason": "no curve"}
    r = log_row("c", m, sweep)
    assert r["ehmpp_spat_gap_closed_pct"] is None
    assert r["ehmpp_spat_gap_closed_reason"] == f"replay: {why}; sweep: no curve"


def test_fleet_markdown_names_the_source():
    from metrics.fleet import fleet_summary
    from metrics.fleet_report import fleet_markdown

    m = _metrics({"ehmpp": 74.0, "ehmpp_spat": None}, {"ehmpp_spat": "not comparable"})
    m["drivers"]["ehmpp_spat"]["energy"]["wh_per_km_normalised"] = 90.0
    m["drivers"]["ehmpp_spat"]["energy"]["net_kwh_normalised"] = 0.9
    sweep = {"gap_closed_time_matched": {"planners": {"ehmpp_spat": {"pct": 88.0, "at": "ehmpp_spat@v_opt"}}}}
    md = fleet_markdown(fleet_summary([log_row("a", m, sweep)], []))
    assert "88.0 (sweep, at ehmpp_spat@v_opt's trip time)" in md


def test_per_planner_cruise_settings():
    assert parse_cruise_option("limit,baseline:60") == (("limit",), {"baseline": ("60",)})
    opts = SweepOptions(settings=("limit",), planners=("ehmpp", "ehmpp_spat", "baseline"),
                        planner_settings={"baseline": ("60",)})
    runs = [(t["planner"], t["cruise"], t["default"]) for t in sweep_tasks("x.mcap", opts)]
    assert runs == [("ehmpp", "limit", False), ("ehmpp", "v_opt", True), ("ehmpp_spat", "limit", False),
                    ("ehmpp_spat", "v_opt", True), ("baseline", "limit", True), ("baseline", "60", False)]
    for bad, needle in [("limit,baseline:limit", "listed twice"), (":60", "no planner before ':'"),
                        ("baseline:warp", "unknown cruise setting")]:
        with pytest.raises(UserError, match=needle):
            parse_cruise_option(bad)
    with pytest.raises(UserError, match="not in --planners"):
        SweepOptions(settings=("limit",), planner_settings={"ehmpp_spat": ("60",)}).validate()


def test_sweep_with_spat_and_the_oracle_refreshes_the_fleet_summary(tmp_path):
    """CLI end to end: a replayed fleet of two logs, then `ehmpp sweep --oracle` of both into the
    same --out with ehmpp_spat and a baseline-only setting: sweep.json carries the time-matched
    gap closed, the console says it, and the fleet summary is rewritten with the sweeps' values
    (read back with json and polars)."""
    import json
    import shutil
    import subprocess
    import sys

    import numpy as np
    import polars as pl

    def ehmpp(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True,
                              timeout=1800)

    t = np.arange(0.0, 60.01, 1.0)
    v = np.minimum(t / 15.0, 1.0) * 60 / 3.6
    csv = tmp_path / "trace.csv"
    np.savetxt(csv, np.column_stack([t, v]), delimiter=",", header="time_s,speed_mps", comments="", fmt="%.4f")
    logs = tmp_path / "logs"
    logs.mkdir()
    r = ehmpp("convert", str(csv), str(logs / "a.mcap"), "--speed-limit", "90", "--no-infer-stops")
    assert r.returncode == 0, r.stderr
    shutil.copy(logs / "a.mcap", logs / "b.mcap")
    out = tmp_path / "out"
    planners = ["--planners", "ehmpp,ehmpp_spat,baseline"]
    r = ehmpp("replay", str(logs), *planners, "--oracle", "--no-rrd", "--jobs", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    r = ehmpp("sweep", str(logs / "a.mcap"), str(logs / "b.mcap"), *planners, "--cruise", "limit,baseline:60",
              "--oracle", "--jobs", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert f"fleet summary: {out / 'summary.md'}" in r.stdout
    assert "gap closed at equal trip time" in r.stdout
    sw = json.loads((out / "a" / "sweep" / "sweep.json").read_text())
    assert sw["planner_settings"] == {"baseline": ["60"]}
    assert sorted((x["planner"], x["cruise"]) for x in sw["runs"]) == [
        ("baseline", "60"), ("baseline", "limit"), ("ehmpp", "limit"), ("ehmpp", "v_opt"),
        ("ehmpp_spat", "limit"), ("ehmpp_spat", "v_opt")]
    g = sw["gap_closed_time_matched"]
    assert g["reference"] == "baseline@limit" and set(g["planners"]) == {"ehmpp", "ehmpp_spat"}
    t_b = next(x["trip_time_s"] for x in sw["runs"] if x["planner"] == "baseline" and x["cruise"] == "limit")
    assert any(abs(p["time_s"] - t_b) < 0.051 for p in sw["oracle_frontier"])  # solved at the baseline's time
    for d, e in g["planners"].items():
        assert (e["pct"] is None) != (e["reason"] is None)
    assert "## Gap closed at equal trip time" in (out / "a" / "sweep" / "sweep.md").read_text()
    s = json.loads((out / "summary.json").read_text())
    rows = {x["log"]: x for x in s["logs"]}
    for d in ("ehmpp", "ehmpp_spat"):
        assert rows["a"][f"{d}_gap_closed_sweep_pct"] == g["planners"][d]["pct"]
        src = rows["a"][f"{d}_gap_closed_source"]
        assert src in ("replay", "sweep", None)
        if src == "sweep":
            assert rows["a"][f"{d}_gap_closed_pct"] == g["planners"][d]["pct"]
    tab = pl.read_parquet(out / "summary.parquet")
    assert "ehmpp_spat_gap_closed_source" in tab.columns and tab.height == 2
