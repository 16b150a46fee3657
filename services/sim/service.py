"""The simulator: ship, waves, wind, hexacopter and an emulated ArduCopter, served like the real thing.

- MAVLink 2 on TCP like ArduPilot SITL (default tcp:127.0.0.1:5760; several clients may connect), from the emulated
  ArduCopter (``--physics builtin``, the default); or, with ``--physics json``, no autopilot and no MAVLink: the sim is
  the physics backend of a real ArduCopter SITL (``arducopter --model JSON:127.0.0.1``; ``json_backend.py``), stepping
  the world once per servo frame SITL sends to UDP ``--json-port`` (9002), so simulated time follows SITL's frames
  (``unix0 + sim_time_s``, unix0 set at SITL's first frame and again when SITL restarts);
- one RTKLIB-like solution stream per rover antenna (llh with velocity, CRLF lines, no header, like rtkrcv's
  ``outstr1-type=tcpsvr``): the vehicle on 52001, the platform (deck) on 52002;
- ground truth ``SimTruth`` on ``deckland/sim/truth`` at 20 Hz of simulated time; on ``deckland/sim/contact`` every
  ``ContactEvent`` that ends a flight, once, when it happens, and the first of them again every second for late
  subscribers. Contacts before the vehicle's feet had cleared the deck by MIN_CLEARANCE_M since lift-off (a heaving
  deck catching the vehicle as it lifts off) are logged and counted (``contacts_at_liftoff``), not published;
- the SimParams are live parameters (wind, sea state, ship speed, GNSS scenario, ...).

The physics runs at a fixed step (``--rate-hz``) paced to the wall clock times ``--speed`` in its own thread, which
also serves the sockets (select between steps, so commands are answered within a few ms). Simulated time maps to
UNIX time as ``unix0 + sim_time_s`` (unix0 = wall clock at start): GNSS epochs (GPST = UNIX + 18 s) and every
``sample_time_s`` use that clock. A step that ends later than one period behind schedule is an overrun (counted);
more than 0.25 s behind, the schedule is reset (counted as a resync); at speed 1 unix0 then moves by the lag, so
sample times stay on the wall clock (the simulation loses that time instead of running late).
"""

from __future__ import annotations

import argparse
import collections
import logging
import math
import selectors
import threading
import time
from collections.abc import Callable
from typing import Any

from deckland.shared import graph, keys
from deckland.shared.messages import ContactEvent, SimTruth
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .gnss import GnssEpoch, GnssReceiver, config_from_params
from .mavlink_server import MavlinkServer
from .params import SimParams
from .tcpserver import SelectorTcpServer, TcpClient

ROVERS = ("vehicle", "platform")
TRUTH_RATE_HZ = 20.0
CONTACT_REPUBLISH_S = 1.0
MAX_LAG_S = 0.25
#: a contact counts as the end of a flight only after the feet were this high above the deck since lift-off
MIN_CLEARANCE_M = 0.5
LINE_CLIENT_MAX_PENDING = 64 * 1024

#: command-line flag (argparse dest) -> SimParams field
FLAG_PARAMS = {
    "wind": "wind_mps",
    "wind_dir": "wind_from_deg",
    "sea_state": "sea_state",
    "ship_speed": "ship_speed_mps",
    "route": "route",
    "gnss_rate_hz": "gnss_rate_hz",
}
#: adapter options (not SimParams): argparse dest -> default; also accepted in the [sim] table of the config file
OPTIONS: dict[str, Any] = {
    "host": "127.0.0.1",
    "mavlink_port": 5760,
    "gnss_vehicle_port": 52001,
    "gnss_platform_port": 52002,
    "seed": 0,
    "rate_hz": 200.0,
    "speed": 1.0,
    "signing_key_file": "",
    "physics": "builtin",
    "json_port": 9002,
}
PHYSICS = ("builtin", "json")


