"""Ctrl-C while worker processes start: finish handing them their arguments, then stop.

Starting a spawned process writes its pickled arguments (a whole drive: megabytes) into a pipe
while the child reads them. A KeyboardInterrupt in the middle of that write leaves the child
with truncated data, and it prints an unpickling traceback the user never asked for. Inside
`deferred_sigint` a Ctrl-C is only noted; KeyboardInterrupt is raised when the block ends, so
the caller's usual clean-up (terminate the workers, remove temporary outputs) runs as before.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator


@contextlib.contextmanager
def deferred_sigint() -> Iterator[None]:
    """Hold a SIGINT until the block ends, then raise KeyboardInterrupt (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if got:
        raise KeyboardInterrupt
