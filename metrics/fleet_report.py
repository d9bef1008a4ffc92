"""The fleet summary as text: ``summary.md`` (`fleet_markdown`) and the terminal table
(`fleet_text`), from `metrics.fleet.fleet_summary`'s dict. Every saving is printed beside the
trip-time difference it came with."""

from __future__ import annotations

from typing import Any

from metrics.fleet import GAP_CLOSED_DRIVERS, SAVINGS, SPAT
from metrics.report import markdown_table, text_table

# what a user runs to get the quantities a fleet may lack
HOW_TO_GET = {"time_matched_saving_pct": "run `ehmpp sweep` of the logs into the same --out",
              "optimality_gap_pct": "replay with --oracle", "gap_closed_pct": "replay with --oracle",
              "gap_closed_sweep_pct": "run `ehmpp sweep --oracle` of the logs into the same --out"}


def _f(x: Any, fmt: str) -> str:
    return "-" if x is None else format(float(x), fmt)


def _yes(x: Any) -> str:
    return "-" if x is None else ("yes" if x else "no")


def _ci(q: dict[str, Any]) -> str:
    ci = q.get("ci95")
    return f"{ci[0]:.2f} .. {ci[1]:.2f}" if ci else "-"


def _trip(q: dict[str, Any]) -> tuple[str, str]:
    t = q.get("trip_time")
    if not t:
        return "", ""
    return _f(t["mean"], "+.1f"), _ci(t)


def missing_note(summary: dict[str, Any]) -> str | None:
    """One sentence naming the quantities no log has, and how to get them (None if all are there)."""
    fleet = summary["fleet"]
    replayed = set(summary["drivers"])  # a planner not asked for (ehmpp_spat) lacks nothing
    gone = [q for q in SAVINGS if fleet[q.key]["n"] == 0 and (q.needs is None or q.needs in replayed)]
    if not gone:
        return None
    hints = sorted({hint for q in gone for key, hint in HOW_TO_GET.items() if q.key.endswith(key)})
    labels = ", ".join(q.label for q in gone)
    return f"Not in any log: {labels}" + (f" ({'; '.join(hints)})." if hints else ".")


def across_rows(summary: dict[str, Any]) -> list[list[str]]:
    """The across-logs table rows of the quantities some log has."""
    rows = []
    for q in SAVINGS:
        s = summary["fleet"][q.key]
        if not s["n"]:
            continue
        rows.append([s["label"], s["unit"], str(s["n"]), _f(s["mean"], ".2f"), _f(s["median"], ".2f"),
                     _ci(s), *_trip(s)])
    return rows


