"""Column-oriented helpers of the Rerun recording: display coordinates, LineStrip2D arrow arrays,
oriented box outlines, and `send_columns` in viewer-sized chunks.

Rerun's 2D view draws +y downwards (rerun-io/rerun#1387, open in 0.41); every 2D entity of the
recording is logged in display coordinates ``(a, -b)`` so maps are not mirrored (see
`replay.sim.recording`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import polars as pl
import pyarrow as pa
import rerun as rr

_STRIP_TYPE = rr.components.LineStrip2DBatch._ARROW_DATATYPE  # list<fixed_size_list<f32>[2]>


def to_display(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, 2) float32 display coordinates of a 2D point set: ``(a, -b)`` (Rerun's 2D +y is down)."""
    return np.column_stack([np.asarray(a, np.float32), -np.asarray(b, np.float32)])



def float_column(part: pl.DataFrame, col: str) -> np.ndarray:
    """A float column as numpy with nulls as NaN (absent column: all NaN)."""
    if col not in part.columns:
        return np.full(part.height, np.nan)
    return part[col].cast(pl.Float64).fill_null(np.nan).to_numpy()


def time_indexes(t: np.ndarray, tick: np.ndarray | None) -> list[rr.TimeColumn]:
    idx = [rr.TimeColumn("drive_time", duration=np.asarray(t, np.float64))]
    if tick is not None:
        idx.append(rr.TimeColumn("tick", sequence=np.asarray(tick, np.int64)))
    return idx


def strips_array(strips: np.ndarray) -> pa.Array:
    """A LineStrip2D arrow array from an (n, k, 2) array of equal-length strips."""
    strips = np.asarray(strips, np.float32)
    if strips.ndim != 3 or strips.shape[-1] != 2:
        raise ValueError(f"expected (n, k, 2) strips, got shape {strips.shape}")
    lens = np.full(strips.shape[0], strips.shape[1], np.int32)
    return flat_strips(strips[..., 0].reshape(-1), strips[..., 1].reshape(-1), lens)


def box_outlines(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, length: np.ndarray,
                 width: np.ndarray) -> np.ndarray:
    """(n, 5, 2) closed outlines of oriented boxes (centre, yaw, length along yaw, width),
    in display coordinates."""
    c, s = np.cos(yaw), np.sin(yaw)
    hl, hw = np.asarray(length, float) / 2, np.asarray(width, float) / 2
    ux = np.array([1, -1, -1, 1, 1], float)
    uy = np.array([1, 1, -1, -1, 1], float)
    lx = hl[:, None] * ux[None, :]
    ly = hw[:, None] * uy[None, :]
    px = x[:, None] + lx * c[:, None] - ly * s[:, None]
    py = y[:, None] + lx * s[:, None] + ly * c[:, None]
    return np.stack([px, -py], axis=-1).astype(np.float32)


# Rows per chunk: the viewer compacts chunks up to ~384 KiB or 4096 rows ("live" profile of
# `rerun rrd optimize`); whole-column chunks of 13,700 plans (~9 MB) are far past that, and
# `rerun rrd verify` time grows with rows x values per chunk (minutes for such a file).
CHUNK_MAX_BYTES = 384 * 1024
CHUNK_MAX_ROWS = 4096


def _slice(v: Any, i0: int, i1: int) -> Any:
    if isinstance(v, pa.Array):
        return v.slice(i0, i1 - i0)
    return v[i0:i1]