#: its live parameters (the rest of its config table)
PARAMS = SimParams
#: keys of this service's config table besides its parameters (deckland.cli checks config files with it)
CONFIG_OPTIONS = tuple(OPTIONS)


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("simulator")
    g.add_argument("--host", default=None, help="address of the MAVLink and GNSS servers (default 127.0.0.1)")
    g.add_argument("--mavlink-port", type=int, default=None, help="MAVLink 2 TCP server port (default 5760)")
    g.add_argument("--gnss-vehicle-port", type=int, default=None,
                   help="TCP port of the vehicle antenna's RTKLIB solution stream (default 52001)")
    g.add_argument("--gnss-platform-port", type=int, default=None,
                   help="TCP port of the platform antenna's RTKLIB solution stream (default 52002)")
    g.add_argument("--signing-key-file", default=None, metavar="FILE",
                   help="MAVLink 2 signing key (32 bytes or 64 hex digits) the emulated autopilot requires "
                        "(default: unsigned)")
    g.add_argument("--physics", default=None, choices=PHYSICS,
                   help="builtin (default): the emulated ArduCopter flies the vehicle and is served as MAVLink; json: "
                        "the physics backend of ArduPilot SITL (--model JSON), stepped by its servo frames, no MAVLink")
    g.add_argument("--json-port", type=int, default=None,
                   help="--physics json: UDP port SITL sends its servo frames to (default 9002; SITL's -I N: 9002+10N)")
    g.add_argument("--seed", type=int, default=None, help="random seed of waves, gusts and GNSS errors (default 0)")
    g.add_argument("--rate-hz", type=float, default=None, help="physics step rate, Hz (default 200)")
    g.add_argument("--speed", type=float, default=None, help="real-time factor (default 1)")
    g.add_argument("--wind", type=float, default=None, help="mean wind speed, m/s (SimParams wind_mps)")
    g.add_argument("--wind-dir", type=float, default=None,
                   help="direction the wind blows from, compass deg (SimParams wind_from_deg)")
    g.add_argument("--sea-state", type=int, default=None, help="sea-state code 0..7 (SimParams sea_state)")
    g.add_argument("--ship-speed", type=float, default=None, help="ship speed, m/s (SimParams ship_speed_mps)")
    g.add_argument("--route", default=None, choices=["straight", "turning"], help="ship route (SimParams route)")
    g.add_argument("--gnss-rate-hz", type=float, default=None, help="GNSS solution rate, Hz (SimParams gnss_rate_hz)")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return keys.SIM


def resolve_options(args: argparse.Namespace, config: dict[str, Any]) -> tuple[dict[str, Any], SimParams]:
    """(adapter options, SimParams) from defaults < config file / --param < command-line flags."""
    opts = dict(OPTIONS)
    values = dict(config)
    for name in OPTIONS:
        if name in values:
            opts[name] = values.pop(name)
        v = getattr(args, name, None)
        if v is not None:
            opts[name] = v
    for dest, field in FLAG_PARAMS.items():
        v = getattr(args, dest, None)
        if v is not None:
            values[field] = v
    params = load(SimParams, values)  # ParamError (a ValueError) names every refused value
    for name in ("mavlink_port", "gnss_vehicle_port", "gnss_platform_port", "json_port", "seed"):
        opts[name] = int(opts[name])
    if opts["physics"] not in PHYSICS:
        raise ValueError(f"physics {opts['physics']!r} unknown (known: {', '.join(PHYSICS)})")
    if opts["physics"] == "json" and float(opts["speed"]) != 1.0:
        raise ValueError("--physics json: SITL sets the pace (its --speedup); leave --speed at 1")
    for name in ("mavlink_port", "gnss_vehicle_port", "gnss_platform_port", "json_port"):
        if not 0 <= opts[name] <= 65535:
            raise ValueError(f"--{name.replace('_', '-')} {opts[name]} is not a TCP port")
    opts["rate_hz"], opts["speed"] = float(opts["rate_hz"]), float(opts["speed"])
    if not 20.0 <= opts["rate_hz"] <= 2000.0:  # World.step takes dt <= 0.05 s
        raise ValueError(f"--rate-hz {opts['rate_hz']} out of range [20, 2000] Hz")
    if not 0.01 <= opts["speed"] <= 100.0:
        raise ValueError(f"--speed {opts['speed']} out of range [0.01, 100]")
    return opts, params


