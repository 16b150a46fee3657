"""The wire codec: JSON via msgspec, validated against the topic's schema on decode.

JSON keeps the wire readable (zenoh tools, the browser) and lets the recorder store payloads unchanged as MCAP
``json`` messages. Decoding checks types, rejects unknown fields and non-finite floats (see ``Message``).
"""

from __future__ import annotations

from typing import TypeVar

import msgspec

from .messages import Message

T = TypeVar("T", bound=msgspec.Struct)

_encoder = msgspec.json.Encoder()
_decoders: dict[type, msgspec.json.Decoder] = {}


class DecodeError(ValueError):
    """A payload that does not match its schema. The message says what is wrong."""


def encode(msg: msgspec.Struct) -> bytes:
    return _encoder.encode(msg)


def decode(data: bytes | bytearray | memoryview, cls: type[T]) -> T:
    dec = _decoders.get(cls)
    if dec is None:
        dec = _decoders[cls] = msgspec.json.Decoder(cls)
    try:
        return dec.decode(data)
    except (msgspec.DecodeError, msgspec.ValidationError, ValueError, TypeError) as exc:
        raise DecodeError(f"invalid {cls.__name__}: {exc}") from exc


def json_schema(cls: type[Message]) -> dict:
    """JSON Schema of one message class (``"type": "object"`` at the top, as Foxglove wants)."""
    schema = msgspec.json.schema(cls)
    defs = schema.pop("$defs", {})
    ref = schema.get("$ref")
    if ref:
        top = dict(defs.pop(ref.split("/")[-1]))
        if defs:
            top["$defs"] = defs
        return top
    return schema
