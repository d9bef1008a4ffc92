"""The energy-optimal oracle (`replay.sim.oracle`): a known optimum, lower bound on the drivers,
constraints held on the results table, grid convergence, and `ehmpp oracle` as a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from planner.end_state import normalised_net_kwh
from planner.energy import air_drag_force, rolling_force, trace_energy
from planner.errors import UserError
from planner.route import Route
from planner.vehicle import PRESETS
from replay.logs.drive import EGO_SCHEMA, OBSTACLE_SCHEMA, SIGNAL_SCHEMA, Drive
from replay.logs.reader import read_drive
from replay.sim.results import driver_table, logged_trace
from replay.sim.oracle import OracleConfig, min_feasible_time, oracle_trace, solve_oracle
from replay.sim.oracle_grid import accel_cap
from replay.sim.oracle_world import lead_bound, red_intervals, speed_cap

ROOT = Path(__file__).resolve().parents[1]
URBAN = ROOT / "sample_logs" / "urban_udds.mcap"
BOLT = PRESETS["bolt_2020"]


def toy_drive(v0: float, length: float = 2000.0, limit: float = 40.0) -> Drive:
    """A straight flat road with one high limit, no signals, no traffic, ego at x=0 with speed v0."""
    route = Route(centerline=np.array([[0.0, 0.0], [length, 0.0]]), speed_limit_mps=np.array([limit]))
    ego = pl.DataFrame({"t": [0.0, 0.1], "x": [0.0, 0.1 * v0], "y": [0.0, 0.0], "yaw": [0.0, 0.0],
                        "v": [v0, v0], "a": [0.0, 0.0]}, schema=EGO_SCHEMA)
    return Drive(path=Path("toy.mcap"), route=route, ego=ego, obstacles=pl.DataFrame(schema=OBSTACLE_SCHEMA),
                 obstacle_times=np.zeros(0), signals=pl.DataFrame(schema=SIGNAL_SCHEMA),
                 signal_times=np.zeros(0), start_time_ns=0)


def test_toy_known_optimum_constant_speed() -> None:
    """Lossless drivetrain, flat road, no limits, v0 = D/T: every profile's normalised energy is
    int F_resist v dt - 1/2 m v0^2 + friction + aux T, and by Jensen int v^3 dt >= T (D/T)^3, so
    the optimum is cruising at D/T: E* = (F_roll + F_drag(D/T)) D + aux T - 1/2 m v0^2."""
    veh = replace(BOLT, efficiency_model="constant", drivetrain_efficiency=1.0, regen_efficiency=1.0,
                  wheel_inertia_kg_m2=0.0, battery_resistance_ohm=0.0)  # lossless, no rotating mass
    T, D, v = 60.0, 600.0, 10.0
    r = solve_oracle(toy_drive(v), veh, T, D)
    e_star = ((float(rolling_force(0.0, veh)) + float(air_drag_force(v, veh))) * D + veh.aux_power_w * T
              - 0.5 * veh.mass_kg * v * v) / 3.6e6
    assert abs(r.normalised_net_kwh - e_star) <= 0.01 * abs(e_star)
    assert r.time_s == pytest.approx(T) and r.s[-1] - r.s[0] == pytest.approx(D, abs=1e-6)
    assert np.max(np.abs(r.v - v)) < 0.3  # it cruises


def test_toy_from_rest_is_feasible_and_ends_exactly() -> None:
    """From rest on the real vehicle: exact D at exact T, within the limits, energy re-scored."""
    r = solve_oracle(toy_drive(0.0), BOLT, 45.0, 400.0)
    assert r.t[-1] - r.t[0] == pytest.approx(45.0)
    assert r.s[-1] == pytest.approx(400.0, abs=1e-6)
    assert np.all(np.diff(r.s) >= -1e-9)
    assert np.all(r.a >= -BOLT.max_decel_mps2 - 1e-9)
    assert np.all(r.a[:-1] <= accel_cap(r.v[1:], 0.0, BOLT) + 1e-6)
    e = trace_energy(r.t, r.v, None, 0.0, BOLT)
    assert r.energy.net_kwh == pytest.approx(e.net_kwh)
    assert r.normalised_net_kwh == pytest.approx(normalised_net_kwh(e.net_kwh, r.v[-1], BOLT))


def _satisfies_constraints(drive: Drive, tr, cfg: OracleConfig) -> bool:
    """Whether an executed trace stays inside what the oracle is held to (jerk aside)."""
    cap = speed_cap(drive.route, tr.s, BOLT, cfg.a_lat_max_mps2)
    if np.any(tr.v > cap + 1e-6):
        return False
    a = np.diff(tr.v) / np.diff(tr.t)
    if np.any(a < -BOLT.max_decel_mps2) or np.any(a > accel_cap(tr.v[1:], drive.route.grade_at(tr.s[1:]), BOLT)):
        return False
    ub = lead_bound(drive, BOLT, cfg.min_gap_m).at(tr.t)
    if np.any(tr.s > ub + 1e-6):
        return False
    reds = red_intervals(drive)
    front = tr.s + 0.5 * BOLT.length_m
    for s_m, t_a, t_b in zip(reds.s_m, reds.t_from, reds.t_to):
        k = np.nonzero((front[:-1] < s_m) & (front[1:] >= s_m))[0]
        if np.any((tr.t[k] <= t_b) & (tr.t[k + 1] >= t_a)):
            return False
    return True


def test_oracle_below_the_logged_driver_on_random_windows() -> None:
    """Random short windows of the urban log (seeded): the oracle's normalised energy is at most
    the logged driver's own, wherever the logged profile satisfies the oracle's constraints."""
    rng = np.random.default_rng(11)
    cfg = OracleConfig(jerk=False)
    checked = 0
    for start in rng.uniform(0.0, 1200.0, 6):
        drive = read_drive(URBAN, start_s=float(start), end_s=float(start) + 50.0)
        tr = logged_trace(drive)
        e = trace_energy(tr.t, tr.v, None, drive.route.grade_at(tr.s), BOLT)
        if e.distance_m < 30.0 or not _satisfies_constraints(drive, tr, cfg):
            continue
        r = solve_oracle(drive, BOLT, e.duration_s, e.distance_m, cfg)
        logged = normalised_net_kwh(e.net_kwh, float(tr.v[-1]), BOLT)
        assert r.normalised_net_kwh <= logged + 1e-9, (start, r.normalised_net_kwh, logged)
        checked += 1
    assert checked >= 3


def test_oracle_holds_reds_limits_and_lead_gaps_on_the_table() -> None:
    """Urban 0-150 s (a red at the start, a lead vehicle, 60 km/h limits): measured by the
    results table like any driver, the oracle never crosses a red, never exceeds a limit by more
    than 0.5 km/h and never closes the gap to a lead below the planners' minimum."""
    drive = read_drive(URBAN, end_s=150.0)
    tr = logged_trace(drive)
    e = trace_energy(tr.t, tr.v, None, drive.route.grade_at(tr.s), BOLT)
    r = solve_oracle(drive, BOLT, e.duration_s, e.distance_m)
    table = driver_table(oracle_trace(r, drive), drive, BOLT)
    assert not table["red_violation"].any()
    limit = drive.route.speed_limit_at(table["s"].to_numpy())
    assert np.all(table["v"].to_numpy() <= limit + 0.5 / 3.6)
    gaps = table["gap_m"].drop_nulls().to_numpy()
    assert gaps.size > 0  # a lead was there to follow
    assert gaps.min() >= OracleConfig().min_gap_m - 1e-6
    # and the bound is not vacuous: the oracle waits at the red line of sig-01 first
    assert r.v[r.t < 3.0].max() < 3.0


