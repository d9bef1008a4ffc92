"""Benchmark: the energy-optimal oracle over a whole sample log (target: urban_udds, 1369 s,
in <= 60 s with peak memory <= 2 GB on the 2-core machine).

    python benchmarks/bench_oracle.py [--log sample_logs/urban_udds.mcap] [--repeat 3]
        [--time T --distance D] [--bucket 1.0] [--corridor 50]

Default T and D: the logged driver's trip time and distance (the replay matches the oracle to
a planner's, which needs a full replay first). The first repeat includes numba's JIT load (the
kernel is cached on disk after the first run ever). Prints every wall time, the median and the
p99 (nearest rank; with few repeats it is the maximum), the process CPU time (the oracle is
single-threaded: on an idle machine wall ~ cpu), the peak traced Python/numpy memory and the
process's peak RSS, and the load average.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import time
import tracemalloc
from pathlib import Path

from planner.vehicle import load_vehicle
from replay.logs.reader import read_drive
from replay.sim.results import logged_trace
from replay.sim.oracle import OracleConfig, solve_oracle
from planner.energy import trace_energy

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=str(ROOT / "sample_logs" / "urban_udds.mcap"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--time", type=float, default=None)
    ap.add_argument("--distance", type=float, default=None)
    ap.add_argument("--bucket", type=float, default=OracleConfig.bucket_m)
    ap.add_argument("--corridor", type=float, default=OracleConfig.corridor_m)
    args = ap.parse_args()
    veh = load_vehicle(None)
    drive = read_drive(args.log)
    lt = logged_trace(drive)
    e = trace_energy(lt.t, lt.v, None, drive.route.grade_at(lt.s), veh)
    T = args.time if args.time is not None else e.duration_s
    D = args.distance if args.distance is not None else e.distance_m
    cfg = OracleConfig(bucket_m=args.bucket, corridor_m=args.corridor)
    print(f"log {Path(args.log).name}: T = {T:.1f} s, D = {D:.1f} m (logged: {e.wh_per_km:.1f} Wh/km)")
    print(f"load average before: {os.getloadavg()}")
    walls, cpus, peak = [], [], 0
    for i in range(args.repeat):
        tracemalloc.start()
        t0, c0 = time.perf_counter(), time.process_time()
        r = solve_oracle(drive, veh, T, D, cfg)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        peak = max(peak, tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        print(f"  run {i + 1}: wall {walls[-1]:.1f} s, cpu {cpus[-1]:.1f} s; oracle {r.energy.wh_per_km:.1f} Wh/km "
              f"(normalised {r.normalised_wh_per_km:.1f}) in {r.time_s:.1f} s over {r.distance_m:.0f} m; "
              f"stats {r.stats}")
    srt = sorted(walls)
    p99 = srt[min(len(srt) - 1, int(0.99 * len(srt)))]
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"wall s: median {statistics.median(walls):.1f}, p99 {p99:.1f}, min {srt[0]:.1f}")
    print(f"process cpu s (what the oracle itself used; on a loaded machine wall >> cpu): median "
          f"{statistics.median(cpus):.1f}, max {max(cpus):.1f}")
    print(f"peak traced memory {peak / 1e6:.0f} MB, peak RSS {rss_mb:.0f} MB")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
