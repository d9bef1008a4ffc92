"""One footprint geometry for gap, clearance and collision (planner.footprint, replay.sim.results)
and the safety metrics built on it (metrics.safety)."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest

from metrics.safety import safety
from planner.footprint import box_corners, box_distance, boxes_overlap
from planner.route import Route
from planner.vehicle import load_vehicle
from replay.sim.results import ObstacleTrack, interaction

VEH = load_vehicle()


def test_box_distance_hand_computed() -> None:
    # axis-aligned 4 x 2 boxes: 1 m apart end to end, 1 m apart side by side
    assert box_distance(0, 0, 0, 4, 2, 5, 0, 0, 4, 2) == pytest.approx(1.0)
    assert box_distance(0, 0, 0, 4, 2, 0, 3, 0, 4, 2) == pytest.approx(1.0)
    # corner to corner: offsets (5, 3) -> gap (1, 1) -> sqrt(2)
    assert box_distance(0, 0, 0, 4, 2, 5, 3, 0, 4, 2) == pytest.approx(math.sqrt(2))
    # a 2 x 2 box rotated 45 deg at (3, 3): its edge x + y = 3 + 3 - sqrt(2)... from corner (1, 1)
    d = box_distance(0, 0, 0, 2, 2, 3, 3, math.pi / 4, 2, 2)
    assert d == pytest.approx((6 - math.sqrt(2) - 2) / math.sqrt(2))
    # symmetric in its arguments
    assert box_distance(3, 3, math.pi / 4, 2, 2, 0, 0, 0, 2, 2) == pytest.approx(d)


def test_distance_zero_exactly_where_boxes_overlap() -> None:
    rng = np.random.default_rng(5)
    n = 4000
    bx, by = rng.uniform(-6, 6, n), rng.uniform(-4, 4, n)
    byaw = rng.uniform(-np.pi, np.pi, n)
    d = box_distance(0.0, 0.0, 0.3, 4.5, 1.8, bx, by, byaw, 4.6, 1.85)
    ov = boxes_overlap(0.0, 0.0, 0.3, 4.5, 1.8, bx, by, byaw, 4.6, 1.85)
    assert np.all((d == 0.0) == ov)
    assert ov.any() and (~ov).any()
    # against brute force: the distance between densely sampled outlines is never below it
    for i in np.flatnonzero(~ov)[:40]:
        pa = _outline(0.0, 0.0, 0.3, 4.5, 1.8)
        pb = _outline(bx[i], by[i], byaw[i], 4.6, 1.85)
        brute = np.hypot(pa[:, None, 0] - pb[None, :, 0], pa[:, None, 1] - pb[None, :, 1]).min()
        assert d[i] <= brute + 1e-9 and brute - d[i] < 0.02


def _outline(x, y, yaw, length, width, n=200):
    c = box_corners(x, y, yaw, length, width)
    return np.concatenate([np.linspace(c[k], c[(k + 1) % 4], n) for k in range(4)])


def _track(rows: list[tuple[float, float, float, float, float, float]]) -> ObstacleTrack:
    a = np.array(rows, float)
    return ObstacleTrack(x=a[:, 0], y=a[:, 1], yaw=a[:, 2], v=a[:, 3], length=a[:, 4], width=a[:, 5],
                         first_t=np.full(len(rows), -10.0), starts=np.array([0, len(rows)]))


def test_gap_never_negative_without_a_contact() -> None:
    """An ego yawed across its lane beside a car whose along-route extent overlaps its own: the
    old along-route gap was negative (-0.8 m in the issue) while the boxes do not touch."""
    route = Route(centerline=np.array([[0.0, 0.0], [200.0, 0.0]]), speed_limit_mps=np.array([20.0]),
                  grade_s=np.array([0.0]), grade=np.array([0.0]), lanes_left=1)
    # ego at (100, 0) yawed 0.4 rad to the right (swerving); the car 4 m ahead, 1.6 m to the left:
    # along the route their extents overlap by 0.55 m, but the footprints are about 0.4 m apart
    track = _track([(104.0, 1.6, 0.0, 0.0, 4.6, 1.85)])
    t = np.array([0.0])
    gap, ttc, coll, fault, clear = interaction(track, np.array([0.0]), route, t, np.array([100.0]),
                                               np.array([0.0]), np.array([100.0]), np.array([0.0]),
                                               np.array([-0.4]), np.array([10.0]), VEH)
    d = float(box_distance(100.0, 0.0, -0.4, VEH.length_m, VEH.width_m, 104.0, 1.6, 0.0, 4.6, 1.85))
    assert not coll[0] and d > 0.3
    assert 104.0 - 100.0 - 0.5 * VEH.length_m - 0.5 * 4.6 < 0  # what the old along-route gap said
    assert gap[0] == pytest.approx(d) and clear[0] == pytest.approx(d)
    assert gap[0] >= 0.0
    # touching: contact, clearance 0, gap <= 0
    track = _track([(100.0 + 0.5 * (VEH.length_m + 4.6) - 0.2, 0.0, 0.0, 0.0, 4.6, 1.85)])
    gap, ttc, coll, fault, clear = interaction(track, np.array([0.0]), route, t, np.array([100.0]),
                                               np.array([0.0]), np.array([100.0]), np.array([0.0]),
                                               np.array([0.0]), np.array([10.0]), VEH)
    assert coll[0] and clear[0] == 0.0 and gap[0] == pytest.approx(-0.2)


def _table(v, ttc, clear, rung, gap=None) -> pl.DataFrame:
    n = len(v)
    return pl.DataFrame({"driver": ["ehmpp"] * n, "tick": np.arange(n), "t": 0.1 * np.arange(n), "v": np.asarray(v, float),
                         "ttc_s": ttc, "clearance_m": clear, "gap_m": gap if gap is not None else clear,
                         "collision": np.zeros(n, bool), "collision_at_fault": np.zeros(n, bool),
                         "red_violation": np.zeros(n, bool), "fallback_rung": np.asarray(rung, np.int64)})


def test_near_misses_and_emergency_brakes_counted() -> None:
    nan = float("nan")
    v = [10, 10, 10, 10, 0.2, 10, 10, 10]
    ttc = [5.0, 0.8, 0.9, 5.0, 0.1, nan, 5.0, 5.0]  # ticks 1, 2 (tick 4: standing still)
    clear = [2.0, 2.0, 2.0, 0.25, 0.1, 2.0, 0.2, 2.0]  # ticks 3, 6
    rung = [0, 3, 3, 0, 0, 3, 2, 3]  # emergency events: ticks 1-2, 5, 7
    df = _table(v, ttc, clear, rung).with_columns(pl.col("ttc_s").fill_nan(None))
    s = safety(df)["ehmpp"]
    assert s["near_misses"] == 4
    assert s["emergency_brakes"] == 3
    assert s["min_clearance_m"] == pytest.approx(0.1)
    assert s["min_ttc_s"] == pytest.approx(0.1)


def test_safety_reads_a_table_saved_before_the_clearance_column() -> None:
    df = _table([10, 10], [5.0, 0.5], [1.0, 1.0], [0, 0]).drop("clearance_m")
    s = safety(df)["ehmpp"]
    assert s["min_clearance_m"] is None and s["near_misses"] == 1
