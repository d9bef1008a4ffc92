"""Closed-loop and open-loop engines on synthetic logs with test-double planners whose right
answers are known (cruise, stop at red, ignore red, drive into a parked car, too slow)."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from planner.energy import trace_energy
from planner.types import Diagnostics, FallbackRung, Phase, Trajectory
from planner.vehicle import load_vehicle
from replay.sim.closed_loop import run_closed_loop
from replay.sim.open_loop import run_open_loop
from replay.logs.reader import read_drive
from replay.sim.results import boxes_overlap, build_table, logged_trace, project_path, route_heading
from jobs.replay_job import ReplayOptions, replay_drive
from replay.logs.writer import DriveLogWriter

VEH = load_vehicle("bolt_2020")
ROUTE_LEN = 600.0


class DoublePlanner:
    """Speeds up to ``v_set`` at ``acc``, optionally stops before red stop lines, straight on the
    centerline. Knows nothing about obstacles."""

    def __init__(self, v_set: float = 10.0, acc: float = 1.0, dec: float = 1.5, obey_red: bool = True):
        self.v_set, self.acc, self.dec, self.obey_red = v_set, acc, dec, obey_red

    def plan(self, req):
        route = req.route
        s0 = req.s_hint if req.s_hint is not None else 0.0
        stop = None
        if self.obey_red:
            ahead = [sg.s_m for sg in req.signals if sg.state == "red" and sg.s_m > s0 + VEH.length_m / 2 - 0.5]
            if ahead:
                stop = min(ahead) - VEH.length_m / 2 - 1.0
        n, dt = 81, 0.1
        s = np.empty(n)
        v = np.empty(n)
        a = np.zeros(n)
        s[0], v[0] = s0, max(req.ego.v, 0.0)
        for k in range(n - 1):
            target = self.v_set
            if stop is not None:
                target = min(target, np.sqrt(2 * self.dec * max(stop - s[k], 0.0)))
            a[k] = np.clip((target - v[k]) / dt, -self.dec * 1.5, self.acc)
            v[k + 1] = max(v[k] + a[k] * dt, 0.0)
            s[k + 1] = s[k] + 0.5 * (v[k] + v[k + 1]) * dt
        s_c = np.minimum(s, route.length_m)
        cl = route.centerline
        x = np.interp(s_c, route.s, cl[:, 0])
        y = np.interp(s_c, route.s, cl[:, 1])
        yaw = route_heading(route, s_c)
        z = np.zeros(n)
        phase = Phase.ACCELERATE if a[0] > 0.05 else Phase.DECELERATE if a[0] < -0.05 else Phase.CRUISE
        return Trajectory(t=np.arange(n) * dt, s=s_c, l=z, x=x, y=y, yaw=yaw, kappa=z, v=v, a=a,
                          jerk=z, phase=phase,
                          diagnostics=Diagnostics(phase=phase, fallback_rung=FallbackRung.NOMINAL,
                                                  stage_ms={"path_dp": 0.1, "speed_qp": 0.2}))


def make_double(name, vehicle, config):
    """Planner factory for `ReplayOptions.planner_factory` (also used by spawned workers)."""
    return DoublePlanner(v_set=10.0 if name == "ehmpp" else 12.0, acc=1.0 if name == "ehmpp" else 1.5)


def write_log(path, *, duration=70.0, v_log=8.0, red=None, parked=None, turn=False):
    """Straight (or U-turn) route; the logged ego accelerates at 1 m/s^2 to ``v_log``.
    ``red``: (s_m, t_green) a signal red until t_green. ``parked``: s of a parked car."""
    if turn:
        # 200 m east, a half circle of radius 20 m, 200 m back west (self-approaching)
        a = np.linspace(-np.pi / 2, np.pi / 2, 40)
        pts = ([(x, 0.0) for x in np.arange(0, 201, 5.0)] +
               [(200 + 20 * np.cos(t), 20 + 20 * np.sin(t)) for t in a[1:-1]] +
               [(x, 40.0) for x in np.arange(200, -1, -5.0)])
    else:
        pts = [(x, 0.0) for x in np.arange(0, ROUTE_LEN + 1, 10.0)]
    with DriveLogWriter(path) as w:
        w.write_route(pts, speed_limits=[{"s_m": 0.0, "limit_mps": 15.0}])
        cl = np.asarray(pts)
        seg = np.hypot(*np.diff(cl, axis=0).T)
        rs = np.concatenate([[0.0], np.cumsum(seg)])
        s, v = 5.0, 0.0
        for k in range(int(duration * 10) + 1):
            t = k * 0.1
            a = 1.0 if v < v_log else 0.0
            x, y = np.interp(s, rs, cl[:, 0]), np.interp(s, rs, cl[:, 1])
            i = min(np.searchsorted(rs, s, side="right") - 1, len(seg) - 1)
            yaw = np.arctan2(*(cl[i + 1] - cl[i])[::-1])
            w.write_ego(t, x, y, yaw, v, a)
            if k % 5 == 0:
                objs = []
                if parked is not None:
                    objs.append({"id": "p1", "kind": "vehicle", "x": parked, "y": 0.0, "yaw": 0.0,
                                 "v": 0.0, "length": 4.0, "width": 1.8})
                w.write_obstacles(t, objs)
                if red is not None:
                    w.write_signals(t, [{"id": "sig", "s_m": red[0],
                                         "state": "red" if t < red[1] else "green"}])
            v = min(v + a * 0.1, v_log)
            s += v * 0.1
    return path


def run(drive, planner, name="ehmpp"):
    logged = logged_trace(drive)
    tr, plans = run_closed_loop(drive, planner, VEH, name, logged_s_end=float(logged.s[-1]))
    return tr, plans, build_table([tr, logged], drive, VEH, logged=logged)


def test_cruise_to_route_end_energy_and_limits(tmp_path):
    drive = read_drive(write_log(tmp_path / "a.mcap", duration=80.0))
    tr, plans, table = run(drive, DoublePlanner(v_set=10.0, acc=1.0))
    assert tr.end_reason == "route_end" and tr.completed
    assert tr.s[-1] >= ROUTE_LEN - 5.0
    ego = table.filter(pl.col("driver") == "ehmpp")
    # speed ramps at 1 m/s^2 then holds 10 m/s
    assert ego["a"].max() == pytest.approx(1.0, abs=1e-9)
    assert ego["v"].max() <= 10.0 + 1e-9
    # executed trace integrates exactly: s increments = mean speed * dt
    ds = np.diff(tr.s[:-1])
    assert np.allclose(ds, 0.5 * (tr.v[:-2] + tr.v[1:-1]) * 0.1, atol=1e-9)
    # the power columns are the energy model of the executed motion
    e = trace_energy(tr.t, tr.v, None, np.zeros(len(tr)), VEH)
    assert e.net_kwh > 0 and e.distance_m == pytest.approx(tr.s[-1] - tr.s[0], rel=1e-6)
    assert len(plans) == len(tr) - 1 and plans[0].x.dtype == np.float32
    assert not ego["collision"].any() and not ego["red_violation"].any()
    assert ego["gap_m"].null_count() == ego.height  # nothing ahead


def test_arrival_while_accelerating_is_no_jerk_event(tmp_path):
    drive = read_drive(write_log(tmp_path / "a.mcap", duration=80.0))
    tr, _, table = run(drive, DoublePlanner(v_set=60.0, acc=0.5))
    assert tr.end_reason == "route_end"
    ego = table.filter(pl.col("driver") == "ehmpp")
    assert ego["a"][-2] == pytest.approx(0.5)  # still accelerating when it reaches the end
    assert ego["a"][-1] == pytest.approx(0.5)  # the arrival row keeps that acceleration
    assert np.abs(ego["jerk"].to_numpy()[1:]).max() <= 1e-6


def test_red_light_obeyed_and_violated(tmp_path):
    drive = read_drive(write_log(tmp_path / "r.mcap", duration=60.0, red=(150.0, 40.0)))
    tr, _, table = run(drive, DoublePlanner(obey_red=True))
    ego = table.filter(pl.col("driver") == "ehmpp")
    assert not ego["red_violation"].any()
    assert ego.filter(pl.col("t") < 40)["s"].max() + VEH.length_m / 2 < 150.0
    tr, _, table = run(drive, DoublePlanner(obey_red=False))
    ego = table.filter(pl.col("driver") == "ehmpp")
    assert ego["red_violation"].sum() == 1
    k = int(np.nonzero(ego["red_violation"].to_numpy())[0][0])
    front = tr.s + VEH.length_m / 2
    assert front[k - 1] < 150.0 <= front[k]


def test_parked_car_gap_ttc_and_collision(tmp_path):
    drive = read_drive(write_log(tmp_path / "p.mcap", duration=40.0, v_log=0.0, parked=100.0))
    tr, _, table = run(drive, DoublePlanner(v_set=10.0))
    ego = table.filter(pl.col("driver") == "ehmpp").sort("tick")
    # by hand: gap = (100 - 2) - (s + L/2), TTC = gap / v
    row = ego.filter((pl.col("t") > 5) & (pl.col("t") < 6)).row(0, named=True)
    gap = 98.0 - (row["s"] + VEH.length_m / 2)
    assert row["gap_m"] == pytest.approx(gap, abs=1e-6)
    assert row["ttc_s"] == pytest.approx(gap / row["v"], rel=1e-6)
    coll = ego["collision"].to_numpy()
    assert coll.any()
    k = int(np.argmax(coll))
    front = ego["s"].to_numpy() + VEH.length_m / 2
    assert front[k] >= 98.0 - 1e-9 and front[k - 1] < 98.0
    assert ego["collision_at_fault"][k]  # seen since t = 0, straight ahead: the ego's fault
    # the logged ego stands still at s = 5: gap to the parked car 98 - 5 - L/2, never closing
    lg = table.filter(pl.col("driver") == "logged")
    assert lg["gap_m"].min() == pytest.approx(98.0 - 5.0 - VEH.length_m / 2, abs=1e-6)
    assert lg["ttc_s"].null_count() == lg.height


def test_rear_end_by_recorded_traffic_is_not_the_egos_fault(tmp_path):
    # a recorded car approaches from behind at 10 m/s and drives through the standing ego
    path = tmp_path / "rear.mcap"
    with DriveLogWriter(path) as w:
        w.write_route([(x, 0.0) for x in np.arange(0, 401, 10.0)], speed_limits=[{"s_m": 0.0, "limit_mps": 15.0}])
        for k in range(201):
            t = k * 0.1
            w.write_ego(t, 50.0, 0.0, 0.0, 0.0, 0.0)
            w.write_obstacles(t, [{"id": "c", "kind": "vehicle", "x": 10.0 + 10.0 * t, "y": 0.0,
                                   "yaw": 0.0, "v": 10.0, "length": 4.0, "width": 1.8}])
    drive = read_drive(path)
    tr, _, table = run(drive, DoublePlanner(v_set=0.0))
    ego = table.filter(pl.col("driver") == "ehmpp")
    assert ego["collision"].any()
    assert not ego["collision_at_fault"].any()
    from metrics.safety import safety
    s = safety(table)["ehmpp"]
    assert s["collisions"] == 0 and s["contacts_by_recorded_traffic"] == 1


def test_too_slow_planner_reported_behind(tmp_path):
    drive = read_drive(write_log(tmp_path / "s.mcap", duration=30.0, v_log=10.0))
    logged = logged_trace(drive)
    tr, _, _ = run(drive, DoublePlanner(v_set=3.0))
    assert tr.end_reason == "log_end" and not tr.completed
    assert tr.behind_m == pytest.approx(logged.s[-1] - tr.s[-1], abs=1e-9)
    assert tr.behind_m > 100.0


def test_sat_boxes():
    # two 4 x 2 boxes: side by side 2.1 m apart -> apart; 1.9 m -> overlap
    f = lambda dy, yaw=0.0: bool(boxes_overlap(np.array(0.0), np.array(0.0), np.array(0.0), 4.0, 2.0,
                                               np.array(0.0), np.array(dy), np.array(yaw), 4.0, 2.0))
    assert not f(2.1) and f(1.9)
    # rotated 90 deg: its half length 2 now lateral: 1 + 2 = 3
    assert not f(3.05, np.pi / 2) and f(2.95, np.pi / 2)
    # 45 deg diamond corner-to-edge: half-extent along y = (2 + 1) / sqrt(2) = 2.121
    assert not f(1 + 2.15, np.pi / 4) and f(1 + 2.10, np.pi / 4)


def test_projection_follows_a_self_approaching_route(tmp_path):
    drive = read_drive(write_log(tmp_path / "u.mcap", duration=70.0, v_log=10.0, turn=True))
    lg = logged_trace(drive)
    # s grows monotonically along the U-turn (a global nearest projection would jump back)
    assert np.all(np.diff(lg.s) >= -1e-6)
    assert np.max(np.abs(lg.l)) < 0.7  # polyline of the half circle vs the exact path
    # on the return leg y = 40: nearest to the outbound leg would give l ~ 40
    assert lg.s[-1] > 300


def test_deterministic_and_parallel_equals_serial(tmp_path):
    drive = read_drive(write_log(tmp_path / "d.mcap", duration=20.0, red=(100.0, 12.0), parked=300.0))
    base = dict(planner_factory="test_closed_loop:make_double", keep_plans="none")
    r1 = replay_drive(drive, VEH, ReplayOptions(workers=1, **base))
    r2 = replay_drive(drive, VEH, ReplayOptions(workers=1, **base))
    r3 = replay_drive(drive, VEH, ReplayOptions(workers=2, **base))
    drop = ["cycle_ms"]
    assert r1.table.drop(drop).equals(r2.table.drop(drop))
    assert r1.table.drop(drop).equals(r3.table.drop(drop))
    assert set(r1.table["driver"].unique()) == {"ehmpp", "baseline", "logged"}


def test_open_loop_errors_zero_for_a_planner_that_replays_the_log(tmp_path):
    drive = read_drive(write_log(tmp_path / "o.mcap", duration=30.0, v_log=8.0))
    logged = logged_trace(drive)
    tr, err, _ = run_open_loop(drive, DoublePlanner(v_set=8.0, acc=1.0), VEH, "ehmpp", logged)
    assert set(err["horizon_s"].unique().to_list()) == {1.0, 3.0, 5.0}
    # the double accelerates exactly like the logged driver (1 m/s^2 to 8 m/s) from every state
    assert err["speed_err_mps"].abs().max() < 0.11
    assert err["disp_err_m"].max() < 0.6
    assert len(tr) == 301
