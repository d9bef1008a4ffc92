"""Statistics over a fleet of replayed logs: one row per log, and across logs the mean, median
and bootstrap 95 % confidence interval of the EHMPP-vs-baseline savings, each beside the
trip-time difference it was bought with, the oracle's optimality gaps and the safety counts,
with fleet Wh/km as total energy over total distance.

Savings are positive when EHMPP used less than the baseline, in percent of the baseline:

* ``energy_saving_pct``: net battery energy of the whole replay;
* ``wh_per_km_saving_pct``: net energy per distance driven (drivers may cover different
  distances when one is left behind);
* ``same_distance_saving_pct``: net energy over the distance both covered (metrics'
  ``comparison.same_distance``, the fairest of the whole-replay numbers when distances differ);
* ``normalised_saving_pct``: end-state normalised net energy (`planner.end_state`);
* ``<model>_energy_saving_pct``, ``<model>_wh_per_km_saving_pct``,
  ``<model>_normalised_saving_pct``: the same under each scoring model (``paper``, ``physical``:
  `planner.scoring`; metrics' ``energy.scoring``), the unprefixed ones being the vehicle as
  given (the paper's accounting);
* ``time_matched_saving_pct``: at equal trip time, from a cruise-speed sweep of the same log,
  window, vehicle and config (``OUT/<log>/sweep/sweep.json``'s ``time_matched``; its other
  direction, ``time_matched_ehmpp_default``, when the first has no value), end-state normalised.

Every saving has a trip-time difference beside it (`SAVINGS`: EHMPP minus baseline, s): the
whole replay's for whole-replay savings, the time to the common distance for the same-distance
one, zero for the time-matched one (or the sweep's ``time_offset_s`` when its curve's end
point was taken as equal trip time). A saving bought by driving slower shows
there. ``<driver>_optimality_gap_pct``: how much more end-state normalised energy per km the
driver used than the clairvoyant oracle (`metrics.optimality`, replays with ``--oracle``), beside
``<driver>_oracle_trip_delta_s`` (driver minus oracle trip time).

With ``--planners ...,ehmpp_spat`` (EHMPP with SPaT and coasting, `planner.spat`):
``<d>_gap_closed_pct`` (d = ehmpp, ehmpp_spat): the share of the baseline's normalised-energy
gap to the oracle the planner closes, ``100 (e_baseline - e) / (e_baseline - e_oracle)``, always
time-matched: the replay's (`metrics.optimality.gap_closed`, given only when the planner and the
baseline both drove the oracle's distance in its time), else, from a ``ehmpp sweep --oracle`` of
the same log, window, vehicle and config, the sweep's at equal trip time (`metrics.sweep_gap`);
``<d>_gap_closed_source`` says which (``replay`` | ``sweep``), beside
``<d>_gap_closed_trip_delta_s`` (planner minus baseline trip time) and, where missing,
``<d>_gap_closed_reason`` (e.g. the oracle could not be matched to the baseline's trip);
``<d>_gap_closed_sweep_pct``: the sweep's value on every log that has one; ``spat_normalised_saving_pct`` (EHMPP + SPaT vs EHMPP,
normalised Wh/km) beside ``spat_trip_delta_s``, and ``spat_trip_time_pct``: the trip time to the
common distance, EHMPP + SPaT vs EHMPP. Logs whose metrics lack a quantity (a single-planner
replay, no oracle, no sweep) count as missing for it, never as zero.

The bootstrap resamples logs with replacement (`BOOT_SAMPLES` times, seeded with `BOOT_SEED`,
so the same fleet gives the same interval) and takes the 2.5 and 97.5 percentiles of the
resampled means.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.scoring import SCORING_MODELS

BOOT_SAMPLES = 10_000
BOOT_SEED = 20240101
CI_LEVEL = 0.95
DRIVER_ORDER = ("ehmpp", "ehmpp_spat", "baseline", "logged")
ORACLE_DRIVERS = ("ehmpp", "ehmpp_spat", "baseline", "logged")  # drivers whose optimality gap is summarised
GAP_CLOSED_DRIVERS = ("ehmpp", "ehmpp_spat")  # planners whose share of the baseline's oracle gap is summarised
SPAT = "ehmpp_spat"  # EHMPP with SPaT and coasting, compared with EHMPP (`planner.spat`)
SCORING = tuple(SCORING_MODELS)


def _path(m: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(m, dict) or k not in m:
            return None
        m = m[k]
    return m


def _num(x: Any) -> float | None:
    if x is None or isinstance(x, bool):
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _saving(e: Any, b: Any) -> float | None:
    e, b = _num(e), _num(b)
    if e is None or b is None or b == 0:
        return None
    return 100.0 * (b - e) / abs(b)


def _delta(e: Any, b: Any) -> float | None:
    e, b = _num(e), _num(b)
    return None if e is None or b is None else e - b


def _pair(metrics: dict[str, Any], *keys: str) -> tuple[Any, Any]:
    d = metrics.get("drivers", {})
    return _path(d.get("ehmpp"), *keys), _path(d.get("baseline"), *keys)


@dataclass(frozen=True)
class Saving:
    """One summarised quantity: its row key, label, unit, and the row key of the trip-time
    difference shown beside it (None for a quantity that is itself a time)."""

    key: str
    label: str
    unit: str
    trip_key: str | None
    needs: str | None = None  # a planner that is not replayed by default: no log has it unless asked for


SAVINGS: tuple[Saving, ...] = (
    Saving("energy_saving_pct", "Net energy saving, EHMPP vs baseline", "%", "trip_time_delta_s"),
    Saving("wh_per_km_saving_pct", "Wh/km saving, EHMPP vs baseline", "%", "trip_time_delta_s"),
    Saving("same_distance_saving_pct", "Energy saving over the same distance", "%", "same_distance_trip_delta_s"),
    Saving("normalised_saving_pct", "End-state normalised energy saving", "%", "trip_time_delta_s"),
    *(q for m in SCORING for q in (
        Saving(f"{m}_energy_saving_pct", f"Net energy saving, {m} scoring", "%", "trip_time_delta_s"),
        Saving(f"{m}_wh_per_km_saving_pct", f"Wh/km saving, {m} scoring", "%", "trip_time_delta_s"),
        Saving(f"{m}_normalised_saving_pct", f"End-state normalised saving, {m} scoring", "%",
               "trip_time_delta_s"))),
    Saving("time_matched_saving_pct", "Saving at equal trip time (cruise sweep, normalised)", "%",
           "time_matched_trip_delta_s"),
    *(Saving(f"{d}_optimality_gap_pct", f"{d} optimality gap to the oracle (normalised Wh/km)", "%",
             f"{d}_oracle_trip_delta_s", SPAT if d == SPAT else None) for d in ORACLE_DRIVERS),
    *(Saving(f"{d}_gap_closed_pct", f"Baseline-to-oracle gap closed by {d} (normalised, time-matched)", "%",
             f"{d}_gap_closed_trip_delta_s", SPAT if d == SPAT else None) for d in GAP_CLOSED_DRIVERS),
    *(Saving(f"{d}_gap_closed_sweep_pct", f"Gap closed by {d}, from the cruise sweep only (equal trip time)", "%",
             f"{d}_gap_closed_sweep_trip_delta_s", SPAT if d == SPAT else None) for d in GAP_CLOSED_DRIVERS),
    Saving("spat_normalised_saving_pct", "End-state normalised Wh/km saving, EHMPP + SPaT vs EHMPP", "%",
           "spat_trip_delta_s", SPAT),
    Saving("spat_trip_time_pct", "Trip time to the common distance, EHMPP + SPaT vs EHMPP", "%", None, SPAT),
    Saving("spat_trip_delta_s", "Trip time to the common distance, EHMPP + SPaT minus EHMPP", "s", None, SPAT),
    Saving("trip_time_delta_s", "Trip time, EHMPP minus baseline", "s", None),
)
QUANTITIES = tuple((q.key, q.label, q.unit) for q in SAVINGS)  # (key, label, unit), in table order
SAVING_FOR_FIGURE = "same_distance_saving_pct"

# per driver and log, summed over the fleet
DRIVER_TOTALS = (("net_kwh", ("energy", "net_kwh")),
                 ("net_kwh_normalised", ("energy", "net_kwh_normalised")),
                 ("distance_m", ("progress", "distance_m")),
                 ("duration_s", ("progress", "duration_s")),
                 ("collisions", ("safety", "collisions")),
                 ("contacts_by_recorded_traffic", ("safety", "contacts_by_recorded_traffic")),
                 ("red_violations", ("safety", "red_violations")))
FLOAT_TOTALS = ("net_kwh", "net_kwh_normalised", "distance_m", "duration_s")


def sweep_fields(sweep: dict[str, Any] | None) -> dict[str, Any]:
    """The row fields of a log's sweep.json (all None without one): the saving at equal trip
    time (positive = EHMPP used less; sweep.json's sign is the other way), the trip time it was
    matched at, the reference run, and the trip-time difference, EHMPP minus baseline: zero when
    interpolated, else the matched curve end's ``time_offset_s`` (within the sweep's tolerance
    of equal trip time). ``time_matched`` reads EHMPP's curve at the baseline default's time
    (offset = EHMPP minus baseline); ``time_matched_ehmpp_default`` the baseline's curve at
    EHMPP's default time (offset = baseline minus EHMPP, so its sign flips)."""
    out: dict[str, Any] = {"time_matched_saving_pct": None, "time_matched_trip_time_s": None,
                           "time_matched_reference": None, "time_matched_trip_delta_s": None}
    if not sweep:
        return out
    for key, sign in (("time_matched", 1.0), ("time_matched_ehmpp_default", -1.0)):
        tm = sweep.get(key) or {}
        pct = _num(tm.get("saving_pct"))
        if pct is not None:
            offset = _num(tm.get("time_offset_s")) or 0.0
            out.update(time_matched_saving_pct=-pct, time_matched_trip_time_s=_num(tm.get("trip_time_s")),
                       time_matched_reference=tm.get("reference"), time_matched_trip_delta_s=sign * offset + 0.0)
            break
    return out


