"""`jobs.figure_writer.FigureWriter`: the figures and report.md of a single-log batch drawn by a
process of its own while the parent writes the recording. Its files are those the parent would
have drawn, byte for byte; its failures come back as one line; it stops when told or when the
parent goes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jobs.figure_writer import FigureWriter, FigureWriterError
from jobs.replay_job import ReplayOptions, run_replay
from metrics.figures import write_figures
from metrics.report import render
from test_closed_loop import write_log

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A short closed-loop replay with both planners (a red signal, a parked car)."""
    log = write_log(tmp_path_factory.mktemp("log") / "d.mcap", duration=20.0, red=(60.0, 8.0), parked=120.0)
    return run_replay(log, ReplayOptions(workers=1))


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.suffix in (".png", ".md")}


def test_the_files_are_those_drawn_here(run, tmp_path):
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    figs = write_figures(run.result.table, run.metrics, run.vehicle, run.run_info, here)
    (here / "report.md").write_text(render(run.metrics, run.run_info, figs, "md", sweep_sentence=None))
    table_path = tmp_path / "results.parquet"
    run.result.table.write_parquet(table_path)
    writer = FigureWriter().start()
    try:
        writer.submit(there, table_path, run.metrics, run.vehicle, run.run_info, None)
        seconds = writer.wait()
    finally:
        writer.close()
    assert seconds > 0
    ours, theirs = _files(here), _files(there)
    assert set(ours) == {*figs, "report.md"} and len(figs) == 3
    assert ours == theirs


def test_a_failure_comes_back_as_one_line(run, tmp_path):
    writer = FigureWriter().start()
    try:
        writer.submit(tmp_path, tmp_path / "missing.parquet", run.metrics, run.vehicle, run.run_info, None)
        with pytest.raises(FigureWriterError) as err:
            writer.wait()
        assert "missing.parquet" in str(err.value) and "\n" not in str(err.value)
        # the process is still there for another request (and is closed below)
        writer.submit(tmp_path, tmp_path / "missing.parquet", run.metrics, run.vehicle, run.run_info, None)
        with pytest.raises(FigureWriterError):
            writer.wait()
    finally:
        writer.close()


def test_a_dead_process_is_reported(run, tmp_path):
    writer = FigureWriter().start()
    try:
        os.kill(writer.pid, signal.SIGKILL)
        time.sleep(0.2)
        with pytest.raises(FigureWriterError, match="died"):
            writer.submit(tmp_path, tmp_path / "t.parquet", run.metrics, run.vehicle, run.run_info, None)
            writer.wait()
    finally:
        writer.close()


