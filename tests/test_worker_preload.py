"""The local pool's fork server (`jobs.backends.local.start_fork_server`, `jobs.worker_preload`):
its made-up scene loads the kernels a replay uses, workers forked from it give the spawned
workers' results bit for bit, and it never outlives the CLI (an early error, a Ctrl-C to the
whole process group while it is still loading)."""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import polars as pl
import pytest

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_logs" / "urban_udds.mcap"
MARK = "EHMPP_TEST_MARK"

# Kernels of the solver's rare unfused retry (the IPM stopped on numerics): loaded when needed.
RARE = {"planner.kernels.pj_ipm.ipm_loop", "planner.kernels.pj_cost.cost_terms_kernel"}

_LOADED = """
import sys
from planner.kernels import _LazyJit

def loaded():
    out = set()
    for name, module in list(sys.modules.items()):
        if name.startswith("planner.kernels."):
            for value in vars(module).values():
                disp = value._compiled if isinstance(value, _LazyJit) else (
                    value if type(value).__name__ == "CPUDispatcher" else None)
                for sig in getattr(disp, "signatures", ()):
                    out.add((disp.py_func.__module__ + "." + disp.py_func.__name__, str(sig)))
    return out
"""


def _run(code: str, **env: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900,
                          env={**os.environ, **env}, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_the_made_up_scene_loads_the_kernels_a_replay_uses():
    code = _LOADED + """
import jobs.worker_preload
before = loaded()
from jobs.replay_job import ReplayOptions, read_log, run_planner
from planner.vehicle import load_vehicle
from replay.sim.results import logged_trace
opts = ReplayOptions(end_s=120.0)
drive = read_log("sample_logs/urban_udds.mcap", opts)
for name in ("ehmpp", "baseline"):
    run_planner(drive, load_vehicle(None), name, opts, logged_trace(drive))
print(len(before))
print(sorted({k for k, _ in loaded() - before}))
"""
    n_before, new = _run(code).strip().splitlines()
    assert int(n_before) >= 25  # the scene went through the planners' stages
    assert set(ast.literal_eval(new)) <= RARE, new  # what the replay loaded on top of it


def _replay(out: Path, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", "replay", str(SAMPLE), "--end", "40", "--no-rrd",
                           "--out", str(out)], capture_output=True, text=True, timeout=900, cwd=ROOT,
                          env={**os.environ, "PYTHONPROFILEIMPORTTIME": "1", **env})


def _planner_imports(stderr: str) -> int:
    return sum(1 for ln in stderr.splitlines() if ln.split("|")[-1].strip() == "planner.pipeline")


def test_forked_workers_give_the_results_of_spawned_ones(tmp_path):
    forked, spawned = _replay(tmp_path / "forked"), _replay(tmp_path / "spawned", EHMPP_FORK_SERVER="0")
    assert forked.returncode == 0, forked.stderr[-3000:]
    assert spawned.returncode == 0, spawned.stderr[-3000:]
    # imported by the server alone, versus by each of the two spawned workers
    assert _planner_imports(forked.stderr) == 1 and _planner_imports(spawned.stderr) == 2
    a = pl.read_parquet(tmp_path / "forked" / "urban_udds" / "results.parquet")
    b = pl.read_parquet(tmp_path / "spawned" / "urban_udds" / "results.parquet")
    timing = [c for c in a.columns if c.endswith("_ms")]
    assert a.height > 300 and a.drop(timing).equals(b.drop(timing))
    ma = json.loads((tmp_path / "forked" / "urban_udds" / "metrics.json").read_text())
    mb = json.loads((tmp_path / "spawned" / "urban_udds" / "metrics.json").read_text())
    assert _untimed(ma["comparison"]) == _untimed(mb["comparison"])
    assert _untimed(ma["drivers"]) == _untimed(mb["drivers"])


def _untimed(value):
    """``value`` without its timings (keys with "_ms" or "wall": the planners' own clocks)."""
    if isinstance(value, dict):
        return {k: _untimed(v) for k, v in value.items() if "_ms" not in k and "wall" not in k}
    return [_untimed(v) for v in value] if isinstance(value, list) else value


