"""Reading deckland MCAP logs, complete or truncated (a recorder killed mid-file leaves no summary or footer).

:func:`walk_records` is a tolerant sequential record walker: it reads records until the file ends or a record is
incomplete or corrupt, and reports where and why it stopped. Chunks are opened and CRC-checked, so a chunk cut by
the truncation is dropped whole, never half-parsed. :func:`iter_messages` / :func:`load_messages` build on it and
are what the log tools use, so every tool works on a crashed log without recovering it first.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk

MAGIC = b"\x89MCAP0\r\n"

_DATA_RECORDS: dict[int, Any] = {
    Opcode.HEADER: Header,
    Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel,
    Opcode.METADATA: Metadata,
    Opcode.ATTACHMENT: Attachment,
    Opcode.DATA_END: DataEnd,
    Opcode.FOOTER: Footer,
}


class LogError(ValueError):
    """The file is not an MCAP log (bad magic) or cannot be read at all."""


@dataclass
class WalkResult:
    """How a walk over a file ended."""

    complete: bool = False  # reached DataEnd (the data section is intact)
    has_footer: bool = False
    stopped_at: int = 0  # byte offset where reading stopped
    reason: str = ""  # why it stopped before the end, "" if complete
    records: int = 0
    dropped_chunks: int = 0


def _parse(opcode: int, body: bytes) -> Any:
    stream = ReadDataStream(BytesIO(body))
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(body))
    if opcode == Opcode.CHUNK:
        return Chunk.read(stream)
    cls = _DATA_RECORDS.get(opcode)
    return cls.read(stream) if cls is not None else None  # indexes, statistics, ... are rebuilt, not needed


def walk_records(src: str | Path | IO[bytes], result: WalkResult | None = None) -> Iterator[Any]:
    """Yield Header, Schema, Channel, Message, Metadata, Attachment records in file order (chunks opened),
    stopping quietly at the first incomplete or corrupt record. ``result`` (if given) says how it ended."""
    res = result if result is not None else WalkResult()
    own = isinstance(src, str | Path)
    fh: IO[bytes] = open(src, "rb") if isinstance(src, str | Path) else src  # noqa: SIM115
    try:
        magic = fh.read(len(MAGIC))
        if magic != MAGIC:
            raise LogError(f"{src}: not an MCAP file (magic {magic!r})")
        offset = len(MAGIC)
        while True:
            head = fh.read(9)
            if len(head) == 0:
                res.reason = res.reason or "end of file before the data-end record"
                break
            if len(head) < 9:
                res.reason = f"truncated record header at byte {offset}"
                break
            opcode, length = struct.unpack("<BQ", head)
            if length > (1 << 34):
                res.reason = f"implausible record length {length} at byte {offset}"
                break
            body = fh.read(length)
            if len(body) < length:
                res.reason = f"truncated record (opcode 0x{opcode:02x}, {len(body)}/{length} bytes) at byte {offset}"
                break
            try:
                rec = _parse(opcode, body)
                inner = breakup_chunk(rec, validate_crc=True) if isinstance(rec, Chunk) else None
            except (McapError, struct.error, ValueError, UnicodeDecodeError, IndexError) as exc:
                if opcode == Opcode.CHUNK:
                    res.dropped_chunks += 1
                res.reason = f"corrupt record (opcode 0x{opcode:02x}) at byte {offset}: {exc}"
                break
            offset += 9 + length
            res.stopped_at = offset
            if inner is not None:
                for r in inner:
                    if isinstance(r, Schema | Channel | Message):
                        res.records += 1
                        yield r
                continue
            if rec is None:
                continue
            if isinstance(rec, DataEnd):
                res.complete = True
                continue
            if isinstance(rec, Footer):
                res.has_footer = True
                res.reason = ""
                break
            res.records += 1
            yield rec
        if res.complete and not res.has_footer and res.reason.startswith("end of file"):
            res.reason = "no footer"
    finally:
        if own:
            fh.close()


@dataclass
class LogMessage:
    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    schema_name: str = ""
    sequence: int = 0

    @property
    def log_time_s(self) -> float:
        return self.log_time_ns * 1e-9

    def json(self) -> Any:
        return json.loads(self.data)


@dataclass
class LogContents:
    """Everything :func:`read_log` found in one file."""

    path: Path
    messages: list[LogMessage] = field(default_factory=list)
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    walk: WalkResult = field(default_factory=WalkResult)
    orphans: int = 0  # messages whose channel record was lost

    def topics(self) -> list[str]:
        return sorted({m.topic for m in self.messages})

    def by_topic(self) -> dict[str, list[LogMessage]]:
        out: dict[str, list[LogMessage]] = {}
        for m in self.messages:
            out.setdefault(m.topic, []).append(m)
        return out


def topic_matcher(patterns: Iterable[str] | None) -> Any:
    pats = list(patterns or [])
    if not pats:
        return lambda topic: True
    import zenoh  # key-expression semantics (*, **) exactly as zenoh has them

    kes = [zenoh.KeyExpr(p) for p in pats]

    def match(topic: str) -> bool:
        try:
            ke = zenoh.KeyExpr(topic)
        except Exception:  # not a valid key expression (e.g. a foreign topic name)
            return topic in pats
        return any(k.intersects(ke) for k in kes)
    return match


def read_log(path: str | Path, topics: Iterable[str] | None = None, sort: bool = True) -> LogContents:
    """Read every complete message of a log (complete or truncated), optionally only ``topics`` (zenoh key
    expressions), sorted by log time (stable) unless ``sort`` is False."""
    out = LogContents(path=Path(path))
    match = topic_matcher(topics)
    for rec in walk_records(path, out.walk):
        if isinstance(rec, Schema):
            out.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            out.channels[rec.id] = rec
        elif isinstance(rec, Metadata):
            out.metadata.append(rec)
        elif isinstance(rec, Message):
            ch = out.channels.get(rec.channel_id)
            if ch is None:
                out.orphans += 1
                continue
            if not match(ch.topic):
                continue
            sch = out.schemas.get(ch.schema_id)
            out.messages.append(LogMessage(ch.topic, rec.log_time, rec.publish_time, rec.data,
                                           sch.name if sch else "", rec.sequence))
    if sort:
        out.messages.sort(key=lambda m: m.log_time_ns)
    return out


def decoded(msgs: Iterable[LogMessage]) -> list[tuple[float, dict]]:
    """(log time s, JSON object) of each message that parses as a JSON object."""
    out = []
    for m in msgs:
        try:
            obj = json.loads(m.data)
        except ValueError:
            continue
        if isinstance(obj, dict):
            out.append((m.log_time_s, obj))
    return out


def read_logs(paths: Iterable[str | Path], topics: Iterable[str] | None = None) -> LogContents:
    """Several files (a rotated chain) read as one log: messages merged by log time; ``walk.has_footer`` only if
    every file has one; ``walk.reason`` names the files that stopped early."""
    files = [Path(p) for p in paths]
    if len(files) == 1:
        return read_log(files[0], topics)
    topics = list(topics or [])
    out = LogContents(path=files[0], walk=WalkResult(complete=True, has_footer=True))
    reasons = []
    for p in files:
        one = read_log(p, topics, sort=False)
        out.messages.extend(one.messages)
        out.metadata.extend(one.metadata)
        out.orphans += one.orphans
        out.walk.records += one.walk.records
        out.walk.dropped_chunks += one.walk.dropped_chunks
        out.walk.complete &= one.walk.complete
        out.walk.has_footer &= one.walk.has_footer
        if not one.walk.has_footer:
            reasons.append(f"{p.name}: {one.walk.reason}")
    out.walk.reason = "; ".join(reasons)
    out.messages.sort(key=lambda m: m.log_time_ns)
    return out
