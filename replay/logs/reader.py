"""Read a drive log (MCAP) into a :class:`replay.logs.drive.Drive` in one pass.

Messages are decoded by adapters keyed by schema name (``replay.logs.decoders``), so a ROS 2 or
Foxglove log is read by the same code once ``replay.logs.adapters`` has registered adapters for its
schemas. The reader:

1. checks the file (exists, not empty, MCAP magic, footer present: else "truncated");
2. takes channels from the summary and selects one topic per role (``mapping`` overrides);
3. reads the chunks in FILE order (2-3x faster than log-time order), CRCs checked, keeping only
   the selected topics' raw messages; a damaged chunk is a user error naming it;
4. decodes each selected topic in file order, checking every message (schema, finite numbers,
   timestamps that go backwards), and builds polars frames once from column lists;
5. calls ``replay.logs.adapters.postprocess(parts, options)`` if that hook exists;
6. checks route/ego presence and route consistency and builds the Drive (:func:`build_drive`).

With ``recover=True`` a truncated file is read by a linear pass up to where it breaks.
The same machinery in non-strict mode lists every problem for ``replay.logs.validate``.
"""

from __future__ import annotations

import importlib
import io
import math
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import polars as pl
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.records import Channel, Chunk, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from planner.errors import UserError
from planner.route import Route
from replay.logs import format as lf
from replay.logs.decoders import ROLES, DriveParts, ReadOptions, RecordError, adapter_for, decoder_factories
from replay.logs.drive import EGO_SCHEMA, OBSTACLE_SCHEMA, SIGNAL_SPAT_SCHEMA, Drive

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_TAIL = 8 + 1 + 8 + 8 + 8 + 4  # magic + footer record (opcode, length, 2 offsets, crc)
# Everything mcap/zstandard raise on damaged bytes (CRCValidationError is a ValueError).
_DAMAGE = (McapError, zstandard.ZstdError, ValueError, struct.error, EOFError, MemoryError)


@dataclass(frozen=True)
class TopicStats:
    """One topic of a log: schema, encoding, message count and (for topics read) time span."""

    topic: str
    schema_name: str
    message_encoding: str
    count: int
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass
class DriveRead:
    """A read drive plus what ``ehmpp info`` reports beside it."""

    drive: Drive
    topic_stats: dict[str, TopicStats]
    start_ns: int
    end_ns: int
    recovered: str | None = None  # what --recover salvaged, when it was used
    topics: dict[str, str] = field(default_factory=dict)  # role -> topic read for it


class ProblemSink:
    """Where problems go: raised at once (reader) or collected (validator)."""

    def __init__(self, path: Path, strict: bool) -> None:
        self.path = path
        self.strict = strict
        self.problems: list[lf.Problem] = []

    def report(self, message: str, topic: str | None = None, index: int | None = None) -> None:
        if self.strict:
            raise UserError(self.path, message, topic=topic, index=index)
        self.problems.append(lf.Problem(topic, index, message))


@dataclass
class _Raw:
    """Raw records of one pass over the file."""

    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, bytes, int]]] = field(default_factory=dict)  # topic -> (log_time, data, channel id)
    counts: dict[int, int] = field(default_factory=dict)  # channel id -> message count
    start_ns: int | None = None
    end_ns: int | None = None
    metadata: list[Metadata] = field(default_factory=list)
    linear: bool = False
    salvage_note: str | None = None
    keep_ids: set[int] = field(default_factory=set)  # channels whose raw messages are kept

    def add_message(self, msg: Message) -> None:
        t = msg.log_time
        self.start_ns = t if self.start_ns is None or t < self.start_ns else self.start_ns
        self.end_ns = t if self.end_ns is None or t > self.end_ns else self.end_ns
        channel = self.channels.get(msg.channel_id)
        if channel is None:
            return
        if self.linear:
            self.counts[msg.channel_id] = self.counts.get(msg.channel_id, 0) + 1
        if msg.channel_id in self.keep_ids:
            self.messages.setdefault(channel.topic, []).append((t, msg.data, msg.channel_id))

    def schema_name(self, channel: Channel) -> str:
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""

    def topic_schemas(self) -> dict[str, str]:
        out: dict[str, str] = {}
        for ch in self.channels.values():
            out.setdefault(ch.topic, self.schema_name(ch))
        return out


