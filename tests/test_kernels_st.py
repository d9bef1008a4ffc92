"""The ST graph's compiled steps against their numpy references, bit for bit:

- `planner.kernels.st_maybe_near` (the cheap obstacle reject for all obstacles at once), also
  against the numpy code `planner.st_graph._maybe_near` ran before it was compiled;
- `planner.kernels.st_path_geom.arc_length` (the path's arc length), and `PathGeom` built and
  interpolated with the kernels on and off;
- `planner.obstacle_tracks.ObstacleTracker.update` (time-backwards check from the latest sample
  time instead of a scan of every track) against the scan it replaced, written out here.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from conftest import same_bits as _same

from planner import kernels
from planner.kernels import probe_distance, st_maybe_near, st_path_geom
from planner.obstacle_tracks import ObstacleTracker, slope
from planner.st_graph import PathGeom
from planner.types import Obstacle


@pytest.fixture
def kernels_on():
    previous = kernels.set_enabled(True)
    yield
    kernels.set_enabled(previous)


# ---- st_maybe_near ------------------------------------------------------------------------
def _maybe_near_before(obstacles, gx, gy, t, half_w, margin, static_speed):
    """`planner.st_graph._maybe_near` as it was before the kernel (numpy, per-attribute arrays)."""
    n = len(obstacles)
    ox = np.array([o.x for o in obstacles], float)
    oy = np.array([o.y for o in obstacles], float)
    v = np.array([o.v for o in obstacles], float)
    yaw = np.array([o.yaw for o in obstacles], float)
    moving = (np.abs(v) >= static_speed) & np.array([o.kind != "static" for o in obstacles])
    reach = 0.5 * np.hypot([o.length for o in obstacles], [o.width for o in obstacles]) + half_w + margin
    vx = np.where(moving, v * np.cos(yaw), 0.0)
    vy = np.where(moving, v * np.sin(yaw), 0.0)
    tp = np.array([t[0], t[len(t) // 2], t[-1]])
    px = ox[:, None] + vx[:, None] * tp[None, :]
    py = oy[:, None] + vy[:, None] * tp[None, :]
    span = 0.5 * np.hypot(px[:, 2] - px[:, 0], py[:, 2] - py[:, 0])
    dmin = probe_distance.min_sq_distance_reference(px.reshape(-1), py.reshape(-1), gx, gy).reshape(n, 3).min(axis=1)
    return ~(np.sqrt(dmin) > reach + span + 2.0 + 1e-6)


def _random_obstacles(rng, n, bad=False):
    kinds = ["vehicle", "pedestrian", "cyclist", "static"]
    obs = []
    for i in range(n):
        x, y = rng.uniform(-30, 330), rng.uniform(-40, 40)
        v = float(rng.choice([0.0, 0.05, rng.uniform(-3, 25)]))
        if bad and rng.random() < 0.3:
            x = float(rng.choice([np.nan, np.inf, -np.inf]))
        if bad and rng.random() < 0.2:
            v = float(rng.choice([np.nan, np.inf]))
        obs.append(Obstacle(f"o{i}", str(rng.choice(kinds)), x, y, rng.uniform(-np.pi, np.pi), v,
                            rng.uniform(0.5, 12), rng.uniform(0.5, 3)))
    return obs


def _kernel_args(obstacles, t, half_w, margin, static_speed, gx, gy):
    obs = np.array([(o.x, o.y, o.v, o.yaw, o.length, o.width) for o in obstacles], float).reshape(-1, 6)
    yaw = np.ascontiguousarray(obs[:, 3])
    not_static = np.array([o.kind != "static" for o in obstacles], bool)
    tp = np.array([t[0], t[len(t) // 2], t[-1]])
    return obs, np.cos(yaw), np.sin(yaw), not_static, static_speed, tp, half_w, margin, gx, gy


@pytest.mark.filterwarnings("ignore:invalid value encountered")
@pytest.mark.parametrize("seed", range(6))
def test_maybe_near_compiled_equals_reference_and_the_code_before(seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(2, 400))
    gx, gy = np.cumsum(rng.normal(1.0, 0.3, m)), np.cumsum(rng.normal(0.0, 0.3, m))
    t = np.arange(81) * 0.1
    for n in (0, 1, 3, 13, 40):
        obstacles = _random_obstacles(rng, n, bad=seed >= 3)
        args = _kernel_args(obstacles, t, 0.95, float(rng.uniform(0.3, 2.0)), 0.3, gx, gy)
        ref = st_maybe_near.maybe_near_reference(*args)
        assert _same(st_maybe_near._maybe_near_compiled(*args), ref)
        if n:
            assert _same(ref, _maybe_near_before(obstacles, gx, gy, t, *args[6:8], 0.3))


def test_maybe_near_nan_path_keeps_every_obstacle(kernels_on):
    """A NaN path point makes every distance unknown: nothing may be rejected (as numpy's min)."""
    gx, gy = np.array([0.0, np.nan, 2.0]), np.zeros(3)
    obstacles = [Obstacle("far", "vehicle", 500.0, 500.0, 0.0, 0.0, 4.0, 2.0)] * 3
    args = _kernel_args(obstacles, np.arange(5.0), 1.0, 0.5, 0.3, gx, gy)
    assert st_maybe_near.maybe_near(*args).tolist() == [True, True, True]


def test_maybe_near_hand_computed_threshold(kernels_on):
    """A parked 3 x 4 box (reach 0.5 * 5 + 1 + 0.5 = 4 m, no motion) beside a path along the x
    axis: kept up to 4 + 2 + 1e-6 m away, rejected beyond."""
    gx, gy = np.arange(0.0, 50.0, 1.0), np.zeros(50)
    t = np.arange(0.0, 8.1, 0.1)
    near = Obstacle("near", "static", 10.0, 6.0, 0.3, 5.0, 3.0, 4.0)  # static kind: speed ignored
    far = Obstacle("far", "vehicle", 10.0, 6.01, 0.0, 0.0, 3.0, 4.0)
    mover = Obstacle("mover", "vehicle", 10.0, 30.0, -np.pi / 2, 5.0, 3.0, 4.0)  # reaches the path
    args = _kernel_args([near, far, mover], t, 1.0, 0.5, 0.3, gx, gy)
    assert st_maybe_near.maybe_near(*args).tolist() == [True, False, True]
    kernels.set_enabled(False)
    assert st_maybe_near.maybe_near(*args).tolist() == [True, False, True]


# ---- st_path_geom -------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(4))
def test_arc_length_compiled_equals_reference(seed):
    rng = np.random.default_rng(seed)
    for m in (0, 1, 2, 7, 300):
        x, y = np.cumsum(rng.normal(0.5, 1.0, m)), np.cumsum(rng.normal(0.0, 1.0, m))
        if seed >= 2 and m > 3:
            x[m // 2] = np.nan
        assert _same(st_path_geom._arc_length_compiled(x, y), st_path_geom.arc_length_reference(x, y))


def test_arc_length_hand_computed(kernels_on):
    x, y = np.array([0.0, 3.0, 3.0]), np.array([0.0, 4.0, 10.0])
    assert st_path_geom.arc_length(x, y).tolist() == [0.0, 5.0, 11.0]


def _random_path(rng, m, wrap=False):
    step = rng.uniform(0.2, 1.5, m)
    gd = np.cumsum(step) - rng.uniform(0, 20)
    yaw = np.cumsum(rng.normal(0.0, 0.05, m)) + rng.uniform(-3.1, 3.1)
    if wrap:
        yaw = (yaw + np.pi) % (2 * np.pi) - np.pi  # steps of ~2 pi where it wraps
        yaw[m // 2] = yaw[m // 2 - 1] + 3.5
    x, y = np.cumsum(np.cos(yaw) * step), np.cumsum(np.sin(yaw) * step)
    return gd, 100.0 + gd, rng.normal(0, 0.5, m), x, y, rng.normal(0, 0.02, m), yaw


@pytest.mark.parametrize("seed", range(4))
def test_path_geom_interp_same_with_kernels_on_and_off(seed):
    rng = np.random.default_rng(seed)
    gd, s, l, x, y, kappa, yaw = _random_path(rng, 200, wrap=seed == 3)
    geom = PathGeom.from_arrays(s, l, x, y, yaw, kappa, (float(x[40]) + 0.3, float(y[40]) - 0.2))
    d = np.linspace(geom.d[0] - 3.0, geom.d[-1] + 3.0, 81)
    previous = kernels.set_enabled(True)
    try:
        on = (geom.d, geom.interp(d))
        kernels.set_enabled(False)
        off_geom = PathGeom.from_arrays(s, l, x, y, yaw, kappa, (float(x[40]) + 0.3, float(y[40]) - 0.2))
        off = (off_geom.d, off_geom.interp(d))
    finally:
        kernels.set_enabled(previous)
    assert _same(on[0], off[0])
    assert list(on[1]) == list(off[1]) == ["s", "l", "x", "y", "kappa", "yaw"]
    for k in on[1]:
        assert _same(on[1][k], off[1][k]), k


# ---- ObstacleTracker ----------------------------------------------------------------------
class _TrackerBefore(ObstacleTracker):
    """`ObstacleTracker.update` as it was before (a scan of every track for time going back)."""

    def update(self, t, obstacles):
        t = float(t)
        for h in self._hist.values():
            if h and t < h[-1][0]:
                self._hist.clear()
                self._last_xy.clear()
                break
        out = {}
        for o in obstacles:
            last = self._last_xy.get(o.id)
            if last is not None and t > last[0]:
                dx, dy = o.x - last[1], o.y - last[2]
                jump = 10.0 + 2.0 * abs(float(o.v)) * (t - last[0])
                if abs(dx) + abs(dy) >= 0.99 * jump and np.hypot(dx, dy) > jump:
                    self._hist.pop(o.id, None)
            self._last_xy[o.id] = (t, float(o.x), float(o.y))
            h = self._hist.setdefault(o.id, deque())
            if h and abs(h[-1][0] - t) < 1e-9:
                h.pop()
            h.append((t, float(o.v)))
            while h and h[0][0] < t - self.window_s - 1e-9:
                h.popleft()
            if len(h) >= 2 and h[-1][0] - h[0][0] >= self.min_span_s - 1e-9:
                out[o.id] = max(slope(h), -self.max_decel_mps2)
        for k in [k for k, h in self._hist.items() if h[-1][0] < t - self.forget_s]:
            del self._hist[k]
            self._last_xy.pop(k, None)
        return out


@pytest.mark.parametrize("seed", range(5))
def test_tracker_equals_the_scan_it_replaced(seed):
    """Dropouts, ids reused far away, repeated times, time going backwards (a new replay), gaps
    longer than the forget time and (seed 4) NaN times: the same estimates every update."""
    rng = np.random.default_rng(seed)
    new, old = ObstacleTracker(), _TrackerBefore()
    t = 0.0
    state = {f"o{i}": [rng.uniform(0, 100), rng.uniform(-5, 5), rng.uniform(0, 20)] for i in range(8)}
    for _ in range(600):
        r = rng.random()
        if r < 0.03:
            t -= rng.uniform(0.0, 5.0)
        elif r < 0.06:
            t += rng.uniform(1.0, 3.0)
        elif r > 0.05 or seed != 4:
            t += float(rng.choice([0.0, 0.1, 0.125]))
        tt = np.nan if (seed == 4 and rng.random() < 0.05) else t
        obs = []
        for k, (x, y, v) in state.items():
            if rng.random() < 0.15:
                continue  # a dropout
            if rng.random() < 0.01:
                state[k][0] += 300.0  # the id reused by another object
            state[k][2] = max(v + rng.normal(0, 0.4), 0.0)
            state[k][0] += 0.1 * state[k][2]
            obs.append(Obstacle(k, "vehicle", state[k][0], y, 0.0, state[k][2], 4.5, 1.8))
        if rng.random() < 0.05:
            obs = []
        # repr: exact (shortest round-trip floats) and NaN-equal
        assert repr(new.update(tt, obs)) == repr(old.update(tt, obs))
        assert repr(new._hist) == repr(old._hist) and repr(new._last_xy) == repr(old._last_xy)


def test_tracker_restarts_when_time_goes_back():
    """A later snapshot's history must not leak into a replay started again at t = 0."""
    tr = ObstacleTracker()
    for k in range(3):
        tr.update(10.0 + 0.1 * k, [Obstacle("lead", "vehicle", float(k), 0.0, 0.0, 10.0 - k, 4.5, 1.8)])
    assert tr.update(0.0, [Obstacle("lead", "vehicle", 0.0, 0.0, 0.0, 5.0, 4.5, 1.8)]) == {}
    out = tr.update(0.1, [Obstacle("lead", "vehicle", 0.5, 0.0, 0.0, 5.2, 4.5, 1.8)])
    assert out["lead"] == pytest.approx(2.0, abs=1e-9)
