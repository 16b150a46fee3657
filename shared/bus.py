"""An in-process bus with the contract of :class:`deckland.shared.service.Service` over zenoh, for the lockstep
simulation: topics from :mod:`deckland.shared.graph`, a publisher per (topic, key), subscriptions that keep the
latest message with its receive time (``Received``) or queue every message (``Queue``).

Delivery is immediate (a message published at ``now`` is seen by every consumer ticking at or after ``now``: zenoh
on loopback takes ~1 ms). The bus records which node subscribed and published what, so a test can hold the lockstep's
wiring to the graph's declarations."""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable
from typing import Any, Generic, TypeVar

from .graph import Topic

T = TypeVar("T")


class Latest(Generic[T]):
    """The latest message on a key and its receive time (``Received`` in the services)."""

    __slots__ = ("msg", "recv_s", "count")

    def __init__(self) -> None:
        self.msg: T | None = None
        self.recv_s = -math.inf
        self.count = 0

    def put(self, msg: T, now: float) -> None:
        self.msg, self.recv_s = msg, now
        self.count += 1

    def get(self, now: float, max_age_s: float) -> T | None:
        return self.msg if self.msg is not None and now - self.recv_s <= max_age_s else None


class Inbox(Generic[T]):
    """Every message on a key since the last drain (``Queue`` in the services)."""

    __slots__ = ("items",)

    def __init__(self) -> None:
        self.items: list[T] = []

    def put(self, msg: T, now: float) -> None:
        self.items.append(msg)

    def drain(self) -> list[T]:
        out, self.items = self.items, []
        return out


class BusPublisher(Generic[T]):
    __slots__ = ("topic", "key", "_sinks")

    def __init__(self, topic: Topic[Any], key: str, sinks: list[Any]) -> None:
        self.topic, self.key, self._sinks = topic, key, sinks

    def put(self, msg: T, now: float) -> None:
        if type(msg) is not self.topic.schema:
            raise TypeError(f"{self.key} carries {self.topic.schema.__name__}, not {type(msg).__name__}")
        for sink in self._sinks:
            sink.put(msg, now)


class _Callback:
    __slots__ = ("fn",)

    def __init__(self, fn: Callable[[Any, float], None]) -> None:
        self.fn = fn

    def put(self, msg: Any, now: float) -> None:
        self.fn(msg, now)


class LocalBus:
    """Topics by concrete key (no wildcards: the lockstep knows its vehicle and rovers)."""

    def __init__(self) -> None:
        self._sinks: dict[str, list[Any]] = defaultdict(list)
        self.subscriptions: dict[str, set[str]] = defaultdict(set)  # node -> topic names
        self.publications: dict[str, set[str]] = defaultdict(set)

    def _sub(self, node: str, topic: Topic[Any], sink: Any, key_values: dict[str, str]) -> None:
        self.subscriptions[node].add(topic.name)
        self._sinks[topic.key_for(**key_values)].append(sink)

    def latest(self, node: str, topic: Topic[Any], **key_values: str) -> Latest[Any]:
        holder: Latest[Any] = Latest()
        self._sub(node, topic, holder, key_values)
        return holder

    def inbox(self, node: str, topic: Topic[Any], **key_values: str) -> Inbox[Any]:
        box: Inbox[Any] = Inbox()
        self._sub(node, topic, box, key_values)
        return box

    def callback(self, node: str, topic: Topic[Any], fn: Callable[[Any, float], None], **key_values: str) -> None:
        self._sub(node, topic, _Callback(fn), key_values)

    def publisher(self, node: str, topic: Topic[Any], **key_values: str) -> BusPublisher[Any]:
        """Declare after the subscriptions are made (the sinks list is shared, so later ones are seen too)."""
        self.publications[node].add(topic.name)
        key = topic.key_for(**key_values)
        return BusPublisher(topic, key, self._sinks[key])
