"""Weights and grids of the path half of the planner (path DP + path QP).

Costs are INTEGRALS along s (per metre of path), so they do not change when a grid is refined.
The DP edge cost is eq. 16 of the paper, C = W_Obs C_obs + W_Sm C_sm + W_Re C_re, with
C_sm = int w_dl l'^2 + w_ddl l''^2 + w_dddl l'''^2 ds (eq. 11), C_re = int l^2 ds (eq. 12: the
reference line is l = 0) and C_obs the obstacle cost of path_dp (eq. 10, corrected). The QP cost is
eq. 17: int qp_w_dl l'^2 + qp_w_ddl l''^2 + qp_w_dddl l'''^2 + qp_w_dp (l - g)^2 ds with g the DP
path, plus a small qp_w_l l^2 and end-state terms.

EHMPP (paper, section IV-A): W_Sm much larger than W_Re, so the path stays as straight as it can
(fewer steering corrections, less energy lost). Baseline: Apollo-EM-like: reference and
smoothness balanced, QP weights Apollo's path-QP defaults (planning.md: w_l 1, w_dl 20,
w_ddl 1000, w_dddl 50000, reference 100 per knot at 0.5 m) converted to per-metre (x 2).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

__all__ = ["PathConfig", "ehmpp_path_config", "baseline_path_config"]


@dataclass(frozen=True)
class PathConfig:
    """Path-stage parameters. Lengths in m, speeds in m/s, weights per metre of path."""

    # ---- lattice (path DP) ----
    n_levels: int = 4  # lattice stations ahead of the ego
    level_time_s: float = 1.5  # station spacing = clip(v * level_time_s, level_min_m, level_max_m)
    level_min_m: float = 8.0
    level_max_m: float = 25.0
    n_lateral: int = 9  # uniform lateral samples across the usable road (lane centres added)
    dp_sample_ds: float = 1.0  # spacing of collision / obstacle-cost samples along an edge
    # ---- path horizon and QP knots ----
    horizon_time_s: float = 8.0  # path length = clip(v * horizon_time_s, min, max) (>= lattice)
    path_min_length_m: float = 60.0
    path_max_length_m: float = 200.0
    qp_ds: float = 1.0  # QP knot spacing (raised if the knot count would exceed qp_max_knots)
    qp_max_knots: int = 151
    # ---- clearances ----
    road_margin_m: float = 0.2  # ego body to road edge, beyond half the ego width
    lat_d1_m: float = 1.0  # lateral clearance (body to box) above which an obstacle costs nothing
    lat_d2_m: float = 0.2  # lateral clearance below which a path is a collision (hard buffer)
    lon_buffer_m: float = 1.0  # longitudinal buffer: ego +- this is "alongside" an obstacle
    qp_obstacle_margin_m: float = 0.2  # corridor: body to box when passing (<= lat_d2_m)
    static_speed_mps: float = 0.5  # obstacles slower than this are steered around; faster: speed planner
    start_recover_m: float = 10.0  # if the ego starts outside its corridor, the bound reaches it over this
    # ---- DP weights (eq. 16, eq. 11) ----
    w_obs: float = 10.0  # W_Obs
    w_sm: float = 20.0  # W_Sm
    w_re: float = 1.0  # W_Re
    w_dl: float = 1.0  # w1 on l'^2
    w_ddl: float = 10.0  # w2 on l''^2
    w_dddl: float = 10.0  # w3 on l'''^2
    w_obs_lon: float = 1.0  # weight of the longitudinal (d1/d2 stop-distance) obstacle term
    obs_cost_cap: float = 100.0  # cap of the lateral obstacle cost per metre (finite tail near d2)
    # ---- QP weights (eq. 17) ----
    qp_w_l: float = 1.0
    qp_w_dl: float = 100.0  # w1
    qp_w_ddl: float = 5000.0  # w2
    qp_w_dddl: float = 200000.0  # w3
    qp_w_dp: float = 20.0  # w4 on (l - g)^2, g the DP path
    qp_w_end_dl: float = 1000.0  # end-state l' -> 0
    qp_w_end_ddl: float = 1000.0  # end-state l'' -> 0
    # ---- QP bounds ----
    max_dl: float = 2.0  # |l'| (Apollo's lateral_derivative_bound_default)
    max_road_wheel_rate: float = 0.45  # rad/s: 400 deg/s steering wheel / ratio 16
    jerk_speed_floor_mps: float = 2.0  # v used in the jerk bound never below this
    min_ddl_room: float = 0.02  # 1/m: l'' room kept even where |kappa_ref| ~ max_curvature
    dp_kinematic_slack: float = 2.0  # DP flags a lattice edge only beyond this x the QP's l''/l''' bounds

    def dddl_bound(self, v: float, wheelbase: float, relax: float = 0.0) -> float:
        """Bound on |l'''| (1/m^2) at speed v: road-wheel rate / wheelbase / v (v floored),
        relaxed by (1 + 2 relax): d(kappa)/dt = rate / wheelbase, d(kappa)/ds = that / v ~ l'''."""
        return self.max_road_wheel_rate / wheelbase / max(v, self.jerk_speed_floor_mps) * (1.0 + 2.0 * relax)

    def with_(self, **changes: float) -> "PathConfig":
        """A copy with some fields changed."""
        return replace(self, **changes)


def ehmpp_path_config() -> PathConfig:
    """EHMPP: W_Sm >> W_Re (straight, few steering corrections), smooth QP."""
    return PathConfig()


def baseline_path_config() -> PathConfig:
    """Apollo-EM-like baseline: balanced DP weights, Apollo path-QP defaults, no stop-distance term."""
    return PathConfig(
        w_sm=1.0, w_re=1.0, w_dl=10.0, w_ddl=100.0, w_dddl=0.0, w_obs_lon=0.0,
        qp_w_l=2.0, qp_w_dl=40.0, qp_w_ddl=2000.0, qp_w_dddl=100000.0, qp_w_dp=200.0,
    )
