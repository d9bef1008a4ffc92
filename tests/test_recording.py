"""The Rerun recording of a replay, read back with rerun's own RrdReader and CLI (no viewer).

Inputs are built by hand (a straight route along +x, one obstacle, one signal, a results table
with hand-computable values, full Trajectory plans for ehmpp and the engine's compact
PlanSnapshot plans for the baseline), so every expected value below is known in advance.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import polars as pl
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from planner.route import Route
from planner.types import Diagnostics, FallbackRung, Phase, Trajectory
from replay.logs.drive import OBSTACLE_SCHEMA, SIGNAL_SCHEMA, Drive
from replay.sim import recording, recording_columns, recording_world
from replay.sim.recording import SL_L_SCALE, ST_T_SCALE, recording_id_for, write_recording, write_replay_recording
from replay.sim.recording_blueprint import TABS, build_blueprint
from replay.sim.recording_style import STATE_COLORS
from replay.sim.results import SCHEMA, snapshot

DT = 0.1
N = {"ehmpp": 12, "baseline": 12, "logged": 15}  # logged at its own rate: more rows
EGO_BATTERY_W = 1000.0  # ehmpp draws a constant 1 kW: cumulative energy is 1000 * 0.1 * k / 3600 Wh


def _rerun_cli() -> str:
    here = Path(sys.executable).parent / "rerun"
    exe = str(here) if here.is_file() else shutil.which("rerun")
    if exe is None:
        pytest.skip("rerun CLI not installed")
    return exe


def make_drive(path: Path | None = None) -> Drive:
    """Straight 200 m route along +x with one lane to the left; car1 at x=30 (snapshots 0.0,
    0.5 s), gone at 1.0 s; signal sig1 at s=100 red, green from 1.0 s."""
    route = Route(np.array([[0.0, 0.0], [200.0, 0.0]]), lane_width_m=3.5, lanes_left=1)
    obs = pl.DataFrame({"t": [0.0, 0.5], "id": ["car1", "car1"], "kind": ["vehicle", "vehicle"],
                        "x": [30.0, 31.0], "y": [0.0, 0.0], "yaw": [0.0, 0.0], "v": [2.0, 2.0],
                        "length": [4.0, 4.0], "width": [2.0, 2.0]}, schema=OBSTACLE_SCHEMA)
    sig = pl.DataFrame({"t": [0.0, 1.0], "id": ["sig1", "sig1"], "s_m": [100.0, 100.0],
                        "state": ["red", "green"]}, schema=SIGNAL_SCHEMA)
    ego = pl.DataFrame({"t": np.arange(15) * DT, "x": np.arange(15) * 1.0, "y": np.zeros(15),
                        "yaw": np.zeros(15), "v": np.full(15, 10.0), "a": np.zeros(15)})
    return Drive(path=path or Path("hand_made.mcap"), route=route, ego=ego, obstacles=obs,
                 obstacle_times=np.array([0.0, 0.5, 1.0]), signals=sig,
                 signal_times=np.array([0.0, 1.0]), start_time_ns=1_700_000_000_000_000_000)


def make_table() -> pl.DataFrame:
    frames = []
    for d, n in N.items():
        k = np.arange(n)
        v = 5.0 + 0.5 * k + (0.25 if d == "baseline" else 0.0)
        cols = {
            "driver": [d] * n, "tick": k, "t": k * DT, "s": 10.0 + v * k * DT, "l": np.zeros(n),
            "x": 10.0 + v * k * DT, "y": np.full(n, 0.5), "yaw": np.zeros(n), "v": v,
            "a": np.full(n, 0.5), "jerk": np.zeros(n), "grade": np.zeros(n),
            "phase": ["accelerate"] * 4 + ["cruise"] * (n - 8) + ["decelerate"] * 4,
            "traction_w": np.full(n, 800.0), "regen_w": np.where(k >= n - 4, 360.0, 0.0),
            "friction_w": np.zeros(n), "aux_w": np.full(n, 250.0),
            "battery_w": np.full(n, EGO_BATTERY_W) if d == "ehmpp" else np.full(n, 500.0),
            "gap_m": np.where(k % 3 == 0, np.nan, 20.0 - k),  # null every third tick
            "ttc_s": np.full(n, np.nan), "collision": np.zeros(n, bool),
            "red_violation": k == 7 if d == "baseline" else np.zeros(n, bool),
            "fallback_rung": np.where(k == 5, 1, 0) if d == "ehmpp" else np.zeros(n, np.int64),
        }
        for c in ("cycle_ms", "path_dp_ms", "path_qp_ms", "speed_dp_ms", "speed_qp_ms"):
            cols[c] = np.full(n, np.nan) if d == "logged" else 10.0 + k
        df = pl.DataFrame(cols)
        df = df.with_columns([pl.lit(None, dtype=dt).alias(c) for c, dt in SCHEMA.items()
                              if c not in df.columns]).select(list(SCHEMA)).cast(SCHEMA)
        frames.append(df.with_columns([pl.col(c).fill_nan(None) for c in
                                       ("gap_m", "ttc_s", "cycle_ms", "path_dp_ms", "path_qp_ms",
                                        "speed_dp_ms", "speed_qp_ms")]))
    return pl.concat(frames)


def make_plan(row: dict, n: int = 81) -> Trajectory:
    """A plan 2 m to the left of the route with every diagnostic stage filled."""
    tau = np.arange(n) * DT
    s = row["s"] + row["v"] * tau
    diag = Diagnostics(
        phase=Phase(row["phase"]), fallback_rung=FallbackRung(int(row["fallback_rung"])),
        fallback_reason="speed QP infeasible at knot 3" if row["fallback_rung"] else None,
        lattice_s=row["s"] + np.array([10.0, 20.0, 30.0]),
        lattice_l=np.tile(np.array([-1.0, 0.0, 1.0, 2.0]), (3, 1)),
        dp_path_s=row["s"] + np.array([0.0, 10.0, 20.0, 30.0]), dp_path_l=np.array([0.0, 1.0, 2.0, 2.0]),
        corridor_s=row["s"] + np.array([0.0, 30.0]), corridor_lo=np.array([-1.75, -1.75]),
        corridor_hi=np.array([5.25, 5.25]),
        qp_path_s=row["s"] + np.array([0.0, 15.0, 30.0]), qp_path_l=np.array([0.0, 1.5, 2.0]),
        st_obstacles=[{"id": "car1", "decision": "follow", "t": np.array([0.0, 1.0, 2.0]),
                       "s_lo": np.array([20.0, 22.0, 24.0]), "s_hi": np.array([25.0, 27.0, np.inf])}],
        speed_dp_t=np.array([0.0, 4.0, 8.0]), speed_dp_s=np.array([0.0, 30.0, 60.0]),
        speed_qp_t=tau, speed_qp_s=row["v"] * tau)
    return Trajectory(t=row["t"] + tau, s=s, l=np.full(n, 2.0), x=s, y=np.full(n, 2.0), yaw=np.zeros(n),
                      kappa=np.zeros(n), v=np.full(n, row["v"]), a=np.zeros(n), jerk=np.zeros(n),
                      phase=Phase(row["phase"]), diagnostics=diag)


def make_plans(table: pl.DataFrame) -> dict[str, list]:
    rows = {d: table.filter(pl.col("driver") == d).sort("tick").to_dicts() for d in ("ehmpp", "baseline")}
    # ehmpp: full plans, none on the last tick (the engine stops planning on arrival); the plan
    # of tick 6 reused its path (no path DP ran: no lattice, DP path or corridor)
    ehmpp = [make_plan(r) for r in rows["ehmpp"][:-1]]
    for name in ("lattice_s", "lattice_l", "dp_path_s", "dp_path_l", "corridor_s", "corridor_lo", "corridor_hi"):
        setattr(ehmpp[6].diagnostics, name, None)
    # baseline: the engine's compact snapshots; no plan at tick 2
    base = [snapshot(make_plan(r), r["t"], 0) for r in rows["baseline"]]
    base[2] = None
    return {"ehmpp": ehmpp, "baseline": base}


@pytest.fixture(scope="module")
def inputs():
    table = make_table()
    return make_drive(), table, make_plans(table)


@pytest.fixture(scope="module")
def rrd(inputs, tmp_path_factory) -> Path:
    drive, table, plans = inputs
    return write_recording(tmp_path_factory.mktemp("rec") / "replay.rrd", drive, table, plans, None)


def read_temporal(path: Path) -> dict[str, pa.Table]:
    """entity path -> its temporal rows (all chunks concatenated, sorted by drive_time then tick)."""
    parts: dict[str, list[pa.RecordBatch]] = {}
    for ch in RrdReader(path).stream().to_chunks():
        if not ch.is_static:
            parts.setdefault(ch.entity_path, []).append(ch.to_record_batch())
    out = {}
    for ent, batches in parts.items():
        tab = pa.Table.from_batches([b.select([n for n in b.schema.names if "RowId" not in n])
                                     for b in batches]) if len({tuple(b.schema.names) for b in batches}) == 1 \
            else pa.concat_tables([pa.Table.from_batches([b]) for b in batches], promote_options="default")
        keys = [("drive_time", "ascending")] + ([("tick", "ascending")] if "tick" in tab.column_names else [])
        out[ent] = tab.sort_by(keys)
    return out


def read_static(path: Path) -> dict[str, dict[str, list]]:
    out: dict[str, dict[str, list]] = {}
    for ch in RrdReader(path).stream().to_chunks():
        if ch.is_static:
            rb = ch.to_record_batch()
            for n in rb.schema.names:
                if "RowId" not in n:
                    out.setdefault(ch.entity_path, {})[n] = rb.column(n).to_pylist()
    return out


def strips(tab: pa.Table, row: int) -> list[np.ndarray]:
    return [np.asarray(s, float) for s in tab.column("LineStrips2D:strips")[row].as_py()]


# ---------------------------------------------------------------------------------------------
# Contents

def test_expected_entities_for_every_driver(rrd):
    temporal = read_temporal(rrd)
    static = read_static(rrd)
    ents = set(temporal) | set(static)
    for world in ("/world/route/centerline", "/world/route/lane_edges", "/world/obstacles",
                  "/world/signals", "/summary/comparison", "/guides/regen_band", "/guides/sl/grid",
                  "/guides/sl/road", "/guides/st/grid"):
        assert world in ents, world
    assert "/world/signals/stop_lines" not in ents  # the stop lines are the signals
    for d in ("ehmpp", "baseline", "logged"):
        for sub in ("ego/footprint", "ego/trace", "series/speed", "series/acceleration", "series/jerk",
                    "series/battery_power", "series/net_energy", "series/regen_recovered",
                    "series/gap", "series/phase", "events", "follow", "follow/ruler", "ahead"):
            assert f"/{d}/{sub}" in ents, f"/{d}/{sub}"
        assert f"/summary/accel_histogram/{d}" in static
        assert f"/overview/{d}" in temporal
    for d in ("ehmpp", "baseline"):
        for sub in ("plan/path", "sl/qp_path", "st/qp", "series/cycle_ms"):
            assert f"/{d}/{sub}" in temporal, f"/{d}/{sub}"
    for sub in ("sl/lattice", "sl/dp_path", "sl/corridor", "st/obstacles", "st/dp"):
        assert f"/ehmpp/{sub}" in temporal  # only full Trajectory plans carry these stages
        assert f"/baseline/{sub}" not in temporal
    assert "/logged/series/cycle_ms" not in ents  # no planner timings for the log
    assert not any(e.startswith("/logged/plan") for e in ents)


def test_series_rows_and_values_equal_the_table(rrd, inputs):
    _, table, _ = inputs
    temporal = read_temporal(rrd)
    for d, n in N.items():
        part = table.filter(pl.col("driver") == d).sort("tick")
        for ent, col, scale in (("speed", "v", 1.0), ("acceleration", "a", 1.0), ("jerk", "jerk", 1.0),
                                ("battery_power", "battery_w", 1e-3)):
            tab = temporal[f"/{d}/series/{ent}"]
            assert tab.num_rows == n
            got = np.array([x[0] for x in tab.column("Scalars:scalars").to_pylist()])
            np.testing.assert_allclose(got, part[col].to_numpy() * scale, rtol=1e-6)
        tab = temporal[f"/{d}/series/speed"]
        assert tab.column("tick").to_pylist() == list(range(n))
        ns = np.array(tab.column("drive_time").cast(pa.int64()).to_pylist())
        np.testing.assert_allclose(ns * 1e-9, part["t"].to_numpy(), atol=1e-9)
        gap = temporal[f"/{d}/series/gap"]  # null gaps are not plotted
        assert gap.num_rows == part["gap_m"].is_not_null().sum()
        np.testing.assert_allclose([x[0] for x in gap.column("Scalars:scalars").to_pylist()],
                                   part["gap_m"].drop_nulls().to_numpy())


def test_cumulative_energy_is_the_hand_integral(rrd):
    temporal = read_temporal(rrd)
    net = [x[0] for x in temporal["/ehmpp/series/net_energy"].column("Scalars:scalars").to_pylist()]
    np.testing.assert_allclose(net, EGO_BATTERY_W * DT * np.arange(N["ehmpp"]) / 3600.0, rtol=1e-9)
    regen = [x[0] for x in temporal["/logged/series/regen_recovered"].column("Scalars:scalars").to_pylist()]
    # 360 W over the last 4 ticks of 15; the energy up to tick k counts the steps before it
    steps = np.where(np.arange(15) >= 11, 360.0, 0.0) * DT
    np.testing.assert_allclose(regen, np.concatenate([[0.0], np.cumsum(steps)[:-1]]) / 3600.0)
    phase = [x[0] for x in temporal["/ehmpp/series/phase"].column("Scalars:scalars").to_pylist()]
    assert phase == [1.0] * 4 + [0.0] * 4 + [-1.0] * 4


def test_series_are_named_and_coloured_per_driver(rrd):
    static = read_static(rrd)
    colors = {d: static[f"/{d}/series/speed"]["SeriesLines:colors"][0][0] for d in N}
    assert len(set(colors.values())) == 3
    assert colors["ehmpp"] == int.from_bytes(bytes((*recording.DRIVER_COLORS["ehmpp"], 255)), "big")
    # a plot's title names the quantity; its series are named by driver only
    assert static["/baseline/series/speed"]["SeriesLines:names"][0] == ["Baseline"]
    assert static["/logged/series/acceleration"]["SeriesLines:names"][0] == ["Logged"]
    # stage times: one plot per planner, one colour per stage
    stage = {k: static[f"/ehmpp/series/stage_ms/{k}"]["SeriesLines:colors"][0][0]
             for k in ("path_dp", "path_qp", "speed_dp", "speed_qp")}
    assert len(set(stage.values())) == 4
    assert static["/ehmpp/series/stage_ms/speed_qp"]["SeriesLines:names"][0] == ["EHMPP speed QP"]


def test_world_geometry_in_display_coordinates(rrd):
    temporal = read_temporal(rrd)
    obs = temporal["/world/obstacles"]
    assert obs.num_rows == 3  # snapshots 0.0, 0.5 and the empty one at 1.0 s
    first = strips(obs, 0)
    assert len(first) == 1 and strips(obs, 2) == []
    # car1 at (30, 0), 4 x 2 m, yaw 0: corners (32, 1), (28, 1), (28, -1), (32, -1), y negated
    np.testing.assert_allclose(first[0], [[32, -1], [28, -1], [28, 1], [32, 1], [32, -1]], atol=1e-5)
    assert "LineStrips2D:labels" not in obs.column_names  # labels are per driver, within its horizon
    # the signal is its stop line across the road, coloured by state (red, then green)
    sig = temporal["/world/signals"]
    assert sig.num_rows == 2
    np.testing.assert_allclose(strips(sig, 0)[0], [[100.0, -5.25], [100.0, 1.75]], atol=1e-5)  # left edge up
    red, green = (c[0] for c in sig.column("LineStrips2D:colors").to_pylist())
    rgba = lambda c: int.from_bytes(bytes((*c, 255)), "big")  # noqa: E731
    assert (red, green) == (rgba(STATE_COLORS["red"]), rgba(STATE_COLORS["green"]))
    static = read_static(rrd)
    # a static colour would shadow the per-row colours: only radius and draw order are static
    assert "LineStrips2D:colors" not in static["/world/signals"]
    assert "LineStrips2D:colors" not in static["/world/obstacles"]
    edges = [np.asarray(s) for s in static["/world/route/lane_edges"]["LineStrips2D:strips"][0]]
    np.testing.assert_allclose(edges[0][:, 1], -5.25)
    np.testing.assert_allclose(edges[1][:, 1], 1.75)
    # world snapshots are mapped onto the reference driver's ticks (first tick at or after them)
    assert obs.column("tick").to_pylist() == [0, 5, 10]


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate 3-vector ``v`` by the unit quaternion ``q`` (x, y, z, w)."""
    u, w = np.asarray(q[:3], float), float(q[3])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def test_follow_frame_is_the_ego_pose_in_display_coordinates(inputs, tmp_path):
    drive, table, plans = inputs
    yawed = table.with_columns(pl.when(pl.col("driver") == "ehmpp").then(pl.col("tick") * 0.1)
                               .otherwise(pl.col("yaw")).alias("yaw"))
    path = write_recording(tmp_path / "follow.rrd", drive, yawed, plans, None)
    tf = read_temporal(path)["/ehmpp/follow"]
    part = yawed.filter(pl.col("driver") == "ehmpp").sort("tick")
    assert tf.num_rows == N["ehmpp"] and tf.column("tick").to_pylist() == list(range(N["ehmpp"]))
    for k in (0, 3, 11):
        row = part.row(k, named=True)
        trans = np.asarray(tf.column("Transform3D:translation")[k].as_py()[0])
        quat = np.asarray(tf.column("Transform3D:quaternion")[k].as_py()[0])
        np.testing.assert_allclose(trans, [row["x"], -row["y"], 0.0], atol=1e-5)
        # the frame's +x is the ego's forward, drawn in display coordinates (x, -y)
        fwd = quat_rotate(quat, np.array([1.0, 0.0, 0.0]))
        np.testing.assert_allclose(fwd, [np.cos(row["yaw"]), -np.sin(row["yaw"]), 0.0], atol=1e-6)
    # the distance marks live under the frame: drawn in the ego's frame, 25 m apart
    ruler = read_static(path)["/ehmpp/follow/ruler/labels"]["Points2D:labels"][0]
    assert ruler == ["-25 m", "+25 m", "+50 m", "+75 m", "+100 m", "+125 m"]


