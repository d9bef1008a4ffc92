"""Motion-phase selection (paper section IV) and the phase targets the speed costs use.

Rule (evaluated once per cycle at the ego's current state):

1. Constraints ahead: every stop-type region (red/yellow stop line kept, static obstacle, yield)
   and every followed lead with speed v_f below the ego's. For each, ``gap`` is the distance from
   the ego centre to where it must end up (region start minus the hard gap) and ``d1`` the
   distance needed to slow from v to v_f: EHMPP: ``planner.targets.stop_distances`` (following
   a_dec_opt, i.e. regen only); baseline: (v^2 - v_f^2) / (2 b) with the fixed comfort
   deceleration ``phase.trigger_decel_mps2``.
   If any has gap <= d1 -> DECELERATE (final speed v_f). Hysteresis: if the previous cycle was
   decelerating for that constraint, a stop (v_f = 0) holds until the ego is (nearly) stopped
   or the constraint goes away; a slower lead holds while gap <= d1 * exit_factor + exit_margin_m.
2. Else if v > v_target + band -> DECELERATE (final speed v_target, e.g. a lower limit ahead or
   a downhill V_OPT).
3. Else if v < v_target - band -> ACCELERATE, unless a stop ahead is within d1(v_target)
   (speeding up would only have to be braked away again): then CRUISE (hold).
4. Else CRUISE.

v_target comes from the cruise policy ``strategy.cruise``: by default min(V_OPT(grade), limit)
for EHMPP (optionally floored at ``strategy.v_target_floor_frac`` x limit), the limit for the
baseline (per knot along the DP profile; here at the ego); never above the limit. The per-knot acceleration targets for the QP come from
`accel_targets`: a_acc_opt(v) in ACCELERATE, -a_dec_opt(v) in DECELERATE (EHMPP), 0 otherwise
and always 0 for the baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner import kernels
from planner.kernels import ev_targets, speed_qp_build, stop_dist
from planner.kernels.reference_cap import envelope_cap
from planner.config import PlannerConfig
from planner.speed_targets import GRADE_STEP, V_TAB, dist_tables, stop_distances_fast, v_target
from planner.st_graph import StGraph
from planner.types import Phase
from planner.vehicle import Vehicle
from planner.interp1d import interp as _interp


@dataclass
class PhaseDecision:
    """The chosen phase, why, and the final speed the phase aims for."""

    phase: Phase
    reason: str
    v_final: float
    constraint_id: str | None = None
    d1: float = float("nan")
    d2: float = float("nan")
    v_target: float = float("nan")  # the cruise policy's speed at the ego (before SPaT / coasting caps)


def slow_distances(v: float | np.ndarray, v_final: float | np.ndarray, grade: float | np.ndarray,
                   vehicle: Vehicle, cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """(d1, d2): soft-zone start and hard minimum distance to slow from v to v_final.

    Energy aware: `targets.stop_distances` (a_dec_opt / a_dec_max). Otherwise FIXED distances
    ``safety.fixed_d1_m`` / ``fixed_d2_m`` (Apollo style), independent of speed."""
    if cfg.strategy.energy_aware:
        return stop_distances_fast(v, v_final, float(np.mean(grade)), vehicle)
    shape = np.broadcast(np.asarray(v), np.asarray(v_final)).shape
    return np.full(shape, cfg.safety.fixed_d1_m), np.full(shape, cfg.safety.fixed_d2_m)


def slow_distance_rows(v: np.ndarray, v_finals: np.ndarray, grade: float, vehicle: Vehicle,
                       cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """`slow_distances` of every final speed ``v_finals`` (m,) at every speed ``v`` (V,): (d1, d2),
    each (m, V), the same numbers as ``slow_distances(broadcast(v), v_finals[:, None], ...)``
    (energy aware: one compiled call, `planner.kernels.stop_dist.stop_distance_rows`)."""
    if cfg.strategy.energy_aware:
        d1t, d2t = dist_tables(vehicle, int(round(float(grade) / GRADE_STEP)))
        out = stop_dist.stop_distance_rows(v, v_finals, d1t, d2t, V_TAB)
        return out[0], out[1]
    shape = (len(v_finals), len(v))
    return np.full(shape, cfg.safety.fixed_d1_m), np.full(shape, cfg.safety.fixed_d2_m)


def trigger_distance_rows(v: np.ndarray, v_finals: np.ndarray, grade: float, vehicle: Vehicle,
                          cfg: PlannerConfig) -> np.ndarray:
    """`trigger_distance` of every final speed ``v_finals`` (m,) at every speed ``v`` (V,), (m, V)."""
    if cfg.strategy.energy_aware:
        d1t, d2t = dist_tables(vehicle, int(round(float(grade) / GRADE_STEP)))
        return stop_dist.stop_distance_rows(v, v_finals, d1t, d2t, V_TAB)[0]
    return trigger_distance(np.broadcast_to(v, (len(v_finals), len(v))), np.asarray(v_finals)[:, None], grade,
                            vehicle, cfg)


def trigger_distance(v, v_final, grade: float, vehicle: Vehicle, cfg: PlannerConfig):
    """d1 used by the phase rule (see module docstring); vectorised over v / v_final."""
    v = np.maximum(np.asarray(v, float), 0.0)
    vf = np.maximum(np.asarray(v_final, float), 0.0)
    if cfg.strategy.energy_aware:
        d1, _ = stop_distances_fast(v, vf, grade, vehicle)
    else:
        d1 = np.maximum(v * v - vf * vf, 0.0) / (2.0 * cfg.phase.trigger_decel_mps2)
    return float(d1) if np.ndim(d1) == 0 else d1


def select_phase(v0: float, graph: StGraph, vehicle: Vehicle, cfg: PlannerConfig,
                 previous: PhaseDecision | None = None) -> PhaseDecision:
    """Apply the rule of the module docstring at the ego's current speed ``v0``."""
    grade0 = float(graph.grade_at(0.0))
    lim0 = float(graph.speed_limit_at(0.0))
    vt = vt_policy = float(v_target(np.array([lim0]), np.array([grade0]), vehicle, cfg)[0])
    if graph.spat_cap_mps is not None:  # SPaT's approach to a signal, coasting into a lower limit
        vt = min(vt, graph.spat_cap_mps)
    d1_stop, d2_stop = (float(x) for x in stop_distances_fast(max(v0, 0.0), 0.0, grade0, vehicle))
    best: PhaseDecision | None = None
    best_margin = np.inf
    stop_gaps: list[float] = []
    for reg in graph.regions:
        if not reg.holds_ego:
            continue
        ex = reg.exists()
        if not np.any(ex):
            continue
        k0 = int(np.argmax(ex))
        v_f = reg.final_speed()
        if reg.decision == "yield":
            v_f = 0.0
        gap = float(reg.lo[k0]) - reg.hard_gap(cfg)
        if v_f == 0.0 and v0 <= 0.2:
            stop_gaps.append(gap)  # standing at a stop: it still vetoes "accelerate" (rule 3)
        if v0 <= v_f + 0.2:
            continue
        d1 = float(trigger_distance(v0, v_f, grade0, vehicle, cfg))
        limit = d1 * 1.05 + 2.0  # tracking the d1 envelope from just outside still counts
        if previous is not None and previous.phase == Phase.DECELERATE and previous.constraint_id == reg.id:
            # Hysteresis: a stop once started is finished (d1 shrinks with v, the gap with s; a
            # profile slightly ahead of the envelope must not flip back to accelerate mid-stop).
            limit = np.inf if v_f == 0.0 else d1 * cfg.phase.exit_factor + cfg.phase.exit_margin_m
        if v_f == 0.0:
            stop_gaps.append(gap)
        if gap <= limit and gap - limit < best_margin:
            best_margin = gap - limit
            best = PhaseDecision(Phase.DECELERATE, f"{reg.decision} {reg.id} within d1 ({gap:.1f} <= {limit:.1f} m)",
                                 v_f, reg.id, d1, d1_stop if v_f == 0 else float("nan"))
    band = cfg.phase.band_mps
    if best is None and v0 > vt + band:
        best = PhaseDecision(Phase.DECELERATE, f"v {v0:.1f} above target {vt:.1f}", vt)
    if best is None and v0 < vt - band:
        d1_vt = float(trigger_distance(vt, 0.0, grade0, vehicle, cfg))
        if stop_gaps and min(stop_gaps) <= d1_vt:
            # Accelerating to v_target would land inside the stop's d1 at once: hold the speed.
            best = PhaseDecision(Phase.CRUISE, f"below target but a stop {min(stop_gaps):.1f} m ahead is "
                                 f"within d1(v_target) {d1_vt:.1f} m", vt)
        else:
            best = PhaseDecision(Phase.ACCELERATE, f"v {v0:.1f} below target {vt:.1f}", vt)
    if best is None:
        best = PhaseDecision(Phase.CRUISE, f"v {v0:.1f} near target {vt:.1f}", vt)
    if not np.isfinite(best.d1):
        best.d1 = d1_stop
    if not np.isfinite(best.d2):
        best.d2 = d2_stop
    best.v_target = vt_policy
    return best


