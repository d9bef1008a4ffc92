"""What reporting progress costs the planning loop: `jobs.task_progress.TaskProgress.ticks`
called once per tick (as the engines do), against a no-op callback.

Prints the median and p99 per-call cost over batches of calls, and how many file writes the
rate limit let through. Usage: ``python benchmarks/bench_progress.py [--calls 200000]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from jobs.task_progress import TaskProgress


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--calls", type=int, default=200_000)
    ap.add_argument("--batch", type=int, default=1000)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tp = TaskProgress(Path(d) / "progress-ehmpp.json")
        writes = [0]
        orig = tp._write

        def counting() -> None:
            writes[0] += 1
            orig()
        tp._write = counting  # type: ignore[method-assign]

        def noop(done: int, total: int, frac: float) -> None:
            pass

        res = {}
        for name, fn in (("no-op callback", noop), ("TaskProgress.ticks", tp.ticks)):
            per = []
            total = a.calls
            for b in range(0, total, a.batch):
                t0 = time.perf_counter_ns()
                for k in range(b, b + a.batch):
                    fn(k, total + 1, k / total)
                per.append((time.perf_counter_ns() - t0) / a.batch)
            res[name] = np.asarray(per)
        for name, per in res.items():
            print(f"{name:22s} median {np.median(per):7.0f} ns/call  p99 {np.percentile(per, 99):7.0f} ns/call")
        print(f"file writes let through: {writes[0]} for {a.calls} ticks")
        print(f"load average: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
