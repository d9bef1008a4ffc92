"""Plans kept on disk instead of in memory, so a replay's memory does not grow with its length.

The engines append one plan per tick to ``plans``; a `PlanSpool` takes the place of the list:
``append`` pickles the plan to the end of a file, ``len``, indexing and iteration read plans
back one at a time. A spool pickles as its path and offsets (the writer is closed first), so a
batch worker can hand the plans of its planner to the worker that writes the recording.

``owner``: any object the spool keeps alive while it lives (not pickled), e.g. the
`tempfile.TemporaryDirectory` its file is in, so the file goes when the last spool reading it
is garbage-collected (`jobs.replay_job.replay_drive` does this for a library replay).
"""

from __future__ import annotations

import os
import pickle
from array import array
from pathlib import Path
from typing import Any, BinaryIO, Iterator, Sequence

_WRITE_BUFFER = 1 << 20
# Reads go through one block of the file (one read call per ~2000 plans read in order): a seek
# and `pickle.load` from the file per plan cost ~2x a `pickle.loads` of its bytes (measured
# 32-40 against 14-16 us a plan), and a replay's recording reads every plan of both planners.
_READ_BLOCK = 1 << 22


class PlanSpool(Sequence):
    """An append-only sequence of plans in the file ``path`` (created on the first append)."""

    def __init__(self, path: str | Path, owner: Any = None) -> None:
        self.path = Path(path)
        self.owner = owner
        self._offsets = array("q")
        self._writer: BinaryIO | None = None
        self._reader: BinaryIO | None = None
        self._block: tuple[int, bytes] = (0, b"")  # (file offset, bytes) of the last block read

    def append(self, plan: Any) -> None:
        """Write ``plan`` at the end of the file."""
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # a large buffer: one write call per ~300 plans instead of every 2 or 3
            self._writer = open(self.path, "ab", buffering=_WRITE_BUFFER)
        self._offsets.append(self._writer.tell())
        pickle.dump(plan, self._writer, protocol=pickle.HIGHEST_PROTOCOL)

    def close(self) -> None:
        """Flush and close the file handles (reads reopen it)."""
        for f in (self._writer, self._reader):
            if f is not None:
                f.close()
        self._writer = self._reader = None
        self._block = (0, b"")

    def remove(self) -> None:
        """Close and delete the file."""
        self.close()
        self.path.unlink(missing_ok=True)

    def __len__(self) -> int:
        return len(self._offsets)

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(i)
        if self._writer is not None:
            self._writer.flush()
        if self._reader is None:
            self._reader = open(self.path, "rb")
        start = self._offsets[i]
        end = self._offsets[i + 1] if i + 1 < n else os.fstat(self._reader.fileno()).st_size
        at, block = self._block
        if not (at <= start and end <= at + len(block)):  # the file only grows: a block stays right
            self._reader.seek(start)
            at, block = self._block = (start, self._reader.read(max(_READ_BLOCK, end - start)))
        return pickle.loads(memoryview(block)[start - at:end - at])

    def __iter__(self) -> Iterator[Any]:
        if not len(self):
            return
        if self._writer is not None:
            self._writer.flush()
        with open(self.path, "rb") as f:
            for _ in range(len(self)):
                yield pickle.load(f)

    def __getstate__(self) -> dict[str, Any]:
        self.close()
        return {"path": self.path, "offsets": self._offsets}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.path = state["path"]
        self._offsets = state["offsets"]
        self.owner = None
        self._writer = self._reader = None
        self._block = (0, b"")

