"""Replay many seeds of every stress scenario through both planners and check the safety bar.

    python scripts/stress_check.py --seeds 0-19 [--kinds hard-brake,cut-in] [--out DIR] [--jobs 2]

For each (kind, seed): `replay.logs.scenarios.make_scenario`, a closed-loop replay of EHMPP and
the baseline, and checks computed here, independently of the replay's own safety columns: from
the results table's poses (x, y, yaw, v) and the log's obstacle snapshots, the footprint
clearance of each tick by sampling both boxes' outlines every 2 cm (not the exact polygon
distance `replay.sim.results` uses), then

* collisions (the metrics' count, and the independent clearance reaching 0),
* clearance >= 0.4 m + 0.04 s * v on every tick with v > 5 m/s,
* ``min_gap_m`` never negative without a collision,

plus min clearance / gap / TTC, near misses and emergency brakes per driver. Prints one line per
log and planner and a summary table; exit 1 if any check fails.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

C0, C1, MOVING = 0.4, 0.04, 5.0


def _outline(x, y, yaw, length, width, step=0.02):
    """Points along a box's outline every ``step`` m (world frame), shape (n, 2)."""
    hl, hw = length / 2, width / 2
    nl, nw = max(int(length / step), 2), max(int(width / step), 2)
    u = np.concatenate([np.linspace(-hl, hl, nl), np.full(nw, hl), np.linspace(hl, -hl, nl), np.full(nw, -hl)])
    w = np.concatenate([np.full(nl, hw), np.linspace(hw, -hw, nw), np.full(nl, -hw), np.linspace(-hw, hw, nw)])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([x + u * c - w * s, y + u * s + w * c], axis=1)


def _inside(pts, x, y, yaw, length, width):
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = pts[:, 0] - x, pts[:, 1] - y
    return np.any((np.abs(dx * c + dy * s) <= length / 2) & (np.abs(-dx * s + dy * c) <= width / 2))


def sampled_clearance(ego, obs) -> float:
    """Footprint distance of two boxes (x, y, yaw, length, width) from sampled outlines; 0 if
    either contains a point of the other's outline."""
    pa, pb = _outline(*ego), _outline(*obs)
    if _inside(pa, *obs) or _inside(pb, *ego):
        return 0.0
    d = np.hypot(pa[:, None, 0] - pb[None, :, 0], pa[:, None, 1] - pb[None, :, 1])
    return float(d.min())


def check_one(args: tuple[str, int, str]) -> list[dict]:
    """Make, replay and check one (kind, seed); one dict per planner."""
    kind, seed, out = args
    from jobs.replay_job import ReplayOptions, run_replay
    from planner.vehicle import load_vehicle
    from replay.logs.reader import read_drive
    from replay.logs.scenarios import make_scenario, scenario_path

    path = scenario_path(out, kind, seed)
    make_scenario(kind, path, seed)
    run = run_replay(path, ReplayOptions(workers=1, keep_plans="none"))
    drive = read_drive(path)
    veh = load_vehicle(None)
    obs = drive.obstacles.sort("t")
    otimes = np.asarray(drive.obstacle_times, float)
    rows = []
    df = run.result.table
    for d in ("ehmpp", "baseline"):
        part = df.filter(df["driver"] == d)
        t, x, y, yaw, v = (part[c].to_numpy() for c in ("t", "x", "y", "yaw", "v"))
        worst, viol, min_clear = np.inf, 0, np.inf
        for k in range(len(t)):
            j = np.searchsorted(otimes, t[k], side="right") - 1
            if j < 0:
                continue
            snap = obs.filter(obs["t"] == otimes[j])
            for o in snap.iter_rows(named=True):
                if np.hypot(o["x"] - x[k], o["y"] - y[k]) > 30.0:
                    continue
                c = sampled_clearance((x[k], y[k], yaw[k], veh.length_m, veh.width_m),
                                      (o["x"], o["y"], o["yaw"], o["length"], o["width"]))
                min_clear = min(min_clear, c)
                if v[k] > MOVING:
                    need = C0 + C1 * v[k]
                    worst = min(worst, c - need)
                    viol += c < need
        s = run.metrics["drivers"][d]["safety"]
        gap_bad = s["min_gap_m"] is not None and s["min_gap_m"] < 0 and s["collision_events"] == 0
        rows.append({"kind": kind, "seed": seed, "driver": d, "collisions": s["collisions"],
                     "contacts": s["collision_events"], "clear_min": min_clear, "clear_margin": worst,
                     "violations": int(viol), "min_gap_m": s["min_gap_m"], "min_ttc_s": s["min_ttc_s"],
                     "near_misses": s.get("near_misses"), "emergency_brakes": s.get("emergency_brakes"),
                     "metric_clear": s.get("min_clearance_m"), "gap_bad": bool(gap_bad),
                     "ok": s["collision_events"] == 0 and min_clear > 0 and viol == 0 and not gap_bad})
    return rows


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def main() -> int:
    from replay.logs.scenarios import KINDS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--out", default=None, help="folder for the logs (default: a temporary one)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", default=None, help="write all rows to this JSON file")
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="ehmpp_stress_")
    tasks = [(k, s, out) for k in a.kinds.split(",") for s in _seeds(a.seeds)]
    rows: list[dict] = []
    f = lambda r: "-" if r is None else f"{r:.2f}"  # noqa: E731
    with ProcessPoolExecutor(max_workers=a.jobs) if a.jobs > 1 else _Serial() as ex:
        for res in ex.map(check_one, tasks):
            for r in res:
                rows.append(r)
                print(f"{r['kind']:<11} s{r['seed']:03d} {r['driver']:<8} {'ok ' if r['ok'] else 'BAD'} "
                      f"coll {r['collisions']}/{r['contacts']} clear_min {f(r['clear_min'])} "
                      f"margin {f(r['clear_margin'])} viol {r['violations']} gap {f(r['min_gap_m'])} "
                      f"ttc {f(r['min_ttc_s'])} near {r['near_misses']} emerg {r['emergency_brakes']}",
                      flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1, default=float))
    print("\nkind        driver   logs  bad  collisions  min clearance  worst margin  min TTC  near misses  emergency")
    for k in a.kinds.split(","):
        for d in ("ehmpp", "baseline"):
            rs = [r for r in rows if r["kind"] == k and r["driver"] == d]
            if not rs:
                continue
            ttc = [r["min_ttc_s"] for r in rs if r["min_ttc_s"] is not None]
            print(f"{k:<11} {d:<8} {len(rs):>4} {sum(not r['ok'] for r in rs):>4} "
                  f"{sum(r['contacts'] for r in rs):>11} {min(r['clear_min'] for r in rs):>14.2f} "
                  f"{min(r['clear_margin'] for r in rs):>13.2f} {f(min(ttc) if ttc else None):>8} "
                  f"{sum(r['near_misses'] or 0 for r in rs):>12} {sum(r['emergency_brakes'] or 0 for r in rs):>10}")
    return 0 if all(r["ok"] for r in rows) else 1


class _Serial:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def map(self, fn, items):
        return map(fn, items)


if __name__ == "__main__":
    sys.exit(main())