# --- public API ---------------------------------------------------------------------------------

def read_drive(path: str | Path, *, start_s: float | None = None, end_s: float | None = None,
               topics: Iterable[str] | None = None, recover: bool = False,
               mapping: dict[str, str] | None = None) -> Drive:
    """Read a drive log into a :class:`Drive`.

    ``start_s``/``end_s``: time window in seconds from the log start (``t`` in the frames stays
    relative to the log start; the last obstacle and signal snapshot before ``start_s`` is kept so
    the state at ``start_s`` is known). ``topics``: only these topics are considered. ``recover``:
    salvage a truncated file by a linear pass. ``mapping``: role -> topic overrides (roles:
    route, ego, obstacles, signals). Raises :class:`UserError` on any bad input.
    """
    return read_drive_details(path, start_s=start_s, end_s=end_s, topics=topics,
                              recover=recover, mapping=mapping).drive


def read_drive_details(path: str | Path, *, start_s: float | None = None,
                       end_s: float | None = None, topics: Iterable[str] | None = None,
                       recover: bool = False, mapping: dict[str, str] | None = None) -> DriveRead:
    """:func:`read_drive` plus per-topic statistics and what ``recover`` salvaged."""
    options = ReadOptions(start_s=start_s, end_s=end_s,
                          topics=None if topics is None else list(topics),
                          recover=recover, mapping=dict(mapping) if mapping else None)
    path = Path(path)
    _check_window(path, start_s, end_s)
    scan = scan_log(path, ProblemSink(path, strict=True), options)
    assert scan.drive is not None
    return DriveRead(drive=scan.drive, topic_stats=scan.stats, start_ns=scan.start_ns,
                     end_ns=scan.end_ns, recovered=scan.raw.salvage_note, topics=dict(scan.selection))


def build_drive(parts: DriveParts, source: Path) -> Drive:
    """Turn read (and possibly post-processed) parts into a Drive; the one place a Drive is made."""
    if parts.route is None:
        raise UserError(source, missing_message("route", parts.schemas))
    if parts.ego.height == 0:
        raise UserError(source, missing_message("ego", parts.schemas))
    r = parts.route
    grade = r.get("grade") or [{"s_m": 0.0, "grade": 0.0}]
    route = Route(
        centerline=np.asarray(r["centerline"], dtype=float),
        lane_width_m=float(r["lane_width_m"]),
        lanes_left=int(r["lanes_left"]), lanes_right=int(r["lanes_right"]),
        speed_limit_s=np.array([e["s_m"] for e in r["speed_limits"]], dtype=float),
        speed_limit_mps=np.array([e["limit_mps"] for e in r["speed_limits"]], dtype=float),
        grade_s=np.array([e["s_m"] for e in grade], dtype=float),
        grade=np.array([e["grade"] for e in grade], dtype=float),
    )
    return Drive(path=source, route=route, ego=parts.ego, obstacles=parts.obstacles,
                 obstacle_times=parts.obstacle_times, signals=parts.signals,
                 signal_times=parts.signal_times, start_time_ns=parts.start_time_ns,
                 metadata=parts.metadata, topic_counts=parts.topic_counts,
                 inferred=list(parts.inferred))


# --- the pass -----------------------------------------------------------------------------------

def _check_window(path: Path, start_s: float | None, end_s: float | None) -> None:
    for name, val in (("start", start_s), ("end", end_s)):
        if val is not None and not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
            raise UserError(path, f"the {name} time must be a finite number of seconds >= 0, got {val!r}")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise UserError(path, f"the end time ({end_s:g} s) must be after the start time ({start_s:g} s)")


def check_file(path: Path) -> int:
    """Fail with a clear UserError unless ``path`` looks like an MCAP file; return its size."""
    if not path.exists():
        raise UserError(path, "no such file" + (" (a broken symbolic link)" if path.is_symlink() else ""))
    if path.is_dir():
        raise UserError(path, "is a directory, not an MCAP log")
    try:
        size = path.stat().st_size
        if size == 0:
            raise UserError(path, "empty file (0 bytes), not an MCAP log")
        with path.open("rb") as f:
            head = f.read(len(MAGIC))
    except OSError as err:
        raise UserError(path, f"cannot read the log ({(err.strerror or str(err)).lower()})") from None
    if head != MAGIC:
        raise UserError(path, "not an MCAP file (it does not start with the MCAP magic bytes)")
    return size


