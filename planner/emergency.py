"""Emergency braking: the EMERGENCY rung of the speed stage's failure ladder (`planner.fallback`).

When keeping the gap to an obstacle needs more than the vehicle's comfort deceleration (a lead
braking hard, an object appearing close), the speed QP may brake up to ``max_decel_mps2`` at
once: its jerk bound is relaxed to what reaches that deceleration in one knot, and the floor
under its follow/yield bounds (where the ego would be under full braking) is computed with the
braking applied at once instead of ramped in at the comfort jerk.

`assess` decides: the least constant deceleration ``b_req``, applied now, that keeps the ego's
front ``min_gap_m`` behind every region it must stay behind (stop / follow / yield obstacles,
not stop lines), predicted by `planner.obstacle_tracks` (a braking lead keeps braking). An
emergency when ``b_req > comfort_decel_mps2``. The braking used is then
``clip(1.2 b_req, comfort, max_decel)``: up to the vehicle's limit, no harder than needed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planner.kernels.slowdown import slowdown
from planner.piecewise_jerk import PiecewiseJerkProblem


@dataclass(frozen=True)
class EmergencyConfig:
    """Emergency braking and the prediction of braking obstacles (`planner.obstacle_tracks`)."""

    enabled: bool = True
    brake_threshold_mps2: float = 1.5  # an obstacle braking harder than this is predicted to go on braking
    margin: float = 1.2  # braking used = margin * the least that keeps min_gap_m (within comfort..max)
    hold_missing_s: float = 0.5  # an obstacle missing from a snapshot is kept this long (perception dropouts)


@dataclass
class Assessment:
    """Whether this cycle is an emergency, the least deceleration that keeps the gap, why."""

    emergency: bool
    b_req: float
    b_use: float
    reason: str | None = None


def braking_floor(v0: float, a0: float, t: np.ndarray, dt: float, decel: float, jerk: float | None) -> np.ndarray:
    """Distance covered by the knot times ``t`` (spacing ``dt``) when braking from (v0, a0) to
    ``decel`` (> 0): ramped at ``jerk`` (< 0, m/s^3) or at once (``jerk`` None), held to a stop
    (trapezoidal integration)."""
    t = np.asarray(t, float)
    a0 = min(float(a0), 0.0)
    return slowdown(max(float(v0), 0.0), a0, t, dt, decel, 0.0 if jerk is None else jerk, at_once=jerk is None)[2]


def _stop_distance(v0: float, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """s(t) under constant deceleration b (rows) from v0, exact: (n_b, n_t)."""
    tau = np.minimum(t[None, :], v0 / b[:, None])
    return v0 * tau - 0.5 * b[:, None] * tau * tau


def assess(graph, v0: float, min_gap_m: float, comfort: float, max_decel: float,
           cfg: EmergencyConfig) -> Assessment:
    """`Assessment` of one cycle's ST graph (module docstring)."""
    if not cfg.enabled or v0 <= 0.5:
        return Assessment(False, 0.0, comfort)
    t = graph.t
    bound = np.full(t.shape, np.inf)
    who = None
    for reg in graph.regions:
        if reg.kind == "stop_line" or not reg.slows_ego:
            continue
        ex = reg.exists()
        b = np.where(ex, reg.lo - min_gap_m, np.inf)
        if (b < bound).any():
            who = reg.id if who is None or np.min(b) < np.min(bound) else who
        bound = np.minimum(bound, b)
    if not np.isfinite(bound).any():
        return Assessment(False, 0.0, comfort)
    bs = np.linspace(0.25, max_decel, int(round(max_decel / 0.25)))
    ok = np.all(_stop_distance(v0, bs, t) <= bound[None, :] + 1e-6, axis=1)
    b_req = float(bs[np.argmax(ok)]) if ok.any() else float("inf")
    if b_req <= comfort:
        return Assessment(False, b_req, comfort)
    b_use = float(np.clip(cfg.margin * b_req, comfort, max_decel))
    why = (f"emergency braking at {b_use:.1f} m/s^2 for {who}: keeping {min_gap_m:.0f} m needs "
           + (f"{b_req:.1f} m/s^2" if np.isfinite(b_req) else "more than the vehicle's maximum braking"))
    return Assessment(True, b_req, b_use, why)


def emergency_problem(p: PiecewiseJerkProblem, max_decel: float, b_use: float, v0: float,
                      hold_s: float = 0.5) -> PiecewiseJerkProblem:
    """The speed QP with its jerk bound relaxed (full braking within one knot), braking allowed
    up to ``max_decel`` on every knot, and at least ``b_use`` of braking from the first knot
    (its pinned acceleration included) through ``hold_s``: braking at once, not ramped in (only
    while the speed it leaves stays positive). The brakes, not the planner's comfort jerk, set
    how fast the deceleration builds up; the engines' longitudinal model caps it at the
    vehicle's ``max_decel_mps2``."""
    j_lo = -max_decel / p.step
    a_hi = np.array(np.broadcast_to(p.ddx_bounds[1], (p.n,)), float)
    k_e = min(int(round(hold_s / p.step)), int(np.floor(max(v0, 0.0) / max(b_use, 1e-9) / p.step)) - 1)
    if k_e >= 1:
        a_hi[1:1 + k_e] = np.minimum(a_hi[1:1 + k_e], -float(b_use))
    x0, v0_, a0 = p.x_init
    a_start = max(min(float(a0), -float(b_use)), -float(max_decel)) if k_e >= 1 else float(a0)
    return replace(p, x_init=(x0, v0_, a_start), ddx_bounds=(np.full(p.n, -float(max_decel)), a_hi),
                   dddx_bounds=(min(float(np.min(p.dddx_bounds[0])), j_lo), p.dddx_bounds[1]))
