"""What a cruise-speed sweep says: time-matched and speed-matched savings, and the sentences.

Input: the sweep's rows (one dict per run: planner, cruise, trip_time_s, wh_per_km_normalised,
completed, ...), the recorded driver's row and each planner's default setting. Only completed
runs (they reached the common destination) have a comparable trip time, so only they make a
planner's curve. Savings are relative changes in percent: EHMPP minus the reference, over the
reference (negative = EHMPP uses less energy).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from metrics.pareto import curve, interpolate, non_dominated, saving_pct
from metrics.report import markdown_table

ENERGY = "wh_per_km_normalised"


def _completed(rows: list[dict[str, Any]], planner: str) -> list[dict[str, Any]]:
    return [r for r in rows if r["planner"] == planner and r["completed"]
            and r.get("trip_time_s") is not None and r.get(ENERGY) is not None]


# Trip times that differ by less than this are equal trip time: the destination is reached at a
# tick (0.1 s) and, on a signalised route, a run's arrival moves by up to a second with where it
# stopped for a red. Without it, a sweep where both planners arrive at "466 s" (465.8 vs 466.3)
# would have no time-matched saving at all.
TIME_TOLERANCE_S = 1.0
TIME_TOLERANCE_FRAC = 0.0025


def time_tolerance(t: float) -> float:
    """Trip times within this of ``t`` (s) count as equal: max(1 s, 0.25 % of ``t``)."""
    return max(TIME_TOLERANCE_S, TIME_TOLERANCE_FRAC * abs(float(t)))


def match_on_curve(rows: list[dict[str, Any]], planner: str, t: float | None) -> tuple[float | None, str | None, float | None]:
    """``planner``'s energy at trip time ``t`` along its curve: (value, reason when none, offset).

    Interpolated inside the curve (offset 0). Just outside it, within `time_tolerance`, the
    curve's end point is that trip time's value and ``offset`` is how much longer (+) or shorter
    (-) its trip was; farther out, None with the reason: never extrapolated."""
    if t is None:
        return None, "the reference has no trip time", None
    pts = _completed(rows, planner)
    ts, es = [r["trip_time_s"] for r in pts], [r[ENERGY] for r in pts]
    m = interpolate(ts, es, t)
    if m.value is not None:
        return m.value, None, 0.0
    ct, ce = curve(ts, es)
    if ct:
        k = 0 if t < ct[0] else len(ct) - 1
        if abs(ct[k] - float(t)) <= time_tolerance(t):
            return ce[k], None, ct[k] - float(t)
    return None, f"{planner}: {m.reason}", None


def _find(rows: list[dict[str, Any]], planner: str, cruise: str) -> dict[str, Any] | None:
    return next((r for r in rows if r["planner"] == planner and r["cruise"] == cruise), None)


def matched_runs(rows: list[dict[str, Any]], planner: str, t: float | None,
                  value: float | None) -> list[str]:
    """The cruise settings of ``planner``'s runs a `match_on_curve` value was read from: the one run at
    that trip time (or the curve end taken as equal), else the two runs it was interpolated
    between (empty when there is no value)."""
    if t is None or value is None:
        return []
    pts = _completed(rows, planner)
    ct, _ = curve([r["trip_time_s"] for r in pts], [r[ENERGY] for r in pts])
    on_curve = [next(r for r in pts if float(r["trip_time_s"]) == tc) for tc in ct]
    t = float(t)
    exact = [r for r in on_curve if abs(float(r["trip_time_s"]) - t) < 1e-9]
    if exact:
        return [exact[0]["cruise"]]
    for a, b in zip(on_curve, on_curve[1:]):
        if float(a["trip_time_s"]) < t < float(b["trip_time_s"]):
            return [a["cruise"], b["cruise"]]
    end = on_curve[0] if t < float(on_curve[0]["trip_time_s"]) else on_curve[-1]
    return [end["cruise"]]


def summarise(rows: list[dict[str, Any]], logged: dict[str, Any] | None,
              defaults: dict[str, str]) -> dict[str, Any]:
    """``time_matched``, ``time_matched_logged``, ``speed_matched`` and ``non_dominated`` of a
    sweep (the shapes of sweep.json; see `jobs.sweep`)."""
    out: dict[str, Any] = {"non_dominated": {}}
    for p in sorted({r["planner"] for r in rows}):
        pts = _completed(rows, p)
        idx = non_dominated([r["trip_time_s"] for r in pts], [r[ENERGY] for r in pts])
        out["non_dominated"][p] = [pts[i]["cruise"] for i in idx]
    ref_setting = defaults.get("baseline", "limit")
    ref = _find(rows, "baseline", ref_setting)
    tm: dict[str, Any] = {"reference": f"baseline@{ref_setting}", "trip_time_s": None,
                          "ehmpp_wh_per_km": None, "baseline_wh_per_km": None, "saving_pct": None,
                          "reason": None, "time_offset_s": None, "matched_runs": []}
    if ref is None or "ehmpp" not in {r["planner"] for r in rows}:
        tm["reason"] = "the sweep has no baseline default run or no EHMPP run"
    elif not ref["completed"]:
        tm["reason"] = f"baseline@{ref_setting} did not reach the destination within the log"
    else:
        tm["trip_time_s"] = ref["trip_time_s"]
        tm["baseline_wh_per_km"] = ref[ENERGY]
        tm["ehmpp_wh_per_km"], tm["reason"], tm["time_offset_s"] = match_on_curve(rows, "ehmpp", ref["trip_time_s"])
        tm["matched_runs"] = matched_runs(rows, "ehmpp", ref["trip_time_s"], tm["ehmpp_wh_per_km"])
        tm["saving_pct"] = saving_pct(tm["ehmpp_wh_per_km"], tm["baseline_wh_per_km"])
    out["time_matched"] = tm
    # The other way round: the baseline's energy at EHMPP's default trip time, read off the
    # baseline's curve. Needed where EHMPP at every setting is slower than the baseline default
    # (gentler accelerations): then the first match is outside EHMPP's curve.
    e_set = defaults.get("ehmpp", "v_opt")
    eref = _find(rows, "ehmpp", e_set)
    te: dict[str, Any] = {"reference": f"ehmpp@{e_set}", "trip_time_s": None, "ehmpp_wh_per_km": None,
                          "baseline_wh_per_km": None, "saving_pct": None, "reason": None,
                          "time_offset_s": None, "matched_runs": []}
    if eref is None or not eref["completed"]:
        te["reason"] = f"ehmpp@{e_set} did not run or did not reach the destination"
    else:
        te["trip_time_s"], te["ehmpp_wh_per_km"] = eref["trip_time_s"], eref[ENERGY]
        te["baseline_wh_per_km"], te["reason"], te["time_offset_s"] = match_on_curve(rows, "baseline", eref["trip_time_s"])
        te["matched_runs"] = matched_runs(rows, "baseline", eref["trip_time_s"], te["baseline_wh_per_km"])
        te["saving_pct"] = saving_pct(te["ehmpp_wh_per_km"], te["baseline_wh_per_km"])
    out["time_matched_ehmpp_default"] = te
    if logged is not None and logged.get("completed") and logged.get("trip_time_s") is not None:
        tl: dict[str, Any] = {"reference": "logged", "trip_time_s": logged["trip_time_s"],
                              "logged_wh_per_km": logged.get(ENERGY)}
        tl["ehmpp_wh_per_km"], tl["reason"], tl["time_offset_s"] = match_on_curve(rows, "ehmpp", logged["trip_time_s"])
        tl["baseline_wh_per_km"], tl["baseline_reason"], tl["baseline_time_offset_s"] = match_on_curve(
            rows, "baseline", logged["trip_time_s"])
        tl["saving_pct"] = saving_pct(tl["ehmpp_wh_per_km"], tl["logged_wh_per_km"])
        out["time_matched_logged"] = tl
    else:
        out["time_matched_logged"] = None
    matched = []
    settings = [r["cruise"] for r in rows if r["planner"] == "ehmpp"]
    for c in dict.fromkeys(settings):
        e, b = _find(rows, "ehmpp", c), _find(rows, "baseline", c)
        if e is None or b is None:
            continue
        entry = {"cruise": c, "saving_pct": saving_pct(e[ENERGY], b[ENERGY]),
                 "ehmpp_trip_time_s": e["trip_time_s"], "baseline_trip_time_s": b["trip_time_s"],
                 "both_completed": bool(e["completed"] and b["completed"])}
        matched.append(entry)
    out["speed_matched"] = matched
    return out


def time_matched_sentence(sweep: dict[str, Any]) -> str | None:
    """The headline of a sweep in one sentence: the saving at the baseline default's trip time,
    else at EHMPP default's trip time, else why there is none (None without a sweep result)."""
    n = len(sweep.get("runs", []))
    tm = sweep.get("time_matched") or {}
    te = sweep.get("time_matched_ehmpp_default") or {}
    if tm.get("saving_pct") is not None:
        s = tm["saving_pct"]
        text = (f"At equal trip time ({tm['trip_time_s']:.0f} s, the baseline at its default cruise "
                f"setting) EHMPP uses {abs(s):.1f}% {'less' if s < 0 else 'more'} energy: "
                f"{tm['ehmpp_wh_per_km']:.1f} vs {tm['baseline_wh_per_km']:.1f} Wh/km (end-state "
                f"normalised, {_how(tm, 'EHMPP', 'ehmpp')} from a cruise-speed sweep of {n} runs)")
    elif te.get("saving_pct") is not None:
        s = te["saving_pct"]
        text = (f"At equal trip time ({te['trip_time_s']:.0f} s, EHMPP at its default cruise setting; "
                f"no EHMPP setting is as fast as the baseline default) EHMPP uses {abs(s):.1f}% "
                f"{'less' if s < 0 else 'more'} energy than the baseline would: "
                f"{te['ehmpp_wh_per_km']:.1f} vs {te['baseline_wh_per_km']:.1f} Wh/km (end-state "
                f"normalised, {_how(te, 'the baseline', 'baseline')} from a cruise-speed sweep of {n} runs)")
    elif tm.get("reason") or te.get("reason"):
        return f"No time-matched saving from the cruise-speed sweep: {tm.get('reason') or te.get('reason')}."
    else:
        return None
    tl = sweep.get("time_matched_logged") or {}
    if tl.get("saving_pct") is not None:
        text += (f"; at the recorded driver's trip time ({tl['trip_time_s']:.0f} s) "
                 f"{tl['saving_pct']:+.1f}% vs its {tl['logged_wh_per_km']:.1f} Wh/km")
    return text + "."


