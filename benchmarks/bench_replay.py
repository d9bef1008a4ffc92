"""Benchmark: closed-loop replay of a sample log with both planners, metrics, report, figures
and (optionally) the Rerun recording, with the time split by stage (target: urban_udds.mcap,
1369 s at 10 Hz, <= 60 s wall).

    python benchmarks/bench_replay.py [LOG] [--end S] [--workers N] [--no-rrd] [--compare-workers]
                                      [--compare-kernels [--rounds N]] [--solver NAME] [--compare-solvers A,B]
                                      [--cli [--rounds N]]

Prints read / planners (per planner: inside plan() vs the engine around it) / table / metrics /
report+figures / recording / total, and per planner the median / p99 wall time of a cycle and of
its stages (the results table's timing columns). ``--compare-workers`` runs the planners once with 1 and
once with 2 processes (on the same window) and prints both walls. ``--compare-kernels`` runs the
replay with the planner's compiled kernels off (numpy references, ``EHMPP_KERNELS=0``) and on,
alternating for ``--rounds`` rounds, and prints each run, the medians and the ratios (planner
time inside plan() per planner, real time per planner = drive duration / that time).
``--solver pj_ipm`` replays with that QP backend (`planner.pj_backends`); ``--compare-solvers
piqp,pj_ipm`` runs the replay with each, one after the other. ``--cli`` times ``ehmpp replay LOG``
itself, as a subprocess (the batch path users run: a pool of planner processes, the outputs
written by the parent), and prints each run's wall and its metrics.json stages.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from jobs.replay_job import ReplayOptions, run_replay, write_outputs

ROOT = Path(__file__).resolve().parent.parent
# The planner processes import this module's `solver_factory` as "benchmarks.bench_replay":
# the repository root must be importable there (and here) however the script was started.
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)


def solver_factory(name: str, vehicle, config=None):
    """The built-in planner ``name`` with the QP backend named by $EHMPP_BENCH_QP_SOLVER
    (`planner.pj_backends`; the spawned planner processes inherit the variable)."""
    from dataclasses import replace

    from planner import registry
    from planner.config import default_config

    cfg = config if config is not None else default_config(name)
    return registry.make(name, vehicle, replace(cfg, qp_solver=os.environ.get(SOLVER_ENV, cfg.qp_solver)))


SOLVER_ENV = "EHMPP_BENCH_QP_SOLVER"


def one(log: Path, end: float | None, workers: int | None, rrd: bool, solver: str | None = None) -> dict[str, float]:
    """One replay + outputs (planners with QP backend ``solver``, default: their config's);
    returns the timing breakdown (s)."""
    t0 = time.perf_counter()
    extra = {}
    if solver is not None:
        os.environ[SOLVER_ENV] = solver
        extra["planner_factory"] = "benchmarks.bench_replay:solver_factory"
    run = run_replay(log, ReplayOptions(end_s=end, workers=workers, **extra))
    with tempfile.TemporaryDirectory() as tmp:
        write_outputs(run, Path(tmp) / log.stem, rrd=rrd)
    timing = dict(run.timing_s)
    timing["total_s"] = time.perf_counter() - t0
    ticks = {d: v["ticks"] for d, v in run.run_info["drivers"].items()}
    timing["_ticks"] = ticks  # type: ignore[assignment]
    timing["_cycles"] = cycle_stats(run.result.table)  # type: ignore[assignment]
    return timing


def cycle_stats(table) -> dict[str, dict[str, tuple[float, float]]]:
    """Per planner and timing column of the results table (wall ms per cycle, measured in the
    planner's process): (median, p99)."""
    import polars as pl

    from replay.sim.results import TIMING_COLUMNS

    out: dict[str, dict[str, tuple[float, float]]] = {}
    for (driver,), part in table.filter(pl.col("cycle_ms").is_not_null()).group_by(["driver"], maintain_order=True):
        out[str(driver)] = {c: (float(part[c].median()), float(part[c].quantile(0.99, "nearest")))
                            for c in TIMING_COLUMNS}
    return out


def show(title: str, timing: dict) -> None:
    print(f"== {title}")
    print(f"   ticks per driver: {timing.pop('_ticks')}")
    cycles = timing.pop("_cycles")
    for k, v in timing.items():
        print(f"   {k:28s} {v:8.2f} s")
    for driver, cols in cycles.items():  # wall time per cycle inside the replay (median / p99 ms)
        print(f"   {driver} per cycle (wall ms, median / p99): "
              + ", ".join(f"{c.removesuffix('_ms')} {m:.2f} / {p:.2f}" for c, (m, p) in cols.items()))


def compare_kernels(log: Path, end: float | None, workers: int | None, rrd: bool, rounds: int) -> None:
    """Kernels off / on alternately (the env var reaches the spawned planner processes)."""
    from planner import kernels

    runs: dict[str, list[dict]] = {"off": [], "on": []}
    for r in range(rounds):
        for mode in (("off", "on") if r % 2 == 0 else ("on", "off")):
            os.environ["EHMPP_KERNELS"] = "1" if mode == "on" else "0"
            kernels.set_enabled(mode == "on")
            timing = one(log, end, workers, rrd)
            load = os.getloadavg()[0]
            show(f"{log.name} end={end} kernels {mode} (round {r + 1}, load average {load:.1f})", dict(timing))
            runs[mode].append(timing)
    os.environ.pop("EHMPP_KERNELS", None)
    kernels.set_enabled(True)
    keys = [k for k in runs["on"][0] if k.endswith("_plan_calls_s") or k in ("planners_s", "total_s")]
    print(f"== medians over {rounds} rounds (off = numpy references, on = compiled kernels)")
    for k in keys:
        off = float(np.median([t[k] for t in runs["off"]]))
        on = float(np.median([t[k] for t in runs["on"]]))
        print(f"   {k:28s} off {off:8.2f} s   on {on:8.2f} s   ratio {off / max(on, 1e-9):5.2f}")
    duration = end
    if duration is None:
        from replay.logs import read_drive

        t = read_drive(log).ego["t"].to_numpy()
        duration = float(t[-1] - t[0])
    for k in keys:
        if k.endswith("_plan_calls_s"):
            on = float(np.median([t[k] for t in runs["on"]]))
            off = float(np.median([t[k] for t in runs["off"]]))
            print(f"   {k[:-len('_plan_calls_s')]:10s} real time per planner (inside plan()): "
                  f"off {duration / off:6.1f}x  on {duration / on:6.1f}x")


def cli(log: Path, end: float | None, rrd: bool, rounds: int) -> None:
    """``ehmpp replay LOG`` as a user runs it (a subprocess: its own imports, the batch's pool,
    the outputs written), ``rounds`` times: each run's wall and load, the stages of its
    metrics.json (``health.wall_s``), then the median and spread of the walls."""
    import json
    import subprocess

    import shutil

    # The console script users run (its spawned workers behave differently from `-m`'s: see
    # ehmpp_cli.main._spawned_workers_skip_the_script), else the module.
    script = shutil.which("ehmpp", path=str(Path(sys.executable).parent))
    entry = [sys.executable, script] if script else [sys.executable, "-m", "ehmpp_cli"]
    print(f"== command: {' '.join(Path(e).name if i == 0 else e for i, e in enumerate(entry))} replay ...")
    walls = []
    for r in range(rounds):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [*entry, "replay", str(log), "--out", tmp]
            cmd += ["--end", f"{end:g}"] if end is not None else []
            cmd += [] if rrd else ["--no-rrd"]
            t0 = time.perf_counter()
            done = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if done.returncode != 0:
                raise SystemExit(f"ehmpp replay failed: {done.stderr.strip().splitlines()[-1:]}")
            stages = json.loads((Path(tmp) / log.stem / "metrics.json").read_text())["health"]["wall_s"]
        walls.append(wall)
        print(f"== ehmpp replay {log.name} end={end} (run {r + 1}, load average {os.getloadavg()[0]:.1f}): "
              f"{wall:.2f} s wall")
        for k, v in stages.items():
            print(f"   {k:28s} {v:8.2f} s")
    print(f"== ehmpp replay {log.name}: median {np.median(walls):.2f} s wall over {rounds} runs "
          f"(min {min(walls):.2f}, max {max(walls):.2f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", default=str(ROOT / "sample_logs" / "urban_udds.mcap"))
    ap.add_argument("--end", type=float, default=None)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--no-rrd", action="store_true")
    ap.add_argument("--compare-workers", action="store_true")
    ap.add_argument("--compare-kernels", action="store_true",
                    help="compiled kernels off / on, alternating (see --rounds)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of --compare-kernels or --cli (default 2)")
    ap.add_argument("--solver", default=None, help="QP backend of both planners (planner.pj_backends)")
    ap.add_argument("--compare-solvers", metavar="A,B",
                    help="the replay with QP backend A, then B (e.g. piqp,pj_ipm), one after the other")
    ap.add_argument("--cli", action="store_true",
                    help="time `ehmpp replay LOG` as a subprocess instead (see --rounds), as users run it")
    args = ap.parse_args()
    log = Path(args.log)
    if args.cli:
        cli(log, args.end, not args.no_rrd, args.rounds)
        return
    if args.compare_solvers:
        for solver in (x.strip() for x in args.compare_solvers.split(",")):
            timing = one(log, args.end, args.workers, not args.no_rrd, solver)
            show(f"{log.name} end={args.end} QP backend {solver} (load average {os.getloadavg()[0]:.1f})", timing)
        return
    if args.compare_kernels:
        compare_kernels(log, args.end, args.workers, not args.no_rrd, args.rounds)
        return
    if args.compare_workers:
        for w in (1, 2):
            show(f"{log.name} end={args.end} workers={w}", one(log, args.end, w, not args.no_rrd))
        return
    show(f"{log.name} end={args.end} workers={args.workers or 'auto'}" + (f" QP backend {args.solver}" if args.solver else ""),
         one(log, args.end, args.workers, not args.no_rrd, args.solver))


if __name__ == "__main__":
    main()
