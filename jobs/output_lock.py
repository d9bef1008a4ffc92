"""Stand-in for issue 15's output-folder lock (same interface); replaced by theirs on merge."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from pathlib import Path
from typing import Iterator

from planner.errors import UserError


def lock_path(folder: str | Path) -> Path:
    """The lock file of output folder ``folder``: a hidden sibling ``.NAME.lock``."""
    folder = Path(folder)
    return folder.with_name(f".{folder.name}.lock")


@contextlib.contextmanager
def output_lock(folder: str | Path) -> Iterator[Path]:
    """Hold the exclusive lock of ``folder`` for the block; `UserError` when another holds it."""
    folder = Path(folder)
    path = lock_path(folder)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise UserError(folder, "another replay is writing this folder; wait or use another --out") from None
            raise
        yield folder
    finally:
        os.close(fd)
