"""Pure decisions of the recorder (no I/O, no clock reads, no zenoh, no mcap).

- :func:`classify`: which channel a received payload goes to, with which schema and publish time.
- :func:`schema_json`: the MCAP schema bytes of a message class (JSON Schema, ``"type": "object"``).
- :func:`log_file_name`: file names carry date, time (UTC), vehicle id and scope.
- :class:`RotationPolicy`: when to start a new file (size, duration) and when to flush / fsync.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from functools import lru_cache

import msgspec
from deckland.shared.codec import DecodeError, decode, json_schema
from deckland.shared.graph import schema_for_key
from deckland.shared.messages import Message

#: topic prefix of payloads that failed their topic's schema (recorded schemaless, for debugging)
INVALID_PREFIX = "invalid/"
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"


class _Stamp(msgspec.Struct):
    stamp_s: float | None = None


_stamp_decoder = msgspec.json.Decoder(_Stamp)


@dataclass(frozen=True, slots=True)
class Entry:
    """Where one received payload goes. ``schema`` None = schemaless JSON channel (schema id 0)."""

    topic: str
    schema: type[Message] | None
    publish_time_s: float | None  # the message's stamp_s, None if it has none
    kind: str  # "ok" (validated against its schema), "schemaless", "invalid", "unchecked"


@lru_cache(maxsize=4096)
def _schema_of(key: str) -> type[Message] | None:
    return schema_for_key(key)


def _json_stamp(payload: bytes) -> tuple[bool, float | None]:
    """(is JSON, stamp_s if it is an object with a numeric stamp_s)."""
    try:
        st = _stamp_decoder.decode(payload)
        return True, st.stamp_s
    except (msgspec.ValidationError, msgspec.DecodeError):
        pass
    try:
        msgspec.json.decode(payload)
    except msgspec.DecodeError:
        return False, None
    return True, None


def classify(key: str, payload: bytes, validate: bool = True) -> Entry | None:
    """Decide the channel of a payload received on ``key``; None = not JSON, skip (the caller counts it)."""
    cls = _schema_of(key)
    if cls is not None and validate:
        try:
            msg = decode(payload, cls)
        except DecodeError:
            is_json, stamp = _json_stamp(payload)
            return Entry(INVALID_PREFIX + key, None, stamp, "invalid") if is_json else None
        return Entry(key, cls, msg.stamp_s, "ok")
    is_json, stamp = _json_stamp(payload)
    if not is_json:
        return None
    if cls is not None:
        return Entry(key, cls, stamp, "unchecked")
    return Entry(key, None, stamp, "schemaless")


@lru_cache(maxsize=64)
def schema_json(cls: type[Message]) -> bytes:
    return json.dumps(json_schema(cls), separators=(",", ":")).encode()


def schema_name(cls: type[Message]) -> str:
    return f"deckland.{cls.__name__}"


def log_file_name(vehicle: str, scope: str, start_s: float, index: int) -> str:
    """``deckland_<YYYYmmdd>_<HHMMSS>_<vehicle>_<scope>_<index>.mcap`` (UTC)."""
    stamp = time.strftime("%Y%m%d_%H%M%S", time.gmtime(start_s))
    scope_part = "" if scope == vehicle else f"_{scope}"
    return f"deckland_{stamp}_{vehicle}{scope_part}_{index:03d}.mcap"


@dataclass
class RotationPolicy:
    max_size_bytes: int
    max_duration_s: float
    flush_period_s: float
    fsync_period_s: float  # 0 = never

    def rotate_due(self, size_bytes: int, opened_s: float, now: float) -> bool:
        return size_bytes >= self.max_size_bytes or now - opened_s >= self.max_duration_s

    def flush_due(self, last_flush_s: float, now: float) -> bool:
        return now - last_flush_s >= self.flush_period_s

    def fsync_due(self, last_fsync_s: float, now: float) -> bool:
        return self.fsync_period_s > 0 and now - last_fsync_s >= self.fsync_period_s
