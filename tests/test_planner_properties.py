"""Property tests (hypothesis, derandomized) over random obstacle fields and initial states."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.pipeline import make_planner
from planner.route import Route
from planner.types import EgoState, Obstacle, PlanningRequest, Signal
from planner.vehicle import load_vehicle

VEH = load_vehicle()
ROUTE = Route(centerline=np.column_stack([np.linspace(0, 2000, 201), np.zeros(201)]), lanes_left=1,
              speed_limit_mps=np.array([15.0]))
PLANNERS = {n: make_planner(n, VEH) for n in ("ehmpp", "baseline")}
SETTINGS = settings(max_examples=25, derandomize=True, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

obstacle = st.builds(
    lambda kind, dx, l, yaw, v: Obstacle(f"o{dx:.0f}_{l:.1f}", kind, 100.0 + dx, l, yaw,
                                         0.0 if kind == "static" else v, 4.5, 1.8),
    st.sampled_from(["static", "vehicle"]), st.floats(-20, 120), st.floats(-6, 6),
    st.floats(-np.pi, np.pi), st.floats(0, 15))
state = st.tuples(st.floats(0, 20), st.floats(-8, 5), st.floats(-1.0, 1.0))


def _check_trajectory(tr) -> None:
    assert len(tr.t) == 81
    for arr in (tr.t, tr.s, tr.l, tr.x, tr.y, tr.yaw, tr.kappa, tr.v, tr.a, tr.jerk):
        assert arr.shape == (81,) and np.all(np.isfinite(arr))
    assert tr.v.min() >= -1e-6
    assert np.all(np.diff(tr.s) >= -1e-9)
    assert tr.a.min() >= -VEH.max_decel_mps2 - 1e-3 and tr.a.max() <= VEH.max_accel_mps2 + 1e-3
    d = tr.diagnostics
    assert "total" in d.stage_ms and d.fallback_rung is not None


@SETTINGS
@given(st.sampled_from(["ehmpp", "baseline"]), state, st.lists(obstacle, max_size=6),
       st.sampled_from(["none", "red", "yellow", "green"]), st.floats(5, 150))
def test_always_returns_a_finite_feasible_trajectory(name, st0, obs, sig, s_sig) -> None:
    v, a, l = st0
    sigs = [] if sig == "none" else [Signal("tl", 100.0 + s_sig, sig)]
    tr = PLANNERS[name].plan(PlanningRequest(EgoState(100.0, l, 0.0, v, a), ROUTE, obs, sigs, 0.0, 100.0))
    _check_trajectory(tr)


def _overlaps(tr, o: Obstacle) -> bool:
    """Ego box (centre on the plan) vs the obstacle's constant-velocity box, at every knot."""
    tau = tr.t - tr.t[0]
    ox = o.x + o.v * np.cos(o.yaw) * tau
    oy = o.y + o.v * np.sin(o.yaw) * tau
    # Conservative circle test around both boxes' half-diagonals would be too strict; use SAT on
    # oriented boxes via corner projection on the four axes.
    def corners(cx, cy, yaw, ln, wd):
        c, s = np.cos(yaw), np.sin(yaw)
        dx = np.array([1, 1, -1, -1]) * ln / 2
        dy = np.array([1, -1, -1, 1]) * wd / 2
        return (cx[:, None] + c[:, None] * dx - s[:, None] * dy, cy[:, None] + s[:, None] * dx + c[:, None] * dy)
    ex, ey = corners(tr.x, tr.y, tr.yaw, VEH.length_m, VEH.width_m)
    px, py = corners(ox, oy, np.full(81, o.yaw), o.length, o.width)
    sep = np.zeros(81, bool)
    for yaw in (tr.yaw, np.full(81, o.yaw)):
        for ang in (yaw, yaw + np.pi / 2):
            ax, ay = np.cos(ang)[:, None], np.sin(ang)[:, None]
            pe, pp = ex * ax + ey * ay, px * ax + py * ay
            sep |= (pe.max(1) < pp.min(1)) | (pp.max(1) < pe.min(1))
    return bool(np.any(~sep))


@SETTINGS
@given(st.sampled_from(["ehmpp", "baseline"]), st.floats(0, 15),
       st.lists(st.tuples(st.floats(20, 120), st.floats(3.2, 6.0)), max_size=5),
       st.lists(st.tuples(st.floats(30, 120), st.floats(0, 12)), max_size=2))
def test_no_overlap_when_ego_lane_is_free_or_stopping_possible(name, v0, side, ahead) -> None:
    """Obstacles parked in the other lane (left of the ego lane, never touching it) and leads
    moving along the ego lane far enough ahead to stop behind: a collision-free plan exists
    (stay in lane, follow or stop), so the plan must never overlap any predicted obstacle."""
    obs = [Obstacle(f"p{i}", "static", 100.0 + dx, l, 0.0, 0.0, 4.5, 1.8) for i, (dx, l) in enumerate(side)]
    v_need = v0 * v0 / (2 * 3.0)
    obs += [Obstacle(f"lead{i}", "vehicle", 100.0 + max(dx, v_need + 15.0), 0.0, 0.0, vl, 4.5, 1.8)
            for i, (dx, vl) in enumerate(ahead)]
    tr = PLANNERS[name].plan(PlanningRequest(EgoState(100.0, 0.0, 0.0, v0, 0.0), ROUTE, obs, [], 0.0, 100.0))
    _check_trajectory(tr)
    for o in obs:
        assert not _overlaps(tr, o), (o, tr.diagnostics.st_decisions, tr.diagnostics.fallback_reason)