def test_labels_only_within_the_planning_horizon(rrd):
    """Ego at s = 10 + v k dt with v = 5 + 0.5 k, horizon max(60 m, 8 s x v): car1 (s = 30, then 31
    from 0.5 s, gone at 1.0 s) is ahead on ticks 0-9; sig1 (s = 100) enters the horizon at tick 10
    (s = 20, horizon 80 m), green from 1.0 s."""
    ahead = read_temporal(rrd)["/ehmpp/ahead"]
    assert ahead.num_rows == N["ehmpp"]
    labels = ahead.column("Points2D:labels").to_pylist()
    assert labels[0] == ["car1 2 m/s, 20 m"] and labels[9] == ["car1 2 m/s, 12 m"]
    assert all(len(labels[k]) == 1 and labels[k][0].startswith("car1 ") for k in range(10))
    assert labels[10] == ["sig1 green, 80 m"] and labels[11] == ["sig1 green, 78 m"]
    np.testing.assert_allclose(ahead.column("Points2D:positions")[0].as_py(), [[30.0, 0.0]], atol=1e-5)
    # the signal's label sits left of the road (left bound 5.25 m + 4 m), clear of the ego's path
    np.testing.assert_allclose(ahead.column("Points2D:positions")[10].as_py(), [[100.0, -9.25]], atol=1e-5)
    assert read_static(rrd)["/ehmpp/ahead"]["Points2D:show_labels"] == [[True]]
    assert recording_world.ahead_horizon_m(np.array([0.0, 5.0, 10.0])).tolist() == [60.0, 60.0, 80.0]


