"""Speed QP + fallback: bounds from decisions, constraint residuals, clipping, the failure ladder."""

from __future__ import annotations

import numpy as np
import pytest

from planner.config import baseline_config, ehmpp_config
from planner.fallback import closed_form_stop, solve_with_fallback
from planner.phases import select_phase
from planner.speed_dp import build_dp_problem, solve_speed_dp
from planner.speed_qp import build_speed_qp, finalize_decisions
from planner.st_graph import StGraph, StRegion
from planner.types import FallbackRung
from planner.vehicle import load_vehicle

VEH = load_vehicle()


def _graph(cfg, regions, limit=15.0):
    t = np.arange(cfg.n_knots) * cfg.dt_s
    return StGraph(t, regions(t), np.array([0.0, 500.0]), np.array([limit, limit]), np.zeros(2), 300.0)


def _solve(cfg, g, v0, a0=0.0):
    ph = select_phase(v0, g, VEH, cfg)
    dp = solve_speed_dp(build_dp_problem(g, ph, v0, a0, VEH, cfg))
    finalize_decisions(g, np.interp(g.t, dp.t, dp.s))
    return solve_with_fallback(lambda r: build_speed_qp(g, dp, ph, v0, a0, VEH, cfg, relax=r), v0, a0, VEH)


@pytest.mark.parametrize("cfg", [ehmpp_config(), baseline_config()], ids=["ehmpp", "baseline"])
def test_stop_wall_residuals(cfg) -> None:
    g = _graph(cfg, lambda t: [StRegion("stop:a", "stop_line", "stop_line", np.full(len(t), 60.0),
                                        np.full(len(t), 64.0), 0.0, "stop")])
    out, setup = _solve(cfg, g, 12.0)
    assert out.rung == FallbackRung.NOMINAL
    assert out.s.max() <= 60.0 - cfg.safety.stop_buffer_m + 1e-3
    assert out.v.min() >= -1e-6 and out.v.max() <= 15.0 + 1e-3
    assert out.a.min() >= -VEH.max_decel_mps2 - 1e-3 and out.a.max() <= VEH.max_accel_mps2 + 1e-3
    # dynamics residual: s integrates v
    v_mid = 0.5 * (out.v[1:] + out.v[:-1])
    assert np.max(np.abs(np.diff(out.s) - v_mid * cfg.dt_s)) < 0.05


def test_follow_bound_keeps_time_gap() -> None:
    cfg = ehmpp_config()
    vl = 8.0
    g = _graph(cfg, lambda t: [StRegion("L", "obstacle", "along", 30.0 + vl * t, 34.5 + vl * t, vl, "follow")])
    out, _ = _solve(cfg, g, 12.0)
    gap = cfg.safety.min_gap_m + cfg.safety.time_gap_s * vl
    assert np.all(out.s <= 30.0 + vl * g.t - gap + 1e-3)


def test_initial_acceleration_clipped() -> None:
    cfg = ehmpp_config()
    g = _graph(cfg, lambda t: [])
    out, setup = _solve(cfg, g, 10.0, a0=9.0)  # a0 far above max_accel
    assert out.rung == FallbackRung.NOMINAL
    assert out.a[0] <= VEH.max_accel_mps2 + 1e-9
    assert "clipped" in (out.reason or "")


def test_conflicting_bounds_fall_back_to_stop() -> None:
    cfg = ehmpp_config()
    # An overtake lower bound above a stop upper bound at the same time: nothing is feasible.
    def regions(t):
        a = StRegion("stop:a", "stop_line", "stop_line", np.full(len(t), 20.0), np.full(len(t), 24.0), 0.0, "stop")
        b = StRegion("X", "obstacle", "crossing", np.full(len(t), 30.0), np.full(len(t), 35.0), 0.0, "overtake")
        return [a, b]
    g = _graph(cfg, regions)
    ph = select_phase(10.0, g, VEH, cfg)
    dp = solve_speed_dp(build_dp_problem(g, ph, 10.0, 0.0, VEH, cfg))
    out, _ = solve_with_fallback(lambda r: build_speed_qp(g, dp, ph, 10.0, 0.0, VEH, cfg, relax=r), 10.0, 0.0, VEH)
    assert out.rung in (FallbackRung.RELAXED, FallbackRung.FALLBACK_STOP)
    assert out.reason and "conflict" in out.reason
    assert np.all(np.isfinite(out.v)) and out.v.min() >= 0


def test_closed_form_stop() -> None:
    s, v, a, j = closed_form_stop(10.0, 0.0, 81, 0.1, 3.0, 8.0)
    assert v[-1] == 0.0 and np.all(v >= 0) and a.min() >= -3.0 - 1e-12
    # Distance: ramp 3/8 s then constant 3 m/s^2 -> close to v^2 / (2 a) + ramp correction
    assert 10.0 ** 2 / 6.0 < s[-1] < 10.0 ** 2 / 6.0 + 10.0 * 3.0 / 8.0


def test_load_config_toml(tmp_path) -> None:
    from planner.config import load_config
    p = tmp_path / "c.toml"
    p.write_text('name = "baseline"\nhorizon_s = 8.0\n[safety]\nmin_gap_m = 6\n[qp_weights.cruise]\nw_ref = 42.0\n')
    cfg = load_config(p)
    assert cfg.name == "baseline" and not cfg.strategy.energy_aware
    assert cfg.safety.min_gap_m == 6.0 and isinstance(cfg.safety.min_gap_m, float)
    assert cfg.qp_weights["cruise"].w_ref == 42.0
    assert cfg.qp_weights["accelerate"].w_ref == baseline_config().qp_weights["accelerate"].w_ref


@pytest.mark.parametrize("text,key", [("bogus = 1\n", "bogus"), ("[safety]\nmin_gapm = 3\n", "safety.min_gapm"),
                                      ("[qp_weights.coast]\nw_ref = 1\n", "qp_weights.coast"),
                                      ("[strategy]\nenergy_aware = 3\n", "strategy.energy_aware")])
def test_load_config_rejects_unknown_or_bad_keys(tmp_path, text, key) -> None:
    from planner.config import load_config
    from planner.errors import UserError
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(UserError) as err:
        load_config(p)
    assert key in str(err.value) and str(p) in str(err.value)


def test_make_planner_names() -> None:
    from planner.errors import UserError
    from planner.pipeline import make_planner
    assert make_planner("EHMPP", VEH).config.strategy.energy_aware
    assert not make_planner("baseline", VEH).config.strategy.energy_aware
    with pytest.raises(UserError):
        make_planner("apollo", VEH)
