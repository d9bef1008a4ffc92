"""Stage 7: failure handling for the speed QP (planning.md, known failure modes 1-2).

Ladder (the rung that produced a plan goes into `Diagnostics.fallback_rung` with the reason):

0. NOMINAL: the QP as posed (retried unscaled if PIQP fails on the scaled one), after the
   initial state was clipped into the feasible set
   (`planner.speed_qp` clips a0 into [-max_decel, a_max(v0)] and ramps a speed cap the ego is
   above) and every bound checked (`bound_conflicts`) before solving.
1. RELAXED: rebuilt once with relaxed bounds (s bounds widened into half the safety gap,
   conflicting knots opened, jerk bounds doubled, speed cap +1 m/s) and solved again.
2. FALLBACK_STOP: closed-form stop at bounded deceleration along the current (or last good)
   path: jerk-limited ramp from a0 to -b, hold -b to standstill. b is the deceleration that stops
   before the nearest hard s bound ahead, clamped to [comfort, max_decel]; it always exists.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from planner import pj_backends
from planner.kernels.speed_qp_valid import solution_check
from planner.piecewise_jerk import PiecewiseJerkSolution, solve_piecewise_jerk
from planner.speed_qp import SpeedQpSetup, terminal_speed_cap
from planner.types import FallbackRung
from planner.vehicle import Vehicle


@dataclass
class SpeedOutcome:
    """s, v, a, jerk at the knots (jerk per knot, last repeated), the rung and why."""

    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    jerk: np.ndarray
    rung: FallbackRung
    reason: str | None
    solver: dict[str, dict]


def _sol_info(sol: PiecewiseJerkSolution) -> dict:
    return {"status": sol.status, "iterations": sol.iterations, "objective": sol.objective,
            "solve_ms": sol.solve_ms, "setup_ms": sol.setup_ms,
            "conflicts": sol.conflicts[:5]}


# `planner.kernels.speed_qp_valid.solution_check`'s codes as the ladder's reasons.
_INVALID = (None, "non-finite solution", "solution violates s bounds", "negative speed")


def _valid(sol: PiecewiseJerkSolution, setup: SpeedQpSetup, tol: float = 1e-3) -> str | None:
    """Residual check of a 'solved' answer: finite, v >= 0, within the s/v bounds."""
    if not sol.ok:
        return sol.status
    lo, hi = setup.problem.x_bounds
    return _INVALID[solution_check(sol.x, sol.dx, lo, hi, 0.05, -tol - 0.01)]


def closed_form_stop(v0: float, a0: float, n: int, dt: float, decel: float,
                     jerk: float, at_once: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Jerk-limited stop: a ramps from a0 to -decel at ``jerk`` (> 0, magnitude), then -decel to
    v = 0, then rest. Integrated exactly per knot (piecewise-constant jerk / acceleration).
    ``at_once`` (an emergency, `planner.emergency`): -decel from the first knot, no ramp."""
    s = np.zeros(n)
    v = np.zeros(n)
    a = np.zeros(n)
    v[0] = max(v0, 0.0)
    a[0] = (-decel if at_once else min(max(a0, -decel), 0.0)) if v[0] > 0 else 0.0
    for i in range(1, n):
        if v[i - 1] <= 0.0:
            s[i], v[i], a[i] = s[i - 1], 0.0, 0.0
            continue
        a_next = max(a[i - 1] - jerk * dt, -decel)
        am = 0.5 * (a[i - 1] + a_next)
        vn = v[i - 1] + am * dt
        if vn <= 0.0:  # stops inside this step: integrate to the stop time only
            tau = v[i - 1] / max(-am, 1e-9)
            s[i] = s[i - 1] + v[i - 1] * tau + 0.5 * am * tau * tau
            v[i], a[i] = 0.0, 0.0
        else:
            s[i] = s[i - 1] + v[i - 1] * dt + dt * dt * (a[i - 1] / 3 + a_next / 6)
            v[i], a[i] = vn, a_next
    j = np.append(np.diff(a) / dt, 0.0)
    return s, v, a, j


def stop_decel(v0: float, room: float, vehicle: Vehicle) -> float:
    """Deceleration that stops within ``room`` metres, clamped to [comfort_decel, max_decel]."""
    need = v0 * v0 / (2 * max(room, 0.1)) if v0 > 0 else 0.0
    return float(np.clip(need * 1.15, vehicle.comfort_decel_mps2, vehicle.max_decel_mps2))