def test_overview_marker_and_guides(rrd, inputs):
    _, table, _ = inputs
    temporal, static = read_temporal(rrd), read_static(rrd)
    part = table.filter(pl.col("driver") == "baseline").sort("tick")
    dots = temporal["/overview/baseline"]
    assert dots.num_rows == N["baseline"]
    np.testing.assert_allclose([p[0] for p in dots.column("Points2D:positions").to_pylist()],
                               np.column_stack([part["x"], -part["y"]]), atol=1e-5)
    assert static["/overview/baseline"]["Points2D:radii"][0][0] < 0  # UI points: visible at route scale
    # regen band: a zigzag between the default preset's band edges over the whole drive
    lo, hi = recording.regen_band_for(None)
    band = temporal["/guides/regen_band"]
    vals = [x[0] for x in band.column("Scalars:scalars").to_pylist()]
    assert vals[:4] == [-lo, -hi, -lo, -hi] and set(vals) == {-lo, -hi}
    ns = band.column("drive_time").cast(pa.int64()).to_pylist()
    assert ns[0] == 0 and ns[-1] * 1e-9 >= float(table["t"].max()) - 1e-9
    policy = static["/guides/regen_band"]["SeriesLines:aggregation_policy"][0][0]
    assert policy == rr.components.AggregationPolicy.MinMax.value
    # SL guides: the road edges at the stretched lateral offsets
    road = [np.asarray(s) for s in static["/guides/sl/road"]["LineStrips2D:strips"][0]]
    np.testing.assert_allclose([r[0, 1] for r in road], [-5.25 * SL_L_SCALE, 1.75 * SL_L_SCALE])