def _marked(mark: str) -> list[int]:
    """Live processes whose environment carries ``MARK=mark``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if f"{MARK}={mark}".encode() in (entry / "environ").read_bytes().split(b"\0"):
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


def _fork_servers(mark: str) -> list[int]:
    out = []
    for pid in _marked(mark):
        try:
            if b"multiprocessing.forkserver" in Path(f"/proc/{pid}/cmdline").read_bytes():
                out.append(pid)
        except OSError:
            continue
    return out


def _gone(mark: str, timeout_s: float = 5.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while (left := _marked(mark)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


def test_an_early_error_leaves_no_fork_server(tmp_path):
    """The server is started before the log is checked: after the one-line error no process of
    the run is left. (That `stop_fork_server` at exit also spares the ~1 s of waiting for the
    server to finish loading is a matter of time, not tested.)"""
    mark = uuid.uuid4().hex
    done = subprocess.run([sys.executable, "-m", "ehmpp_cli", "replay", str(tmp_path / "missing.mcap")],
                          capture_output=True, text=True, timeout=300, env={**os.environ, MARK: mark})
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert _gone(mark, 1.0) == []


def _sigint_as_on_a_terminal() -> None:
    """In the child before it runs the CLI: SIGINT neither ignored nor blocked, as in a shell.
    A child inherits both, and in the full suite an earlier test leaves this process ignoring
    SIGINT (the CLI then never sees the Ctrl-C: it ran to the end, exit 0, in the first CI)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def test_ctrl_c_to_the_group_while_the_server_loads(tmp_path):
    """A terminal's Ctrl-C reaches every process of the group, the fork server too while it is
    still loading (before it ignores SIGINT itself): one line, exit 130, no process left."""
    mark = uuid.uuid4().hex
    proc = subprocess.Popen([sys.executable, "-m", "ehmpp_cli", "replay", str(SAMPLE), "--out", str(tmp_path / "o")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, MARK: mark}, preexec_fn=_sigint_as_on_a_terminal)
    deadline = time.monotonic() + 60
    while not _fork_servers(mark) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    assert _fork_servers(mark), "no fork server was started"
    time.sleep(0.2)  # inside its imports
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    # 130, or killed by SIGINT (-2, which a shell shows as 130 too): seen, with spawned workers as
    # well, when the Ctrl-C lands during the CLI's imports, after it printed its line (not mended)
    assert proc.returncode in (130, -signal.SIGINT), err
    lines = [ln for ln in err.strip().splitlines() if ln and not ln.startswith("... ")]
    assert len(lines) == 1 and "interrupted" in lines[0] and "Traceback" not in err, err
    assert _gone(mark) == []
    assert not (tmp_path / "o").exists() or list((tmp_path / "o").rglob("*.parquet")) == []


_FINISH_WITHOUT_SERVER = """
import os, sys
from jobs.backends import local
from multiprocessing import forkserver
import jobs.fleet as fleet
from jobs.fleet import run_batch
from jobs.replay_job import ReplayOptions

assert local.start_fork_server()
pid = forkserver._forkserver._forkserver_pid
seen = []
real = fleet.finish_log

def finish_log(*a, **k):
    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat") as f:
            seen.append(f.read().split()[2] != "Z")  # alive and not a zombie
    except OSError:
        seen.append(False)
    return real(*a, **k)

fleet.finish_log = finish_log
pools = []
real_make = fleet.make_executor

def make_executor(*a, **k):
    pools.append(local.start_method())
    return real_make(*a, **k)

fleet.make_executor = make_executor
fleet.FORKED_MAX_TICKS = float(sys.argv[3])
from pathlib import Path
res = run_batch([Path(sys.argv[1])], Path(sys.argv[2]), ReplayOptions(end_s=3.0), rrd=False, jobs=2)
print([o.status for o in res.outcomes], seen, pools, local.start_method())
"""


@pytest.mark.parametrize("max_ticks, pools", [(1000, ["forkserver"]), (10, ["forkserver", "spawn"])])
def test_a_single_log_is_finished_after_the_fork_server_is_gone(tmp_path, max_ticks, pools):
    """The fork server holds ~150 MiB of PSS: a single log's finish (its peak) runs without it,
    once the planners' workers it forked are done, and a log of more than `FORKED_MAX_TICKS`
    (3 s here: 30) is planned by spawned workers instead; pools made after it spawn."""
    done = subprocess.run([sys.executable, "-c", _FINISH_WITHOUT_SERVER, str(SAMPLE), str(tmp_path / "out"),
                           str(max_ticks)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().splitlines()[-1] == f"['done'] [False] {pools} spawn"
