"""mavlink-gateway: the companion-computer link to ArduPilot (SITL, the deckland sim, or a PixHawk).

Publishes AutopilotOdometry (LOCAL_POSITION_NED + ATTITUDE) and AutopilotStatus, executes AutopilotCommands
(COMMAND_LONG with retries until COMMAND_ACK, answered by CommandResult) and forwards the controller's
VelocityCommand as SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, type_mask 2503 velocity + yaw) only while the
autopilot is GUIDED and armed and the commands are engaged and fresh; otherwise it holds (zero velocity).

    deckland run mavlink-gateway --autopilot tcp:127.0.0.1:5760 [--baud 921600]
                                 [--source-system 1 --source-component 191]
"""

from __future__ import annotations

import argparse
import logging
import queue
import time
from typing import Any

from deckland.shared import keys
from deckland.shared.messages import AutopilotCommand, VelocityCommand
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .core import GatewayCore, Inputs, LinkEvent
from .link import MavlinkLink, parse_endpoint
from .mavcodec import OdometryBuilder, decode_event, encode, source
from .params import GatewayParams

DEFAULT_ENDPOINT = "tcp:127.0.0.1:5760"
DEFAULT_BAUD = 921600
LOOP_RATE_HZ = 50.0
#: options of the [mavlink-gateway] config table that are not parameters
LINK_OPTIONS = ("autopilot", "baud", "source_system", "source_component")

log = logging.getLogger("deckland.mavlink-gateway")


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


class Gateway:
    """The adapter: link thread -> event queue -> core (loop thread) -> MAVLink / zenoh."""

    def __init__(self, svc: Service, url: str, baud: int, sysid: int, compid: int) -> None:
        self.svc = svc
        v = svc.ctx.vehicle
        self.core = GatewayCore(svc.params, source_system=sysid, source_component=compid)
        self.odometry = OdometryBuilder()
        self.events: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.target: tuple[int, int] | None = None
        self._t0 = time.monotonic()
        self._was_forwarding = False
        self._was_connected = False
        self.odom_pub = svc.publisher(keys.autopilot_odometry(v))
        self.status_pub = svc.publisher(keys.autopilot_status(v))
        self.result_pub = svc.publisher(keys.autopilot_command_result(v))
        self.commands = svc.subscribe_queue(keys.autopilot_command(v), AutopilotCommand)
        self.velocity = svc.subscribe(keys.controller_command(v), VelocityCommand)
        svc.on_params(self.core.set_params)
        self.link = MavlinkLink(url, baud=baud, source_system=sysid, source_component=compid,
                                on_message=self._on_message, on_link=self._on_link, log=svc.log)

    # link thread
    def _on_link(self, up: bool, generation: int, detail: str) -> None:
        self.events.put(LinkEvent(up, generation, detail))

    def _on_message(self, msg: Any, recv_s: float) -> None:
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
                                    velocity_count=self.velocity.count, yaw_rad=self.odometry.yaw_rad), now)
        self.target = self.core.target
        self._send(out.mavlink)
        for r in out.results:
            self.result_pub.put(r)
            log.info("command %s (%s): %s result %d %s", r.id, r.command, "accepted" if r.accepted else "REFUSED",
                     r.result, r.reason)
        if out.status is not None:
            self.status_pub.put(out.status)
        self._report(now)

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

    def run(self) -> int:
        self.link.start()
        try:
            return self.svc.run(self.tick, rate_hz=LOOP_RATE_HZ)
        finally:
            self._send(self.core.shutdown_outputs())
            self.link.stop()


def run(ctx: ServiceContext) -> int:
    url, baud, sysid, compid, cfg = _link_options(ctx)
    params = load(GatewayParams, cfg)
    svc = Service(ctx, params=params)
    svc.log.info("autopilot %s (MAVLink 2, we are sysid %d compid %d)", url, sysid, compid)
    return Gateway(svc, url, baud, sysid, compid).run()
