"""Traffic in the other lanes, for the path stage: where a swerve would meet a moving vehicle.

The path DP/QP avoid static obstacles only; moving ones are the speed stage's (follow, yield),
but only those on the chosen path. A swerve round a stalled or parked car into a lane with
traffic in it (a car coming up from behind, a stream of cars) would then be planned as if that
lane were empty, and the speed stage cannot yield to a car that is faster and behind.

`traffic_ghosts` turns each vehicle or cyclist that keeps to another lane (not overlapping the
ego lane, moving along the route) into static boxes in its lane over the stations where the ego
would be while that vehicle is alongside it, predicted at constant velocity against three ego
motions (holding its speed, braking at the comfort deceleration to a stop, and speeding up at
``accel_mps2``: a stopped ego waiting for a gap still drives its path later) over
``horizon_s``. "Alongside" is a bumper-to-bumper distance below ``gap_m + gap_s * |dv|`` (the
closing speed buys time to be out of the way). The path stage adds them to its static obstacles,
so the ego swerves only through gaps it can use and otherwise stays in its lane and stops.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from planner.reference_line import ReferenceLine
from planner.types import Obstacle


@dataclass(frozen=True)
class TrafficGhostConfig:
    """How far around a vehicle in another lane the ego must not be while it is alongside."""

    horizon_s: float = 8.0
    step_s: float = 0.2
    gap_m: float = 2.0  # bumper to bumper, at equal speeds
    gap_s: float = 1.0  # plus this much per m/s of speed difference
    max_lateral_mps: float = 0.5  # faster sideways than this: changing lanes (the speed stage's)
    piece_m: float = 10.0  # longest ghost box (curved roads)
    accel_mps2: float = 1.5  # the third ego motion: moving off / speeding up at this


def traffic_ghosts(ref: ReferenceLine, obstacles: Sequence[Obstacle], s_ego: float, v0: float,
                   ego_length: float, lane_width: float, comfort_decel: float, static_speed: float,
                   cfg: TrafficGhostConfig = TrafficGhostConfig()) -> list[Obstacle]:
    """Static boxes (kind ``static``, id ``<id>@lane``) where the ego must not be in another lane's
    traffic (module docstring); empty if none."""
    movers = [o for o in obstacles if o.kind in ("vehicle", "cyclist") and abs(o.v) >= static_speed]
    if not movers:
        return []
    t = np.arange(0.0, cfg.horizon_s + 1e-9, cfg.step_s)
    v0 = max(float(v0), 0.0)
    b = max(float(comfort_decel), 0.1)
    tau = np.minimum(t, v0 / b)
    acc = cfg.accel_mps2
    ego_s = np.stack([s_ego + v0 * t, s_ego + v0 * tau - 0.5 * b * tau * tau,
                      s_ego + v0 * t + 0.5 * acc * t * t])  # (3 motions, n_t)
    ego_v = np.stack([np.full(t.shape, v0), np.maximum(v0 - b * t, 0.0), v0 + acc * t])
    s_o, l_o = ref.to_frenet(np.array([o.x for o in movers]), np.array([o.y for o in movers]), s_hint=s_ego)
    _, _, heading, _, _ = ref.evaluate(np.atleast_1d(s_o))
    out: list[Obstacle] = []
    for k, o in enumerate(movers):
        rel = o.yaw - heading[k]
        v_s, v_l = o.v * np.cos(rel), o.v * np.sin(rel)
        half_lat = 0.5 * (o.length * abs(np.sin(rel)) + o.width * abs(np.cos(rel)))
        if abs(v_l) > cfg.max_lateral_mps or abs(l_o[k]) - half_lat < 0.5 * lane_width:
            continue  # changing lanes, or in the ego lane: the speed stage's
        obs_s = s_o[k] + v_s * t
        near = np.abs(obs_s[None, :] - ego_s) < (0.5 * (ego_length + o.length) + cfg.gap_m
                                                 + cfg.gap_s * np.abs(v_s - ego_v))
        if not near.any():
            continue
        stations = ego_s[near]
        lo, hi = float(stations.min()) - 0.5, float(stations.max()) + 0.5
        n_piece = max(int(np.ceil((hi - lo) / cfg.piece_m)), 1)
        edges = np.linspace(lo, hi, n_piece + 1)
        mid = 0.5 * (edges[1:] + edges[:-1])
        _, _, th, _, _ = ref.evaluate(mid)
        xc, yc = ref.to_cartesian(mid, np.full(mid.shape, float(l_o[k])))
        for i in range(n_piece):
            out.append(Obstacle(f"{o.id}@lane", "static", float(xc[i]), float(yc[i]), float(th[i]), 0.0,
                                float(edges[i + 1] - edges[i]), float(o.width)))
    return out