def test_regen_band_from_the_vehicle(inputs, tmp_path):
    drive, table, plans = inputs
    path = write_recording(tmp_path / "band.rrd", drive, table, plans, None, regen_band=(0.3, 2.0))
    vals = {x[0] for x in read_temporal(path)["/guides/regen_band"].column("Scalars:scalars").to_pylist()}
    assert vals == {-0.3, -2.0}
    from planner.vehicle import PRESETS
    for name, veh in PRESETS.items():
        assert recording.regen_band_for({"vehicle": name}) == (veh.regen_min_decel_mps2, veh.regen_max_decel_mps2)


def test_plans_in_world_sl_and_st(rrd, inputs):
    _, table, plans = inputs
    temporal = read_temporal(rrd)
    part = table.filter(pl.col("driver") == "ehmpp").sort("tick")
    path = temporal["/ehmpp/plan/path"]
    assert path.num_rows == N["ehmpp"] - 1  # no plan on the last tick
    p3 = plans["ehmpp"][3]
    np.testing.assert_allclose(strips(path, 3)[0], np.column_stack([p3.x, -p3.y]), rtol=1e-6)
    s0 = part["s"][3]
    qp = strips(temporal["/ehmpp/sl/qp_path"], 3)[0]  # (s - s_ego, -l x SL_L_SCALE)
    k = SL_L_SCALE
    np.testing.assert_allclose(qp, [[0.0, 0.0], [15.0, -1.5 * k], [30.0, -2.0 * k]], atol=1e-4)
    lat = np.asarray(temporal["/ehmpp/sl/lattice"].column("Points2D:positions")[3].as_py())
    assert lat.shape == (12, 2)
    np.testing.assert_allclose(lat[:4], [[10.0, k], [10.0, 0.0], [10.0, -k], [10.0, -2 * k]], atol=1e-4)
    corr = strips(temporal["/ehmpp/sl/corridor"], 3)
    np.testing.assert_allclose(corr[1], [[0.0, -5.25 * k], [30.0, -5.25 * k]], atol=1e-4)
    # tick 6 ran no path DP: its lattice, DP path and corridor rows are empty (not the old ones)
    assert temporal["/ehmpp/sl/lattice"].column("Points2D:positions")[6].as_py() == []
    assert strips(temporal["/ehmpp/sl/dp_path"], 6) == [] and strips(temporal["/ehmpp/sl/corridor"], 6) == []
    assert len(strips(temporal["/ehmpp/sl/qp_path"], 6)) == 1
    # ST region: lo forward then hi backward, closed, through every ST_KNOT_STEP-th knot and the
    # last (here knots 0 and 2 of 3); the unbounded knot (s_hi = inf) is dropped
    st = temporal["/ehmpp/st/obstacles"]
    region = strips(st, 3)[0]
    assert recording.ST_KNOT_STEP >= 2
    want = [[0, 20], [2, 24], [0, 25], [0, 20]]
    np.testing.assert_allclose(region, [[t * ST_T_SCALE, -s] for t, s in want], atol=1e-4)
    assert st.column("LineStrips2D:labels")[3].as_py() == ["car1: follow"]
    dp = strips(temporal["/ehmpp/st/dp"], 3)[0]
    np.testing.assert_allclose(dp, [[0, 0], [4 * ST_T_SCALE, -30], [8 * ST_T_SCALE, -60]], atol=1e-4)
    # compact snapshots: ST from their own (t, s); the None plan at tick 2 is an empty row
    bst = temporal["/baseline/st/qp"]
    assert bst.num_rows == N["baseline"] and strips(bst, 2) == []
    b5 = plans["baseline"][5]
    np.testing.assert_allclose(strips(bst, 5)[0], np.column_stack([b5.t * ST_T_SCALE, -(b5.s - b5.s[0])]),
                               rtol=1e-5, atol=1e-4)
    assert abs(s0 - plans["ehmpp"][3].s[0]) < 1e-9


