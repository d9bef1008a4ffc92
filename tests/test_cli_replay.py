"""`ehmpp replay` / `ehmpp report` end to end, as a subprocess, on short windows of the sample
logs with the real planners. Numbers in metrics.json are checked against a recomputation done
differently (numpy on the raw parquet columns, the energy model applied to the log directly)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from metrics.summary import strip_timing
from planner.energy import power_split, regen_efficiency_at, trace_energy
from planner.vehicle import load_vehicle
from replay.logs.reader import read_drive

ROOT = Path(__file__).resolve().parent.parent
LOGS = ROOT / "sample_logs"
URBAN = LOGS / "urban_udds.mcap"
HILLY = LOGS / "hilly_wltc.mcap"
START_S, END_S = "195", "220"  # both drive; hilly climbs its first ramp (grade 0 -> 5 %)
VEH = load_vehicle("bolt_2020")


def ehmpp(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONHASHSEED="0")
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True,
                          text=True, timeout=900, cwd=cwd, env=env)  # hang guard only


@pytest.fixture(scope="module")
def two_logs(tmp_path_factory):
    """One CLI run over two logs (urban + hilly), window START_S-END_S."""
    out = tmp_path_factory.mktemp("out")
    r = ehmpp("replay", str(URBAN), str(HILLY), "--start", START_S, "--end", END_S, "--out", str(out),
              "--no-rrd")
    assert r.returncode == 0, r.stderr
    return out, r


def test_outputs_exist_and_parse(two_logs):
    out, r = two_logs
    for name in ("urban_udds", "hilly_wltc"):
        d = out / name
        for f in ("results.parquet", "run.json", "metrics.json", "report.md",
                  "fig_accel_histogram.png", "fig_power_energy.png", "fig_speed.png"):
            assert (d / f).is_file(), f
        m = json.loads((d / "metrics.json").read_text())
        assert set(m["drivers"]) == {"ehmpp", "baseline", "logged"}
        t = pl.read_parquet(d / "results.parquet")
        assert set(t["driver"].unique()) == {"ehmpp", "baseline", "logged"}
        assert "## Comparison" in (d / "report.md").read_text()
        assert not list(out.glob(".*.tmp"))  # no temp folders left behind
        run = json.loads((d / "run.json").read_text())  # which QP backend made each planner's numbers
        assert run["drivers"]["ehmpp"]["qp_solver"] == run["drivers"]["baseline"]["qp_solver"] == "pj_ipm"
        assert "qp_solver" not in run["drivers"]["logged"]
    s = json.loads((out / "summary.json").read_text())
    assert len(s["logs"]) == 2 and (out / "summary.md").is_file()
    assert "fleet Wh/km" in r.stdout and "EHMPP vs baseline" in r.stdout and "trip time (s)" in r.stdout
    for name in ("urban_udds", "hilly_wltc"):
        # the report's summary leads with energy and trip time in one sentence
        first = (out / name / "report.md").read_text().split("## Summary\n\n")[1].splitlines()[0]
        assert first.startswith("- EHMPP vs baseline:") and "energy per km at" in first and "trip time" in first


def test_metrics_agree_with_numpy_recomputation(two_logs):
    out, _ = two_logs
    for name in ("urban_udds", "hilly_wltc"):
        d = out / name
        m = json.loads((d / "metrics.json").read_text())
        t = pl.read_parquet(d / "results.parquet")
        for drv in ("ehmpp", "baseline", "logged"):
            p = t.filter(pl.col("driver") == drv).sort("tick")
            tt, v, a, g = (p[c].to_numpy() for c in ("t", "v", "a", "grade"))
            M = m["drivers"][drv]
            dt = np.diff(tt)
            vm = 0.5 * (v[1:] + v[:-1])
            # proxy: integral |a| v dt, step = applied a of its first row, mean speed
            assert M["energy"]["proxy"] == pytest.approx(np.sum(np.abs(a[:-1]) * vm * dt), rel=1e-9)
            # physical energy: power split of step means, summed by hand
            sp = power_split(vm, np.diff(v) / dt, 0.5 * (g[1:] + g[:-1]), VEH)
            net = np.sum(sp.battery_w * dt) / 3.6e6
            assert M["energy"]["net_kwh"] == pytest.approx(net, rel=1e-9)
            assert M["energy"]["regen_kwh"] == pytest.approx(np.sum(sp.regen_w * dt) / 3.6e6, rel=1e-9, abs=1e-12)
            dist = np.sum(vm * dt)
            assert M["progress"]["distance_m"] == pytest.approx(dist, rel=1e-9)
            assert dist > 50.0  # everybody drives in this window
            assert M["energy"]["wh_per_km"] == pytest.approx(net * 1e6 / dist, rel=1e-9)
            assert M["progress"]["duration_s"] == pytest.approx(tt[-1] - tt[0])
            # end-state normalisation by hand: minus eta_regen * 0.5 m_i v_end^2, with m_i the
            # inertial mass (wheels included) and eta_regen the map's wheel-to-battery efficiency
            # at the regen power of best efficiency p_m_w (planner.end_state)
            ke = 0.5 * VEH.inertial_mass_kg * v[-1] ** 2 / 3.6e6
            eta = regen_efficiency_at(VEH.p_m_w, VEH)
            assert 0.8 < eta < 1.0
            assert M["progress"]["end_speed_mps"] == v[-1]
            assert M["energy"]["end_kinetic_kwh"] == pytest.approx(ke, rel=1e-12)
            assert M["energy"]["net_kwh_normalised"] == pytest.approx(net - eta * ke, rel=1e-9)
            assert M["energy"]["wh_per_km_normalised"] == pytest.approx(
                (net - eta * ke) * 1e6 / dist, rel=1e-9)
            # regen band: deceleration time = steps with a < -0.05
            dec = a[:-1] < -0.05
            mag = -a[:-1]
            if dec.any():
                below = np.sum(dt[dec & (mag < 0.5)]) / np.sum(dt[dec])
                assert M["regen_band"]["below"] == pytest.approx(below, rel=1e-9)
            # histogram counts by numpy (rows in range)
            edges = np.asarray(M["accel_histogram"]["edges"])
            counts, _ = np.histogram(a[(a >= edges[0]) & (a <= edges[-1])], bins=edges)
            assert M["accel_histogram"]["counts"] == counts.tolist()
            gap = p["gap_m"].drop_nulls().to_numpy()
            assert M["safety"]["min_gap_m"] == (pytest.approx(gap.min()) if gap.size else None)
            assert M["comfort"]["max_abs_jerk"] == pytest.approx(np.max(np.abs(p["jerk"].to_numpy()[1:])))


def test_logged_energy_is_the_energy_model_on_the_log(two_logs):
    out, _ = two_logs
    for log, name in ((URBAN, "urban_udds"), (HILLY, "hilly_wltc")):
        m = json.loads((out / name / "metrics.json").read_text())
        drive = read_drive(log)
        ego = drive.ego
        x, y = ego["x"].to_numpy(), ego["y"].to_numpy()
        # station along the route: the log's own path length from its first sample (the sample
        # routes start at the ego), not the replay's projection
        s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
        t = ego["t"].to_numpy()
        w = (t >= float(START_S)) & (t < float(END_S))
        assert s[w][-1] - s[w][0] > 50.0
        e = trace_energy(t[w], ego["v"].to_numpy()[w], None, drive.route.grade_at(s[w]), VEH)
        assert np.ptp(drive.route.grade_at(s[w])) > 0.04 or name == "urban_udds"
        L = m["drivers"]["logged"]["energy"]
        assert L["net_kwh"] == pytest.approx(e.net_kwh, rel=1e-3)
        assert L["traction_kwh"] == pytest.approx(e.traction_kwh, rel=1e-3)
        assert m["drivers"]["logged"]["progress"]["distance_m"] == pytest.approx(e.distance_m, rel=1e-9)


def test_planners_safe_on_sample_windows(two_logs):
    out, _ = two_logs
    for name in ("urban_udds", "hilly_wltc"):
        m = json.loads((out / name / "metrics.json").read_text())
        for drv in ("ehmpp", "baseline"):
            s = m["drivers"][drv]["safety"]
            assert s["collisions"] == 0, (name, drv, s)
            assert s["red_violations"] == 0, (name, drv, s)


def test_rerun_identical_json_only_up_to_date_and_refuses_overwrite(two_logs, tmp_path):
    out, _ = two_logs
    r = ehmpp("replay", str(URBAN), "--start", START_S, "--end", END_S, "--out", str(tmp_path), "--no-rrd", "--json")
    assert r.returncode == 0, r.stderr
    m2 = json.loads(r.stdout)  # stdout is exactly one JSON document
    m1 = json.loads((out / "urban_udds" / "metrics.json").read_text())
    assert strip_timing(m1) == strip_timing(m2)
    t1 = pl.read_parquet(out / "urban_udds" / "results.parquet")
    t2 = pl.read_parquet(tmp_path / "urban_udds" / "results.parquet")
    timing = ["cycle_ms", "path_dp_ms", "path_qp_ms", "speed_dp_ms", "speed_qp_ms"]
    assert t1.drop(timing).equals(t2.drop(timing))
    # the same log and options again: up to date, skipped, nothing touched
    before = (tmp_path / "urban_udds" / "metrics.json").stat().st_mtime_ns
    r = ehmpp("replay", str(URBAN), "--start", START_S, "--end", END_S, "--out", str(tmp_path), "--no-rrd")
    assert r.returncode == 0 and "up to date" in r.stdout  # status: stdout off a terminal
    assert (tmp_path / "urban_udds" / "metrics.json").stat().st_mtime_ns == before
    # other options into the same folder: refused, one line, exit 2, nothing touched
    r = ehmpp("replay", str(URBAN), "--start", START_S, "--end", "221", "--out", str(tmp_path), "--no-rrd")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--force" in r.stderr
    assert (tmp_path / "urban_udds" / "metrics.json").stat().st_mtime_ns == before


@pytest.mark.parametrize("args, words", [
    (["--planners", "ehmpp,fancy"], "unknown planner"),
    (["--start", "50", "--end", "20"], "before end"),
    (["--vehicle", "flying_car"], "unknown vehicle preset"),
    (["--config", "no_such_config.toml"], "config file not found"),
    (["--mode", "sideways"], "unknown mode"),
])
def test_bad_options_are_one_line_user_errors(tmp_path, args, words):
    r = ehmpp("replay", str(URBAN), "--out", str(tmp_path), *args, cwd=tmp_path)
    assert r.returncode == 2
    assert words in r.stderr and r.stderr.strip().count("\n") == 0
    assert "Traceback" not in r.stderr and not list(tmp_path.iterdir())


def test_report_rebuilds_from_saved_results(two_logs):
    out, _ = two_logs
    d = out / "urban_udds"
    md0 = (d / "report.md").read_text()
    for fmt in ("md", "html"):
        r = ehmpp("report", str(d), "--format", fmt)
        assert r.returncode == 0, r.stderr
        assert Path(r.stdout.strip()) == d / f"report.{fmt}"
    assert (d / "report.md").read_text() == md0  # same table in, same report out
    html = (d / "report.html").read_text()
    assert "data:image/png;base64," in html and "http" not in html.replace("http-equiv", "")
    r = ehmpp("report", str(d.parent / "nope"), "--format", "json")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0


def test_open_loop_mode(tmp_path):
    r = ehmpp("replay", str(URBAN), "--mode", "open-loop", "--start", START_S, "--end", "203",
              "--out", str(tmp_path), "--no-rrd", "--json")
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    ol = m["drivers"]["ehmpp"]["open_loop"]
    assert set(ol) == {"1s", "3s", "5s"}
    assert ol["1s"]["disp_mean_m"] >= 0 and ol["1s"]["n"] > 0
    assert (tmp_path / "urban_udds" / "open_loop.parquet").is_file()


def test_truncated_log_suggests_recover_and_recover_replays(tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(URBAN.read_bytes()[:300_000])
    r = ehmpp("replay", str(cut), "--end", "20", "--out", str(tmp_path / "a"), "--no-rrd")
    assert r.returncode == 2 and "--recover" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = ehmpp("replay", str(cut), "--end", "20", "--out", str(tmp_path / "b"), "--no-rrd", "--recover", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["drivers"]["logged"]["progress"]["duration_s"] > 15
    assert json.loads((tmp_path / "b" / "cut" / "run.json").read_text())["options"]["recover"] is True
