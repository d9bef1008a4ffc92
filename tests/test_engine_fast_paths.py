"""The replay engine's fast paths build the same objects as the slow ones: instances made as
pickle makes them (`replay.fast_construct`) equal the constructors' (NaN and None fields too),
a plan snapshot comes back from a spool with the same arrays (values, dtype, shape, writable),
the ragged fallback still works, and the SPaT countdown reads what it read before."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import polars as pl
import pytest

from planner.types import Diagnostics, EgoState, FallbackRung, Obstacle, Phase, PlanningRequest, Signal
from replay.fast_construct import instance, instances, require_plain
from replay.logs.drive import SIGNAL_SPAT_SCHEMA, Drive
from replay.sim.closed_loop import _request
from replay.sim.longitudinal import Step, command_from_plan, step
from replay.sim.plan_spool import PlanSpool
from replay.sim.results import PlanSnapshot, compact_diagnostics, snapshot
from planner.vehicle import load_vehicle

VEH = load_vehicle("bolt_2020")
ROWS = ("t", "s", "l", "x", "y", "yaw", "v", "a")


def same_fields(a, b) -> bool:
    """Field by field, NaN equal to NaN (dataclass == says NaN != NaN, as float does)."""
    if type(a) is not type(b) or list(vars(a)) != list(vars(b)):
        return False
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, float) and math.isnan(x):
            if not (isinstance(y, float) and math.isnan(y)):
                return False
        elif type(x) is not type(y) or x != y:
            return False
    return True


# ---------------------------------------------------------------------------------------------
# replay.fast_construct

@pytest.mark.parametrize("cls, args", [
    (Signal, ("sig-1", 12.5, "red", None, 3.25)),
    (Signal, ("sig-2", float("nan"), "green", 0.0, None)),
    (Obstacle, ("7", "vehicle", 1.0, -2.0, 0.5, float("nan"), 4.5, 1.9)),
    (EgoState, (1.0, 2.0, -0.0, 3.0, float("nan"), 0.01)),
    (Step, (0.25, 2.5, -1.0, True)),
])
def test_instance_equals_the_constructor(cls, args):
    want = cls(*args)
    got = instance(cls, dict(zip([f.name for f in dataclasses.fields(cls)], args)))
    assert same_fields(got, want)
    if not any(isinstance(v, float) and math.isnan(v) for v in args):
        assert got == want and hash(got) == hash(want)
    assert instances(cls, [args, args])[1] is not instances(cls, [args])[0]
    assert all(same_fields(o, want) for o in instances(cls, [args, args]))
    if dataclasses.fields(cls) and cls.__dataclass_params__.frozen:
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(got, dataclasses.fields(cls)[0].name, 0)  # still frozen


def test_require_plain_refuses_classes_it_would_bypass():
    @dataclasses.dataclass(frozen=True)
    class Checked:
        x: float

        def __post_init__(self) -> None:
            if self.x < 0:
                raise ValueError("negative")

    @dataclasses.dataclass(frozen=True)
    class Derived:
        x: float
        y: float = dataclasses.field(init=False, default=0.0)

    for cls in (Checked, Derived, int):
        with pytest.raises(TypeError):
            require_plain(cls)
    require_plain(Signal, Obstacle, EgoState, PlanningRequest, PlanSnapshot, Step)


def test_the_engine_request_equals_the_constructed_one():
    obstacles = [Obstacle("1", "vehicle", 1, 2, 3, 4, 5, 6)]
    signals = [Signal("s", 10.0, "red", 1.0, 2.0)]
    got = _request(1.0, 2.0, 0.3, 4.0, -0.5, 0.01, None, obstacles, signals, 12.3, 45.6)
    want = PlanningRequest(ego=EgoState(x=1.0, y=2.0, yaw=0.3, v=4.0, a=-0.5, kappa=0.01), route=None,
                           obstacles=obstacles, signals=signals, t=12.3, s_hint=45.6)
    assert got == want and list(vars(got)) == list(vars(want)) and vars(got.ego) == vars(want.ego)


def test_step_and_command_unchanged():
    # hand-computed: from 10 m/s, command +1 m/s^2 for 0.1 s on the flat
    st = step(10.0, 1.0, 0.1, 0.0, VEH)
    assert st == Step(ds=10.0 * 0.1 + 0.5 * 1.0 * 0.01, v=10.0 + 0.1, a=1.0, limited=False)
    assert step(0.0, -2.0, 0.1, 0.0, VEH) == Step(ds=0.0, v=0.0, a=0.0, limited=False)
    assert step(0.5, -9.0, 0.1, 0.0, VEH) == Step(ds=0.5 * 0.5 * 0.1, v=0.0, a=-5.0, limited=True)
    tau = np.linspace(0.0, 8.0, 81)
    v = 3.0 + 0.37 * tau ** 1.5
    for dt in (0.1, 0.05, 0.333):
        assert command_from_plan(tau, v, 3.1, dt) == (float(np.interp(dt, tau, v)) - 3.1) / dt


# ---------------------------------------------------------------------------------------------
# SPaT countdown (Drive.signals_at)

def spat_drive() -> Drive:
    sig = pl.DataFrame({"t": [0.0, 0.0, 0.0, 2.0], "id": ["a", "b", "c", "a"], "s_m": [10.0, 20.0, 30.0, 10.0],
                        "state": ["red", "green", "yellow", "green"], "min_end_s": [1.5, None, 0.25, 4.0],
                        "likely_end_s": [3.0, None, None, 6.0]}, schema=SIGNAL_SPAT_SCHEMA)
    empty = pl.DataFrame(schema={"t": pl.Float64})
    return Drive(path=None, route=None, ego=empty, obstacles=empty, obstacle_times=np.zeros(0),
                 signals=sig, signal_times=np.array([0.0, 2.0]), start_time_ns=0)


def test_spat_countdown_values():
    d = spat_drive()
    assert d.signals_at(-0.1) == []
    at0 = d.signals_at(0.0)
    assert at0 == [Signal("a", 10.0, "red", 1.5, 3.0), Signal("b", 20.0, "green"), Signal("c", 30.0, "yellow", 0.25)]
    at1 = d.signals_at(1.0)  # counted down from the snapshot at 0, stops at 0
    assert at1 == [Signal("a", 10.0, "red", 0.5, 2.0), Signal("b", 20.0, "green"), Signal("c", 30.0, "yellow", 0.0)]
    assert at1[1] is at0[1]  # no timing: the cached object itself
    assert at1[0].min_end_s == max(1.5 - 1.0, 0.0) and type(at1[0].min_end_s) is float
    with pytest.raises(dataclasses.FrozenInstanceError):
        at1[0].state = "green"
    assert d.signals_at(1.0) == at1 and d.signals_at(0.0) == at0  # the cache is not changed by a countdown
    assert d.signals_at(3.5) == [Signal("a", 10.0, "green", 2.5, 4.5)]


# ---------------------------------------------------------------------------------------------
# PlanSnapshot through a spool

class FakeTraj:
    """What `snapshot` reads of a `planner.types.Trajectory`."""

    def __init__(self, n: int, seed: int, diagnostics: Diagnostics | None, ragged: bool = False) -> None:
        rng = np.random.default_rng(seed)
        self.t = 100.0 + 0.1 * np.arange(n)
        for name in ("s", "l", "x", "y", "yaw", "v", "a"):
            setattr(self, name, rng.normal(size=n) * 50)
        if n > 3:
            self.v[3] = np.nan
        if ragged:
            self.a = self.a[:-2]
        self.phase = Phase.DECELERATE
        self.diagnostics = diagnostics


def rich_diagnostics(seed: int) -> Diagnostics:
    rng = np.random.default_rng(seed)
    return Diagnostics(
        phase=Phase.ACCELERATE, fallback_rung=FallbackRung.RELAXED, fallback_reason="qp relaxed",
        stage_ms={"path_dp": 1.0}, solver={"path": {"status": "ok"}},
        lattice_s=rng.normal(size=7), lattice_l=rng.normal(size=(7, 5)), qp_path_s=rng.normal(size=40),
        qp_path_l=np.arange(40), speed_qp_t=np.linspace(0, 8, 81), speed_limit=np.full(81, np.inf),
        st_obstacles=[{"id": "o1", "decision": "yield", "t": np.linspace(0, 1, 11), "s_lo": np.zeros(11),
                       "s_hi": np.ones(11), "motion": "crossing"}, {"id": "o2", "decision": "ignore"}],
        st_decisions={"o1": "yield", "o2": "ignore"}, targets={"v_opt": 12.0})


def assert_same_snapshot(got: PlanSnapshot, want: PlanSnapshot) -> None:
    assert type(got) is PlanSnapshot and list(vars(got)) == list(vars(want))
    for name in ROWS:
        g, w = getattr(got, name), getattr(want, name)
        assert g.dtype == w.dtype and g.shape == w.shape and np.array_equal(g, w, equal_nan=True)
        assert g.flags.writeable
    for name in ("t0", "phase", "fallback_rung", "fallback_reason", "decisions"):
        assert getattr(got, name) == getattr(want, name) and type(getattr(got, name)) is type(getattr(want, name))
    gd, wd = got.diagnostics, want.diagnostics
    assert (gd is None) == (wd is None)
    if wd is None:
        return
    assert type(gd) is Diagnostics and list(vars(gd)) == list(vars(wd))
    for key, w in vars(wd).items():
        g = getattr(gd, key)
        if key == "st_obstacles":
            assert len(g) == len(w)
            for gr, wr in zip(g, w):
                assert list(gr) == list(wr)
                for k in wr:
                    if isinstance(wr[k], np.ndarray):
                        assert gr[k].dtype == wr[k].dtype and np.array_equal(gr[k], wr[k], equal_nan=True)
                        assert gr[k].flags.writeable
                    else:
                        assert gr[k] == wr[k]
        elif isinstance(w, np.ndarray):
            assert g.dtype == w.dtype and g.shape == w.shape and np.array_equal(g, w, equal_nan=True)
        else:
            assert g == w and type(g) is type(w)


def test_snapshot_equals_the_constructed_one():
    traj = FakeTraj(81, 1, rich_diagnostics(2))
    got = snapshot(traj, 100.0, 1, detail=True)
    tt = np.asarray(traj.t, float)
    want = PlanSnapshot(100.0, *(np.asarray(r, np.float32) for r in (tt - tt[0], traj.s, traj.l, traj.x, traj.y,
                                                                     traj.yaw, traj.v, traj.a)),
                        phase="decelerate", fallback_rung=1, fallback_reason="qp relaxed",
                        decisions={"o1": "yield", "o2": "ignore"}, diagnostics=compact_diagnostics(traj.diagnostics))
    assert_same_snapshot(got, want)


@pytest.mark.parametrize("protocol", [2, 4, pickle.HIGHEST_PROTOCOL])
def test_snapshots_round_trip_through_pickle_exactly(protocol):
    diag = rich_diagnostics(3)
    cases = [snapshot(FakeTraj(81, 4, diag), 5.0, 0, detail=False),
             snapshot(FakeTraj(81, 5, diag), 5.1, 1, detail=True),
             snapshot(FakeTraj(1, 6, None), 5.2, 0, detail=True),
             PlanSnapshot(5.3, *(np.zeros(0, np.float32),) * 8, phase="cruise", fallback_rung=0)]
    odd = snapshot(FakeTraj(20, 7, diag), 5.4, 2, detail=True)
    odd.diagnostics.lattice_l = np.arange(6.0).reshape(2, 3)  # float64: the diagnostics as they are
    cases.append(odd)
    fortran = snapshot(FakeTraj(20, 8, diag), 5.5, 2, detail=True)
    fortran.diagnostics.lattice_l = np.asfortranarray(np.ones((3, 4), np.float32))
    cases.append(fortran)
    for snap in cases:
        back = pickle.loads(pickle.dumps(snap, protocol=protocol))
        assert_same_snapshot(back, snap)
    assert odd.diagnostics.lattice_l.dtype == np.float64
    assert pickle.loads(pickle.dumps(fortran)).diagnostics.lattice_l.flags.f_contiguous


def test_a_ragged_snapshot_round_trips_through_a_spool(tmp_path):
    ragged = snapshot(FakeTraj(30, 9, rich_diagnostics(1), ragged=True), 7.0, 0, detail=True)
    assert ragged.a.size == 28 and ragged.t.size == 30
    by_hand = PlanSnapshot(1.0, *([0.5, 1.5],) * 8, phase="cruise", fallback_rung=0)  # lists, not arrays
    f64 = PlanSnapshot(2.0, *(np.arange(3.0),) * 8, phase="cruise", fallback_rung=0)
    plain = [snapshot(FakeTraj(81, k, rich_diagnostics(k)), 0.1 * k, k % 3, detail=k % 2 == 0) for k in range(6)]
    sp = PlanSpool(tmp_path / "plans.pkl")
    for s in (*plain, ragged, by_hand, f64):
        sp.append(s)
    other = pickle.loads(pickle.dumps(sp))  # another process's view: path and offsets
    back = list(other)
    for got, want in zip(back, plain + [ragged]):
        assert_same_snapshot(got, want)
    assert back[7].t == [0.5, 1.5] and back[7] == by_hand
    assert back[8].t.dtype == np.float64 and np.array_equal(back[8].v, np.arange(3.0))
    assert_same_snapshot(other[3], plain[3])  # random access by offset
    assert_same_snapshot(other[-3], ragged)
    sp.remove()


def reference_signals_at(d: Drive, t: float) -> list[Signal]:
    """What `Drive.signals_at` computed before its fast path: searchsorted, the constructor, max."""
    i = int(np.searchsorted(d.signal_times, t, side="right")) - 1
    if i < 0:
        return []
    t_snap = float(d.signal_times[i])
    sig = d.signals.filter(pl.col("t") == t_snap)
    out = []
    for sid, s_m, state, m, l in sig.select("id", "s_m", "state", "min_end_s", "likely_end_s").iter_rows():
        e = float(t) - t_snap
        if not e <= 0.0:  # as before: a NaN time counts down by NaN
            m = None if m is None else max(float(m) - e, 0.0)
            l = None if l is None else max(float(l) - e, 0.0)
        out.append(Signal(str(sid), s_m, state, m, l))
    return out


@pytest.mark.parametrize("unsorted", [False, True])
def test_spat_countdown_matches_the_reference_on_many_times(unsorted):
    rng = np.random.default_rng(0)
    k = 40
    t = np.repeat(np.arange(k) * 0.7, 3)
    m = rng.uniform(-1.0, 3.0, t.size)
    m[::7] = np.nan  # NaN stays NaN (max(nan, 0.0) is nan)
    m[1::11] = -0.0
    likely = rng.uniform(0.0, 5.0, t.size)
    sig = pl.DataFrame({"t": t, "id": [f"s{i % 3}" for i in range(t.size)], "s_m": np.arange(t.size) * 1.0,
                        "state": ["red", "green", "yellow"] * k, "min_end_s": m, "likely_end_s": likely},
                       schema=SIGNAL_SPAT_SCHEMA, nan_to_null=False)
    sig = sig.with_columns(pl.when(pl.int_range(pl.len()) % 5 == 2).then(None).otherwise(pl.col("likely_end_s"))
                           .alias("likely_end_s"))
    times = np.unique(t)
    if unsorted:  # snapshot times out of order: the numpy search as before, no bisect
        times = times[::-1].copy()
    empty = pl.DataFrame(schema={"t": pl.Float64})
    d = Drive(path=None, route=None, ego=empty, obstacles=empty, obstacle_times=np.zeros(0), signals=sig,
              signal_times=times, start_time_ns=0)
    for q in np.concatenate([[-1.0, 0.0, 27.3, 100.0, np.nan], rng.uniform(-0.5, 30.0, 300)]):
        got, want = d.signals_at(float(q)), reference_signals_at(d, float(q))
        assert len(got) == len(want)
        for g, w in zip(got, want):
            assert same_fields(g, w), (q, g, w)
            for name in ("min_end_s", "likely_end_s"):  # -0.0 and 0.0 told apart
                gv, wv = getattr(g, name), getattr(w, name)
                assert (gv is None) == (wv is None) and (gv is None or math.copysign(1, gv) == math.copysign(1, wv))


def test_obstacles_at_picks_the_snapshot_as_searchsorted_does():
    obs = pl.DataFrame({"t": [0.0, 0.0, 1.0, 3.0], "id": ["a", None, "a", "b"], "kind": ["vehicle"] * 4,
                        "x": [1.0, 2.0, 3.0, 4.0], "y": [0.0] * 4, "yaw": [0.0] * 4, "v": [1.0, 2.0, 3.0, float("nan")],
                        "length": [4.0] * 4, "width": [2.0] * 4})
    empty = pl.DataFrame(schema={"t": pl.Float64})
    d = Drive(path=None, route=None, ego=empty, obstacles=obs, obstacle_times=np.array([0.0, 1.0, 2.0, 3.0]),
              signals=empty, signal_times=np.zeros(0), start_time_ns=0)
    assert d.obstacles_at(-0.01) == [] and d.signals_at(5.0) == []
    assert d.obstacles_at(0.5) == [Obstacle("a", "vehicle", 1.0, 0.0, 0.0, 1.0, 4.0, 2.0),
                                   Obstacle("None", "vehicle", 2.0, 0.0, 0.0, 2.0, 4.0, 2.0)]  # str(None) as before
    assert d.obstacles_at(1.0) == [Obstacle("a", "vehicle", 3.0, 0.0, 0.0, 3.0, 4.0, 2.0)]
    assert d.obstacles_at(2.5) == []  # an empty snapshot: everything is gone
    assert same_fields(d.obstacles_at(99.0)[0], Obstacle("b", "vehicle", 4.0, 0.0, 0.0, float("nan"), 4.0, 2.0))