def test_st_polygons_outline_every_region():
    t = np.array([0.0, 1.0, 2.0, 0.0, 1.0])
    lo = np.array([1.0, 2.0, 3.0, 10.0, 11.0])
    hi = np.array([4.0, 5.0, 6.0, 12.0, 13.0])
    pt, ps, plen = recording.st_polygons(t, lo, hi, np.array([3, 2]))
    assert plen.tolist() == [7, 5]
    assert pt.tolist() == [0, 1, 2, 2, 1, 0, 0, 0, 1, 1, 0, 0]
    assert ps.tolist() == [1, 2, 3, 6, 5, 4, 1, 10, 11, 13, 12, 10]


def test_events_carry_fallback_reasons_and_violations(rrd):
    temporal = read_temporal(rrd)
    ev = temporal["/ehmpp/events"]
    rows = list(zip(ev.column("tick").to_pylist(), ev.column("TextLog:level").to_pylist(),
                    ev.column("TextLog:text").to_pylist()))
    warn = [r for r in rows if r[1] == ["WARN"]]
    assert warn == [(5, ["WARN"], ["fallback rung 1 (relaxed QP bounds): speed QP infeasible at knot 3"])]
    phases = [r[2][0] for r in rows if r[1] == ["INFO"]]
    assert phases == ["phase: accelerate", "phase: accelerate -> cruise", "phase: cruise -> decelerate"]
    bev = temporal["/baseline/events"]
    errors = [(k, t[0]) for k, lv, t in zip(bev.column("tick").to_pylist(), bev.column("TextLog:level").to_pylist(),
                                             bev.column("TextLog:text").to_pylist()) if lv == ["ERROR"]]
    assert errors == [(7, "red-light violation: crossed a red stop line")]


def test_summary_histogram_and_comparison(rrd):
    static = read_static(rrd)
    bar = static["/summary/accel_histogram/ehmpp"]
    values = np.asarray(bar["BarChart:values"][0][0]["buffer"])  # % of time per bin
    centers = np.asarray(bar["BarChart:abscissa"][0][0]["buffer"])
    edges = np.asarray(recording.HIST_EDGES)
    np.testing.assert_allclose(centers, 0.5 * (edges[1:] + edges[:-1]))
    # every ehmpp row has a = 0.5 m/s^2: all of the time in the bin [0.5, 0.75)
    want = np.zeros(values.size)
    want[int(np.searchsorted(edges, 0.5, side="right")) - 1] = 100.0
    np.testing.assert_allclose(values, want)
    doc = static["/summary/comparison"]["TextDocument:text"][0][0]
    assert "| from the results table | ehmpp | baseline | logged |" in doc
    assert "| ticks | 12 | 12 | 15 |" in doc
    assert "| red-light violations | 0 | 1 | 0 |" in doc


def test_histogram_from_metrics_when_given(inputs):
    _, table, _ = inputs
    part = table.filter(pl.col("driver") == "ehmpp")
    metrics = {"drivers": {"ehmpp": {"accel_histogram": {"edges": [-1.0, 0.0, 1.0], "shares": [0.25, 0.75]}}}}
    edges, shares = recording.accel_shares("ehmpp", part, metrics)
    assert edges.tolist() == [-1.0, 0.0, 1.0] and shares.tolist() == [0.25, 0.75]
    # without metrics: every row has a = 0.5, all time in the [0.5, 0.75) bin
    edges, shares = recording.accel_shares("ehmpp", part, None)
    assert shares.sum() == pytest.approx(1.0)
    assert shares[int(np.searchsorted(edges, 0.5, side="right")) - 1] == pytest.approx(1.0)


