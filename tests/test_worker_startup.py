"""What a single-log replay's planner workers start with: they do not re-import the CLI through
the ``ehmpp`` console script (`ehmpp_cli.main._spawned_workers_skip_the_script`), and the local
pool spawns no replacement for a worker that ends after its task once the batch has stopped it
(`jobs.backends.local.LocalExecutor.stop_spawning`)."""

from __future__ import annotations

import multiprocessing as mp
import os
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

import ehmpp_cli.main as cli_main
from jobs.backends.local import LocalExecutor

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_logs" / "urban_udds.mcap"

# What pip writes as the console script (`ehmpp = "ehmpp_cli.main:run"` in pyproject.toml).
CONSOLE_SCRIPT = """import re
import sys
from ehmpp_cli.main import run
if __name__ == '__main__':
    sys.argv[0] = re.sub(r'(-script\\.pyw|\\.exe)?$', '', sys.argv[0])
    sys.exit(run())
"""


def _fake_main(monkeypatch, file: str, **attrs) -> types.ModuleType:
    main = types.ModuleType("__main__")
    main.__file__ = file
    main.__spec__ = None
    for k, v in attrs.items():
        setattr(main, k, v)
    monkeypatch.setitem(sys.modules, "__main__", main)
    return main


def test_the_console_script_is_named_as_a_package_main(monkeypatch):
    main = _fake_main(monkeypatch, "/usr/local/bin/ehmpp", run=cli_main.run)
    cli_main._spawned_workers_skip_the_script()
    assert main.__spec__ is not None and main.__spec__.name == "ehmpp_cli.__main__"


@pytest.mark.parametrize("file, attrs", [
    ("/home/me/my_replays.py", {"run": cli_main.run}),  # a user's script calling run()
    ("/usr/local/bin/ehmpp", {}),  # named ehmpp but not the console script
])
def test_other_main_modules_keep_their_main(monkeypatch, file, attrs):
    main = _fake_main(monkeypatch, file, **attrs)
    cli_main._spawned_workers_skip_the_script()
    assert main.__spec__ is None


def test_a_module_run_by_name_keeps_its_spec(monkeypatch):
    spec = object()
    main = _fake_main(monkeypatch, "/usr/local/bin/ehmpp", run=cli_main.run)
    main.__spec__ = spec
    cli_main._spawned_workers_skip_the_script()
    assert main.__spec__ is spec


def test_replay_workers_do_not_import_the_cli(tmp_path):
    """The ``ehmpp`` script as pip installs it, a 2 s replay: with Python's import profile on
    (inherited by every process), only the parent imports ``ehmpp_cli.main``, and only the fork
    server imports the planner (`jobs.worker_preload`): the two planner workers forked from it
    import neither, and did replay (the outputs are there)."""
    script = tmp_path / "bin" / "ehmpp"
    script.parent.mkdir()
    script.write_text(CONSOLE_SCRIPT)
    env = {**os.environ, "PYTHONPROFILEIMPORTTIME": "1",
           "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, str(script), "replay", str(SAMPLE), "--end", "2", "--no-rrd",
                           "--out", str(out)], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (out / "urban_udds" / "metrics.json").is_file()
    imports = [ln for ln in done.stderr.splitlines() if ln.rstrip().endswith("| ehmpp_cli.main")]
    # each process profiles its own imports; a forked worker has the server's modules already
    planners = [ln for ln in done.stderr.splitlines() if ln.split("|")[-1].strip() == "planner.pipeline"]
    assert len(planners) == 1
    assert len(imports) == 1


def _pid() -> int:
    return os.getpid()


def _children_settle(timeout_s: float = 60.0) -> list:
    """The live child processes once every worker that is going to exit has (or the timeout)."""
    deadline = time.monotonic() + timeout_s
    while True:
        alive = [p for p in mp.active_children() if p.name.startswith("SpawnProcess")]
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.05)


def _replacements(worker_pids: set[int], timeout_s: float) -> list:
    """Live children that are not the given workers, waiting up to ``timeout_s`` for one."""
    deadline = time.monotonic() + timeout_s
    while True:
        others = [p for p in mp.active_children() if p.pid not in worker_pids]
        if others or time.monotonic() > deadline:
            return others
        time.sleep(0.05)


@pytest.mark.parametrize("stop", [True, False])
def test_a_stopped_pool_does_not_replace_its_workers(stop):
    """Two tasks on a fresh two-worker pool, each worker exits after its task: stopped, no
    replacement is spawned (no child is left once the workers are gone); not stopped, the pool
    spawns replacements that wait idle until it shuts down (what `stop_spawning` avoids)."""
    ex = LocalExecutor(2)
    try:
        futures = [ex.submit(_pid), ex.submit(_pid)]
        if stop:
            ex.stop_spawning()
        pids = {f.result(timeout=120) for f in futures}
        assert len(pids) == 2  # one fresh worker per task
        if stop:
            time.sleep(1.0)  # time for the pool to have replaced them, had it been going to
            assert _children_settle(timeout_s=30.0) == []
        else:
            assert _replacements(pids, timeout_s=30.0)
    finally:
        ex.shutdown(wait=True)
    assert _children_settle(timeout_s=60.0) == []


def test_the_console_script_name_is_the_one_pyproject_declares():
    text = (ROOT / "pyproject.toml").read_text()
    assert 'ehmpp = "ehmpp_cli.main:run"' in text
    assert "ehmpp" in cli_main._SCRIPT_STEMS


@pytest.mark.parametrize("kernels_on", [True, False])
def test_the_kernel_warm_up_sets_numba_up_only_with_kernels_on(kernels_on):
    """`planner.kernels.warm_up` (a planner worker's, before it waits for the drive) imports
    numba and runs the cache check; with the kernels off it does nothing, and in either case no
    kernel is compiled or loaded."""
    code = (
        "import sys\n"
        "from planner import kernels\n"
        "from planner.kernels import interp_at\n"
        "kernels.warm_up()\n"
        "print('numba' in sys.modules, kernels._CACHES_CHECKED, interp_at.interp_at._compiled is None)\n"
    )
    env = {**os.environ, "EHMPP_KERNELS": "1" if kernels_on else "0",
           "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ([str(kernels_on)] * 2 + ["True"])
