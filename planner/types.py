"""Plain data exchanged with a planner: the request it is given and the trajectory it returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Sequence

import numpy as np

from planner.route import Route


class Phase(str, Enum):
    """Motion phase of the paper (section IV): each selects its own speed cost function."""

    ACCELERATE = "accelerate"
    CRUISE = "cruise"
    DECELERATE = "decelerate"


class FallbackRung(int, Enum):
    """Which rung of the failure-handling ladder produced a plan."""

    NOMINAL = 0  # DP + QP solved as posed
    RELAXED = 1  # QP retried once with relaxed bounds
    FALLBACK_STOP = 2  # last good path + closed-form stop at bounded deceleration
    EMERGENCY = 3  # keeping the gap needs more than the comfort deceleration: up to max_decel at once


@dataclass(frozen=True)
class EgoState:
    """Ego vehicle state in the world frame (SI units, yaw in rad)."""

    x: float
    y: float
    yaw: float
    v: float
    a: float = 0.0
    kappa: float = 0.0


@dataclass(frozen=True)
class Obstacle:
    """One perceived object at the planning time. ``kind`` is vehicle/pedestrian/cyclist/static."""

    id: str
    kind: str
    x: float
    y: float
    yaw: float
    v: float
    length: float
    width: float


@dataclass(frozen=True)
class Signal:
    """A traffic signal with its stop line at arc length ``s_m`` along the route."""

    id: str
    s_m: float
    state: str  # "red" | "yellow" | "green"


@dataclass(frozen=True)
class PlanningRequest:
    """Everything one planning cycle needs. ``s_hint`` is the ego's previous route arc length, used
    to keep the projection on the right branch of a self-approaching route."""

    ego: EgoState
    route: Route
    obstacles: Sequence[Obstacle] = ()
    signals: Sequence[Signal] = ()
    t: float = 0.0
    s_hint: float | None = None


@dataclass
class Diagnostics:
    """What a planner did and why; consumed by the replay table and the Rerun recording."""

    phase: Phase = Phase.CRUISE
    fallback_rung: FallbackRung = FallbackRung.NOMINAL
    fallback_reason: str | None = None
    stage_ms: dict[str, float] = field(default_factory=dict)  # reference_line, path_dp, path_qp, speed_dp, speed_qp, total
    solver: dict[str, dict[str, Any]] = field(default_factory=dict)  # per QP: status, iterations, objective
    # Path stage (all in the reference line's frame: s is route arc length, l lateral offset, left +)
    lattice_s: np.ndarray | None = None  # (K,) stations of the DP lattice
    lattice_l: np.ndarray | None = None  # (K, M) lateral samples per station
    dp_path_s: np.ndarray | None = None
    dp_path_l: np.ndarray | None = None
    corridor_s: np.ndarray | None = None
    corridor_lo: np.ndarray | None = None
    corridor_hi: np.ndarray | None = None
    qp_path_s: np.ndarray | None = None
    qp_path_l: np.ndarray | None = None
    # Speed stage (t from the planning time, s along the chosen path from the ego)
    st_obstacles: list[dict[str, Any]] = field(default_factory=list)  # {id, decision, t, s_lo, s_hi}
    st_decisions: dict[str, str] = field(default_factory=dict)  # obstacle/stop-line id -> stop|follow|yield|overtake|ignore
    speed_dp_t: np.ndarray | None = None
    speed_dp_s: np.ndarray | None = None
    speed_qp_t: np.ndarray | None = None
    speed_qp_s: np.ndarray | None = None
    speed_limit: np.ndarray | None = None  # along speed_qp_t
    targets: dict[str, float] = field(default_factory=dict)  # v_opt, a_acc_opt, a_dec_opt, d1, d2 used


@dataclass
class Trajectory:
    """A plan at fixed dt (default 0.1 s over 8 s, 81 points). ``s`` is route arc length."""

    t: np.ndarray
    s: np.ndarray
    l: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    kappa: np.ndarray
    v: np.ndarray
    a: np.ndarray
    jerk: np.ndarray
    phase: Phase
    diagnostics: Diagnostics
