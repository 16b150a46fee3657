"""mavlink-gateway: the companion-computer link to ArduPilot (SITL, the deckland sim, or a PixHawk).

Publishes AutopilotOdometry (LOCAL_POSITION_NED + ATTITUDE) and AutopilotStatus, executes AutopilotCommands
(COMMAND_LONG with retries until COMMAND_ACK, answered by CommandResult) and forwards the controller's
VelocityCommand as SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, type_mask 2503 velocity + yaw) only while the
autopilot is GUIDED and armed and the commands are engaged and fresh; otherwise it holds (zero velocity).
Reads the autopilot's landing parameters after connecting (``ap_params.py``), publishes them as AutopilotParams
on ``deckland/<v>/autopilot/params`` and refuses NAV_TAKEOFF until they are read and landing-safe.

    deckland run mavlink-gateway --autopilot tcp:127.0.0.1:5760 [--baud 921600]
                                 [--source-system 1 --source-component 191] [--forward udpout:HOST:PORT ...]

``--forward`` (repeatable) shares the autopilot link with ground stations (forward.py).
"""

from __future__ import annotations

import argparse
import logging
import queue
import time
from typing import Any

from deckland.shared import graph
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .core import SERVICE_NAME, GatewayCore, Inputs, LinkEvent
from .forward import Forwarder, parse_forward
from .link import MavlinkLink, key_file_is_private, load_signing_key, parse_endpoint
from .mavcodec import OdometryBuilder, decode_event, encode, source
from .params import GatewayParams

DEFAULT_ENDPOINT = "tcp:127.0.0.1:5760"
DEFAULT_BAUD = 921600
LOOP_RATE_HZ = 50.0
#: options of the [mavlink-gateway] config table that are not parameters
LINK_OPTIONS = ("autopilot", "baud", "source_system", "source_component", "forward")

log = logging.getLogger("deckland.mavlink-gateway")


#: its live parameters (the rest of its config table)
PARAMS = GatewayParams
#: keys of this service's config table besides its parameters (deckland.cli checks config files with it)
CONFIG_OPTIONS = LINK_OPTIONS


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("autopilot link")
    g.add_argument("--autopilot", default=None, metavar="ENDPOINT",
                   help=f"tcp:HOST:PORT, udp:HOST:PORT (listen), udpin:, udpout:, or a serial device "
                        f"(default {DEFAULT_ENDPOINT}, or `autopilot` in the config file)")
    g.add_argument("--baud", type=int, default=None, help=f"serial baud rate (default {DEFAULT_BAUD})")
    g.add_argument("--source-system", type=int, default=None,
                   help="our MAVLink system id (default 1, the autopilot's, like a companion computer)")
    g.add_argument("--source-component", type=int, default=None,
                   help="our MAVLink component id (default 191, MAV_COMP_ID_ONBOARD_COMPUTER)")
    g.add_argument("--forward", action="append", default=None, metavar="udpout:HOST:PORT",
                   help="forward every autopilot frame to a ground station on UDP and its frames back to the "
                        "autopilot (QGroundControl, MAVProxy); repeatable (or `forward = [...]` in the config)")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return vehicle


def _link_options(ctx: ServiceContext) -> tuple[str, int, int, int, dict[str, Any]]:
    """(endpoint, baud, sysid, compid, remaining config = parameters). Raises ValueError on bad values."""
    cfg = dict(ctx.config)
    opts = {k: cfg.pop(k) for k in LINK_OPTIONS if k in cfg}
    args = ctx.args

    def pick(name: str, default: Any) -> Any:
        v = getattr(args, name, None)
        return v if v is not None else opts.get(name, default)

    url = str(pick("autopilot", DEFAULT_ENDPOINT))
    parse_endpoint(url)
    baud, sysid, compid = int(pick("baud", DEFAULT_BAUD)), int(pick("source_system", 1)), \
        int(pick("source_component", 191))
    if baud <= 0:
        raise ValueError(f"--baud must be positive, got {baud}")
    for name, v in (("source-system", sysid), ("source-component", compid)):
        if not 1 <= v <= 255:
            raise ValueError(f"--{name} must be in 1..255, got {v}")
    return url, baud, sysid, compid, cfg


