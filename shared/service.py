"""The thin runtime every service adapter uses: zenoh session, liveliness token, heartbeat, typed subscriptions
with counted rejection of bad payloads, live parameters, and a fixed-rate loop with a clean shutdown path.

An adapter looks like::

    def run(ctx: ServiceContext) -> int:
        svc = Service(ctx, params=ControllerParams())
        core = Controller(svc.params)
        deck = svc.subscribe(graph.DECK_STATE)                          # latest value, decoded as DeckState
        out = svc.publisher(graph.VELOCITY_COMMAND, vehicle=ctx.vehicle)  # the topic's QoS
        svc.on_params(lambda p: core.set_params(p))

        def tick(now: float) -> None:
            out.put(core.step(Inputs(deck=deck.get(now)), now))

        return svc.run(tick, rate_hz=25.0)

Zenoh callbacks only decode and store; all core work happens in the loop thread, so cores need no locks.
"""

from __future__ import annotations

import argparse
import collections
import logging
import os
import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from . import graph, keys
from .codec import DecodeError, decode, encode
from .messages import Health, HealthStatus, Message, ParamState, ParamUpdate, ParamUpdateResult
from .params import ParamError, Params, as_dict, definitions, update
from .sdnotify import sd_notify
from .zenoh_config import ZenohSettings, open_session

T = TypeVar("T", bound=Message)
P = TypeVar("P", bound=Params)


@dataclass
class ServiceContext:
    """What a service gets from the command line and config file."""

    name: str  # service name, e.g. "controller"
    scope: str  # key scope: vehicle id, rover name, "platform", "sim" or "ground"
    vehicle: str  # vehicle id
    zenoh: ZenohSettings
    args: argparse.Namespace = field(default_factory=argparse.Namespace)
    config: dict[str, Any] = field(default_factory=dict)  # this service's section of the config file
    check_only: bool = False  # `deckland run NAME --check` and the SIL launcher: validate, then stop

    def validated(self) -> None:
        """Called by an adapter once its options and parameters are checked, before anything with a side effect
        (sockets, files, zenoh); in a check run this ends the start cleanly."""
        if self.check_only:
            raise CheckOnly(self.name)


class CheckOnly(Exception):  # noqa: N818 (a signal, not an error)
    """A check run got past the validation of its options, config and parameters."""