def read_blueprint(path: Path) -> tuple[dict[str, dict], dict[str, dict], list[str]]:
    """(views, containers, tab names) of the recording's embedded blueprint, read back with
    RrdReader: views and containers by blueprint path (``view/<id>``, ``container/<id>``), each a
    dict of its components, those of its property archetypes (``view/<id>/PlotLegend``...)
    included; the tab names in order."""
    reader = RrdReader(path)
    assert reader.blueprints()
    views: dict[str, dict] = {}
    containers: dict[str, dict] = {}
    viewport: dict[str, object] = {}
    for ch in reader.stream(store=reader.blueprints()[0]).to_chunks():
        rb = ch.to_record_batch()
        parts = ch.entity_path.strip("/").split("/")
        target = {"view": views, "container": containers}.get(parts[0])
        for name in rb.schema.names:
            if ":" not in name:
                continue
            value = rb.column(name).to_pylist()[-1]
            if name not in ("ViewContents:query", "ContainerBlueprint:contents"):  # lists, even of one
                value = value[0] if isinstance(value, list) and len(value) == 1 else value
            if target is not None:
                target.setdefault(f"{parts[0]}/{parts[1]}", {})[name] = value
            elif parts[0] == "viewport":
                viewport[name] = value
    root = containers[f"container/{uuid.UUID(bytes=bytes(viewport['ViewportBlueprint:root_container']))}"]
    tabs = [containers[c]["ContainerBlueprint:display_name"] for c in root["ContainerBlueprint:contents"]]
    return views, containers, tabs


def views_under(container: str, views: dict, containers: dict) -> list[dict]:
    """Every view inside ``container`` (depth first, in layout order)."""
    out = []
    for c in containers[container].get("ContainerBlueprint:contents") or []:
        out += [views[c]] if c in views else views_under(c, views, containers)
    return out


def test_blueprint_tabs_views_and_legends_read_back(rrd):
    reader = RrdReader(rrd)
    assert len(reader.recordings()) == 1 and reader.recordings()[0].application_id == "ehmpp"
    views, containers, tabs = read_blueprint(rrd)
    assert tabs == list(TABS) == ["Compare", "Planner stages", "More series", "Summary"]
    by_tab = {c["ContainerBlueprint:display_name"]: views_under(cid, views, containers)
              for cid, c in containers.items() if c.get("ContainerBlueprint:display_name") in TABS}
    compare = by_tab["Compare"]
    # ego-following world views: origin at the ego frame, 50 m behind to 150 m ahead
    worlds = [v for v in compare if str(v["ViewBlueprint:space_origin"]).endswith("/follow")]
    assert [v["ViewBlueprint:space_origin"] for v in worlds] == ["/ehmpp/follow", "/baseline/follow"]
    for w in worlds:
        assert w["VisualBounds2D:range"]["x_range"] == [-50.0, 150.0]
    # contents: the shared world, the driver's own ego, plan and labels, the logged ghost
    assert worlds[0]["ViewContents:query"] == ["/world/**", "/ehmpp/follow/**", "/ehmpp/ego/**",
                                                "/ehmpp/plan/**", "/ehmpp/ahead", "/logged/ego/footprint"]
    # a route overview
    assert [v["ViewContents:query"] for v in compare if v["ViewBlueprint:space_origin"] == "/"
            and v["ViewBlueprint:class_identifier"] == "2D"] == [["/world/route/**", "/overview/**"]]
    # four plots, one legend (speed), the regen band with the acceleration, whole-drive time axes
    plots = [v for v in compare if v["ViewBlueprint:class_identifier"] == "TimeSeries"]
    assert [v["ViewContents:query"] for v in plots] == [
        ["/ehmpp/series/speed", "/baseline/series/speed", "/logged/series/speed"],
        ["/guides/regen_band", "/ehmpp/series/acceleration", "/baseline/series/acceleration",
         "/logged/series/acceleration"],
        ["/ehmpp/series/battery_power", "/baseline/series/battery_power", "/logged/series/battery_power"],
        ["/ehmpp/series/net_energy", "/baseline/series/net_energy", "/logged/series/net_energy"]]
    assert [v["PlotLegend:visible"] for v in plots] == [True, False, False, False]
    assert plots[1]["ScalarAxis:range"] == [-3.5, 2.5]
    assert all(v["TimeAxis:view_range"] == {"start": None, "end": None} for v in plots)
    # SL and ST views of each planner on their own tab, with their axes
    stages = by_tab["Planner stages"]
    assert [v["ViewBlueprint:space_origin"] for v in stages] == ["/ehmpp/sl", "/ehmpp/st", "/baseline/sl",
                                                                  "/baseline/st"]
    assert stages[0]["ViewContents:query"] == ["/ehmpp/sl/**", "/guides/sl/**"]
    # the other series on a tab of their own, none repeated from Compare
    more = [q for v in by_tab["More series"] for q in v["ViewContents:query"]]
    assert "/ehmpp/series/jerk" in more and "/ehmpp/series/stage_ms/**" in more, more
    assert not any(q.endswith(("/speed", "/acceleration", "/battery_power", "/net_energy")) for q in more)
    assert "/ehmpp/events" in [v["ViewBlueprint:space_origin"] for v in by_tab["Summary"]]


def test_blueprint_active_tab():
    with pytest.raises(ValueError, match="Nope"):
        build_blueprint(["ehmpp", "baseline"], active_tab="Nope")
    assert build_blueprint(["ehmpp"], active_tab="Summary") is not None


# ---------------------------------------------------------------------------------------------
# File-level behaviour

