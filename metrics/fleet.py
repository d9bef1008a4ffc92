"""Statistics over a fleet of replayed logs: one row per log, and across logs the mean, median
and bootstrap 95 % confidence interval of the EHMPP-vs-baseline savings, the trip-time
difference and the safety counts, with fleet Wh/km as total energy over total distance.

Savings are positive when EHMPP used less than the baseline, in percent of the baseline:

* ``energy_saving_pct``: net battery energy of the whole replay;
* ``wh_per_km_saving_pct``: net energy per distance driven (drivers may cover different
  distances when one is left behind);
* ``same_distance_saving_pct``: net energy over the distance both covered (metrics'
  ``comparison.same_distance``, the fairest of the three when distances differ);
* ``normalised_saving_pct``: end-state normalised net energy (`planner.end_state`), when the
  metrics carry it.

Each saving is beside ``trip_time_delta_s`` (EHMPP minus baseline): a saving bought by driving
slower shows there. Logs whose metrics lack a quantity (e.g. a single-planner replay) count as
missing for it, never as zero.

The bootstrap resamples logs with replacement (`BOOT_SAMPLES` times, seeded with `BOOT_SEED`,
so the same fleet gives the same interval) and takes the 2.5 and 97.5 percentiles of the
resampled means.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

BOOT_SAMPLES = 10_000
BOOT_SEED = 20240101
CI_LEVEL = 0.95
DRIVER_ORDER = ("ehmpp", "ehmpp_spat", "baseline", "logged")


def _path(m: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(m, dict) or k not in m:
            return None
        m = m[k]
    return m


def _saving(e: Any, b: Any) -> float | None:
    if e is None or b is None or isinstance(e, bool) or isinstance(b, bool) or float(b) == 0:
        return None
    return 100.0 * (float(b) - float(e)) / abs(float(b))


def _pair(metrics: dict[str, Any], *keys: str) -> tuple[Any, Any]:
    d = metrics.get("drivers", {})
    return _path(d.get("ehmpp"), *keys), _path(d.get("baseline"), *keys)


def _same_distance(metrics: dict[str, Any]) -> float | None:
    sd = _path(metrics, "comparison", "same_distance", "net_kwh") or {}
    return _saving(sd.get("ehmpp"), sd.get("baseline"))


def _trip_delta(metrics: dict[str, Any]) -> float | None:
    e, b = _pair(metrics, "progress", "duration_s")
    return None if e is None or b is None else float(e) - float(b)


def _spat_trip(metrics: dict[str, Any], key: str) -> float | None:
    """100 (x_spat / x_ehmpp - 1) (None without both planners) of the distance driven
    (``key = "distance_m"``) or the trip time, the time to the distance every driver covered
    (``comparison.same_distance.time_s``; in a fixed window every driver's duration is the
    window's)."""
    if key == "duration_s":
        t = _path(metrics, "comparison", "same_distance", "time_s") or {}
        s, e = t.get("ehmpp_spat"), t.get("ehmpp")
    else:
        d = metrics.get("drivers", {})
        s, e = _path(d.get("ehmpp_spat"), "progress", key), _path(d.get("ehmpp"), "progress", key)
    if s is None or e is None or not float(e):
        return None
    return 100.0 * (float(s) / float(e) - 1.0)


# per-log quantities summarised across the fleet: (key, label, unit, extractor)
QUANTITIES: tuple[tuple[str, str, str, Callable[[dict[str, Any]], float | None]], ...] = (
    ("energy_saving_pct", "Net energy saving, EHMPP vs baseline", "%",
     lambda m: _saving(*_pair(m, "energy", "net_kwh"))),
    ("wh_per_km_saving_pct", "Wh/km saving, EHMPP vs baseline", "%",
     lambda m: _saving(*_pair(m, "energy", "wh_per_km"))),
    ("same_distance_saving_pct", "Energy saving over the same distance", "%", _same_distance),
    ("normalised_saving_pct", "End-state normalised energy saving", "%",
     lambda m: _saving(*_pair(m, "energy", "net_kwh_normalised"))),
    ("trip_time_delta_s", "Trip time, EHMPP minus baseline", "s", _trip_delta),
    # With --oracle (matched to the baseline) and `ehmpp_spat` among the planners: the share of the
    # baseline's normalised-energy gap to the oracle each EHMPP closes (`metrics.optimality.gap_closed`)
    ("gap_closed_ehmpp_pct", "Baseline-to-oracle gap closed by EHMPP", "%",
     lambda m: _path(m, "comparison", "gap_closed", "ehmpp")),
    ("gap_closed_ehmpp_spat_pct", "Baseline-to-oracle gap closed by EHMPP + SPaT", "%",
     lambda m: _path(m, "comparison", "gap_closed", "ehmpp_spat")),
    ("spat_trip_time_pct", "Trip time to the common distance, EHMPP + SPaT vs EHMPP", "%", lambda m: _spat_trip(m, "duration_s")),
    ("spat_distance_pct", "Distance, EHMPP + SPaT vs EHMPP", "%", lambda m: _spat_trip(m, "distance_m")),
)
SAVING_FOR_FIGURE = "same_distance_saving_pct"

# per driver and log, summed over the fleet
DRIVER_TOTALS = (("net_kwh", ("energy", "net_kwh")), ("distance_m", ("progress", "distance_m")),
                 ("duration_s", ("progress", "duration_s")),
                 ("collisions", ("safety", "collisions")),
                 ("contacts_by_recorded_traffic", ("safety", "contacts_by_recorded_traffic")),
                 ("red_violations", ("safety", "red_violations")))


def log_row(name: str, metrics: dict[str, Any]) -> dict[str, Any]:
    """The flat summary row of one log: per driver energy, distance, time, safety and
    completion (``<driver>_<key>``), then the `QUANTITIES`."""
    row: dict[str, Any] = {"log": name, "log_path": metrics.get("log")}
    for d in DRIVER_ORDER:
        M = metrics.get("drivers", {}).get(d)
        for key, path in DRIVER_TOTALS + (("wh_per_km", ("energy", "wh_per_km")),
                                          ("completed", ("progress", "completed"))):
            row[f"{d}_{key}"] = _path(M, *path) if M is not None else None
    for key, _, _, fn in QUANTITIES:
        row[key] = fn(metrics)
    return row


def bootstrap_ci(values: Any, *, seed: int = BOOT_SEED, samples: int = BOOT_SAMPLES,
                 level: float = CI_LEVEL) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the mean of ``values`` (None for fewer than 2)."""
    x = np.asarray(values, float)
    if x.size < 2:
        return None
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(samples, x.size))].mean(axis=1)
    lo, hi = np.percentile(means, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def describe(values: list[float | None], *, seed: int = BOOT_SEED) -> dict[str, Any]:
    """``{n, mean, median, ci95}`` of the non-missing ``values``."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    ci = bootstrap_ci(x, seed=seed)
    return {"n": int(x.size), "mean": float(x.mean()) if x.size else None,
            "median": float(np.median(x)) if x.size else None,
            "ci95": list(ci) if ci is not None else None}


def fleet_summary(rows: list[dict[str, Any]], failed: list[dict[str, str]]) -> dict[str, Any]:
    """summary.json: ``logs`` (the rows), ``fleet`` (per quantity `describe`), ``drivers``
    (fleet totals and fleet Wh/km = total energy / total distance), ``failed``."""
    fleet = {key: dict(describe([r[key] for r in rows]), label=label, unit=unit)
             for key, label, unit, _ in QUANTITIES}
    drivers: dict[str, Any] = {}
    for d in DRIVER_ORDER:
        have = [r for r in rows if r.get(f"{d}_net_kwh") is not None]
        if not have:
            continue
        t: dict[str, Any] = {"logs": len(have)}
        for key, _ in DRIVER_TOTALS:
            vals = [r[f"{d}_{key}"] for r in have if r.get(f"{d}_{key}") is not None]
            t[key] = float(sum(vals)) if key in ("net_kwh", "distance_m", "duration_s") else int(sum(vals))
        t["wh_per_km"] = t["net_kwh"] * 1e6 / t["distance_m"] if t["distance_m"] > 0 else None
        t["completed_logs"] = sum(1 for r in have if r.get(f"{d}_completed"))
        drivers[d] = t
    out: dict[str, Any] = {"logs": rows, "fleet": fleet, "drivers": drivers, "failed": failed,
                           "counts": {"logs": len(rows) + len(failed), "replayed": len(rows),
                                      "failed": len(failed)},
                           "bootstrap": {"samples": BOOT_SAMPLES, "seed": BOOT_SEED, "level": CI_LEVEL,
                                         "method": "percentile, logs resampled with replacement"}}
    if "ehmpp" in drivers and "baseline" in drivers:
        e, b = drivers["ehmpp"]["wh_per_km"], drivers["baseline"]["wh_per_km"]
        out["fleet_wh_per_km_saving_pct"] = _saving(e, b)
    return out


def _f(x: Any, fmt: str) -> str:
    return "-" if x is None else format(float(x), fmt)


def _yes(x: Any) -> str:
    return "-" if x is None else ("yes" if x else "no")


def fleet_markdown(summary: dict[str, Any], figure: str | None = None) -> str:
    """summary.md: the fleet statistics, the per-log table and the failed logs."""
    from metrics.report import markdown_table

    c = summary["counts"]
    lines = ["# EHMPP fleet summary", "",
             f"{c['replayed']} of {c['logs']} logs replayed" + (f", {c['failed']} failed" if c["failed"] else "") + ".",
             "", "## Across logs", ""]
    rows = []
    for key, label, unit, _ in QUANTITIES:
        q = summary["fleet"][key]
        ci = q["ci95"]
        rows.append([label, unit, str(q["n"]), _f(q["mean"], ".2f"), _f(q["median"], ".2f"),
                     f"{ci[0]:.2f} .. {ci[1]:.2f}" if ci else "-"])
    lines += [markdown_table(["quantity", "unit", "logs", "mean", "median", "95% CI (bootstrap)"], rows), ""]
    b = summary["bootstrap"]
    lines += [f"Positive savings: EHMPP used less energy than the baseline. Confidence intervals: "
              f"{b['method']}, {b['samples']} resamples, seed {b['seed']}.", ""]
    drows = []
    for d, t in summary["drivers"].items():
        drows.append([d, str(t["logs"]), _f(t["wh_per_km"], ".1f"), _f(t["net_kwh"], ".3f"),
                      _f(t["distance_m"] / 1e3, ".2f"), _f(t["duration_s"], ".0f"),
                      str(t["collisions"]), str(t["contacts_by_recorded_traffic"]),
                      str(t["red_violations"]), f"{t['completed_logs']}/{t['logs']}"])
    lines += ["## Fleet totals", "", "Fleet Wh/km is the total net energy over the total distance "
              "(not a mean of per-log Wh/km).", "",
              markdown_table(["driver", "logs", "fleet Wh/km", "net kWh", "distance (km)",
                              "trip time (s)", "collisions", "contacts by recorded traffic",
                              "red violations", "completed"], drows), ""]
    if summary.get("fleet_wh_per_km_saving_pct") is not None:
        lines += [f"Fleet Wh/km saving, EHMPP vs baseline: {summary['fleet_wh_per_km_saving_pct']:.2f} %.", ""]
    if figure:
        lines += [f"![Per-log savings]({figure})", ""]
    lrows = [[r["log"], _f(r["ehmpp_wh_per_km"], ".1f"), _f(r["ehmpp_duration_s"], ".0f"),
              _f(r["baseline_wh_per_km"], ".1f"), _f(r["baseline_duration_s"], ".0f"),
              _f(r["energy_saving_pct"], ".1f"), _f(r["same_distance_saving_pct"], ".1f"),
              _f(r["trip_time_delta_s"], ".1f"),
              f"{r['ehmpp_collisions'] if r['ehmpp_collisions'] is not None else '-'}/"
              f"{r['baseline_collisions'] if r['baseline_collisions'] is not None else '-'}",
              f"{r['ehmpp_red_violations'] if r['ehmpp_red_violations'] is not None else '-'}/"
              f"{r['baseline_red_violations'] if r['baseline_red_violations'] is not None else '-'}",
              f"{_yes(r['ehmpp_completed'])}/{_yes(r['baseline_completed'])}"] for r in summary["logs"]]
    lines += ["## Per log", "", markdown_table(
        ["log", "EHMPP Wh/km", "EHMPP trip time (s)", "baseline Wh/km", "baseline trip time (s)",
         "net energy saving (%)", "same-distance saving (%)",
         "trip time delta (s)", "collisions (E/B)", "red violations (E/B)", "completed (E/B)"], lrows), ""]
    if summary["failed"]:
        lines += ["## Failed logs", ""] + [f"- `{f['log']}`: {f['error']}" for f in summary["failed"]] + [""]
    return "\n".join(lines)


def fleet_text(summary: dict[str, Any]) -> str:
    """The fleet statistics as a plain table for the terminal."""
    from metrics.report import text_table

    c = summary["counts"]
    rows = []
    for key, label, unit, _ in QUANTITIES:
        q = summary["fleet"][key]
        ci = q["ci95"]
        rows.append([f"{label} ({unit})", str(q["n"]), _f(q["mean"], ".2f"), _f(q["median"], ".2f"),
                     f"{ci[0]:.2f} .. {ci[1]:.2f}" if ci else "-"])
    drows = [[d, _f(t["wh_per_km"], ".1f"), _f(t["duration_s"], ".0f"), _f(t["distance_m"] / 1e3, ".2f"),
              str(t["collisions"]), str(t["red_violations"]), f"{t['completed_logs']}/{t['logs']}"]
             for d, t in summary["drivers"].items()]
    head = f"fleet of {c['logs']} logs: {c['replayed']} replayed" + (f", {c['failed']} failed" if c["failed"] else "")
    return "\n".join([head, text_table(["across logs", "logs", "mean", "median", "95% CI"], rows), "",
                      text_table(["driver", "fleet Wh/km", "trip time (s)", "distance (km)", "collisions",
                                  "red violations", "completed"], drows)])