def fleet_markdown(summary: dict[str, Any], figure: str | None = None) -> str:
    """summary.md: the fleet statistics, the per-log table and the failed logs."""
    c = summary["counts"]
    lines = ["# EHMPP fleet summary", "",
             f"{c['replayed']} of {c['logs']} logs replayed" + (f", {c['failed']} failed" if c["failed"] else "") + ".",
             "", "## Across logs", ""]
    lines += [markdown_table(["quantity", "unit", "logs", "mean", "median", "95% CI (bootstrap)",
                              "trip time, EHMPP minus baseline (s): mean", "its 95% CI"],
                             across_rows(summary)), ""]
    b = summary["bootstrap"]
    lines += [f"Positive savings: EHMPP used less energy than the baseline. Beside each saving, the "
              f"trip-time difference over the same logs (for an optimality gap: the driver minus the "
              "oracle; for a gap closed: the planner minus the baseline; "
              + ("for EHMPP + SPaT vs EHMPP: SPaT minus EHMPP to the common distance; " if SPAT in summary["drivers"] else "")
              + "at equal trip time zero, or the sweep's offset when a curve's end was taken as equal). "
              f"Confidence intervals: {b['method']}, {b['samples']} resamples, seed {b['seed']}.", ""]
    note = missing_note(summary)
    if note:
        lines += [note, ""]
    drows = []
    for d, t in summary["drivers"].items():
        drows.append([d, str(t["logs"]), _f(t["wh_per_km"], ".1f"), _f(t.get("wh_per_km_normalised"), ".1f"),
                      _f(t["net_kwh"], ".3f"), _f(t["distance_m"] / 1e3, ".2f"), _f(t["duration_s"], ".0f"),
                      str(t["collisions"]), str(t["contacts_by_recorded_traffic"]),
                      str(t["red_violations"]), f"{t['completed_logs']}/{t['logs']}"])
    lines += ["## Fleet totals", "", "Fleet Wh/km is the total net energy over the total distance "
              "(not a mean of per-log Wh/km); normalised: end-state normalised net energy.", "",
              markdown_table(["driver", "logs", "fleet Wh/km", "fleet Wh/km, normalised", "net kWh",
                              "distance (km)", "trip time (s)", "collisions", "contacts by recorded traffic",
                              "red violations", "completed"], drows), ""]
    if summary.get("fleet_wh_per_km_saving_pct") is not None:
        norm = summary.get("fleet_wh_per_km_normalised_saving_pct")
        lines += [f"Fleet Wh/km saving, EHMPP vs baseline: {summary['fleet_wh_per_km_saving_pct']:.2f} %"
                  + (f" ({norm:.2f} % normalised)" if norm is not None else "")
                  + f", at {_f(summary.get('fleet_trip_time_delta_s'), '+.0f')} s of total trip time.", ""]
    lines += scoring_lines(summary)
    if figure:
        lines += [f"![Per-log savings]({figure})", ""]
    lrows = [[r["log"], _f(r["ehmpp_wh_per_km"], ".1f"), _f(r["ehmpp_duration_s"], ".0f"),
              _f(r["baseline_wh_per_km"], ".1f"), _f(r["baseline_duration_s"], ".0f"),
              _f(r["normalised_saving_pct"], ".1f"),
              _f(r.get("physical_normalised_saving_pct"), ".1f"), _f(r["trip_time_delta_s"], "+.1f"),
              _f(r["same_distance_saving_pct"], ".1f"), _f(r.get("same_distance_trip_delta_s"), "+.1f"),
              _f(r.get("time_matched_saving_pct"), ".1f"), _f(r.get("ehmpp_optimality_gap_pct"), ".1f"),
              f"{r['ehmpp_collisions'] if r['ehmpp_collisions'] is not None else '-'}/"
              f"{r['baseline_collisions'] if r['baseline_collisions'] is not None else '-'}",
              f"{r['ehmpp_red_violations'] if r['ehmpp_red_violations'] is not None else '-'}/"
              f"{r['baseline_red_violations'] if r['baseline_red_violations'] is not None else '-'}",
              f"{_yes(r['ehmpp_completed'])}/{_yes(r['baseline_completed'])}"] for r in summary["logs"]]
    lines += ["## Per log", "", markdown_table(
        ["log", "EHMPP Wh/km", "EHMPP trip time (s)", "baseline Wh/km", "baseline trip time (s)",
         "normalised saving (%)", "normalised saving, physical (%)", "trip time delta (s)",
         "same-distance saving (%)", "its trip time delta (s)", "saving at equal trip time (%)",
         "EHMPP optimality gap (%)", "collisions (E/B)", "red violations (E/B)", "completed (E/B)"], lrows), ""]
    lines += spat_lines(summary)
    if summary["failed"]:
        lines += ["## Failed logs", ""] + [f"- `{f['log']}`: {f['error']}" for f in summary["failed"]] + [""]
    return "\n".join(lines)


def scoring_lines(summary: dict[str, Any]) -> list[str]:
    """summary.md's fleet Wh/km per scoring model (`planner.scoring`): per driver raw and end-state
    normalised, and EHMPP's saving against the baseline under each, at the total trip time."""
    rows = [[d, m, _f(t["scoring"][m]["wh_per_km"], ".1f"), _f(t["scoring"][m]["wh_per_km_normalised"], ".1f"),
             _f(t["duration_s"], ".0f")]
            for d, t in summary["drivers"].items() for m in t.get("scoring", {})]
    if not rows:
        return []
    lines = ["### Fleet Wh/km per scoring model", "",
             "`paper`: the vehicle as given (regen only inside the paper's band); `physical`: regen at "
             "any deceleration up to the motor's limits. Same trips, booked two ways.", "",
             markdown_table(["driver", "scoring model", "fleet Wh/km", "fleet Wh/km, normalised", "trip time (s)"],
                            rows), ""]
    for m, v in (summary.get("fleet_scoring") or {}).items():
        if v.get("wh_per_km_saving_pct") is not None:
            norm = v.get("wh_per_km_normalised_saving_pct")
            lines += [f"- {m}: EHMPP's fleet Wh/km saving {v['wh_per_km_saving_pct']:.2f} %"
                      + (f" ({norm:.2f} % normalised)" if norm is not None else "")
                      + f", at {_f(summary.get('fleet_trip_time_delta_s'), '+.0f')} s of total trip time."]
    return lines + [""]


