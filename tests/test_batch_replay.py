"""`ehmpp replay` over folders of logs, as a subprocess: parallel batch, fleet summary, failed
logs, resuming (up to date / --force / refused), one batch per output folder at a time."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from metrics.summary import strip_timing

ROOT = Path(__file__).resolve().parent.parent
LOGS = ROOT / "sample_logs"
WINDOW = ("--start", "195", "--end", "203")


def ehmpp(*args: str, timeout: float = 900) -> subprocess.CompletedProcess:  # hang guard
    env = dict(os.environ, PYTHONHASHSEED="0")
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


def fleet_folder(tmp: Path, names=("urban_udds", "hilly_wltc")) -> Path:
    d = tmp / "fleet"
    d.mkdir()
    for n in names:
        shutil.copy(LOGS / f"{n}.mcap", d / f"{n}.mcap")
    return d


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """Two good logs and one broken one, --jobs 2."""
    tmp = tmp_path_factory.mktemp("batch")
    d = fleet_folder(tmp)
    (d / "broken.mcap").write_bytes(b"this is not an mcap file at all" * 10)
    out = tmp / "out"
    r = ehmpp("replay", str(d), "--out", str(out), "--jobs", "2", "--no-rrd", *WINDOW)
    return d, out, r


def test_bad_log_fails_alone_exit_1_listed_with_its_error(batch):
    d, out, r = batch
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    errs = [ln for ln in r.stderr.splitlines() if ln.startswith("ehmpp: error:")]
    assert len(errs) == 1 and "broken.mcap" in errs[0]
    assert "1 of 3 logs failed" in r.stderr
    for name in ("urban_udds", "hilly_wltc"):
        assert (out / name / "metrics.json").is_file()
    assert not (out / "broken").exists()
    s = json.loads((out / "summary.json").read_text())
    assert [f["log"] for f in s["failed"]] == ["broken"]
    assert s["failed"][0]["error"] == errs[0].removeprefix("ehmpp: error: ")
    assert "broken" in (out / "summary.md").read_text() and "## Failed logs" in (out / "summary.md").read_text()
    t = pl.read_parquet(out / "summary.parquet")
    assert t["log"].to_list() == ["broken", "hilly_wltc", "urban_udds"]  # sorted folder order
    assert t["status"].to_list() == ["failed", "done", "done"]
    assert (out / "fig_fleet_savings.png").stat().st_size > 1000
    assert not (out / ".ehmpp-work").exists()
    # non-terminal progress (a log file: on stdout): one plain line per finished log
    assert sum(1 for ln in r.stdout.splitlines() if ln.startswith("[")) == 3


def test_summary_numbers_come_from_the_per_log_metrics(batch):
    _, out, _ = batch
    s = json.loads((out / "summary.json").read_text())
    rows = {r["log"]: r for r in s["logs"]}
    tot_e = tot_d = 0.0
    for name in ("urban_udds", "hilly_wltc"):
        m = json.loads((out / name / "metrics.json").read_text())
        e, b = m["drivers"]["ehmpp"]["energy"]["net_kwh"], m["drivers"]["baseline"]["energy"]["net_kwh"]
        assert rows[name]["energy_saving_pct"] == pytest.approx(100 * (b - e) / abs(b))
        tot_e += e
        tot_d += m["drivers"]["ehmpp"]["progress"]["distance_m"]
        info = json.loads((out / name / "run.json").read_text())
        assert len(info["hashes"]["log_sha256"]) == 64 and len(info["hashes"]["options_sha256"]) == 64
    assert s["drivers"]["ehmpp"]["wh_per_km"] == pytest.approx(tot_e * 1e6 / tot_d)
    q = s["fleet"]["energy_saving_pct"]
    vals = [rows[n]["energy_saving_pct"] for n in rows]
    assert q["n"] == 2 and q["mean"] == pytest.approx(sum(vals) / 2)
    assert min(vals) - 1e-9 <= q["ci95"][0] <= q["ci95"][1] <= max(vals) + 1e-9


def test_jobs_1_gives_the_same_results_as_jobs_2(batch, tmp_path):
    d, out, _ = batch
    single = tmp_path / "one"
    single.mkdir()
    shutil.copy(d / "urban_udds.mcap", single / "urban_udds.mcap")
    r = ehmpp("replay", str(single), "--out", str(tmp_path / "o"), "--jobs", "1", "--no-rrd", *WINDOW)
    assert r.returncode == 0, r.stderr
    a = json.loads((out / "urban_udds" / "metrics.json").read_text())
    b = json.loads((tmp_path / "o" / "urban_udds" / "metrics.json").read_text())
    a.pop("log"), b.pop("log")
    assert strip_timing(a) == strip_timing(b)


def test_resume_skips_up_to_date_redoes_missing_and_force(tmp_path):
    d = fleet_folder(tmp_path)
    out = tmp_path / "out"
    r = ehmpp("replay", str(d), "--out", str(out), "--jobs", "2", "--no-rrd", *WINDOW)
    assert r.returncode == 0, r.stderr
    mt = {n: (out / n / "metrics.json").stat().st_mtime_ns for n in ("urban_udds", "hilly_wltc")}
    # an interrupted batch: one folder never got written
    shutil.rmtree(out / "hilly_wltc")
    r = ehmpp("replay", str(d), "--out", str(out), "--jobs", "2", "--no-rrd", *WINDOW)
    assert r.returncode == 0, r.stderr
    assert "urban_udds: up to date" in r.stdout  # progress and status: stdout off a terminal
    assert (out / "urban_udds" / "metrics.json").stat().st_mtime_ns == mt["urban_udds"]
    assert (out / "hilly_wltc" / "metrics.json").is_file()
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == {"hilly_wltc": "done", "urban_udds": "up_to_date"} and len(s["logs"]) == 2
    # other options: refused before any work, one line, nothing touched
    r = ehmpp("replay", str(d), "--out", str(out), "--no-rrd", "--start", "195", "--end", "204")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "options changed" in r.stderr and "--force" in r.stderr
    assert (out / "urban_udds" / "metrics.json").stat().st_mtime_ns == mt["urban_udds"]
    # --force redoes an up-to-date log
    r = ehmpp("replay", str(d / "urban_udds.mcap"), "--out", str(out), "--no-rrd", "--force", *WINDOW)
    assert r.returncode == 0, r.stderr
    assert (out / "urban_udds" / "metrics.json").stat().st_mtime_ns != mt["urban_udds"]
    # the log's content changed: not up to date any more
    with open(d / "hilly_wltc.mcap", "ab") as f:
        f.write(b"\0")
    r = ehmpp("replay", str(d / "hilly_wltc.mcap"), "--out", str(out), "--no-rrd", *WINDOW)
    assert r.returncode == 2 and "content changed" in r.stderr and r.stderr.count("\n") == 1


@pytest.mark.parametrize("arg, words", [("nothing_here_*.mcap", "matches no file"),
                                        ("no_such_log.mcap", "log not found")])
def test_inputs_that_name_no_log_are_one_line_user_errors(tmp_path, arg, words):
    r = ehmpp("replay", str(tmp_path / arg), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and words in r.stderr and r.stderr.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_glob_pattern_is_expanded(tmp_path):
    d = fleet_folder(tmp_path, names=("urban_udds",))
    r = ehmpp("replay", str(d / "urban_*.mcap"), "--out", str(tmp_path / "out"), "--no-rrd", "--json",
              "--start", "195", "--end", "199")
    assert r.returncode == 0, r.stderr
    assert [Path(m["log"]).name for m in json.loads(r.stdout)["runs"]] == ["urban_udds.mcap"]
    assert (tmp_path / "out" / "summary.json").is_file()  # a pattern is a fleet, even of one


def test_two_batches_into_one_folder_one_refuses_and_the_other_completes(tmp_path):
    d = fleet_folder(tmp_path)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONHASHSEED="0")
    first = subprocess.Popen([sys.executable, "-m", "ehmpp_cli", "replay", str(d), "--out", str(out),
                              "--jobs", "1", "--no-rrd", *WINDOW], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=env)
    try:
        # the first batch prints this once it holds the folder's lock and starts replaying
        assert first.stdout.readline().startswith("replaying 2 of 2 logs")
        r = ehmpp("replay", str(d), "--out", str(out), "--jobs", "1", "--no-rrd", *WINDOW)
        assert r.returncode == 2 and "another replay is writing" in r.stderr and r.stderr.count("\n") == 1
        _, err = first.communicate(timeout=900)
        assert first.returncode == 0, err
    finally:
        if first.poll() is None:
            first.kill()
    for name in ("urban_udds", "hilly_wltc"):
        assert json.loads((out / name / "metrics.json").read_text())["drivers"]


def test_interrupted_batch_leaves_only_complete_folders_and_resumes(tmp_path):
    d = fleet_folder(tmp_path, names=("urban_udds", "hilly_wltc", "highway_hwfet"))
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONHASHSEED="0")
    cmd = [sys.executable, "-m", "ehmpp_cli", "replay", str(d), "--out", str(out), "--jobs", "1",
           "--no-rrd", *WINDOW]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         start_new_session=True)
    deadline = time.monotonic() + 240
    while not (out / "highway_hwfet" / "metrics.json").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    os.killpg(p.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
    p.communicate(timeout=900)
    assert p.returncode != 0 or (out / "urban_udds").exists()
    done = sorted(x.name for x in out.iterdir() if x.is_dir() and not x.name.startswith("."))
    for name in done:  # whatever is there is whole
        assert json.loads((out / name / "metrics.json").read_text())["drivers"]
    assert "highway_hwfet" in done
    r = ehmpp("replay", str(d), "--out", str(out), "--jobs", "1", "--no-rrd", *WINDOW)
    assert r.returncode == 0, r.stderr
    for name in done:
        assert f"{name}: up to date" in r.stdout
    assert not [x for x in out.iterdir() if x.name.endswith(".tmp")]


@pytest.mark.parametrize("args, words", [(["--backend", "nope"], "unknown backend"),
                                         (["--ray-address", "auto"], "only applies with --backend ray"),
                                         (["--jobs", "0"], "--jobs")])
def test_bad_batch_options_are_one_line_user_errors(tmp_path, args, words):
    r = ehmpp("replay", str(LOGS / "urban_udds.mcap"), "--out", str(tmp_path / "out"), *args)
    assert r.returncode == 2 and words in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not (tmp_path / "out" / "urban_udds").exists()


def test_progress_plain_lines_heartbeat_and_terminal_bar():
    import io

    from ehmpp_cli.cmd_replay import BatchProgress
    from jobs.tasks import LogOutcome

    plain = io.StringIO()
    p = BatchProgress(stream=plain, tty=False)
    p.start(3, 2, ["a"])
    p.HEARTBEAT_S = 0.0  # a heartbeat on every tick (30 s in use)
    p.tick(1, 3, 0.5)
    m = {"drivers": {"ehmpp": {"energy": {"wh_per_km": 100.0}, "progress": {"duration_s": 60.0}}}}
    p.log_done(LogOutcome("b.mcap", "b", "done", metrics=m, wall_s=12.0), 2, 3)
    p.log_done(LogOutcome("c.mcap", "c", "failed", error="c.mcap: not an MCAP file"), 3, 3)
    p.close()
    lines = plain.getvalue().splitlines()
    assert lines[0].startswith("a: up to date") and lines[1] == "replaying 2 of 3 logs"
    assert lines[2].startswith("... 1/3 logs done, 50% of the work") and "ETA" in lines[2]
    assert lines[3] == "[2/3] b: done in 12 s (ehmpp 100.0 Wh/km in 60 s)"
    assert lines[4] == "[3/3] c: FAILED: c.mcap: not an MCAP file"
    assert "\r" not in plain.getvalue()
    term = io.StringIO()
    p = BatchProgress(stream=term, tty=True)
    p.start(4, 4, [])
    p.last = 0.0
    p.tick(1, 4, 0.25)
    p.close()
    assert "\rlogs 1/4" in term.getvalue().replace("\033[K", "") and "ETA" in term.getvalue()


def test_summary_takes_the_time_matched_saving_of_a_sweep_in_the_log_folder(tmp_path):
    """`ehmpp sweep` of one log into OUT, then a batch replay into OUT: that log's row carries
    the sweep's saving at equal trip time (sign: positive = EHMPP used less), the other none.
    The logs: 60 s on a straight 90 km/h road (launch to 60 km/h in 15 s, cruise), so every
    cruise setting reaches the destination and EHMPP's curve spans the baseline's trip time."""
    d = tmp_path / "fleet"
    d.mkdir()
    t = np.arange(0.0, 60.01, 1.0)
    np.savetxt(d / "trace.csv", np.column_stack([t, np.minimum(t / 15.0, 1.0) * 60 / 3.6]), delimiter=",",
               header="time_s,speed_mps", comments="", fmt="%.4f")
    r = ehmpp("convert", str(d / "trace.csv"), str(d / "flat.mcap"), "--speed-limit", "90", "--no-infer-stops")
    assert r.returncode == 0, r.stderr
    (d / "trace.csv").unlink()
    shutil.copy(d / "flat.mcap", d / "other.mcap")
    out = tmp_path / "out"
    r = ehmpp("sweep", str(d / "flat.mcap"), "--out", str(out), "--cruise", "65,limit", "--jobs", "2")
    assert r.returncode == 0, r.stderr
    sweep = json.loads((out / "flat" / "sweep" / "sweep.json").read_text())
    # EHMPP's gentler launch makes it slower than the baseline at every setting here, so the
    # match is the other way round: the baseline's curve at EHMPP's default trip time
    tm = next((x for x in (sweep["time_matched"], sweep["time_matched_ehmpp_default"])
               if x["saving_pct"] is not None), None)
    assert tm is not None, (sweep["time_matched"]["reason"], sweep["time_matched_ehmpp_default"]["reason"])
    r = ehmpp("replay", str(d), "--out", str(out), "--jobs", "2", "--no-rrd")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    rows = {row["log"]: row for row in s["logs"]}
    assert rows["flat"]["time_matched_saving_pct"] == pytest.approx(-tm["saving_pct"])
    assert rows["flat"]["time_matched_trip_time_s"] == pytest.approx(tm["trip_time_s"])
    sign = 1.0 if tm["reference"].startswith("baseline") else -1.0  # offsets: curve minus reference
    assert rows["flat"]["time_matched_trip_delta_s"] == pytest.approx(sign * (tm.get("time_offset_s") or 0.0))
    assert rows["flat"]["time_matched_reference"] == tm["reference"]
    assert rows["other"]["time_matched_saving_pct"] is None  # no sweep in its folder
    assert s["fleet"]["time_matched_saving_pct"]["n"] == 1
    assert "Saving at equal trip time" in (out / "summary.md").read_text()
    t = pl.read_parquet(out / "summary.parquet")
    assert t.filter(pl.col("log") == "flat")["time_matched_saving_pct"][0] == pytest.approx(-tm["saving_pct"])


def test_library_replay_from_a_script_without_main_guard_fails_fast(tmp_path):
    """A script calling `run_replay` at module level (no ``if __name__ == "__main__":``) makes
    the spawned planner processes re-run it and die at start-up. The parent must report that
    in one error naming the fix, not block for ever handing them the drive (spawn writes process
    arguments into a pipe the parent itself still holds open)."""
    script = tmp_path / "no_guard.py"
    script.write_text(
        "from pathlib import Path\n"
        "from jobs.replay_job import ReplayOptions, run_replay\n"
        f"run_replay(Path({str(LOGS / 'urban_udds.mcap')!r}), ReplayOptions(start_s=195, end_s=200, workers=2))\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode != 0
    assert "planner worker" in r.stderr and "died" in r.stderr and "__main__" in r.stderr
