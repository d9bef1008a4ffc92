"""`compute_metrics`: the whole metrics.json from a results table, in one place.

Shape: ``{"log", "vehicle", "mode", "drivers": {driver: M}, "comparison": {...}}`` where M has
energy, regen_band, accel_histogram, safety, progress, comfort, health (and open_loop in
open-loop mode). ``energy`` is the vehicle as given (the ``paper`` scoring model); its
``scoring`` holds every scoring model's energy (`metrics.scoring`), and ``comparison.scoring``
their deltas and how much of EHMPP's saving rests on the paper's regen assumption. Wall-clock numbers live only under ``health`` (per driver) and the top-level
``timing``; everything else is a deterministic function of the table. NaN/inf become null.
"""

from __future__ import annotations

import math
from typing import Any

import polars as pl

from metrics.comfort import comfort
from metrics.compare import compare
from metrics.energy import by_driver, driver_slices, end_state, physical_energy, proxy_energy, same_distance, with_steps
from metrics.optimality import optimality_gap
from metrics.gaps import EXCLUDED_RULE, exclude_gaps, gap_intervals
from metrics.histogram import accel_histogram
from metrics.regen_band import DECEL_THRESHOLD_MPS2, regen_band
from metrics.safety import progress, safety
from metrics.scoring import scoring_comparison, scoring_energy
from planner.energy import trace_energy
from planner.vehicle import Vehicle

DRIVER_ORDER = ("ehmpp", "baseline", "logged")
# A planner that fell back (relaxed or stop rung) on more than this share of its ticks did not
# run as designed: its numbers are reported, flagged as not a valid comparison.
DEGRADED_SHARE = 0.05


def health(df: pl.DataFrame) -> dict[str, dict[str, Any]]:
    """Planner health per driver: ticks by fallback rung (nominal, relaxed, fallback_stop,
    emergency; ``total`` = relaxed + stop) and cycle time median/p99/max (ms)."""
    rows = by_driver(df, [(pl.col("fallback_rung") == 0).sum().alias("nominal"),
                          (pl.col("fallback_rung") == 1).sum().alias("relaxed"),
                          (pl.col("fallback_rung") == 2).sum().alias("stop"),
                          (pl.col("fallback_rung") == 3).sum().alias("emergency"),
                          pl.col("cycle_ms").median().alias("med"),
                          pl.col("cycle_ms").quantile(0.99, "linear").alias("p99"),
                          pl.col("cycle_ms").max().alias("mx"),
                          pl.col("cycle_ms").count().alias("n")])
    out = {}
    for r in rows:
        out[r["driver"]] = {
            "fallbacks": {"nominal": int(r["nominal"]), "relaxed": int(r["relaxed"]),
                          "fallback_stop": int(r["stop"]),
                          # emergency braking is the planner answering a hazard, not degrading:
                          # reported, but not in total / fallback_share
                          "emergency": int(r["emergency"]),
                          "total": int(r["relaxed"]) + int(r["stop"])},
            "cycles": int(r["n"]),
            "cycle_ms_median": r["med"], "cycle_ms_p99": r["p99"], "cycle_ms_max": r["mx"],
        }
        out[r["driver"]].update(degradation(r["driver"], int(r["relaxed"]), int(r["stop"]), int(r["n"])))
    return out


def degradation(driver: str, relaxed: int, stop: int, cycles: int) -> dict[str, Any]:
    """``fallback_share``, ``degraded`` and its ``degraded_reason`` of one driver's health."""
    share = (relaxed + stop) / cycles if cycles else 0.0
    degraded = share > DEGRADED_SHARE
    reason = (f"{driver} fell back on {share * 100:.1f}% of its {cycles} planning ticks (relaxed "
              f"{relaxed}, stop {stop}; more than {DEGRADED_SHARE * 100:.0f}%): its numbers are not a "
              "valid comparison") if degraded else None
    return {"fallback_share": share, "degraded": degraded, "degraded_reason": reason}


def overall_health(drivers: dict[str, Any]) -> dict[str, Any]:
    """metrics.json's top-level ``health``: ``degraded`` when any driver is, with the reasons."""
    reasons = [m["health"]["degraded_reason"] for m in drivers.values() if m["health"].get("degraded")]
    return {"degraded": bool(reasons), "reasons": reasons}


def open_loop_errors(errors: pl.DataFrame) -> dict[str, dict[str, Any]]:
    """Per driver and horizon: mean / p95 / max displacement error and speed MAE / bias."""
    agg = (errors.group_by("driver", "horizon_s").agg(
        pl.col("disp_err_m").mean().alias("disp_mean_m"),
        pl.col("disp_err_m").quantile(0.95, "linear").alias("disp_p95_m"),
        pl.col("disp_err_m").max().alias("disp_max_m"),
        pl.col("speed_err_mps").abs().mean().alias("speed_mae_mps"),
        pl.col("speed_err_mps").mean().alias("speed_bias_mps"),
        pl.len().alias("n")).sort("driver", "horizon_s"))
    out: dict[str, dict[str, Any]] = {}
    for r in agg.iter_rows(named=True):
        h = f"{r['horizon_s']:g}s"
        out.setdefault(r["driver"], {})[h] = {k: r[k] for k in
                                              ("disp_mean_m", "disp_p95_m", "disp_max_m",
                                               "speed_mae_mps", "speed_bias_mps", "n")}
    return out


