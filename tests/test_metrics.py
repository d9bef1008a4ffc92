"""Unit tests of each metric on hand-made traces with answers computed by hand."""

from __future__ import annotations

import json
import math

import numpy as np
import polars as pl
import pytest

from metrics.summary import compute_metrics
from metrics.compare import compare
from metrics.energy import physical_energy, proxy_energy, with_steps
from metrics.histogram import accel_histogram, default_edges
from metrics.regen_band import regen_band
from metrics.safety import safety
from metrics.comfort import comfort
from planner.energy import trace_energy
from planner.vehicle import load_vehicle
from replay.sim.results import SCHEMA

VEH = load_vehicle("bolt_2020")


def table(driver: str, t, v, a, **extra) -> pl.DataFrame:
    """A results-table slice with the given columns (others neutral)."""
    n = len(t)
    cols = {c: [None] * n for c in SCHEMA}
    cols.update(driver=[driver] * n, tick=list(range(n)), t=list(map(float, t)),
                v=list(map(float, v)), a=list(map(float, a)))
    for c, default in (("s", 0.0), ("l", 0.0), ("x", 0.0), ("y", 0.0), ("yaw", 0.0), ("jerk", 0.0),
                       ("grade", 0.0), ("traction_w", 0.0), ("regen_w", 0.0), ("friction_w", 0.0),
                       ("aux_w", 0.0), ("battery_w", 0.0)):
        cols[c] = [default] * n
    cols.update(phase=["cruise"] * n, collision=[False] * n, collision_at_fault=[False] * n,
                red_violation=[False] * n,
                fallback_rung=[0] * n)
    for k, val in extra.items():
        cols[k] = list(val)
    return pl.DataFrame(cols, schema=SCHEMA)


def test_regen_band_thirty_percent_below():
    # 10 steps of 1 s: 3 below the band (-0.3), 5 inside (-1.0), 2 above (-4.0), then 5 cruising
    a = [-0.3] * 3 + [-1.0] * 5 + [-4.0] * 2 + [0.0] * 5 + [0.0]
    t = np.arange(len(a), dtype=float)
    df = with_steps(table("ehmpp", t, [10.0] * len(a), a))
    r = regen_band(df, VEH)["ehmpp"]
    assert r["below"] == pytest.approx(0.3)
    assert r["inside"] == pytest.approx(0.5)
    assert r["above"] == pytest.approx(0.2)
    assert r["decel_time_s"] == pytest.approx(10.0)
    # braking energy share: |a| v w with v = 10: 0.9 / (0.9 + 5 + 8)
    assert r["braking_energy"]["below"] == pytest.approx(0.9 / 13.9)
    assert r["braking_energy"]["above"] == pytest.approx(8.0 / 13.9)


def test_regen_band_threshold_excludes_noise():
    a = [-0.01] * 7 + [-1.0] * 3 + [0.0]
    df = with_steps(table("x", np.arange(11.0), [5.0] * 11, a))
    assert regen_band(df, VEH)["x"]["below"] == pytest.approx(0.0)
    assert regen_band(df, VEH, decel_threshold=0.0)["x"]["below"] == pytest.approx(0.7)


def test_histogram_known_trace():
    a = [-5.5, -4.9, -4.8, 0.1, 0.1, 0.2, 2.99, 3.0, 3.5, 0.0]
    t = np.arange(len(a), dtype=float) * 0.5
    h = accel_histogram(with_steps(table("d", t, [1.0] * len(a), a)))["d"]
    edges = default_edges()
    assert len(edges) == 33 and edges[0] == -5.0 and edges[-1] == 3.0
    counts = h["counts"]
    assert h["below_range"] == 1 and h["above_range"] == 1
    assert counts[0] == 2  # -4.9, -4.8 in [-5, -4.75)
    assert counts[20] == 4  # 0.1, 0.1, 0.2, 0.0 in [0, 0.25)
    assert counts[31] == 2  # 2.99 and 3.0 (last bin closed)
    assert sum(counts) == 8
    # time shares: every row weighs 0.5 s except the last (0 s)
    assert h["time_s"][20] == pytest.approx(1.5)
    assert sum(h["shares"]) == pytest.approx(1.0)