def test_wait_without_submit_is_an_error():
    writer = FigureWriter().start()
    try:
        with pytest.raises(FigureWriterError, match="nothing was submitted"):
            writer.wait()
    finally:
        writer.close()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie is not alive
        return f.read().split(")")[-1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
def test_ctrl_c_is_ignored_and_close_ends_it():
    writer = FigureWriter().start()
    pid = writer.pid
    try:
        time.sleep(0.5)
        os.kill(pid, signal.SIGINT)  # Ctrl-C reaches the whole process group: the parent decides
        time.sleep(0.5)
        assert _alive(pid)
    finally:
        t0 = time.monotonic()
        writer.close()
    assert time.monotonic() - t0 < 10
    assert not _alive(pid)


def test_it_exits_when_its_parent_goes(tmp_path):
    """A parent killed outright (no close): the figure process ends on its own."""
    code = ("import sys, time; sys.path.insert(0, %r); from jobs.figure_writer import FigureWriter\n"
            "if __name__ == '__main__':\n"
            "    w = FigureWriter().start(); print(w.pid, flush=True); time.sleep(60)\n") % str(ROOT)
    script = tmp_path / "parent.py"
    script.write_text(code)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        parent.kill()
        parent.wait(timeout=30)
        deadline = time.monotonic() + 30
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(child)
    finally:
        parent.kill()


def test_a_single_log_replay_draws_its_figures_aside(tmp_path):
    """The CLI on one log with a recording: the figures were drawn by the figure process (the
    parent waited for them: ``report_figures_wait_s``), every output is there, and the report
    names the figures."""
    log = write_log(tmp_path / "d.mcap", duration=15.0, red=(60.0, 8.0))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}
    done = subprocess.run([sys.executable, "-m", "ehmpp_cli", "replay", str(log), "--out", str(out)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    folder = out / "d"
    names = {p.name for p in folder.iterdir()}
    assert {"fig_accel_histogram.png", "fig_power_energy.png", "fig_speed.png", "report.md", "replay.rrd",
            "results.parquet", "run.json", "metrics.json"} <= names
    wall = json.loads((folder / "metrics.json").read_text())["health"]["wall_s"]
    assert "report_figures_wait_s" in wall and wall["report_figures_s"] > 0
    assert "fig_speed.png" in (folder / "report.md").read_text()
    no_rrd = subprocess.run([sys.executable, "-m", "ehmpp_cli", "replay", str(log), "--out", str(tmp_path / "o2"),
                             "--no-rrd"], capture_output=True, text=True, env=env, timeout=600)
    assert no_rrd.returncode == 0, no_rrd.stderr[-2000:]
    wall = json.loads((tmp_path / "o2" / "d" / "metrics.json").read_text())["health"]["wall_s"]
    assert "report_figures_wait_s" not in wall  # nothing to overlap with: drawn in the parent


def test_a_dead_figure_process_leaves_the_figures_to_the_parent(run, tmp_path):
    """`write_outputs` with a figure process that died: the parent draws them itself, and every
    output is written."""
    from jobs.replay_job import write_outputs

    writer = FigureWriter().start()
    os.kill(writer.pid, signal.SIGKILL)
    time.sleep(0.2)
    try:
        target = write_outputs(run, tmp_path / "out", rrd=True, figure_writer=writer)
    finally:
        writer.close()
    names = {p.name for p in target.iterdir()}
    assert {"fig_accel_histogram.png", "fig_power_energy.png", "fig_speed.png", "report.md", "replay.rrd"} <= names
    wall = json.loads((target / "metrics.json").read_text())["health"]["wall_s"]
    assert wall["report_figures_s"] > 0 and "report_figures_wait_s" not in wall


def test_the_parent_does_not_import_matplotlib_when_the_figures_are_drawn_aside(run, tmp_path):
    """With a figure process the parent's outputs step never imports matplotlib (~0.8 s): run
    in a fresh interpreter that has only what a single-log batch's parent prefetches."""
    code = (
        "import pickle, sys\n"
        "from jobs.prefetch import METRICS_MODULES, OPTIONAL_MODULES, RECORDING_MODULES\n"
        "for m in METRICS_MODULES + RECORDING_MODULES:\n"
        "    if m not in OPTIONAL_MODULES: __import__(m)  # pandas: not a dependency\n"
        "from jobs.figure_writer import FigureWriter\n"
        "from jobs.replay_job import write_outputs\n"
        "if __name__ == '__main__':\n"
        "    run = pickle.load(open(sys.argv[1], 'rb'))\n"
        "    w = FigureWriter().start()\n"
        "    try:\n"
        "        write_outputs(run, __import__('pathlib').Path(sys.argv[2]), figure_writer=w)\n"
        "    finally:\n"
        "        w.close()\n"
        "    print('matplotlib' in sys.modules)\n"
    )
    script = tmp_path / "parent.py"
    script.write_text(code)
    blob = tmp_path / "run.pkl"
    blob.write_bytes(__import__("pickle").dumps(run))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), str(ROOT / "tests"),
                                                                 os.environ.get("PYTHONPATH", "")) if p)}
    done = subprocess.run([sys.executable, str(script), str(blob), str(tmp_path / "out")], capture_output=True,
                          text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split()[-1] == "False"
    assert (tmp_path / "out" / "fig_speed.png").is_file()
