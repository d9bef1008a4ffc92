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


def rich_metrics(e: dict, b: dict, *, oracle_s: float | None = None, gaps: dict | None = None,
                 sd_time: tuple[float, float] | None = None) -> dict:
    """metrics.json with per-model scoring, normalised energy and (optionally) an oracle: ``e``
    and ``b``: {kwh, norm, km, s, phys_kwh, phys_norm} of EHMPP and the baseline."""
    def drv(x: dict) -> dict:
        wh = lambda kwh: kwh * 1e6 / (x["km"] * 1e3)  # noqa: E731
        return {"energy": {"net_kwh": x["kwh"], "wh_per_km": wh(x["kwh"]), "net_kwh_normalised": x["norm"],
                           "wh_per_km_normalised": wh(x["norm"]),
                           "scoring": {"paper": {"net_kwh": x["kwh"], "wh_per_km": wh(x["kwh"]),
                                                 "normalised_net_kwh": x["norm"]},
                                       "physical": {"net_kwh": x["phys_kwh"], "wh_per_km": wh(x["phys_kwh"]),
                                                    "normalised_net_kwh": x["phys_norm"]}}},
                "progress": {"distance_m": x["km"] * 1e3, "duration_s": x["s"], "completed": True},
                "safety": {"collisions": 0, "contacts_by_recorded_traffic": 0, "red_violations": 0}}
    m = {"log": "x.mcap", "drivers": {"ehmpp": drv(e), "baseline": drv(b)}, "comparison": {}}
    if sd_time is not None:
        m["comparison"]["same_distance"] = {"net_kwh": {"ehmpp": e["kwh"], "baseline": b["kwh"]},
                                            "time_s": {"ehmpp": sd_time[0], "baseline": sd_time[1]}}
    if oracle_s is not None:
        m["drivers"]["oracle"] = {"progress": {"duration_s": oracle_s, "distance_m": e["km"] * 1e3},
                                  "energy": {"net_kwh": 0.5}}
        m["comparison"]["optimality_gap"] = gaps
    return m


E = dict(kwh=0.8, norm=0.75, km=10.0, s=610.0, phys_kwh=0.7, phys_norm=0.66)
B = dict(kwh=1.0, norm=1.0, km=10.0, s=600.0, phys_kwh=0.8, phys_norm=0.8)


def test_log_row_per_scoring_model_normalised_and_trip_time_by_hand() -> None:
    r = log_row("a", rich_metrics(E, B, sd_time=(590.0, 596.0)))
    assert r["paper_energy_saving_pct"] == pytest.approx(20.0)  # (1.0 - 0.8) / 1.0
    assert r["paper_normalised_saving_pct"] == pytest.approx(25.0)  # (1.0 - 0.75) / 1.0
    assert r["normalised_saving_pct"] == pytest.approx(25.0)
    assert r["physical_energy_saving_pct"] == pytest.approx(12.5)  # (0.8 - 0.7) / 0.8
    assert r["physical_wh_per_km_saving_pct"] == pytest.approx(12.5)  # same distance: same ratio
    assert r["physical_normalised_saving_pct"] == pytest.approx(17.5)  # (0.8 - 0.66) / 0.8
    assert r["trip_time_delta_s"] == pytest.approx(10.0)  # 610 - 600: the saving cost 10 s
    assert r["same_distance_trip_delta_s"] == pytest.approx(-6.0)  # 590 - 596
    assert r["ehmpp_wh_per_km_normalised"] == pytest.approx(75.0)  # 0.75 kWh over 10 km
    # nothing to say without a sweep or an oracle: missing, not zero
    assert r["time_matched_saving_pct"] is None and r["ehmpp_optimality_gap_pct"] is None
    assert r["ehmpp_oracle_trip_delta_s"] is None


def test_time_matched_saving_from_the_sweep_flips_its_sign() -> None:
    sweep = {"time_matched": {"reference": "baseline@limit", "trip_time_s": 600.0, "saving_pct": -7.5},
             "time_matched_ehmpp_default": {"reference": "ehmpp@v_opt", "trip_time_s": 640.0, "saving_pct": -9.0}}
    r = log_row("a", rich_metrics(E, B), sweep)
    assert r["time_matched_saving_pct"] == pytest.approx(7.5)  # sweep.json: negative = EHMPP used less
    assert r["time_matched_trip_time_s"] == 600.0 and r["time_matched_reference"] == "baseline@limit"
    assert r["time_matched_trip_delta_s"] == 0.0  # matched: the same trip time by construction
    sweep["time_matched"]["time_offset_s"] = 0.8  # EHMPP's curve end, 0.8 s slower, taken as equal
    assert log_row("a", rich_metrics(E, B), sweep)["time_matched_trip_delta_s"] == pytest.approx(0.8)
    sweep["time_matched"]["saving_pct"] = None  # EHMPP's curve does not reach the baseline's time
    r = log_row("a", rich_metrics(E, B), sweep)
    assert r["time_matched_saving_pct"] == pytest.approx(9.0) and r["time_matched_trip_time_s"] == 640.0
    assert r["time_matched_reference"] == "ehmpp@v_opt" and r["time_matched_trip_delta_s"] == 0.0
    # the baseline's curve end 1.5 s longer than EHMPP's default trip: EHMPP minus baseline -1.5 s
    sweep["time_matched_ehmpp_default"]["time_offset_s"] = 1.5
    assert log_row("a", rich_metrics(E, B), sweep)["time_matched_trip_delta_s"] == pytest.approx(-1.5)


