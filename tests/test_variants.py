"""Scenario variants (`ehmpp make-logs --from LOG --variants N --seed S`): deterministic, the
logged drive unchanged and still legal (green at every line it crosses, no contact with the
cars a variant adds), the world varied as the metadata says, and the bad inputs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planner.vehicle import load_vehicle
from replay.logs.reader import read_drive
from replay.logs.writer import DriveLogWriter
from replay.sim.results import build_table, logged_trace

DT = 0.1
V = 12.0
LINE_A, LINE_B = 400.0, 900.0  # the ego waits at A (red), passes B on green
HALF_L = load_vehicle("bolt_2020").length_m / 2


def ehmpp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True,
                          timeout=300, env=dict(os.environ, PYTHONHASHSEED="0"))


def ego_profile() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float]:
    """t, s, v, a of: accelerate to V, cruise, stop 3 m before line A, wait 20 s, go on to 1500 m."""
    stop_at = LINE_A - 3.0 - HALF_L
    t, s, v, a = [0.0], [0.0], [0.0], [0.0]
    t_stop = t_dep = None
    while s[-1] < 1500.0:
        vi, si = v[-1], s[-1]
        if t_stop is None and si < stop_at:
            brake = vi * vi / (2 * 1.5) >= stop_at - si - 1e-9 and vi > 0
            ai = -1.5 if brake else min(1.2, (V - vi) / DT)
        elif t_stop is not None and t[-1] < t_dep:
            ai = 0.0
        else:
            ai = min(1.2, (V - vi) / DT)
        vn = max(vi + ai * DT, 0.0)
        sn = si + 0.5 * (vi + vn) * DT
        if t_stop is None and si < stop_at and (vn == 0.0 or sn >= stop_at):
            vn, sn, ai = 0.0, stop_at, -vi / DT
            t_stop, t_dep = t[-1] + DT, t[-1] + DT + 20.0
        t.append(round(t[-1] + DT, 1))
        s.append(sn)
        v.append(vn)
        a[-1] = ai
        a.append(0.0)
    return np.array(t), np.array(s), np.array(v), np.array(a), t_stop, t_dep


def write_source(path: Path) -> Path:
    t, s, v, a, t_stop, t_dep = ego_profile()
    t_cross_b = float(t[np.nonzero(s + HALF_L > LINE_B)[0][0]])
    # A: green onset 1 s before the departure, 30 s red before it, cycle 60 s
    # B: cycle 50 s (green 25, yellow 3, red 22), the ego crosses 12 s into a green
    plans = {"sig-A": (LINE_A, 60.0, 27.0, 3.0, t_dep - 1.0), "sig-B": (LINE_B, 50.0, 25.0, 3.0, t_cross_b - 12.0)}

    def state(sid: str, tt: float) -> str:
        _, cyc, g, y, onset = plans[sid]
        ph = (tt - onset) % cyc
        return "green" if ph < g else ("yellow" if ph < g + y else "red")

    lead_s = np.interp(t + 3.0, t, s) + 20.0
    lead_v = np.interp(t + 3.0, t, v)
    with DriveLogWriter(path, description="variant test drive", vehicle="bolt_2020", start_ns=10**18) as w:
        w.write_route([[0.0, 0.0], [2000.0, 0.0]], speed_limits=[{"s_m": 0.0, "limit_mps": 13.9}])
        last = None
        for k, tt in enumerate(t):
            w.write_ego(float(tt), float(s[k]), 0.0, 0.0, float(v[k]), float(a[k]))
            w.write_obstacles(float(tt), [
                {"id": "lead-1", "kind": "vehicle", "x": float(lead_s[k]), "y": 0.0, "yaw": 0.0,
                 "v": float(lead_v[k]), "length": 4.6, "width": 1.85},
                {"id": "parked-1", "kind": "vehicle", "x": 1200.0, "y": -2.6, "yaw": 0.0, "v": 0.0,
                 "length": 4.5, "width": 1.8}])
            now = tuple(state(sid, float(tt)) for sid in plans)
            if now != last:
                w.write_signals(float(tt), [{"id": sid, "s_m": plans[sid][0], "state": st}
                                            for sid, st in zip(plans, now)])
                last = now
    return path


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("variants")
    src = write_source(tmp / "drive.mcap")
    r = ehmpp("make-logs", str(tmp / "a"), "--from", str(src), "--variants", "3", "--seed", "5")
    assert r.returncode == 0, r.stderr
    return tmp, src, r


def test_deterministic_per_seed_and_index(made):
    tmp, src, r = made
    files = sorted((tmp / "a").glob("*.mcap"))
    assert [f.name for f in files] == ["drive_v000.mcap", "drive_v001.mcap", "drive_v002.mcap"]
    assert r.stdout.count("wrote ") == 3
    r2 = ehmpp("make-logs", str(tmp / "b"), "--from", str(src), "--variants", "2", "--seed", "5")
    assert r2.returncode == 0, r2.stderr
    for name in ("drive_v000.mcap", "drive_v001.mcap"):  # the same seed and index: the same bytes
        assert (tmp / "b" / name).read_bytes() == (tmp / "a" / name).read_bytes()
    r3 = ehmpp("make-logs", str(tmp / "c"), "--from", str(src), "--variants", "1", "--seed", "6")
    assert r3.returncode == 0, r3.stderr
    assert (tmp / "c" / "drive_v000.mcap").read_bytes() != (tmp / "a" / "drive_v000.mcap").read_bytes()


def test_logged_drive_unchanged_and_still_legal(made):
    tmp, src, _ = made
    source = read_drive(src)
    veh = load_vehicle("bolt_2020")
    for f in sorted((tmp / "a").glob("*.mcap")):
        d = read_drive(f)
        assert d.ego.equals(source.ego)
        assert np.allclose(d.route.centerline, source.route.centerline)
        # green at every line the logged front crosses, a little before and after
        lg = logged_trace(d)
        front = lg.s + veh.length_m / 2
        for line in (LINE_A, LINE_B):
            k = int(np.nonzero(front > line)[0][0])
            for tt in (lg.t[k] - 1.0, lg.t[k], lg.t[k] + 0.4):
                states = {sg.id: sg.state for sg in d.signals_at(float(tt)) if sg.s_m == line}
                assert set(states.values()) == {"green"}, (f.name, line, tt, states)
        table = build_table([lg], d, veh)
        assert not table["collision"].any() and not table["red_violation"].any()


def test_what_was_varied_is_in_the_log_and_info_says_it(made):
    tmp, src, _ = made
    source = read_drive(src)
    seen_lead = set()
    for f in sorted((tmp / "a").glob("*.mcap")):
        d = read_drive(f)
        details = json.loads(d.metadata["variant_details"])
        assert d.metadata["variant_of"] == "drive.mcap" and d.metadata["variant_seed"] == "5"
        sig = {x["id"]: x for x in details["signals"]}
        assert set(sig) == {"sig-A", "sig-B"}
        for sid, rec_cycle in (("sig-A", 60.0), ("sig-B", 50.0)):
            x = sig[sid]
            assert x["recorded_cycle_s"] == pytest.approx(rec_cycle, abs=0.15)
            assert 0.8 <= x["scale"] <= 1.25
            # measured in the written log: green onsets now come every scale x cycle
            sp = d.signals.filter(d.signals["id"] == sid).sort("t")
            st, tt = sp["state"].to_numpy(), sp["t"].to_numpy()
            on = tt[1:][(st[1:] == "green") & (st[:-1] != "green")]
            assert np.median(np.diff(on)) == pytest.approx(rec_cycle * x["scale"], abs=0.25)
        assert sig["sig-A"]["logged_ego"] == "waits" and sig["sig-B"]["logged_ego"] == "passes"
        ids = set(d.obstacles["id"].unique().to_list())
        lead = details["lead_vehicle"]
        seen_lead.add(lead["action"])
        assert ("lead-1" in ids) == (lead["action"] == "kept")
        parked = details["parked_cars"]
        assert ("parked-1" in ids) == ("parked-1" not in parked["removed"])
        assert sum(i.startswith("variant-parked-") for i in ids) == len(parked["added"])
        assert d.signals.height != source.signals.height or not d.signals.equals(source.signals)
    assert seen_lead <= {"kept", "removed"}
    r = ehmpp("info", str(tmp / "a" / "drive_v001.mcap"))
    assert r.returncode == 0, r.stderr
    line = [ln for ln in r.stdout.splitlines() if ln.strip().startswith("variant")]
    assert len(line) == 1 and "#1 of drive.mcap (seed 5)" in line[0] and "signals: 2 of 2 re-timed" in line[0]
    r = ehmpp("info", str(tmp / "a" / "drive_v001.mcap"), "--json")
    v = json.loads(r.stdout)["variant"]
    assert v["of"] == "drive.mcap" and v["index"] == "1" and v["details"]["signals"]


@pytest.mark.parametrize("args, words", [
    (["--variants", "2"], "--from"),
    (["--from", "nope.mcap", "--variants", "2"], "log not found"),
    (["--from", "{src}"], "--variants"),
    (["--from", "{src}", "--variants", "0"], "must be >= 1"),
    (["--from", "{bad}", "--variants", "1"], "bad.mcap"),
])
def test_bad_input_one_line(made, tmp_path, args, words):
    _, src, _ = made
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not mcap" * 20)
    args = [a.format(src=src, bad=bad) for a in args]
    r = ehmpp("make-logs", str(tmp_path / "out"), *args)
    assert r.returncode == 2 and words in r.stderr and r.stderr.count("\n") == 1, r.stderr


def test_existing_variants_need_force(made):
    tmp, src, _ = made
    before = (tmp / "a" / "drive_v000.mcap").stat().st_mtime_ns
    r = ehmpp("make-logs", str(tmp / "a"), "--from", str(src), "--variants", "1", "--seed", "5")
    assert r.returncode == 2 and "--force" in r.stderr and r.stderr.count("\n") == 1
    assert (tmp / "a" / "drive_v000.mcap").stat().st_mtime_ns == before
    r = ehmpp("make-logs", str(tmp / "a"), "--from", str(src), "--variants", "1", "--seed", "5", "--force")
    assert r.returncode == 0, r.stderr