def solve_with_fallback(build: Callable[[int], SpeedQpSetup], v0: float, a0: float, vehicle: Vehicle,
                        solver: str = pj_backends.DEFAULT, terminal_brake: float = 3.0,
                        min_stop_decel: float = 0.0) -> tuple[SpeedOutcome, SpeedQpSetup]:
    """Run the ladder. ``build(relax)`` assembles the QP (relax 0 or 1). A solved profile whose
    end state cannot stop before a stop-type bound at ``terminal_brake`` is re-solved once with
    the end speed capped (`planner.speed_qp.terminal_speed_cap`). ``min_stop_decel``: the
    closed-form stop brakes at least this hard (an emergency's braking, `planner.emergency`),
    and at once (not ramped in from a0) when it is > 0."""
    info: dict[str, dict] = {}
    reasons: list[str] = []
    setup = build(0)
    for rung, relax in ((FallbackRung.NOMINAL, 0), (FallbackRung.RELAXED, 1)):
        if relax:
            setup = build(1)
        # (the bounds are checked first, `planner.piecewise_jerk.bound_conflicts`: not solved if any)
        sol = solve_piecewise_jerk(setup.problem, solver=solver)
        if sol.status == "bound_conflict":
            conflicts = sol.conflicts
            reasons.append(f"{'relaxed ' if relax else ''}bound conflicts: {'; '.join(conflicts[:3])}"
                           + (f" (+{len(conflicts) - 3})" if len(conflicts) > 3 else ""))
            info["speed_qp" + ("_relaxed" if relax else "")] = {"status": "bound_conflict", "iterations": 0,
                                                               "conflicts": conflicts[:5]}
            continue
        info["speed_qp" + ("_relaxed" if relax else "")] = _sol_info(sol)
        if not sol.ok:
            # PIQP sometimes reports a scaled problem infeasible when the pinned initial state
            # sits on a bound; the unscaled problem then solves. Same problem, same rung.
            sol_u = solve_piecewise_jerk(setup.problem, solver=solver, scale=False, checked=True)
            info["speed_qp" + ("_relaxed" if relax else "") + "_unscaled"] = _sol_info(sol_u)
            if sol_u.ok:
                sol = sol_u
        why = _valid(sol, setup)
        if why is None:
            cap = terminal_speed_cap(setup, float(sol.x[-1]), terminal_brake)
            if cap is not None and sol.dx[-1] > cap + 0.05:
                p = setup.problem
                v_lo, v_hi = p.dx_bounds
                v_hi = np.array(v_hi, float)
                v_hi[-1] = min(v_hi[-1], cap)
                p2 = replace(p, dx_bounds=(v_lo, v_hi))
                sol2 = solve_piecewise_jerk(p2, solver=solver)
                info["speed_qp_terminal"] = _sol_info(sol2)
                setup.problem = p2
                if _valid(sol2, setup) is None:
                    sol = sol2
                else:
                    setup.problem = p
                    setup.notes.append(f"terminal re-solve failed ({sol2.status}): end speed kept")
            a = sol.ddx
            d3 = sol.dddx  # the last knot repeats the last jerk (np.append's values, one call less)
            jerk = np.concatenate((d3, d3[-1:])) if len(d3) else np.zeros(1)
            reason = "; ".join(reasons + setup.notes) or None
            return SpeedOutcome(sol.x, np.maximum(sol.dx, 0.0), a, jerk, rung, reason, info), setup
        reasons.append(f"{'relaxed ' if relax else ''}QP {why}")
    # Rung 2: closed-form stop before the tightest hard s bound.
    p = setup.problem
    hi = np.asarray(p.x_bounds[1], float)
    room = float(np.min(hi)) if np.all(np.isfinite(hi)) else 1e9
    b = max(stop_decel(v0, room, vehicle), min(float(min_stop_decel), vehicle.max_decel_mps2))
    s, v, a, j = closed_form_stop(v0, a0, p.n, p.step, b, jerk=max(abs(p.dddx_bounds[0]), 1.0) * 2,
                                  at_once=min_stop_decel > 0.0)
    reasons.append(f"closed-form stop at {b:.2f} m/s^2 (room {room:.1f} m)")
    return SpeedOutcome(s, v, a, j, FallbackRung.FALLBACK_STOP, "; ".join(reasons + setup.notes), info), setup