class Received(Generic[T]):
    """Latest value of one subscribed topic, with its local receive time (``time.time()``)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._msg: T | None = None
        self._recv_s = 0.0
        self.count = 0

    def _set(self, msg: T, recv_s: float) -> None:
        with self._lock:
            self._msg, self._recv_s = msg, recv_s
            self.count += 1

    def latest(self) -> tuple[T | None, float]:
        with self._lock:
            return self._msg, self._recv_s

    def get(self, now: float | None = None, max_age_s: float | None = None) -> T | None:
        """The latest message, or None if none yet or (given max_age_s) older than that by receive time."""
        msg, recv = self.latest()
        if msg is None:
            return None
        if max_age_s is not None and now is not None and now - recv > max_age_s:
            return None
        return msg


class Queue(Generic[T]):
    """Every message of one subscribed topic (commands, events), drained by the loop thread."""

    def __init__(self, maxsize: int = 1000) -> None:
        self._q: queue.Queue[tuple[T, float]] = queue.Queue(maxsize)
        self.dropped = 0

    def _put(self, msg: T, recv_s: float) -> None:
        try:
            self._q.put_nowait((msg, recv_s))
        except queue.Full:
            self.dropped += 1

    def drain(self) -> list[tuple[T, float]]:
        out = []
        while True:
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                return out


class AliveWatch:
    """Which of some services are alive: holding their liveliness token *and* heard from (their 1 Hz Health)
    within ``heartbeat_timeout_s``. The token goes at once when a process dies; the heartbeat catches one that is
    stopped or hung (its token lives on until zenoh's lease expires). Updated from zenoh's threads.

    ``peers``: name -> (scope, service) of each one watched (:func:`deckland.shared.graph.watched`), or a tuple of
    service names in ``scope``; ``token_only``: the names whose token alone counts (across the radio link, where a
    saturated link holds Health back: :func:`deckland.shared.graph.watched_across_the_link`)."""

    def __init__(self, scope: str, peers: tuple[str, ...] | dict[str, tuple[str, str]],
                 heartbeat_timeout_s: float = 2.5, token_only: frozenset[str] = frozenset()) -> None:
        self.peers = peers if isinstance(peers, dict) else {n: (scope, n) for n in peers}
        self.token_only = token_only
        self.scopes = tuple(dict.fromkeys(sc for sc, _ in self.peers.values()))
        self._names = {key: name for name, key in self.peers.items()}
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self._alive = dict.fromkeys(self.peers, False)
        self._seen: set[str] = set()
        self._heard_s = dict.fromkeys(self.peers, -float("inf"))
        self._lock = threading.Lock()
        self.losses = collections.Counter[str]()

    def _on_sample(self, sample: Any) -> None:
        name = self._names.get(keys.parse_alive(str(sample.key_expr)) or ("", ""))
        if name is None:
            return
        up = str(sample.kind).endswith("PUT")
        with self._lock:
            if self._alive[name] and not up:
                self.losses[name] += 1
            self._alive[name] = up
            if up:
                self._seen.add(name)
                self._heard_s[name] = time.time()  # a new token counts as a sign of life

    def _on_health(self, msg: Health, recv_s: float) -> None:
        name = self._names.get((msg.scope, msg.service))
        if name is not None:
            with self._lock:
                self._heard_s[name] = recv_s

    def snapshot(self, now: float | None = None) -> dict[str, bool]:
        now = time.time() if now is None else now
        with self._lock:
            return {n: up and (n in self.token_only or now - self._heard_s[n] <= self.heartbeat_timeout_s)
                    for n, up in self._alive.items()}

    def gone(self, name: str) -> bool:
        """Its token was held and is gone now: the process died (or its session closed). Not the heartbeat: a
        late Health under load is no reason to act, and a service never seen yet is not *gone*."""
        with self._lock:
            return name in self._seen and not self._alive[name]


class Publisher(Generic[T]):
    """Publishes one topic's messages on one key, with the topic's QoS; refuses a message of another schema."""

    def __init__(self, svc: Service, topic: graph.Topic[T], key: str, count: bool = True) -> None:
        self.key = key
        self.topic = topic
        self._pub = svc.session.declare_publisher(key, **topic.qos.publisher_options())
        self._svc = svc
        self._count = count
        self._tx_name = f"tx:{topic.name}"

    def put(self, msg: T) -> None:
        if type(msg) is not self.topic.schema:
            raise TypeError(f"{self.key} carries {self.topic.schema.__name__}, not {type(msg).__name__}")
        self._pub.put(encode(msg))
        if self._count:
            self._svc.counters["tx"] += 1
            self._svc.counters[self._tx_name] += 1  # per topic: what a recorder should hold (tests count it)


class Service:
    """Runtime of one service process. See the module docstring."""

    HEARTBEAT_PERIOD_S = 1.0
    PARAMS_REPUBLISH_S = 5.0

    def __init__(self, ctx: ServiceContext, params: Params | None = None, session: Any = None) -> None:
        ctx.validated()
        self.ctx = ctx
        self.name = ctx.name
        self.scope = ctx.scope
        self.log = logging.getLogger(f"deckland.{ctx.name}")
        self.counters: collections.Counter[str] = collections.Counter()
        self.status: HealthStatus = "starting"
        self.detail = ""
        self.started_s = time.time()
        self._stop = threading.Event()
        self._owns_session = session is None
        self.session = session if session is not None else open_session(ctx.zenoh)
        self._zenoh_objects: list[Any] = []
        self._token = self.session.liveliness().declare_token(keys.alive(self.scope, self.name))
        me = {"scope": self.scope, "service": self.name}
        self._health_pub = Publisher(self, graph.HEALTH, graph.HEALTH.key_for(**me), count=False)
        self._reject_log_s: dict[str, float] = {}
        # parameters
        self._params = params
        self._params_rev = 0
        self._params_cbs: list[Callable[[Any], None]] = []
        self._param_updates: Queue[ParamUpdate] = Queue()
        if params is not None:
            self._params_pub = Publisher(self, graph.PARAMS, graph.PARAMS.key_for(**me), count=False)
            self._params_result_pub = Publisher(self, graph.PARAMS_RESULT, graph.PARAMS_RESULT.key_for(**me),
                                                count=False)
            self._zenoh_objects.append(self.session.declare_queryable(self._params_pub.key, self._on_params_query))
            self.subscribe_queue(graph.PARAMS_SET, into=self._param_updates, **me)

    # ------------------------------------------------------------------ subscriptions
    def _decoder(self, key: str, cls: type[T], sink: Callable[[T, float], None],
                 callback: Callable[[T, float], None] | None) -> Callable[[Any], None]:
        def handler(sample: Any) -> None:
            now = time.time()
            try:
                msg = decode(sample.payload.to_bytes(), cls)
            except DecodeError as exc:
                self.counters["rejected"] += 1
                self.counters[f"rejected:{cls.__name__}"] += 1
                last = self._reject_log_s.get(key, 0.0)
                if now - last > 5.0:
                    self._reject_log_s[key] = now
                    self.log.warning("rejected payload on %s: %s (%d rejected so far)",
                                     sample.key_expr, exc, self.counters["rejected"])
                return
            self.counters["rx"] += 1
            sink(msg, now)
            if callback is not None:
                try:
                    callback(msg, now)
                except Exception:  # a bug in a callback must not kill zenoh's thread
                    self.counters["callback_errors"] += 1
                    self.log.exception("callback for %s failed", key)
        return handler

    def subscribe(self, topic: graph.Topic[T], callback: Callable[[T, float], None] | None = None,
                  **key_values: str) -> Received[T]:
        """Keep the latest valid message of ``topic`` on its key for ``key_values`` (``graph.ANY``: a wildcard),
        decoded as the topic's schema; ``callback(msg, recv_s)`` runs in zenoh's thread for each."""
        key = topic.key_for(**key_values)
        holder: Received[T] = Received()
        sub = self.session.declare_subscriber(key, self._decoder(key, topic.schema, holder._set, callback))
        self._zenoh_objects.append(sub)
        return holder

    def subscribe_queue(self, topic: graph.Topic[T], into: Queue[T] | None = None, **key_values: str) -> Queue[T]:
        """Queue every valid message of ``topic`` for the loop thread (commands, events)."""
        key = topic.key_for(**key_values)
        q: Queue[T] = into if into is not None else Queue()
        sub = self.session.declare_subscriber(key, self._decoder(key, topic.schema, q._put, None))
        self._zenoh_objects.append(sub)
        return q

    def watch_alive(self, peers: dict[str, tuple[str, str]], heartbeat_timeout_s: float = 2.5,
                    token_only: frozenset[str] = frozenset()) -> AliveWatch:
        """Follow ``peers`` (name -> (scope, service), :func:`graph.watched`): their liveliness tokens (a process
        that dies loses its token at once) and their Health heartbeats (a stopped or hung one goes quiet; not for
        ``token_only``)."""
        watch = AliveWatch("", peers, heartbeat_timeout_s, token_only)
        for scope in watch.scopes:
            self._zenoh_objects.append(self.session.liveliness().declare_subscriber(
                f"{graph.ROOT}/{keys.check_segment(scope)}/alive/*", watch._on_sample, history=True))
            self.subscribe(graph.HEALTH, watch._on_health, scope=scope, service=graph.ANY)
        return watch

    def publisher(self, topic: graph.Topic[T], **key_values: str) -> Publisher[T]:
        return Publisher(self, topic, topic.key_for(**key_values))

    def put(self, topic: graph.Topic[T], msg: T, **key_values: str) -> None:
        """Publish one message without a declared publisher (keys that change per call, e.g. a parameter set
        to whichever service the operator picked); same schema check and QoS as :class:`Publisher`."""
        if type(msg) is not topic.schema:
            raise TypeError(f"{topic.name} carries {topic.schema.__name__}, not {type(msg).__name__}")
        self.session.put(topic.key_for(**key_values), encode(msg), **topic.qos.publisher_options())

    # ------------------------------------------------------------------ parameters
    @property
    def params(self) -> Any:
        return self._params

    def on_params(self, cb: Callable[[Any], None]) -> None:
        """Call ``cb(new_params)`` in the loop thread after every accepted change."""
        self._params_cbs.append(cb)

    def _param_state(self) -> ParamState:
        assert self._params is not None
        now = time.time()
        return ParamState(stamp_s=now, sample_time_s=now, service=self.name, scope=self.scope,
                          revision=self._params_rev, values=as_dict(self._params),
                          definitions=definitions(type(self._params)))

    def _on_params_query(self, query: Any) -> None:
        query.reply(query.key_expr, encode(self._param_state()))

    def publish_params(self) -> None:
        if self._params is not None:
            self._params_pub.put(self._param_state())

    def apply_params(self, changes: dict[str, Any], request_id: str = "") -> ParamUpdateResult:
        """Validate and apply a change (all-or-nothing); publish the result and the new state."""
        assert self._params is not None
        now = time.time()
        try:
            new = update(self._params, changes)
        except ParamError as exc:
            self.counters["param_refused"] += 1
            self.log.warning("parameter change %s refused: %s", request_id, exc)
            res = ParamUpdateResult(stamp_s=now, sample_time_s=now, id=request_id, accepted=False,
                                    errors=exc.errors, values=as_dict(self._params))
        else:
            self._params = new
            self._params_rev += 1
            self.log.info("parameters changed (%s): %s", request_id, changes)
            for cb in self._params_cbs:
                cb(new)
            res = ParamUpdateResult(stamp_s=now, sample_time_s=now, id=request_id, accepted=True,
                                    values=as_dict(new))
        self._params_result_pub.put(res)
        self.publish_params()
        return res

    # ------------------------------------------------------------------ health
    def set_status(self, status: HealthStatus, detail: str = "") -> None:
        if (status, detail) != (self.status, self.detail) and status != "ok":
            self.log.warning("status %s: %s", status, detail)
        self.status, self.detail = status, detail

    def publish_health(self) -> None:
        now = time.time()
        msg = Health(stamp_s=now, sample_time_s=now, service=self.name, scope=self.scope, pid=os.getpid(),
                     uptime_s=now - self.started_s, status=self.status, detail=self.detail,
                     counters=dict(self.counters))
        self._health_pub.put(msg)

    # ------------------------------------------------------------------ loop
    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def stop(self) -> None:
        self._stop.set()

    def install_signal_handlers(self) -> None:
        def handler(signum: int, _frame: Any) -> None:
            self.log.info("signal %d: stopping", signum)
            self._stop.set()
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, handler)
            signal.signal(signal.SIGTERM, handler)

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to timeout_s; True if the service is stopping."""
        return self._stop.wait(timeout_s)

    def run(self, tick: Callable[[float], None] | None, rate_hz: float) -> int:
        """Call ``tick(now)`` at ``rate_hz`` (now = time.time()) until stopped; heartbeat at 1 Hz. Returns 0."""
        self.install_signal_handlers()
        if self.status == "starting":
            self.status = "ok"
        self.publish_params()
        self.publish_health()
        sd_notify("READY=1")
        period = 1.0 / rate_hz
        next_t = time.monotonic()
        next_hb = next_t + self.HEARTBEAT_PERIOD_S
        next_params = next_t + self.PARAMS_REPUBLISH_S
        self.log.info("running at %.1f Hz (scope %s)", rate_hz, self.scope)
        try:
            while not self._stop.is_set():
                for upd, _ in self._param_updates.drain():
                    self.apply_params(dict(upd.values), upd.id)
                if tick is not None:
                    try:
                        tick(time.time())
                    except Exception:
                        self.counters["tick_errors"] += 1
                        self.set_status("error", "tick failed (see log)")
                        self.log.exception("tick failed")
                mono = time.monotonic()
                if mono >= next_hb:
                    self.publish_health()
                    sd_notify("WATCHDOG=1")  # systemd's WatchdogSec: the loop is alive
                    next_hb += self.HEARTBEAT_PERIOD_S
                    if next_hb < mono:
                        next_hb = mono + self.HEARTBEAT_PERIOD_S
                if mono >= next_params:
                    self.publish_params()
                    next_params = mono + self.PARAMS_REPUBLISH_S
                next_t += period
                delay = next_t - time.monotonic()
                if delay < -5 * period:  # fell far behind: resynchronise instead of bursting
                    self.counters["overruns"] += 1
                    next_t = time.monotonic()
                    delay = 0.0
                if delay > 0:
                    self._stop.wait(delay)
        finally:
            self.close()
        return 0

    def close(self) -> None:
        self.status = "stopping"
        try:
            self.publish_health()
        except Exception:  # the session may already be gone
            pass
        for obj in self._zenoh_objects:
            try:
                obj.undeclare()
            except Exception:
                pass
        self._zenoh_objects.clear()
        try:
            self._token.undeclare()
        except Exception:
            pass
        if self._owns_session:
            try:
                self.session.close()
            except Exception:
                pass
