"""Degraded planners are flagged loudly (metrics.json, report.md/html, console); every report
format has the same header lines; the console explains '-' and shows distance and completion."""

from __future__ import annotations

import polars as pl

from metrics.report import header_line, render, terminal_report, warnings
from metrics.summary import DEGRADED_SHARE, health, overall_health


def _ticks(driver: str, n: int, relaxed: int, stop: int) -> pl.DataFrame:
    rung = [1] * relaxed + [2] * stop + [0] * (n - relaxed - stop)
    return pl.DataFrame({"driver": [driver] * n, "t": [0.1 * k for k in range(n)], "v": [5.0] * n,
                         "a": [0.0] * n, "fallback_rung": rung,
                         "cycle_ms": [1.0] * n})


def test_fallbacks_above_the_share_make_a_driver_degraded() -> None:
    df = pl.concat([_ticks("ehmpp", 100, 4, 2), _ticks("baseline", 100, 3, 1)])
    h = health(df)
    assert DEGRADED_SHARE == 0.05
    assert h["ehmpp"]["fallback_share"] == 0.06 and h["ehmpp"]["degraded"] is True
    assert "6.0% of its 100 planning ticks (relaxed 4, stop 2" in h["ehmpp"]["degraded_reason"]
    assert "not a valid comparison" in h["ehmpp"]["degraded_reason"]
    assert h["baseline"]["fallback_share"] == 0.04 and h["baseline"]["degraded"] is False
    assert h["baseline"]["degraded_reason"] is None
    top = overall_health({d: {"health": m} for d, m in h.items()})
    assert top == {"degraded": True, "reasons": [h["ehmpp"]["degraded_reason"]]}


def _metrics(degraded: bool) -> dict:
    drv = {}
    for d in ("ehmpp", "baseline"):
        drv[d] = {"energy": {"wh_per_km": 150.0, "net_kwh": 0.5, "traction_kwh": 0.6, "regen_kwh": 0.1,
                             "friction_kwh": 0.01, "aux_kwh": 0.02, "proxy": 1.0},
                  "progress": {"duration_s": 100.0, "distance_m": 3000.0, "mean_speed_mps": 30.0,
                               "completed": d == "ehmpp", "behind_m": 0.0 if d == "ehmpp" else 40.0},
                  "regen_band": {"below": 0.2, "inside": 0.7, "above": 0.1, "band_mps2": [0.5, 2.0]},
                  "safety": {"min_gap_m": None, "min_ttc_s": None, "collisions": 0, "red_violations": 0},
                  "comfort": {"max_abs_jerk": 1.0, "rms_jerk": 0.5, "max_accel": 1.0, "max_decel": 1.0},
                  "health": {"fallbacks": {"total": 0}}}
    reason = "ehmpp fell back on 80.0% of its 100 planning ticks: its numbers are not a valid comparison"
    return {"log": "x.mcap", "vehicle": "bolt_2020", "mode": "closed-loop", "drivers": drv,
            "comparison": {"headline": {}}, "health": {"degraded": degraded, "reasons": [reason] if degraded else []}}


def test_reports_and_console_say_loudly_when_degraded() -> None:
    info = {"log_name": "x", "window_s": [0.0, 100.0], "route_length_m": 3000.0, "dt": 0.1}
    m = _metrics(True)
    assert warnings(m) == ["WARNING: " + m["health"]["reasons"][0] + "."]
    md = render(m, info, [], "md")
    html = render(m, info, [], "html")
    term = terminal_report(m)
    for text in (md, html, term):
        assert "WARNING: ehmpp fell back on 80.0%" in text and "not a valid comparison" in text
    clean = _metrics(False)
    assert "WARNING" not in render(clean, info, [], "md") + terminal_report(clean)


def test_html_has_the_header_lines_of_the_markdown_report() -> None:
    info = {"log_name": "x", "window_s": [0.0, 100.0], "route_length_m": 3000.0, "dt": 0.1}
    m = _metrics(False)
    plain = header_line(m, info)
    assert plain == "Log x.mcap, vehicle bolt_2020, mode closed-loop, drive time 0.0-100.0 s, route 3.00 km, dt 0.1 s."
    md = render(m, info, [], "md")
    html = render(m, info, [], "html")
    assert plain.replace("x.mcap", "`x.mcap`").replace("bolt_2020", "`bolt_2020`") in md
    assert plain.replace("x.mcap", "<code>x.mcap</code>").replace("bolt_2020", "<code>bolt_2020</code>") in html


def test_console_explains_dash_and_shows_distance_and_completion() -> None:
    term = terminal_report(_metrics(False))
    assert "-: no value (Min gap: no vehicle was seen ahead of that driver)" in term
    rows = {ln.split("  ")[0]: ln for ln in term.splitlines()}
    assert "3.000" in rows["Distance (km)"]
    assert "yes" in rows["Completed"] and "no" in rows["Completed"]
