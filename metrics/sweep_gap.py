"""Gap closed at equal trip time, from a cruise-speed sweep with the oracle's frontier.

A replay's gap closed (`metrics.optimality.gap_closed`) compares drivers over one fixed window:
it exists only where every planner drove the oracle's (the baseline's) distance in the window.
Where the baseline, cruising at the limit, makes greens EHMPP misses, it covers more ground and
the comparison is not time-matched. A sweep drives every run to the same destination instead,
so the runs differ in trip time, and a planner's energy can be read at any trip time its
non-dominated curve spans (`metrics.sweep_summary.match_on_curve`: piecewise linear, never
extrapolated; a curve end within the sweep's trip-time tolerance counts as equal). With the
oracle's frontier (`jobs.sweep_oracle`: one solve at every completed run's trip time over the
sweep's distance) the gap closed at trip time T is

    100 (e_baseline(T) - e_d(T)) / (e_baseline(T) - e_oracle(T))

on end-state-normalised Wh/km. T is the baseline default's trip time (baseline@limit: its own
run, the oracle solved at exactly that time, bounded by the cars that run had ahead of it, as a
replay's oracle matched to the baseline). EHMPP accelerates more gently, so often none of
its settings is as fast as the baseline at the limit; then T is the planner default's trip time
(e.g. ehmpp_spat@v_opt) and the baseline's energy is read off the baseline's curve there, which
needs a baseline run slower than the planner (e.g. baseline at 60 km/h). Where neither works the
value is None with the reason.
"""

from __future__ import annotations

from typing import Any

from metrics.sweep_summary import ENERGY, match_on_curve, matched_runs

REFERENCE = "baseline"
KEY = "gap_closed_time_matched"  # sweep.json's key


def _oracle_at(frontier: list[dict[str, Any]], t: float, quantum_s: float,
               run: tuple[str, str]) -> tuple[float | None, str | None]:
    """The oracle's normalised Wh/km solved for ``run`` (planner, cruise) at trip time ``t`` (to
    ``quantum_s``: bounded by the cars that run had ahead of it, ``"runs"``), or the reason.
    Frontier points without ``runs`` (older sweeps) serve any run at their time."""
    for p in frontier:
        if abs(float(p["time_s"]) - float(t)) > quantum_s / 2 + 1e-9:
            continue
        if p.get("runs") and list(run) not in [list(k) for k in p["runs"]]:
            continue
        if p.get("normalised_wh_per_km") is None:
            return None, f"the oracle at {t:.1f} s: {p.get('reason') or 'no solution'}"
        return float(p["normalised_wh_per_km"]), None
    return None, f"the oracle was not solved at {t:.1f} s for {run[0]}@{run[1]}"


def _default_run(rows: list[dict[str, Any]], planner: str, setting: str | None) -> dict[str, Any] | None:
    return next((r for r in rows if r["planner"] == planner and r["cruise"] == setting), None)


def _at(rows: list[dict[str, Any]], frontier: list[dict[str, Any]], d: str, t: float,
        at: tuple[str, str], quantum_s: float) -> dict[str, Any]:
    """Planner ``d``'s gap closed at trip time ``t``, the trip time of run ``at`` (planner,
    cruise), against the oracle solved for that run."""
    out: dict[str, Any] = {"pct": None, "at": f"{at[0]}@{at[1]}", "trip_time_s": float(t), "wh_per_km": None,
                           "baseline_wh_per_km": None, "oracle_wh_per_km": None, "time_offset_s": None,
                           "baseline_time_offset_s": None, "matched_runs": [], "baseline_runs": [],
                           "reason": None}
    e_d, why_d, off_d = match_on_curve(rows, d, t)
    e_b, why_b, off_b = match_on_curve(rows, REFERENCE, t)
    e_o, why_o = _oracle_at(frontier, t, quantum_s, at)
    out.update(wh_per_km=e_d, baseline_wh_per_km=e_b, oracle_wh_per_km=e_o, time_offset_s=off_d,
               baseline_time_offset_s=off_b, matched_runs=matched_runs(rows, d, t, e_d),
               baseline_runs=matched_runs(rows, REFERENCE, t, e_b))
    if e_d is None or e_b is None or e_o is None:
        out["reason"] = why_d or why_b or why_o
    elif e_b - e_o <= 0:
        out["reason"] = (f"the baseline ({e_b:.1f} Wh/km) is not above the oracle ({e_o:.1f}) at "
                         f"{t:.1f} s: no gap to close")
    else:
        out["pct"] = 100.0 * (e_b - e_d) / (e_b - e_o)
    return out


