"""`metrics.optimality.gap_closed`: the share of the baseline's normalised-energy gap to the
oracle a planner closes, by hand, and its refusals (not time-matched, no baseline gap)."""

from __future__ import annotations

import pytest

from metrics.optimality import gap_closed, optimality_gap
from planner.vehicle import load_vehicle

VEH = load_vehicle()


def _driver(net_kwh: float, dist: float, dur: float) -> dict:
    return {"energy": {"net_kwh": net_kwh, "distance_m": dist}, "progress": {"distance_m": dist, "duration_s": dur}}


def test_gap_closed_by_hand():
    # 4 km in 300 s, all ending at standstill (no end-state credit): Wh/km = kWh * 250
    drivers = {"baseline": _driver(0.48, 4000.0, 300.0), "ehmpp": _driver(0.44, 4010.0, 300.0),
               "ehmpp_spat": _driver(0.38, 3990.0, 300.4), "oracle": _driver(0.32, 4000.0, 300.0),
               "logged": _driver(0.50, 3500.0, 300.0)}
    v_end = {d: 0.0 for d in drivers}
    opt = optimality_gap(drivers, v_end, {"ok": True, "match": "baseline"}, VEH)
    out = gap_closed(drivers, v_end, opt, VEH)
    e_b, e_o = 480.0 / 4.0, 320.0 / 4.0
    assert out["pct"]["ehmpp"] == pytest.approx(100 * (e_b - 440.0 / 4.01) / (e_b - e_o))
    assert out["pct"]["ehmpp_spat"] == pytest.approx(100 * (e_b - 380.0 / 3.99) / (e_b - e_o))
    assert "logged" not in out["pct"] and "baseline" not in out["pct"] and out["reference"] == "baseline"


def test_gap_closed_refuses_what_is_not_time_matched():
    drivers = {"baseline": _driver(0.48, 4000.0, 300.0), "ehmpp_spat": _driver(0.30, 3700.0, 300.0),
               "oracle": _driver(0.32, 4000.0, 300.0)}
    v_end = {d: 0.0 for d in drivers}
    opt = optimality_gap(drivers, v_end, {"ok": True, "match": "baseline"}, VEH)
    out = gap_closed(drivers, v_end, opt, VEH)
    assert out["pct"]["ehmpp_spat"] is None and "not comparable" in out["reasons"]["ehmpp_spat"]
    # no oracle at all: every planner gets a reason, never a number
    opt = optimality_gap({k: v for k, v in drivers.items() if k != "oracle"}, v_end, {"ok": False, "reason": "x"}, VEH)
    out = gap_closed({k: v for k, v in drivers.items() if k != "oracle"}, v_end, opt, VEH)
    assert out["pct"]["ehmpp_spat"] is None