def test_a_driver_at_the_edge_of_the_limits_is_matched() -> None:
    """Urban 0-300 s: the logged driver runs at and above the limits (up to 2.5 m/s over), so
    only a profile hugging the caps covers its 3808 m in its 299.9 s. The coarse pass's 1 m/s
    grid finds none; the solve must fall back to a finer grid rather than call it infeasible
    (it did before), and the profile found must keep to the caps."""
    drive = read_drive(URBAN, end_s=300.0)
    tr = logged_trace(drive)
    e = trace_energy(tr.t, tr.v, None, drive.route.grade_at(tr.s), BOLT)
    r = solve_oracle(drive, BOLT, e.duration_s, e.distance_m)
    assert r.stats["coarse_retries"] >= 1  # the default coarse grid found nothing
    assert r.s[-1] - r.s[0] == pytest.approx(e.distance_m, abs=0.5)
    assert r.t[-1] - r.t[0] == pytest.approx(e.duration_s, abs=1e-6)
    cap = speed_cap(drive.route, r.s, BOLT, OracleConfig().a_lat_max_mps2)
    assert np.all(r.v <= cap + 0.5 / 3.6)


def test_grid_convergence() -> None:
    """Halving the time step and the speed quantum changes the optimum by less than 1 %."""
    drive = read_drive(URBAN, start_s=200.0, end_s=245.0)
    tr = logged_trace(drive)
    e = trace_energy(tr.t, tr.v, None, drive.route.grade_at(tr.s), BOLT)
    base = OracleConfig()
    r1 = solve_oracle(drive, BOLT, e.duration_s, e.distance_m, base)
    fine = replace(base, dt_max_s=0.5, dv_mps=0.125, coarse_dv_mps=0.25, n_sub=5)
    r2 = solve_oracle(drive, BOLT, e.duration_s, e.distance_m, fine)
    assert abs(r2.normalised_net_kwh - r1.normalised_net_kwh) < 0.01 * abs(r1.normalised_net_kwh)


