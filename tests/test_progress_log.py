"""Progress a log file can show (issue 15 item 11): with stdout piped, `replay`, `sweep` and
`oracle` print plain progress lines (ticks done / total per running driver, at least every
heartbeat; one line per output stage); worker processes report through small files, rate-limited."""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

from conftest import ROOT

LOG = ROOT / "sample_logs" / "urban_udds.mcap"


def ehmpp(*args: str, every: float = 0.5) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), EHMPP_PROGRESS_EVERY_S=str(every),
               MPLCONFIGDIR=os.environ.get("MPLCONFIGDIR", "/tmp/mpl-ehmpp"))
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True,
                          timeout=900, env=env)


TICKS = re.compile(r"(\w+(?:@[\w.]+)?) (\d+)/(\d+) ticks \((\d+)% of the drive\)")


def progress_lines(text: str) -> list[dict[str, tuple[int, int]]]:
    out = []
    for ln in text.splitlines():
        if ln.startswith("progress: "):
            out.append({m[0]: (int(m[1]), int(m[2])) for m in TICKS.findall(ln)})
    return out


def test_task_progress_is_rate_limited_and_atomic(tmp_path: Path) -> None:
    from jobs.task_progress import WRITE_EVERY_S, TaskProgress, read_task

    now = [0.0]
    path = tmp_path / "progress-ehmpp.json"
    tp = TaskProgress(path, clock=lambda: now[0])
    writes = []
    orig = tp._write

    def counting() -> None:
        writes.append(now[0])
        orig()
    tp._write = counting  # type: ignore[method-assign]
    for k in range(1, 1001):  # 1000 ticks in 2 s of wall time
        now[0] = k * 0.002
        tp.ticks(k, 1000, k / 1000)
    assert len(writes) <= 2 / WRITE_EVERY_S + 2 and writes[-1] == 2.0  # the last tick always
    assert read_task(path) == {"done": 1000, "total": 1000, "fraction": 1.0, "stage": None, "stages": [],
                               "label": None}
    tp.stage("writing replay.rrd")
    assert read_task(path)["stages"] == ["writing replay.rrd"]
    assert [p.name for p in tmp_path.iterdir()] == ["progress-ehmpp.json"]  # no temporaries left
    assert read_task(tmp_path / "missing.json") is None


def test_plain_display_heartbeat_and_every_stage() -> None:
    from jobs.progress import TaskDisplay

    now = [0.0]
    buf = io.StringIO()
    d = TaskDisplay(buf, tty=False, every_s=15.0, clock=lambda: now[0])
    for k in range(0, 1001, 10):  # one poll per second, 100 s of replay
        now[0] = k / 10
        d.show({"log": {"ehmpp": {"done": k, "total": 1000, "fraction": k / 1000},
                        "baseline": {"done": min(k * 2, 1000), "total": 1000, "fraction": min(k / 500, 1.0)}}})
    d.show({"log": {"finish": {"stage": "writing replay.rrd", "stages": ["computing metrics", "writing replay.rrd"]}}})
    lines = buf.getvalue().splitlines()
    prog = [ln for ln in lines if ln.startswith("progress: ")]
    times = [float(re.search(r", (\d+) s$", ln)[1]) for ln in prog]
    assert max(b - a for a, b in zip(times, times[1:])) <= 15.0 and times[-1] == 100.0
    assert any("baseline 1000/1000 ticks (100% of the drive)" in ln for ln in prog)  # a line when one ends
    assert lines[-2:] == ["log: computing metrics (100 s)", "log: writing replay.rrd (100 s)"]


def test_replay_piped_prints_ticks_and_stages(tmp_path: Path) -> None:
    r = ehmpp("replay", str(LOG), "--out", str(tmp_path / "out"), "--end", "20")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    prog = progress_lines(r.stdout)
    assert prog, r.stdout
    for drv in ("ehmpp", "baseline"):
        seen = [p[drv] for p in prog if drv in p]
        assert seen and seen[-1][0] == seen[-1][1] == 200, seen  # ticks done / total up to the end
        assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))
    stages = [ln.split(": ", 1)[1].rsplit(" (", 1)[0] for ln in lines if ln.startswith("urban_udds: ")]
    assert stages == ["assembling the results table", "computing metrics", "writing results.parquet and run.json",
                      "writing figures and report.md", "writing replay.rrd"], stages
    # the progress comes before the result, nothing on stderr
    assert lines.index(next(ln for ln in lines if ln.startswith("outputs: "))) > lines.index(
        next(ln for ln in lines if ln.startswith("urban_udds: writing replay.rrd")))
    assert r.stderr.strip() == ""
    assert not (tmp_path / "out" / ".ehmpp-work").exists()


def test_replay_json_keeps_stdout_for_data(tmp_path: Path) -> None:
    r = ehmpp("replay", str(LOG), "--out", str(tmp_path / "out"), "--end", "5", "--no-rrd", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["drivers"]["ehmpp"]
    assert progress_lines(r.stderr) and "urban_udds: computing metrics" in r.stderr


def test_sweep_piped_prints_runs_and_ticks(tmp_path: Path) -> None:
    # 600 ticks a run (>= 0.6 s even on a fast machine) against a 0.05 s heartbeat: each run is
    # seen ticking; with 100 ticks and 0.3 s a quiet CI machine finished both runs unseen.
    r = ehmpp("sweep", str(LOG), "--out", str(tmp_path / "out"), "--end", "60", "--cruise", "40",
              "--planners", "ehmpp", "--jobs", "2", every=0.05)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "sweeping urban_udds.mcap"
    runs = [ln for ln in lines if re.match(r"\[\d/2\] ehmpp@", ln)]
    assert len(runs) == 2, r.stdout
    labels = set().union(*progress_lines(r.stdout))
    assert labels and labels <= {"ehmpp@40", "ehmpp@v_opt"}, r.stdout
    assert any(ln.startswith("urban_udds: writing sweep/") for ln in lines)


def test_oracle_piped_prints_its_passes(tmp_path: Path) -> None:
    r = ehmpp("oracle", str(LOG), "--end", "30", every=0.1)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "oracle: reading urban_udds.mcap" and lines[1].startswith("oracle: solving: ")
    passes = set().union(*progress_lines(r.stdout))
    assert {"coarse", "fine"} <= passes, r.stdout
    assert any(ln.startswith("oracle on ") for ln in lines)