def _is_truncated(path: Path, size: int) -> bool:
    if size < 2 * len(MAGIC) + _FOOTER_TAIL - 8:
        return True
    with path.open("rb") as f:
        f.seek(-len(MAGIC), io.SEEK_END)
        return f.read(len(MAGIC)) != MAGIC


def _truncated_message() -> str:
    return ("truncated file: the MCAP footer is missing (the recording was cut off); "
            "rerun with --recover to salvage what a linear read can reach")


def scan_log(path: Path, sink: ProblemSink, options: ReadOptions, *, validating: bool = False) -> "LogScan":
    """One pass over the log at ``path``: select topics, decode, post-process, check.

    Problems go to ``sink`` (raised at once when strict, collected otherwise); ``validating``
    reads leniently and builds no :class:`Drive` (for ``validate_log``)."""
    size = check_file(path)
    hook = _postprocess_hook()  # imports replay.logs.adapters first: it may register adapters
    truncated = _is_truncated(path, size)
    if truncated and not (options.recover or validating):
        raise UserError(path, _truncated_message())
    if truncated and validating:
        sink.report(_truncated_message().split(";")[0] + "; checked what a linear read reaches")

    with path.open("rb") as f:
        raw = None
        if not truncated:
            raw = _seeking_pass(path, f, sink, options, validating)
        if raw is None:  # truncated (recover/validate) or no usable summary: read linearly
            f.seek(0)
            raw = _linear_pass(f, sink, options,
                               recovering=truncated or (options.recover and not validating),
                               truncated=truncated)

    schemas = raw.topic_schemas()
    selection = _select(path, raw, sink, options, lenient=validating)
    start_ns = raw.start_ns if raw.start_ns is not None else 0
    end_ns = raw.end_ns if raw.end_ns is not None else start_ns
    metadata = _metadata(path, raw, sink, validating)
    if raw.salvage_note:
        metadata["recovered"] = raw.salvage_note

    # A format-v1 log (or any log when no post-processing hook exists) must carry its route and
    # ego itself: fail before decoding anything. Only third-party logs get them inferred.
    is_v1 = metadata.get("format") == lf.FORMAT_NAME
    if (hook is None or is_v1) and not validating:
        for role in ("route", "ego"):
            if role not in selection or not raw.messages.get(selection[role]):
                raise UserError(path, missing_message(role, schemas))

    parts, spans = _decode(path, raw, selection, sink, options, start_ns, validating)
    parts.metadata = metadata
    parts.schemas = schemas
    parts.topics = dict(selection)
    counts: dict[str, int] = {}
    for cid, n in raw.counts.items():
        ch = raw.channels.get(cid)
        if ch is not None:
            counts[ch.topic] = counts.get(ch.topic, 0) + n
    parts.topic_counts = counts

    if hook is not None:
        hook(parts, options)
    _consistency(parts, sink, selection)
    drive = None if validating else build_drive(parts, path)

    stats: dict[str, TopicStats] = {}
    enc: dict[str, str] = {}
    for ch in raw.channels.values():
        enc.setdefault(ch.topic, ch.message_encoding)
    for topic in sorted(set(schemas) | set(counts)):
        first, last = spans.get(topic, (None, None))
        stats[topic] = TopicStats(topic, schemas.get(topic, ""), enc.get(topic, ""),
                                  counts.get(topic, 0), first, last)
    return LogScan(parts=parts, raw=raw, selection=selection, stats=stats, drive=drive,
                 start_ns=start_ns, end_ns=end_ns)


@dataclass
class LogScan:
    """Everything one pass found (the validator needs more than the Drive)."""

    parts: DriveParts
    raw: _Raw
    selection: dict[str, str]
    stats: dict[str, TopicStats]
    drive: Drive | None
    start_ns: int
    end_ns: int


