"""Bad configs, unusable output locations, concurrent runs, several logs, CLI polish: every one
a clean early error (exit 2, one line naming the file or key, no traceback), run as the user
runs it (a subprocess)."""

from __future__ import annotations

import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from planner.errors import UserError
from conftest import ROOT

LOG = ROOT / "sample_logs" / "urban_udds.mcap"
SHORT = ["--end", "4", "--no-rrd"]


def unprivileged() -> list[str]:
    """A command prefix that makes file permissions bite: root ignores a chmod 555 folder unless
    it gives up CAP_DAC_OVERRIDE (setpriv); others need nothing."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: cannot make a folder read-only")
    return ["setpriv", "--bounding-set=-dac_override,-dac_read_search", "--"]


def ehmpp(*args: str, prefix: list[str] | None = None, cwd: Path | None = None,
          timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLCONFIGDIR=os.environ.get("MPLCONFIGDIR", "/tmp/mpl-ehmpp"))
    return subprocess.run([*(prefix or []), sys.executable, "-m", "ehmpp_cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=env, cwd=cwd)


def one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """Assert exit 2 with exactly one stderr line that holds every needle; return the line."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1, proc.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


# ---------------------------------------------------------------------------------------------
# 1. errors cross process boundaries; configs are checked in the parent before any work

def test_user_error_survives_pickling() -> None:
    err = UserError("c.toml", "unknown config key 'horizon'", topic="/ego/state", index=3)
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is UserError
    assert back.one_line() == err.one_line() == str(back)
    assert (back.source, back.topic, back.index, back.exit_code) == ("c.toml", "/ego/state", 3, 2)


@pytest.mark.parametrize("text,needle", [
    ("horizon = 8\n", "unknown config key 'horizon'"),
    ('qp_solver = "nosuchsolver"\n', "'qp_solver'"),
    ("[qp_weights.cruise]\nw_ref = -1.0\n", "'qp_weights.cruise.w_ref' must be >= 0"),
    ("[safety]\nmin_gap_m = nan\n", "'safety.min_gap_m' must be a finite number"),
    ("horizon_s = inf\n", "'horizon_s' must be a finite number"),
    ("dt_s = 0\n", "'dt_s' must be > 0"),
    ("[st_grid]\na_min_mps2 = 1.0\n", "'st_grid.a_min_mps2' must be < 0"),
    ('name = "bogus"\n', "'name' = 'bogus' is not a planner"),
    ("[path]\nn_levels = 0\n", "'path.n_levels' must be > 0"),
    ("[skip]\nenabled = 1\n", "'skip.enabled' must be true/false"),
    ("horizon_s = \n", "invalid TOML"),
])
def test_bad_config_is_one_line_with_parallel_workers(tmp_path: Path, text: str, needle: str) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    proc = ehmpp("replay", str(LOG), "--config", str(cfg), "--workers", "2", "--out", str(out), *SHORT)
    one_line_error(proc, str(cfg), needle)
    assert not out.exists()  # failed before any work: not even the output root was made


def test_config_for_a_planner_not_run_is_an_error(tmp_path: Path) -> None:
    cfg = tmp_path / "base.toml"
    cfg.write_text('name = "baseline"\nhorizon_s = 6.0\n')
    proc = ehmpp("replay", str(LOG), "--config", str(cfg), "--planners", "ehmpp", "--out",
                 str(tmp_path / "out"), *SHORT)
    one_line_error(proc, str(cfg), "'baseline', which is not being run")


def test_config_directory_and_empty_config(tmp_path: Path) -> None:
    one_line_error(ehmpp("replay", str(LOG), "--config", str(tmp_path), "--out", str(tmp_path / "o"), *SHORT),
                   str(tmp_path), "is a directory")
    empty = tmp_path / "empty.toml"
    empty.write_text("")  # an empty config is the defaults: valid
    from planner.config import ehmpp_config, load_config
    assert load_config(empty) == ehmpp_config()


# ---------------------------------------------------------------------------------------------
# 3. / 7. output locations checked before any replay work

def test_out_is_a_file(tmp_path: Path) -> None:
    f = tmp_path / "afile"
    f.write_text("x")
    one_line_error(ehmpp("replay", str(LOG), "--out", str(f), *SHORT), str(f), "is a file")
    one_line_error(ehmpp("replay", str(LOG), "--out", str(f / "sub"), *SHORT), "is a file")
    assert f.read_text() == "x"


