"""Kinematics and inference rules on hand-made inputs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from replay.logs.adapters import infer, kinematics as k


# --- kinematics ---------------------------------------------------------------------------------

@pytest.mark.parametrize("yaw", [0.0, 0.3, -1.2, 2.9, math.pi / 2])
def test_yaw_from_quaternion_pure_yaw_and_with_pitch_roll(yaw):
    q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    assert float(k.yaw_from_quaternion(*q)) == pytest.approx(yaw, abs=1e-12)
    # scaled (unnormalised) quaternion: same yaw
    assert float(k.yaw_from_quaternion(*(3 * c for c in q))) == pytest.approx(yaw, abs=1e-12)
    # compose yaw * pitch(0.2) * roll(0.1) (ZYX): the yaw is still recovered
    def qmul(a, b):
        ax, ay, az, aw = a
        bx, by, bz, bw = b
        return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)
    pitch = (0.0, math.sin(0.1), 0.0, math.cos(0.1))
    roll = (math.sin(0.05), 0.0, 0.0, math.cos(0.05))
    assert float(k.yaw_from_quaternion(*qmul(qmul(q, pitch), roll))) == pytest.approx(
        math.atan2(math.sin(yaw), math.cos(yaw)), abs=1e-12)


def test_speed_from_poses_exact_for_constant_speed_and_zero_for_jitter():
    t = np.arange(0, 10, 0.1)
    x = 3.0 * t * math.cos(0.7)
    y = 3.0 * t * math.sin(0.7)
    np.testing.assert_allclose(k.speed_from_poses(t, x, y), 3.0, atol=1e-12)
    rng = np.random.default_rng(0)
    jx, jy = rng.normal(0, 0.01, len(t)), rng.normal(0, 0.01, len(t))  # 1 cm jitter, standing
    assert np.all(k.speed_from_poses(t, jx, jy) == 0.0)


def test_accel_from_speed_exact_for_linear_speed_and_filters_noise():
    t = np.arange(0, 20, 0.1)
    v = 1.5 * t + 2.0
    np.testing.assert_allclose(k.accel_from_speed(t, v), 1.5, atol=1e-9)
    rng = np.random.default_rng(1)
    noisy = v + rng.normal(0, 0.1, len(t))
    a = k.accel_from_speed(t, noisy)
    # 11-point least-squares slope over 1 s: sigma_a = 0.1 * sqrt(12 / (n (n^2 - 1) dt^2)) ~ 0.095
    raw = np.gradient(noisy, t)  # a 0.2 s central difference: sigma ~ 0.1 * sqrt(2) / 0.2 = 0.71
    inner = slice(10, -10)
    assert np.std(a[inner] - 1.5) < 0.13 < np.std(raw[inner] - 1.5) / 4


def test_imu_gravity_removed_with_orientation():
    pitch = 0.08  # nose up (rotation by -pitch about y)
    q = (np.array([0.0]), np.array([-math.sin(pitch / 2)]), np.array([0.0]), np.array([math.cos(pitch / 2)]))
    g = k.GRAVITY
    # at rest on the grade the accelerometer reads g sin(pitch) forward and g cos(pitch) up
    a = k.longitudinal_accel_from_imu(np.array([g * math.sin(pitch) + 0.7]), np.array([0.0]),
                                      np.array([g * math.cos(pitch)]), q)
    assert a[0] == pytest.approx(0.7, abs=1e-12)
    raw = k.longitudinal_accel_from_imu(np.array([g * math.sin(pitch) + 0.7]), np.array([0.0]),
                                        np.array([g * math.cos(pitch)]), None)
    assert raw[0] == pytest.approx(0.7 + 0.783, abs=1e-3)  # g sin(0.08) = 0.783


# --- route --------------------------------------------------------------------------------------

def test_route_from_straight_path_with_standstill_jitter():
    rng = np.random.default_rng(2)
    # stand 10 s at x=0 with 3 cm jitter, drive 100 m along +y, stand 10 s with jitter
    x = np.concatenate([rng.normal(0, 0.03, 100), np.zeros(101), rng.normal(0, 0.03, 100)])
    y = np.concatenate([rng.normal(0, 0.03, 100), np.linspace(0, 100, 101), 100 + rng.normal(0, 0.03, 100)])
    cl = infer.route_centerline_from_path(x, y)
    seg = np.hypot(*np.diff(cl, axis=0).T)
    assert np.all(seg > 0.5)  # no zero-length or jitter segments
    # a straight line along +y: lead-in 10 m behind, 200 m ahead; |x| stays within the jitter
    assert cl[0, 1] == pytest.approx(-10.0, abs=0.5) and cl[-1, 1] == pytest.approx(300.0, abs=1.0)
    assert np.abs(cl[:, 0]).max() < 0.1
    s = infer.project_track(cl, x, y)
    assert s[150] == pytest.approx(10.0 + 50.0, abs=0.1)


def test_route_from_curve_keeps_the_curve():
    th = np.linspace(0, math.pi / 2, 400)
    r = 50.0
    x, y = r * np.sin(th), r * (1 - np.cos(th))
    cl = infer.route_centerline_from_path(x, y)
    core = cl[11:-201]  # without the straight extensions
    radius = np.hypot(core[:, 0], core[:, 1] - r)
    # 5 m moving average of a 50 m radius arc pulls it inward by ~ w^2 / (24 r) ~ 0.02 m
    assert np.abs(radius - r).max() < 0.1


def test_route_for_a_vehicle_that_never_moves_is_a_straight_line_along_its_heading():
    x = np.zeros(50)
    y = np.zeros(50)
    cl = infer.route_centerline_from_path(x, y, yaw0=math.pi / 2)
    assert cl[-1] == pytest.approx([0.0, 200.0], abs=1e-9)


# --- speed limits -------------------------------------------------------------------------------

def test_speed_limits_95th_percentile_rounded_up_with_floor():
    s = np.linspace(0, 1499, 1500)
    v = np.concatenate([np.full(500, 8.0),     # 28.8 km/h -> floor 30
                        np.full(500, 14.0),    # 50.4 km/h -> 60
                        np.full(500, 24.9)])   # 89.64 km/h -> 90
    lim = infer.infer_speed_limits(s, v, 1700.0)
    assert [(e["s_m"], round(e["limit_mps"] * 3.6, 6)) for e in lim] == [(0.0, 30.0), (500.0, 60.0),
                                                                          (1000.0, 90.0)]
    # standstill samples do not lower the percentile
    v2 = v.copy()
    v2[500:900] = 0.0
    assert infer.infer_speed_limits(s, v2, 1700.0)[1]["limit_mps"] * 3.6 == pytest.approx(60.0)


# --- stops --------------------------------------------------------------------------------------

def test_stops_need_three_seconds_and_sit_ahead_of_the_ego():
    t = np.arange(0, 60, 0.1)
    v = np.full(len(t), 10.0)
    v[(t >= 10) & (t < 12)] = 0.0  # 2 s: too short
    v[(t >= 30) & (t < 35)] = 0.1  # 5 s creeping below 0.3 m/s: a stop
    s = np.cumsum(v) * 0.1
    stops = infer.infer_stops(t, v, s)
    assert len(stops) == 1
    st = stops[0]
    assert st.t_stop == pytest.approx(30.0) and st.t_depart == pytest.approx(34.9)
    assert st.s_m == pytest.approx(float(np.median(s[300:350])) + infer.STOP_LINE_AHEAD_M)
    snaps = infer.stop_signal_snapshots(stops, 0.0)
    assert [(ts, [x["state"] for x in sig]) for ts, sig in snaps] == [(0.0, ["red"]),
                                                                      (pytest.approx(34.9), ["green"])]


def test_standstill_to_the_end_of_the_log_stays_red():
    t = np.arange(0, 20, 0.5)
    v = np.where(t < 10, 5.0, 0.0)
    stops = infer.infer_stops(t, v, np.cumsum(v) * 0.5)
    assert len(stops) == 1 and stops[0].t_depart is None
    snaps = infer.stop_signal_snapshots(stops, 0.0)
    assert len(snaps) == 1 and snaps[0][1][0]["state"] == "red"
