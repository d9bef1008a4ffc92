"""Ctrl-C during a replay: exit 130, one line on stderr, nothing half-written left behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def test_sigint_mid_replay_leaves_no_output(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ehmpp_cli", "replay", "--out", str(out), "--end", "600"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # imports + log read + some replay ticks: 6 s on an idle 2-core machine, longer when it is
    # shared (a SIGINT during the imports ends Python before the CLI's handler is installed)
    time.sleep(6.0 * max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1)))
    assert proc.poll() is None, "replay finished before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=900)
    assert proc.returncode == 130
    # progress heartbeats ("... 0/1 logs done", every 30 s off a terminal) are not errors
    lines = [ln for ln in err.strip().splitlines() if ln and not ln.startswith("... ")]
    assert len(lines) == 1 and "interrupted" in lines[0], err
    assert "Traceback" not in err
    leftovers = list(out.rglob("*")) if out.exists() else []
    assert leftovers == []