# ---------------------------------------------------------------------------------------------- GNSS tcpsvr


class LineServer(SelectorTcpServer):
    """A TCP server pushing every line to every connected client, like rtkrcv's tcpsvr output.

    Input from clients is read and discarded. A client that does not keep up loses lines (counted), as rtkrcv
    drops output when a socket would block. Driven by the caller's selector (``data`` = callback); the socket
    machinery is :class:`tcpserver.SelectorTcpServer`."""

    def __init__(self, name: str, host: str, port: int, counters: collections.Counter[str],
                 log: logging.Logger) -> None:
        super().__init__(host, port, counters, log)
        self.name = name
        self.accepted_counter = f"{name}_clients_accepted"
        self.clients: list[TcpClient] = []

    def _on_listening(self) -> None:
        self.log.info("%s: RTKLIB llh solutions on tcpsvr %s:%d", self.name, self.host, self.port)

    def _on_accepted(self, c: TcpClient) -> None:
        self.log.info("%s: client %s:%d connected", self.name, c.addr[0], c.addr[1])

    def _on_closed(self, c: TcpClient, why: str) -> None:
        self.log.info("%s: client %s:%d closed: %s", self.name, c.addr[0], c.addr[1], why)

    def broadcast(self, data: bytes) -> None:
        self.counters[f"{self.name}_lines"] += 1
        for c in list(self.clients):
            if len(c.out) > LINE_CLIENT_MAX_PENDING:
                self.counters[f"{self.name}_dropped"] += 1
                continue
            c.out += data
            self._flush(c)


# ---------------------------------------------------------------------------------------------- the loop


