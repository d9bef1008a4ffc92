"""The oracle's frontier beside a sweep: the least energy any driver could have used for the
sweep's trip (same start, same destination) as a function of trip time.

Why: the sweep's curves say what each planner trades between energy and time; the oracle's
frontier says how far each point is from the best possible at its own trip time (the
clairvoyant bound of `replay.sim.oracle`). One oracle solve per distinct trip time of the
sweep's completed runs, so every completed run gets an optimality gap at exactly its own time
and distance; each run's gap is 100 (e_run - e_oracle) / e_run on end-state-normalised Wh/km,
the same definition as a replay's ``comparison.optimality_gap``.

Entry point: `add_oracle_frontier(summary, log, options)` (plain data in, the sweep.json dict
extended in place).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from metrics.sweep_gap import KEY as GAP_KEY, time_matched_gap_closed

ENERGY = "wh_per_km_normalised"
TIME_QUANTUM_S = 0.1  # runs whose trip times agree to this are one oracle solve


def frontier_times(runs: list[dict[str, Any]]) -> list[float]:
    """The distinct trip times (rounded to `TIME_QUANTUM_S`) of the completed runs, sorted."""
    times = {round(float(r["trip_time_s"]) / TIME_QUANTUM_S) * TIME_QUANTUM_S
             for r in runs if r.get("completed") and r.get("trip_time_s") is not None}
    return sorted(times)


def run_gaps(runs: list[dict[str, Any]], frontier: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each run's optimality gap against the oracle at its own trip time: a list of
    ``{"planner", "cruise", "trip_time_s", "wh_per_km_normalised", "oracle_wh_per_km_normalised",
    "gap_pct"}``; ``gap_pct`` null with a ``reason`` where the run did not complete or the
    oracle has no solution at that time."""
    by_time = {round(p["time_s"] / TIME_QUANTUM_S): p for p in frontier}
    out = []
    for r in runs:
        row: dict[str, Any] = {"planner": r["planner"], "cruise": r["cruise"],
                               "trip_time_s": r.get("trip_time_s"), ENERGY: r.get(ENERGY),
                               "oracle_wh_per_km_normalised": None, "gap_pct": None, "reason": None}
        if not r.get("completed") or r.get(ENERGY) is None:
            row["reason"] = "the run did not reach the destination: no comparable trip time"
        else:
            p = by_time.get(round(float(r["trip_time_s"]) / TIME_QUANTUM_S))
            if p is None or p.get("normalised_wh_per_km") is None:
                row["reason"] = (p or {}).get("reason") or "no oracle solution at this trip time"
            else:
                e, eo = float(r[ENERGY]), float(p["normalised_wh_per_km"])
                row["oracle_wh_per_km_normalised"] = eo
                row["gap_pct"] = 100.0 * (e - eo) / e if e > 0 else None
                if row["gap_pct"] is None:
                    row["reason"] = "the run's normalised energy is not positive: a gap is not defined"
        out.append(row)
    return out