def test_optimality_gap_per_driver_beside_the_oracle_trip_time() -> None:
    m = rich_metrics(E, B, oracle_s=600.0, gaps={"ehmpp": 12.0, "baseline": 30.0, "logged": None})
    r = log_row("a", m)
    assert r["ehmpp_optimality_gap_pct"] == 12.0 and r["baseline_optimality_gap_pct"] == 30.0
    assert r["ehmpp_oracle_trip_delta_s"] == pytest.approx(10.0)  # 610 s vs the oracle's 600 s
    assert r["baseline_oracle_trip_delta_s"] == pytest.approx(0.0)
    assert r["logged_optimality_gap_pct"] is None and r["logged_oracle_trip_delta_s"] is None


def test_fleet_statistics_per_model_with_the_trip_time_of_the_same_logs() -> None:
    b = dict(B)
    rows = [log_row("a", rich_metrics(E, b, oracle_s=600.0, gaps={"ehmpp": 10.0, "baseline": 20.0})),
            log_row("b", rich_metrics(dict(E, s=630.0, phys_kwh=0.6), b, oracle_s=600.0,
                                      gaps={"ehmpp": 14.0, "baseline": 22.0})),
            log_row("c", rich_metrics(dict(E, s=700.0), b), {"time_matched": {"saving_pct": -4.0, "trip_time_s": 600.0}})]
    s = fleet_summary(rows, [])
    f = s["fleet"]
    # physical net saving: 12.5 %, 25 % (0.6 vs 0.8), 12.5 %
    assert f["physical_energy_saving_pct"]["mean"] == pytest.approx((12.5 + 25.0 + 12.5) / 3)
    assert f["physical_energy_saving_pct"]["median"] == pytest.approx(12.5)
    # beside it, the trip-time differences of the same logs: +10, +30, +100 s
    assert f["physical_energy_saving_pct"]["trip_time"]["mean"] == pytest.approx(140.0 / 3)
    # the oracle gap only in a and b, and its trip time only over a and b: +10 and +30 s
    assert f["ehmpp_optimality_gap_pct"]["n"] == 2 and f["ehmpp_optimality_gap_pct"]["mean"] == pytest.approx(12.0)
    assert f["ehmpp_optimality_gap_pct"]["trip_time"]["mean"] == pytest.approx(20.0)
    assert f["baseline_optimality_gap_pct"]["trip_time"]["mean"] == pytest.approx(0.0)
    assert f["time_matched_saving_pct"]["n"] == 1 and f["time_matched_saving_pct"]["mean"] == pytest.approx(4.0)
    assert f["time_matched_saving_pct"]["ci95"] is None  # one log: no interval
    assert f["time_matched_saving_pct"]["trip_time"]["mean"] == 0.0
    assert "trip_time" not in f["trip_time_delta_s"]
    # fleet normalised Wh/km: total normalised energy over total distance
    assert s["drivers"]["ehmpp"]["wh_per_km_normalised"] == pytest.approx(3 * 0.75e6 / 30e3)
    assert s["fleet_wh_per_km_normalised_saving_pct"] == pytest.approx(25.0)
    assert s["fleet_trip_time_delta_s"] == pytest.approx(610 + 630 + 700 - 1800)


