"""Checks of output locations, done before any replay work: the output root can be created and
written, an existing log folder is replaced only with ``--force`` (and only if it can be),
the ``--rrd`` path is a writable file location. Each problem is one `UserError` line naming the
path, instead of a traceback after minutes of replaying."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from planner.errors import UserError


def _reason(err: OSError) -> str:
    return (err.strerror or str(err)).lower()


def probe_writable(folder: Path, what: str) -> None:
    """`UserError` unless a file can be created (and removed) in the existing ``folder``. A real
    create, not `os.access`: it also catches read-only mounts and holds for root."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".ehmpp-probe.", dir=folder)
    except OSError as err:
        raise UserError(folder, f"{what} is not writable ({_reason(err)})") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(tmp)


def _existing_ancestor(path: Path) -> Path:
    """The nearest ancestor of ``path`` (itself included) that exists (symlinks followed)."""
    cur = path.absolute()
    while not cur.exists() and cur != cur.parent:
        cur = cur.parent
    return cur


def prepare_output_root(out: Path) -> bool:
    """Create the output root ``out`` if needed and check it is a writable folder. Returns
    whether it was created here (the caller removes it again if the run leaves it empty)."""
    if out.is_symlink() and not out.exists():
        raise UserError(out, "--out is a broken symbolic link")
    if out.exists() and not out.is_dir():
        raise UserError(out, "--out is a file, not a folder (give the folder to write the outputs into)")
    created = not out.exists()
    if created:
        base = _existing_ancestor(out)
        if not base.is_dir():
            raise UserError(out, f"cannot create the output folder: {base} is a file")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise UserError(out, f"cannot create the output folder ({_reason(err)})") from None
    try:
        probe_writable(out, "output folder")
    except UserError:
        if created:
            remove_if_empty(out)
        raise
    return created


def remove_if_empty(folder: Path) -> None:
    """Remove ``folder`` if it exists and is empty (an output root this run created for nothing)."""
    with contextlib.suppress(OSError):
        folder.rmdir()


def check_target(target: Path, force: bool) -> None:
    """A log's output folder ``target`` may be written: it does not exist, or ``force`` is set
    and it can be replaced. A file (or anything not a folder) in its place is named as such."""
    if not (target.exists() or target.is_symlink()):
        return
    if target.is_symlink() and not target.exists():
        kind = "a broken symbolic link"
    elif not target.is_dir():
        kind = "a file, not an output folder"
    else:
        kind = None
    if not force:
        if kind is None:
            raise UserError(target, "output folder already exists; use --force to overwrite it")
        raise UserError(target, f"is {kind}; use --force to replace it, or another --out")
    if kind is None and not target.is_symlink():
        probe_writable(target, "existing output folder (to be replaced with --force)")


def check_rrd_path(rrd: Path) -> None:
    """``--rrd FILE`` can be written: not a folder, its folder writable or creatable."""
    if rrd.is_dir():
        raise UserError(rrd, "--rrd is a folder; give the path of the .rrd file to write")
    base = _existing_ancestor(rrd.parent)
    if not base.is_dir():
        raise UserError(rrd, f"cannot write the recording here: {base} is a file")
    probe_writable(base, "folder of --rrd")