def _seeking_pass(path: Path, f: Any, sink: ProblemSink, options: ReadOptions,
                  validating: bool) -> _Raw | None:
    """Read via the summary: channels first, then only the chunks that can hold selected topics,
    in file order. ``None`` when the file has no usable summary (caller reads linearly)."""
    from mcap.reader import SeekingReader
    try:
        reader = SeekingReader(f, validate_crcs=True)
        summary = reader.get_summary()
    except _DAMAGE as err:
        if options.recover or validating:
            if validating:
                sink.report(f"damaged summary section ({_err(err)}); checked what a linear read reaches")
            return None
        raise UserError(path, f"damaged summary section ({_err(err)}); rerun with --recover to read it linearly") from None
    if summary is None or not summary.chunk_indexes or summary.statistics is None:
        return None
    raw = _Raw(channels=dict(summary.channels), schemas=dict(summary.schemas))
    raw.counts = dict(summary.statistics.channel_message_counts)
    raw.start_ns = summary.statistics.message_start_time
    raw.end_ns = summary.statistics.message_end_time
    try:
        raw.metadata = list(reader.iter_metadata())
    except _DAMAGE as err:
        sink.report(f"damaged metadata record ({_err(err)})")

    keep_ids = {cid for cid, ch in raw.channels.items() if _keep_channel(ch, raw.schema_name(ch), options)}
    raw.keep_ids = keep_ids
    end_abs = None
    if options.end_s is not None:
        end_abs = raw.start_ns + int(round(options.end_s * 1e9))
    for ci in summary.chunk_indexes:  # summary order = file order
        if end_abs is not None and ci.message_start_time >= end_abs:
            continue
        if ci.message_index_offsets and not (set(ci.message_index_offsets) & keep_ids):
            continue
        try:
            f.seek(ci.chunk_start_offset + 1 + 8)
            chunk = Chunk.read(ReadDataStream(f))
            records = breakup_chunk(chunk, validate_crc=True)
        except _DAMAGE as err:
            where = _chunk_where(ci.chunk_start_offset, ci.message_start_time, ci.message_end_time, raw.start_ns)
            if options.recover and not validating:
                raw.salvage_note = (raw.salvage_note or "") + f"skipped damaged chunk {where}; "
            else:
                sink.report(f"damaged chunk {where}: {_err(err)}")
            _placeholders(f, ci, raw, keep_ids)
            continue
        for rec in records:
            if isinstance(rec, Message):
                ch = raw.channels.get(rec.channel_id)
                if ch is not None and rec.channel_id in keep_ids:
                    raw.messages.setdefault(ch.topic, []).append((rec.log_time, rec.data, rec.channel_id))
    return raw


def _placeholders(f: Any, ci: Any, raw: _Raw, keep_ids: set[int]) -> None:
    """Stand-ins (data None) for the messages of a lost chunk, from its message indexes, so
    the message indices of later messages stay right. Best effort: damaged indexes are skipped."""
    for cid, offset in sorted(ci.message_index_offsets.items(), key=lambda kv: kv[1]):
        ch = raw.channels.get(cid)
        if ch is None or cid not in keep_ids:
            continue
        try:
            f.seek(offset)
            rec = next(StreamReader(f, skip_magic=True).records)
        except (*_DAMAGE, StopIteration):
            continue
        if isinstance(rec, MessageIndex):
            for t, _ in rec.records:
                raw.messages.setdefault(ch.topic, []).append((t, None, cid))


def _linear_pass(f: Any, sink: ProblemSink, options: ReadOptions, *, recovering: bool,
                 truncated: bool) -> _Raw:
    """Read records front to back (file order) until the end or the first unreadable byte."""
    raw = _Raw(linear=True)
    n_msgs = 0
    stopped: str | None = None
    reader = StreamReader(f, emit_chunks=True, validate_crcs=False)
    try:
        for rec in reader.records:
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except _DAMAGE as err:
                    where = _chunk_where(None, rec.message_start_time, rec.message_end_time, raw.start_ns)
                    if recovering and sink.strict:  # --recover: skip it, say so in the note
                        stopped = stopped or f"skipped damaged chunk {where}"
                        continue
                    sink.report(f"damaged chunk {where}: {_err(err)}")
                    continue
                for r in inner:
                    n_msgs += _linear_record(raw, r, options)
            else:
                n_msgs += _linear_record(raw, rec, options)
    except _DAMAGE as err:
        cut = isinstance(err, (EndOfFile, struct.error, RecordLengthLimitExceeded))
        stopped = f"the file ends or is unreadable from byte {f.tell()}" + ("" if cut else f" ({_err(err)})")
        if not recovering:
            sink.report(f"file structure is damaged: {stopped}")
    if recovering:
        span = ""
        if raw.start_ns is not None and raw.end_ns is not None:
            span = f" up to t={(raw.end_ns - raw.start_ns) / 1e9:.1f} s"
        raw.salvage_note = (f"{'truncated ' if truncated else ''}log recovered by a linear pass: "
                            f"{n_msgs} messages{span}") + (
            f"; {stopped}" if stopped else "")
    return raw