def accel_targets(phase: PhaseDecision | Phase, v: np.ndarray, v_tar: np.ndarray, grade: np.ndarray,
                  vehicle: Vehicle, cfg: PlannerConfig, v_final: np.ndarray | float | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per-knot acceleration target and an activity mask (1 where the phase target applies).

    The phase target applies while the profile is still short of the phase's goal (accelerate:
    v below v_target - 0.3; decelerate: v above v_final + 0.3); elsewhere the target is 0 (hold
    the reached speed). The baseline's target is 0 everywhere (comfort)."""
    v = np.asarray(v, float)
    ph = phase.phase if isinstance(phase, PhaseDecision) else phase
    if v_final is None:
        v_final = phase.v_final if isinstance(phase, PhaseDecision) else 0.0
    if not cfg.strategy.energy_aware or ph == Phase.CRUISE:
        return np.zeros(v.shape), np.ones(v.shape)  # (zeros_like's values, without its overhead)
    if ph == Phase.ACCELERATE:
        active = v < np.asarray(v_tar) - 0.3
        a = ev_targets.a_acc_opt(v, vehicle, grade)
        return np.where(active, a, 0.0), np.where(active, 1.0, 0.3)
    active = v > np.asarray(v_final, float) + 0.3
    a = -ev_targets.a_dec_opt(v, vehicle, grade)
    return np.where(active, a, 0.0), np.where(active, 1.0, 0.3)