def test_summary_markdown_puts_trip_time_beside_savings_and_names_what_is_missing() -> None:
    from metrics.fleet_report import fleet_markdown, fleet_text

    rows = [log_row("a", rich_metrics(E, B)), log_row("b", rich_metrics(dict(E, s=630.0), B))]
    s = fleet_summary(rows, [])
    md = fleet_markdown(s)
    line = next(ln for ln in md.splitlines() if ln.startswith("| End-state normalised saving, physical scoring"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2:5] == ["2", "17.50", "17.50"] and cells[6] == "+20.0"  # +10 s and +30 s
    assert "Not in any log:" in md and "replay with --oracle" in md and "ehmpp sweep" in md
    assert "Saving at equal trip time" not in md.split("Not in any log:")[0]  # no empty rows
    assert "fleet Wh/km, normalised" in md
    assert "End-state normalised saving, physical scoring (%)" in fleet_text(s)


S = dict(kwh=0.65, norm=0.6, km=10.2, s=610.0, phys_kwh=0.6, phys_norm=0.55)
NO_ORACLE = "baseline: no oracle: --time: no profile covers 4534.0 m in exactly 299.9 s on this grid"


def spat_metrics(closed: dict, *, oracle_wh: float | None = 50.0, reasons: dict | None = None,
                 sd_time: tuple[float, float, float] = (590.0, 600.0, 596.0), spat_red: int = 0) -> dict:
    """rich_metrics plus an ehmpp_spat driver, the gap closed and the same-distance times
    (ehmpp, ehmpp_spat, baseline)."""
    m = rich_metrics(E, B, oracle_s=610.0, gaps={"ehmpp": 1.0, "ehmpp_spat": 1.0, "baseline": 1.0})
    m["drivers"]["ehmpp_spat"] = rich_metrics(S, B)["drivers"]["ehmpp"]
    m["drivers"]["ehmpp_spat"]["safety"]["red_violations"] = spat_red
    m["comparison"]["gap_closed"] = closed
    m["comparison"]["optimality"] = {"oracle_normalised_wh_per_km": oracle_wh,
                                     "gap_closed": {"reasons": reasons or {}, "reference": "baseline"}}
    m["comparison"]["same_distance"] = {"net_kwh": {}, "time_s": dict(zip(("ehmpp", "ehmpp_spat", "baseline"), sd_time))}
    return m


def test_gap_closed_and_spat_against_ehmpp_per_log_by_hand() -> None:
    r = log_row("a", spat_metrics({"ehmpp": 20.0, "ehmpp_spat": 45.0}))
    assert r["ehmpp_spat_gap_closed_pct"] == 45.0 and r["ehmpp_gap_closed_pct"] == 20.0
    assert r["ehmpp_spat_gap_closed_trip_delta_s"] == pytest.approx(10.0)  # 610 s vs the baseline's 600 s
    assert r["ehmpp_spat_gap_closed_reason"] is None and r["oracle_wh_per_km_normalised"] == 50.0
    # normalised Wh/km: SPaT 0.6 kWh / 10.2 km = 58.82, EHMPP 75.0: 21.57 % less
    assert r["spat_normalised_saving_pct"] == pytest.approx(100 * (75.0 - 0.6e6 / 10.2e3) / 75.0)
    assert r["spat_trip_delta_s"] == pytest.approx(10.0)  # 600 - 590 s to the common distance
    assert r["spat_trip_time_pct"] == pytest.approx(100 * 10.0 / 590.0)
    assert r["ehmpp_spat_wh_per_km_normalised"] == pytest.approx(0.6e6 / 10.2e3)
    assert r["ehmpp_spat_red_violations"] == 0 and r["ehmpp_spat_collisions"] == 0
    # an oracle that could not be matched: missing with its reason, never zero
    r = log_row("b", spat_metrics({"ehmpp": None, "ehmpp_spat": None}, oracle_wh=None,
                                  reasons={"ehmpp": NO_ORACLE, "ehmpp_spat": NO_ORACLE}))
    assert r["ehmpp_spat_gap_closed_pct"] is None and r["ehmpp_spat_gap_closed_trip_delta_s"] is None
    assert r["ehmpp_spat_gap_closed_reason"] == NO_ORACLE and r["oracle_wh_per_km_normalised"] is None
    # no ehmpp_spat, no oracle asked for: nothing to explain
    plain = log_row("c", rich_metrics(E, B))
    assert plain["ehmpp_spat_gap_closed_pct"] is None and plain["ehmpp_spat_gap_closed_reason"] is None
    assert plain["spat_trip_time_pct"] is None and plain["ehmpp_spat_net_kwh"] is None


def test_fleet_gap_closed_with_its_interval_spat_totals_and_tables(tmp_path) -> None:
    import polars as pl

    from jobs.summary import summary_table
    from jobs.tasks import LogOutcome
    from metrics.fleet_report import fleet_markdown, fleet_text

    ms = [spat_metrics({"ehmpp": 20.0, "ehmpp_spat": 40.0}),
          spat_metrics({"ehmpp": 22.0, "ehmpp_spat": 50.0}, sd_time=(590.0, 580.0, 596.0), spat_red=1),
          spat_metrics({"ehmpp": None, "ehmpp_spat": None}, oracle_wh=None,
                       reasons={"ehmpp": NO_ORACLE, "ehmpp_spat": NO_ORACLE})]
    rows = [log_row(n, m) for n, m in zip("abc", ms)]
    s = fleet_summary(rows, [])
    g = s["fleet"]["ehmpp_spat_gap_closed_pct"]
    assert g["n"] == 2 and g["mean"] == pytest.approx(45.0)  # the unmatched log is left out, not 0
    assert 40.0 <= g["ci95"][0] <= 45.0 <= g["ci95"][1] <= 50.0
    assert g["trip_time"]["mean"] == pytest.approx(10.0)  # beside it: SPaT minus baseline, +10 s twice
    assert s["fleet"]["ehmpp_gap_closed_pct"]["mean"] == pytest.approx(21.0)
    t = s["fleet"]["spat_trip_delta_s"]
    assert t["n"] == 3 and t["mean"] == pytest.approx((10.0 - 10.0 + 10.0) / 3)
    assert s["fleet"]["spat_normalised_saving_pct"]["trip_time"]["mean"] == pytest.approx(10.0 / 3)
    sp = s["drivers"]["ehmpp_spat"]
    assert sp["logs"] == 3 and sp["red_violations"] == 1 and sp["collisions"] == 0
    assert sp["wh_per_km_normalised"] == pytest.approx(0.6e6 / 10.2e3)
    md = fleet_markdown(s)
    assert "## EHMPP + SPaT per log" in md and NO_ORACLE in md
    line = next(ln for ln in md.splitlines() if ln.startswith("| Baseline-to-oracle gap closed by ehmpp_spat"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2:5] == ["2", "45.00", "45.00"] and cells[6] == "+10.0"
    assert "ehmpp_spat" in fleet_text(s)
    # read back with polars: the reason is a string column, the missing value a null
    outcomes = [LogOutcome(log=f"{n}.mcap", name=n, status="done", metrics=m) for n, m in zip("abc", ms)]
    summary_table(s, outcomes).write_parquet(tmp_path / "summary.parquet")
    tab = pl.read_parquet(tmp_path / "summary.parquet")
    assert tab["ehmpp_spat_gap_closed_pct"].to_list() == [40.0, 50.0, None]
    assert tab["ehmpp_spat_gap_closed_reason"].to_list() == [None, None, NO_ORACLE]
    # a fleet replayed without ehmpp_spat does not list its quantities as missing
    plain = fleet_summary([log_row("a", rich_metrics(E, B))], [])
    md = fleet_markdown(plain)
    assert "EHMPP + SPaT" not in md and "ehmpp_spat" not in md
    assert "Baseline-to-oracle gap closed by ehmpp" in md.split("Not in any log:")[1]


def test_fleet_wh_per_km_under_each_scoring_model_by_hand() -> None:
    from metrics.fleet_figure import shown
    from metrics.fleet_report import fleet_markdown

    e2, b2 = dict(E, km=20.0, phys_kwh=1.0, phys_norm=0.9), dict(B, km=20.0)
    s = fleet_summary([log_row("a", rich_metrics(E, B)), log_row("b", rich_metrics(e2, b2))], [])
    ph, bp = s["drivers"]["ehmpp"]["scoring"]["physical"], s["drivers"]["baseline"]["scoring"]["physical"]
    assert ph["net_kwh"] == pytest.approx(1.7)  # 0.7 + 1.0 kWh
    assert ph["wh_per_km"] == pytest.approx(1.7e6 / 30e3)  # over 10 + 20 km, not a mean of Wh/km
    assert ph["wh_per_km_normalised"] == pytest.approx((0.66 + 0.9) * 1e6 / 30e3)
    assert bp["wh_per_km"] == pytest.approx(1.6e6 / 30e3)
    # physical: EHMPP 1.7 kWh vs baseline 1.6 kWh over the same 30 km: 6.25 % more, a negative saving
    assert s["fleet_scoring"]["physical"]["wh_per_km_saving_pct"] == pytest.approx(-6.25)
    assert s["fleet_scoring"]["physical"]["wh_per_km_normalised_saving_pct"] == pytest.approx(100 * (1.6 - 1.56) / 1.6)
    # paper: 1.6 vs 2.0 kWh (20 %), normalised 1.5 vs 2.0 (25 %), the same as the unprefixed fleet figures
    assert s["fleet_scoring"]["paper"]["wh_per_km_saving_pct"] == pytest.approx(20.0)
    assert s["fleet_scoring"]["paper"]["wh_per_km_normalised_saving_pct"] == pytest.approx(
        s["fleet_wh_per_km_normalised_saving_pct"])
    md = fleet_markdown(s)
    assert "### Fleet Wh/km per scoring model" in md
    assert "| ehmpp | physical | 56.7 | 52.0 | 1220 |" in md  # 1.7 kWh / 30 km; 1.56 / 30; 610 + 610 s
    assert "- physical: EHMPP's fleet Wh/km saving -6.25 %" in md and "at +20 s of total trip time" in md
    assert {"paper_normalised_saving_pct", "physical_normalised_saving_pct"} <= set(shown(s))
