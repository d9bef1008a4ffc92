"""Fleet statistics (metrics.fleet): savings, bootstrap intervals and fleet totals, against
values worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from metrics.fleet import bootstrap_ci, describe, fleet_summary, log_row


def metrics(e_kwh: float, b_kwh: float, e_km: float, b_km: float, e_s: float, b_s: float,
            *, collisions: int = 0, sd: tuple[float, float] | None = None) -> dict:
    def drv(kwh: float, km: float, s: float, coll: int) -> dict:
        return {"energy": {"net_kwh": kwh, "wh_per_km": kwh * 1e6 / (km * 1e3)},
                "progress": {"distance_m": km * 1e3, "duration_s": s, "completed": True},
                "safety": {"collisions": coll, "contacts_by_recorded_traffic": 0, "red_violations": 0}}
    m = {"log": "x.mcap", "drivers": {"ehmpp": drv(e_kwh, e_km, e_s, collisions), "baseline": drv(b_kwh, b_km, b_s, 0)},
         "comparison": {}}
    if sd is not None:
        m["comparison"]["same_distance"] = {"net_kwh": {"ehmpp": sd[0], "baseline": sd[1]}}
    return m


def test_log_row_savings_by_hand() -> None:
    r = log_row("a", metrics(0.9, 1.2, 10.0, 12.0, 600.0, 580.0, sd=(0.9, 1.0)))
    assert r["energy_saving_pct"] == pytest.approx(25.0)  # (1.2 - 0.9) / 1.2
    assert r["wh_per_km_saving_pct"] == pytest.approx(10.0)  # 90 vs 100 Wh/km
    assert r["same_distance_saving_pct"] == pytest.approx(10.0)
    assert r["trip_time_delta_s"] == pytest.approx(20.0)
    assert r["normalised_saving_pct"] is None  # not in these metrics: missing, not zero
    single = {"log": "s", "drivers": {"ehmpp": metrics(1, 1, 1, 1, 1, 1)["drivers"]["ehmpp"]}, "comparison": {}}
    assert log_row("s", single)["energy_saving_pct"] is None


def test_fleet_wh_per_km_is_total_energy_over_total_distance() -> None:
    rows = [log_row("a", metrics(1.0, 2.0, 10.0, 10.0, 100, 100)),
            log_row("b", metrics(3.0, 3.0, 30.0, 20.0, 100, 100, collisions=2))]
    s = fleet_summary(rows, [{"log": "c", "path": "c.mcap", "error": "c.mcap: not an MCAP file"}])
    e, b = s["drivers"]["ehmpp"], s["drivers"]["baseline"]
    assert e["wh_per_km"] == pytest.approx(4.0e6 / 40e3)  # 100 Wh/km, not the mean of 100 and 100
    assert b["wh_per_km"] == pytest.approx(5.0e6 / 30e3)  # 166.7, while the per-log mean is 175
    assert s["fleet_wh_per_km_saving_pct"] == pytest.approx(100 * (1 - 100 / (5e6 / 30e3)))
    assert e["collisions"] == 2 and b["collisions"] == 0
    assert s["counts"] == {"logs": 3, "replayed": 2, "failed": 1}
    assert s["failed"][0]["error"].endswith("not an MCAP file")
    assert s["fleet"]["energy_saving_pct"]["mean"] == pytest.approx(25.0)  # 50 % and 0 %


def test_bootstrap_ci_brackets_mean_deterministic_and_degenerate_cases() -> None:
    x = np.random.default_rng(1).normal(10.0, 2.0, 40)
    ci = bootstrap_ci(x)
    assert ci == bootstrap_ci(x)  # seeded
    assert ci[0] < x.mean() < ci[1]
    # the percentile interval of the mean is about mean +- 1.96 s / sqrt(n)
    half = 1.96 * x.std(ddof=1) / np.sqrt(x.size)
    assert ci[0] == pytest.approx(x.mean() - half, abs=0.25 * half)
    assert ci[1] == pytest.approx(x.mean() + half, abs=0.25 * half)
    assert bootstrap_ci([3.0, 3.0, 3.0]) == (3.0, 3.0)
    assert bootstrap_ci([1.0]) is None
    d = describe([1.0, None, 3.0, float("nan")])
    assert d["n"] == 2 and d["mean"] == 2.0 and d["median"] == 2.0 and d["ci95"][0] >= 1.0
