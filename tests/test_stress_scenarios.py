"""The stress-scenario suite: `ehmpp make-logs --scenario` (replay.logs.scenarios) and every
kind replayed closed loop through both planners, with the safety bar checked from the results
table's poses and the log's obstacles (independently of the replay's own safety columns)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from jobs.replay_job import ReplayOptions, run_replay
from planner.footprint import box_corners
from planner.vehicle import load_vehicle
from replay.logs import read_drive, validate_log
from replay.logs.scenarios import BASE_KINDS, KINDS, RANGES, draw, make_scenario, scenario_path

VEH = load_vehicle()
SEED = 7


def _cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True, cwd=cwd)


def test_make_logs_scenario_cli_writes_valid_reproducible_logs(tmp_path) -> None:
    r = _cli("make-logs", str(tmp_path / "a"), "--scenario", "cut-in,pedestrian", "--seed", "3")
    assert r.returncode == 0, r.stderr
    for kind in ("cut-in", "pedestrian"):
        p = scenario_path(tmp_path / "a", kind, 3)
        assert p.is_file() and validate_log(p) == []
        assert kind in r.stdout
        d = read_drive(p)
        assert d.metadata["scenario"] == kind and d.metadata["scenario_seed"] == "3"
    r2 = _cli("make-logs", str(tmp_path / "b"), "--scenario", "cut-in", "--seed", "3")
    assert r2.returncode == 0
    assert scenario_path(tmp_path / "a", "cut-in", 3).read_bytes() == scenario_path(tmp_path / "b", "cut-in", 3).read_bytes()
    r3 = _cli("make-logs", str(tmp_path / "c"), "--scenario", "all", "--seed", "0", "--count", "2")
    assert r3.returncode == 0 and len(list((tmp_path / "c").glob("*.mcap"))) == 2 * len(KINDS)


@pytest.mark.parametrize("args, words", [
    (["--scenario", "meteor"], ["--scenario", "meteor"]),
    (["--scenario", "cut-in", "--from", "x.mcap"], ["--scenario", "not both"]),
    (["--scenario", "cut-in", "--count", "0"], ["--count"]),
])
def test_make_logs_scenario_bad_input_is_one_line(tmp_path, args, words) -> None:
    r = _cli("make-logs", str(tmp_path / "o"), *args)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert all(w in lines[0] for w in words)


def test_existing_log_needs_force(tmp_path) -> None:
    assert _cli("make-logs", str(tmp_path), "--scenario", "stalled").returncode == 0
    r = _cli("make-logs", str(tmp_path), "--scenario", "stalled")
    assert r.returncode == 2 and "--force" in r.stderr
    assert _cli("make-logs", str(tmp_path), "--scenario", "stalled", "--force").returncode == 0


def test_parameters_drawn_within_documented_ranges() -> None:
    for kind in KINDS:
        seen = [draw(kind, s) for s in range(40)]
        for name, (lo, hi) in RANGES[kind].items():
            vals = np.array([p[name] for p in seen])
            assert vals.min() >= lo - 1e-9 and vals.max() <= hi + 1e-9, (kind, name)
            if hi > lo and name != "count":
                assert np.unique(vals).size > 25  # actually randomised per seed (3 decimals)
        assert draw(kind, 5) == draw(kind, 5)


def _sampled_clearance(ego: tuple, obs: tuple) -> float:
    """Footprint distance from densely sampled outlines (not planner.footprint.box_distance)."""
    def outline(b):
        c = box_corners(*b)
        return np.concatenate([np.linspace(c[k], c[(k + 1) % 4], 120) for k in range(4)])
    pa, pb = outline(ego), outline(obs)
    return float(np.hypot(pa[:, None, 0] - pb[None, :, 0], pa[:, None, 1] - pb[None, :, 1]).min())


@pytest.fixture(scope="module")
def replays(tmp_path_factory):
    out = tmp_path_factory.mktemp("stress")
    runs = {}
    for kind in BASE_KINDS:  # the wider kinds: tests/test_stress_wide.py
        path = make_scenario(kind, scenario_path(out, kind, SEED), SEED).path
        runs[kind] = (read_drive(path), run_replay(path, ReplayOptions(workers=1, keep_plans="none")))
    return runs


@pytest.mark.parametrize("kind", BASE_KINDS)
def test_scenario_replay_meets_the_safety_bar(replays, kind) -> None:
    drive, run = replays[kind]
    obs = drive.obstacles.sort("t")
    times = np.asarray(drive.obstacle_times, float)
    df = run.result.table
    for d in ("ehmpp", "baseline"):
        s = run.metrics["drivers"][d]["safety"]
        assert s["collision_events"] == 0, (kind, d)
        assert s["min_gap_m"] is None or s["min_gap_m"] >= 0.0
        assert s["min_clearance_m"] is not None and s["min_clearance_m"] > 0.0
        part = df.filter(df["driver"] == d)
        worst = np.inf
        for row in part.filter(part["v"] > 5.0).iter_rows(named=True):
            j = np.searchsorted(times, row["t"], side="right") - 1
            if j < 0:
                continue
            for o in obs.filter(obs["t"] == times[j]).iter_rows(named=True):
                if np.hypot(o["x"] - row["x"], o["y"] - row["y"]) > 25.0:
                    continue
                c = _sampled_clearance((row["x"], row["y"], row["yaw"], VEH.length_m, VEH.width_m),
                                       (o["x"], o["y"], o["yaw"], o["length"], o["width"]))
                worst = min(worst, c - (0.4 + 0.04 * row["v"]))
        assert worst >= -1e-3, (kind, d, worst)
        # TTC: no closing in on anything within a second while following, braking or passing
        if kind != "stalled":
            assert s["min_ttc_s"] is None or s["min_ttc_s"] >= 1.0, (kind, d, s["min_ttc_s"])