def log_row(name: str, metrics: dict[str, Any], sweep: dict[str, Any] | None = None) -> dict[str, Any]:
    """The flat summary row of one log: per driver energy (raw and end-state normalised),
    distance, time, safety and completion (``<driver>_<key>``), then every `SAVINGS` quantity
    and the trip-time differences beside them. ``sweep``: the log's sweep.json when it was run
    on the same log, window, vehicle and config (the caller checks that)."""
    row: dict[str, Any] = {"log": name, "log_path": metrics.get("log")}
    drivers = metrics.get("drivers", {})
    for d in DRIVER_ORDER:
        M = drivers.get(d)
        for key, path in DRIVER_TOTALS + (("wh_per_km", ("energy", "wh_per_km")),
                                          ("wh_per_km_normalised", ("energy", "wh_per_km_normalised")),
                                          ("completed", ("progress", "completed"))):
            row[f"{d}_{key}"] = _path(M, *path) if M is not None else None
        for m in SCORING:  # the energy each scoring model books (`planner.scoring`), for fleet totals
            for key, name in (("net_kwh", "net_kwh"), ("net_kwh_normalised", "normalised_net_kwh")):
                row[f"{d}_{m}_{key}"] = _path(M, "energy", "scoring", m, name) if M is not None else None
    row["energy_saving_pct"] = _saving(*_pair(metrics, "energy", "net_kwh"))
    row["wh_per_km_saving_pct"] = _saving(*_pair(metrics, "energy", "wh_per_km"))
    sd = _path(metrics, "comparison", "same_distance") or {}
    row["same_distance_saving_pct"] = _saving((sd.get("net_kwh") or {}).get("ehmpp"),
                                              (sd.get("net_kwh") or {}).get("baseline"))
    row["same_distance_trip_delta_s"] = _delta((sd.get("time_s") or {}).get("ehmpp"),
                                               (sd.get("time_s") or {}).get("baseline"))
    row["normalised_saving_pct"] = _saving(*_pair(metrics, "energy", "net_kwh_normalised"))
    for m in SCORING:
        row[f"{m}_energy_saving_pct"] = _saving(*_pair(metrics, "energy", "scoring", m, "net_kwh"))
        row[f"{m}_wh_per_km_saving_pct"] = _saving(*_pair(metrics, "energy", "scoring", m, "wh_per_km"))
        row[f"{m}_normalised_saving_pct"] = _saving(*_pair(metrics, "energy", "scoring", m, "normalised_net_kwh"))
    row.update(sweep_fields(sweep))
    gaps = _path(metrics, "comparison", "optimality_gap") or {}
    t_oracle = _path(drivers.get("oracle"), "progress", "duration_s")
    for d in ORACLE_DRIVERS:
        gap = _num(gaps.get(d))
        row[f"{d}_optimality_gap_pct"] = gap
        row[f"{d}_oracle_trip_delta_s"] = (_delta(_path(drivers.get(d), "progress", "duration_s"), t_oracle)
                                           if gap is not None else None)
    row.update(spat_fields(metrics, sweep))
    row["trip_time_delta_s"] = _delta(*_pair(metrics, "progress", "duration_s"))
    return row


