"""One writer per output folder: `output_lock(OUT/log)` holds an exclusive lock while a replay
writes that folder, so a second replay into the same place fails at once with one line instead
of replaying everything and then dying at the final rename.

The lock is an ``flock`` on a hidden file beside the folder (``OUT/.log.lock``): the kernel
drops it when the holder exits, even by SIGKILL, so a crashed run never blocks the next one.
The holder also clears what interrupted runs of the same folder left behind (hidden
``.log.XXXXXXXX.tmp`` temporaries, a ``.log.old`` from a replace that was cut short): while it
holds the lock nobody else can be writing them.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
from pathlib import Path
from typing import Iterator

from planner.errors import UserError
from replay.atomic import remove_path

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: an exclusive create stands in for flock
    fcntl = None  # type: ignore[assignment]


def lock_path(folder: str | Path) -> Path:
    """The lock file of output folder ``folder``: a hidden sibling ``.NAME.lock``."""
    folder = Path(folder)
    return folder.with_name(f".{folder.name}.lock")


def busy_message(folder: str | Path) -> str:
    """What the loser of two concurrent runs is told."""
    return f"another replay is writing {folder}; wait or use another --out"


def _try_lock(path: Path) -> int | None:
    """An open descriptor holding the lock at ``path``, or None when someone else holds it."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | (0 if fcntl else os.O_EXCL), 0o644)
        if fcntl is None:
            return fd
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                return None
            raise
        # The previous holder unlinks the file when it lets go: a lock on an unlinked inode is
        # no lock, so retry until the locked descriptor is the file at ``path``.
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


def stale_temporaries(folder: str | Path) -> list[Path]:
    """Hidden leftovers of interrupted writes of ``folder``: ``.NAME.XXXXXXXX.tmp`` (the
    temporary of `replay.atomic`) and ``.NAME.old`` (a replace cut short)."""
    folder = Path(folder)
    parent = folder.parent
    if not parent.is_dir():
        return []
    pattern = re.compile(rf"^\.{re.escape(folder.name)}\.(?:[A-Za-z0-9_]{{8}}\.tmp|old)$")
    return sorted(p for p in parent.iterdir() if pattern.match(p.name))


@contextlib.contextmanager
def output_lock(folder: str | Path, *, busy: str | Path | None = None) -> Iterator[Path]:
    """Hold the exclusive lock of output folder ``folder`` (its parent must exist) for the
    ``with`` block, after clearing stale temporaries of earlier runs. `UserError` (one line,
    exit 2) when another process holds it (naming ``busy``, default ``folder``) or the parent
    is not writable."""
    folder = Path(folder)
    path = lock_path(folder)
    try:
        fd = _try_lock(path)
    except FileExistsError:  # the no-flock fallback: the file itself is the lock
        fd = None
    except OSError as err:
        raise UserError(folder.parent, f"cannot write in the output folder: {err.strerror or err}") from None
    if fd is None:
        raise UserError(None, busy_message(folder if busy is None else busy))
    try:
        for stale in stale_temporaries(folder):
            remove_path(stale)
        yield folder
    finally:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        os.close(fd)
