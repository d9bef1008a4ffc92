"""Benchmark: compute_metrics over a synthesized 1-million-row results table (target <= 1 s).

    python benchmarks/bench_metrics.py [--rows 1000000] [--repeat 3]

The table has three drivers of rows/3 ticks each at 10 Hz with a realistic urban speed trace
(seeded), so every metric (histogram, regen band, energy model, safety, comfort, health) does its
full work. Prints the best and median wall time.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import polars as pl

from metrics.summary import compute_metrics
from planner.energy import power_split
from planner.vehicle import load_vehicle
from replay.sim.results import SCHEMA


def synth_table(rows: int, seed: int = 7) -> pl.DataFrame:
    """A results table of ``rows`` rows (3 drivers), seeded."""
    rng = np.random.default_rng(seed)
    veh = load_vehicle(None)
    n = rows // 3
    frames = []
    for k, drv in enumerate(("ehmpp", "baseline", "logged")):
        t = np.arange(n) * 0.1
        a = np.clip(np.convolve(rng.normal(0, 0.6, n), np.ones(30) / 30 * 4, "same"), -4, 2.5)
        v = np.clip(np.cumsum(a) * 0.1 + 8, 0, 30)
        a = np.gradient(v, t)
        s = np.cumsum(v) * 0.1
        grade = 0.01 * np.sin(s / 500)
        sp = power_split(v, a, grade, veh)
        gap = np.where(rng.random(n) < 0.6, rng.uniform(2, 80, n), np.nan)
        ttc = np.where(np.isfinite(gap) & (rng.random(n) < 0.5), gap / rng.uniform(0.5, 10, n), np.nan)
        timing = rng.gamma(4, 5, n) if drv != "logged" else np.full(n, np.nan)
        frames.append(pl.DataFrame({
            "driver": [drv] * n, "tick": np.arange(n), "t": t, "s": s, "l": rng.normal(0, 0.1, n),
            "x": s, "y": np.zeros(n), "yaw": np.zeros(n), "v": v, "a": a,
            "jerk": np.concatenate([[0.0], np.diff(a) / 0.1]), "grade": grade,
            "phase": np.where(a > 0.05, "accelerate", np.where(a < -0.05, "decelerate", "cruise")),
            "traction_w": sp.traction_w, "regen_w": sp.regen_w, "friction_w": sp.friction_w,
            "aux_w": sp.aux_w, "battery_w": sp.battery_w, "gap_m": gap, "ttc_s": ttc, "clearance_m": gap,
            "collision": np.zeros(n, bool), "collision_at_fault": np.zeros(n, bool),
            "red_violation": np.zeros(n, bool),
            "fallback_rung": rng.choice([0, 0, 0, 0, 1, 2], n), "cycle_ms": timing,
            "path_dp_ms": timing * 0.3, "path_qp_ms": timing * 0.2, "speed_dp_ms": timing * 0.3,
            "speed_qp_ms": timing * 0.2,
        }, schema=SCHEMA).with_columns(pl.col("gap_m", "ttc_s", "clearance_m", "cycle_ms", "path_dp_ms", "path_qp_ms",
                                              "speed_dp_ms", "speed_qp_ms").fill_nan(None)))
    return pl.concat(frames)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    veh = load_vehicle(None)
    t0 = time.perf_counter()
    table = synth_table(args.rows)
    print(f"synthesized {table.height} rows in {time.perf_counter() - t0:.2f} s")
    info = {"log": "synthetic", "vehicle": veh.to_dict(), "mode": "closed-loop", "drivers": {}}
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        m = compute_metrics(table, info, veh)
        times.append(time.perf_counter() - t0)
    print(f"compute_metrics on {table.height} rows: best {min(times):.3f} s, "
          f"median {statistics.median(times):.3f} s (target <= 1 s)")
    print(f"  ehmpp net {m['drivers']['ehmpp']['energy']['net_kwh']:.2f} kWh, "
          f"below-band share {m['drivers']['ehmpp']['regen_band']['below']:.3f}")


if __name__ == "__main__":
    main()