def test_rerun_cli_verifies_the_file(rrd):
    out = subprocess.run([_rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    # and rejects a truncated copy (the check can fail)
    bad = rrd.with_name("truncated.rrd")
    bad.write_bytes(rrd.read_bytes()[: rrd.stat().st_size // 2])
    out = subprocess.run([_rerun_cli(), "rrd", "verify", str(bad)], capture_output=True, text=True, timeout=60)
    assert out.returncode != 0


def test_same_inputs_give_equal_recordings(inputs, tmp_path):
    drive, table, plans = inputs
    a = write_recording(tmp_path / "a.rrd", drive, table, plans, None)
    b = write_recording(tmp_path / "b.rrd", drive, table, plans, None)
    cli = _rerun_cli()
    same = subprocess.run([cli, "rrd", "compare", str(a), str(b)], capture_output=True, text=True, timeout=60)
    assert same.returncode == 0, same.stdout + same.stderr
    assert RrdReader(a).recordings()[0].recording_id == RrdReader(b).recordings()[0].recording_id
    changed = table.with_columns(pl.when((pl.col("driver") == "ehmpp") & (pl.col("tick") == 4))
                                 .then(pl.col("v") + 1.0).otherwise(pl.col("v")).alias("v"))
    c = write_recording(tmp_path / "c.rrd", drive, changed, plans, None, recording_id=RrdReader(a).recordings()[0].recording_id)
    diff = subprocess.run([cli, "rrd", "compare", str(a), str(c)], capture_output=True, text=True, timeout=60)
    assert diff.returncode != 0


def test_interrupted_write_leaves_nothing(inputs, tmp_path, monkeypatch):
    drive, table, plans = inputs
    target = tmp_path / "replay.rrd"
    calls = {"n": 0}
    real = rr.RecordingStream.send_columns

    def flaky(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 20:  # halfway through the per-driver series
            raise KeyboardInterrupt
        return real(self, *args, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "send_columns", flaky)
    with pytest.raises(KeyboardInterrupt):
        write_recording(target, drive, table, plans, None)
    assert calls["n"] == 20
    assert list(tmp_path.iterdir()) == []  # neither the target nor a temp file
    # an existing recording survives an interrupted rewrite untouched
    monkeypatch.setattr(rr.RecordingStream, "send_columns", real)
    write_recording(target, drive, table, plans, None)
    before = target.read_bytes()
    calls["n"] = 0
    monkeypatch.setattr(rr.RecordingStream, "send_columns", flaky)
    with pytest.raises(KeyboardInterrupt):
        write_recording(target, drive, table, plans, None)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["replay.rrd"]


def test_plan_stride_thins_plans_but_keeps_fallback_ticks(inputs, tmp_path):
    drive, table, plans = inputs
    path = write_recording(tmp_path / "s.rrd", drive, table, plans, None, plan_stride=4)
    temporal = read_temporal(path)
    assert temporal["/ehmpp/plan/path"].column("tick").to_pylist() == [0, 4, 5, 8]  # 5 = fallback
    assert temporal["/ehmpp/series/speed"].num_rows == N["ehmpp"]  # series stay at every tick
    with pytest.raises(ValueError):
        write_recording(tmp_path / "bad.rrd", drive, table, plans, None, plan_stride=0)


def test_more_plans_than_ticks_is_an_error(inputs, tmp_path):
    drive, table, plans = inputs
    bad = dict(plans, ehmpp=list(plans["ehmpp"]) + [None, None])
    with pytest.raises(ValueError, match="ehmpp"):
        write_recording(tmp_path / "x.rrd", drive, table, bad, None)
    assert not (tmp_path / "x.rrd").exists()


def test_replay_engine_call_form(inputs, tmp_path):
    """jobs.replay_job calls write_recording(path, drive, result, metrics) with a ReplayResult."""
    drive, table, plans = inputs
    result = SimpleNamespace(table=table, plans=plans)
    metrics = {"drivers": {"ehmpp": {"accel_histogram": {"edges": [0.0, 1.0], "shares": [1.0]}}}}
    a = write_recording(tmp_path / "a.rrd", drive, result, metrics)
    b = write_replay_recording(tmp_path / "b.rrd", drive, result, metrics)
    for p in (a, b):
        static = read_static(p)
        assert "/ehmpp/plan/path" in read_temporal(p)
        assert "From metrics.json" in static["/summary/comparison"]["TextDocument:text"][0][0]


def test_recording_id_is_stable_and_depends_on_content_and_options(tmp_path):
    log = tmp_path / "drive.mcap"
    log.write_bytes(b"one")
    a = recording_id_for(log, {"mode": "closed-loop", "hz": 10.0})
    assert a == recording_id_for(log, {"hz": 10.0, "mode": "closed-loop"})
    assert a != recording_id_for(log, {"mode": "open-loop", "hz": 10.0})
    log.write_bytes(b"two")
    assert a != recording_id_for(log, {"mode": "closed-loop", "hz": 10.0})


# ---------------------------------------------------------------------------------------------
# ehmpp view

def _ehmpp(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True,
                          env=env, timeout=900, cwd=Path(__file__).resolve().parents[1])


def _headless_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        pytest.skip("a desktop platform always has a display")
    return env


def test_view_headless_prints_how_to_open(rrd, tmp_path):
    out_root = tmp_path / "ehmpp_out"
    (out_root / "urban").mkdir(parents=True)
    shutil.copy(rrd, out_root / "urban" / "replay.rrd")
    for target in (out_root, out_root / "urban", out_root / "urban" / "replay.rrd"):
        res = _ehmpp("view", str(target), env=_headless_env())
        assert res.returncode == 0, res.stderr
        assert f"rerun {out_root / 'urban' / 'replay.rrd'}" in res.stdout
        assert "rerun rrd stats" in res.stdout


def test_view_missing_path_is_one_line_exit_2(tmp_path):
    res = _ehmpp("view", str(tmp_path / "nope"), env=_headless_env())
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "nope" in lines[0] and "Traceback" not in res.stderr
    (tmp_path / "empty").mkdir()
    res = _ehmpp("view", str(tmp_path / "empty"), env=_headless_env())
    assert res.returncode == 2 and "no replay.rrd" in res.stderr
    res = _ehmpp("view", str(tmp_path), "--rrd", "missing.rrd", env=_headless_env())
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_view_with_a_display_spawns_the_rerun_viewer(rrd, tmp_path, monkeypatch):
    """With DISPLAY set, `ehmpp view` starts `rerun FILE` (a stand-in script records its args)."""
    from typer.testing import CliRunner

    from ehmpp_cli import cmd_view
    from ehmpp_cli.main import app

    if sys.platform.startswith("win"):
        pytest.skip("shell stand-in")
    seen = tmp_path / "args.txt"
    fake = tmp_path / "rerun"
    # a viewer stays up: the stand-in lives past `ehmpp view`'s exited-at-once check
    fake.write_text(f"#!/bin/sh\necho \"$@\" > {seen}\nexec sleep 5\n")
    fake.chmod(0o755)
    monkeypatch.setattr(cmd_view, "rerun_executable", lambda: str(fake))
    monkeypatch.setenv("DISPLAY", ":99")
    res = CliRunner().invoke(app, ["view", str(rrd)])
    assert res.exit_code == 0, res.output
    assert f"Opening {rrd}" in res.output
    for _ in range(100):  # the viewer is started detached; give the stand-in a moment
        if seen.exists() and seen.read_text().strip():
            break
        time.sleep(0.05)
    assert seen.read_text().strip() == str(rrd)


def test_real_planner_trajectories_are_drawn(tmp_path):
    """Plans of the real pipeline (not hand-made diagnostics): every ST region it reports is an
    outline labelled with its decision, and its QP profile is drawn."""
    from planner.pipeline import make_planner
    from planner.types import EgoState, Obstacle, PlanningRequest, Signal
    from planner.vehicle import load_vehicle

    drive = make_drive()
    table = make_table().filter(pl.col("driver") != "baseline")
    part = table.filter(pl.col("driver") == "ehmpp").sort("tick")
    planner = make_planner("ehmpp", load_vehicle(None))
    plans = []
    for r in part.iter_rows(named=True):
        req = PlanningRequest(ego=EgoState(x=r["x"], y=0.0, yaw=0.0, v=r["v"]), route=drive.route,
                              obstacles=[Obstacle("car1", "vehicle", 60.0, 0.0, 0.0, 2.0, 4.0, 2.0)],
                              signals=[Signal("sig1", 100.0, "red")], t=r["t"], s_hint=r["s"])
        plans.append(planner.plan(req))
    path = write_recording(tmp_path / "real.rrd", drive, table, {"ehmpp": plans}, None)
    temporal = read_temporal(path)
    st = temporal["/ehmpp/st/obstacles"]
    assert st.num_rows == part.height
    for k, plan in enumerate(plans):
        want = [f"{r['id']}: {r['decision']}" for r in plan.diagnostics.st_obstacles]
        assert st.column("LineStrips2D:labels")[k].as_py() == want
        qp = strips(temporal["/ehmpp/st/qp"], k)[0]
        d = plan.diagnostics
        np.testing.assert_allclose(qp, np.column_stack([np.asarray(d.speed_qp_t) * ST_T_SCALE,
                                                        -np.asarray(d.speed_qp_s)]), rtol=1e-5, atol=1e-3)
    assert any("stop:sig1" in lbl for row in st.column("LineStrips2D:labels").to_pylist() for lbl in row)
    out = subprocess.run([_rerun_cli(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr


def test_columns_split_into_bounded_chunks_without_changing_content(rrd, inputs, tmp_path, monkeypatch):
    drive, table, plans = inputs
    monkeypatch.setattr(recording_columns, "CHUNK_MAX_ROWS", 5)
    monkeypatch.setattr(recording_columns, "CHUNK_MAX_BYTES", 2000)  # a few plans per chunk
    small = write_recording(tmp_path / "small.rrd", drive, table, plans, None)
    per_entity: dict[str, int] = {}
    for ch in RrdReader(small).stream().to_chunks():
        if not ch.is_static:
            assert ch.num_rows <= 5
            per_entity[ch.entity_path] = per_entity.get(ch.entity_path, 0) + 1
    assert per_entity["/ehmpp/series/speed"] == 3 and per_entity["/ehmpp/plan/path"] >= 3
    a, b = read_temporal(rrd), read_temporal(small)
    assert a.keys() == b.keys()
    for ent in a:
        assert a[ent].equals(b[ent]), ent


def test_recording_gets_normal_file_permissions(inputs, tmp_path):
    drive, table, plans = inputs
    old = os.umask(0o022)
    try:
        path = write_recording(tmp_path / "perm.rrd", drive, table, plans, None)
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644


def test_ego_footprint_size_from_the_vehicle_preset(inputs, tmp_path):
    from planner.vehicle import PRESETS

    for name, veh in PRESETS.items():
        assert recording.ego_size_for({"vehicle": name}) == (veh.length_m, veh.width_m)
    assert recording.ego_size_for({"vehicle": "my_custom_toml_car"}) == recording.DEFAULT_EGO_SIZE_M
    assert recording.ego_size_for(None) == recording.DEFAULT_EGO_SIZE_M
    drive, table, plans = inputs
    path = write_recording(tmp_path / "fp.rrd", drive, table, plans, None, ego_size=(6.0, 2.0))
    fp = strips(read_temporal(path)["/ehmpp/ego/footprint"], 0)[0]
    row = table.filter((pl.col("driver") == "ehmpp") & (pl.col("tick") == 0)).row(0, named=True)
    x, y = row["x"], row["y"]  # yaw 0: corners at x +- 3, y +- 1, y negated for display
    np.testing.assert_allclose(fp, [[x + 3, -(y + 1)], [x - 3, -(y + 1)], [x - 3, -(y - 1)],
                                    [x + 3, -(y - 1)], [x + 3, -(y + 1)]], atol=1e-5)


def test_cli_replay_records_every_stage_of_the_real_planners(tmp_path):
    """`ehmpp replay` end to end: the .rrd holds each planner's SL and ST stages (from the plans
    kept with diagnostics) and one speed sample per tick of the results table."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "ehmpp_cli", "replay", str(root / "sample_logs" / "urban_udds.mcap"),
                        "--start", "0", "--end", "40", "--out", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    rrd_path = out / "urban_udds" / "replay.rrd"
    table = pl.read_parquet(out / "urban_udds" / "results.parquet")
    temporal = read_temporal(rrd_path)
    for d in ("ehmpp", "baseline"):
        for ent in ("plan/path", "sl/lattice", "sl/dp_path", "sl/corridor", "sl/qp_path", "st/obstacles",
                    "st/dp", "st/qp"):
            assert f"/{d}/{ent}" in temporal and temporal[f"/{d}/{ent}"].num_rows > 0, (d, ent)
        speed = temporal[f"/{d}/series/speed"]
        assert speed.num_rows == table.filter(pl.col("driver") == d).height
