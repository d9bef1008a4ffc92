"""Planner benchmark: per planner, median and p99 of each stage and of the whole cycle.

Frames come from the sample logs (sample_logs/*.mcap via replay.logs.reader.read_drive): the logged
ego state, obstacles and signals at evenly spaced times (open loop: each planner is run as a
stateful planner over the frames of one log in time order). Without logs, frames are synthesised
(straight road, random lead / parked car / red light).

    python benchmarks/bench_planner.py [--frames N] [--logs DIR] [--synthetic] [--repeat N] [--cpu] [--compare]
                                       [--solver NAME] [--compare-solvers A,B]

``--compare`` times the numpy references of the compiled kernels (planner/kernels/, "ref") and the
kernels ("jit") back to back in one run: two planners of each kind over the same frames, the
two modes alternating frame by frame, so both see the same machine load. It prints both
profiles, the ratios ref / jit (of the medians, of the p99s, and the median over frames of the
per-frame ratio, "paired"), and the largest trajectory difference between the modes.
``--compare-solvers piqp,pj_ipm`` does the same for two QP backends (`planner.pj_backends`),
kernels on; ``--solver`` picks the backend of the other modes (default: the planners' default,
`planner.pj_backends.DEFAULT`).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import glob
import os
import time
from pathlib import Path

import numpy as np

from planner import kernels, pj_backends
from planner.config import default_config
from planner.pipeline import make_planner
from planner.route import Route
from planner.types import EgoState, Obstacle, PlanningRequest, Signal
from planner.vehicle import load_vehicle

STAGES = ("reference_line", "obstacles", "path_dp", "path_qp", "st_graph", "speed_dp", "speed_qp", "qp_solver",
          "total")
# "qp_solver": of the path_qp and speed_qp stages, the time inside the QP solver calls (PIQP's
# update + solve, every call of the cycle: retries and the terminal re-solve included), from
# `Diagnostics.solver[...]["solve_ms"]`; the rest of those stages is Python around the solver.


def solver_ms(diag) -> float:
    """Time (ms) a cycle spent inside QP solver calls (path and speed QPs)."""
    return float(sum(v.get("solve_ms", 0.0) for k, v in diag.solver.items()
                     if isinstance(v, dict) and (k.startswith("speed_qp") or k == "path_qp")))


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


_clock = time.perf_counter  # --cpu: time.thread_time (this thread's CPU time, blind to preemption)


def timed_plan(planner, req: PlanningRequest, repeat: int):
    """Plan one frame; with ``repeat`` > 1 the frame is also planned on repeat - 1 copies of the
    planner's state and each stage's minimum is kept (robust to a loaded machine). Returns the
    trajectory of the real planner and {stage: ms} ("total" is the wall time of plan(), or its CPU
    time with --cpu)."""
    best: dict[str, float] = {}
    tr = None
    for r in range(max(repeat, 1)):
        p = planner if r == 0 else copy.deepcopy(planner)
        c0 = _clock()
        out = p.plan(req)
        wall = (_clock() - c0) * 1e3
        ms = {k: float(out.diagnostics.stage_ms.get(k, 0.0)) for k in STAGES[:-2]}
        ms["qp_solver"] = solver_ms(out.diagnostics)
        ms["total"] = wall
        best = ms if not best else {k: min(best[k], ms[k]) for k in STAGES}
        if r == 0:
            tr = out
    return tr, best


def run(groups: list[list[PlanningRequest]], name: str, repeat: int = 1, solver: str = pj_backends.DEFAULT) -> dict[str, np.ndarray]:
    veh = load_vehicle()
    cfg = dataclasses.replace(default_config(name), qp_solver=solver)
    times: dict[str, list[float]] = {k: [] for k in STAGES}
    rungs = np.zeros(3, int)
    cold: list[float] = []
    for reqs in groups:
        planner = make_planner(name, veh, cfg)
        # The first cycle on a route smooths its whole reference line once (cached per route):
        # timed separately as "cold" and not mixed into the per-cycle statistics.
        c0 = time.perf_counter()
        make_planner(name, veh, cfg).plan(reqs[0])
        cold.append((time.perf_counter() - c0) * 1e3)
        for req in reqs:
            tr, ms = timed_plan(planner, req, repeat)
            for k in STAGES:
                times[k].append(ms[k])
            rungs[int(tr.diagnostics.fallback_rung)] += 1
    out = {k: np.asarray(v) for k, v in times.items()}
    out["rungs"] = rungs
    out["cold"] = np.asarray(cold)
    return out


def compare(groups: list[list[PlanningRequest]], name: str, repeat: int = 1,
            modes: dict[str, tuple[bool, str]] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Two modes alternating frame by frame; per-stage times per mode, plus the largest
    |difference| of the trajectories (x, y, s in m; v in m/s) between them. ``modes``: label ->
    (compiled kernels on, QP solver); default kernels off ("ref") vs on ("jit"), default solver."""
    veh = load_vehicle()
    modes = modes or {"ref": (False, pj_backends.DEFAULT), "jit": (True, pj_backends.DEFAULT)}
    labels = list(modes)
    times = {m: {k: [] for k in STAGES} for m in modes}
    diff = {"pos_m": 0.0, "v_mps": 0.0, "decisions": 0}
    for reqs in groups:
        planners = {}
        for m, (on, solver) in modes.items():
            kernels.set_enabled(on)
            cfg = dataclasses.replace(default_config(name), qp_solver=solver)
            make_planner(name, veh, cfg).plan(reqs[0])  # cold cycle (route smoothing, kernel load)
            planners[m] = make_planner(name, veh, cfg)
        for i, req in enumerate(reqs):
            out = {}
            order = labels if i % 2 == 0 else labels[::-1]
            for m in order:
                kernels.set_enabled(modes[m][0])
                tr, ms = timed_plan(planners[m], req, repeat)
                for k in STAGES:
                    times[m][k].append(ms[k])
                out[m] = tr
            a, b = out[labels[0]], out[labels[1]]
            diff["pos_m"] = max(diff["pos_m"], *(float(np.max(np.abs(getattr(a, k) - getattr(b, k))))
                                                 for k in ("x", "y", "s")))
            diff["v_mps"] = max(diff["v_mps"], float(np.max(np.abs(a.v - b.v))))
            diff["decisions"] += int(a.diagnostics.st_decisions != b.diagnostics.st_decisions
                                     or a.diagnostics.fallback_rung != b.diagnostics.fallback_rung)
    kernels.set_enabled(True)
    res = {m: {k: np.asarray(v) for k, v in t.items()} for m, t in times.items()}
    res["diff"] = diff  # type: ignore[assignment]
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150, help="frames per log (default 150)")
    ap.add_argument("--logs", type=Path, default=Path(__file__).resolve().parent.parent / "sample_logs")
    ap.add_argument("--synthetic", action="store_true", help="synthesise frames instead of reading logs")
    ap.add_argument("--repeat", type=int, default=1,
                    help="plan each frame N times (on copies of the planner state) and keep each stage's "
                         "minimum: robust timings on a loaded machine (default 1)")
    ap.add_argument("--cpu", action="store_true",
                    help="time the whole cycle ('total') as this thread's CPU time instead of wall time "
                         "(a loaded machine preempts a cycle often; its CPU time stays honest)")
    ap.add_argument("--compare", action="store_true",
                    help="numpy references vs compiled kernels, alternating frame by frame")
    ap.add_argument("--solver", default=pj_backends.DEFAULT,
                    help=f"QP backend of the planners (planner.pj_backends; default {pj_backends.DEFAULT})")
    ap.add_argument("--compare-solvers", metavar="A,B",
                    help="two QP backends (e.g. piqp,pj_ipm), alternating frame by frame, kernels on")
    args = ap.parse_args()
    global _clock
    if args.cpu:
        _clock = time.thread_time
    groups = [] if args.synthetic else frames_from_logs(args.logs, args.frames)
    source = f"{sum(map(len, groups))} frames from {len(groups)} logs in {args.logs}"
    if not groups:
        groups = synthetic_frames(args.frames * 4)
        source = f"{len(groups[0])} synthetic frames"
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    rep = f"; each stage the minimum of {args.repeat} runs per frame" if args.repeat > 1 else ""
    rep += "; total = CPU time of plan()" if args.cpu else ""
    rep += f"; QP backend {args.solver}" if not args.compare_solvers else ""
    print(f"ehmpp planner benchmark: {source}; {os.cpu_count()} CPUs, load average {load:.1f}{rep}")
    if args.compare or args.compare_solvers:
        if args.compare_solvers:
            sa, sb = (x.strip() for x in args.compare_solvers.split(","))
            modes = {sa: (True, sa), sb: (True, sb)}
            what = f"{sa} vs {sb} (QP backends, kernels on)"
        else:
            modes = {"ref": (False, args.solver), "jit": (True, args.solver)}
            what = f"ref = numpy references, jit = compiled kernels ({args.solver})"
        la, lb = list(modes)
        for name in ("ehmpp", "baseline"):
            res = compare(groups, name, args.repeat, modes)
            d = res.pop("diff")
            print(f"\n{name}: {what}, alternating; max |diff| "
                  f"{d['pos_m']:.2e} m, {d['v_mps']:.2e} m/s; frames with other decisions/rung: {d['decisions']}")
            print(f"  {'stage':<15}{la[:7] + ' med':>12}{lb[:7] + ' med':>12}{'ratio':>7}{la[:7] + ' p99':>12}"
                  f"{lb[:7] + ' p99':>12}{'ratio':>7}{'paired':>8}")
            for k in STAGES:
                r, j = res[la][k], res[lb][k]
                mr, mj, pr, pj = np.median(r), np.median(j), np.percentile(r, 99), np.percentile(j, 99)
                # Median over frames of ref / jit on the same frame (frames where the stage ran).
                ran = (r > 0) & (j > 0)
                paired = f"{np.median(r[ran] / j[ran]):>8.2f}" if ran.any() else f"{'-':>8}"
                print(f"  {k:<15}{mr:>12.3f}{mj:>12.3f}{mr / max(mj, 1e-9):>7.2f}{pr:>12.3f}{pj:>12.3f}{pr / max(pj, 1e-9):>7.2f}"
                      f"{paired}")
        print(f"\nload average after: {os.getloadavg()[0]:.1f}")
        return
    for name in ("ehmpp", "baseline"):
        res = run(groups, name, args.repeat, args.solver)
        print(f"\n{name}  (fallback rungs nominal/relaxed/stop: {res['rungs'].tolist()}; "
              f"cold first cycle per route: {', '.join(f'{c:.0f}' for c in res['cold'])} ms)")
        print(f"  {'stage':<15}{'median ms':>11}{'p99 ms':>10}{'max ms':>10}")
        for k in STAGES:
            arr = res[k]
            print(f"  {k:<15}{np.median(arr):>11.3f}{np.percentile(arr, 99):>10.3f}{arr.max():>10.3f}")


if __name__ == "__main__":
    main()