def _how(match: dict[str, Any], curve_of: str, planner: str) -> str:
    """How a matched energy was read off ``curve_of``'s curve (``planner``'s runs), for the
    headline: which runs, and by how much a curve end's trip time differs."""
    runs = [f"{planner}@{c}" for c in match.get("matched_runs") or []]
    off = match.get("time_offset_s") or 0.0
    if abs(off) < 1e-9:
        if len(runs) == 2:
            return f"interpolated along {curve_of}'s curve between {runs[0]} and {runs[1]}"
        return f"{runs[0]}'s run" if runs else f"interpolated along {curve_of}'s curve"
    which = runs[0] if runs else f"{curve_of}'s {'fastest' if off > 0 else 'slowest'} run"
    return (f"{which}, {abs(off):.1f} s {'longer' if off > 0 else 'shorter'}: equal within the "
            f"{time_tolerance(match['trip_time_s']):.0f} s trip-time tolerance")


def matches_run(sweep: dict[str, Any], run_info: dict[str, Any]) -> bool:
    """True when ``sweep`` (sweep.json) was run on the same log, window, vehicle, rate and
    config as the replay described by ``run_info`` (run.json), so its numbers apply."""
    veh = run_info.get("vehicle")
    veh_name = veh.get("name") if isinstance(veh, dict) else veh
    opts = run_info.get("options") or {}
    win_a, win_b = sweep.get("window_s"), run_info.get("window_s")
    same_window = (win_a is None and win_b is None) or (
        win_a is not None and win_b is not None and all(abs(float(x) - float(y)) < 1e-6 for x, y in zip(win_a, win_b)))
    return (sweep.get("log_name") == run_info.get("log_name") and sweep.get("vehicle") == veh_name
            and same_window and float(sweep.get("hz", 0)) == float(opts.get("hz", 10.0))
            and sweep.get("config") == opts.get("config") and run_info.get("mode") == "closed-loop")


