"""Plans kept on disk (`PlanSpool`): a sequence like the list it replaces, picklable to another
process, and the recording drawn from it (in windows of ticks) holds what it holds from the
in-memory list."""

from __future__ import annotations

import pickle
import numpy as np
import pytest

import replay.sim.recording as recording
from jobs.replay_job import ReplayOptions, replay_drive
from planner.vehicle import load_vehicle
from replay.logs.reader import read_drive
from replay.sim.plan_spool import PlanSpool
from replay.sim.results import PlanSnapshot
from test_closed_loop import write_log
from test_recording import read_static, read_temporal

VEH = load_vehicle("bolt_2020")


def snap(k: int) -> PlanSnapshot:
    a = np.arange(5, dtype=np.float32) + k
    return PlanSnapshot(t0=0.1 * k, t=a, s=a, l=a * 0, x=a, y=a, yaw=a * 0, v=a, a=a * 0,
                        phase="cruise", fallback_rung=k % 2)


def test_spool_is_a_sequence_and_pickles_as_a_reference(tmp_path):
    sp = PlanSpool(tmp_path / "w" / "plans.pkl")
    for k in range(50):
        sp.append(snap(k))
    assert len(sp) == 50 and sp[7].t0 == pytest.approx(0.7) and sp[-1].fallback_rung == 1
    assert [p.t0 for p in sp][:3] == pytest.approx([0.0, 0.1, 0.2])
    assert [p.t0 for p in sp[10:13]] == pytest.approx([1.0, 1.1, 1.2])
    with pytest.raises(IndexError):
        sp[50]
    blob = pickle.dumps(sp)
    assert len(blob) < 2000  # the path and offsets, not the plans
    other = pickle.loads(blob)
    np.testing.assert_array_equal(other[33].x, snap(33).x)
    sp.append(snap(50))  # appending after a pickle reopens the file
    assert len(sp) == 51 and sp[50].t0 == pytest.approx(5.0)
    sp.remove()
    assert not (tmp_path / "w" / "plans.pkl").exists()


def test_a_snapshot_pickles_its_trajectory_as_one_block():
    s = PlanSnapshot(t0=1.5, t=np.arange(4, dtype=np.float32), s=np.full(4, 2, np.float32),
                     l=np.zeros(4, np.float32), x=np.ones(4, np.float32), y=np.full(4, 3, np.float32),
                     yaw=np.full(4, 0.5, np.float32), v=np.full(4, 7, np.float32), a=np.full(4, -1, np.float32),
                     phase="decelerate", fallback_rung=2, fallback_reason="why", decisions={"o1": "yield"})
    back = pickle.loads(pickle.dumps(s, protocol=pickle.HIGHEST_PROTOCOL))
    for name in ("t", "s", "l", "x", "y", "yaw", "v", "a"):
        got, want = getattr(back, name), getattr(s, name)
        assert got.dtype == np.float32 and got.flags.c_contiguous
        np.testing.assert_array_equal(got, want)
    assert back.t.base is not None and back.t.base is back.a.base  # rows of one rebuilt array
    assert (back.t0, back.phase, back.fallback_rung, back.fallback_reason, back.decisions) == \
        (1.5, "decelerate", 2, "why", {"o1": "yield"})
    # arrays of different lengths (a user's planner) still round-trip, one by one
    odd = PlanSnapshot(t0=0.0, t=np.arange(3, dtype=np.float32), s=np.arange(2, dtype=np.float32), l=s.l, x=s.x,
                       y=s.y, yaw=s.yaw, v=s.v, a=s.a, phase="cruise", fallback_rung=0)
    back = pickle.loads(pickle.dumps(odd))
    assert back.t.shape == (3,) and back.s.shape == (2,) and back.v[0] == 7
    listed = PlanSnapshot(t0=0.0, t=[0.0, 0.1], s=[1.0, 2.0], l=[0.0, 0.0], x=[1.0, 2.0], y=[0.0, 0.0],
                          yaw=[0.0, 0.0], v=[3.0, 3.0], a=[0.0, 0.0], phase="cruise", fallback_rung=0)
    assert pickle.loads(pickle.dumps(listed)).s == [1.0, 2.0]  # not arrays at all: kept as given


