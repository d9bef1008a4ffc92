"""`ehmpp view`: open a replay's Rerun recording (replay.rrd) in the Rerun viewer, or, on a
machine without a display, say how to open it."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Mapping, Optional

import typer

from planner.errors import UserError

RRD_NAME = "replay.rrd"


def find_recording(target: Path, rrd: Path | None = None) -> Path:
    """The recording to open for ``ehmpp view TARGET [--rrd FILE]``.

    TARGET may be the .rrd file itself, a log's output folder (TARGET/replay.rrd) or the output
    root of a single-log replay (TARGET/<log name>/replay.rrd). ``rrd`` names the file instead
    (as given, or relative to TARGET when TARGET is a folder). UserError when nothing is there.
    """
    if rrd is not None:
        cand = rrd if rrd.is_absolute() or rrd.exists() or not target.is_dir() else target / rrd
        if not cand.is_file():
            raise UserError(cand, "recording not found")
        return cand
    if target.is_file():
        return target
    if not target.exists():
        raise UserError(target, "no such file or folder (give a replay output folder or a .rrd file)")
    direct = target / RRD_NAME
    if direct.is_file():
        return direct
    found = sorted(p for p in target.glob(f"*/{RRD_NAME}") if p.is_file())
    if len(found) == 1:
        return found[0]
    if len(found) > 1:
        names = ", ".join(str(p.parent.name) for p in found[:5]) + (", ..." if len(found) > 5 else "")
        raise UserError(target, f"{len(found)} recordings here ({names}); give one log's folder "
                                f"or --rrd FILE")
    raise UserError(target, f"no {RRD_NAME} here (was the replay run with --no-rrd, or --rrd FILE elsewhere?)")


def has_display(env: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """Whether a viewer window can open: macOS/Windows, or DISPLAY / WAYLAND_DISPLAY set."""
    env = os.environ if env is None else env
    platform = sys.platform if platform is None else platform
    if platform == "darwin" or platform.startswith("win"):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def rerun_executable() -> str | None:
    """The `rerun` command of the rerun-sdk wheel: next to this Python first, then on PATH."""
    here = Path(sys.executable).parent
    for name in ("rerun", "rerun.exe"):
        if (here / name).is_file():
            return str(here / name)
    return shutil.which("rerun")


def how_to_open(path: Path) -> str:
    """The message printed when no viewer can be opened here."""
    return (f"Recording: {path}\n"
            f"No display here (DISPLAY / WAYLAND_DISPLAY not set), so no viewer window was opened.\n"
            f"To look at it:\n"
            f"  * on a machine with a display:   rerun {path}\n"
            f"    (copy the file there first; `pip install 'rerun-sdk==0.41.*'` provides `rerun`)\n"
            f"  * from here to a browser:        rerun --web-viewer {path}\n"
            f"  * here, without a viewer:        rerun rrd stats {path}\n"
            f"                                   rerun rrd print {path}\n")


VIEWER_GRACE_S = 4.0  # a viewer that cannot open its window (stale DISPLAY) exits within this


def start_viewer(exe: str, path: Path, grace_s: float = VIEWER_GRACE_S) -> subprocess.Popen:
    """Start the Rerun viewer on ``path``, detached (it outlives this command). `UserError` when
    it cannot start or exits within ``grace_s`` (no window: e.g. DISPLAY names a display that
    is gone), with its last error line and how to look at the recording instead."""
    with tempfile.TemporaryFile() as log:
        try:
            # its own session, no inherited terminal input
            proc = subprocess.Popen([exe, str(path)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=log, start_new_session=True)
        except OSError as err:
            raise UserError(exe, f"cannot start the Rerun viewer: {err}") from None
        try:
            code = proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            return proc  # running: its window is up (the log file lives on, unnamed, until it exits)
        log.seek(0)
        lines = [re.sub(r"\x1b\[[0-9;]*m", "", ln).strip() for ln in log.read().decode("utf-8", "replace").splitlines()]
    last = next((ln for ln in reversed(lines) if ln), "no message")
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or ""
    raise UserError(path, f"the Rerun viewer exited at once (exit code {code}: {last[:200]}); display "
                          f"{display!r} may be gone. Without a display: rerun --web-viewer {path}")


def check_recording(path: Path) -> Path:
    """``path`` when it is a readable Rerun recording (an .rrd file starts with ``RRF``), else
    `UserError` naming it."""
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as err:
        raise UserError(path, f"cannot read the recording: {err.strerror or err}") from None
    if not head.startswith(b"RRF"):
        raise UserError(path, "not a Rerun recording (.rrd): " + ("the file is empty" if not head else
                                                                  "it does not start like one"))
    return path


def register(app: typer.Typer) -> None:
    """Add the `view` command to `app`."""

    @app.command("view")
    def _cmd(
        target: Path = typer.Argument(..., metavar="DIR",
                                      help="A replay output folder (with replay.rrd) or the .rrd file."),
        rrd: Optional[Path] = typer.Option(None, "--rrd", metavar="FILE",
                                           help="Open this recording instead of DIR/replay.rrd."),
    ) -> None:
        """Open a replay's Rerun recording in the viewer (prints how to open it when there is no display).

        Example: ehmpp view ehmpp_out/urban_udds
        """
        path = check_recording(find_recording(target, rrd))
        exe = rerun_executable()
        if not has_display() or exe is None:
            msg = how_to_open(path)
            if exe is None:
                msg += "  (the `rerun` command was not found next to this Python or on PATH)\n"
            typer.echo(msg, nl=False)
            return
        start_viewer(exe, path)
        typer.echo(f"Opening {path} in the Rerun viewer")
