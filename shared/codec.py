"""The wire codec: JSON via msgspec, validated against the topic's schema on decode.

JSON keeps the wire readable (zenoh tools, the browser) and lets the recorder store payloads unchanged as MCAP
``json`` messages. Decoding checks types, rejects unknown fields, non-finite floats (see ``Message``) and values
outside each field's physical bounds (msgspec constraints, in C), then the message's cross-field checks
(``Message.check_consistency``). Anything else than a valid, in-range message raises :class:`DecodeError`.
"""

from __future__ import annotations

from typing import Any, TypeVar, cast

import msgspec

from .messages import Message

T = TypeVar("T", bound=msgspec.Struct)

_encoder = msgspec.json.Encoder()
_decoders: dict[type, msgspec.json.Decoder[Any]] = {}
_cross: dict[type, bool] = {}


class DecodeError(ValueError):
    """A payload that does not match its schema. The message says what is wrong."""


def encode(msg: msgspec.Struct) -> bytes:
    return _encoder.encode(msg)


def decode(data: bytes | bytearray | memoryview, cls: type[T]) -> T:
    dec: msgspec.json.Decoder[T] | None = _decoders.get(cls)
    if dec is None:
        dec = _decoders[cls] = msgspec.json.Decoder(cls)
        _cross[cls] = issubclass(cls, Message) and cls.check_consistency is not Message.check_consistency
    try:
        msg = dec.decode(data)
        if _cross[cls]:  # only the classes that have cross-field checks pay for the call
            cast(Message, msg).check_consistency()
        return msg
    # RecursionError: msgspec guards its own depth, kept for safety; OverflowError/ArithmeticError: the same
    except (msgspec.DecodeError, msgspec.ValidationError, ValueError, TypeError, ArithmeticError,
            RecursionError) as exc:
        raise DecodeError(f"invalid {cls.__name__}: {exc}") from exc


def validate(msg: T) -> T:
    """The checks a subscriber's :func:`decode` makes (types, finiteness, bounds, cross-field), for a message
    built in Python from untrusted input before it is published. Returns the message; raises DecodeError."""
    return decode(_encoder.encode(msg), type(msg))


def json_schema(cls: type[Message]) -> dict[str, Any]:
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