def time_matched_gap_closed(rows: list[dict[str, Any]], frontier: list[dict[str, Any]],
                            defaults: dict[str, str], *, quantum_s: float) -> dict[str, Any]:
    """sweep.json's ``gap_closed_time_matched``: per planner other than the baseline, the share
    of the baseline's normalised-energy gap to the oracle it closes at equal trip time (module
    doc). ``rows``: the sweep's runs; ``frontier``: ``oracle_frontier`` (points ``{"time_s",
    "normalised_wh_per_km"}`` or ``{"time_s", "reason"}``); ``defaults``: each planner's default
    cruise setting; ``quantum_s``: the frontier's trip-time rounding.

    ``{"reference": "baseline@limit", "planners": {d: {"pct", "at" (the run whose trip time it
    was matched at), "trip_time_s", "wh_per_km", "baseline_wh_per_km", "oracle_wh_per_km",
    "time_offset_s", "baseline_time_offset_s", "matched_runs", "baseline_runs", "reason",
    "reason_at_reference", "pct_at_reference", "pct_at_default" (both readings: at the baseline
    default's and at the planner default's trip time)}}, "reason"}``; ``pct`` None with
    ``reason`` where it cannot be read without extrapolating."""
    ref_setting = defaults.get(REFERENCE, "limit")
    out: dict[str, Any] = {"reference": f"{REFERENCE}@{ref_setting}", "trip_time_s": None,
                           "planners": {}, "reason": None}
    ref = _default_run(rows, REFERENCE, ref_setting)
    if ref is None or not ref.get("completed") or ref.get("trip_time_s") is None:
        out["reason"] = (f"{REFERENCE}@{ref_setting} did not run" if ref is None else
                         f"{REFERENCE}@{ref_setting} did not reach the destination")
    else:
        out["trip_time_s"] = float(ref["trip_time_s"])
    for d in dict.fromkeys(r["planner"] for r in rows):
        if d == REFERENCE:
            continue
        if out["reason"]:
            out["planners"][d] = {"pct": None, "reason": out["reason"]}
            continue
        first = _at(rows, frontier, d, out["trip_time_s"], (REFERENCE, ref_setting), quantum_s)
        own = _default_run(rows, d, defaults.get(d))
        second = (_at(rows, frontier, d, float(own["trip_time_s"]), (d, own["cruise"]), quantum_s)
                  if own is not None and own.get("completed") and own.get(ENERGY) is not None else None)
        entry = first
        if first["pct"] is None and second is not None:
            entry = dict(second)
            if entry["pct"] is None:
                entry["reason"] = f"at {out['reference']}'s trip time: {first['reason']}; at {entry['at']}'s: {entry['reason']}"
        entry["reason_at_reference"] = first["reason"]
        # both readings, for comparing planners at the same reference
        entry["pct_at_reference"] = first["pct"]
        entry["pct_at_default"] = second["pct"] if second is not None else None
        out["planners"][d] = entry
    return out


def gap_closed_sentence(sweep: dict[str, Any]) -> str | None:
    """One line on the time-matched gap closed of a sweep (None without ``--oracle``)."""
    g = sweep.get(KEY)
    if not g:
        return None
    parts = []
    for d, e in g.get("planners", {}).items():
        if e.get("pct") is None:
            parts.append(f"{d} n/a ({e.get('reason')})")
            continue
        runs = ", ".join(f"{d}@{c}" for c in e.get("matched_runs") or [])
        base = ", ".join(f"{REFERENCE}@{c}" for c in e.get("baseline_runs") or [])
        parts.append(f"{d} {e['pct']:.1f}% at {e['at']}'s trip time {e['trip_time_s']:.1f} s "
                     f"({e['wh_per_km']:.1f} Wh/km from {runs}; baseline {e['baseline_wh_per_km']:.1f} from "
                     f"{base}; oracle {e['oracle_wh_per_km']:.1f})")
    return ("Baseline-to-oracle gap closed at equal trip time (end-state normalised, "
            "100 (e_baseline - e) / (e_baseline - e_oracle)): " + "; ".join(parts) + ".")


def gap_closed_markdown(sweep: dict[str, Any]) -> list[str]:
    """sweep.md's section on the time-matched gap closed (empty without ``--oracle``)."""
    from metrics.report import markdown_table

    g = sweep.get(KEY)
    if not g:
        return []

    def f(x: Any, fmt: str = ".1f") -> str:
        return "-" if x is None else format(float(x), fmt)

    def runs(p: str, cs: list[str] | None) -> str:
        return ", ".join(f"{p}@{c}" for c in cs or []) or "-"

    rows = [[d, e.get("at") or "-", f(e.get("trip_time_s")), f(e.get("wh_per_km")), runs(d, e.get("matched_runs")),
             f(e.get("baseline_wh_per_km")), runs(REFERENCE, e.get("baseline_runs")), f(e.get("oracle_wh_per_km")),
             f(e["pct"]) if e.get("pct") is not None else f"- ({e.get('reason')})",
             f(e.get("pct_at_reference")), f(e.get("pct_at_default"))]
            for d, e in g.get("planners", {}).items()]
    return ["## Gap closed at equal trip time", "",
            "The share of the baseline's end-state normalised Wh/km gap to the oracle each planner "
            "closes at the same trip time and distance, 100 (e_baseline - e) / (e_baseline - e_oracle): "
            f"at {g.get('reference')}'s trip time, else (no run of the planner is that fast) at the "
            "planner default's trip time with the baseline read off its own curve. Energies are "
            "interpolated along each planner's non-dominated runs, never extrapolated.", "",
            markdown_table(["planner", "matched at", "trip time, s", "Wh/km", "from", "baseline Wh/km", "from",
                            "oracle Wh/km", "gap closed, %", f"at {g.get('reference')}'s trip time, %",
                            "at the planner default's trip time, %"], rows), ""]


__all__ = ["KEY", "REFERENCE", "time_matched_gap_closed", "gap_closed_sentence", "gap_closed_markdown"]