def test_proxy_energy_constant_accel_by_hand():
    # v = a t from 0 with a = 2 for 5 s: E = integral a * a t dt = a^2 T^2 / 2 = 50 J/kg
    t = np.linspace(0, 5, 51)
    a = np.full(51, 2.0)
    df = table("d", t, 2.0 * t, a, phase=["accelerate"] * 51)
    p = proxy_energy(with_steps(df))["d"]
    assert p["total"] == pytest.approx(50.0, rel=1e-12)
    assert p["by_phase"] == {"accelerate": pytest.approx(50.0)}


def test_physical_energy_is_trace_energy():
    rng = np.random.default_rng(3)
    t = np.arange(0, 60, 0.1)
    v = np.clip(10 + np.cumsum(rng.normal(0, 0.1, t.size)), 0, None)
    g = np.full(t.size, 0.02)
    df = table("d", t, v, np.gradient(v, t), grade=g)
    e = physical_energy(df, VEH)["d"]
    ref = trace_energy(t, v, None, g, VEH)
    assert e["net_kwh"] == pytest.approx(ref.net_kwh, rel=1e-12)
    assert e["wh_per_km"] == pytest.approx(ref.wh_per_km, rel=1e-12)


def test_min_ttc_and_gap_closing_scenario():
    # ego at 15 m/s closing on a car at 5 m/s; gaps 40, 30, 20 m -> TTC 4, 3, 2 s
    gaps = [40.0, 30.0, 20.0, None]
    closing = 10.0
    ttc = [g / closing if g is not None else None for g in gaps]
    df = table("d", [0, 1, 2, 3], [15] * 4, [0] * 4, gap_m=gaps, ttc_s=ttc,
               collision=[False, False, True, True], collision_at_fault=[False, False, True, True],
               red_violation=[False, True, False, False])
    s = safety(df)["d"]
    assert s["min_gap_m"] == pytest.approx(20.0)
    assert s["min_ttc_s"] == pytest.approx(2.0)
    assert s["collisions"] == 1 and s["collision_ticks"] == 2
    assert s["red_violations"] == 1
    assert s["contacts_by_recorded_traffic"] == 0


def test_collision_events_split_by_cause():
    # two contact events: the first caused by recorded traffic (not at fault at its onset),
    # the second by the ego; a second driver starting in contact counts from its own tick 0
    coll = [True, True, False, True, True, False]
    fault = [False, True, False, True, True, False]
    a = table("a", range(6), [5] * 6, [0] * 6, collision=coll, collision_at_fault=fault)
    b = table("b", range(2), [5] * 2, [0] * 2, collision=[True, True], collision_at_fault=[True, True])
    s = safety(pl.concat([a, b]))
    assert s["a"]["collisions"] == 1 and s["a"]["contacts_by_recorded_traffic"] == 1
    assert s["a"]["collision_events"] == 2 and s["a"]["collision_ticks"] == 4
    assert s["b"]["collisions"] == 1


def test_comfort_jerk_by_hand():
    # jerk 0 (tick 0), then +1, -1, +1 over 1 s steps (last step weight 0)
    df = with_steps(table("d", [0, 1, 2, 3], [5] * 4, [0, 1, 0, 1], jerk=[0, 1, -1, 1]))
    c = comfort(df)["d"]
    assert c["max_abs_jerk"] == 1.0
    assert c["rms_jerk"] == pytest.approx(1.0)
    assert c["max_accel"] == 1.0 and c["max_decel"] == 0.0


def test_compare_headline_relative_change():
    drivers = {}
    for name, below in (("ehmpp", 0.3), ("baseline", 0.4)):
        drivers[name] = {"energy": {"net_kwh": 1.0 if name == "ehmpp" else 1.25, "wh_per_km": 100.0},
                         "regen_band": {"below": below}, "progress": {"duration_s": 100.0},
                         "safety": {}, "comfort": {}}
    c = compare(drivers)
    assert c["headline"]["below_band_rel_change"] == pytest.approx(-0.25)
    assert c["headline"]["net_energy_rel_change"] == pytest.approx(-0.2)
    assert c["ehmpp_vs_baseline"]["energy.net_kwh"]["delta"] == pytest.approx(-0.25)