def test_read_only_out_and_rrd(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        pre = unprivileged()
        one_line_error(ehmpp("replay", str(LOG), "--out", str(ro), *SHORT, prefix=pre), str(ro), "not writable")
        one_line_error(ehmpp("replay", str(LOG), "--out", str(ro / "new"), *SHORT, prefix=pre),
                       str(ro / "new"), "cannot create the output folder")
        one_line_error(ehmpp("replay", str(LOG), "--out", str(tmp_path / "o"), "--end", "4",
                             "--rrd", str(ro / "x.rrd"), prefix=pre), str(ro), "not writable")
    finally:
        ro.chmod(0o755)
    assert list(ro.iterdir()) == []
    assert not (tmp_path / "o").exists()
    one_line_error(ehmpp("replay", str(LOG), "--out", str(tmp_path / "o"), "--end", "4", "--rrd", str(tmp_path)),
                   str(tmp_path), "--rrd is a folder")


def test_log_folder_is_a_file_then_force_replaces_it_cleanly(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "urban_udds").write_text("not a folder")
    one_line_error(ehmpp("replay", str(LOG), "--out", str(out), *SHORT), str(out / "urban_udds"),
                   "is a file, not an output folder")
    proc = ehmpp("replay", str(LOG), "--out", str(out), "--force", *SHORT)
    assert proc.returncode == 0, proc.stderr
    assert (out / "urban_udds" / "metrics.json").is_file()
    assert sorted(p.name for p in out.iterdir()) == ["urban_udds"]  # no .urban_udds.old, no lock


def test_report_on_read_only_folder_and_not_a_replay_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert ehmpp("replay", str(LOG), "--out", str(out), *SHORT).returncode == 0
    folder = out / "urban_udds"
    before = (folder / "report.md").read_bytes()
    folder.chmod(0o555)
    try:
        proc = ehmpp("report", str(folder), "--format", "html", prefix=unprivileged())
    finally:
        folder.chmod(0o755)
    one_line_error(proc, str(folder), "not writable")
    assert (folder / "report.md").read_bytes() == before and not (folder / "report.html").exists()
    one_line_error(ehmpp("report", str(tmp_path)), str(tmp_path), "missing")
    one_line_error(ehmpp("report", str(folder / "metrics.json")), "not a folder")


# ---------------------------------------------------------------------------------------------
# 4. / 6. one writer per output folder; stale temporaries of earlier runs cleared

def test_second_writer_of_the_same_folder_fails_at_once(tmp_path: Path) -> None:
    from jobs.output_lock import output_lock

    out = tmp_path / "out"
    out.mkdir()
    with output_lock(out / "urban_udds"):
        proc = ehmpp("replay", str(LOG), "--out", str(out), *SHORT)
    one_line_error(proc, f"another replay is writing {out / 'urban_udds'}; wait or use another --out")
    assert list(out.iterdir()) == []  # the lock file is gone with its holder


def test_lock_is_exclusive_and_released() -> None:
    import tempfile

    from jobs.output_lock import lock_path, output_lock

    with tempfile.TemporaryDirectory() as d:
        target = Path(d) / "log"
        with output_lock(target):
            assert lock_path(target).exists()
            with pytest.raises(UserError, match="another replay is writing"):
                with output_lock(target):
                    pass
        assert not lock_path(target).exists()
        with output_lock(target):  # free again
            pass


def test_stale_temporaries_of_an_interrupted_run_are_cleared(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    stale = out / ".urban_udds.k3j_x9zq.tmp"
    stale.mkdir()
    (stale / "results.parquet").write_text("half")
    (out / ".urban_udds.old").mkdir()
    other = out / ".urban_udds.2.abcdefgh.tmp"  # another log's ("urban_udds.2") temporary: kept
    other.mkdir()
    proc = ehmpp("replay", str(LOG), "--out", str(out), *SHORT)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == [".urban_udds.2.abcdefgh.tmp", "urban_udds"]


# ---------------------------------------------------------------------------------------------
# 8. every log checked before the first is replayed

def test_every_log_is_checked_before_any_replay(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    out = tmp_path / "out"
    for bad, needle in ((tmp_path / "missing.mcap", "not found"), (empty, "empty file"),
                        (text, "not an MCAP file")):
        proc = ehmpp("replay", str(LOG), str(bad), "--out", str(out), *SHORT)
        one_line_error(proc, str(bad), needle)
        assert not out.exists()


def test_flag_given_a_value_is_explained(tmp_path: Path) -> None:
    proc = ehmpp("replay", "--force", "true", "--out", str(tmp_path / "o"), *SHORT)
    one_line_error(proc, "true", "write --force, not --force true")


# ---------------------------------------------------------------------------------------------
# 10. CLI polish

def test_version_and_debug_anywhere() -> None:
    proc = ehmpp("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("ehmpp ") and proc.stdout.split()[1][0].isdigit()
    missing = "/nonexistent/x.mcap"
    plain = ehmpp("info", missing)
    one_line_error(plain, missing, "no such file")
    for args in (("--debug", "info", missing), ("info", missing, "--debug")):
        proc = ehmpp(*args)
        assert proc.returncode == 2 and "Traceback" in proc.stderr, proc.stderr
        assert proc.stderr.strip().splitlines()[-1] == plain.stderr.strip()


def test_help_shows_plain_flags_and_capital_arguments() -> None:
    helps = {c: ehmpp(c, "-h").stdout for c in ("replay", "info", "validate", "report", "convert", "view")}
    assert all("<bool>" not in h for h in helps.values()), [c for c, h in helps.items() if "<bool>" in h]
    assert "[LOG]..." in helps["replay"] and "LOG" in helps["info"] and "LOG" in helps["validate"]
    assert "DIR" in helps["report"] and "DIR" in helps["view"]


def test_usage_errors_are_one_line() -> None:
    one_line_error(ehmpp("replay", "--bogus"), "--bogus")
    one_line_error(ehmpp("replay", "--hz", "abc"), "--hz")
    one_line_error(ehmpp("info"), "LOG")


# ---------------------------------------------------------------------------------------------
# 11. progress a log file can show; 6. SIGTERM

def test_plain_progress_lines_by_the_clock() -> None:
    import io

    from jobs.progress import PlainProgress

    now = [0.0]
    buf = io.StringIO()
    pr = PlainProgress(buf, every_s=15.0, clock=lambda: now[0])
    pr.log(Path("a.mcap"), 1, 2)
    for k in range(1, 1001):  # one tick every 0.1 s: 100 s of replay
        now[0] = k * 0.1
        pr.update("ehmpp", k, 1000, k / 1000)
    pr.stage("writing replay.rrd")
    lines = buf.getvalue().splitlines()
    assert lines[0] == "replaying a.mcap (1/2)"
    prog = [ln for ln in lines if ln.startswith("progress: ")]
    assert prog[0].startswith("progress: ehmpp 1/1000 ticks")
    assert prog[-1].startswith("progress: ehmpp 1000/1000 ticks (100% of the drive)")
    assert 100 / 15 <= len(prog) <= 100 / 15 + 3  # about one line per 15 s, never 30 s apart
    assert lines[-1].startswith("  writing replay.rrd (100 s")


def test_bar_shows_share_of_drive_and_stage() -> None:
    import io

    from jobs.progress import BarProgress

    buf = io.StringIO()
    bar = BarProgress(buf, clock=lambda: 1.0)
    bar.update("ehmpp", 10, 100, 0.72)  # 10% of the log time, 72% of the route
    bar.stage("writing replay.rrd")
    bar.close()
    text = buf.getvalue()
    assert "ehmpp [" + "#" * 14 + " " * 6 + "]  72.0%" in text and "writing replay.rrd" in text
    assert text.endswith("\n")


def test_sigterm_mid_replay_keeps_the_earlier_output_and_leaves_nothing_hidden(tmp_path: Path) -> None:
    import signal

    out = tmp_path / "out"
    assert ehmpp("replay", str(LOG), "--out", str(out), *SHORT).returncode == 0
    good = (out / "urban_udds" / "metrics.json").read_bytes()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "ehmpp_cli", "replay", str(LOG), "--out", str(out),
                             "--force", "--end", "600"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    import time

    deadline = time.monotonic() + 240
    while not (out / ".ehmpp-work").exists() and time.monotonic() < deadline:  # planners started
        time.sleep(0.2)
    time.sleep(2.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "terminated" in lines[0], err
    assert sorted(p.name for p in out.iterdir()) == ["urban_udds"]
    assert (out / "urban_udds" / "metrics.json").read_bytes() == good


# ---------------------------------------------------------------------------------------------
# 9. one rule for a log without the "ehmpp" metadata record

def test_log_without_metadata_record_is_third_party_for_validate_and_replay(tmp_path: Path) -> None:
    from conftest import good_messages, write_raw_log

    log = write_raw_log(tmp_path / "nometa.mcap", good_messages(n=40), metadata=None)
    val = ehmpp("validate", str(log))
    assert val.returncode == 0, val.stdout + val.stderr
    assert "valid (no 'ehmpp' metadata record: checked as a third-party log" in val.stdout
    rep = ehmpp("replay", str(log), "--out", str(tmp_path / "o"), "--no-rrd", "--json")
    assert rep.returncode == 0, rep.stderr


def test_convert_and_info_keep_lines_short_and_json_has_everything(tmp_path: Path) -> None:
    import json

    out = tmp_path / "udds.mcap"
    conv = ehmpp("convert", str(ROOT / "data" / "drive_cycles" / "udds.csv"), str(out))
    assert conv.returncode == 0, conv.stderr
    assert max(len(ln) for ln in conv.stdout.splitlines() if "inferred: " in ln) <= 120, conv.stdout
    assert "more inferred items (ehmpp info" in conv.stdout and len(conv.stdout.splitlines()) <= 8
    info = ehmpp("info", str(out))
    assert info.returncode == 0, info.stderr
    body = [ln for ln in info.stdout.splitlines()[1:]]  # the first line is the (long, temporary) path
    assert max(len(ln) for ln in body) <= 250, max(body, key=len)
    full = json.loads(ehmpp("info", str(out), "--json").stdout)
    assert len(full["inferred"]) == 17 and "--json lists them all" in info.stdout
