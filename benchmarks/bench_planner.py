"""Planner benchmark: per planner, median and p99 of each stage and of the whole cycle.

Frames come from the sample logs (sample_logs/*.mcap via replay.logs.reader.read_drive): the logged
ego state, obstacles and signals at evenly spaced times (open loop: each planner is run as a
stateful planner over the frames of one log in time order). Without logs, frames are synthesised
(straight road, random lead / parked car / red light).

    python benchmarks/bench_planner.py [--frames N] [--logs DIR] [--synthetic]
"""

from __future__ import annotations

import argparse
import glob
import os
import time
from pathlib import Path

import numpy as np

from planner.pipeline import make_planner
from planner.route import Route
from planner.types import EgoState, Obstacle, PlanningRequest, Signal
from planner.vehicle import load_vehicle

STAGES = ("reference_line", "obstacles", "path_dp", "path_qp", "st_graph", "speed_dp", "speed_qp", "total")


def frames_from_logs(log_dir: Path, n_per_log: int) -> list[list[PlanningRequest]]:
    """One list of requests per log, in time order, n_per_log frames spread over the drive."""
    from replay.logs.reader import read_drive
    out = []
    for path in sorted(glob.glob(str(log_dir / "*.mcap"))):
        drive = read_drive(path)
        ego = drive.ego
        t = ego["t"].to_numpy()
        if len(t) < 2:
            continue
        idx = np.linspace(0, len(t) - 1, min(n_per_log, len(t))).astype(int)
        x, y, yaw, v = (ego[c].to_numpy() for c in ("x", "y", "yaw", "v"))
        a = np.nan_to_num(ego["a"].to_numpy())
        from replay.sim.results import project_path
        s_hint, _ = project_path(drive.route, x, y)  # the replay engine passes the ego's s
        reqs = []
        for i in idx:
            reqs.append(PlanningRequest(EgoState(float(x[i]), float(y[i]), float(yaw[i]), float(v[i]), float(a[i])),
                                        drive.route, drive.obstacles_at(float(t[i])), drive.signals_at(float(t[i])),
                                        float(t[i]), float(s_hint[i])))
        out.append(reqs)
    return out


def synthetic_frames(n: int, seed: int = 0) -> list[list[PlanningRequest]]:
    """Straight 2-lane road with a random lead, parked car or red light per frame."""
    rng = np.random.default_rng(seed)
    route = Route(centerline=np.column_stack([np.linspace(0, 3000, 301), np.zeros(301)]), lanes_left=1,
                  speed_limit_mps=np.array([15.0]))
    reqs = []
    for k in range(n):
        x0 = 20.0 + 2.0 * k
        v = float(rng.uniform(0, 15))
        obs, sig = [], []
        kind = rng.integers(0, 4)
        if kind == 1:
            obs.append(Obstacle("lead", "vehicle", x0 + rng.uniform(15, 60), 0.0, 0.0, rng.uniform(0, 12), 4.5, 1.8))
        elif kind == 2:
            obs.append(Obstacle("parked", "static", x0 + rng.uniform(30, 80), rng.uniform(-0.5, 0.5), 0.0, 0.0, 4.5, 1.8))
        elif kind == 3:
            sig.append(Signal("tl", x0 + rng.uniform(20, 120), "red"))
        reqs.append(PlanningRequest(EgoState(x0, 0.0, 0.0, v, 0.0), route, obs, sig, 0.1 * k, x0))
    return [reqs]


def run(groups: list[list[PlanningRequest]], name: str) -> dict[str, np.ndarray]:
    veh = load_vehicle()
    times: dict[str, list[float]] = {k: [] for k in STAGES}
    rungs = np.zeros(3, int)
    cold: list[float] = []
    for reqs in groups:
        planner = make_planner(name, veh)
        # The first cycle on a route smooths its whole reference line once (cached per route):
        # timed separately as "cold" and not mixed into the per-cycle statistics.
        c0 = time.perf_counter()
        make_planner(name, veh).plan(reqs[0])
        cold.append((time.perf_counter() - c0) * 1e3)
        for req in reqs:
            c0 = time.perf_counter()
            tr = planner.plan(req)
            wall = (time.perf_counter() - c0) * 1e3
            ms = tr.diagnostics.stage_ms
            for k in STAGES[:-1]:
                times[k].append(float(ms.get(k, 0.0)))
            times["total"].append(wall)
            rungs[int(tr.diagnostics.fallback_rung)] += 1
    out = {k: np.asarray(v) for k, v in times.items()}
    out["rungs"] = rungs
    out["cold"] = np.asarray(cold)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150, help="frames per log (default 150)")
    ap.add_argument("--logs", type=Path, default=Path(__file__).resolve().parent.parent / "sample_logs")
    ap.add_argument("--synthetic", action="store_true", help="synthesise frames instead of reading logs")
    args = ap.parse_args()
    groups = [] if args.synthetic else frames_from_logs(args.logs, args.frames)
    source = f"{sum(map(len, groups))} frames from {len(groups)} logs in {args.logs}"
    if not groups:
        groups = synthetic_frames(args.frames * 4)
        source = f"{len(groups[0])} synthetic frames"
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    print(f"ehmpp planner benchmark: {source}; {os.cpu_count()} CPUs, load average {load:.1f}")
    for name in ("ehmpp", "baseline"):
        res = run(groups, name)
        print(f"\n{name}  (fallback rungs nominal/relaxed/stop: {res['rungs'].tolist()}; "
              f"cold first cycle per route: {', '.join(f'{c:.0f}' for c in res['cold'])} ms)")
        print(f"  {'stage':<15}{'median ms':>11}{'p99 ms':>10}{'max ms':>10}")
        for k in STAGES:
            arr = res[k]
            print(f"  {k:<15}{np.median(arr):>11.3f}{np.percentile(arr, 99):>10.3f}{arr.max():>10.3f}")


if __name__ == "__main__":
    main()
