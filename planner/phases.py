"""Motion-phase selection (paper section IV) and the phase targets the speed costs use.

Rule (evaluated once per cycle at the ego's current state):

1. Constraints ahead: every stop-type region (red/yellow stop line kept, static obstacle, yield)
   and every followed lead with speed v_f below the ego's. For each, ``gap`` is the distance from
   the ego centre to where it must end up (region start minus the hard gap) and ``d1`` the
   distance needed to slow from v to v_f: EHMPP: ``planner.targets.stop_distances`` (following
   a_dec_opt, i.e. regen only); baseline: (v^2 - v_f^2) / (2 b) with the fixed comfort
   deceleration ``phase.trigger_decel_mps2``.
   If any has gap <= d1 -> DECELERATE (final speed v_f). Hysteresis: if the previous cycle was
   decelerating for that constraint, it holds while gap <= d1 * exit_factor + exit_margin_m.
2. Else if v > v_target + band -> DECELERATE (final speed v_target, e.g. a lower limit ahead or
   a downhill V_OPT).
3. Else if v < v_target - band -> ACCELERATE.
4. Else CRUISE.

v_target = min(V_OPT(grade), limit) for EHMPP, the limit for the baseline (per knot along the
DP profile; here at the ego). The per-knot acceleration targets for the QP come from
`accel_targets`: a_acc_opt(v) in ACCELERATE, -a_dec_opt(v) in DECELERATE (EHMPP), 0 otherwise
and always 0 for the baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner import targets
from planner.config import PlannerConfig
from planner.st_graph import StGraph
from planner.types import Phase
from planner.vehicle import Vehicle


@dataclass
class PhaseDecision:
    """The chosen phase, why, and the final speed the phase aims for."""

    phase: Phase
    reason: str
    v_final: float
    constraint_id: str | None = None
    d1: float = float("nan")
    d2: float = float("nan")


def v_target(v_limit: np.ndarray, grade: np.ndarray, vehicle: Vehicle, cfg: PlannerConfig) -> np.ndarray:
    """Reference speed: min(V_OPT(grade), limit) when energy aware, else the limit."""
    v_limit = np.asarray(v_limit, float)
    if not cfg.strategy.energy_aware:
        return v_limit
    return np.minimum(np.asarray(targets.v_opt(vehicle, np.asarray(grade, float)), float), v_limit)


def slow_distances(v: float | np.ndarray, v_final: float | np.ndarray, grade: float | np.ndarray,
                   vehicle: Vehicle, cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """(d1, d2): soft-zone start and hard minimum distance to slow from v to v_final.

    Energy aware: `targets.stop_distances` (a_dec_opt / a_dec_max). Otherwise FIXED distances
    ``safety.fixed_d1_m`` / ``fixed_d2_m`` (Apollo style), independent of speed."""
    if cfg.strategy.energy_aware:
        d1, d2 = targets.stop_distances(np.asarray(v, float), vehicle, np.asarray(grade, float),
                                        np.asarray(v_final, float))
        return np.asarray(d1, float), np.asarray(d2, float)
    shape = np.broadcast(np.asarray(v), np.asarray(v_final)).shape
    return np.full(shape, cfg.safety.fixed_d1_m), np.full(shape, cfg.safety.fixed_d2_m)


def trigger_distance(v: float, v_final: float, grade: float, vehicle: Vehicle, cfg: PlannerConfig) -> float:
    """d1 used by the phase rule (see module docstring)."""
    if v <= v_final:
        return 0.0
    if cfg.strategy.energy_aware:
        d1, _ = targets.stop_distances(v, vehicle, grade, v_final)
        return float(d1)
    b = cfg.phase.trigger_decel_mps2
    return (v * v - v_final * v_final) / (2.0 * b)


def select_phase(v0: float, graph: StGraph, vehicle: Vehicle, cfg: PlannerConfig,
                 previous: PhaseDecision | None = None) -> PhaseDecision:
    """Apply the rule of the module docstring at the ego's current speed ``v0``."""
    grade0 = float(graph.grade_at(np.array([0.0]))[0])
    lim0 = float(graph.speed_limit_at(np.array([0.0]))[0])
    vt = float(v_target(np.array([lim0]), np.array([grade0]), vehicle, cfg)[0])
    d1_stop, d2_stop = (float(x) for x in targets.stop_distances(max(v0, 0.0), vehicle, grade0, 0.0))
    best: PhaseDecision | None = None
    best_margin = np.inf
    for reg in graph.regions:
        if reg.decision not in ("stop", "follow", "yield"):
            continue
        ex = reg.exists()
        if not np.any(ex):
            continue
        k0 = int(np.argmax(ex))
        v_f = max(reg.v_along, 0.0) if reg.decision == "follow" else 0.0
        if reg.decision == "yield":
            v_f = 0.0
        if v0 <= v_f + 0.2:
            continue
        gap = float(reg.lo[k0]) - reg.hard_gap(cfg)
        d1 = trigger_distance(v0, v_f, grade0, vehicle, cfg)
        limit = d1
        if previous is not None and previous.phase == Phase.DECELERATE and previous.constraint_id == reg.id:
            limit = d1 * cfg.phase.exit_factor + cfg.phase.exit_margin_m
        if gap <= limit and gap - limit < best_margin:
            best_margin = gap - limit
            best = PhaseDecision(Phase.DECELERATE, f"{reg.decision} {reg.id} within d1 ({gap:.1f} <= {limit:.1f} m)",
                                 v_f, reg.id, d1, d1_stop if v_f == 0 else float("nan"))
    band = cfg.phase.band_mps
    if best is None and v0 > vt + band:
        best = PhaseDecision(Phase.DECELERATE, f"v {v0:.1f} above target {vt:.1f}", vt)
    if best is None and v0 < vt - band:
        best = PhaseDecision(Phase.ACCELERATE, f"v {v0:.1f} below target {vt:.1f}", vt)
    if best is None:
        best = PhaseDecision(Phase.CRUISE, f"v {v0:.1f} near target {vt:.1f}", vt)
    if not np.isfinite(best.d1):
        best.d1 = d1_stop
    if not np.isfinite(best.d2):
        best.d2 = d2_stop
    return best


def accel_targets(phase: PhaseDecision, v: np.ndarray, v_tar: np.ndarray, grade: np.ndarray,
                  vehicle: Vehicle, cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per-knot acceleration target and an activity mask (1 where the phase target applies).

    The phase target applies while the profile is still short of the phase's goal (accelerate:
    v below v_target - 0.3; decelerate: v above v_final + 0.3); elsewhere the target is 0 (hold
    the reached speed). The baseline's target is 0 everywhere (comfort)."""
    v = np.asarray(v, float)
    zero = np.zeros_like(v)
    if not cfg.strategy.energy_aware or phase.phase == Phase.CRUISE:
        return zero, np.ones_like(v)
    if phase.phase == Phase.ACCELERATE:
        active = v < np.asarray(v_tar) - 0.3
        a = np.asarray(targets.a_acc_opt(v, vehicle, grade), float)
        return np.where(active, a, 0.0), np.where(active, 1.0, 0.3)
    active = v > phase.v_final + 0.3
    a = -np.asarray(targets.a_dec_opt(v, vehicle, grade), float)
    return np.where(active, a, 0.0), np.where(active, 1.0, 0.3)
