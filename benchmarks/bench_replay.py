"""Benchmark: closed-loop replay of a sample log with both planners, metrics, report, figures
and (optionally) the Rerun recording, with the time split by stage (target: urban_udds.mcap,
1369 s at 10 Hz, <= 60 s wall).

    python benchmarks/bench_replay.py [LOG] [--end S] [--workers N] [--no-rrd] [--compare-workers]

Prints read / planners (per planner: inside plan() vs the engine around it) / table / metrics /
report+figures / recording / total. ``--compare-workers`` runs the planners once with 1 and
once with 2 processes (on the same window) and prints both walls.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from jobs.replay_job import ReplayOptions, run_replay, write_outputs

ROOT = Path(__file__).resolve().parent.parent


def one(log: Path, end: float | None, workers: int | None, rrd: bool) -> dict[str, float]:
    """One replay + outputs; returns the timing breakdown (s)."""
    t0 = time.perf_counter()
    run = run_replay(log, ReplayOptions(end_s=end, workers=workers))
    with tempfile.TemporaryDirectory() as tmp:
        write_outputs(run, Path(tmp) / log.stem, rrd=rrd)
    timing = dict(run.timing_s)
    timing["total_s"] = time.perf_counter() - t0
    ticks = {d: v["ticks"] for d, v in run.run_info["drivers"].items()}
    timing["_ticks"] = ticks  # type: ignore[assignment]
    return timing


def show(title: str, timing: dict) -> None:
    print(f"== {title}")
    print(f"   ticks per driver: {timing.pop('_ticks')}")
    for k, v in timing.items():
        print(f"   {k:28s} {v:8.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", default=str(ROOT / "sample_logs" / "urban_udds.mcap"))
    ap.add_argument("--end", type=float, default=None)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--no-rrd", action="store_true")
    ap.add_argument("--compare-workers", action="store_true")
    args = ap.parse_args()
    log = Path(args.log)
    if args.compare_workers:
        for w in (1, 2):
            show(f"{log.name} end={args.end} workers={w}", one(log, args.end, w, not args.no_rrd))
        return
    show(f"{log.name} end={args.end} workers={args.workers or 'auto'}",
         one(log, args.end, args.workers, not args.no_rrd))


if __name__ == "__main__":
    main()