def _linear_record(raw: _Raw, rec: Any, options: ReadOptions) -> int:
    if isinstance(rec, Message):
        raw.add_message(rec)
        return 1
    if isinstance(rec, Schema):
        raw.schemas[rec.id] = rec
    elif isinstance(rec, Channel):
        if rec.id not in raw.channels:
            raw.channels[rec.id] = rec
            if _keep_channel(rec, raw.schema_name(rec), options):
                raw.keep_ids.add(rec.id)
    elif isinstance(rec, Metadata):
        raw.metadata.append(rec)
    return 0


def _chunk_where(offset: int | None, t0: int, t1: int, start_ns: int | None) -> str:
    at = f"at byte {offset} " if offset is not None else ""
    if start_ns is None:
        return f"{at}(log times {t0}..{t1} ns)".strip()
    return f"{at}(t={(t0 - start_ns) / 1e9:.1f}..{(t1 - start_ns) / 1e9:.1f} s)".strip()


def _err(err: BaseException) -> str:
    text = str(err).strip() or type(err).__name__
    return f"{type(err).__name__}: {text}" if type(err).__name__ not in text else text


# --- topic selection ----------------------------------------------------------------------------

def _keep_channel(ch: Channel, schema_name: str, options: ReadOptions) -> bool:
    """Whether a channel's raw messages are worth keeping: mapped, or has an adapter."""
    mapped = set((options.mapping or {}).values())
    if ch.topic in mapped:
        return True
    if options.topics is not None and ch.topic not in options.topics:
        return False
    return adapter_for(schema_name) is not None


def _select(path: Path, raw: _Raw, sink: ProblemSink, options: ReadOptions, *, lenient: bool) -> dict[str, str]:
    """One topic per role: mapping first, else the unique best-priority candidate."""
    schemas = raw.topic_schemas()
    selection: dict[str, str] = {}
    missing = [t for t in (options.topics or []) if t not in schemas]
    if missing:
        raise UserError(path, f"topic(s) {', '.join(missing)} not in this log; topics: "
                              f"{', '.join(sorted(schemas)) or '(none)'}")
    for role, topic in (options.mapping or {}).items():
        if role not in ROLES:
            raise UserError(path, f"unknown role {role!r} in the topic mapping; roles: {', '.join(ROLES)}")
        if topic not in schemas:
            raise UserError(path, f"the {role} topic {topic} is not in this log; topics: "
                                  f"{', '.join(sorted(schemas)) or '(none)'}")
        adapter = adapter_for(schemas[topic])
        if adapter is None:
            raise UserError(path, f"no decoder for schema {schemas[topic] or '(none)'!r} of topic "
                                  f"{topic} (given as the {role} topic)", topic=topic)
        if adapter.role != role:
            raise UserError(path, f"topic {topic} (schema {schemas[topic]}) holds {adapter.role} "
                                  f"data, not {role}", topic=topic)
        selection[role] = topic
    taken = set(selection.values())
    for role in ROLES:
        if role in selection:
            continue
        cands = []
        for topic, schema in sorted(schemas.items()):
            if topic in taken or (options.topics is not None and topic not in options.topics):
                continue
            adapter = adapter_for(schema)
            if adapter is not None and adapter.role == role:
                cands.append((adapter.priority, topic, schema))
        if not cands:
            continue
        best = max(p for p, _, _ in cands)
        top = [(t, s) for p, t, s in cands if p == best]
        if len(top) > 1:
            listed = ", ".join(f"{t} ({s})" for t, s in top)
            msg = (f"several topics could be the {role} input: {listed}; choose one with "
                   f"--{role}-topic or a topic mapping file")
            if not lenient:
                raise UserError(path, msg)
            sink.report(msg)
        selection[role] = top[0][0]
    return selection


