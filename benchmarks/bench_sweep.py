"""Benchmark: a cruise-speed sweep (`ehmpp sweep`) of both planners, wall time and per-run times.

    python benchmarks/bench_sweep.py [LOG] [--end S] [--cruise LIST] [--jobs N] [--out DIR]

Default: 7 settings (40,50,60,70,80,90,limit) x 2 planners, plus EHMPP's default (v_opt): 15
closed-loop runs on ``urban_udds.mcap --end 600`` with ``--jobs 2``. Prints the wall time, the
median and p99 of the time from one finished run to the next (a run's share of the wall) and
the load average before and after (the machine is shared: compare ratios from one run). With
``--out`` the sweep folder is kept (the README's time-matched numbers come from it).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from jobs.sweep import SweepOptions, parse_settings, run_sweep, write_sweep

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", default=str(ROOT / "sample_logs" / "urban_udds.mcap"))
    ap.add_argument("--end", type=float, default=600.0)
    ap.add_argument("--cruise", default="40,50,60,70,80,90,limit")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    opts = SweepOptions(settings=parse_settings(args.cruise), end_s=args.end, jobs=args.jobs)
    load0 = os.getloadavg()
    stamps: list[float] = []
    t0 = time.perf_counter()
    res = run_sweep(args.log, opts, progress=lambda d, n, row: stamps.append(time.perf_counter()))
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()
    gaps = np.diff([t0, *stamps])
    print(f"== sweep {Path(args.log).name} end={args.end} cruise={args.cruise} jobs={args.jobs}: "
          f"{res.rows.height} runs")
    print(f"   wall                 {wall:8.1f} s")
    print(f"   per finished run     median {np.median(gaps):.1f} s, p99 {np.percentile(gaps, 99):.1f} s")
    print(f"   load average         {load0[0]:.1f} before, {load1[0]:.1f} after (1 min)")
    tm = res.summary["time_matched"]
    te = res.summary["time_matched_ehmpp_default"]
    print(f"   time_matched         {tm['saving_pct']} ({tm['reason']})")
    print(f"   time_matched_ehmpp   {te['saving_pct']} ({te['reason']})")
    if args.out is not None:
        target = args.out / Path(args.log).stem / "sweep"
        write_sweep(res, target, force=True)
        print(f"   outputs              {target}")
    else:
        with tempfile.TemporaryDirectory() as tmp:
            write_sweep(res, Path(tmp) / "sweep")


if __name__ == "__main__":
    main()
