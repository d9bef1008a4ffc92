"""Compiled kernels for the planner's hot loops, each beside its plain-numpy reference.

Every kernel module holds the loops of one step (most hold one), each in two versions with one
signature: ``*_reference`` (numpy, the definition; tests compare against it) and the same loop
written element by element and compiled with numba (`jit`). The planner calls the module's
dispatcher, which runs the compiled version when kernels are enabled and the reference
otherwise. One module is a solver, not a
loop beside a reference: `pj_ipm` (the structured interior-point QP solver behind
``qp_solver = "pj_ipm"``) is always compiled; its reference is PIQP (tests/test_pj_ipm.py).

Kernels are on by default. ``EHMPP_KERNELS=0`` in the environment, or `set_enabled(False)`,
switches every dispatcher to the numpy reference (benchmarks time both in one run; tests compare
them). numba is imported on the first kernel call, not when the planner is imported, so a CLI
command that never plans does not pay for it; compiled code is cached on disk (``cache=True``),
so only the first process after an install compiles. Kernels use numpy's error model: a float
division by zero gives inf or NaN, as in the references, never an exception.

numba keys a kernel's cached code on its own source file only, yet a kernel that calls a kernel
of another module has the callee compiled into it: after that module changes (``git pull`` in
an editable install), the caller would keep running the callee's old code. So the kernels'
caches go together: `refresh_stale_caches` clears them all when any kernel module's source
differs from what they were compiled from.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from pathlib import Path
from typing import Any, Callable

__all__ = ["enabled", "jit", "set_enabled", "warm_up"]

_ENABLED = os.environ.get("EHMPP_KERNELS", "1").strip() not in ("0", "false", "no", "off")


def enabled() -> bool:
    """Whether the dispatchers run the compiled kernels (else the numpy references)."""
    return _ENABLED


def set_enabled(flag: bool) -> bool:
    """Switch the compiled kernels on or off for this process; returns the previous setting."""
    global _ENABLED
    previous, _ENABLED = _ENABLED, bool(flag)
    return previous


_CACHES_CHECKED = False
_STAMP = "ehmpp-kernels.sha256"


def sources_digest(folder: Path) -> str:
    """SHA-256 over the names and contents of the ``*.py`` files in ``folder``."""
    h = hashlib.sha256()
    for path in sorted(folder.glob("*.py")):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def cache_folders(folder: Path) -> list[Path]:
    """Where numba keeps the cached code of the kernels in ``folder``: ``__pycache__`` beside
    them, and the mirror of their path under ``NUMBA_CACHE_DIR`` when that is set. (A
    read-only install caches in numba's user-wide folder instead; reinstalling rewrites every
    source file there, which invalidates every cached kernel anyway.)"""
    out = [folder / "__pycache__"]
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        out.append(Path(root) / folder.resolve().relative_to(folder.resolve().anchor))
    return out


def refresh_stale_caches(folder: Path, caches: list[Path]) -> bool:
    """Delete numba's cache files (``*.nbi``, ``*.nbc``) in ``caches`` unless each holds the
    digest of ``folder``'s current sources (`sources_digest`), then record it; returns whether
    any folder was cleared. Processes starting together take turns (an ``flock``)."""
    digest = sources_digest(folder)
    cleared = False
    for cache in caches:
        try:  # made now if missing, so that the code numba caches there next carries the stamp
            cache.mkdir(parents=True, exist_ok=True)
        except OSError:  # not writable: numba does not cache there either
            continue
        stamp = cache / _STAMP
        with contextlib.suppress(OSError), open(cache / f"{_STAMP}.lock", "a") as lock:
            try:
                import fcntl
                fcntl.flock(lock, fcntl.LOCK_EX)
            except ImportError:  # pragma: no cover - Windows: no turns
                pass
            if stamp.is_file() and stamp.read_text().strip() == digest:
                continue
            for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
                f.unlink(missing_ok=True)
            tmp = cache / f".{_STAMP}.{os.getpid()}.tmp"
            tmp.write_text(digest + "\n")
            os.replace(tmp, stamp)
            cleared = True
    return cleared


def _check_caches_once() -> None:
    global _CACHES_CHECKED
    if not _CACHES_CHECKED:
        _CACHES_CHECKED = True
        folder = Path(__file__).resolve().parent
        refresh_stale_caches(folder, cache_folders(folder))


def warm_up() -> None:
    """Do now what the first kernel call would: import numba, check the kernel caches
    (`refresh_stale_caches`) and set numba's CPU target up (~0.4 s). A replay's planner worker
    calls it while it waits for the drive (`jobs.tasks.plan_log`). Nothing is compiled or
    loaded here; a failure is left for the first kernel call to meet and report."""
    if not _ENABLED:
        return
    with contextlib.suppress(Exception):
        import numba  # noqa: F401 - the import is the point
        from numba.core.registry import cpu_target

        _check_caches_once()
        cpu_target.target_context.refresh()


class _LazyJit:
    """A Python function compiled with ``numba.njit(cache=True)`` on its first call."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.py_func = fn
        self._compiled: Callable[..., Any] | None = None
        self.__doc__ = fn.__doc__
        self.__name__ = fn.__name__

    def compiled(self) -> Callable[..., Any]:
        """The numba dispatcher (compiled, or loaded from the cache, on the first request)."""
        if self._compiled is None:
            import numba  # deferred: importing numba costs ~0.5 s of CLI start-up

            _check_caches_once()

            # A kernel may call another kernel (e.g. `interp_at`): numba only calls its own
            # dispatchers, so each such global of the calling module is bound to the callee's
            # dispatcher before the caller compiles (and stays bound: only compiled code uses it).
            scope = self.py_func.__globals__
            for name in self.py_func.__code__.co_names:
                callee = scope.get(name)
                if isinstance(callee, _LazyJit):
                    scope[name] = callee.compiled()
            # error_model="numpy": a float division by zero gives inf / NaN as in the numpy
            # references, instead of numba's default ZeroDivisionError (which would crash a
            # planning cycle where the reference degrades to NaN and the fallback ladder acts).
            self._compiled = numba.njit(cache=True, nogil=True, error_model="numpy")(self.py_func)
        return self._compiled

    def __call__(self, *args: Any) -> Any:
        return (self._compiled or self.compiled())(*args)


def jit(fn: Callable[..., Any]) -> _LazyJit:
    """Decorator: compile ``fn`` with numba (no-python mode, on-disk cache) on its first call."""
    return _LazyJit(fn)