def missing_message(role: str, schemas: dict[str, str]) -> str:
    """The message for a log without a topic for ``role`` ("route"/"ego"), listing its topics."""
    topic, schema, _ = lf.TOPICS[role]
    listed = ", ".join(f"{t} ({s or 'no schema'})" for t, s in sorted(schemas.items())) or "none"
    what = "route" if role == "route" else "ego state"
    return (f"missing {topic}: no topic carries the {what} (schema {schema} or a supported "
            f"adapter); topics in the log: {listed}")


def _postprocess_hook() -> Callable[[DriveParts, ReadOptions], None] | None:
    try:
        adapters = importlib.import_module("replay.logs.adapters")  # may register more adapters on import
    except ImportError as err:  # a broken adapters package must not stop format-v1 logs
        warnings.warn(f"replay.logs.adapters could not be imported ({err}); third-party schemas unsupported")
        return None
    hook = getattr(adapters, "postprocess", None)
    return hook if callable(hook) else None


def _metadata(path: Path, raw: _Raw, sink: ProblemSink, validating: bool) -> dict[str, Any]:
    ours = [m for m in raw.metadata if m.name == lf.METADATA_NAME]
    record = dict(ours[0].metadata) if ours else None
    if record is not None and record.get("version") != lf.FORMAT_VERSION:
        if not validating:
            raise UserError(path, lf.unknown_version_message(record.get("version")))
    out: dict[str, Any] = dict(record or {})
    others = {m.name: dict(m.metadata) for m in raw.metadata if m.name != lf.METADATA_NAME}
    if others:
        out["mcap_metadata"] = others
    return out


# --- decoding -----------------------------------------------------------------------------------