def test_recording_from_a_spool_in_small_windows_equals_the_list(tmp_path, monkeypatch):
    drive = read_drive(write_log(tmp_path / "d.mcap", duration=12.0, red=(60.0, 6.0), parked=150.0))
    res = replay_drive(drive, VEH, ReplayOptions(planner_factory="test_closed_loop:make_double", workers=1))
    a = recording.write_recording(tmp_path / "list.rrd", drive, res.table, res.plans, None, recording_id="x")
    spools = {}
    for name, plans in res.plans.items():
        spools[name] = PlanSpool(tmp_path / f"{name}.pkl")
        for p in plans:
            spools[name].append(p)
    monkeypatch.setattr(recording, "PLAN_WINDOW", 7)  # many windows over 120 ticks
    b = recording.write_recording(tmp_path / "spool.rrd", drive, res.table, spools, None, recording_id="x")
    ta, tb = read_temporal(a), read_temporal(b)  # same rows; only the chunking differs
    assert set(ta) == set(tb) and "/ehmpp/plan/path" in ta and "/baseline/st/qp" in ta
    for ent in ta:
        assert ta[ent].num_rows == tb[ent].num_rows, ent
        # Table.equals compares the contents whatever the chunking; to_pylist() would need pandas
        # for the duration columns (not a dependency)
        assert ta[ent].equals(tb[ent].select(ta[ent].column_names)), ent
    assert read_static(a) == read_static(b)


@pytest.mark.parametrize("workers", [1, 2])
def test_library_replay_streams_plans_to_a_temporary_spool(tmp_path, workers):
    """`replay_drive` (the library path of `run_replay`) keeps plans on disk, not in lists: the
    plans equal the engine's in-memory list, and the temporary folder goes with the result."""
    import gc

    from jobs.replay_job import run_planner
    from replay.sim.results import logged_trace

    drive = read_drive(write_log(tmp_path / "d.mcap", duration=8.0, red=(60.0, 4.0)))
    opts = ReplayOptions(planner_factory="test_closed_loop:make_double", workers=workers)
    res = replay_drive(drive, VEH, opts)
    folders = set()
    for name in ("ehmpp", "baseline"):
        spool = res.plans[name]
        assert isinstance(spool, PlanSpool) and spool.path.is_file()
        assert len(pickle.dumps(spool)) < 4000  # a reference to the file, not the plans
        folders.add(spool.path.parent)
        listed = run_planner(drive, VEH, name, opts, logged_trace(drive))[1]
        assert isinstance(listed, list) and len(listed) == len(spool) == 81  # 8 s at 10 Hz, both ends
        for a, b in zip(listed, spool):
            np.testing.assert_array_equal(a.x, b.x)
            np.testing.assert_array_equal(a.v, b.v)
            assert a.t0 == b.t0 and a.phase == b.phase
    (folder,) = folders
    del res, spool
    gc.collect()
    assert not folder.exists()
    none = replay_drive(drive, VEH, ReplayOptions(planner_factory="test_closed_loop:make_double",
                                                  workers=1, keep_plans="none"))
    assert none.plans == {"ehmpp": [], "baseline": []}


def test_reads_through_blocks_give_every_plan_back(tmp_path, monkeypatch):
    """Plans read through small blocks (`_READ_BLOCK`): in order, backwards, at random, one
    larger than a block, and plans appended after a read (the file grew past the block)."""
    import replay.sim.plan_spool as plan_spool

    monkeypatch.setattr(plan_spool, "_READ_BLOCK", 700)
    sp = PlanSpool(tmp_path / "plans.pkl")
    big = PlanSnapshot(t0=9.0, t=np.arange(400, dtype=np.float32), s=np.zeros(400, np.float32),
                       l=np.zeros(400, np.float32), x=np.zeros(400, np.float32), y=np.zeros(400, np.float32),
                       yaw=np.zeros(400, np.float32), v=np.zeros(400, np.float32), a=np.zeros(400, np.float32),
                       phase="cruise", fallback_rung=0)
    for k in range(30):
        sp.append(big if k == 17 else snap(k))
    want = [9.0 if k == 17 else snap(k).t0 for k in range(30)]
    order = list(range(30)) + list(range(29, -1, -1)) + list(np.random.default_rng(3).permutation(30))
    assert [sp[int(i)].t0 for i in order] == [want[int(i)] for i in order]
    np.testing.assert_array_equal(sp[17].t, big.t)
    sp.append(snap(30))  # the writer reopens and appends; the last block read ends before it
    assert sp[29].t0 == want[29] and sp[30].t0 == pytest.approx(3.0) and len(sp) == 31