def spat_fields(metrics: dict[str, Any], sweep: dict[str, Any] | None = None) -> dict[str, Any]:
    """The row fields of the baseline-to-oracle gap closed per `GAP_CLOSED_DRIVERS` planner: the
    replay's (`metrics.optimality.gap_closed`, with ``--oracle``) where it is time-matched, else
    the log's sweep's (``sweep``: its sweep.json, `metrics.sweep_gap`, ``ehmpp sweep --oracle``),
    beside the planner's trip time minus the baseline's, ``<d>_gap_closed_source`` (``replay`` or
    ``sweep``; ``<d>_gap_closed_at``: the run whose trip time the sweep matched at) and, where
    neither has it, the reasons (``<d>_gap_closed_reason``); the sweep's value on its own in
    ``<d>_gap_closed_sweep_pct`` (every log the same definition); the oracle's normalised Wh/km;
    and EHMPP + SPaT against EHMPP: the normalised Wh/km saving (positive = SPaT used less per
    km) and the trip time to the distance every driver covered (``comparison.same_distance.time_s``:
    in a fixed window every driver's duration is the window's), SPaT minus EHMPP in s and in %
    of EHMPP's."""
    drivers = metrics.get("drivers", {})
    closed = _path(metrics, "comparison", "gap_closed") or {}
    reasons = _path(metrics, "comparison", "optimality", "gap_closed", "reasons") or {}
    asked = "optimality_gap" in metrics.get("comparison", {})
    swept = _path(sweep, "gap_closed_time_matched", "planners") or {}
    t_base = _path(drivers.get("baseline"), "progress", "duration_s")
    out: dict[str, Any] = {"oracle_wh_per_km_normalised": _num(_path(metrics, "comparison", "optimality",
                                                                     "oracle_normalised_wh_per_km"))}
    for d in GAP_CLOSED_DRIVERS:
        pct = _num(closed.get(d)) if d in drivers else None
        sw = swept.get(d) or {}
        sw_pct = _num(sw.get("pct"))
        sw_delta = ((_num(sw.get("time_offset_s")) or 0.0) - (_num(sw.get("baseline_time_offset_s")) or 0.0) + 0.0
                    if sw_pct is not None else None)
        out[f"{d}_gap_closed_sweep_pct"] = sw_pct
        out[f"{d}_gap_closed_sweep_trip_delta_s"] = sw_delta
        source = "replay" if pct is not None else ("sweep" if sw_pct is not None else None)
        out[f"{d}_gap_closed_source"] = source
        out[f"{d}_gap_closed_at"] = sw.get("at") if source == "sweep" else None
        if source == "replay":
            out[f"{d}_gap_closed_pct"] = pct
            out[f"{d}_gap_closed_trip_delta_s"] = _delta(_path(drivers.get(d), "progress", "duration_s"), t_base)
            out[f"{d}_gap_closed_reason"] = None
            continue
        out[f"{d}_gap_closed_pct"] = sw_pct
        out[f"{d}_gap_closed_trip_delta_s"] = sw_delta
        replay_why = (reasons.get(d) or "no gap closed in metrics.json") if asked and d in drivers else None
        if sw_pct is not None or not (replay_why or sw):
            why = None
        elif not sw:  # no sweep with the oracle: the replay's reason
            why = replay_why
        else:
            why = "; ".join(x for x in (f"replay: {replay_why}" if replay_why else None,
                                        f"sweep: {sw.get('reason') or 'no value'}") if x)
        out[f"{d}_gap_closed_reason"] = why
    t = _path(metrics, "comparison", "same_distance", "time_s") or {}
    s_t, e_t = _num(t.get(SPAT)), _num(t.get("ehmpp"))
    out["spat_normalised_saving_pct"] = _saving(_path(drivers.get(SPAT), "energy", "wh_per_km_normalised"),
                                                _path(drivers.get("ehmpp"), "energy", "wh_per_km_normalised"))
    out["spat_trip_delta_s"] = _delta(s_t, e_t)
    out["spat_trip_time_pct"] = 100.0 * (s_t / e_t - 1.0) if s_t is not None and e_t else None
    return out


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