def _decode(path: Path, raw: _Raw, selection: dict[str, str], sink: ProblemSink, options: ReadOptions,
            start_ns: int, validating: bool) -> tuple[DriveParts, dict[str, tuple[int, int]]]:
    factories = decoder_factories()
    decoders: dict[int, Callable[[bytes], Any] | None] = {}
    spans: dict[str, tuple[int, int]] = {}
    lo = None if options.start_s is None else start_ns + int(round(options.start_s * 1e9))
    hi = None if options.end_s is None else start_ns + int(round(options.end_s * 1e9))

    def records(role: str) -> Iterable[tuple[int, int, Any]]:
        """(index within topic, log_time, record) for the messages of the role's topic."""
        topic = selection.get(role)
        if topic is None:
            return
        msgs = raw.messages.get(topic, [])
        if msgs:
            spans[topic] = (min(m[0] for m in msgs), max(m[0] for m in msgs))
        schemas = raw.topic_schemas()
        adapter = adapter_for(schemas[topic]) if topic in schemas else None
        if adapter is None:
            return
        # Timestamps that go backwards (file order within the topic) are reported, skipped.
        bad = set()
        prev = None
        for i, (t, data, _) in enumerate(msgs):
            if data is None:  # stand-in for a message of a damaged chunk
                bad.add(i)
                continue
            if prev is not None and t < prev:
                sink.report(f"timestamp goes backwards: t={(t - start_ns) / 1e9:.3f} s after "
                            f"t={(prev - start_ns) / 1e9:.3f} s", topic, i)
                bad.add(i)
                continue
            prev = t
        first = 0
        if lo is not None and not validating:
            if role == "ego":
                first = next((i for i, m in enumerate(msgs) if m[0] >= lo), len(msgs))
            elif role in ("obstacles", "signals"):  # keep the snapshot in force at the start
                first = max(0, next((i for i, m in enumerate(msgs) if m[0] > lo), len(msgs)) - 1)
        for i in range(first, len(msgs)):
            t, data, cid = msgs[i]
            if i in bad:
                continue
            if hi is not None and t >= hi and role != "route" and not validating:
                break
            dec = decoders.get(cid, ...)
            if dec is ...:
                dec = _decoder(raw, cid, factories)
                decoders[cid] = dec
                if dec is None:
                    ch = raw.channels[cid]
                    sink.report(f"no decoder for message encoding {ch.message_encoding!r} "
                                f"(schema {raw.schema_name(ch)!r})", topic)
            if dec is None:
                continue
            try:
                msg = dec(data)
            except Exception as err:  # any decoder failure is a bad message, not a crash
                sink.report(f"cannot decode the message ({_err(err)})", topic, i)
                continue
            try:
                rec = adapter.decode(msg, t)
            except (ValueError, KeyError, TypeError, AttributeError, IndexError) as err:
                text = str(err) if isinstance(err, RecordError) else _err(err)
                sink.report(f"does not match schema {adapter.schema_name}: {text}", topic, i)
                continue
            yield i, t, rec

    # route: the first message (the format logs it once)
    route = None
    for _, _, rec in records("route"):
        if route is None:
            route = rec
            if not validating:
                break

    ego_topic = selection.get("ego")
    ego_recs, ego_t, ego_idx = [], [], []
    for i, t, rec in records("ego"):
        ego_recs.append(rec)
        ego_t.append(t)
        ego_idx.append(i)
    ego_cols = _columns(ego_recs, (), ("x", "y", "yaw", "v", "a"), ego_topic, ego_idx.__getitem__, sink)
    bad = ~(np.isfinite(ego_cols["x"]) & np.isfinite(ego_cols["y"]) & np.isfinite(ego_cols["yaw"])) \
        | np.isinf(ego_cols["v"]) | np.isinf(ego_cols["a"])
    for j in np.flatnonzero(bad):
        sink.report("NaN or infinite pose, speed or acceleration", ego_topic, ego_idx[j])
    keep = ~bad
    ego_cols["t"] = (np.asarray(ego_t, dtype=np.int64) - start_ns) / 1e9
    ego = pl.DataFrame({k: ego_cols[k] for k in EGO_SCHEMA}, schema=EGO_SCHEMA)
    if bad.any():
        ego = ego.filter(pl.Series(keep))

    obs_topic = selection.get("obstacles")
    all_objs: list = []
    obs_t, obs_counts, obs_idx = [], [], []
    for i, t, objects in records("obstacles"):
        obs_t.append(t)
        obs_counts.append(len(objects))
        obs_idx.append(i)
        all_objs.extend(objects)
    snap = np.repeat(np.arange(len(obs_t)), obs_counts)
    oc = _columns(all_objs, ("id", "kind"), ("x", "y", "yaw", "v", "length", "width"), obs_topic,
                  lambda j: obs_idx[int(snap[j])], sink)
    bad_snaps: dict[int, str] = {}
    bad = ~(np.isfinite(oc["x"]) & np.isfinite(oc["y"]) & np.isfinite(oc["yaw"])
            & np.isfinite(oc["length"]) & np.isfinite(oc["width"])) | np.isinf(oc["v"])
    for j in np.flatnonzero(bad):
        bad_snaps.setdefault(int(snap[j]), f"object {oc['id'][j]}: NaN or infinite value")
    if len(all_objs):
        ids = pl.DataFrame({"snap": snap, "id": oc["id"]}, schema={"snap": pl.Int64, "id": pl.Utf8})
        dup = ids.filter(ids.is_duplicated())
        for row in dup.unique(subset=["snap"], keep="first", maintain_order=True).iter_rows():
            bad_snaps.setdefault(int(row[0]), f"object id {row[1]!r} appears twice in one snapshot")
    for j in sorted(bad_snaps):
        sink.report(bad_snaps[j], obs_topic, obs_idx[j])
    obs_times_all = (np.asarray(obs_t, dtype=np.int64) - start_ns) / 1e9
    keep_snap = np.ones(len(obs_t), dtype=bool)
    keep_snap[list(bad_snaps)] = False
    keep = keep_snap[snap] if len(snap) else np.zeros(0, dtype=bool)
    oc["t"] = obs_times_all[snap] if len(snap) else np.zeros(0)
    obstacles = pl.DataFrame({k: oc[k] for k in OBSTACLE_SCHEMA}, schema=OBSTACLE_SCHEMA)
    if not keep.all():
        obstacles = obstacles.filter(pl.Series(keep))
    obs_times = obs_times_all[keep_snap]

    sig_cols: dict[str, list] = {k: [] for k in SIGNAL_SPAT_SCHEMA}
    sig_times: list[float] = []
    sig_topic = selection.get("signals")
    for i, t, signals in records("signals"):
        ts = (t - start_ns) / 1e9
        ids = [s["id"] for s in signals]
        if len(set(ids)) != len(ids):
            sink.report("a signal id appears twice in one snapshot", sig_topic, i)
            continue
        if not all(_finite(s["s_m"]) for s in signals):
            sink.report("NaN or infinite signal s_m", sig_topic, i)
            continue
        early = [s["id"] for s in signals if s.get("likely_end_s") is not None
                 and s.get("min_end_s") is not None and s["likely_end_s"] < s["min_end_s"]]
        if early:
            sink.report(f"signal {early[0]!r}: likely_end_s is before min_end_s (the likely end of a "
                        f"state cannot come before its earliest end)", sig_topic, i)
            continue
        sig_times.append(ts)
        for s in signals:
            sig_cols["t"].append(ts)
            sig_cols["id"].append(s["id"])
            sig_cols["s_m"].append(s["s_m"])
            sig_cols["state"].append(s["state"])
            for key in lf.SPAT_FIELDS:
                sig_cols[key].append(s.get(key))

    # File order is time order within each topic (backwards steps were dropped above); the
    # stable sort only matters for topics written by several channels.
    ego = ego.sort("t", maintain_order=True)
    obstacles = obstacles.sort("t", maintain_order=True)
    signals = pl.DataFrame(sig_cols, schema=SIGNAL_SPAT_SCHEMA).sort("t", maintain_order=True)
    parts = DriveParts(path=path, route=route, ego=ego, obstacles=obstacles,
                       obstacle_times=np.sort(obs_times),
                       signals=signals, signal_times=np.sort(np.asarray(sig_times, dtype=float)),
                       start_time_ns=start_ns)
    if lo is not None and ego.height == 0 and ego_topic is not None and not validating:
        raise UserError(path, f"no {ego_topic} messages in the chosen time window "
                              f"(the log lasts {((raw.end_ns or start_ns) - start_ns) / 1e9:.1f} s)",
                        topic=ego_topic)
    return parts, spans