def _forward_options(ctx: ServiceContext) -> list[str]:
    """The --forward endpoints (command line, else the config's ``forward``). Raises ValueError on a bad one."""
    urls = getattr(ctx.args, "forward", None)
    if urls is None:
        raw = ctx.config.get("forward", [])
        urls = [raw] if isinstance(raw, str) else list(raw)
    for u in urls:
        parse_forward(str(u))
    return [str(u) for u in urls]


class Gateway:
    """The adapter: link thread -> event queue -> core (loop thread) -> MAVLink / zenoh."""

    def __init__(self, svc: Service, url: str, baud: int, sysid: int, compid: int,
                 forward: list[str] | None = None) -> None:
        self.svc = svc
        v = svc.ctx.vehicle
        self.core = GatewayCore(svc.params, source_system=sysid, source_component=compid)
        self.odometry = OdometryBuilder()
        self.events: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.target: tuple[int, int] | None = None
        self._t0 = time.monotonic()
        self._was_forwarding = False
        self._was_connected = False
        self._params_state: tuple[bool, tuple[str, ...]] | None = None
        self._down_m: float | None = None  # the latest local position's down (set in the link thread)
        self.odom_pub = svc.publisher(graph.AUTOPILOT_ODOMETRY, vehicle=v)
        self.status_pub = svc.publisher(graph.AUTOPILOT_STATUS, vehicle=v)
        self.result_pub = svc.publisher(graph.AUTOPILOT_COMMAND_RESULT, vehicle=v)
        self.params_pub = svc.publisher(graph.AUTOPILOT_PARAMS, vehicle=v)
        self.commands = svc.subscribe_queue(graph.AUTOPILOT_COMMAND, vehicle=v)
        self.velocity = svc.subscribe(graph.VELOCITY_COMMAND, vehicle=v)
        self.peers = svc.watch_alive(graph.watched(SERVICE_NAME, v))
        svc.on_params(self.core.set_params)
        p: GatewayParams = svc.params
        key = load_signing_key(p.signing_key_file) if p.signing_key_file else None
        self.link = MavlinkLink(url, baud=baud, source_system=sysid, source_component=compid,
                                autopilot=(p.autopilot_system_id, p.autopilot_component_id), signing_key=key,
                                signing_link_id=p.signing_link_id, on_message=self._on_message,
                                on_link=self._on_link, log=svc.log)
        self.forward = Forwarder(forward, self.link.send_raw, log=svc.log) if forward else None

    # link thread
    def _on_link(self, up: bool, generation: int, detail: str) -> None:
        self.events.put(LinkEvent(up, generation, detail))

    def _on_message(self, msg: Any, recv_s: float) -> None:
        if self.forward is not None:
            self.forward.from_autopilot(bytes(msg.get_msgbuf()))
        if self.svc.stopping:  # the zenoh session is closing
            return
        t = msg.get_type()
        if t in ("ATTITUDE", "LOCAL_POSITION_NED"):
            if self.target is None or source(msg) != self.target:
                self.svc.counters["telemetry_other_system"] += 1
                return
            if t == "ATTITUDE":
                self.odometry.on_attitude(msg)
                return
            odom = self.odometry.on_local_position(msg, recv_s, time.time())
            if odom is None:
                self.svc.counters["odometry_skipped"] += 1
                return
            self._down_m = odom.down_m
            try:
                self.odom_pub.put(odom)
            except Exception:
                if self.svc.stopping:  # raced with the session closing
                    return
                raise
            self.svc.counters["odometry_published"] += 1
            return
        ev = decode_event(msg)
        if ev is not None:
            self.events.put(ev)

    # loop thread
    def _drain(self) -> list[Any]:
        out = []
        while True:
            try:
                out.append(self.events.get_nowait())
            except queue.Empty:
                return out

    def _send(self, outs: list[Any]) -> None:
        boot_ms = int((time.monotonic() - self._t0) * 1000.0)
        for m in outs:
            self.link.send(encode(m, boot_ms))

    def tick(self, now: float) -> None:
        cmds = [m for m, _ in self.commands.drain()]
        for c in cmds:
            log.info("command %s: %s%s", c.id, c.action, f" {c.mode}" if c.mode else
                     (f" {c.altitude_m:g} m" if c.action == "takeoff" else ""))
        vel, vel_recv = self.velocity.latest()
        out = self.core.step(Inputs(events=self._drain(), commands=cmds, velocity=vel, velocity_recv_s=vel_recv,
                                    velocity_count=self.velocity.count, yaw_rad=self.odometry.yaw_rad,
                                    down_m=self._down_m, controller_gone=self.peers.gone("controller")), now)
        self.target = self.core.target
        self._send(out.mavlink)
        for r in out.results:
            self.result_pub.put(r)
            log.info("command %s (%s): %s result %d %s", r.id, r.command, "accepted" if r.accepted else "REFUSED",
                     r.result, r.reason)
        if out.status is not None:
            self.status_pub.put(out.status)
        if out.params is not None:
            self.params_pub.put(out.params)
            self._report_params(out.params)
        self._report(now)

    def _report_params(self, msg: Any) -> None:
        state = (msg.complete, tuple(msg.problems))
        if state == self._params_state:
            return
        self._params_state = state
        if not msg.complete:
            return
        if msg.problems:
            log.warning("autopilot parameters would break the landing, takeoff refused: %s", "; ".join(msg.problems))
        else:
            log.info("autopilot parameters read, landing-safe: %s",
                     ", ".join(f"{k} {v:g}" for k, v in sorted(msg.values.items())))

    def _report(self, now: float) -> None:
        core = self.core
        if core.forwarding != self._was_forwarding:
            self._was_forwarding = core.forwarding
            log.info("setpoint forwarding %s%s", "ON" if core.forwarding else "OFF",
                     "" if core.forwarding else f" ({core.hold_reason})")
        connected = core.connected(now)
        if connected != self._was_connected:
            self._was_connected = connected
            if connected and core.target is not None:
                log.info("autopilot sysid %d compid %d connected", *core.target)
        if connected:
            self.svc.set_status("ok", "forwarding" if core.forwarding else core.hold_reason)
        else:
            self.svc.set_status("degraded", "no autopilot HEARTBEAT" if core.link_up else
                                f"autopilot link {self.link.url} down")
        for k, v in core.counters.items():
            self.svc.counters[k] = v
        for k, v in self.link.counters.items():
            self.svc.counters[f"link_{k}"] = v
        if self.forward is not None:
            for k, v in self.forward.counters.items():
                self.svc.counters[f"forward_{k}"] = v

    def run(self) -> int:
        self.link.start()
        if self.forward is not None:
            self.forward.start()
        try:
            return self.svc.run(self.tick, rate_hz=LOOP_RATE_HZ)
        finally:
            self._send(self.core.shutdown_outputs())
            if self.forward is not None:
                self.forward.stop()
            self.link.stop()


def run(ctx: ServiceContext) -> int:
    url, baud, sysid, compid, cfg = _link_options(ctx)
    forward = _forward_options(ctx)
    params = load(GatewayParams, cfg)
    if params.signing_key_file:
        load_signing_key(params.signing_key_file)  # a bad key file: exit 2 before anything starts
        if not key_file_is_private(params.signing_key_file):
            log.warning("MAVLink signing key file %s is readable by group or others", params.signing_key_file)
    svc = Service(ctx, params=params)
    svc.log.info("autopilot %s sysid %d compid %d (MAVLink 2, %s; we are sysid %d compid %d)", url,
                 params.autopilot_system_id, params.autopilot_component_id,
                 "signed" if params.signing_key_file else "unsigned", sysid, compid)
    return Gateway(svc, url, baud, sysid, compid, forward).run()