def _f(x: Any, fmt: str) -> str:
    return "-" if x is None else format(float(x), fmt)


def sweep_markdown(sweep: dict[str, Any]) -> str:
    """sweep.md: the headline, the time- and speed-matched savings and every run."""
    lines = [f"# Cruise-speed sweep: {sweep.get('log_name')}", "",
             f"Log `{sweep.get('log')}`, vehicle `{sweep.get('vehicle')}`, closed loop at "
             f"{sweep.get('hz')} Hz, window {_f((sweep.get('window_s') or [None])[0], '.1f')}-"
             f"{_f((sweep.get('window_s') or [None, None])[1], '.1f')} s. Every run drives to the same "
             f"destination, where the recorded driver got to ({_f(sweep.get('trip_distance_m'), '.0f')} m "
             "along the route); trip time is the time to reach it. Energy is end-state normalised: "
             "net battery energy minus what the kinetic energy at the destination would return "
             "through regen. Savings are EHMPP minus the reference, in % of the reference "
             "(negative = EHMPP uses less).", ""]
    head = time_matched_sentence(sweep)
    if head:
        lines += [head, ""]
    tl = sweep.get("time_matched_logged")
    if tl and tl.get("saving_pct") is None and tl.get("reason"):
        lines += [f"At the recorded driver's trip time ({_f(tl['trip_time_s'], '.0f')} s): {tl['reason']}.", ""]
    lines += ["## Speed-matched (both planners at the same cruise setting)", "",
              markdown_table(["cruise", "EHMPP vs baseline, %", "EHMPP trip time, s", "baseline trip time, s",
                              "both reached the destination"],
                             [[m["cruise"], _f(m["saving_pct"], "+.1f"), _f(m["ehmpp_trip_time_s"], ".0f"),
                               _f(m["baseline_trip_time_s"], ".0f"), "yes" if m["both_completed"] else "no"]
                              for m in sweep.get("speed_matched", [])]), "",
              "## Runs", "",
              markdown_table(["planner", "cruise", "trip time, s", "distance, km", "mean speed, km/h",
                              "Wh/km (normalised)", "Wh/km (raw)", "reached", "collisions", "red violations",
                              "non-dominated"],
                             [[r["planner"] + (" (default)" if r.get("default") else ""), r["cruise"],
                               _f(r["trip_time_s"], ".0f"), _f(r["distance_m"] / 1e3 if r["distance_m"] is not None else None, ".2f"),
                               _f(r["mean_speed_mps"] * 3.6 if r["mean_speed_mps"] is not None else None, ".1f"),
                               _f(r["wh_per_km_normalised"], ".1f"), _f(r["wh_per_km"], ".1f"),
                               "yes" if r["completed"] else "no", str(r["collisions"]), str(r["red_violations"]),
                               "yes" if r["cruise"] in sweep.get("non_dominated", {}).get(r["planner"], []) else "no"]
                              for r in [*sweep.get("runs", []), *([sweep["logged"]] if sweep.get("logged") else [])]]),
              "", "![Energy against trip time](pareto.png)", ""]
    lines += oracle_markdown(sweep)
    return "\n".join(lines)


