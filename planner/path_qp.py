"""Path QP (paper eq. 17): a piecewise-jerk l(s) inside the obstacle-free corridor the DP opened.

Corridor per knot: the road (edges minus half the ego width and ``road_margin_m``), cut by each
static obstacle whose s-range overlaps the ego footprint at that knot (ego length +
``lon_buffer_m``) on the side the DP path passes it (decided once per obstacle from the DP path's
mean l beside it): passing left raises the lower bound to ``l_max + half_width + margin``,
passing right lowers the upper bound. Obstacles the DP path collides with (``blocking_ids``) do not
cut the corridor: the path cannot pass them, the speed planner must stop before them.

Bounds: |l'| <= max_dl; l'' from the steering limit: the path curvature ~ kappa_ref + l'' must stay
within +-max_curvature, so l'' in [-max_curvature - kappa_ref, max_curvature - kappa_ref] (each
side kept at least ``min_ddl_room`` from 0); l''' from the road-wheel rate:
max_road_wheel_rate / wheelbase / max(v, jerk_speed_floor_mps) (1/m^2). If the ego starts
outside its corridor (e.g. already closer to an obstacle or the road edge than the margins),
the bound on that side starts at the ego's l and reaches the nominal bound over at least
``start_recover_m`` (longer if the jerk bound needs it); knot 0 always contains the initial
(l, l', l'').

``relax`` in [0, 1] (the retry ladder's knob): margins to obstacles and road edges scale by
(1 - relax); the l'' and l''' bounds by (1 + 2 relax).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from planner import pj_backends
from planner.path_config import PathConfig
from planner.path_dp import PathDPResult
from planner.piecewise_jerk import PiecewiseJerkProblem, PiecewiseJerkSolution, bound_conflicts, solve_piecewise_jerk
from planner.reference_line import ReferenceLine
from planner.route import Route
from planner.sl_obstacles import SLBoxes

__all__ = ["PathQPResult", "path_corridor", "plan_path_qp"]


@dataclass
class PathQPResult:
    """Output of :func:`plan_path_qp`. When ``ok`` is False, l/dl/ddl are NaN."""

    ok: bool
    status: str  # "solved", a solver status, or "bound_conflict"
    s: np.ndarray
    l: np.ndarray
    dl: np.ndarray
    ddl: np.ndarray
    corridor_lo: np.ndarray
    corridor_hi: np.ndarray
    conflicts: list[str] = field(default_factory=list)  # bound_conflicts() when status is bound_conflict
    decisions: dict[str, str] = field(default_factory=dict)  # obstacle id -> pass_left|pass_right|blocking
    iterations: int = 0
    objective: float = float("nan")
    setup_ms: float = 0.0  # corridor + problem assembly + matrix setup
    solve_ms: float = 0.0
    total_ms: float = 0.0
    relax: float = 0.0
    solution: PiecewiseJerkSolution | None = None


def path_corridor(s: np.ndarray, dp_l: np.ndarray, boxes: SLBoxes, route: Route, *, half_width: float,
                  length: float, config: PathConfig, blocking_ids: list[str] | tuple[str, ...] = (),
                  relax: float = 0.0) -> tuple[np.ndarray, np.ndarray, dict[str, str]]:
    """(lo, hi, decisions): lateral bounds of the ego centre at knots ``s`` around the DP path."""
    keep = 1.0 - float(np.clip(relax, 0.0, 1.0))
    lo = np.full(s.shape, route.right_bound_m + half_width + config.road_margin_m * keep)
    hi = np.full(s.shape, route.left_bound_m - half_width - config.road_margin_m * keep)
    decisions: dict[str, str] = {}
    if len(boxes) == 0:
        return lo, hi, decisions
    static = boxes.static | (np.abs(boxes.v) < config.static_speed_mps)
    margin = half_width + config.qp_obstacle_margin_m * keep
    half = 0.5 * length + config.lon_buffer_m
    over = (boxes.s_min[:, None] < s[None, :] + half) & (boxes.s_max[:, None] > s[None, :] - half)  # (O, N)
    blocking = set(blocking_ids)
    for j, oid in enumerate(boxes.ids):
        if not static[j] or not over[j].any():
            continue
        if oid in blocking:
            decisions[oid] = "blocking"
            continue
        centre = 0.5 * (boxes.l_min[j] + boxes.l_max[j])
        if float(np.mean(dp_l[over[j]])) >= centre:
            decisions[oid] = "pass_left"
            lo[over[j]] = np.maximum(lo[over[j]], boxes.l_max[j] + margin)
        else:
            decisions[oid] = "pass_right"
            hi[over[j]] = np.minimum(hi[over[j]], boxes.l_min[j] - margin)
    return lo, hi, decisions


def plan_path_qp(dp: PathDPResult, start: tuple[float, float, float, float], v: float, route: Route,
                 ref: ReferenceLine, boxes: SLBoxes, *, half_width: float, length: float,
                 max_curvature: float, wheelbase: float, config: PathConfig, relax: float = 0.0,
                 solver: str = pj_backends.DEFAULT) -> PathQPResult:
    """Smooth the DP path with the piecewise-jerk QP over the DP's knots (``dp.s``).

    ``start`` = (s0, l0, l0', l0'') of the ego. Returns ok=False (never raises) when the
    corridor is inconsistent (``conflicts`` lists where) or the solver fails.
    """
    t0 = time.perf_counter()
    relax = float(np.clip(relax, 0.0, 1.0))
    s = dp.s
    n = s.size
    ds = float(s[1] - s[0]) if n > 1 else 1.0
    s0, l0, dl0, ddl0 = (float(x) for x in start)
    lo, hi, decisions = path_corridor(s, dp.l, boxes, route, half_width=half_width, length=length,
                                      config=config, blocking_ids=dp.blocking_ids, relax=relax)
    jerk = config.dddl_bound(v, wheelbase, relax)
    # Start recovery: a bound the ego already violates begins at the ego (plus the drift its
    # initial slope would cause) and moves to nominal along a quintic smoothstep (zero slope and
    # curvature at the start), over a distance long enough for the jerk bound: the smoothstep
    # needs a peak third derivative of 60 h / R^3 for a change h over R.
    for side, sign in ((lo, -1.0), (hi, 1.0)):
        if sign * (l0 - side[0]) <= 0:
            continue
        base = l0 + sign * max(sign * dl0, 0.0) * config.start_recover_m
        h = float(np.abs(side - base).max())
        rec = max(config.start_recover_m, 1.25 * (60.0 * h / jerk) ** (1.0 / 3.0))
        f = np.clip((s - s0) / rec, 0.0, 1.0)
        ramp = base + (side - base) * f ** 3 * (10.0 - 15.0 * f + 6.0 * f * f)
        side[:] = np.minimum(side, ramp) if sign < 0 else np.maximum(side, ramp)
    _, _, _, kappa_ref, _ = ref.evaluate(s)
    kmax = max_curvature * (1.0 + 2.0 * relax)
    ddl_hi = np.maximum(kmax - kappa_ref, config.min_ddl_room)
    ddl_lo = np.minimum(-kmax - kappa_ref, -config.min_ddl_room)
    dl_lo = np.full(n, -config.max_dl)
    dl_hi = np.full(n, config.max_dl)
    dl_lo[0], dl_hi[0] = min(dl_lo[0], dl0), max(dl_hi[0], dl0)
    ddl_lo[0], ddl_hi[0] = min(ddl_lo[0], ddl0), max(ddl_hi[0], ddl0)
    problem = PiecewiseJerkProblem(
        n=n, step=ds, x_init=(l0, dl0, ddl0), x_bounds=(lo, hi), dx_bounds=(dl_lo, dl_hi),
        ddx_bounds=(ddl_lo, ddl_hi), dddx_bounds=(-jerk, jerk),
        w_x=config.qp_w_l * ds, w_dx=config.qp_w_dl * ds, w_ddx=config.qp_w_ddl * ds,
        w_dddx=config.qp_w_dddl * ds, x_ref=dp.l, w_x_ref=config.qp_w_dp * ds,
        end_state_ref=(float(dp.l[-1]), 0.0, 0.0), w_end_state=(0.0, config.qp_w_end_dl, config.qp_w_end_ddl))
    nan = np.full(n, np.nan)
    conflicts = bound_conflicts(problem)
    if conflicts:
        ms = (time.perf_counter() - t0) * 1e3
        return PathQPResult(False, "bound_conflict", s, nan, nan.copy(), nan.copy(), lo, hi, conflicts,
                            decisions, setup_ms=ms, total_ms=ms, relax=relax)
    t1 = time.perf_counter()
    sol = solve_piecewise_jerk(problem, solver=solver)
    total = (time.perf_counter() - t0) * 1e3
    setup = (t1 - t0) * 1e3 + sol.setup_ms
    return PathQPResult(sol.ok, sol.status, s, sol.x, sol.dx, sol.ddx, lo, hi, sol.conflicts, decisions,
                        sol.iterations, sol.objective, setup, sol.solve_ms, total, relax, sol)
