"""The oracle's frontier beside a sweep: the least energy any driver could have used for the
sweep's trip (same start, same destination) as a function of trip time.

Why: the sweep's curves say what each planner trades between energy and time; the oracle's
frontier says how far each point is from the best possible at its own trip time (the
clairvoyant bound of `replay.sim.oracle`). One oracle solve per completed run, at its trip time
over the sweep's distance and bounded by the vehicles that run had ahead of it (as a replay's
oracle, `replay.sim.oracle_world.ahead_of`: the recorded world is placed around the recorded
driver, and a run that pulled ahead of it never met the cars the recorded driver queued behind;
bounding the oracle by those made it slower than the runs, "too short" at the baseline's trip
time, and costlier than EHMPP + SPaT at its own). Runs with the same trip time (to
`TIME_QUANTUM_S`) and the same vehicles ahead share one solve. Every completed run gets an
optimality gap at exactly its own time and distance, 100 (e_run - e_oracle) / e_run on
end-state-normalised Wh/km (a replay's ``comparison.optimality_gap``), and each planner its share
of the baseline's gap to the oracle at equal trip time (`metrics.sweep_gap`).

Entry point: `add_oracle_frontier(summary, log, options, traces)` (plain data in, the sweep.json
dict extended in place).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from metrics.sweep_gap import KEY as GAP_KEY, time_matched_gap_closed

ENERGY = "wh_per_km_normalised"
TIME_QUANTUM_S = 0.1  # runs whose trip times agree to this (and had the same cars ahead) are one oracle solve
Trace = dict[str, list[float]]  # {"t": times, "s": stations} of one run up to the destination


def _rounded(t: float) -> float:
    return round(float(t) / TIME_QUANTUM_S) * TIME_QUANTUM_S


def frontier_times(runs: list[dict[str, Any]]) -> list[float]:
    """The distinct trip times (rounded to `TIME_QUANTUM_S`) of the completed runs, sorted."""
    return sorted({_rounded(r["trip_time_s"]) for r in runs if r.get("completed") and r.get("trip_time_s") is not None})


def frontier_solves(runs: list[dict[str, Any]], traces: dict[tuple[str, str], Trace | None],
                    drive: Any) -> list[dict[str, Any]]:
    """The oracle solves the completed runs need, by trip time: ``[{"time_s", "runs": [[planner,
    cruise], ...], "trace": the first run's trace or None}]``. Runs share a solve when their
    rounded trip times agree and the same vehicle snapshots are ahead of them (None: the whole
    recorded world, for a run without a trace)."""
    import numpy as np

    from replay.sim.oracle_world import ahead_of

    groups: dict[tuple[float, bytes], dict[str, Any]] = {}
    for r in runs:
        if not r.get("completed") or r.get("trip_time_s") is None:
            continue
        tr = traces.get((r["planner"], r["cruise"]))
        kept = (ahead_of(drive, np.asarray(tr["t"], float), np.asarray(tr["s"], float)).obstacles
                if tr and tr.get("t") else drive.obstacles)
        key = (_rounded(r["trip_time_s"]), str(kept.height).encode() + kept.hash_rows().to_numpy().tobytes())
        g = groups.setdefault(key, {"time_s": key[0], "runs": [], "trace": tr})
        g["runs"].append([r["planner"], r["cruise"]])
    return sorted(groups.values(), key=lambda g: (g["time_s"], g["runs"]))


def run_gaps(runs: list[dict[str, Any]], frontier: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each run's optimality gap against the oracle at its own trip time: a list of
    ``{"planner", "cruise", "trip_time_s", "wh_per_km_normalised", "oracle_wh_per_km_normalised",
    "gap_pct"}``; ``gap_pct`` null with a ``reason`` where the run did not complete or the
    oracle has no solution at that time. A frontier point serves the runs it lists
    (``"runs"``), else (older sweeps) every run at its time."""
    by_run = {tuple(k): p for p in frontier for k in p.get("runs") or []}
    by_time = {round(p["time_s"] / TIME_QUANTUM_S): p for p in frontier if not p.get("runs")}
    out = []
    for r in runs:
        row: dict[str, Any] = {"planner": r["planner"], "cruise": r["cruise"],
                               "trip_time_s": r.get("trip_time_s"), ENERGY: r.get(ENERGY),
                               "oracle_wh_per_km_normalised": None, "gap_pct": None, "reason": None}
        if not r.get("completed") or r.get(ENERGY) is None:
            row["reason"] = "the run did not reach the destination: no comparable trip time"
        else:
            p = by_run.get((r["planner"], r["cruise"])) or by_time.get(round(float(r["trip_time_s"]) / TIME_QUANTUM_S))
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
    "time_s", "runs", "trace"}`` (`frontier_solves`); returns `oracle_frontier`'s one-element
    list, with ``"runs"``."""
    from dataclasses import fields

    from jobs.replay_job import read_log
    from jobs.sweep import SweepOptions
    from replay.logs.adapters.mapping import AdapterSettings, use_settings

    o = {k: v for k, v in task["options"].items() if k in {f.name for f in fields(SweepOptions)}}
    options = SweepOptions(**o)
    with use_settings(AdapterSettings(**options.adapter)):
        drive = read_log(task["log"], options.replay_options())
    return _solve(drive, options, task)


def _solve(drive: Any, options: Any, task: dict[str, Any]) -> list[dict[str, Any]]:
    """`frontier_point` on a drive already read: the oracle bounded by the cars ahead of the
    task's run."""
    import numpy as np

    from planner.vehicle import load_vehicle
    from replay.sim.oracle import OracleConfig, oracle_frontier
    from replay.sim.oracle_world import ahead_of

    tr = task.get("trace")
    if tr and tr.get("t"):
        drive = ahead_of(drive, np.asarray(tr["t"], float), np.asarray(tr["s"], float))
    points = oracle_frontier(drive, load_vehicle(options.vehicle), float(task["distance_m"]),
                             [float(task["time_s"])], OracleConfig())
    return [{**p, "runs": task["runs"]} for p in points]


def add_oracle_frontier(summary: dict[str, Any], log: str | Path, options: Any,
                        traces: dict[tuple[str, str], Trace | None] | None = None) -> dict[str, Any]:
    """Solve the oracle for every completed run (its trip time, the sweep's trip distance, the
    vehicles it had ahead of it: ``traces`` by (planner, cruise), `frontier_solves`) and add
    ``oracle_frontier`` (points, each with the ``runs`` it serves), ``oracle_gaps`` (per run),
    ``gap_closed_time_matched`` (`metrics.sweep_gap`: each planner's share of the baseline's gap
    to the oracle at equal trip time) and ``oracle`` (what was solved, how long it took;
    ``reason`` when it could not be) to ``summary`` (the sweep.json dict). With
    ``options.jobs`` > 1 the solves run on that many local processes. Never raises for the
    oracle's own failures: the sweep's results stand without it."""
    from dataclasses import asdict

    from jobs.backends import run_tasks
    from jobs.replay_job import read_log
    from planner.errors import UserError
    from replay.sim.oracle import OracleConfig, config_dict

    runs = summary.get("runs", [])
    times = frontier_times(runs)
    info: dict[str, Any] = {"clairvoyant": True, "distance_m": summary.get("trip_distance_m"),
                            "times_s": times, "bounded_by": "the vehicles each run had ahead of it",
                            "reason": None}
    summary["oracle"], summary["oracle_frontier"], summary["oracle_gaps"] = info, [], []
    if not times or not summary.get("trip_distance_m"):
        info["reason"] = "no run reached the destination: no trip time to match the oracle to"
        summary[GAP_KEY] = time_matched_gap_closed(runs, [], summary.get("defaults") or {},
                                                   quantum_s=TIME_QUANTUM_S)
        return summary
    t0 = time.perf_counter()
    distance = float(summary["trip_distance_m"])
    try:
        info["grid"] = config_dict(OracleConfig())
        drive = read_log(log, options.replay_options())
        solves = frontier_solves(runs, traces or {}, drive)
        info["solves"] = len(solves)
        tasks = [{"log": str(log), "options": asdict(options), "distance_m": distance, **g} for g in solves]
        jobs = min(int(getattr(options, "jobs", 1) or 1), len(tasks))
        if jobs > 1:
            points = [p for res in run_tasks(frontier_point, tasks, jobs) for p in res]
        else:
            points = [p for t in tasks for p in _solve(drive, options, t)]
        summary["oracle_frontier"] = sorted(points, key=lambda p: (p["time_s"], p["runs"]))
    except UserError as err:
        info["reason"] = err.problem
    except Exception as err:  # noqa: BLE001 - the oracle must never spoil the sweep's results
        info["reason"] = f"oracle failed: {err!r}"
    info["solve_s"] = time.perf_counter() - t0
    summary["oracle_gaps"] = run_gaps(runs, summary["oracle_frontier"])
    summary[GAP_KEY] = time_matched_gap_closed(runs, summary["oracle_frontier"], summary.get("defaults") or {},
                                               quantum_s=TIME_QUANTUM_S)
    return summary


__all__ = ["frontier_times", "frontier_solves", "run_gaps", "frontier_curve", "frontier_point", "add_oracle_frontier"]