def _columns(recs: list, str_keys: tuple[str, ...], num_keys: tuple[str, ...], topic: str | None,
             index_of: Callable[[int], int], sink: ProblemSink) -> dict[str, Any]:
    """Columns of record dicts: strings as polars Series, numbers as float arrays."""
    out: dict[str, Any] = {}
    try:
        for k in str_keys:
            col = [r[k] for r in recs]
            if not set(map(type, col)) <= {str}:  # e.g. integer ids from an adapter
                col = [str(c) for c in col]
            out[k] = pl.Series(k, col, dtype=pl.Utf8)
        for k in num_keys:
            out[k] = np.array([r[k] for r in recs], dtype=float)
    except (KeyError, TypeError, ValueError) as err:
        # Only a faulty adapter gets here (v1 records are checked); find the record to name it.
        for j, r in enumerate(recs):
            try:
                [str(r[k]) for k in str_keys] + [float(r[k]) for k in num_keys]
            except (KeyError, TypeError, ValueError) as err2:
                raise UserError(sink.path, f"adapter returned a bad record ({_err(err2)})",
                                topic=topic, index=index_of(j)) from None
        raise UserError(sink.path, f"adapter returned bad records ({_err(err)})", topic=topic) from None
    return out


def _decoder(raw: _Raw, cid: int, factories: list) -> Callable[[bytes], Any] | None:
    ch = raw.channels[cid]
    schema = raw.schemas.get(ch.schema_id)
    for factory in factories:
        try:
            dec = factory.decoder_for(ch.message_encoding, schema)
        except Exception:  # a factory that chokes on a foreign schema is not ours to fix
            dec = None
        if dec is not None:
            return dec
    return None


def _finite(x: Any) -> bool:
    try:
        return math.isfinite(x)
    except TypeError:
        return False


def _consistency(parts: DriveParts, sink: ProblemSink, selection: dict[str, str]) -> None:
    """Route consistency and signals within the route (after any post-processing)."""
    if parts.route is None:
        return
    rt = selection.get("route", lf.TOPIC_ROUTE)
    for problem in lf.route_problems(parts.route):
        sink.report(problem, rt, 0)
    length = lf.route_length(parts.route)
    if parts.signals.height and length > 0:
        bad = parts.signals.filter((pl.col("s_m") < 0) | (pl.col("s_m") > length))
        if bad.height:
            row = bad.row(0, named=True)
            sink.report(f"signal {row['id']!r} has its stop line at s_m={row['s_m']:.1f}, outside "
                        f"the route (0..{length:.1f} m)", selection.get("signals", lf.TOPIC_SIGNALS))