def describe_saving(rows: list[dict[str, Any]], q: Saving) -> dict[str, Any]:
    """`describe` of quantity ``q`` over ``rows``, with its label and unit, and ``trip_time``:
    `describe` of the trip-time difference beside it over the same logs (those with the saving)."""
    out = dict(describe([r.get(q.key) for r in rows]), label=q.label, unit=q.unit)
    if q.trip_key is not None:
        have = [r for r in rows if _num(r.get(q.key)) is not None]
        out["trip_time"] = dict(describe([r.get(q.trip_key) for r in have]), key=q.trip_key, unit="s")
    return out


def scoring_totals(rows: list[dict[str, Any]], d: str) -> dict[str, dict[str, float | None]]:
    """Per scoring model, driver ``d``'s fleet totals over ``rows``: net and end-state normalised
    energy, each over the logs that carry it, and fleet Wh/km = that energy over those logs'
    total distance (the models book the same trips, so the distances are the driver's)."""
    out: dict[str, dict[str, float | None]] = {}
    for m in SCORING:
        t: dict[str, float | None] = {}
        for key in ("net_kwh", "net_kwh_normalised"):
            have = [r for r in rows if r.get(f"{d}_{m}_{key}") is not None and r.get(f"{d}_distance_m")]
            dist = sum(float(r[f"{d}_distance_m"]) for r in have)
            t[key] = float(sum(float(r[f"{d}_{m}_{key}"]) for r in have)) if have else None
            t["wh_per_km" + key.removeprefix("net_kwh")] = t[key] * 1e6 / dist if have and dist > 0 else None
        out[m] = t
    return out