def oracle_markdown(sweep: dict[str, Any]) -> list[str]:
    """sweep.md's oracle section (empty without ``--oracle``): the clairvoyant frontier and each
    run's optimality gap at its own trip time."""
    info = sweep.get("oracle")
    if info is None:
        return []
    lines = ["## The oracle's frontier (clairvoyant bound)", "",
             "The least end-state-normalised energy any driver could have used for the same trip in "
             "each run's trip time, knowing every signal and lead vehicle in advance (`ehmpp oracle`). "
             "Gap = (run - oracle) / run.", ""]
    if info.get("reason") and not sweep.get("oracle_frontier"):
        return lines + [f"No oracle: {info['reason']}.", ""]
    lines += [markdown_table(["planner", "cruise", "trip time, s", "Wh/km (normalised)", "oracle Wh/km",
                              "optimality gap, %"],
                             [[g["planner"], g["cruise"], _f(g["trip_time_s"], ".0f"), _f(g["wh_per_km_normalised"], ".1f"),
                               _f(g["oracle_wh_per_km_normalised"], ".1f"),
                               _f(g["gap_pct"], ".1f") if g["gap_pct"] is not None else f"- ({g['reason']})"]
                              for g in sweep.get("oracle_gaps", [])]), ""]
    if info.get("solve_s") is not None:
        lines += [f"{len(info.get('times_s', []))} oracle solves in {info['solve_s']:.1f} s.", ""]
    return lines


def read_sweep(folder: str | Path) -> dict[str, Any] | None:
    """sweep.json under ``folder/sweep/`` (None if absent or unreadable)."""
    import json

    p = Path(folder) / "sweep" / "sweep.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None
