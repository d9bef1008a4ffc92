"""SPaT timing in format v1 (optional ``min_end_s`` / ``likely_end_s`` of /signals): written,
read back, counted down by `Drive.signals_at`, validated; logs without it unchanged; the sample
logs and make-logs variants carry it from their fixed-time cycles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from replay.logs import format as lf
from replay.logs.reader import read_drive
from replay.logs.spat_timing import spat_entry, time_to_change
from replay.logs.validate import validate_log
from replay.logs.writer import DriveLogWriter

ROOT = Path(__file__).resolve().parents[1]
T0_NS = 1_700_000_000 * 10**9


def _log(path: Path, signals: list[tuple[float, list[dict]]]) -> Path:
    with DriveLogWriter(path, description="spat", vehicle="bolt_2020", start_ns=T0_NS) as w:
        w.write_route([[0, 0], [500, 0]], speed_limits=[{"s_m": 0, "limit_mps": 14}])
        for t, sigs in signals:
            w.write_signals(t, sigs)
        for i in range(60):
            w.write_ego(i * 0.1, x=float(i), y=0.0, yaw=0.0, v=10.0)
    return path


def test_timing_round_trip_and_count_down(tmp_path):
    p = _log(tmp_path / "s.mcap", [
        (0.0, [{"id": "A", "s_m": 200.0, "state": "red", "min_end_s": 4.0, "likely_end_s": 6.5},
               {"id": "B", "s_m": 300.0, "state": "green"}]),
        (4.0, [{"id": "A", "s_m": 200.0, "state": "green", "min_end_s": 30.0, "likely_end_s": 30.0},
               {"id": "B", "s_m": 300.0, "state": "green"}])])
    assert validate_log(p) == []
    d = read_drive(p)
    a0, b0 = d.signals_at(0.0)
    assert (a0.state, a0.min_end_s, a0.likely_end_s) == ("red", 4.0, 6.5)
    assert b0.min_end_s is None and b0.likely_end_s is None  # per signal, optional
    a = d.signals_at(2.5)[0]  # counted down from the snapshot at t = 0
    assert a.min_end_s == pytest.approx(1.5) and a.likely_end_s == pytest.approx(4.0)
    a = d.signals_at(3.99)[0]
    assert a.min_end_s == pytest.approx(0.01) and a.state == "red"
    a = d.signals_at(5.0)[0]
    assert a.state == "green" and a.min_end_s == pytest.approx(29.0)
    assert d.signals["min_end_s"].to_list() == [4.0, None, 30.0, None]


def test_overstayed_state_reads_zero(tmp_path):
    p = _log(tmp_path / "o.mcap", [(0.0, [{"id": "A", "s_m": 200.0, "state": "red", "min_end_s": 1.0,
                                            "likely_end_s": 1.0}])])
    a = read_drive(p).signals_at(5.0)[0]
    assert a.state == "red" and a.min_end_s == 0.0 and a.likely_end_s == 0.0


def test_log_without_timing_reads_as_before(tmp_path):
    p = _log(tmp_path / "n.mcap", [(0.0, [{"id": "A", "s_m": 200.0, "state": "red"}])])
    assert validate_log(p) == []
    a = read_drive(p).signals_at(3.0)[0]
    assert a.min_end_s is None and a.likely_end_s is None and a.state == "red"


def test_validate_names_bad_timing(tmp_path):
    p = _log(tmp_path / "b.mcap", [(0.0, [{"id": "A", "s_m": 200.0, "state": "red", "min_end_s": 5.0,
                                            "likely_end_s": 2.0}])])
    probs = [str(x) for x in validate_log(p)]
    assert len(probs) == 1 and "likely_end_s is before min_end_s" in probs[0] and "/signals" in probs[0]
    assert lf.schema_errors(lf.SIGNALS_JSON_SCHEMA, {"signals": [
        {"id": "A", "s_m": 1.0, "state": "red", "min_end_s": -1.0}]}) == [
        "signals[0].min_end_s: -1.0 is below the minimum 0"]


def test_time_to_change_by_hand():
    states = np.array([[0, 0, 1, 1, 1, 2, 2], [5, 5, 5, 5, 5, 5, 5]])
    left = time_to_change(states, 0.5)
    assert left[0].tolist()[:5] == [1.0, 0.5, 1.5, 1.0, 0.5]
    assert np.isnan(left[0, 5:]).all() and np.isnan(left[1]).all()  # no change within the grid
    assert spat_entry({"id": "x"}, 2.04) == {"id": "x", "min_end_s": 2.0, "likely_end_s": 2.0}
    assert spat_entry({"id": "x"}, float("nan")) == {"id": "x"}


def test_sample_log_timing_matches_its_cycles():
    d = read_drive(ROOT / "sample_logs" / "urban_udds.mcap")
    sig = d.signals
    assert sig["min_end_s"].null_count() == 0 and (sig["min_end_s"] == sig["likely_end_s"]).all()
    for (sid,), part in sig.group_by(["id"]):
        t = part["t"].to_numpy()
        st = part["state"].to_list()
        left = part["min_end_s"].to_numpy()
        changes = [t[i] for i in range(1, len(t)) if st[i] != st[i - 1]]
        for i in range(len(t)):
            nxt = [c for c in changes if c > t[i] + 1e-9]
            if nxt:  # the promised end is the next change in the log, to the 0.1 s grid
                assert left[i] == pytest.approx(nxt[0] - t[i], abs=0.051), (sid, t[i])
            assert left[i] > 0.0


def test_variant_logs_carry_timing(tmp_path):
    from replay.logs.variants import make_variants

    make_variants(ROOT / "sample_logs" / "urban_udds.mcap", tmp_path, 1, 3)
    out = sorted(tmp_path.glob("*.mcap"))
    assert out
    d = read_drive(out[0])
    sig = d.signals
    assert sig.height and sig["min_end_s"].null_count() == 0
    # consistent with the variant's own state changes
    part = sig.filter(sig["id"] == sig["id"][0])
    t, st, left = part["t"].to_numpy(), part["state"].to_list(), part["min_end_s"].to_numpy()
    for i in range(len(t) - 1):
        j = next((k for k in range(i + 1, len(t)) if st[k] != st[i]), None)
        if j is not None:
            assert left[i] == pytest.approx(t[j] - t[i], abs=0.11)