def fleet_summary(rows: list[dict[str, Any]], failed: list[dict[str, str]]) -> dict[str, Any]:
    """summary.json: ``logs`` (the rows), ``fleet`` (per `SAVINGS` quantity `describe_saving`),
    ``drivers`` (fleet totals; fleet Wh/km, raw and normalised = total energy / total distance;
    the same per scoring model in ``scoring``), ``failed``; with EHMPP and the baseline, the fleet
    Wh/km savings, overall and per scoring model (``fleet_scoring``), beside the total trip-time
    difference."""
    fleet = {q.key: describe_saving(rows, q) for q in SAVINGS}
    drivers: dict[str, Any] = {}
    for d in DRIVER_ORDER:
        have = [r for r in rows if r.get(f"{d}_net_kwh") is not None]
        if not have:
            continue
        t: dict[str, Any] = {"logs": len(have)}
        for key, _ in DRIVER_TOTALS:
            vals = [r[f"{d}_{key}"] for r in have if r.get(f"{d}_{key}") is not None]
            t[key] = float(sum(vals)) if key in FLOAT_TOTALS else int(sum(vals))
        t["wh_per_km"] = t["net_kwh"] * 1e6 / t["distance_m"] if t["distance_m"] > 0 else None
        # normalised over the logs that carry it, with their own distance
        norm = [r for r in have if r.get(f"{d}_net_kwh_normalised") is not None]
        dist = sum(float(r[f"{d}_distance_m"] or 0.0) for r in norm)
        t["wh_per_km_normalised"] = (sum(float(r[f"{d}_net_kwh_normalised"]) for r in norm) * 1e6 / dist
                                     if norm and dist > 0 else None)
        t["completed_logs"] = sum(1 for r in have if r.get(f"{d}_completed"))
        t["scoring"] = scoring_totals(have, d)
        drivers[d] = t
    out: dict[str, Any] = {"logs": rows, "fleet": fleet, "drivers": drivers, "failed": failed,
                           "counts": {"logs": len(rows) + len(failed), "replayed": len(rows),
                                      "failed": len(failed)},
                           "bootstrap": {"samples": BOOT_SAMPLES, "seed": BOOT_SEED, "level": CI_LEVEL,
                                         "method": "percentile, logs resampled with replacement"}}
    if "ehmpp" in drivers and "baseline" in drivers:
        e, b = drivers["ehmpp"], drivers["baseline"]
        out["fleet_wh_per_km_saving_pct"] = _saving(e["wh_per_km"], b["wh_per_km"])
        out["fleet_wh_per_km_normalised_saving_pct"] = _saving(e["wh_per_km_normalised"], b["wh_per_km_normalised"])
        out["fleet_trip_time_delta_s"] = _delta(e["duration_s"], b["duration_s"])
        out["fleet_scoring"] = {m: {f"wh_per_km{k}_saving_pct": _saving(e["scoring"][m][f"wh_per_km{k}"],
                                                                  b["scoring"][m][f"wh_per_km{k}"])
                                    for k in ("", "_normalised")} for m in SCORING}
    return out
