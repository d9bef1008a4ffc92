"""Replay many seeds of every stress scenario through both planners and check the safety bar.

    python scripts/stress_check.py --seeds 0-19 [--kinds hard-brake,cut-in] [--out DIR] [--jobs 2]
        [--param NAME=VALUE ...]   # e.g. --kinds hard-brake --param gap_m=30 --param decel_mps2=8

For each (kind, seed): `replay.logs.scenarios.make_scenario`, a closed-loop replay of EHMPP and
the baseline, and checks computed here, independently of the replay's own safety columns: from
the results table's poses (x, y, yaw, v) and the log's obstacle snapshots, the footprint
clearance of each tick by sampling both boxes' outlines every 2 cm (not the exact polygon
distance `replay.sim.results` uses), then

* collisions (the metrics' count, and the independent clearance reaching 0),
* clearance >= 0.4 m + 0.04 s * v on every tick with v > 5 m/s,
* ``min_gap_m`` never negative without a collision,

plus min clearance / gap / TTC, near misses and emergency brakes per driver.

Contacts and clearance shortfalls outside the planner's control are counted apart, not hidden:
`replay.sim.responsibility`'s rule (the obstacle entered the ego's strip, its width plus the
rule's clearance for a shortfall, closer than the ego could stop relative to it, beside it or
from behind; recorded traffic is not reactive), applied here to the log's obstacle states and the
results' poses. For each such event the check also asks whether the ego then did its best: when
the obstacle entered ahead and the ego was faster than 5 m/s, braking at >= 90 % of
``max_decel_mps2`` within 0.3 s ("late" otherwise, which fails). The bar fails on any contact
or shortfall tick that is not unavoidable. Prints one line per log and planner and a summary
table; exit 1 if any check fails.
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


def _events(bad: np.ndarray, ids: np.ndarray) -> list[tuple[int, str]]:
    """(first tick, object id) of each run of ticks with ``bad`` against the same object."""
    out, prev = [], None
    for k in range(len(bad)):
        cur = ids[k] if bad[k] else None
        if cur is not None and cur != prev:
            out.append((k, cur))
        prev = cur
    return out


def _classify(events, t, x, y, yaw, v, a, obs, otimes, veh, extra) -> tuple[int, int]:
    """(unavoidable events, late ones) of ``events`` (`_events`) under the responsibility rule."""
    from replay.sim.responsibility import entry_unavoidable

    n_un = n_late = 0
    for k0, oid in events:
        ks, rows = [], []
        for k in range(k0, -1, -1):
            j = np.searchsorted(otimes, t[k], side="right") - 1
            if j < 0:
                break
            r = obs.filter((obs["t"] == otimes[j]) & (obs["id"] == oid))
            if r.height == 0:
                if t[ks[-1]] - t[k] > 1.0:  # gone for longer than a perception dropout
                    break
                continue
            ks.append(k)
            rows.append(r.row(0, named=True))
        ks = np.array(ks[::-1])
        rows = rows[::-1]
        col = lambda c: np.array([r[c] for r in rows], float)  # noqa: E731
        un, ke = entry_unavoidable(x[ks], y[ks], yaw[ks], v[ks], col("x"), col("y"), col("yaw"), col("v"),
                                   col("length"), col("width"), veh.length_m, veh.width_m, veh.max_decel_mps2,
                                   extra_m=extra[ks], t=t[ks])
        if not un:
            continue
        n_un += 1
        k_e = int(ks[ke])
        ahead = (rows[ke]["x"] - x[k_e]) * np.cos(yaw[k_e]) + (rows[ke]["y"] - y[k_e]) * np.sin(yaw[k_e]) > 0
        soon = (t >= t[k_e]) & (t <= t[k_e] + 0.3 + 1e-6)
        if ahead and v[k_e] > MOVING and not np.any(a[soon] <= -0.9 * veh.max_decel_mps2):
            n_late += 1
    return n_un, n_late


def check_one(args: tuple) -> list[dict]:
    """Make, replay and check one (kind, seed[, overrides]); one dict per planner."""
    kind, seed, out = args[:3]
    overrides = args[3] if len(args) > 3 else None
    from jobs.replay_job import ReplayOptions, run_replay
    from planner.vehicle import load_vehicle
    from replay.logs.reader import read_drive
    from replay.logs.scenarios import make_scenario, scenario_path

    path = scenario_path(out, kind, seed)
    make_scenario(kind, path, seed, overrides)
    run = run_replay(path, ReplayOptions(workers=1, keep_plans="none"))
    drive = read_drive(path)
    veh = load_vehicle(None)
    obs = drive.obstacles.sort("t")
    otimes = np.asarray(drive.obstacle_times, float)
    rows = []
    df = run.result.table
    for d in ("ehmpp", "baseline"):
        part = df.filter(df["driver"] == d)
        t, x, y, yaw, v, a = (part[c].to_numpy() for c in ("t", "x", "y", "yaw", "v", "a"))
        worst, min_clear = np.inf, np.inf
        n = len(t)
        contact, short = np.zeros(n, bool), np.zeros(n, bool)
        contact_id, short_id = np.full(n, None, object), np.full(n, None, object)
        need = np.where(v > MOVING, C0 + C1 * v, -np.inf)
        for k in range(n):
            j = np.searchsorted(otimes, t[k], side="right") - 1
            if j < 0:
                continue
            snap = obs.filter(obs["t"] == otimes[j])
            best = np.inf
            for o in snap.iter_rows(named=True):
                if np.hypot(o["x"] - x[k], o["y"] - y[k]) > 30.0:
                    continue
                c = sampled_clearance((x[k], y[k], yaw[k], veh.length_m, veh.width_m),
                                      (o["x"], o["y"], o["yaw"], o["length"], o["width"]))
                min_clear = min(min_clear, c)
                if c <= 0.0:
                    contact[k], contact_id[k] = True, o["id"]
                if v[k] > MOVING:
                    worst = min(worst, c - need[k])
                    if c < need[k] and c - need[k] < best:
                        best, short[k], short_id[k] = c - need[k], True, o["id"]
        s = run.metrics["drivers"][d]["safety"]
        gap_bad = s["min_gap_m"] is not None and s["min_gap_m"] < 0 and s["collision_events"] == 0
        ev_c, ev_s = _events(contact, contact_id), _events(short, short_id)
        un_c, late_c = _classify(ev_c, t, x, y, yaw, v, a, obs, otimes, veh, np.zeros(n))
        un_s, late_s = _classify(ev_s, t, x, y, yaw, v, a, obs, otimes, veh, np.maximum(need, 0.0))
        # shortfall ticks of the unavoidable events (runs against the same object)
        un_ticks = 0
        for k0, oid in ev_s:
            if _classify([(k0, oid)], t, x, y, yaw, v, a, obs, otimes, veh, np.maximum(need, 0.0))[0]:
                k = k0
                while k < n and short[k] and short_id[k] == oid:
                    un_ticks, k = un_ticks + 1, k + 1
        viol = int(short.sum())
        rows.append({"kind": kind, "seed": seed, "driver": d, "collisions": s["collisions"],
                     "contacts": len(ev_c), "contacts_unavoidable": un_c, "clear_min": min_clear,
                     "clear_margin": worst, "violations": viol, "violations_unavoidable": un_ticks,
                     "late": late_c + late_s, "min_gap_m": s["min_gap_m"], "min_ttc_s": s["min_ttc_s"],
                     "near_misses": s.get("near_misses"), "emergency_brakes": s.get("emergency_brakes"),
                     "metric_clear": s.get("min_clearance_m"), "gap_bad": bool(gap_bad),
                     "metric_unavoidable": s.get("contacts_by_recorded_traffic"),
                     "params": overrides or None,
                     "ok": (len(ev_c) == un_c and s["collisions"] == 0 and viol == un_ticks
                            and late_c + late_s == 0 and not gap_bad)})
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
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="set a scenario parameter (any value, also outside the documented ranges)")
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="ehmpp_stress_")
    ov = {k: float(v) for k, _, v in (p.partition("=") for p in a.param)} or None
    tasks = [(k, s, out, ov) for k in a.kinds.split(",") for s in _seeds(a.seeds)]
    rows: list[dict] = []
    f = lambda r: "-" if r is None else f"{r:.2f}"  # noqa: E731
    with ProcessPoolExecutor(max_workers=a.jobs) if a.jobs > 1 else _Serial() as ex:
        for res in ex.map(check_one, tasks):
            for r in res:
                rows.append(r)
                print(f"{r['kind']:<17} s{r['seed']:03d} {r['driver']:<8} {'ok ' if r['ok'] else 'BAD'} "
                      f"contacts {r['contacts']} (unavoidable {r['contacts_unavoidable']}, at fault "
                      f"{r['collisions']}) clear_min {f(r['clear_min'])} margin {f(r['clear_margin'])} "
                      f"under {r['violations']} (unavoidable {r['violations_unavoidable']}) late {r['late']} "
                      f"gap {f(r['min_gap_m'])} ttc {f(r['min_ttc_s'])} near {r['near_misses']} "
                      f"emerg {r['emergency_brakes']}", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1, default=float))
    print("\n| kind | driver | logs | failing | contacts (unavoidable) | ticks under the rule (unavoidable) "
          "| least margin over the rule, m | min TTC, s | emergency brakes |")
    print("|---|---|---|---|---|---|---|---|---|")
    for k in a.kinds.split(","):
        for d in ("ehmpp", "baseline"):
            rs = [r for r in rows if r["kind"] == k and r["driver"] == d]
            if not rs:
                continue
            ttc = [r["min_ttc_s"] for r in rs if r["min_ttc_s"] is not None]
            margins = [r["clear_margin"] for r in rs if np.isfinite(r["clear_margin"])]
            print(f"| {k} | {d} | {len(rs)} | {sum(not r['ok'] for r in rs)} | "
                  f"{sum(r['contacts'] for r in rs)} ({sum(r['contacts_unavoidable'] for r in rs)}) | "
                  f"{sum(r['violations'] for r in rs)} ({sum(r['violations_unavoidable'] for r in rs)}) | "
                  f"{f(min(margins) if margins else None)} | {f(min(ttc) if ttc else None)} | "
                  f"{sum(r['emergency_brakes'] or 0 for r in rs)} |")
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
