"""Stage 6: piecewise-jerk speed QP (paper eq. 24-26) at 0.1 s in the corridor the speed DP opens.

x = s along the path (from the ego), x' = v, x'' = a, 81 knots over 8 s.

Bounds
  s   upper: every stop / follow / yield region: lo(t) - hard gap (stop line: - stop buffer);
      lower: every overtaken region: hi(t) + min gap; always 0 <= s <= path end.
  v   0 .. limit(s_dp(t)) (route and curvature limits along the DP's s(t)); when the ego starts
      above the limit the cap is ramped down from v0 (after 0.5 s) at the middle of the regen band
      (initial state clipped into the feasible set, not an infeasible QP). Terminal check after
      the solve (`terminal_speed_cap`, used by `planner.fallback`): if the end state cannot stop
      before a stop-type bound at b = terminal_brake, v at the last knot is capped at
      sqrt(2 b (bound - s_end)) from the solved s_end and the QP solved once more (avoids the
      "terminal speed" late-braking trap without tying the QP to the coarse DP's s(T)).
  a   upper min(a_max, max_accel, (P_max eta / v_dp - F_resist(v_dp)) / m) (traction power, linearised
      along the DP speed profile), lower -max_decel (braking limit) when a stop/follow/yield
      bound exists, else -regen_max_decel (no friction braking where regen suffices).
  j   [jerk_min, jerk_max] (Apollo -4 / +2 m/s^3).
Cost per knot (the phase's `SpeedWeights`): w_ref (v - v_target)^2 + w_acc m_k (a - a_target,k)^2
  + w_jerk j^2 where a_target,k and the mask m_k come from `planner.phases.accel_targets` along
  the DP profile: EHMPP decelerating toward a stop aims at -a_dec_opt(v) (inside the regen band),
  the baseline at 0 (comfort). The obstacle cost of eq. 26 enters through the DP corridor.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner import coasting
from planner.config import PlannerConfig
from planner.emergency import braking_floor
from planner.kernels.speed_qp_build import dp_profile, extend_zone, knot_targets
from planner.kernels.speed_qp_caps import speed_caps
from planner.phases import PhaseDecision, accel_targets, knot_decel_zone, reference_cap
from planner.types import Phase
from planner.piecewise_jerk import PiecewiseJerkProblem
from planner.speed_dp import SpeedDpResult
from planner.cruise import parse_cruise
from planner.speed_targets import v_target
from planner.st_graph import StGraph
from planner.vehicle import Vehicle


@dataclass
class SpeedQpSetup:
    """The QP plus what went into it (for diagnostics and the fallback)."""

    problem: PiecewiseJerkProblem
    t: np.ndarray
    s_dp: np.ndarray
    v_dp: np.ndarray
    v_limit: np.ndarray
    notes: list[str] = field(default_factory=list)
    stop_bounds: list[float] = field(default_factory=list)  # stop-type s bounds at the horizon end


def dp_profile_at(dp: SpeedDpResult, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """DP s(t) (piecewise linear) and v(t) (edge speeds placed at edge midpoints) on ``t``."""
    return dp_profile(t, dp.t, dp.s, dp.v[0])


def finalize_decisions(graph: StGraph, s_dp: np.ndarray) -> None:
    """Yield vs overtake as the DP profile actually passes the region (in place). A yield to a
    pedestrian or cyclist stays a yield (passing ahead of one only when `st_graph` found it
    clearly ahead at constant speed)."""
    for reg in graph.regions:
        if reg.decision not in ("yield", "overtake"):
            continue
        ex = reg.exists()
        if not np.any(ex):
            continue
        ahead = np.mean(s_dp[ex] >= reg.hi[ex]) > 0.5
        if reg.decision == "yield" and ahead and not reg.vulnerable:  # never race a pedestrian/cyclist
            reg.decision, reg.reason = "overtake", reg.reason + "; DP passes ahead"
        elif reg.decision == "overtake" and not ahead:
            reg.decision, reg.reason = "yield", reg.reason + "; DP stays behind"


def build_speed_qp(graph: StGraph, dp: SpeedDpResult, phase: PhaseDecision, v0: float, a0: float,
                   vehicle: Vehicle, cfg: PlannerConfig, *, relax: int = 0,
                   emergency_decel: float | None = None,
                   profile: tuple[np.ndarray, np.ndarray] | None = None) -> SpeedQpSetup:
    """Assemble the QP. ``relax=1`` is the fallback's relaxed retry: s bounds widened by half the
    hard gaps, conflicting knots opened, jerk bounds doubled, speed cap +1 m/s.
    ``emergency_decel``: the emergency rung's braking (`planner.emergency`): the floor under the
    follow/yield bounds is braking at that deceleration at once. Clearance speed caps
    (`StGraph.cap_v`) are never lifted by the over-speed rule nor raised by the relaxed retry
    below what full braking can reach. ``profile``: ``dp_profile_at(dp, graph.t)`` when the caller
    has it already (the pipeline: computed once per cycle, not once per build of the ladder)."""
    n = cfg.n_knots
    t = graph.t
    s_dp, v_dp = dp_profile_at(dp, t) if profile is None else profile
    notes: list[str] = []
    sf = cfg.safety
    s_hi = np.full(n, max(graph.path_end_d, 1.0))
    s_lo = np.zeros(n)
    stop_bounds: list[float] = []
    # Where the ego would be under full braking from its current state: a follow/yield bound is
    # never put behind this (down to a 1 m bumper gap) -- a car cutting in closer than the
    # time gap makes the time gap unreachable, not the plan infeasible (the DP cost still
    # pushes the ego back to the full gap).
    # In an emergency (`planner.emergency`) the braking is applied at once at emergency_decel.
    s_brake = None  # computed for the first follow/yield region (most cycles have none)
    for reg in graph.regions:
        ex = reg.exists()
        if reg.slows_ego:
            gap = reg.hard_gap(cfg) * (0.5 if relax else 1.0)
            bound = reg.lo - gap
            if reg.decision != "stop":
                if s_brake is None:
                    decel, jerk = ((vehicle.max_decel_mps2, sf.jerk_min_mps3) if emergency_decel is None
                                   else (emergency_decel, None))
                    s_brake = braking_floor(v0, a0, t, cfg.dt_s, decel, jerk) + 0.3
                bound = np.maximum(bound, np.minimum(reg.lo - 1.0, s_brake))
            s_hi = np.where(ex, np.minimum(s_hi, bound), s_hi)
            if (reg.decision == "stop" and ex[-1]) or (reg.decision == "yield" and ex[-1]):
                stop_bounds.append(float(reg.lo[-1] - gap))
        elif reg.decision == "overtake":
            s_lo = np.where(ex, np.maximum(s_lo, reg.hi + sf.min_gap_m * (0.5 if relax else 1.0)), s_lo)
    lim_route = graph.speed_limit_at(s_dp)
    grade = graph.grade_at(s_dp)
    v_raw = v_target(lim_route, grade, vehicle, cfg)  # the cruise policy's speed along the DP profile
    # A cruise speed the user set (`strategy.cruise = 60`, "0.9 limit") is a hard cap, not
    # only the reference: levelling off from an acceleration would otherwise overshoot it
    # (0.3 m/s with the inertial mass), and a sweep's settings must not drift into each
    # other. "v_opt" stays the paper's soft cruise target, "limit" is the limit already.
    cruise_cap = parse_cruise(cfg.strategy.cruise).kind in ("speed", "fraction")
    v0c = max(float(v0), 0.0)
    jlo0, jhi0 = sf.jerk_min_mps3, sf.jerk_max_mps3
    # Initial-state clipping: at (nearly) standstill a negative a0 would drive v below 0 before
    # the jerk bound can bring it back: a0 >= -sqrt(2 jmax v0).
    a0 = max(float(a0), -np.sqrt(2.0 * jhi0 * v0c))
    # The slowest the ego can be at each knot: a ramps from a0 down at the jerk bound to -ramp
    # (the middle of the regen band). A speed cap below that is unreachable (an over-speed, or a
    # positive a0 right at the limit): the cap is lifted onto it, shed without friction brakes.
    ramp = 0.5 * (vehicle.regen_min_decel_mps2 + vehicle.regen_max_decel_mps2)
    # Clearance caps (graph.cap_v): only what full braking cannot reach is lifted.
    cap = graph.cap_at(s_dp) if graph.cap_v is not None else None
    # The planning limit (Apollo: 2 m/s^2, as in the DP) below the vehicle's own capability; the
    # traction power limit (P_max / max(v, 1) - F_resist) / m_i linearised along the DP profile,
    # at least 0.1.
    a_cap = min(vehicle.max_accel_mps2, cfg.st_grid.a_max_mps2)
    # Braking beyond the regen band (friction) only where a hard s bound (stop, lead, yield) may
    # need it; shedding an over-speed or tracking a target never does. Relaxed: full braking.
    needs_brakes = relax > 0 or any(r.slows_ego for r in graph.regions) or graph.cap_v is not None
    v_hi, v_limit, a_lo, a_hi, lifted, lim0 = speed_caps(
        lim_route, v_raw, 1.0 if relax else 0.0, cruise_cap, v0c, a0, t, cfg.dt_s, ramp, jlo0, cap,
        vehicle.max_decel_mps2, v_dp, grade, vehicle, a_cap,
        vehicle.max_decel_mps2 if needs_brakes else vehicle.regen_max_decel_mps2)
    if lifted:
        notes.append(f"v0 {v0c:.2f} / a0 {a0:.2f} cannot stay under the limit {lim0:.2f}: cap lifted onto the "
                     f"jerk-limited slowdown")
    a0c = float(min(max(a0, a_lo[0]), a_hi[0]))  # np.clip's result for a scalar, without its overhead
    if a0c != a0:
        notes.append(f"a0 {a0:.2f} clipped to {a0c:.2f}")
    jlo, jhi = sf.jerk_min_mps3, sf.jerk_max_mps3
    if relax:
        jlo, jhi = 2 * jlo, 2 * jhi
        bad = s_lo > s_hi
        if np.any(bad):
            s_lo = np.where(bad, np.minimum(s_lo, s_hi), s_lo)
            notes.append(f"relaxed: {int(bad.sum())} knots with s_lo > s_hi opened")
        s_hi = np.maximum(s_hi, 0.0)
    # Initial-state clipping: s0 = 0 must lie in [s_lo0, s_hi0] (a region touching the ego now).
    if s_hi[0] < 0.0 or s_lo[0] > 0.0:
        notes.append(f"s bounds at t=0 [{s_lo[0]:.2f}, {s_hi[0]:.2f}] exclude the ego: opened at t=0")
        s_lo[0], s_hi[0] = 0.0, max(s_hi[0], 0.0)
    # Phase per knot: the cycle's phase, switching to decelerate where the DP profile enters a
    # constraint's d1 zone (and staying there), so one horizon can cruise and then brake from d1.
    wd = cfg.qp_weights["decelerate"]
    over_speed = phase.phase == Phase.DECELERATE and phase.constraint_id is None
    base_phase = Phase.CRUISE if phase.phase == Phase.DECELERATE else phase.phase
    wb = wd if over_speed else cfg.qp_weights[base_phase.value]
    zone, vfin = knot_decel_zone(graph, np.arange(n), s_dp, v_dp, vehicle, cfg)
    v_ref0 = graph.target_at(s_dp)
    # The zone holds from its first knot on (final speed: the running minimum). Decelerate knots
    # also where the profile is above the (drop-anticipating) target, or on the slope of its
    # envelope ahead of a drop (a lower limit, a curve, a lower V_OPT): toward the lowest target
    # ahead, so the slowdown is one in-band deceleration, not a creeping bell.
    zone, vfin = extend_zone(zone, vfin, v_dp, v_ref0, v_raw, over_speed, phase.v_final)
    v_tar = np.minimum(v_ref0, reference_cap(graph, np.arange(n), s_dp, vehicle, cfg))
    tb, mb = accel_targets(base_phase, v_dp, v_tar, grade, vehicle, cfg)
    any_zone = bool(zone.any())
    # (no decelerate knot: the decelerate targets would not be used, most cruising cycles)
    td, md = accel_targets(Phase.DECELERATE, v_dp, v_tar, grade, vehicle, cfg, v_final=vfin) if any_zone else (tb, mb)
    a_tar, w_acc, w_ref, w_progress, s_ref = knot_targets(zone, td, md, tb, mb, np.array(
        [wd.w_acc, wb.w_acc, wd.w_ref, wb.w_ref, wd.w_progress, wb.w_progress], float), s_hi, v_tar, cfg.dt_s)
    if cfg.strategy.coast:  # coast where SPaT says so (`planner.coasting`)
        a_tar, w_acc = coasting.qp_targets(a_tar, w_acc, s_dp, v_dp, grade, graph.coast_until_d,
                                           cfg.spat.w_coast, vehicle)
    w_jerk = max(wb.w_jerk, wd.w_jerk) if any_zone else wb.w_jerk
    prob = PiecewiseJerkProblem(
        n=n, step=cfg.dt_s, x_init=(0.0, v0c, a0c),
        x_bounds=(s_lo, s_hi), dx_bounds=(np.zeros(n), v_hi), ddx_bounds=(a_lo, a_hi),
        dddx_bounds=(jlo, jhi), w_dddx=w_jerk,
        dx_ref=v_tar, w_dx_ref=w_ref, ddx_ref=a_tar, w_ddx_ref=w_acc,
        x_ref=s_ref,
        w_x_ref=w_progress)
    return SpeedQpSetup(prob, t, s_dp, v_dp, v_limit, notes, stop_bounds)


def terminal_speed_cap(setup: SpeedQpSetup, s_end: float, b: float) -> float | None:
    """If the solved end state (s_end, v_end) cannot stop before a stop-type bound at ``b``,
    the speed cap for the last knot that can (from the solved s_end); None when it can."""
    if not setup.stop_bounds:
        return None
    room = min(setup.stop_bounds) - s_end
    return float(np.sqrt(2.0 * b * max(room, 0.0)))
