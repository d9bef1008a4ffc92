"""Benchmark: a fleet of variant logs through `ehmpp replay`, wall time with --jobs 1 and
--jobs 2 (the scaling ratio), and the Ray backend's overhead against the local one.

    python benchmarks/bench_fleet.py [--source LOG] [--logs 16] [--end 600] [--ray] [--keep DIR]
                                     [--order jobs1,jobs2,ray]

The fleet: ``--logs`` scenario variants (`ehmpp make-logs --variants`) of a sample log (default
sample_logs/urban_udds.mcap), each replayed for its first ``--end`` seconds (default 600: ten
minutes of log a variant). Every run is the real CLI as a subprocess into a fresh output folder,
with --no-rrd (the recording is benchmarked apart). Prints the wall
of each run, the per-log walls the batch measured (median and p99), the scaling ratio
wall(jobs 1) / wall(jobs 2), the Ray overhead wall(ray, 2 CPUs) / wall(local, jobs 2), and the
load average before and after (the machine is shared: compare ratios from one run).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def cli(*args: str) -> float:
    """Run ``ehmpp ARGS`` (must succeed); its wall time, s."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"ehmpp {' '.join(args)} failed ({r.returncode}): {r.stderr[-2000:]}")
    return time.perf_counter() - t0


def per_log(out: Path) -> list[float]:
    """Planner-loop seconds per log and planner from each run.json (what a task costs)."""
    walls = []
    for info in sorted(out.glob("*/run.json")):
        t = json.loads(info.read_text())["timing_s"]
        walls += [v for k, v in t.items() if k.endswith("_loop_s")]
    return walls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", type=Path, default=ROOT / "sample_logs" / "urban_udds.mcap")
    ap.add_argument("--logs", type=int, default=16)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--end", type=float, default=600.0, help="replay the first END seconds of each log")
    ap.add_argument("--ray", action="store_true", help="also run the Ray backend (needs ehmpp[ray])")
    ap.add_argument("--keep", type=Path, default=None, help="work in this folder and keep it")
    ap.add_argument("--order", default="jobs1,jobs2,ray",
                    help="the order of the runs (e.g. jobs2,ray,jobs1: the two-CPU runs first)")
    args = ap.parse_args()
    window = ["--end", str(args.end)] if args.end is not None else []
    by_key = {"jobs1": ("local, --jobs 1", ["--jobs", "1", *window]),
              "jobs2": ("local, --jobs 2", ["--jobs", "2", *window]),
              "ray": ("ray, 2 CPUs", ["--jobs", "2", *window, "--backend", "ray"])}
    order = [k.strip() for k in args.order.split(",") if k.strip()]
    if sorted(set(order)) != sorted(order) or not {"jobs1", "jobs2"} <= set(order) <= set(by_key):
        raise SystemExit(f"--order: give jobs1, jobs2 and optionally ray once each, not {args.order!r}")
    runs = [by_key[k] for k in order if k != "ray" or args.ray]
    work = args.keep or Path(tempfile.mkdtemp(prefix="ehmpp-bench-fleet-"))
    work.mkdir(parents=True, exist_ok=True)
    fleet = work / "fleet"
    print(f"load average before: {load()}", flush=True)
    reuse = args.keep is not None and (fleet / f"{args.source.stem}_v000.mcap").exists()
    t_make = 0.0 if reuse else cli("make-logs", str(fleet), "--from", str(args.source),
                                   "--variants", str(args.logs), "--seed", str(args.seed), "--force")
    print(f"make-logs: {args.logs} variants of {args.source.name} in {t_make:.1f} s", flush=True)
    walls: dict[str, float] = {}
    for i, (name, extra) in enumerate(runs):
        out = work / f"out{i}"
        walls[name] = cli("replay", str(fleet), "--out", str(out), "--no-rrd", "--force", *extra)
        tasks = np.array(per_log(out))
        print(f"{name}: wall {walls[name]:.1f} s for {args.logs} logs; planner task median "
              f"{np.median(tasks):.1f} s, p99 {np.percentile(tasks, 99):.1f} s; load {load()}", flush=True)
    j1, j2 = walls["local, --jobs 1"], walls["local, --jobs 2"]
    print(f"scaling: wall(jobs 1) / wall(jobs 2) = {j1 / j2:.2f} (2.00 = perfect on 2 free cores)")
    if "ray, 2 CPUs" in walls:
        print(f"ray overhead: wall(ray) / wall(local jobs 2) = {walls['ray, 2 CPUs'] / j2:.2f}"
              f" ({walls['ray, 2 CPUs'] - j2:+.1f} s)")
    print(f"load average after: {load()}")
    print(f"work folder: {work}")


if __name__ == "__main__":
    main()