def send_chunked(rec: rr.RecordingStream, entity: str, archetype: Any, t: np.ndarray, tick: np.ndarray | None,
                 counts: Sequence[int] | np.ndarray | None = None, value_bytes: float = 8.0,
                 **cols: Any) -> None:
    """``send_columns`` of ``archetype.columns(**cols)`` over rows (times ``t``, ``tick``), row k
    holding ``counts[k]`` instances (default 1), in chunks of at most `CHUNK_MAX_BYTES` (about
    ``value_bytes`` per instance) and `CHUNK_MAX_ROWS` rows. Columns are sliced zero-copy."""
    n = len(t)
    if n == 0:
        return
    counts = np.ones(n, np.int64) if counts is None else np.asarray(counts, np.int64)
    starts = np.zeros(n + 1, np.int64)
    np.cumsum(counts, out=starts[1:])
    row_bytes = max(1.0, value_bytes * float(starts[-1]) / n)
    step = int(np.clip(CHUNK_MAX_BYTES // row_bytes, 1, CHUNK_MAX_ROWS))
    for r0 in range(0, n, step):
        r1 = min(n, r0 + step)
        i0, i1 = int(starts[r0]), int(starts[r1])
        part = archetype.columns(**{k: _slice(v, i0, i1) for k, v in cols.items()})
        rec.send_columns(entity, indexes=time_indexes(t[r0:r1], None if tick is None else tick[r0:r1]),
                         columns=part.partition(counts[r0:r1]))


def strip_bytes(strips: pa.Array) -> float:
    """Average bytes of one strip of a LineStrip2D array."""
    return 8.0 * len(strips.flatten()) / max(1, len(strips))


def flat_strips(a: np.ndarray, b: np.ndarray, lens: np.ndarray) -> pa.Array:
    """A LineStrip2D arrow array from flat display coordinates and the length of each strip."""
    xy = np.empty(2 * a.size, np.float32)
    xy[0::2] = a
    xy[1::2] = b
    offsets = np.zeros(lens.size + 1, np.int32)
    np.cumsum(lens, out=offsets[1:])
    inner = pa.FixedSizeListArray.from_arrays(pa.array(xy, pa.float32()), type=_STRIP_TYPE.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets), inner, type=_STRIP_TYPE)


@dataclass
class Rows:
    """Rows of a partitioned geometry column, collected cheaply per tick and converted in bulk.

    Each row holds items (strips, or one point set); an item is two raw 1-D arrays ``(a, b)``
    with an offset ``off`` subtracted from ``a``. At send time, all items are concatenated once
    and turned into display coordinates ``((a - off) * scale, -b * b_scale)``; non-finite points
    are dropped (an item may end up empty, the row keeps its item count).
    """

    scale: float = 1.0
    b_scale: float = 1.0
    rows: list[int] = field(default_factory=list)
    counts: list[int] = field(default_factory=list)
    a: list[np.ndarray] = field(default_factory=list)
    b: list[np.ndarray] = field(default_factory=list)
    off: list[float] = field(default_factory=list)
    rep: list[int] = field(default_factory=list)  # each a value stands for rep consecutive b values
    labels: list[str] = field(default_factory=list)
    colors: list[tuple[int, int, int]] = field(default_factory=list)

    def add(self, row: int, items: Sequence[tuple[Any, Any]], off: float = 0.0,
            labels: Sequence[str] | None = None,
            colors: Sequence[tuple[int, int, int]] | None = None, rep: int = 1) -> None:
        self.rows.append(row)
        self.counts.append(len(items))
        for a, b in items:
            self.a.append(a)
            self.b.append(b)
            self.off.append(off)
            self.rep.append(rep)
        if labels is not None:
            self.labels.extend(labels)
        if colors is not None:
            self.colors.extend(colors)

    def _display(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, item lengths) of all items in display coordinates, non-finite points dropped."""
        if not self.a:
            z = np.zeros(0, np.float32)
            return z, z, np.zeros(0, np.int32)
        a_lens = np.fromiter((len(v) for v in self.a), dtype=np.int64, count=len(self.a))
        a = np.concatenate(self.a).astype(np.float64, copy=False)
        b = np.concatenate(self.b).astype(np.float64, copy=False)
        reps = np.asarray(self.rep, np.int64)
        if (reps != 1).any():
            a = np.repeat(a, np.repeat(reps, a_lens))
        lens = a_lens * reps
        x = (a - np.repeat(np.asarray(self.off, np.float64), lens)) * self.scale
        y = -b * self.b_scale
        ok = np.isfinite(x) & np.isfinite(y)
        if not ok.all():
            item = np.repeat(np.arange(lens.size), lens)
            lens = np.bincount(item[ok], minlength=lens.size)
            x, y = x[ok], y[ok]
        return x.astype(np.float32), y.astype(np.float32), lens.astype(np.int32)

    def send_strips(self, rec: rr.RecordingStream, entity: str, t: np.ndarray, tick: np.ndarray) -> None:
        if not self.rows:
            return
        rows = np.asarray(self.rows)
        x, y, lens = self._display()
        kw: dict[str, Any] = {"strips": flat_strips(x, y, lens)}
        if self.labels:
            kw["labels"] = self.labels
        if self.colors:
            kw["colors"] = np.asarray(self.colors, np.uint8)
        send_chunked(rec, entity, rr.LineStrips2D, t[rows], tick[rows], self.counts,
                     strip_bytes(kw["strips"]), **kw)

    def send_points(self, rec: rr.RecordingStream, entity: str, t: np.ndarray, tick: np.ndarray) -> None:
        """One point set per row (the row's items are merged)."""
        if not self.rows:
            return
        rows = np.asarray(self.rows)
        x, y, lens = self._display()
        item_row = np.repeat(np.arange(len(self.counts)), self.counts)
        per_row = np.bincount(item_row, weights=lens, minlength=len(self.counts)).astype(np.int64)
        send_chunked(rec, entity, rr.Points2D, t[rows], tick[rows], per_row, 8.0,
                     positions=np.column_stack([x, y]))


def style(rec: rr.RecordingStream, entity: str, color: Sequence[int], radius: float,
          points: bool = False, draw_order: float | None = None) -> None:
    """Static colour, radius (negative: UI points) and draw order of a time-varying geometry
    entity."""
    arche = rr.Points2D.from_fields(colors=[color], radii=[radius], draw_order=draw_order) if points else \
        rr.LineStrips2D.from_fields(colors=[color], radii=[radius], draw_order=draw_order)
    rec.log(entity, arche, static=True)
