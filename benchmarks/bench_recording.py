"""Benchmark of the Rerun recording write at the size of the default log's replay.

The default log (1369 s) replays at 10 Hz into ~13,700 ticks per driver, 3 drivers; the two
planners carry a full `Trajectory` with `Diagnostics` per tick (81-point plan, a 12 x 11 path DP
lattice, DP/QP paths and corridor, 3 ST regions, DP/QP speed profiles). Inputs are synthetic
(seeded) but of that shape, so the number measures the recorder alone.

    python benchmarks/bench_recording.py [--ticks 13700] [--stride 1] [--compact] [--repeat 1]
                                         [--replay-wall 60]

Measured 2026-12-12 on the shared 2-core machine (load ~2-4): full Trajectory plans 1.6-3.0 s
(43 MB), compact PlanSnapshot plans (the engine's default) 0.55-0.6 s (28 MB). The recording
budget is 15% of the replay's wall time; ``--replay-wall`` (default: bench_replay's 60 s target
for this log) prints the share.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import polars as pl

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.route import Route  # noqa: E402
from planner.types import Diagnostics, FallbackRung, Phase, Trajectory  # noqa: E402
from replay.logs.drive import OBSTACLE_SCHEMA, SIGNAL_SCHEMA, Drive  # noqa: E402
from replay.sim.recording import write_recording  # noqa: E402
from replay.sim.results import SCHEMA, snapshot  # noqa: E402

DT = 0.1
PHASES = ("accelerate", "cruise", "decelerate")


def make_drive(n_ticks: int, rng: np.random.Generator) -> Drive:
    """A curvy 2-lane route, 4 moving obstacles at 10 Hz, 3 signals cycling at 1 Hz."""
    duration = n_ticks * DT
    length = max(200.0, 12.0 * duration)
    u = np.linspace(0.0, length, max(50, int(length / 5)))
    center = np.column_stack([u, 30.0 * np.sin(u / 300.0)])
    route = Route(center, lanes_left=1, speed_limit_s=np.array([0.0]), speed_limit_mps=np.array([15.0]))
    obs_t = np.round(np.arange(0.0, duration, 0.1), 6)
    rows = []
    for k in range(4):
        s = 40.0 + 30.0 * k + 10.0 * obs_t
        rows.append(pl.DataFrame({
            "t": obs_t, "id": [f"car{k}"] * obs_t.size, "kind": ["vehicle"] * obs_t.size,
            "x": s, "y": 30.0 * np.sin(s / 300.0) + (k % 2) * 3.5, "yaw": np.cos(s / 300.0) * 0.1,
            "v": np.full(obs_t.size, 10.0), "length": np.full(obs_t.size, 4.6),
            "width": np.full(obs_t.size, 1.9)}, schema=OBSTACLE_SCHEMA))
    sig_t = np.arange(0.0, duration, 1.0)
    srows = [pl.DataFrame({"t": sig_t, "id": [f"sig{k}"] * sig_t.size,
                           "s_m": np.full(sig_t.size, 300.0 + 500.0 * k),
                           "state": [("red", "green", "yellow")[(int(x) // 20 + k) % 3] for x in sig_t]},
                          schema=SIGNAL_SCHEMA) for k in range(3)]
    ego_t = np.arange(n_ticks) * DT
    ego = pl.DataFrame({"t": ego_t, "x": 10.0 * ego_t, "y": 30.0 * np.sin(ego_t / 30.0),
                        "yaw": np.zeros(n_ticks), "v": np.full(n_ticks, 10.0), "a": np.zeros(n_ticks)})
    return Drive(path=Path("synthetic_bench.mcap"), route=route, ego=ego,
                 obstacles=pl.concat(rows).sort("t", maintain_order=True), obstacle_times=obs_t,
                 signals=pl.concat(srows).sort("t", maintain_order=True), signal_times=sig_t,
                 start_time_ns=1_700_000_000_000_000_000)


def make_table(n_ticks: int, drivers: tuple[str, ...], rng: np.random.Generator) -> pl.DataFrame:
    """A results table with the documented columns (random-walk motion)."""
    frames = []
    for d in drivers:
        t = np.arange(n_ticks) * DT
        a = np.clip(np.cumsum(rng.normal(0, 0.05, n_ticks)), -3, 2)
        v = np.clip(10.0 + np.cumsum(a) * DT * 0.1, 0, 30)
        s = np.cumsum(v) * DT
        planner = d != "logged"
        cols = {
            "driver": [d] * n_ticks, "tick": np.arange(n_ticks), "t": t, "s": s, "l": np.zeros(n_ticks),
            "x": s, "y": 30.0 * np.sin(s / 300.0), "yaw": np.zeros(n_ticks), "v": v, "a": a,
            "jerk": np.gradient(a, t), "grade": np.zeros(n_ticks),
            "phase": [PHASES[i] for i in rng.integers(0, 3, n_ticks) // 1],
            "traction_w": np.maximum(a, 0) * 2e4, "regen_w": np.maximum(-a, 0) * 1e4,
            "friction_w": np.zeros(n_ticks), "aux_w": np.full(n_ticks, 250.0),
            "battery_w": a * 2e4 + 250.0,
            "gap_m": np.where(rng.random(n_ticks) < 0.7, 30.0 + rng.normal(0, 5, n_ticks), np.nan),
            "ttc_s": np.full(n_ticks, np.nan), "collision": np.zeros(n_ticks, bool),
            "red_violation": np.zeros(n_ticks, bool),
            "fallback_rung": (rng.random(n_ticks) < 0.01).astype(np.int64) if planner else np.zeros(n_ticks, np.int64),
        }
        for c in ("cycle_ms", "path_dp_ms", "path_qp_ms", "speed_dp_ms", "speed_qp_ms"):
            cols[c] = rng.uniform(5, 40, n_ticks) if planner else np.full(n_ticks, np.nan)
        df = pl.DataFrame(cols)
        # columns the schema has gained since (e.g. collision_at_fault) as nulls of their type
        df = df.with_columns([pl.lit(None, dtype=dt).alias(c) for c, dt in SCHEMA.items()
                              if c not in df.columns]).select(list(SCHEMA)).cast(SCHEMA)
        frames.append(df.with_columns([pl.col(c).fill_nan(None) for c in
                                       ("gap_m", "ttc_s", "cycle_ms", "path_dp_ms", "path_qp_ms",
                                        "speed_dp_ms", "speed_qp_ms")]))
    return pl.concat(frames)


def make_plan(row: dict, rng: np.random.Generator, n: int = 81, k: int = 12, m: int = 11) -> Trajectory:
    """A full Trajectory + Diagnostics of the pipeline's shape around the row's pose."""
    tau = np.arange(n) * DT
    s = row["s"] + row["v"] * tau
    lat_s = row["s"] + np.linspace(0, 120, k)
    diag = Diagnostics(
        phase=Phase(row["phase"]), fallback_rung=FallbackRung(int(row["fallback_rung"])),
        fallback_reason="speed QP infeasible" if row["fallback_rung"] else None,
        stage_ms={"path_dp": 3.0, "total": 12.0},
        lattice_s=lat_s, lattice_l=np.broadcast_to(np.linspace(-3.5, 3.5, m), (k, m)).copy(),
        dp_path_s=lat_s, dp_path_l=rng.normal(0, 0.2, k),
        corridor_s=np.linspace(lat_s[0], lat_s[-1], 60), corridor_lo=np.full(60, -1.75),
        corridor_hi=np.full(60, 5.25), qp_path_s=np.linspace(lat_s[0], lat_s[-1], 60),
        qp_path_l=rng.normal(0, 0.05, 60),
        st_obstacles=[{"id": f"car{j}", "decision": ("follow", "yield", "ignore")[j], "t": tau,
                       "s_lo": 20.0 + 30 * j + 8 * tau, "s_hi": 25.0 + 30 * j + 8 * tau} for j in range(3)],
        speed_dp_t=np.arange(0, 8.01, 0.5), speed_dp_s=row["v"] * np.arange(0, 8.01, 0.5),
        speed_qp_t=tau, speed_qp_s=row["v"] * tau)
    return Trajectory(t=row["t"] + tau, s=s, l=np.zeros(n), x=s, y=30.0 * np.sin(s / 300.0),
                      yaw=np.zeros(n), kappa=np.zeros(n), v=np.full(n, row["v"]), a=np.zeros(n),
                      jerk=np.zeros(n), phase=Phase(row["phase"]), diagnostics=diag)


def make_inputs(n_ticks: int, *, compact: bool = False, seed: int = 0):
    """(drive, table, plans) of the benchmark size."""
    rng = np.random.default_rng(seed)
    drive = make_drive(n_ticks, rng)
    table = make_table(n_ticks, ("ehmpp", "baseline", "logged"), rng)
    plans = {}
    for d in ("ehmpp", "baseline"):
        rows = table.filter(pl.col("driver") == d).to_dicts()
        full = [make_plan(r, rng) for r in rows]
        plans[d] = [snapshot(p, r["t"], r["fallback_rung"]) for p, r in zip(full, rows)] if compact else full
    return drive, table, plans


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=13_700)
    ap.add_argument("--stride", type=int, default=1)
    ap.add_argument("--compact", action="store_true", help="PlanSnapshot plans (the engine's default)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--replay-wall", type=float, default=60.0,
                    help="replay wall time (s) to express the recording time against")
    args = ap.parse_args()
    t0 = time.perf_counter()
    drive, table, plans = make_inputs(args.ticks, compact=args.compact)
    print(f"inputs: {table.height} rows, {sum(len(p) for p in plans.values())} plans "
          f"({'compact' if args.compact else 'full'}) built in {time.perf_counter() - t0:.1f} s")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "replay.rrd"
        for _ in range(args.repeat):
            t1 = time.perf_counter()
            write_recording(out, drive, table, plans, None, plan_stride=args.stride)
            dt = time.perf_counter() - t1
            print(f"write_recording: {dt:.2f} s, {out.stat().st_size / 1e6:.1f} MB "
                  f"(stride {args.stride}); {100 * dt / args.replay_wall:.1f}% of a "
                  f"{args.replay_wall:g} s replay (budget 15%)")


if __name__ == "__main__":
    main()
