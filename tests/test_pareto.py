"""Non-dominated points and time matching (`metrics.pareto`, `metrics.sweep_summary`)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from metrics.pareto import curve, interpolate, non_dominated, saving_pct
from metrics.sweep_summary import summarise

finite = st.floats(min_value=1.0, max_value=1e4, allow_nan=False, allow_infinity=False)


def test_non_dominated_by_hand():
    t = [100.0, 120.0, 110.0, 130.0, 115.0]
    e = [150.0, 120.0, 160.0, 125.0, 130.0]
    # (110, 160) is beaten by (100, 150); (130, 125) by (120, 120)
    assert non_dominated(t, e) == [0, 4, 1]
    assert curve(t, e) == ([100.0, 115.0, 120.0], [150.0, 130.0, 120.0])
    assert non_dominated([1.0, 1.0], [2.0, 2.0]) == [0]  # a duplicate keeps the first
    assert non_dominated([float("nan"), 2.0], [1.0, 3.0]) == [1]


def test_interpolate_by_hand():
    t, e = [100.0, 120.0, 140.0], [150.0, 130.0, 125.0]
    assert interpolate(t, e, 110.0).value == pytest.approx(140.0)
    assert interpolate(t, e, 130.0).value == pytest.approx(127.5)
    assert interpolate(t, e, 100.0).value == 150.0 and interpolate(t, e, 140.0).value == 125.0
    out = interpolate(t, e, 99.0)
    assert out.value is None and "outside the curve's range" in out.reason
    assert interpolate([], [], 10.0).value is None
    assert saving_pct(90.0, 100.0) == pytest.approx(-10.0) and saving_pct(None, 1.0) is None


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=12), finite)
def test_never_extrapolates(points, t):
    times, energies = [p[0] for p in points], [p[1] for p in points]
    ts, es = curve(times, energies)
    # the curve: time increasing, energy strictly decreasing, every point non-dominated
    assert all(a < b for a, b in zip(ts, ts[1:])) and all(a > b for a, b in zip(es, es[1:]))
    for tt, ee in zip(ts, es):
        assert not any((t2 <= tt and e2 <= ee) and (t2 < tt or e2 < ee) for t2, e2 in points)
    m = interpolate(times, energies, t)
    if t < ts[0] or t > ts[-1]:
        assert m.value is None and m.reason
    else:
        assert m.value is not None and m.reason is None
        k = max(i for i in range(len(ts)) if ts[i] <= t)  # bracketing curve points
        j = min(i for i in range(len(ts)) if ts[i] >= t)
        assert min(es[k], es[j]) - 1e-9 <= m.value <= max(es[k], es[j]) + 1e-9
        assert min(es) - 1e-9 <= m.value <= max(es) + 1e-9


def _row(planner, cruise, t, e, completed=True):
    return {"planner": planner, "cruise": cruise, "trip_time_s": t, "wh_per_km_normalised": e,
            "completed": completed}


def test_summarise_by_hand():
    rows = [_row("ehmpp", "50", 140.0, 100.0), _row("ehmpp", "70", 120.0, 110.0),
            _row("ehmpp", "limit", 110.0, 120.0), _row("ehmpp", "v_opt", 121.0, 109.0),
            _row("ehmpp", "30", 200.0, 90.0, completed=False),
            _row("baseline", "50", 138.0, 105.0), _row("baseline", "70", 118.0, 118.0),
            _row("baseline", "limit", 115.0, 125.0)]
    logged = _row("logged", "recorded", 130.0, 115.0)
    s = summarise(rows, logged, {"ehmpp": "v_opt", "baseline": "limit"})
    tm = s["time_matched"]
    # EHMPP at 115 s: halfway between (110, 120) and (120, 110) -> 115 Wh/km vs 125
    assert tm["reference"] == "baseline@limit" and tm["trip_time_s"] == 115.0
    assert tm["ehmpp_wh_per_km"] == pytest.approx(115.0) and tm["saving_pct"] == pytest.approx(-8.0)
    tl = s["time_matched_logged"]
    # EHMPP at 130 s: between (121, 109) and (140, 100)
    assert tl["ehmpp_wh_per_km"] == pytest.approx(109.0 - 9.0 * 9.0 / 19.0)
    assert tl["saving_pct"] == pytest.approx(saving_pct(109.0 - 81.0 / 19.0, 115.0))
    sm = {m["cruise"]: m["saving_pct"] for m in s["speed_matched"]}
    assert sm["limit"] == pytest.approx(-4.0) and sm["50"] == pytest.approx(saving_pct(100.0, 105.0))
    assert "30" not in s["non_dominated"]["ehmpp"]  # not completed: not on the curve
    assert s["non_dominated"]["ehmpp"] == ["limit", "70", "v_opt", "50"]
    # baseline default faster than every EHMPP run: null with a reason, never extrapolated
    rows2 = [r for r in rows if r["cruise"] != "limit" or r["planner"] == "baseline"]
    s2 = summarise(rows2, logged, {"ehmpp": "v_opt", "baseline": "limit"})
    assert s2["time_matched"]["ehmpp_wh_per_km"] is None and "outside" in s2["time_matched"]["reason"]
    # ... then the other way round: the baseline at EHMPP's default trip time (121 s)
    te = s2["time_matched_ehmpp_default"]
    want = 118.0 + (121.0 - 118.0) / (138.0 - 118.0) * (105.0 - 118.0)
    assert te["baseline_wh_per_km"] == pytest.approx(want)
    assert te["saving_pct"] == pytest.approx(saving_pct(109.0, want))
    assert not math.isnan(te["saving_pct"])


def test_pareto_figure_takes_extra_curves():
    from metrics.pareto_figure import pareto_figure

    runs = [dict(_row("ehmpp", c, t, e), default=c == "v_opt") for c, t, e in
            (("50", 140.0, 100.0), ("v_opt", 121.0, 109.0), ("limit", 110.0, 120.0))]
    runs.append(dict(_row("baseline", "limit", 108.0, 125.0), default=True))
    sweep = {"runs": runs, "logged": _row("logged", "recorded", 130.0, 115.0), "log_name": "x",
             "time_matched": {"trip_time_s": 108.0}}
    fig = pareto_figure(sweep, extra_curves=[{"label": "oracle frontier", "trip_time_s": [110.0, 140.0],
                                              "wh_per_km": [100.0, 90.0]}])
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "oracle frontier" in labels and "recorded driver" in labels
    assert "ehmpp default (v_opt)" in labels and "baseline default (limit)" in labels


def test_time_match_within_the_trip_time_tolerance():
    """Arrival times that differ by less than max(1 s, 0.25 %) are equal trip time (signals make
    both planners arrive at "466 s"): the curve's end point is used and its offset reported;
    beyond the tolerance the match stays null (never extrapolated)."""
    from metrics.sweep_summary import time_matched_sentence, time_tolerance

    assert time_tolerance(100.0) == 1.0 and time_tolerance(1000.0) == pytest.approx(2.5)
    rows = [_row("ehmpp", "60", 466.3, 84.1), _row("ehmpp", "50", 589.0, 82.7),
            _row("ehmpp", "v_opt", 466.4, 93.8), _row("baseline", "limit", 465.8, 112.7),
            _row("baseline", "60", 466.0, 85.4)]
    s = summarise(rows, None, {"ehmpp": "v_opt", "baseline": "limit"})
    tm = s["time_matched"]
    assert tm["ehmpp_wh_per_km"] == pytest.approx(84.1) and tm["time_offset_s"] == pytest.approx(0.5)
    assert tm["saving_pct"] == pytest.approx(saving_pct(84.1, 112.7))
    assert tm["matched_runs"] == ["60"]
    assert "ehmpp@60, 0.5 s longer" in time_matched_sentence({**s, "runs": rows})
    # 1.5 s slower than the baseline default at 465.8 s: outside the 1.16 s tolerance
    rows[0] = _row("ehmpp", "60", 467.3, 84.1)
    rows[2] = _row("ehmpp", "v_opt", 467.4, 93.8)
    s = summarise(rows, None, {"ehmpp": "v_opt", "baseline": "limit"})
    assert s["time_matched"]["ehmpp_wh_per_km"] is None and "outside" in s["time_matched"]["reason"]
    # an interpolated match has offset 0
    rows = [_row("ehmpp", "a", 100.0, 90.0), _row("ehmpp", "b", 120.0, 80.0), _row("baseline", "limit", 110.0, 95.0)]
    tm = summarise(rows, None, {"ehmpp": "v_opt", "baseline": "limit"})["time_matched"]
    assert tm["ehmpp_wh_per_km"] == pytest.approx(85.0) and tm["time_offset_s"] == 0.0
    assert tm["matched_runs"] == ["a", "b"]  # the headline names the runs it read the value from
    assert "between ehmpp@a and ehmpp@b" in time_matched_sentence({"time_matched": tm, "runs": rows})