def test_compute_metrics_shape_and_valid_json():
    t = np.arange(0, 20, 0.1)
    v = np.clip(np.sin(t / 3) * 5 + 6, 0, None)
    a = np.gradient(v, t)
    parts = [table(d, t, v * k, a * k) for d, k in (("ehmpp", 1.0), ("baseline", 1.1), ("logged", 0.9))]
    df = pl.concat(parts)
    m = compute_metrics(df, {"log": "x.mcap", "vehicle": "bolt_2020", "drivers": {}}, VEH)
    text = json.dumps(m, allow_nan=False)
    assert "NaN" not in text
    for d in ("ehmpp", "baseline", "logged"):
        M = m["drivers"][d]
        assert set(M) >= {"energy", "regen_band", "accel_histogram", "safety", "progress", "comfort", "health"}
        assert set(M["energy"]) >= {"net_kwh", "wh_per_km", "traction_kwh", "regen_kwh",
                                    "friction_kwh", "aux_kwh", "proxy"}
        assert M["safety"]["min_gap_m"] is None  # no obstacle ever ahead
    assert "headline" in m["comparison"]
    # 1.1x the speed profile -> more proxy energy
    assert m["drivers"]["baseline"]["energy"]["proxy"] > m["drivers"]["ehmpp"]["energy"]["proxy"]
    assert math.isclose(m["drivers"]["baseline"]["energy"]["proxy"],
                        1.21 * m["drivers"]["ehmpp"]["energy"]["proxy"], rel_tol=1e-9)


def test_report_renders_md_json_html_from_numbers():
    from metrics.report import plain_summary, render, terminal_report

    t = np.arange(0, 30, 0.1)
    v = 8 + 2 * np.sin(t / 4)
    a = np.gradient(v, t)
    df = pl.concat([table(d, t, v * k, a * k) for d, k in (("ehmpp", 1.0), ("baseline", 1.2), ("logged", 1.1))])
    m = compute_metrics(df, {"log": "x.mcap", "vehicle": "bolt_2020", "drivers": {}}, VEH)
    lines = plain_summary(m)
    e, b = m["drivers"]["ehmpp"]["energy"]["net_kwh"], m["drivers"]["baseline"]["energy"]["net_kwh"]
    assert f"{abs(e - b) / b * 100:.1f}% less net battery energy" in lines[0]
    md = render(m, {"log_name": "x", "route_length_m": 1000.0, "dt": 0.1}, ["fig_speed.png"], "md")
    assert "| Energy (Wh/km) |" in md and "![Speed profiles](fig_speed.png)" in md
    rep = json.loads(render(m, {}, [], "json"))
    assert rep["summary"] == lines and rep["table"]["header"][-1] == "EHMPP vs baseline"
    assert "<table>" in render(m, {}, [], "html", base=None)
    assert "headline:" in terminal_report(m)


def test_same_distance_energy_by_hand():
    # A drives 10 m/s for 20 s (200 m), B 10 m/s for 10 s (100 m): common distance 100 m;
    # flat constant speed: power = (drag + rolling) v / eta + aux, energy over 100 m known
    from metrics.energy import same_distance
    from planner.energy import air_drag_force, rolling_force

    ta, tb = np.arange(0, 20.01, 0.1), np.arange(0, 10.01, 0.1)
    df = pl.concat([table("a", ta, [10.0] * ta.size, [0.0] * ta.size),
                    table("b", tb, [10.0] * tb.size, [0.0] * tb.size)])
    r = same_distance(df, VEH)
    assert r["distance_m"] == pytest.approx(100.0)
    p = (float(air_drag_force(10.0, VEH)) + float(rolling_force(0.0, VEH))) * 10 / VEH.drivetrain_efficiency
    expect = (p + VEH.aux_power_w) * 10.0 / 3.6e6
    assert r["net_kwh"]["a"] == pytest.approx(expect, rel=1e-6)
    assert r["net_kwh"]["b"] == pytest.approx(expect, rel=1e-6)
    assert r["time_s"]["a"] == pytest.approx(10.0)
