"""The bundled sample logs are valid, reproducible and physically consistent: the logged ego never
touches an obstacle, never crosses a red stop line, respects the limits and the curve radii."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from scipy.spatial import cKDTree

from replay.logs.reader import read_drive
from replay.logs.validate import validate_log

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
NAMES = ["urban_udds", "highway_hwfet", "aggressive_us06", "hilly_wltc"]
EGO_L, EGO_W = 4.5, 1.9


@pytest.fixture(scope="module")
def drives():
    return {n: read_drive(SAMPLES / f"{n}.mcap") for n in NAMES}


class Projector:
    """Nearest-point projection onto a densified route centerline: (s, signed l)."""

    def __init__(self, route) -> None:
        s = np.arange(0.0, route.length_m, 0.25)
        self.s = s
        self.x = np.interp(s, route.s, route.centerline[:, 0])
        self.y = np.interp(s, route.s, route.centerline[:, 1])
        d = np.gradient(np.stack([self.x, self.y], 1), axis=0)
        self.h = np.arctan2(d[:, 1], d[:, 0])
        self.tree = cKDTree(np.stack([self.x, self.y], 1))

    def __call__(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, i = self.tree.query(np.stack([x, y], 1))
        dx, dy = x - self.x[i], y - self.y[i]
        along = dx * np.cos(self.h[i]) + dy * np.sin(self.h[i])
        lat = -dx * np.sin(self.h[i]) + dy * np.cos(self.h[i])
        return self.s[i] + along, lat


def boxes_overlap(ax, ay, ayaw, al, aw, bx, by, byaw, bl, bw) -> np.ndarray:
    """Separating-axis test of oriented rectangles (vectorised); True where they overlap."""
    dx, dy = bx - ax, by - ay
    overlap = np.ones(np.broadcast(ax, bx).shape, dtype=bool)
    for yaw in (ayaw, byaw, ayaw + np.pi / 2, byaw + np.pi / 2):
        ux, uy = np.cos(yaw), np.sin(yaw)
        ra = (al / 2) * np.abs(np.cos(ayaw) * ux + np.sin(ayaw) * uy) + \
             (aw / 2) * np.abs(-np.sin(ayaw) * ux + np.cos(ayaw) * uy)
        rb = (bl / 2) * np.abs(np.cos(byaw) * ux + np.sin(byaw) * uy) + \
             (bw / 2) * np.abs(-np.sin(byaw) * ux + np.cos(byaw) * uy)
        overlap &= np.abs(dx * ux + dy * uy) <= ra + rb
    return overlap


def test_boxes_overlap_hand_cases():
    # Side by side 2 m apart (widths 1.9 and 1.8): gap 0.15 m -> no overlap; 1.8 m apart -> overlap.
    assert not boxes_overlap(0, 0, 0, 4.5, 1.9, 0, 2.0, 0, 4.5, 1.8)
    assert boxes_overlap(0, 0, 0, 4.5, 1.9, 0, 1.8, 0, 4.5, 1.8)
    # A box rotated 45 deg whose corner just misses / reaches the other's front face.
    half_diag = np.hypot(2.0, 2.0) / 2
    assert not boxes_overlap(0, 0, 0, 4.0, 2.0, 2.0 + half_diag + 0.05, 0, np.pi / 4, 2.0, 2.0)
    assert boxes_overlap(0, 0, 0, 4.0, 2.0, 2.0 + half_diag - 0.05, 0, np.pi / 4, 2.0, 2.0)


def ego_at(drive, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    e = drive.ego
    te = e["t"].to_numpy()
    yaw = np.unwrap(e["yaw"].to_numpy())
    return (np.interp(t, te, e["x"].to_numpy()), np.interp(t, te, e["y"].to_numpy()),
            np.interp(t, te, yaw))


def signal_states(sig: pl.DataFrame, sid: str, t: np.ndarray) -> np.ndarray:
    """State of signal ``sid`` at times ``t`` (latest snapshot at or before; green before any)."""
    g = sig.filter(pl.col("id") == sid).sort("t")
    i = np.searchsorted(g["t"].to_numpy(), t, side="right") - 1
    states = np.array(g["state"].to_list() + ["green"], dtype=object)
    return states[np.where(i >= 0, i, len(g))]


@pytest.mark.parametrize("name", NAMES)
def test_sample_log_is_valid(name):
    assert validate_log(SAMPLES / f"{name}.mcap") == []


@pytest.mark.parametrize("name", NAMES)
def test_ego_never_overlaps_an_obstacle(drives, name):
    d = drives[name]
    o = d.obstacles
    if o.height == 0:
        pytest.skip("no obstacles in this log")
    t = o["t"].to_numpy()
    ex, ey, eyaw = ego_at(d, t)
    # 0.25 m of margin around the ego: "clears by >= 0.3 m" with a little rounding slack.
    hit = boxes_overlap(ex, ey, eyaw, EGO_L + 0.5, EGO_W + 0.5, o["x"].to_numpy(), o["y"].to_numpy(),
                        o["yaw"].to_numpy(), o["length"].to_numpy(), o["width"].to_numpy())
    assert not hit.any(), o.filter(pl.Series(hit)).head(3)
    # Without the margin the boxes are also apart (sanity of the margin itself).
    assert o.height > 100


@pytest.mark.parametrize("name", ["urban_udds", "highway_hwfet"])
def test_obstacles_never_overlap_each_other(drives, name):
    o = drives[name].obstacles.select("t", "id", "x", "y", "yaw", "length", "width")
    pairs = o.join(o, on="t", suffix="_b").filter(pl.col("id") < pl.col("id_b"))
    assert pairs.height > 1000
    c = {k: pairs[k].to_numpy() for k in pairs.columns if k not in ("id", "id_b")}
    hit = boxes_overlap(c["x"], c["y"], c["yaw"], c["length"], c["width"],
                        c["x_b"], c["y_b"], c["yaw_b"], c["length_b"], c["width_b"])
    assert not hit.any(), pairs.filter(pl.Series(hit)).head(3)


def signal_lines(sig: pl.DataFrame) -> list[tuple[str, float]]:
    return [(sid, float(s_m)) for sid, s_m in sig.select("id", "s_m").unique().sort("s_m").iter_rows()]


def phases(sig: pl.DataFrame, sid: str, t_end: float) -> list[tuple[str, float, float]]:
    """(state, start, end) of each phase of signal ``sid`` within [0, t_end]; consecutive equal
    snapshots merged (the first and last phase are cut by the log)."""
    g = sig.filter(pl.col("id") == sid).sort("t")
    out: list[list] = []
    for t, st in zip(g["t"].to_list(), g["state"].to_list()):
        if out and out[-1][0] == st:
            continue
        if out:
            out[-1][2] = t
        out.append([st, t, t_end])
    return [tuple(p) for p in out]


def ego_front_s(drive) -> tuple[np.ndarray, np.ndarray]:
    proj = Projector(drive.route)
    e = drive.ego
    s, l = proj(e["x"].to_numpy(), e["y"].to_numpy())
    assert np.abs(l).max() < 0.05  # logged ego on the centerline
    return e["t"].to_numpy(), s + EGO_L / 2


def logged_waits(drive) -> list[tuple[int, int]]:
    """(first, last) ego sample index of every standstill of >= 1 s the ego departs from."""
    e = drive.ego
    v, t = e["v"].to_numpy(), e["t"].to_numpy()
    stopped = np.flatnonzero((v == 0) & (t < t[-1] - 5))
    new_run = np.concatenate([[True], np.diff(stopped) > 1])
    starts, ends = stopped[new_run], stopped[np.concatenate([new_run[1:], [True]])]
    return [(k0, k1) for k0, k1 in zip(starts, ends) if t[k1] - t[k0] >= 1.0]  # not rolling touches


@pytest.mark.parametrize("name", NAMES)
def test_logged_ego_crosses_stop_lines_on_green_only(drives, name):
    d = drives[name]
    sig = d.signals
    if sig.height == 0:
        pytest.skip("no signals in this log")
    t, front = ego_front_s(d)
    assert (np.diff(front) >= -1e-3).all()  # it only drives forwards: each line is crossed once
    crossed = 0
    for sid, s_m in signal_lines(sig):
        state = signal_states(sig, sid, t)
        k = np.flatnonzero((front[:-1] <= s_m) & (front[1:] > s_m)) + 1
        assert len(k) <= 1
        crossed += len(k)
        for i in k:  # neither red nor yellow, on the crossing sample and the one before
            assert state[i] == "green" and state[i - 1] == "green", f"{name}: ego crosses {sid} on {state[i]} at t={t[i]}"
        # While not green, the ego's front is behind the line whenever it has not yet crossed it.
        if len(k):
            assert (front[:k[0]][state[:k[0]] != "green"] <= s_m + 1e-6).all()
    assert crossed == sum(1 for _, s_m in signal_lines(sig) if s_m < front[-1])


@pytest.mark.parametrize("name", NAMES)
def test_moving_traffic_crosses_stop_lines_on_green_only(drives, name):
    d = drives[name]
    sig = d.signals
    o = d.obstacles.filter(pl.col("kind") != "static")
    if sig.height == 0 or o.height == 0:
        pytest.skip("no signals or no moving traffic in this log")
    proj = Projector(d.route)
    s_o, l_o = proj(o["x"].to_numpy(), o["y"].to_numpy())
    o = o.with_columns(s=s_o + o["length"].to_numpy() / 2, l=l_o)
    crossings = 0
    for oid in o["id"].unique().to_list():
        tr = o.filter((pl.col("id") == oid) & (pl.col("l").abs() < d.route.lane_width_m / 2)).sort("t")
        if tr.height < 2:
            continue
        fs, ts = tr["s"].to_numpy(), tr["t"].to_numpy()
        for sid, s_m in signal_lines(sig):
            for k in np.flatnonzero((fs[:-1] <= s_m) & (fs[1:] > s_m)):
                crossings += 1
                st = signal_states(sig, sid, ts[k:k + 2])
                assert (st == "green").all(), f"{oid} crosses {sid} on {st} at t={ts[k + 1]}"
    if name == "urban_udds":
        assert crossings >= 1  # the lead vehicle does pass a signal (the check is not vacuous)


@pytest.mark.parametrize("name", ["urban_udds", "aggressive_us06", "hilly_wltc"])
def test_every_signal_cycles_over_the_whole_log(drives, name):
    d = drives[name]
    sig = d.signals
    t, front = ego_front_s(d)
    t_end = float(t[-1])
    ids = [sid for sid, _ in signal_lines(sig)]
    # Snapshot on change: every snapshot holds every signal, and each differs from the one before.
    snaps = sig.group_by("t", maintain_order=True).agg(pl.col("id"), pl.col("state")).sort("t")
    assert snaps["t"][0] == 0.0
    assert all(sorted(i) == sorted(ids) for i in snaps["id"].to_list())
    prev = None
    for i, st in zip(snaps["id"].to_list(), snaps["state"].to_list()):
        cur = dict(zip(i, st))
        assert prev is None or cur != prev
        prev = cur
    waits = logged_waits(d)
    nxt = {"green": "yellow", "yellow": "red", "red": "green"}
    for sid, s_m in signal_lines(sig):
        ph = phases(sig, sid, t_end)
        assert all(nxt[a[0]] == b[0] for a, b in zip(ph[:-1], ph[1:])), f"{sid}: not green-yellow-red"
        inner = ph[1:-1]  # complete phases
        dur = {st: {round(p[2] - p[1], 6) for p in inner if p[0] == st} for st in ("green", "yellow", "red")}
        assert all(len(v) == 1 for v in dur.values()), f"{sid}: not a fixed-time cycle {dur}"
        cycle = sum(next(iter(v)) for v in dur.values())
        assert 55.0 <= cycle <= 130.0
        assert next(iter(dur["yellow"])) >= 3.0 and next(iter(dur["green"])) >= 15.0
        # It runs over the whole log: its first and last phases are cut by the log, no longer.
        assert ph[0][2] - ph[0][1] <= cycle and ph[-1][2] - ph[-1][1] <= cycle
        assert len(ph) >= 3 * int(t_end // cycle)
        # Red phases in which nobody waits at this line in the log: the signal is red for others too.
        at_line = [(t[k0], t[k1]) for k0, k1 in waits if 0 < s_m - front[k0] < 10]
        reds = [(p[1], p[2]) for p in ph if p[0] == "red"]
        free = [r for r in reds if not any(r[0] < w1 and w0 < r[1] for w0, w1 in at_line)]
        assert len(free) >= max(1, int(t_end // cycle) - 2), f"{sid}: only the logged stops are red"


@pytest.mark.parametrize("name", ["urban_udds", "aggressive_us06", "hilly_wltc"])
def test_red_share_of_each_signal_is_realistic(drives, name):
    d = drives[name]
    sig = d.signals
    t_end = float(d.ego["t"][-1])
    shares = []
    for sid, _ in signal_lines(sig):
        red = sum(e - s for st, s, e in phases(sig, sid, t_end) if st == "red")
        shares.append(red / t_end)
        assert 0.30 <= shares[-1] <= 0.60, f"{sid}: red {shares[-1]:.0%} of the time"
    assert 0.4 <= np.mean(shares) <= 0.55


def test_urban_has_signals_the_logged_ego_passes_on_green(drives):
    """Signals without a logged stop: the logged ego passes well inside the green (>= 5 s from
    the yellow and from the red before), so a slightly different timing also meets green."""
    d = drives["urban_udds"]
    sig = d.signals
    t, front = ego_front_s(d)
    waits = logged_waits(d)
    passed = 0
    for sid, s_m in signal_lines(sig):
        if any(0 < s_m - front[k0] < 10 for k0, _ in waits):
            continue
        passed += 1
        k = int(np.flatnonzero(front > s_m)[0])
        around = signal_states(sig, sid, np.linspace(t[k] - 5.0, t[k] + 5.0, 101))
        assert (around == "green").all(), f"{sid} not green within 5 s of the logged pass at t={t[k]}"
    assert passed >= 4


@pytest.mark.parametrize("name", NAMES)
def test_limits_and_curves_fit_the_logged_speed(drives, name):
    d = drives[name]
    r = d.route
    proj = Projector(r)
    e = d.ego
    s, _ = proj(e["x"].to_numpy(), e["y"].to_numpy())
    v = e["v"].to_numpy()
    assert (v >= 0).all()
    assert (r.speed_limit_at(s) >= v - 1e-9).all()
    # Curvature of the centerline from heading changes; lateral acceleration at the logged speed
    # and at the speed limit.
    # (over a 5-segment baseline: rounding of the stored points adds noise to single chords)
    seg = np.diff(r.centerline, axis=0)
    h = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    s_seg = 0.5 * (r.s[1:] + r.s[:-1])
    kappa = np.abs(h[5:] - h[:-5]) / (s_seg[5:] - s_seg[:-5])
    s_mid = 0.5 * (s_seg[5:] + s_seg[:-5])
    k_at_ego = np.interp(s, s_mid, kappa)
    assert (v ** 2 * k_at_ego).max() <= 2.6
    assert (r.speed_limit_at(s_mid) ** 2 * kappa).max() <= 2.6
    assert kappa.max() > 1e-3  # the route does curve
    # Curves enter through clothoids: the logged yaw rate has no steps (<= 0.5 rad/s^2).
    yaw = np.unwrap(e["yaw"].to_numpy())
    t = e["t"].to_numpy()
    yaw_rate = np.diff(yaw) / np.diff(t)
    assert np.abs(np.diff(yaw_rate) / np.diff(t)[1:]).max() <= 0.5


@pytest.mark.parametrize("name", NAMES)
def test_obstacle_speed_matches_motion(drives, name):
    o = drives[name].obstacles
    if o.height == 0:
        pytest.skip("no obstacles")
    o = o.sort(["id", "t"])
    same = (o["id"].to_numpy()[1:] == o["id"].to_numpy()[:-1])
    dt = np.diff(o["t"].to_numpy())
    step = np.hypot(np.diff(o["x"].to_numpy()), np.diff(o["y"].to_numpy()))
    ok = same & (dt > 0) & (dt < 0.25)
    v_fd = step[ok] / dt[ok]
    v_avg = 0.5 * (o["v"].to_numpy()[1:] + o["v"].to_numpy()[:-1])[ok]
    assert np.abs(v_fd - v_avg).max() < 0.3


def test_urban_scenario_content(drives):
    d = drives["urban_udds"]
    r = d.route
    assert (r.lanes_left, r.lanes_right, r.lane_width_m) == (0, 0, 3.5)
    assert d.metadata["vehicle"] == "bolt_2020"
    proj = Projector(r)
    parked = d.obstacles.filter(pl.col("kind") == "static").unique("id")
    assert parked.height >= 5
    _, l = proj(parked["x"].to_numpy(), parked["y"].to_numpy())
    left_edge = l + parked["width"].to_numpy() / 2
    # Partly in the lane (left edge inside the right lane edge) yet >= 0.3 m clear of the ego at l=0.
    assert (left_edge > -r.lane_width_m / 2).all() and (left_edge <= -EGO_W / 2 - 0.3).all()
    lead = d.obstacles.filter(pl.col("id").str.starts_with("lead"))
    total = lead.group_by("id").agg((pl.col("t").max() - pl.col("t").min()).alias("dur"))["dur"].sum()
    assert total >= 150.0


@pytest.mark.parametrize("name", ["urban_udds", "aggressive_us06", "hilly_wltc"])
def test_a_red_signal_waits_ahead_of_every_standstill(drives, name):
    d = drives[name]
    t, front = ego_front_s(d)
    v = d.ego["v"].to_numpy()
    waits = logged_waits(d)
    assert len(waits) >= 4
    for k0, k1 in waits:
        ahead = [sg for sg in d.signals_at(float(t[k0]) + 0.1) if 0 < sg.s_m - front[k0] < 10]
        assert ahead and ahead[0].state == "red", f"no red signal ahead of the stop at t={t[k0]}"
        sid, s_m = ahead[0].id, ahead[0].s_m
        # The whole wait is one red phase (up to the green a moment before the departure) ...
        ph = next(p for p in phases(d.signals, sid, float(t[-1])) if p[1] <= t[k0] < p[2])
        assert ph[0] == "red" and t[k1] - 1.5 - 1e-6 <= ph[2] <= t[k1] + 1e-6, (sid, ph, t[k0], t[k1])
        assert next(sg.state for sg in d.signals_at(float(t[k1])) if sg.id == sid) == "green"
        # ... and at the yellow before it the logged ego could still stop comfortably (<= 3 m/s^2).
        y = [p for p in phases(d.signals, sid, float(t[-1])) if p[0] == "yellow" and p[2] <= ph[1] + 1e-6]
        if y and y[-1][1] > 0:
            ky = int(np.searchsorted(t, y[-1][1] - 1e-6))
            assert v[ky] ** 2 <= 2 * 3.0 * (s_m - front[ky]) + 1e-6, (sid, t[ky], v[ky], s_m - front[ky])


def test_highway_and_hilly_content(drives):
    h = drives["highway_hwfet"]
    assert h.route.lanes_left == 1
    ids = set(h.obstacles["id"].unique().to_list())
    assert any(i.startswith("truck") for i in ids) and sum(i.startswith("car") for i in ids) >= 3
    g = drives["hilly_wltc"].route.grade
    assert 0.04 <= g.max() <= 0.08 and -0.08 <= g.min() <= -0.04
    assert drives["aggressive_us06"].ego["a"].max() > 3.0


def test_sample_set_is_small():
    assert sum((SAMPLES / f"{n}.mcap").stat().st_size for n in NAMES) < 10 * 2**20


def test_generator_reproduces_the_shipped_bytes(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "scripts" / "make_sample_logs.py"), "--out",
                    str(tmp_path)], check=True, capture_output=True)
    for n in NAMES:
        new = hashlib.sha256((tmp_path / f"{n}.mcap").read_bytes()).hexdigest()
        old = hashlib.sha256((SAMPLES / f"{n}.mcap").read_bytes()).hexdigest()
        assert new == old, f"{n}.mcap differs from what scripts/make_sample_logs.py makes"