def compute_metrics(results: pl.DataFrame, run_info: dict[str, Any], vehicle: Vehicle, *,
                    hist_edges: list[float] | None = None,
                    decel_threshold: float = DECEL_THRESHOLD_MPS2,
                    open_loop: pl.DataFrame | None = None) -> dict[str, Any]:
    """metrics.json (as a dict, JSON-clean) for a results table and its run.json."""
    present = results["driver"].unique().to_list()
    order = [d for d in DRIVER_ORDER if d in present] + sorted(d for d in present if d not in DRIVER_ORDER)
    rank = {d: i for i, d in enumerate(order)}
    key = results.select((pl.col("driver").replace_strict(rank, return_dtype=pl.Int64) * (1 << 40)
                          + pl.col("tick")).alias("k"))["k"]
    # the engines write the table in this order already: sort only when needed
    df = results if key.is_sorted() else results.with_columns(_k=key).sort("_k").drop("_k")
    hea = health(with_steps(df))  # every planning tick, holes in the data or not
    gaps = gap_intervals(run_info)
    excluded = None
    if gaps.size:  # a salvaged log: nothing straddling a hole is counted (metrics.gaps)
        df, excluded = exclude_gaps(df, gaps, lambda t, v, g: trace_energy(t, v, None, g, vehicle))
    steps = with_steps(df)
    phys = physical_energy(df, vehicle)
    scoring = scoring_energy(df, vehicle)
    ends = end_state(df, phys, vehicle)
    proxy = proxy_energy(steps)
    band = regen_band(steps, vehicle, decel_threshold)
    hist = accel_histogram(steps, hist_edges)
    saf = safety(steps)
    prog = progress(steps, run_info)
    com = comfort(steps)
    ol = open_loop_errors(open_loop) if open_loop is not None and open_loop.height else {}
    drivers: dict[str, Any] = {}
    for d in order:
        energy = dict(phys[d])
        energy.update({k: ends[d][k] for k in ("end_kinetic_kwh", "net_kwh_normalised", "wh_per_km_normalised")})
        prog[d]["end_speed_mps"] = ends[d]["end_speed_mps"]
        energy["proxy"] = proxy.get(d, {}).get("total", 0.0)
        energy["proxy_unit"] = "J/kg (integral of |a| v dt)"
        energy["proxy_by_phase"] = proxy.get(d, {}).get("by_phase", {})
        energy["scoring"] = scoring.get(d, {})
        m = {"energy": energy, "regen_band": band.get(d, {"below": None, "inside": None, "above": None}),
             "accel_histogram": hist[d], "safety": saf[d], "progress": prog[d], "comfort": com[d],
             "health": hea[d]}
        if d in ol:
            m["open_loop"] = ol[d]
        drivers[d] = m
    out = {
        "log": run_info.get("log"),
        "vehicle": run_info.get("vehicle", {}).get("name") if isinstance(run_info.get("vehicle"), dict)
        else run_info.get("vehicle"),
        "mode": run_info.get("mode"),
        "window_s": run_info.get("window_s"),
        "drivers": drivers,
        "comparison": compare(drivers),
        "health": overall_health(drivers),
        "data": run_info.get("data") if excluded is None else {**run_info["data"], "excluded": excluded,
                                                                "excluded_rule": EXCLUDED_RULE},
    }
    out["comparison"]["same_distance"] = same_distance(df, vehicle)
    out["comparison"]["scoring"] = scoring_comparison(scoring)
    if "oracle" in drivers or run_info.get("oracle") is not None:
        v_end = {d: float(df["v"][sl.stop - 1]) for d, sl in driver_slices(df)}
        opt = optimality_gap(drivers, v_end, run_info.get("oracle"), vehicle)
        out["comparison"]["optimality_gap"] = opt.pop("gap_pct")
        out["comparison"]["optimality"] = opt
    if run_info.get("mode") == "open-loop":
        out["note"] = ("open loop: planner rows carry the logged pose and speed; energy and "
                       "progress are the log's, accelerations are the planners' commands")
    return clean_json(out)


def clean_json(obj: Any) -> Any:
    """Recursively replace NaN/inf by None and numpy scalars by Python numbers."""
    if isinstance(obj, dict):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean_json(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if hasattr(obj, "item") and not isinstance(obj, (int, float)):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj


def strip_timing(metrics: dict[str, Any]) -> dict[str, Any]:
    """Copy of ``metrics`` without wall-clock fields (``health.cycle_ms_*`` per driver, top-level
    ``timing`` and ``health.wall_s``)."""
    out = {k: v for k, v in metrics.items() if k not in ("timing", "health")}
    if isinstance(metrics.get("health"), dict):
        out["health"] = {k: v for k, v in metrics["health"].items() if k != "wall_s"}
    drivers = {}
    for d, m in metrics.get("drivers", {}).items():
        m = dict(m)
        if "health" in m:
            m["health"] = {k: v for k, v in m["health"].items() if not k.startswith("cycle_ms")}
        drivers[d] = m
    out["drivers"] = drivers
    return out