def _count(r: dict[str, Any], key: str) -> str:
    return "-" if r.get(key) is None else str(r[key])


def spat_lines(summary: dict[str, Any]) -> list[str]:
    """summary.md's per-log table of EHMPP + SPaT (none when no log replayed it): its normalised
    Wh/km beside EHMPP's, the baseline's and the oracle's, the trip time to the common distance
    against EHMPP's, the gap closed by each EHMPP (or why it is missing) and its safety counts."""
    logs = [r for r in summary["logs"] if r.get(f"{SPAT}_net_kwh") is not None]
    if not logs:
        return []

    def closed(r: dict[str, Any], d: str) -> str:
        pct = r.get(f"{d}_gap_closed_pct")
        if pct is None:
            return f"- ({r[f'{d}_gap_closed_reason']})" if r.get(f"{d}_gap_closed_reason") else "-"
        if r.get(f"{d}_gap_closed_source") == "sweep":
            return f"{pct:.1f} (sweep, at {r.get(f'{d}_gap_closed_at')}'s trip time)"
        return f"{pct:.1f}"
    rows = [[r["log"], _f(r.get(f"{SPAT}_wh_per_km_normalised"), ".1f"), _f(r.get("ehmpp_wh_per_km_normalised"), ".1f"),
             _f(r.get("baseline_wh_per_km_normalised"), ".1f"), _f(r.get("oracle_wh_per_km_normalised"), ".1f"),
             _f(r.get("spat_trip_delta_s"), "+.1f"), _f(r.get("spat_trip_time_pct"), "+.2f"),
             *(closed(r, d) for d in GAP_CLOSED_DRIVERS),
             _count(r, f"{SPAT}_collisions"), _count(r, f"{SPAT}_red_violations"), _yes(r.get(f"{SPAT}_completed"))]
            for r in logs]
    return ["## EHMPP + SPaT per log", "",
            "Gap closed: the share of the baseline's end-state normalised Wh/km gap to the oracle "
            "a planner closes, 100 (e_baseline - e) / (e_baseline - e_oracle), always at equal trip time "
            "and distance: the replay's (the oracle matched to the baseline's window) where the planner "
            "and the baseline both drove the oracle's distance in its time; else, marked (sweep), from "
            "the log's `ehmpp sweep --oracle`: to the sweep's destination, at the trip time of the run "
            "named, energies read off the planners' cruise-sweep curves (never extrapolated); else "
            "missing with the reasons. Trip time: to the distance every driver covered.", "",
            markdown_table(["log", "EHMPP + SPaT Wh/km, normalised", "EHMPP", "baseline", "oracle",
                            "trip time, SPaT minus EHMPP (s)", "(%)",
                            *(f"gap closed, {d} (%)" for d in GAP_CLOSED_DRIVERS),
                            "collisions", "red violations", "completed"], rows), ""]


def fleet_text(summary: dict[str, Any]) -> str:
    """The fleet statistics as a plain table for the terminal."""
    c = summary["counts"]
    rows = [[f"{r[0]} ({r[1]})", *r[2:]] for r in across_rows(summary)]
    drows = [[d, _f(t["wh_per_km"], ".1f"), _f(t.get("wh_per_km_normalised"), ".1f"), _f(t["duration_s"], ".0f"),
              _f(t["distance_m"] / 1e3, ".2f"), str(t["collisions"]), str(t["red_violations"]),
              f"{t['completed_logs']}/{t['logs']}"] for d, t in summary["drivers"].items()]
    head = f"fleet of {c['logs']} logs: {c['replayed']} replayed" + (f", {c['failed']} failed" if c["failed"] else "")
    return "\n".join([head, text_table(["across logs", "logs", "mean", "median", "95% CI",
                                        "trip time delta (s)", "its 95% CI"], rows), "",
                      text_table(["driver", "fleet Wh/km", "normalised", "trip time (s)", "distance (km)",
                                  "collisions", "red violations", "completed"], drows)])