def dp_accel_targets(base: Phase, v: np.ndarray, v_tar0: float, grade0: float, v_final: float, vehicle: Vehicle,
                     cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`accel_targets` of the base phase ``base`` (ACCELERATE or CRUISE) and of DECELERATE toward
    ``v_final`` at speeds ``v``, all with one v_target ``v_tar0`` and one grade ``grade0`` (the
    speed DP's): (tb, mb, td, md). With kernels on, one compiled call
    (`planner.kernels.ev_targets.phase_targets`, the same numbers)."""
    energy = bool(cfg.strategy.energy_aware)
    if kernels.enabled():
        out = ev_targets.phase_targets(v, v_tar0, v_final, grade0, vehicle, energy and base == Phase.ACCELERATE,
                                         energy)
        return out[0], out[1], out[2], out[3]
    vt, gr = np.full(len(v), v_tar0), np.full(len(v), grade0)
    tb, mb = accel_targets(base, v, vt, gr, vehicle, cfg)
    td, md = accel_targets(Phase.DECELERATE, v, vt, gr, vehicle, cfg, v_final=v_final)
    return tb, mb, td, md


def knot_decel_zone(graph: StGraph, t_idx: np.ndarray, s: np.ndarray, v: np.ndarray, vehicle: Vehicle,
                    cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per point of a profile (times ``graph.t[t_idx]``, positions ``s``, speeds ``v``): is it in
    the decelerate zone of some stop/follow/yield constraint (gap to the constraint's bound <= d1
    from v to its final speed), and the final speed of the tightest such constraint (inf where
    none). Applying the phase rule along the profile lets one horizon cruise first and then
    decelerate from d1, as the paper's phases do over a drive."""
    s = np.asarray(s, float)
    v = np.asarray(v, float)
    lo, gaps, vfs = [], [], []
    for reg in graph.regions:
        if reg.holds_ego:
            lo.append(reg.lo[t_idx])
            gaps.append(reg.hard_gap(cfg))
            vfs.append(reg.final_speed())
    if not lo:
        return np.zeros(np.shape(s), bool), np.full(np.shape(s), np.inf)
    grade0 = float(graph.grade_at(0.0))
    energy = bool(cfg.strategy.energy_aware)
    # trigger_distance's d1, table for the energy-aware one (`stop_distances_fast`'s)
    d1t = dist_tables(vehicle, int(round(grade0 / GRADE_STEP)))[0] if energy else V_TAB
    return speed_qp_build.decel_zone(np.array(lo), np.array(gaps, float), np.array(vfs, float), s, v, energy,
                                     d1t, V_TAB, 2.0 * cfg.phase.trigger_decel_mps2)


def envelope_speed(gap: np.ndarray, v_final: float, grade: float, vehicle: Vehicle,
                   cfg: PlannerConfig) -> np.ndarray:
    """EHMPP's regen envelope: the speed from which slowing to ``v_final`` following a_dec_opt
    takes exactly ``gap`` metres (inverse of d1). Capping the reference speed by it makes the
    speed costs cruise until d1 and then brake at a_dec_opt (inside the regen band).
    Baseline: the kinematic envelope sqrt(v_f^2 + 2 b gap) at the fixed comfort deceleration
    b = ``phase.trigger_decel_mps2`` (no vehicle model): it brakes later and harder. Without any
    envelope a v_ref = limit term prefers crawling toward a stop line over arriving and waiting."""
    gap = np.asarray(gap, float)
    if not cfg.strategy.energy_aware:
        b = cfg.phase.trigger_decel_mps2
        return np.where(gap >= 0, np.sqrt(max(v_final, 0.0) ** 2 + 2.0 * b * np.maximum(gap, 0.0)), 0.0)
    d1t, _ = dist_tables(vehicle, int(round(float(grade) / GRADE_STEP)))
    base = _interp(max(v_final, 0.0), V_TAB, d1t)
    return np.where(gap > 0, _interp(np.maximum(gap, 0.0) + base, d1t, V_TAB), max(v_final, 0.0) * (gap >= 0))


def reference_cap(graph: StGraph, t_idx: np.ndarray, s: np.ndarray, vehicle: Vehicle,
                  cfg: PlannerConfig, *, grid: bool = False) -> np.ndarray:
    """min over stop/follow/yield constraints of `envelope_speed` at positions ``s``: a profile
    aligned with ``t_idx`` ((T,) -> (T,)), or with ``grid`` the rows of the speed DP's grid at
    every time ((R,) -> (T, R)). One pass over the constraints gathers their bounds; the caps are
    computed by `planner.kernels.reference_cap` (its reference is this module's numpy code)."""
    s = np.asarray(s, float)
    n_t = len(t_idx)
    if not any(reg.holds_ego for reg in graph.regions):  # nothing caps (most cruising cycles)
        return np.full((n_t, len(s)) if grid else s.shape, np.inf)
    grade0 = float(graph.grade_at(0.0))
    energy = bool(cfg.strategy.energy_aware)
    d1t = dist_tables(vehicle, int(round(grade0 / GRADE_STEP)))[0] if energy else V_TAB
    bounds, vf0, vf0sq, base = [], [], [], []
    for reg in graph.regions:
        if not reg.holds_ego:
            continue
        lo = reg.lo[t_idx]
        if not np.isfinite(lo).any():
            continue
        vf = max(reg.final_speed(), 0.0)
        bounds.append(lo - reg.hard_gap(cfg))
        vf0.append(vf)
        vf0sq.append(vf ** 2)
        base.append(_interp(vf, V_TAB, d1t) if energy else 0.0)
    if not bounds:
        return np.full((n_t, len(s)) if grid else s.shape, np.inf)
    cap = envelope_cap(np.array(bounds), np.array(vf0), np.array(vf0sq), np.array(base), s if grid else s[:0],
                       s if not grid else s[:0], not grid, energy, 2.0 * cfg.phase.trigger_decel_mps2, d1t, V_TAB)
    return cap if grid else cap[:, 0]
