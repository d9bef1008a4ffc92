"""Planner configuration: frozen dataclasses with documented defaults, TOML loading, and the two
tunings (`ehmpp_config()`, `baseline_config()`) of the one shared pipeline.

Both planners run the same code; they differ only by the values here:

* EHMPP (paper, sections III-IV): energy-aware targets (`strategy.energy_aware = True`): the
  reference speed is min(V_OPT(grade), limit) (``strategy.cruise = "v_opt"``), the acceleration
  term pulls toward a_acc_opt in the accelerate phase and toward -a_dec_opt in the decelerate
  phase (regen band), d1/d2 come from `planner.targets.stop_distances` at the current speed; in
  the path costs W_Sm >> W_Re.
* Baseline (Apollo-EM-like): reference speed = the limit (``strategy.cruise = "limit"``),
  acceleration pulled toward 0 (comfort), Apollo's speed weights (v_ref 100, accel 1, jerk 3),
  FIXED safety distances for the obstacle cost, no regen-aware target. Same hard safety
  constraints and the same failure handling.

TOML layout mirrors the dataclasses: top-level scalars of `PlannerConfig`, then tables
``[st_grid]``, ``[phase]``, ``[safety]``, ``[strategy]``, ``[skip]``, ``[spat]``, ``[path]``,
``[dp_weights.accelerate]`` / ``.cruise`` / ``.decelerate``, ``[qp_weights.<phase>]``,
``[clearance]`` (`planner.clearance.ClearanceConfig`: speed-dependent passing clearance, the same
in both default configs) and ``[emergency]`` (`planner.emergency.EmergencyConfig`).
Any unknown key raises `UserError` naming it.

Cruise-speed policy, ``strategy.cruise`` (`planner.cruise`): the speed a planner cruises at,
independent of the rest of its tuning, so both planners can be compared at the same speed:

* ``"limit"``: the posted limit (baseline default);
* ``"v_opt"``: min(V_OPT(grade), limit), the paper's optimal cruise speed (EHMPP default);
* a speed in km/h (``cruise = 60`` or ``"60"``): min(60 km/h, limit);
* a fraction of the limit (``"0.9 limit"``), the fraction in (0, 1].

Never above the limit, whatever the policy. Example::

    name = "baseline"
    [strategy]
    cruise = "0.9 limit"
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, Iterator

from planner.clearance import ClearanceConfig
from planner.cruise import parse_cruise
from planner.emergency import EmergencyConfig
from planner.errors import UserError
from planner.toml_file import read_toml
from planner.path_config import PathConfig, baseline_path_config, ehmpp_path_config


@dataclass(frozen=True)
class StGridConfig:
    """Speed-DP grid. Columns every ``dt_s`` over the horizon; uniform rows every ``ds_m`` (the
    incoming speed of a node is then a multiple of ds/dt, its acceleration a multiple of
    ds/dt^2). ``max_rows`` caps the grid: ds grows when the reachable range is long."""

    dt_s: float = 1.0  # column spacing, s
    ds_m: float = 1.0  # row spacing (minimum), m
    max_rows: int = 80  # rows cap (ds is enlarged to stay below it)
    a_min_mps2: float = -4.0  # DP acceleration range (Apollo: [-4, 2])
    a_max_mps2: float = 2.0


@dataclass(frozen=True)
class SpeedWeights:
    """Weights of one phase's speed cost (paper eq. 19-23).

    ``w_ref`` (v - v_target)^2, ``w_acc`` (a - a_target)^2 where a_target is the phase target
    (a_acc_opt / 0 / -a_dec_opt for EHMPP, 0 for the baseline), ``w_jerk`` jerk^2,
    ``w_obs`` the obstacle cost scale A of eq. 18, ``w_over`` speed above the limit (DP only),
    ``w_progress`` (QP only) pulls s toward the corridor's top min(s_hi(t), v_target t): without
    it a v_ref term alone prefers crawling toward a stop line over arriving and waiting."""

    w_ref: float
    w_acc: float
    w_jerk: float
    w_obs: float = 50.0
    w_over: float = 200.0
    w_progress: float = 0.0  # QP only: (s - min(s_hi, v_target t))^2, Apollo's "reach as far as allowed"


def _ehmpp_dp() -> dict[str, SpeedWeights]:
    return {"accelerate": SpeedWeights(w_ref=2.0, w_acc=20.0, w_jerk=0.5),
            "cruise": SpeedWeights(w_ref=5.0, w_acc=1.0, w_jerk=0.5),
            "decelerate": SpeedWeights(w_ref=2.0, w_acc=5.0, w_jerk=0.5)}


def _ehmpp_qp() -> dict[str, SpeedWeights]:
    # Paper eq. 24-26: cruise is (almost) only the reference-speed term; the small jerk weight
    # lets the jerk BOUNDS shape the ramps, so decelerations start in the regen band instead of
    # creeping in through 0..0.5 m/s^2.
    return {"accelerate": SpeedWeights(w_ref=2.0, w_acc=50.0, w_jerk=0.1),
            "cruise": SpeedWeights(w_ref=10.0, w_acc=0.2, w_jerk=0.1),
            "decelerate": SpeedWeights(w_ref=5.0, w_acc=20.0, w_jerk=0.1)}


@dataclass(frozen=True)
class PhaseConfig:
    """Phase selection thresholds (see `planner.phases` for the rule).

    ``band_mps``: below the target by more than this -> accelerate, above by more -> decelerate.
    ``trigger_decel_mps2``: used only when the strategy is not energy aware: the fixed comfort
    deceleration b of the baseline: its d1 = (v^2 - v_f^2) / (2 b) for the decelerate phase and
    its stopping envelope (`planner.phases.envelope_speed`).
    ``exit_factor``/``exit_margin_m``: hysteresis: once decelerating for a stop/lead, stay while
    gap <= d1 * exit_factor + exit_margin_m."""

    band_mps: float = 1.0
    trigger_decel_mps2: float = 2.5
    exit_factor: float = 1.3
    exit_margin_m: float = 5.0


@dataclass(frozen=True)
class SafetyConfig:
    """Hard safety (identical for both planners by default) and the obstacle-cost distances.

    The hard follow gap (bumper to bumper) is ``min_gap_m + time_gap_s * v_obstacle``; stop lines
    are held ``stop_buffer_m`` before the line (front bumper). ``lateral_margin_m`` widens the
    ego half width when deciding whether an obstacle footprint overlaps the path.
    ``energy-aware`` d1/d2 come from the vehicle model; otherwise ``fixed_d1_m``/``fixed_d2_m``
    (metres beyond the hard gap) are used (Apollo: a 20 m quadratic safety zone)."""

    min_gap_m: float = 4.0
    time_gap_s: float = 1.0
    stop_buffer_m: float = 1.0
    lateral_margin_m: float = 0.4
    static_lateral_margin_m: float = 0.1  # statics: the path stage already keeps its clearance
    overtake_margin_m: float = 5.0  # pass ahead of a crossing obstacle only with this margin
    overtake_time_s: float = 1.0  # ... and be ahead of it this long before it arrives
    # Yellow: stop only if this deceleration suffices, otherwise go through. 3.05 m/s^2 is the
    # deceleration the ITE yellow-interval formula (1 s + v / (2 * 3.05)) assumes, so a driver
    # that cannot stop at it can clear the line within a yellow timed that way (no dilemma zone:
    # with 2.0 a fast approach went through, then met red short of the line and braked at 7 m/s^2).
    yellow_comfort_decel_mps2: float = 3.05
    terminal_brake_mps2: float = 3.0  # end of the horizon must be able to stop at this decel
    fixed_d1_m: float = 20.0
    fixed_d2_m: float = 0.0
    static_speed_mps: float = 0.3  # obstacles slower than this are static
    a_lat_max_mps2: float = 2.0  # curvature speed limit v <= sqrt(a_lat / |kappa|)
    jerk_min_mps3: float = -4.0  # QP jerk bounds (Apollo: -4 / +2)
    jerk_max_mps3: float = 2.0


@dataclass(frozen=True)
class StrategyConfig:
    """Strategy switches: ``energy_aware`` turns on the paper's targets (a_acc_opt, a_dec_opt,
    d1/d2 from the vehicle model); ``cruise`` is the cruise-speed policy (module docstring)."""

    energy_aware: bool = True
    cruise: str = "v_opt"  # "limit" | "v_opt" | km/h | "<fraction> limit"; never above the limit
    # EHMPP's v_target = min(V_OPT(grade), limit) can sit far below the limit (V_OPT ~ 20 m/s on
    # the flat, lower uphill): with a floor f > 0 it is max(that, f * limit). 0 = the paper.
    v_target_floor_frac: float = 0.0
    # The paper's V_OPT balances P_opt against the road load INCLUDING F_slope, so on a climb it
    # collapses (Bolt: 6.4 m/s at +5%). Physically the climbing work m g dh is the same at any
    # speed; slowing down saves only drag while auxiliary energy per km grows, so the grade-aware
    # target loses energy per km (measured on hilly_wltc). With this on (default), climbs keep the
    # flat-road V_OPT, descents keep the paper's higher V_OPT(grade) (store energy as speed
    # instead of braking). False = the paper's V_OPT(grade) everywhere.
    climb_at_flat_v_opt: bool = True
    # Beyond the paper (off by default, so the paper's EHMPP stays reproducible; the planner
    # `ehmpp_spat` turns both on): ``spat`` uses the signals' SPaT timing (`planner.spat`: a red
    # with a known end is a time window, the approach is shaped to cross after green); ``coast``
    # lets the speed stage coast (no traction, no regen: `planner.coasting`) where SPaT says the
    # line ahead will not be green on arrival, and into a lower speed limit or curve ahead.
    spat: bool = False
    coast: bool = False


@dataclass(frozen=True)
class SpatConfig:
    """The signal-aware approach (`planner.spat`, used with ``strategy.spat = true``).

    ``window_margin_s``: a red's line opens this long after its earliest end (``min_end_s``);
    ``lookahead_m``: signals up to this far ahead shape the approach; ``min_speed_mps``: no glide
    or coast below this speed (below it the ego stops as without SPaT); ``coast_slack_s``: coast
    when coasting from now reaches the line at most this long after it opens (earlier: hold the
    speed and coast later); ``w_coast``: speed-QP weight of the coasting acceleration target;
    ``safe_decel_mps2``: until a red's earliest end the plan stays able to stop before the line at
    this deceleration after ``brake_delay_s`` (the approach speed and the speed DP's hard rule),
    so a red that outlasts its promise is met with a stop about this hard.
    ``limit_lookahead_m`` (with ``strategy.coast``): lower speed limits and curves up to this far
    ahead are met by coasting into them (`planner.coasting.coast_into_limits`); 0 = off."""

    window_margin_s: float = 1.0
    lookahead_m: float = 400.0
    min_speed_mps: float = 3.0
    coast_slack_s: float = 2.0
    w_coast: float = 20.0
    safe_decel_mps2: float = 3.0  # until a red's earliest end the ego can stop at this deceleration
    brake_delay_s: float = 0.6  # ... after this long at its speed (the jerk-limited ramp into braking)
    limit_lookahead_m: float = 800.0


@dataclass(frozen=True)
class SkipConfig:
    """When to skip the path DP/QP: no static obstacle within ``lookahead_m`` ahead of the ego
    nearer than ``lateral_m`` to the reference line, and the ego within ``ego_l_m`` of it."""

    enabled: bool = True
    lookahead_m: float = 120.0
    lateral_m: float = 4.0
    ego_l_m: float = 0.3


@dataclass(frozen=True)
class PlannerConfig:
    """Everything one planner needs besides the vehicle."""

    name: str = "ehmpp"
    horizon_s: float = 8.0
    dt_s: float = 0.1  # trajectory / speed-QP knot spacing
    path_length_min_m: float = 60.0  # the chosen path covers max(this, v*horizon + margin, d1)
    qp_solver: str = "pj_ipm"  # planner.pj_backends name: "pj_ipm" (structured IPM, the default), "piqp", qpsolvers names
    st_grid: StGridConfig = field(default_factory=StGridConfig)
    dp_weights: dict[str, SpeedWeights] = field(default_factory=_ehmpp_dp)
    qp_weights: dict[str, SpeedWeights] = field(default_factory=_ehmpp_qp)
    phase: PhaseConfig = field(default_factory=PhaseConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    strategy: StrategyConfig = field(default_factory=StrategyConfig)
    skip: SkipConfig = field(default_factory=SkipConfig)
    spat: SpatConfig = field(default_factory=SpatConfig)
    path: PathConfig = field(default_factory=ehmpp_path_config)
    clearance: ClearanceConfig = field(default_factory=ClearanceConfig)  # same for both planners
    emergency: EmergencyConfig = field(default_factory=EmergencyConfig)

    @property
    def n_knots(self) -> int:
        """Trajectory points: horizon / dt + 1 (81 by default)."""
        return int(round(self.horizon_s / self.dt_s)) + 1


def ehmpp_config() -> PlannerConfig:
    """The paper's energy-aware tuning (defaults of `PlannerConfig`)."""
    return PlannerConfig()


def ehmpp_spat_config() -> PlannerConfig:
    """EHMPP with the signal-aware approach and coasting (``strategy.spat`` and
    ``strategy.coast`` on): the planner `ehmpp_spat`, beyond the paper."""
    base = ehmpp_config()
    return replace(base, name="ehmpp_spat", strategy=replace(base.strategy, spat=True, coast=True))


def baseline_config() -> PlannerConfig:
    """Apollo-EM-like tuning of the same pipeline: cruise at the limit, accelerate/jerk toward 0,
    fixed safety distances, no regen-aware target and no regen envelope: it brakes for a stop on
    the hard s bounds (stop line, terminal stoppability) with comfort terms a^2, j^2, as Apollo's
    piecewise-jerk speed optimizer does. Its phases only label the motion."""
    apollo = SpeedWeights(w_ref=100.0, w_acc=1.0, w_jerk=3.0)
    dp = SpeedWeights(w_ref=5.0, w_acc=1.0, w_jerk=0.5)
    return PlannerConfig(
        name="baseline",
        dp_weights={"accelerate": dp, "cruise": dp, "decelerate": dp},
        qp_weights={"accelerate": apollo, "cruise": apollo, "decelerate": apollo},
        strategy=StrategyConfig(energy_aware=False, cruise="limit"),
        path=baseline_path_config(),
    )


def default_config(name: str) -> PlannerConfig:
    """The default tuning of built-in planner ``name`` (ehmpp, ehmpp_spat or baseline; anything
    else gets EHMPP's)."""
    return {"baseline": baseline_config, "ehmpp_spat": ehmpp_spat_config}.get(name, ehmpp_config)()


_PHASES = ("accelerate", "cruise", "decelerate")
_STRING_OR_NUMBER = {"strategy.cruise"}  # a policy name or a speed in km/h


def _apply(obj: Any, table: dict[str, Any], source: str, prefix: str) -> Any:
    """A copy of dataclass ``obj`` with ``table`` applied; unknown keys and wrong types -> UserError."""
    known = {f.name: f for f in fields(obj)}
    changes: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if key not in known:
            raise UserError(source, f"unknown config key '{dotted}'")
        cur = getattr(obj, key)
        if key in ("dp_weights", "qp_weights") and isinstance(value, dict):
            new = dict(cur)
            for ph, sub in value.items():
                if ph not in _PHASES or not isinstance(sub, dict):
                    raise UserError(source, f"unknown config key '{dotted}.{ph}' (phases: {', '.join(_PHASES)})")
                new[ph] = _apply(cur[ph], sub, source, f"{dotted}.{ph}.")
            changes[key] = new
        elif is_dataclass(cur) and isinstance(value, dict):
            changes[key] = _apply(cur, value, source, f"{dotted}.")
        elif is_dataclass(cur) or isinstance(value, dict):
            raise UserError(source, f"config key '{dotted}' must be a table" if is_dataclass(cur)
                            else f"config key '{dotted}' is not a table")
        else:
            if isinstance(cur, bool):
                if not isinstance(value, bool):
                    raise UserError(source, f"config key '{dotted}' must be true/false, got {value!r}")
            elif isinstance(cur, (int, float)):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise UserError(source, f"config key '{dotted}' must be a number, got {value!r}")
                value = type(cur)(value) if isinstance(cur, float) or float(value).is_integer() else value
            elif dotted in _STRING_OR_NUMBER and isinstance(value, (int, float)) and not isinstance(value, bool):
                value = f"{value:g}"
            elif isinstance(cur, str) and not isinstance(value, str):
                raise UserError(source, f"config key '{dotted}' must be a string, got {value!r}")
            changes[key] = value
    return replace(obj, **changes)


def config_planner(path: str | Path, planners: tuple[str, ...], known: tuple[str, ...]) -> str:
    """The planner a config file is for: its ``name`` (default ``ehmpp``). `UserError` naming the
    file when that is no known planner or one that is not among ``planners`` (being run)."""
    named = read_toml(path, "config file").get("name", "ehmpp")
    if not isinstance(named, str) or named not in known:
        raise UserError(path, f"config key 'name' = {named!r} is not a planner; known planners: "
                              f"{', '.join(known)}")
    if named not in planners:
        raise UserError(path, f"config is for planner {named!r}, which is not being run "
                              f"(--planners {','.join(planners)})")
    return named


def load_config(path: str | Path, base: PlannerConfig | None = None) -> PlannerConfig:
    """Read a TOML file over ``base`` (default: the `default_config` of the planner the file's
    ``name`` gives, EHMPP's without one). Unknown keys, wrong types or unreadable files raise
    `UserError` naming the file and the key."""
    p = Path(path)
    data = read_toml(p, "config file")
    if base is None:
        base = default_config(str(data.get("name", "ehmpp")))
    cfg = _apply(base, data, str(p), "")
    check_config(cfg, p)
    return cfg


# Keys that are signed by nature (the lower ends of ranges): they must be < 0; every other
# number of a config is a weight, length, duration, speed, count or factor and must be >= 0.
_NEGATIVE = ("st_grid.a_min_mps2", "safety.jerk_min_mps3")
# ... and these must be > 0 (a zero step, horizon or upper limit cannot plan anything).
_POSITIVE = ("horizon_s", "dt_s", "path_length_min_m", "st_grid.dt_s", "st_grid.ds_m", "st_grid.max_rows",
             "st_grid.a_max_mps2", "safety.jerk_max_mps3", "safety.terminal_brake_mps2",
             "safety.yellow_comfort_decel_mps2", "safety.a_lat_max_mps2", "phase.trigger_decel_mps2",
             "phase.exit_factor", "path.n_levels", "path.level_time_s", "path.level_min_m",
             "path.level_max_m", "path.n_lateral", "path.dp_sample_ds", "path.horizon_time_s",
             "path.path_min_length_m", "path.path_max_length_m", "path.qp_ds", "path.qp_max_knots",
             "path.max_dl", "path.max_road_wheel_rate", "path.jerk_speed_floor_mps")


def _leaves(obj: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(dotted key, value) of every scalar of a config, nested tables and phase weights included."""
    for f in fields(obj):
        val = getattr(obj, f.name)
        if is_dataclass(val):
            yield from _leaves(val, f"{prefix}{f.name}.")
        elif isinstance(val, dict):
            for k, sub in val.items():
                yield from _leaves(sub, f"{prefix}{f.name}.{k}.")
        else:
            yield f"{prefix}{f.name}", val


def qp_solver_names() -> list[str]:
    """QP backends usable here (`planner.pj_backends`): PIQP's direct path, the structured IPM
    ``pj_ipm`` and whatever qpsolvers finds installed."""
    from planner import pj_backends

    return pj_backends.names()


def check_config(cfg: PlannerConfig, source: str | Path) -> None:
    """`UserError` naming ``source`` and the key for a value no planner can use: NaN or infinite
    numbers, negative weights/lengths/durations, zero steps, inverted ranges, a QP solver that is
    not installed. Called by `load_config`, so a config is checked before any replay work."""
    for key, val in _leaves(cfg):
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            continue
        if not math.isfinite(val):
            raise UserError(source, f"config key '{key}' must be a finite number, got {val!r}")
        if key in _NEGATIVE:
            if val >= 0:
                raise UserError(source, f"config key '{key}' must be < 0, got {val!r}")
        elif key in _POSITIVE:
            if val <= 0:
                raise UserError(source, f"config key '{key}' must be > 0, got {val!r}")
        elif val < 0:
            raise UserError(source, f"config key '{key}' must be >= 0, got {val!r}")
    vals = dict(_leaves(cfg))
    for lo, hi in (("path.level_min_m", "path.level_max_m"),
                   ("path.path_min_length_m", "path.path_max_length_m"),
                   ("path.lat_d2_m", "path.lat_d1_m")):
        if vals[lo] > vals[hi]:
            raise UserError(source, f"config key '{lo}' ({vals[lo]:g}) must not exceed '{hi}' ({vals[hi]:g})")
    if cfg.strategy.v_target_floor_frac > 1:
        raise UserError(source, f"config key 'strategy.v_target_floor_frac' must be in [0, 1], "
                                f"got {cfg.strategy.v_target_floor_frac!r}")
    if cfg.dt_s > cfg.horizon_s:
        raise UserError(source, f"config key 'dt_s' ({cfg.dt_s:g}) must not exceed 'horizon_s' ({cfg.horizon_s:g})")
    if abs(cfg.horizon_s / cfg.st_grid.dt_s - round(cfg.horizon_s / cfg.st_grid.dt_s)) > 1e-9:
        raise UserError(source, "config key 'st_grid.dt_s' must divide 'horizon_s'")
    parse_cruise(cfg.strategy.cruise, f"{source}: config key 'strategy.cruise'")
    solvers = qp_solver_names()
    if cfg.qp_solver not in solvers:
        raise UserError(source, f"config key 'qp_solver': {cfg.qp_solver!r} is not an installed QP "
                                f"solver; installed: {', '.join(solvers)}")


def with_cruise(cfg: PlannerConfig, cruise: str | float) -> PlannerConfig:
    """A copy of ``cfg`` with the cruise policy ``cruise`` (validated; `UserError` if unknown)."""
    policy = parse_cruise(cruise, "cruise")
    return replace(cfg, strategy=replace(cfg.strategy, cruise=policy.label))
