"""Benchmark: `planner.energy.power_split` per call, efficiency map + battery model vs constant.

    python benchmarks/bench_energy.py [--repeat 200]

Arrays of 200 (a speed-DP layer), 10 000 and 1 000 000 points (a long results table), seeded.
Prints median and p99 per call for the Bolt preset (motor map, transmission, wheel inertia,
I^2 R battery) and for the same car with ``efficiency_model = "constant"`` and no battery model,
measured in one run so their ratio is meaningful on a shared machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.energy import power_split  # noqa: E402
from planner.vehicle import PRESETS  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    args = ap.parse_args()
    bolt = PRESETS["bolt_2020"]
    const = replace(bolt, efficiency_model="constant", battery_resistance_ohm=0.0)
    rng = np.random.default_rng(7)
    for n in (200, 10_000, 1_000_000):
        v, a, g = rng.uniform(0, 40, n), rng.uniform(-4, 3, n), rng.uniform(-0.05, 0.05, n)
        reps = max(5, args.repeat if n <= 10_000 else args.repeat // 20)
        times: dict[str, list[float]] = {"map+battery": [], "constant": []}
        for _ in range(reps):  # interleaved, so load changes hit both alike
            for name, veh in (("map+battery", bolt), ("constant", const)):
                t0 = time.perf_counter()
                power_split(v, a, g, veh)
                times[name].append(time.perf_counter() - t0)
        row = []
        for name, ts in times.items():
            ts.sort()
            row.append(f"{name}: median {statistics.median(ts) * 1e3:.3f} ms, "
                       f"p99 {ts[min(len(ts) - 1, int(0.99 * len(ts)))] * 1e3:.3f} ms")
        ratio = statistics.median(times["map+battery"]) / statistics.median(times["constant"])
        print(f"n={n:>9,}  " + "  |  ".join(row) + f"  |  ratio {ratio:.2f}")


if __name__ == "__main__":
    main()
