"""The wider stress kinds (replay.logs.scenarios: other speeds, lanes, rates, sizes), the
responsibility rule (replay.sim.responsibility), traffic in the other lanes for the path stage
(planner.lane_traffic) and braking at once in the closed-form emergency stop (planner.fallback)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from jobs.replay_job import ReplayOptions, run_replay
from planner.errors import UserError
from planner.fallback import closed_form_stop
from planner.lane_traffic import traffic_ghosts
from planner.reference_line import ReferenceLine
from planner.route import Route
from planner.types import Obstacle
from planner.vehicle import load_vehicle
from replay.logs import read_drive, validate_log
from replay.logs.scenarios import CHOICES, RANGES, WIDE_KINDS, draw, make_scenario, scenario_path
from replay.sim.responsibility import entry_unavoidable

VEH = load_vehicle()
WIDE = list(WIDE_KINDS)
ROOT = Path(__file__).resolve().parents[1]


def test_wide_kinds_draw_within_ranges_and_choices_and_overrides() -> None:
    assert set(WIDE) == {"lead-brake", "cut-in-close", "cut-in-alongside", "pedestrian-wide",
                         "stalled-blocked", "cyclist-overtaken"}
    for kind in WIDE:
        seen = [draw(kind, s) for s in range(40)]
        for name, (lo, hi) in RANGES[kind].items():
            vals = np.array([p[name] for p in seen])
            assert vals.min() >= lo - 1e-9 and vals.max() <= hi + 1e-9
        for name, values in CHOICES[kind].items():
            assert {p[name] for p in seen} == set(values), (kind, name)  # every choice drawn in 40 seeds
    p = draw("hard-brake", 3, {"gap_m": 30.0, "decel_mps2": 8.0, "free_lane": 0.0})
    assert p["gap_m"] == 30.0 and p["decel_mps2"] == 8.0 and p["free_lane"] == 0.0
    assert p["brake_at_s"] == draw("hard-brake", 3)["brake_at_s"]  # the rest as drawn
    with pytest.raises(UserError, match="no parameter 'gapx'"):
        draw("hard-brake", 3, {"gapx": 1.0})


def test_road_parameters_reach_the_log(tmp_path) -> None:
    log = make_scenario("stalled-blocked", tmp_path / "a.mcap", 0, {"free_lane": -1.0, "rate_hz": 20.0,
                                                                     "v0_mps": 12.3})
    assert validate_log(log.path) == []
    d = read_drive(log.path)
    assert (d.route.lanes_left, d.route.lanes_right) == (0, 1)
    assert d.route.speed_limit_at(np.array([10.0]))[0] == pytest.approx(13.0)  # v0 rounded up
    t = np.asarray(d.obstacle_times, float)
    assert np.allclose(np.diff(t), 0.05)
    obs = d.obstacles
    traffic = obs.filter(obs["id"].str.starts_with("car-"))
    assert traffic.height > 0 and np.allclose(traffic["y"].to_numpy(), -3.5)  # the right lane
    # ids are reused (a pool recycled as cars leave the view), never twice in one snapshot
    assert traffic["id"].n_unique() < 20
    for _, snap in obs.group_by("t"):
        assert snap["id"].n_unique() == snap.height
    assert make_scenario("stalled-blocked", tmp_path / "b.mcap", 0, {"free_lane": -1.0, "rate_hz": 20.0,
                                                                      "v0_mps": 12.3}).path.read_bytes() \
        == log.path.read_bytes()


def test_pedestrian_from_the_left_kerb_crosses_right(tmp_path) -> None:
    log = make_scenario("pedestrian-wide", tmp_path / "p.mcap", 0, {"from_left": 1.0, "free_lane": 1.0})
    ped = read_drive(log.path).obstacles.sort("t")
    y = ped["y"].to_numpy()
    assert y[0] == pytest.approx(3.5 * 1.5 + 0.8, abs=0.25) and np.all(np.diff(y) <= 1e-9)
    assert ped["yaw"][0] == pytest.approx(-np.pi / 2)


def test_closed_form_stop_brakes_at_once_in_an_emergency() -> None:
    _, _, a, _ = closed_form_stop(20.0, 0.0, 40, 0.1, 7.0, jerk=8.0)
    assert a[0] == 0.0 and a[1] == pytest.approx(-0.8)  # ramped in
    s, v, a, _ = closed_form_stop(20.0, 0.0, 40, 0.1, 7.0, jerk=8.0, at_once=True)
    assert a[0] == -7.0 and v[1] == pytest.approx(19.3)
    assert s[-1] == pytest.approx(20.0 ** 2 / 14.0, abs=0.05)


def _straight_ref() -> ReferenceLine:
    return ReferenceLine.for_route(Route(centerline=np.array([[0.0, 0.0], [1000.0, 0.0]]),
                                         speed_limit_mps=np.array([20.0]), lanes_left=1))


def test_traffic_ghosts_block_the_free_lane_where_a_car_from_behind_passes() -> None:
    ref = _straight_ref()
    car = Obstacle("c", "vehicle", 80.0, 3.5, 0.0, 25.0, 4.6, 1.85)  # 20 m behind, 10 m/s faster
    ghosts = traffic_ghosts(ref, [car], 100.0, 15.0, 4.5, 3.5, 3.0, 0.3)
    assert ghosts and all(g.kind == "static" and g.y == pytest.approx(3.5) for g in ghosts)
    lo = min(g.x - g.length / 2 for g in ghosts)
    hi = max(g.x + g.length / 2 for g in ghosts)
    # at 15 m/s the car (25 m/s) draws level 2 s on, 130 m: the lane is blocked around there
    assert lo < 130.0 < hi and lo > 100.0
    # in the ego lane (a lead: followed by the speed stage), changing lanes, or parked: nothing
    lead = Obstacle("l", "vehicle", 140.0, 0.0, 0.0, 15.0, 4.6, 1.85)
    cutting = Obstacle("k", "vehicle", 120.0, 3.0, -0.3, 15.0, 4.6, 1.85)
    parked = Obstacle("p", "static", 150.0, 3.5, 0.0, 0.0, 4.6, 1.85)
    assert traffic_ghosts(ref, [lead, cutting, parked], 100.0, 15.0, 4.5, 3.5, 3.0, 0.3) == []


def test_responsibility_rule() -> None:
    n = 20
    t = np.arange(n) * 0.1
    # a stopped car in the lane from its first perception 25 m ahead at 20 m/s: inside the
    # stopping distance (28.6 m + 2 m), unavoidable; from 60 m, the planner's
    un, _ = entry_unavoidable(np.zeros(1), np.zeros(1), np.zeros(1), np.full(1, 20.0), np.full(1, 29.55),
                              np.zeros(1), np.zeros(1), np.zeros(1), np.full(1, 4.6), np.full(1, 1.85), 4.5, 1.8, 7.0)
    assert un
    un, _ = entry_unavoidable(np.zeros(1), np.zeros(1), np.zeros(1), np.full(1, 20.0), np.full(1, 64.55),
                              np.zeros(1), np.zeros(1), np.zeros(1), np.full(1, 4.6), np.full(1, 1.85), 4.5, 1.8, 7.0)
    assert not un
    # a car beside the ego moving into its lane: unavoidable; the ego moving into a car beside it: not
    ex = 20.0 * t
    car_y = np.linspace(3.5, 1.5, n)
    un, k = entry_unavoidable(ex, np.zeros(n), np.zeros(n), np.full(n, 20.0), ex + 1.0, car_y, np.zeros(n),
                              np.full(n, 20.0), np.full(n, 4.6), np.full(n, 1.85), 4.5, 1.8, 7.0, t=t)
    assert un and 0 < k < n
    un, _ = entry_unavoidable(ex, 3.5 - car_y, np.zeros(n), np.full(n, 20.0), ex + 1.0, np.full(n, 3.5),
                              np.zeros(n), np.full(n, 20.0), np.full(n, 4.6), np.full(n, 1.85), 4.5, 1.8, 7.0, t=t)
    assert not un


def _replay(tmp_path, kind, seed, overrides=None):
    path = make_scenario(kind, scenario_path(tmp_path, kind, seed), seed, overrides).path
    return read_drive(path), run_replay(path, ReplayOptions(workers=1, keep_plans="none"))


def test_stalled_car_with_traffic_in_the_free_lane_stop_not_swerve(tmp_path) -> None:
    _, run = _replay(tmp_path, "stalled-blocked", 100)  # free lane right, 21 m/s traffic, 10 % dropouts
    df = run.result.table
    for d in ("ehmpp", "baseline"):
        s = run.metrics["drivers"][d]["safety"]
        assert s["collision_events"] == 0 and s["min_gap_m"] >= 0.0, (d, s)
        part = df.filter(df["driver"] == d)
        assert part["y"].abs().max() < 0.5  # never into the lane with traffic
        assert part["v"].to_numpy()[-50:].max() < 1.0  # stopped behind the stalled car


def test_unavoidable_pedestrian_is_classed_so_and_braked_for_at_once(tmp_path) -> None:
    # a pedestrian stepping out 20 m ahead at 20 m/s (stopping distance 28.6 m): contact cannot
    # be avoided by braking; it is counted as recorded traffic's, and braking is at max at once
    _, run = _replay(tmp_path, "pedestrian-wide", 1, {"appear_m": 12.0, "walk_mps": 2.5, "v0_mps": 20.0,
                                                      "stop_prob": 1.0})
    df = run.result.table
    for d in ("ehmpp", "baseline"):
        s = run.metrics["drivers"][d]["safety"]
        assert s["collisions"] == 0, (d, s)
        part = df.filter(df["driver"] == d)
        em = part.filter(part["fallback_rung"] == 3)
        assert em.height > 0 and em["a"].to_numpy()[0] <= -0.9 * VEH.max_decel_mps2


def test_tracker_starts_a_new_track_when_an_id_is_reused() -> None:
    from planner.obstacle_tracks import ObstacleTracker

    tr = ObstacleTracker()
    car = lambda x, v: Obstacle("car-1", "vehicle", x, 3.5, 0.0, v, 4.6, 1.85)  # noqa: E731
    for k in range(3):
        est = tr.update(0.1 * k, [car(100.0 + 20.0 * 0.1 * k, 20.0 - 0.5 * k)])
    assert est["car-1"] == pytest.approx(-5.0)
    # the same id, 80 m away and slower, is another car: no acceleration from the two speeds
    assert "car-1" not in tr.update(0.3, [car(20.0, 10.0)])
    assert tr.update(0.4, [car(21.0, 10.0)])["car-1"] == pytest.approx(0.0)


def _stress_check():
    spec = importlib.util.spec_from_file_location("stress_check", ROOT / "scripts" / "stress_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("kind", WIDE)
def test_wide_kind_meets_the_bar_with_unavoidable_events_apart(tmp_path, kind) -> None:
    """scripts/stress_check.py's own check (outlines sampled every 2 cm from the results' poses
    and the log's obstacles) on one seed of each wider kind, both planners: no contact or
    clearance shortfall that the responsibility rule does not class unavoidable, no late
    braking, min gap never negative without a contact."""
    for row in _stress_check().check_one((kind, 7, str(tmp_path))):
        assert row["ok"], row
        assert row["collisions"] == 0 and not row["gap_bad"]


def test_memory_holds_an_obstacle_missing_from_a_snapshot_briefly() -> None:
    from planner.obstacle_tracks import ObstacleMemory

    mem = ObstacleMemory(0.5)
    stalled = Obstacle("s", "vehicle", 100.0, 0.0, 0.0, 0.0, 4.6, 1.85)
    lead = Obstacle("l", "vehicle", 50.0, 0.0, 0.0, 10.0, 4.6, 1.85)
    out, acc = mem.fill(0.0, [stalled, lead], {"l": -4.0}, 1.5)
    assert len(out) == 2
    out, acc = mem.fill(0.2, [], {}, 1.5)  # both dropped out of one snapshot
    by = {o.id: o for o in out}
    assert by["s"].x == 100.0 and by["s"].v == 0.0
    # the lead moves on at its last speed and braking: 10 * 0.2 - 0.5 * 4 * 0.04
    assert by["l"].x == pytest.approx(50.0 + 2.0 - 0.08) and by["l"].v == pytest.approx(9.2) and acc["l"] == -4.0
    assert mem.fill(0.6, [], {}, 1.5)[0] == []  # gone for longer than hold_s: gone
    off = ObstacleMemory(0.0)
    off.fill(0.0, [stalled], {}, 1.5)
    assert off.fill(0.1, [], {}, 1.5)[0] == []


def test_responsibility_ignores_a_reused_id_jump() -> None:
    # id "x" was a car far ahead (gone), then reused by a car that cuts in beside the ego: the
    # history starts at the jump, so the entry is beside the ego (unavoidable)
    n = 20
    t = np.arange(n) * 0.1
    ex = 20.0 * t
    ox = np.where(t < 0.45, ex + 60.0, ex + 1.0)  # a lead 60 m ahead, then the id is on a car beside
    oy = np.where(t < 0.45, 0.0, 1.5)
    un, k = entry_unavoidable(ex, np.zeros(n), np.zeros(n), np.full(n, 20.0), ox, oy, np.zeros(n),
                              np.full(n, 20.0), np.full(n, 4.6), np.full(n, 1.85), 4.5, 1.8, 7.0, t=t)
    assert un and k == 5
    # read as one object (no jump), the entry would be the lead's, 55 m ahead: the planner's
    un, k = entry_unavoidable(ex, np.zeros(n), np.zeros(n), np.full(n, 20.0), ex + 60.0, np.zeros(n),
                              np.zeros(n), np.full(n, 20.0), np.full(n, 4.6), np.full(n, 1.85), 4.5, 1.8, 7.0, t=t)
    assert not un and k == 0