class SimLoop:
    """The simulation thread's work: fixed-step physics paced to the wall clock, MAVLink and GNSS sockets.

    No zenoh here: the adapter drains :meth:`drain_truth` and :meth:`drain_contacts` from its own thread;
    :attr:`contact` is the first flight-ending contact.
    Usable without the service (tests): ``loop.open(); threading.Thread(target=loop.run).start(); loop.stop()``.
    """

    SERVES_MAVLINK = True

    def __init__(self, world: Any, *, host: str = "127.0.0.1", mavlink_port: int = 5760,
                 gnss_ports: dict[str, int] | None = None, rate_hz: float = 200.0, speed: float = 1.0,
                 seed: int = 0, unix0: float | None = None, log: logging.Logger | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.world = world
        self.log = log or logging.getLogger("deckland.sim")
        self.counters: collections.Counter[str] = collections.Counter()
        self.dt_s = 1.0 / rate_hz
        self.speed = speed
        self._unix0_fixed = unix0 is not None
        self.unix0 = time.time() if unix0 is None else unix0  # reset when run() starts unless given
        self._clock = clock
        self.sel = selectors.DefaultSelector()
        self.mavlink: MavlinkServer | None = None
        if self.SERVES_MAVLINK:
            self.mavlink = MavlinkServer(world.autopilot, host, mavlink_port, counters=self.counters,
                                         log=logging.getLogger("deckland.sim.mavlink"))
        ports = {"vehicle": 52001, "platform": 52002} if gnss_ports is None else gnss_ports
        self.receivers = {r: GnssReceiver(r, config_from_params(world.params, r), seed) for r in ports}
        self.line_servers = {r: LineServer(f"gnss_{r}", host, port, self.counters, logging.getLogger("deckland.sim.gnss"))
                             for r, port in ports.items()}
        self._pending: dict[str, collections.deque[GnssEpoch]] = {r: collections.deque() for r in ports}
        self._next_epoch: dict[str, float] = {}
        self._truth: collections.deque[Any] = collections.deque(maxlen=400)
        self._truth_next_s = 0.0
        self._lock = threading.Lock()
        self._new_params: SimParams | None = None
        self._stop = threading.Event()
        self.contact: Any = None
        self._contacts_out: collections.deque[tuple[Any, float]] = collections.deque(maxlen=100)
        self._contacts_seen = 0
        self._clearance_m = 0.0
        self.latest: Any = None
        self.error: BaseException | None = None
        self.steps = 0
        self.rtf = 0.0
        self._io_error_log_s = -math.inf

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        """Bind every server; raises ValueError naming the port that is taken."""
        try:
            if self.mavlink is not None:
                self.mavlink.open(self.sel)
            for srv in self.line_servers.values():
                srv.open(self.sel)
            self._open_more()
        except ValueError:
            self.close()
            raise
        self.latest = self.world.snapshot()
        if self.mavlink is not None:
            self.mavlink.update(self.latest)

    def _open_more(self) -> None:
        """Subclasses bind their own sockets here (ValueError naming a taken port)."""

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        if self.mavlink is not None:
            self.mavlink.close()
        for srv in self.line_servers.values():
            srv.close()
        self.sel.close()

    def set_params(self, params: SimParams) -> None:
        """Thread-safe: applied between two steps."""
        with self._lock:
            self._new_params = params

    def drain_truth(self) -> list[tuple[Any, float]]:
        """(snapshot, unix0) sampled at TRUTH_RATE_HZ of simulated time since the last call (thread-safe)."""
        out = []
        while True:
            try:
                out.append(self._truth.popleft())
            except IndexError:
                return out

    # ------------------------------------------------------------------ loop
    def run(self) -> None:
        """Until :meth:`stop`. Exceptions of the physics end the loop and are kept in :attr:`error`."""
        try:
            self._run()
        except Exception as exc:
            self.error = exc
            self.log.exception("simulation loop failed")

    def _run(self) -> None:
        wall_step = self.dt_s / self.speed
        t_next = self._clock()
        if not self._unix0_fixed:  # simulated time 0 = now (opening sockets and zenoh took a while)
            self.unix0 = time.time() - self.world.t_s
        rtf_wall0, rtf_sim0 = t_next, self.world.t_s
        while not self._stop.is_set():
            self._apply_params()
            self.step_once()
            t_next += wall_step
            self._io_until(t_next)
            now = self._clock()
            lag = now - t_next
            if lag > wall_step:
                self.counters["overruns"] += 1
                if lag > MAX_LAG_S:
                    self.counters["resyncs"] += 1
                    t_next = now
                    if self.speed == 1.0 and not self._unix0_fixed:
                        # keep the sample times on the wall clock: the skipped time is lost, not delayed
                        self.unix0 += lag
                        self._next_epoch.clear()
            if now - rtf_wall0 >= 2.0:
                self.rtf = (self.world.t_s - rtf_sim0) / (now - rtf_wall0)
                rtf_wall0, rtf_sim0 = now, self.world.t_s

    def _io_until(self, deadline: float) -> None:
        first = True
        while True:
            timeout = deadline - self._clock()
            if timeout <= 0.0 and not first:
                return
            first = False
            for key, mask in self.sel.select(max(timeout, 0.0)):
                try:
                    key.data(key.fileobj, mask)
                except Exception:  # a bug serving one socket must not stop the simulation
                    self.counters["io_errors"] += 1
                    now = self._clock()
                    if now - self._io_error_log_s > 5.0:
                        self._io_error_log_s = now
                        self.log.exception("serving a socket failed (%d so far)", self.counters["io_errors"])
            if timeout <= 0.0:
                return

    def _apply_params(self) -> None:
        with self._lock:
            p, self._new_params = self._new_params, None
        if p is None:
            return
        self.world.set_params(p)
        for r, rx in self.receivers.items():
            old_rate = rx.config.rate_hz
            rx.set_config(config_from_params(p, r))
            if rx.config.rate_hz != old_rate:
                self._next_epoch.pop(r, None)
        self.log.info("simulation parameters applied")

    def step_once(self) -> None:
        """One physics step, then MAVLink streams, GNSS epochs and truth sampling (no waiting)."""
        w = self.world
        w.step(self.dt_s)
        self.steps += 1
        snap = w.snapshot()
        self.latest = snap
        if self.mavlink is not None:
            self.mavlink.update(snap)
        self._gnss(w.t_s)
        if w.t_s + 1e-9 >= self._truth_next_s:
            self._truth.append((snap, self.unix0))
            self._truth_next_s = max(self._truth_next_s + 1.0 / TRUTH_RATE_HZ, w.t_s)
        self._contacts(snap.on_deck, snap.deck_down_m, snap.vehicle_down_m)

    def drain_contacts(self) -> list[tuple[Any, float]]:
        """(contact, unix0) of the flight-ending contacts since the last call (thread-safe)."""
        out = []
        while True:
            try:
                out.append(self._contacts_out.popleft())
            except IndexError:
                return out

    def _contacts(self, on_deck: bool, deck_down_m: float, vehicle_down_m: float) -> None:
        """Contacts that end a real flight; those before the feet had cleared the deck by MIN_CLEARANCE_M since
        the last lift-off (the heaving deck catching the vehicle as it lifts off) are counted and logged only."""
        w = self.world
        contacts = getattr(w, "contacts", None)
        if contacts is None:
            contacts = [w.contact] if w.contact is not None else []
        while self._contacts_seen < len(contacts):
            ev = contacts[self._contacts_seen]
            self._contacts_seen += 1
            if self._clearance_m >= MIN_CLEARANCE_M:
                self._contacts_out.append((ev, self.unix0))
                self.counters["contacts"] += 1
                self.log.info("contact: %s", ev)
                if self.contact is None:
                    self.contact = ev
            else:
                self.counters["contacts_at_liftoff"] += 1
                self.log.info("contact %.2f m after lift-off ignored: %s", self._clearance_m, ev)
        if on_deck:
            self._clearance_m = 0.0
        else:
            gear = float(getattr(w.params, "gear_height_m", 0.0))
            self._clearance_m = max(self._clearance_m, deck_down_m - vehicle_down_m - gear)

    def _gnss(self, sim_t: float) -> None:
        now_unix = self.unix0 + sim_t
        for r, rx in self.receivers.items():
            nxt = self._next_epoch.get(r)
            if nxt is None:
                nxt = rx.next_epoch_after(now_unix - self.dt_s)
            while nxt <= now_unix + 1e-9:
                n, e, d, vn, ve, vd = self.world.antenna_truth(r)
                back = now_unix - nxt  # sample at the epoch: move back along the velocity (< one step)
                ep = rx.epoch(nxt, (n - vn * back, e - ve * back, d - vd * back, vn, ve, vd), self.world.frame)
                if ep is not None:
                    self._pending[r].append(ep)
                    self.counters[f"gnss_{r}_{ep.state}"] += 1
                else:
                    self.counters[f"gnss_{r}_none"] += 1
                nxt = rx.next_epoch_after(nxt)
            self._next_epoch[r] = nxt
            q = self._pending[r]
            while q and q[0].emit_unix_s <= now_unix + 1e-9:
                self.line_servers[r].broadcast(q.popleft().line().encode("ascii"))


class JsonSimLoop(SimLoop):
    """``--physics json``: the world is ArduPilot SITL's physics backend (``json_backend.JsonPhysics``), stepped once
    per servo frame SITL sends; no emulated autopilot, no MAVLink server (SITL serves MAVLink itself). GNSS streams,
    truth sampling and contacts as in :class:`SimLoop`, after every frame. Simulated time follows SITL's frames:
    ``unix0`` is set when the first frame arrives (and again after SITL restarts: the world is rebuilt at t = 0);
    when the frames fall more than MAX_LAG_S behind the wall clock (SITL paused, the machine overloaded) unix0 moves
    by the lag (a resync, counted), so sample times stay on the wall clock as in the built-in loop. Before SITL's
    first frame nothing is stepped and no GNSS line is served."""

    SERVES_MAVLINK = False

    def __init__(self, make_world: Callable[[SimParams], Any], params: SimParams, *, json_port: int = 9002,
                 host: str = "127.0.0.1", **kw: Any) -> None:
        from .json_backend import JsonPhysics

        self._params_now = params
        self.physics = JsonPhysics(lambda: make_world(self._params_now), log=logging.getLogger("deckland.sim.json"))
        super().__init__(self.physics.world, host=host, **kw)
        self.physics.counters = self.counters
        self.physics.on_step = self._after_frame
        self.json_host, self.json_port = host, json_port
        self.json: Any = None
        self._frames_started = False
        self._world_id = id(self.physics.world)

    def _open_more(self) -> None:
        from .json_backend import JsonServer

        try:
            self.json = JsonServer(self.physics, self.json_host, self.json_port)
        except OSError as exc:
            raise ValueError(f"--json-port {self.json_port}: cannot bind UDP {self.json_host}:{self.json_port}: "
                             f"{exc.strerror or exc}") from None
        self.json_port = self.json.port
        self.json.sock.setblocking(False)
        self.sel.register(self.json.sock, selectors.EVENT_READ, lambda _f, _m: self.json.poll(0.0))
        self.log.info("JSON physics backend for ArduPilot SITL on udp %s:%d (arducopter --model JSON:%s)",
                      self.json_host, self.json_port, self.json_host)

    def close(self) -> None:
        super().close()
        if self.json is not None:
            self.json.close()
            self.json = None

    def _apply_params(self) -> None:
        with self._lock:
            p = self._new_params
        if p is not None:
            self._params_now = p  # a world rebuilt after a SITL restart takes them too
        super()._apply_params()

    def _run(self) -> None:
        rtf_wall0, rtf_sim0 = self._clock(), self.world.t_s
        while not self._stop.is_set():
            self._apply_params()
            self._io_until(self._clock() + 0.05)
            now = self._clock()
            if now - rtf_wall0 >= 2.0:
                self.rtf = (self.world.t_s - rtf_sim0) / (now - rtf_wall0)
                rtf_wall0, rtf_sim0 = now, self.world.t_s

    def _after_frame(self, w: Any) -> None:
        if id(w) != self._world_id:  # SITL restarted: a new world from t = 0
            self._world_id = id(w)
            self.world = w
            self._truth_next_s = 0.0
            self._next_epoch.clear()
            self._contacts_seen = 0
            self._clearance_m = 0.0
            self._frames_started = False
        wall = time.time()
        if not self._frames_started:
            self._frames_started = True
            self.unix0 = wall - w.t_s
            self._next_epoch.clear()
        elif wall - (self.unix0 + w.t_s) > MAX_LAG_S:
            self.counters["overruns"] += 1
            self.counters["resyncs"] += 1
            self.unix0 = wall - w.t_s
            self._next_epoch.clear()
        self.steps += 1
        self._gnss(w.t_s)
        if w.t_s + 1e-9 >= self._truth_next_s:
            snap = w.snapshot()
            self.latest = snap
            self._truth.append((snap, self.unix0))
            self._truth_next_s = max(self._truth_next_s + 1.0 / TRUTH_RATE_HZ, w.t_s)
        self._contacts(w.on_deck, w.deck_state()[2], w.body.d_)

    def step_once(self) -> None:
        raise RuntimeError("--physics json: SITL's servo frames step the world")


# ---------------------------------------------------------------------------------------------- adapter

_TRUTH_FIELDS = [f for f in SimTruth.__struct_fields__ if f not in ("stamp_s", "sample_time_s")]
_CONTACT_FIELDS = [f for f in ContactEvent.__struct_fields__ if f not in ("stamp_s", "sample_time_s")]


def _plain(v: Any) -> Any:
    if isinstance(v, bool | str):
        return v
    if isinstance(v, int):
        return int(v)
    if isinstance(v, float):
        return float(v)
    return v


def sim_truth(snap: Any, unix0: float, now: float) -> SimTruth:
    vals = {f: _plain(getattr(snap, f)) for f in _TRUTH_FIELDS}
    vals["sea_state"] = int(vals["sea_state"])
    vals["armed"] = bool(vals["armed"])
    return SimTruth(stamp_s=now, sample_time_s=unix0 + float(snap.sim_time_s), **vals)


def contact_event(c: Any, unix0: float, now: float) -> ContactEvent:
    vals = {f: _plain(getattr(c, f)) for f in _CONTACT_FIELDS}
    return ContactEvent(stamp_s=now, sample_time_s=unix0 + float(c.sim_time_s), **vals)


def run(ctx: ServiceContext) -> int:
    from .world import World  # here: the physics is only needed when the service runs

    opts, params = resolve_options(ctx.args, ctx.config)
    ctx.validated()
    log = logging.getLogger("deckland.sim")
    gnss_ports = {"vehicle": opts["gnss_vehicle_port"], "platform": opts["gnss_platform_port"]}
    loop: SimLoop
    if opts["physics"] == "json":
        loop = JsonSimLoop(lambda p: World(p, opts["seed"], external_autopilot=True), params,
                           json_port=opts["json_port"], host=opts["host"], gnss_ports=gnss_ports,
                           seed=opts["seed"], log=log)
    else:
        loop = SimLoop(World(params, opts["seed"]), host=opts["host"], mavlink_port=opts["mavlink_port"],
                       gnss_ports=gnss_ports, rate_hz=opts["rate_hz"], speed=opts["speed"], seed=opts["seed"],
                       log=log)
    if opts["signing_key_file"] and loop.mavlink is not None:
        from deckland.services.gateway.link import load_signing_key

        loop.mavlink.signing_key = load_signing_key(opts["signing_key_file"])  # ValueError: exit 2
    loop.open()  # ValueError (port taken) -> `deckland run` reports it and exits 2
    try:
        svc = Service(ctx, params=params)
    except BaseException:
        loop.close()
        raise
    svc.on_params(loop.set_params)
    truth_pub = svc.publisher(graph.SIM_TRUTH)
    contact_pub = svc.publisher(graph.SIM_CONTACT)
    thread = threading.Thread(target=loop.run, name="sim-loop", daemon=True)
    state: dict[str, Any] = {"contact_sent_s": -math.inf, "first": None}
    log.info("sim: physics %s, seed %d, step %.1f Hz, speed x%.2f, wind %.1f m/s from %.0f deg, sea state %d, ship %.1f m/s %s",
             opts["physics"], opts["seed"], opts["rate_hz"], opts["speed"], params.wind_mps, params.wind_from_deg, params.sea_state,
             params.ship_speed_mps, params.route)

    def tick(now: float) -> None:
        for snap, unix0 in loop.drain_truth():
            truth_pub.put(sim_truth(snap, unix0, now))
        for ev, unix0 in loop.drain_contacts():
            msg = contact_event(ev, unix0, now)
            contact_pub.put(msg)
            state["contact_sent_s"] = now
            if state["first"] is None:
                state["first"] = msg
        first = state["first"]
        if first is not None and now - state["contact_sent_s"] >= CONTACT_REPUBLISH_S:
            contact_pub.put(ContactEvent(**{**{f: getattr(first, f) for f in ContactEvent.__struct_fields__},
                                            "stamp_s": now}))
            state["contact_sent_s"] = now
        try:
            counts = dict(loop.counters)
        except RuntimeError:  # the loop thread added a key while we copied: next tick
            counts = {}
        for k, v in counts.items():
            svc.counters[k] = v
        if loop.error is not None:
            svc.set_status("error", f"simulation stopped: {loop.error}")
            svc.stop()
        elif not thread.is_alive():
            svc.stop()
        else:
            if isinstance(loop, JsonSimLoop) and not loop._frames_started:
                svc.set_status("ok", f"waiting for ArduPilot SITL's servo frames on udp {loop.json_port}")
            elif 0.0 < loop.rtf < 0.9 * opts["speed"]:  # stable text: set_status logs every change
                svc.set_status("degraded", f"simulation slower than x{opts['speed']:g} real time "
                                           "(see counters overruns, resyncs)")
            else:
                svc.set_status("ok", f"t={loop.latest.sim_time_s:.1f} s rtf={loop.rtf:.2f} "
                                     f"overruns={loop.counters['overruns']} resyncs={loop.counters['resyncs']}")

    thread.start()
    try:
        rc = svc.run(tick, rate_hz=50.0)
    finally:
        loop.stop()
        thread.join(5.0)
        loop.close()
    return 1 if loop.error is not None else rc
