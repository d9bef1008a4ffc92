"""Benchmark: where a closed-loop replay's planning time goes, per stage, averaged over every tick.

    python benchmarks/bench_stages.py [LOG] [--planner ehmpp] [--end S]

Replays one planner over LOG (default: sample_logs/urban_udds.mcap, the whole log) in this
process, after a 20 s warm-up replay that loads the compiled kernels, and prints the loop wall,
the time inside `plan()`, the engine's time per tick around it, and for each stage timer of the
planner's diagnostics (`Diagnostics.stage_ms`) its total and its mean per tick. Means, not
medians: a stage that runs on few ticks (the path DP) counts by what it costs the whole replay.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from jobs.replay_job import ReplayOptions, read_log, run_planner  # noqa: E402
from planner.vehicle import load_vehicle  # noqa: E402
import planner.pipeline as pipeline  # noqa: E402
from replay.sim.results import logged_trace  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", default=str(ROOT / "sample_logs" / "urban_udds.mcap"))
    ap.add_argument("--planner", default="ehmpp")
    ap.add_argument("--end", type=float, default=None, help="replay only up to this drive time (s)")
    args = ap.parse_args()
    vehicle = load_vehicle(None)
    warm = ReplayOptions(end_s=20.0)
    run_planner(read_log(args.log, warm), vehicle, args.planner, warm, logged_trace(read_log(args.log, warm)))
    options = ReplayOptions(end_s=args.end)
    drive = read_log(args.log, options)
    logged = logged_trace(drive)
    stages: dict[str, list[float]] = collections.defaultdict(list)
    walls: list[float] = []
    plan = pipeline.Planner.plan

    def timed_plan(self, request):
        t = time.perf_counter()
        trajectory = plan(self, request)
        walls.append(time.perf_counter() - t)
        for name, ms in trajectory.diagnostics.stage_ms.items():
            stages[name].append(ms)
        return trajectory

    pipeline.Planner.plan = timed_plan
    t0 = time.perf_counter()
    run_planner(drive, vehicle, args.planner, options, logged)
    wall = time.perf_counter() - t0
    pipeline.Planner.plan = plan
    n = len(walls)
    print(f"{args.planner} on {Path(args.log).name}: {n} ticks, loop wall {wall:.2f} s, inside plan() "
          f"{sum(walls):.2f} s, engine {(wall - sum(walls)) / n * 1e3:.3f} ms/tick")
    for name, ms in sorted(stages.items(), key=lambda kv: -sum(kv[1])):
        v = np.asarray(ms)
        print(f"  {name:16s} {v.sum() / 1e3:6.2f} s   mean {v.sum() / n:6.3f} ms/tick")


if __name__ == "__main__":
    main()