def frontier_curve(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """The oracle's frontier as an ``extra_curves`` entry of `metrics.pareto_figure` (empty
    when the summary has no feasible oracle point)."""
    pts = [p for p in summary.get("oracle_frontier") or [] if p.get("normalised_wh_per_km") is not None]
    if not pts:
        return []
    from metrics.figures import COLORS

    return [{"label": "oracle (clairvoyant bound)", "trip_time_s": [p["time_s"] for p in pts],
             "wh_per_km": [p["normalised_wh_per_km"] for p in pts], "color": COLORS.get("oracle")}]


def frontier_point(task: dict[str, Any]) -> list[dict[str, Any]]:
    """One oracle solve of a frontier (a top-level function of plain data, for a process pool):
    ``task`` = ``{"log", "options" (a `jobs.sweep.SweepOptions` as a dict), "distance_m",
    "time_s"}``; returns `oracle_frontier`'s one-element list."""
    from dataclasses import fields

    from jobs.replay_job import read_log
    from jobs.sweep import SweepOptions
    from planner.vehicle import load_vehicle
    from replay.logs.adapters.mapping import AdapterSettings, use_settings
    from replay.sim.oracle import OracleConfig, oracle_frontier

    o = {k: v for k, v in task["options"].items() if k in {f.name for f in fields(SweepOptions)}}
    options = SweepOptions(**o)
    with use_settings(AdapterSettings(**options.adapter)):
        drive = read_log(task["log"], options.replay_options())
    return oracle_frontier(drive, load_vehicle(options.vehicle), float(task["distance_m"]),
                           [float(task["time_s"])], OracleConfig())


def _parallel_frontier(log: str | Path, options: Any, distance: float, times: list[float],
                       jobs: int) -> list[dict[str, Any]]:
    """`frontier_point` of every time on ``jobs`` local processes, in time order."""
    from dataclasses import asdict

    from jobs.backends import run_tasks

    opts = asdict(options)
    tasks = [{"log": str(log), "options": opts, "distance_m": distance, "time_s": t} for t in times]
    points = [p for res in run_tasks(frontier_point, tasks, jobs) for p in res]
    return sorted(points, key=lambda p: p["time_s"])


def add_oracle_frontier(summary: dict[str, Any], log: str | Path, options: Any) -> dict[str, Any]:
    """Solve the oracle at every completed run's trip time over the sweep's trip distance and
    add ``oracle_frontier`` (points), ``oracle_gaps`` (per run), ``gap_closed_time_matched``
    (`metrics.sweep_gap`: each planner's share of the baseline's gap to the oracle at equal trip
    time) and ``oracle`` (what was solved, how long it took; ``reason`` when it could not be) to
    ``summary`` (the sweep.json dict).
    With ``options.jobs`` > 1 the solves run on that many local processes. Never raises for the
    oracle's own failures: the sweep's results stand without it."""
    from planner.errors import UserError
    from planner.vehicle import load_vehicle
    from jobs.replay_job import read_log
    from replay.sim.oracle import OracleConfig, config_dict, oracle_frontier

    times = frontier_times(summary.get("runs", []))
    info: dict[str, Any] = {"clairvoyant": True, "distance_m": summary.get("trip_distance_m"),
                            "times_s": times, "reason": None}
    summary["oracle"], summary["oracle_frontier"], summary["oracle_gaps"] = info, [], []
    if not times or not summary.get("trip_distance_m"):
        info["reason"] = "no run reached the destination: no trip time to match the oracle to"
        summary[GAP_KEY] = time_matched_gap_closed(summary.get("runs", []), [], summary.get("defaults") or {},
                                                   quantum_s=TIME_QUANTUM_S)
        return summary
    t0 = time.perf_counter()
    distance = float(summary["trip_distance_m"])
    jobs = min(int(getattr(options, "jobs", 1) or 1), len(times))
    try:
        cfg = OracleConfig()
        info["grid"] = config_dict(cfg)
        if jobs > 1:
            summary["oracle_frontier"] = _parallel_frontier(log, options, distance, times, jobs)
        else:
            drive = read_log(log, options.replay_options())
            summary["oracle_frontier"] = oracle_frontier(drive, load_vehicle(options.vehicle), distance, times, cfg)
    except UserError as err:
        info["reason"] = err.problem
    except Exception as err:  # noqa: BLE001 - the oracle must never spoil the sweep's results
        info["reason"] = f"oracle failed: {err!r}"
    info["solve_s"] = time.perf_counter() - t0
    summary["oracle_gaps"] = run_gaps(summary.get("runs", []), summary["oracle_frontier"])
    summary[GAP_KEY] = time_matched_gap_closed(summary.get("runs", []), summary["oracle_frontier"],
                                               summary.get("defaults") or {}, quantum_s=TIME_QUANTUM_S)
    return summary


__all__ = ["frontier_times", "run_gaps", "frontier_curve", "frontier_point", "add_oracle_frontier"]
