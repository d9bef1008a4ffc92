"""Handing freed memory back to the operating system between the stages of a long task.

A finished stage (reading the log, building the table, the metrics) leaves its freed memory in
the C allocator's free lists, where the process's resident size still counts it; the next stage
then adds its own on top. `release_memory` collects Python's garbage and asks glibc to trim its
heaps (``malloc_trim``), so a task's peak is its largest stage rather than the stages' pile-up.
Without glibc (macOS, musl) only the garbage collection runs.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
from functools import lru_cache
from typing import Any


@lru_cache(maxsize=1)
def _libc() -> Any:
    name = ctypes.util.find_library("c")
    try:
        lib = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return lib if lib is not None and hasattr(lib, "malloc_trim") else None


def release_memory() -> None:
    """Collect garbage and return the C heap's free memory to the OS where the libc can."""
    gc.collect()
    lib = _libc()
    if lib is not None:
        lib.malloc_trim(0)


# polars allocates through its own jemalloc, which keeps freed pages (polars' defaults: 0.5 s
# dirty, 1 s muzzy, purged only when the allocator is busy again) before handing them back: a
# 3-hour log's metrics left ~140 MiB resident that way, under the next stage's peak. These
# settings make it hand them back at once. polars puts its defaults first and appends what the
# environment holds when it loads, so the last value of each key wins.
ALLOCATOR_ENV = {"_RJEM_MALLOC_CONF": "dirty_decay_ms:0,muzzy_decay_ms:0"}


def prompt_allocator_env(environ: Any = None) -> None:
    """Make `ALLOCATOR_ENV` the last word in ``environ`` (default ``os.environ``): set, or
    appended to what is there (polars' own defaults once it is loaded). It takes effect in
    processes started afterwards, and in this one if polars is not loaded yet."""
    import os

    env = os.environ if environ is None else environ
    for key, value in ALLOCATOR_ENV.items():
        cur = env.get(key)
        if not cur:
            env[key] = value
        elif not cur.endswith(value):
            env[key] = f"{cur},{value}"