def test_time_too_short_names_the_minimum_feasible_time() -> None:
    with pytest.raises(UserError) as err:
        solve_oracle(toy_drive(0.0), BOLT, 10.0, 400.0)
    t_min = min_feasible_time(toy_drive(0.0), BOLT, 400.0)
    assert t_min is not None and 10.0 < t_min < 40.0
    assert "minimum feasible time" in err.value.one_line()
    assert f"{t_min:.0f} s" in err.value.one_line()


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=600)


def test_cli_oracle_json(tmp_path: Path) -> None:
    p = _cli("oracle", str(URBAN), "--end", "60", "--time", "60", "--distance", "300", "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["clairvoyant"] is True
    assert out["time_s"] == pytest.approx(60.0) and out["distance_m"] == pytest.approx(300.0)
    assert 0 < out["normalised_net_kwh"] <= out["net_kwh"] + 1e-12
    assert out["wh_per_km"] == pytest.approx(out["net_kwh"] * 1e6 / 300.0, rel=1e-3)


def test_cli_oracle_text_and_bad_input() -> None:
    p = _cli("oracle", str(URBAN), "--end", "60", "--time", "60", "--distance", "300")
    assert p.returncode == 0, p.stderr
    assert "Wh/km" in p.stdout and "60.0 s" in p.stdout and "clairvoyant" in p.stdout
    p = _cli("oracle", str(URBAN), "--end", "60", "--time", "8", "--distance", "300")
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "minimum feasible time" in lines[0] and "Traceback" not in p.stderr
    p = _cli("oracle", str(URBAN), "--time", "-3", "--distance", "300")
    assert p.returncode == 2 and "--time" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_cli_oracle_log_without_signals_or_traffic(raw_log) -> None:
    """A log with no signals and no traffic whose route limit (format v1 always has one) is above
    the car's top speed: it works, and the vehicle's top speed is the limit."""
    from tests.conftest import T0_NS
    route = {"centerline": [[0.0, 0.0], [1500.0, 0.0]], "lane_width_m": 3.5, "lanes_left": 0,
             "lanes_right": 0, "speed_limits": [{"s_m": 0.0, "limit_mps": 90.0}]}
    msgs = [("/route", T0_NS, route)]
    for i in range(300):
        msgs.append(("/ego/state", T0_NS + i * 100_000_000,
                     {"x": 2.0 * 0.1 * i, "y": 0.0, "yaw": 0.0, "v": 2.0, "a": 0.0}))
    path = raw_log(msgs)
    p = _cli("oracle", str(path), "--time", "40", "--distance", "1200", "--json")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["distance_m"] == pytest.approx(1200.0)
    r = solve_oracle(read_drive(path), BOLT, 40.0, 1200.0)
    assert r.v.max() <= BOLT.v_max_mps + 1e-9
    assert r.v.max() > 30.0  # 1200 m in 40 s from 2 m/s needs it


def test_frontier_energy_against_trip_time() -> None:
    """Energy vs trip time over one distance: infeasible times say why; a hurried trip costs
    more than a relaxed one (drag and hard acceleration), and each point is the plain solve."""
    from replay.sim.oracle import oracle_frontier
    drive = toy_drive(0.0)
    pts = oracle_frontier(drive, BOLT, 400.0, [60.0, 10.0, 25.0])
    assert [p["time_s"] for p in pts] == [10.0, 25.0, 60.0]
    assert "minimum feasible time" in pts[0]["reason"]
    assert pts[1]["normalised_net_kwh"] > pts[2]["normalised_net_kwh"] > 0
    assert pts[2]["normalised_net_kwh"] == pytest.approx(
        solve_oracle(drive, BOLT, 60.0, 400.0).normalised_net_kwh)


def with_car(drive: Drive, x0: float, t0: float, v: float, t1: float = 60.0) -> Drive:
    """``drive`` plus a car in the ego's lane that enters at x0 at t0 and drives on at v (1 Hz)."""
    t = np.arange(t0, t1 + 1e-9, 1.0)
    n = t.size
    obs = pl.DataFrame({"t": t, "id": ["car"] * n, "kind": ["vehicle"] * n, "x": x0 + v * (t - t0),
                        "y": np.zeros(n), "yaw": np.zeros(n), "v": np.full(n, v), "length": np.full(n, 4.5),
                        "width": np.full(n, 1.8)}, schema=OBSTACLE_SCHEMA)
    return replace(drive, obstacles=obs, obstacle_times=np.arange(0.0, t1 + 1e-9, 1.0))


def test_a_car_entering_the_lane_behind_the_ego_is_no_lead() -> None:
    """600 m in 60 s from 10 m/s with a 10.5 m/s limit: at t = 20 s the ego is at least ~180 m on
    (600 m - 40 s at the limit). A car that enters the lane at 50 m then (the recorded world
    around a slower recorded driver) is behind every feasible profile: the solve is the one
    without it. (Bounding the ego by it made the oracle of urban_udds 0-300 s matched to the
    baseline infeasible, after 10 min, with a wrong "cannot be covered" error.)"""
    road = toy_drive(10.0, limit=10.5)
    free = solve_oracle(road, BOLT, 60.0, 600.0)
    behind = solve_oracle(with_car(road, 50.0, 20.0, 12.0), BOLT, 60.0, 600.0)
    assert behind.normalised_net_kwh == pytest.approx(free.normalised_net_kwh, rel=1e-9)
    # a car that enters ahead of the ego is still a lead: 8 m/s from 100 m, the ego may reach at
    # most 100 + 8 * 60 - gap - half lengths < 600 m by T: infeasible, named as such
    with pytest.raises(UserError):
        solve_oracle(with_car(road, 100.0, 0.0, 8.0), BOLT, 60.0, 600.0)
    ahead = with_car(road, 300.0, 0.0, 10.0)
    r = solve_oracle(ahead, BOLT, 60.0, 500.0)
    ub = lead_bound(ahead, BOLT, OracleConfig().min_gap_m).at(r.t)
    assert np.isfinite(ub).all() and np.all(r.s <= ub + 1e-6)  # a bound, and kept


def test_only_the_cars_the_matched_driver_had_ahead_bound_the_oracle() -> None:
    """`ahead_of`: a car that enters 100 m behind a reference driver at 10 m/s and drives through
    it at 14 m/s (a non-reactive recorded car) counts only from when it is ahead; the reference's
    own profile is then within the oracle's lead bound, which the unfiltered car would break."""
    from replay.sim.oracle_world import ahead_of

    road = toy_drive(10.0, limit=15.0)
    t_ref = np.arange(0.0, 60.01, 0.5)
    s_ref = 10.0 * t_ref
    drive = with_car(road, 100.0, 20.0, 14.0)  # at 200 m at t = 20 s, level at t = 45 s
    kept = ahead_of(drive, t_ref, s_ref)
    t_kept = kept.obstacles["t"].to_numpy()
    assert t_kept.min() >= 45.0 and kept.obstacles.height == int(np.sum(np.arange(20.0, 60.01) >= 45.0))
    gap = OracleConfig().min_gap_m
    assert np.any(s_ref > lead_bound(drive, BOLT, gap).at(t_ref) + 1e-6)  # the raw car blocks it
    ub = lead_bound(kept, BOLT, gap).at(t_ref)
    late = t_ref >= 49.0  # a few seconds after level, the car has pulled away beyond the gap
    assert np.all(s_ref[late] <= ub[late] + 1e-6) and np.isinf(ub[t_ref < 45.0]).all()
    assert ahead_of(road, t_ref, s_ref) is road  # nothing to drop
