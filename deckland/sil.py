"""`deckland sil`: start the whole software-in-the-loop system, one OS process per service.

Interactive (default): starts everything (with the ground station), prints the URL, and runs until Ctrl-C.
Scripted: ``deckland sil --headless --land-after 20 --until-landed --timeout 300 --seed 1 --wind 4 --wind-dir 45
--sea-state 4 --report report.json`` takes off from the deck, hovers 15 m above it while following the ship, sends the
land command ``--land-after`` seconds after reaching the hover point, and exits when the landing ends (exit 0 only for a
successful landing).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from deckland.shared import graph, keys
from deckland.shared.codec import DecodeError, decode, encode
from deckland.shared.messages import (
    CommandResult,
    ContactEvent,
    FsmState,
    Health,
    Message,
    OperatorCommand,
    OperatorCommandName,
    ParamUpdate,
    SimTruth,
)
from deckland.shared.zenoh_config import ZenohSettings, open_session

log = logging.getLogger("deckland.sil")

#: How deckland's vehicles are configured, as the emulation's SimParams (ArduPilot's names in ardupilot_params):
#: GUID_TIMEOUT 1 s (ArduPilot's default 3 s flies a stale setpoint too long near a deck) and WPNAV_ACCEL_Z
#: 2.5 m/s^2 (ArduPilot's default 1 m/s^2 cannot follow a deck heaving at sea state 5), SYSID_MYGCS 1 (the
#: gateway) and SCR_ENABLE 1 (deckland_guard.lua climbs when the gateway's setpoints stop). The default profile's
#: [sim] says the same (tests/test_envelope_cli.py holds them equal); real SITL gets them in deckland.parm.
#: the gateway's MAVLink system id (its --source-system default): ArduPilot's SYSID_MYGCS, so FS_GCS watches it
GATEWAY_SYSID = 1
VEHICLE_PARAMS: dict[str, float] = {"guided_timeout_s": 1.0, "accel_z_mps2": 2.5, "sysid_mygcs": GATEWAY_SYSID,
                                    "scr_enable": 1}


def vehicle_param_args() -> list[str]:
    """``--param`` options configuring the emulated vehicle as deckland's vehicles are (:data:`VEHICLE_PARAMS`)."""
    return [a for k, v in VEHICLE_PARAMS.items() for a in ("--param", f"{k}={v:g}")]

OUTCOMES = ("landed", "hard_landing", "missed_deck", "crashed", "timeout", "aborted")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _port_in_use(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


@dataclass
class Ports:
    router: int = 7447
    mavlink: int = 5760
    gnss_vehicle: int = 52001
    gnss_platform: int = 52002
    ui: int = 8080

    @classmethod
    def free(cls) -> Ports:
        return cls(_free_port(), _free_port(), _free_port(), _free_port(), _free_port())

SITL_ENV = "DECKLAND_ARDUPILOT_SITL"
#: ArduCopter SITL's boot on the deck (JSON physics, sea state 4, ``--autopilot ardupilot`` runs): arming refused
#: "Gyros inconsistent" until ~23 s, "Need Position Estimate" until EKF3 uses GPS, armed at 44.5-47.7 s
SITL_PREARM_OK_S, SITL_EKF_POSITION_OK_S = 24.0, 44.0
#: ArduPilot's SITL ports for instance -I N (libraries/AP_HAL_SITL/SITL_cmdline.cpp): MAVLink TCP base 5760
#: (SERIAL0; SERIAL1/2 on +2/+3), JSON servo frames out to UDP 9002 and its own UDP 9003, RC in UDP 5501
SITL_TCP_BASE, SITL_JSON_OUT, SITL_JSON_IN, SITL_RCIN = 5760, 9002, 9003, 5501


def sitl_ports(instance: int) -> dict[str, int]:
    return {"mavlink": SITL_TCP_BASE + 10 * instance, "json": SITL_JSON_OUT + 10 * instance}


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_sitl_instance(first: int = 1, last: int = 60) -> int:
    """An ArduPilot SITL instance number whose TCP and UDP ports are all free (parallel runs, tests)."""
    for i in range(first, last + 1):
        b = 10 * i
        if all(not _port_in_use(SITL_TCP_BASE + b + k) for k in (0, 2, 3)) and all(
                _udp_free(p + b) for p in (SITL_JSON_OUT, SITL_JSON_IN, SITL_RCIN)):
            return i
    raise SystemExit(f"deckland sil: no free ArduPilot SITL instance in -I{first}..{last}")


def ardupilot_defaults_beside(binary: Path) -> list[Path]:
    """ArduPilot's own copter defaults (Tools/autotest/default_params/copter.parm, copter-hexa.parm) when the binary
    sits in an ArduPilot tree (build/sitl/bin/arducopter), else none."""
    for up in list(binary.resolve().parents)[:5]:
        d = up / "Tools" / "autotest" / "default_params"
        if (d / "copter.parm").is_file():
            return [f for f in (d / "copter.parm", d / "copter-hexa.parm") if f.is_file()]
    return []


def vehicle_ardupilot_params() -> dict[str, float]:
    """The ArduCopter parameters deckland sets on every vehicle it flies, real or SITL (ArduPilot's names and units);
    ``deploy/ardupilot/deckland-vehicle.parm`` is this list for a field vehicle (tests hold them equal)."""
    return {
        "GUID_TIMEOUT": VEHICLE_PARAMS["guided_timeout_s"],  # s: at most the gateway's max_guid_timeout_s (1 s)
        "WPNAV_ACCEL_Z": VEHICLE_PARAMS["accel_z_mps2"] * 100.0,  # cm/s^2: GUIDED follows the heaving deck
        "SYSID_MYGCS": VEHICLE_PARAMS["sysid_mygcs"],  # the gateway: the GCS failsafe and the guard script watch it
        "SCR_ENABLE": VEHICLE_PARAMS["scr_enable"],  # Lua: deckland_guard.lua in APM/scripts
        "FS_GCS_ENABLE": 5,  # LAND (the gateway refuses RTL-type actions: home is where the ship was)
        "FS_GCS_TIMEOUT": 5,  # s: five gateway heartbeat periods
    }


def deckland_sitl_params(hover_thrust: float) -> dict[str, float]:
    """The parameters deckland sets on ArduCopter SITL flying the sim's vehicle (after ArduPilot's defaults)."""
    return {
        "FRAME_CLASS": 2,  # HEXA (json_backend.HEXA_X)
        "FRAME_TYPE": 1,  # X
        **vehicle_ardupilot_params(),
        "MOT_THST_HOVER": round(hover_thrust, 4),  # the sim's airframe (MOT_HOVER_LEARN refines it)
        "MOT_BAT_VOLT_MAX": 0,  # no battery compensation: the sim's rotors do not sag with the voltage
        "SIM_RATE_HZ": 400,  # JSON frames per second = the copter loop rate (the Python physics keeps up)
        "LOG_DISARMED": 0,
    }


def copy_ardupilot_scripts(dest: Path) -> list[Path]:
    """deckland's ArduPilot Lua scripts (package data, the files the emulation runs) into ``dest``: a vehicle's
    APM/scripts on its SD card, or ArduPilot SITL's ``scripts/`` beside its working directory."""
    from deckland.services.sim.scripting import package_scripts

    dest.mkdir(parents=True, exist_ok=True)
    out = []
    for src in package_scripts():
        (dest / src.name).write_bytes(src.read_bytes())
        out.append(dest / src.name)
    return out


def write_sitl_params(path: Path, values: dict[str, float], writer: str = "deckland sil --autopilot ardupilot") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"# written by {writer}\n"
                    + "".join(f"{k} {v:g}\n" for k, v in values.items()))
    return path


@dataclass
class Child:
    name: str
    args: list[str]
    node: str = ""
    alive: str = ""  # its liveliness name, service:scope
    required: bool = True  # a scripted run waits for it to be alive
    proc: subprocess.Popen | None = None
    log_thread: threading.Thread | None = None
    restarts: int = 0
    exits: list[int] = field(default_factory=list)
    restart_at: float | None = None  # monotonic time of the next restart attempt
    cwd: str | None = None  # an external program's working directory (SITL writes eeprom.bin and logs there)


def _sim_origin() -> str:
    from deckland.services.sim.params import SimParams

    p = SimParams()
    return f"{p.origin_lat_deg},{p.origin_lon_deg},{p.origin_height_m}"


class Launcher:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self._scenario_problems = resolve_scenario(args)
        self.ports = Ports.free() if args.free_ports else Ports(args.router_port, args.mavlink_port,
                                                               args.gnss_vehicle_port, args.gnss_platform_port,
                                                               args.ui_port)
        self.vehicle = args.vehicle
        self.children: list[Child] = []
        self._stop = threading.Event()
        self._out_lock = threading.Lock()
        self.log_dir: Path | None = Path(args.log_dir) if args.log_dir else None
        self.ardupilot = getattr(args, "autopilot", "builtin") == "ardupilot"
        self.sitl_instance = 0
        self.sitl_dir: Path | None = None  # SITL's working dir: its eeprom, logs and deckland's parameter file
        self._tmp: Any = None
        if self.ardupilot:
            self.sitl_instance = free_sitl_instance() if args.free_ports else args.sitl_instance
            if self.log_dir is not None:
                self.sitl_dir = self.log_dir / "ardupilot-sitl"
            else:
                import tempfile

                self._tmp = tempfile.TemporaryDirectory(prefix="deckland-sitl-")
                self.sitl_dir = Path(self._tmp.name)

    # ------------------------------------------------------------------ processes
    def target(self) -> graph.Target:
        """The SIL on this machine: every process on loopback, the sim standing in for the world."""
        a, p, v = self.args, self.ports, self.vehicle
        router_ep = f"tcp/127.0.0.1:{p.router}"
        autopilot = f"tcp:127.0.0.1:{p.mavlink}"
        sitl: dict[str, str] = {}
        if self.ardupilot:
            sp = sitl_ports(self.sitl_instance)
            autopilot = f"tcp:127.0.0.1:{sp['mavlink']}"  # SITL's SERIAL0
            sitl = {"ardupilot_sitl": a.ardupilot_sitl or "", "sitl_instance": str(self.sitl_instance),
                    "json_port": str(sp["json"]), "sitl_home": self.sitl_home(),
                    "sitl_defaults": ",".join(str(f) for f in self.sitl_defaults())}
        return graph.Target("sil", {**sitl,
            "vehicle": v, "router_listen": router_ep, "router_connect": router_ep, "sim_bind": "127.0.0.1",
            "mavlink_port": str(p.mavlink), "gnss_vehicle_port": str(p.gnss_vehicle),
            "gnss_platform_port": str(p.gnss_platform), "gnss_vehicle_source": f"tcpcli://127.0.0.1:{p.gnss_vehicle}",
            "gnss_platform_source": f"tcpcli://127.0.0.1:{p.gnss_platform}", "origin": _sim_origin(),
            "autopilot": autopilot, "ui_bind": "127.0.0.1", "ui_port": str(p.ui),
            "log_level": a.log_level, "config": a.config or ""})

    def boot_args(self) -> list[str]:
        """``--sitl-boot`` with the built-in autopilot: it boots like ArduCopter SITL, arming refused ("Arm: Gyros
        inconsistent", then "Arm: Need Position Estimate") until its EKF would have aligned, so both autopilots
        take off at about the same simulated time and meet the same ship (its turns, its waves)."""
        if self.ardupilot or not getattr(self.args, "sitl_boot", False):
            return []
        return ["--param", f"prearm_ok_after_s={SITL_PREARM_OK_S}", "--param",
                f"ekf_position_ok_after_s={SITL_EKF_POSITION_OK_S}"]

    def launch_route(self) -> str:
        """The ship's route while the vehicle is on the deck. A scripted run launches from a ship on a steady
        course at constant speed (what an EKF needs to align: ArduPilot's takes about 40 s on the deck), and the
        route's turns start once the vehicle hovers (:meth:`Mission.run`); turns come every turn_period_s of
        simulated time either way, so a run whose vehicle is up before the first one flies the same world."""
        a = self.args
        return "straight" if a.land_after is not None and a.route == "turning" else a.route

    def include(self) -> list[str]:
        return ((["ui"] if not self.args.headless else []) + (["record"] if self.args.record else [])
                + (["ardupilot"] if self.ardupilot else []))

    # ------------------------------------------------------------------ ArduPilot SITL
    def _sim_world_at_start(self) -> Any:
        """The sim's world at t = 0, built here from the sim's own command line (config, flags)."""
        from deckland.cli import _prepare
        from deckland.services.sim.service import resolve_options
        from deckland.services.sim.world import World

        sim = next(c for c in self._plan_children() if c.node == "sim")
        i = sim.args.index("run")
        _, ctx = _prepare("sim", sim.args[i + 2:], check_only=True)
        opts, params = resolve_options(ctx.args, ctx.config)
        return World(params, opts["seed"], external_autopilot=True)

    def sitl_home(self) -> str:
        """``--home LAT,LON,ALT,HDG`` of SITL: where the sim's vehicle starts (on the deck, nose along the ship;
        ALT above mean sea level), so SITL's GPS and the sim's RTK streams agree."""
        if not hasattr(self, "_sitl_home"):
            snap = self._sim_world_at_start().snapshot()
            self._sitl_home = (f"{snap.vehicle_lat_deg:.8f},{snap.vehicle_lon_deg:.8f},"
                               f"{snap.vehicle_alt_amsl_m:.3f},{snap.heading_deg:.1f}")
        return self._sitl_home

    def sitl_param_file(self) -> Path:
        assert self.sitl_dir is not None
        return self.sitl_dir / "deckland.parm"

    def sitl_defaults(self) -> list[Path]:
        """ArduPilot's copter defaults (when found beside the binary), then deckland's file (later ones win)."""
        binary = Path(self.args.ardupilot_sitl or ".")
        return [*ardupilot_defaults_beside(binary), self.sitl_param_file()]

    def write_sitl_params(self) -> Path:
        from deckland.services.sim.params import SimParams

        hover = self._sim_world_at_start().params.hover_thrust if self.ardupilot else SimParams().hover_thrust
        assert self.sitl_dir is not None
        copy_ardupilot_scripts(self.sitl_dir / "scripts")  # SITL runs ./scripts/*.lua (SCR_ENABLE 1)
        return write_sitl_params(self.sitl_param_file(), deckland_sitl_params(hover))

    def scenario_args(self, node: str) -> list[str]:
        """What the launcher's own options add to a service's command line (the scenario, the deck, logs)."""
        a = self.args
        if node == "sim":
            out = ["--seed", str(a.seed)]
            for flag, val in (("--wind", a.wind), ("--wind-dir", a.wind_dir), ("--sea-state", a.sea_state),
                              ("--ship-speed", a.ship_speed), ("--route", self.launch_route())):
                if val is not None:
                    out += [flag, str(val)]
            if a.ship_heading is not None:  # the heading the relative wind was resolved for, whatever a config says
                out += ["--param", f"ship_heading_deg={a.ship_heading}"]
            return out + ["--param", f"gusts={'true' if a.gusts else 'false'}", "--param",
                          f"turbulence={a.turbulence}", "--param", f"deck_radius_m={a.deck_radius}",
                          # the emulated vehicle is configured as deckland's vehicles are (README, VEHICLE_PARAMS)
                          *vehicle_param_args(), *self.boot_args()]
        if node == "fsm":
            return ["--param", f"hover_height_m={a.hover_height}", "--param", f"deck_radius_m={a.deck_radius}"]
        if node == "groundstation" and self.log_dir:
            return ["--log-dir", str(self.log_dir)]  # the Logs tab lists the recorder's files
        if node == "recorder" and self.log_dir:
            return ["--output-dir", str(self.log_dir)]
        return []

    #: switches that choose a variant of the system rather than leave a part out: its processes are required
    VARIANTS = ("ardupilot",)

    def _plan_children(self, target: graph.Target | None = None) -> list[Child]:
        run = [sys.executable, "-m", "deckland", "run"]
        target = target or graph.Target("sil", {**self._base_values(), "ardupilot_sitl": "", "sitl_instance": "0",
                                                "json_port": "0", "sitl_home": "", "sitl_defaults": ""})
        out = []
        for inst, label, args in graph.command_plan(target, include=self.include()):
            if inst.external:
                out.append(Child(label, args, node=inst.node, required=False,
                                 cwd=str(self.sitl_dir) if self.sitl_dir else None))
            else:
                out.append(Child(label, [*run, *args, *self.scenario_args(inst.node)], node=inst.node,
                                 alive=graph.alive_name(inst, target.values),
                                 required=inst.optional is None or inst.optional in self.VARIANTS))
        return out

    def _base_values(self) -> dict[str, str]:
        a = self.ardupilot
        self.ardupilot = False  # the values that do not need the sim's world
        try:
            return dict(self.target().values)
        finally:
            self.ardupilot = a

    def plan(self) -> list[Child]:
        """The processes to start, from the service graph (:data:`deckland.shared.graph.INSTANCES`)."""
        return self._plan_children(self.target())

    def check(self) -> list[str]:
        """Every planned process validated in this process (options, config, parameter ranges) before any starts:
        the problems, each with the service's own message."""
        from deckland.cli import check_service

        if self._scenario_problems:
            return list(self._scenario_problems)
        problems = []
        if self.ardupilot:
            exe = self.args.ardupilot_sitl
            if not exe:
                return [f"--autopilot ardupilot needs the ArduCopter SITL binary: --ardupilot-sitl PATH or "
                        f"{SITL_ENV}=PATH (build it with ArduPilot's own instructions, see the README)"]
            if not (Path(exe).is_file() and os.access(exe, os.X_OK)):
                return [f"ardupilot-sitl: {exe} is not an executable file (--ardupilot-sitl / {SITL_ENV})"]
        for c in self.plan():
            if c.node not in graph.NODE_BY_NAME:
                continue  # an external program (ArduPilot SITL): checked above
            i = c.args.index("run")
            msg = check_service(c.args[i + 1], c.args[i + 2:])
            if msg:
                problems.append(f"{c.name}: {msg}")
        return problems

    def _pump(self, child: Child, stream: IO[bytes], sink: IO[str] | None) -> None:
        prefix = f"[{child.name}] "
        for raw in iter(stream.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip()
            with self._out_lock:
                if sink is not None:
                    sink.write(line + "\n")
                    sink.flush()
                if not self.args.quiet:
                    sys.stderr.write(prefix + line + "\n")
                    sys.stderr.flush()
        stream.close()

    def start(self) -> None:
        if not self.args.free_ports:
            busy = [f"{n} {port}" for n, port in vars(self.ports).items()
                    if (n != "ui" or not self.args.headless) and _port_in_use(port)]
            if busy:
                raise SystemExit(f"deckland sil: port(s) already in use: {', '.join(busy)}; stop the other "
                                 "instance, pass other ports (--router-port, --mavlink-port, ...) or --free-ports")
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        if self.ardupilot:
            f = self.write_sitl_params()
            log.info("ArduPilot SITL -I%d: MAVLink tcp:127.0.0.1:%d, JSON frames to udp %d, home %s, "
                     "defaults %s", self.sitl_instance, *sitl_ports(self.sitl_instance).values(), self.sitl_home(),
                     ",".join(str(p) for p in self.sitl_defaults()))
            log.info("deckland's SITL parameters in %s", f)
        for child in self.plan():
            self._spawn(child)
            self.children.append(child)
            if child.name == "router":
                time.sleep(0.3)  # let the router bind before the others connect

    def _spawn(self, child: Child) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        mode = "a" if child.restarts else "w"
        sink = (self.log_dir / f"{child.name.replace(':', '-')}.log").open(mode) if self.log_dir else None
        child.proc = subprocess.Popen(child.args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
                                      start_new_session=True, cwd=child.cwd)
        assert child.proc.stdout is not None
        child.log_thread = threading.Thread(target=self._pump, args=(child, child.proc.stdout, sink), daemon=True)
        child.log_thread.start()
        log.info("started %s (pid %d)", child.name, child.proc.pid)

    #: restart delays after a service exits: systemd's Restart=always with a growing backoff
    RESTART_BACKOFF_S = (0.5, 1.0, 2.0, 4.0, 8.0)
    #: the world itself: restarting it would be a new world, so its exit ends a scripted run
    NOT_RESTARTED = ("sim", "ardupilot-sitl")  # and ArduPilot SITL: a restart is a reboot on the deck

    def supervise(self) -> list[Child]:
        """Restart services that exited (after a backoff), as systemd does in the field; returns the children
        that exited and are not restarted (the sim, or every child with --no-restart)."""
        gone = []
        now = time.monotonic()
        for c in self.dead_children():
            if not self.args.restart or c.node in self.NOT_RESTARTED or self._stop.is_set():
                gone.append(c)
                continue
            if c.restart_at is None:
                assert c.proc is not None
                c.exits.append(c.proc.returncode)
                delay = self.RESTART_BACKOFF_S[min(len(c.exits) - 1, len(self.RESTART_BACKOFF_S) - 1)]
                c.restart_at = now + delay
                log.error("%s exited with code %s; restarting in %.1f s", c.name, c.proc.returncode, delay)
            elif now >= c.restart_at:
                c.restarts += 1
                c.restart_at = None
                self._spawn(c)
        return gone

    def dead_children(self) -> list[Child]:
        return [c for c in self.children if c.proc is not None and c.proc.poll() is not None]

    def stop(self) -> None:
        for c in reversed(self.children):
            if c.proc and c.proc.poll() is None:
                try:
                    os.killpg(c.proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 8.0
        for c in self.children:
            if c.proc is None:
                continue
            try:
                c.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop in time: killing it", c.name)
                try:
                    os.killpg(c.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                c.proc.wait(5)
        for c in self.children:
            if c.log_thread:
                c.log_thread.join(2)
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def services(self) -> list[dict[str, Any]]:
        return [{"name": c.name, "pid": c.proc.pid if c.proc else None, "restarts": c.restarts,
                 "exit_codes": list(c.exits)} for c in self.children]


@dataclass
class Watch:
    """What the launcher follows on zenoh during a scripted run."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    alive: set[str] = field(default_factory=set)
    fsm: FsmState | None = None
    truth: SimTruth | None = None
    contact: ContactEvent | None = None
    results: dict[str, CommandResult] = field(default_factory=dict)
    states_seen: list[tuple[float, str, str]] = field(default_factory=list)  # (sim time, state, reason)
    max_error_after_land_m: float = 0.0
    land_sim_time_s: float | None = None
    sim_counters: dict[str, int] = field(default_factory=dict)  # the sim's Health counters (overruns, resyncs)
    route_started_s: float | None = None  # sim time the ship left its steady launch course
    takeoff_sim_time_s: float | None = None  # sim time the takeoff command was accepted


def _subscribe(session: Any, vehicle: str, w: Watch) -> list[Any]:
    def on_alive(sample: Any) -> None:
        parsed = keys.parse_alive(str(sample.key_expr))
        if parsed is None:
            return
        name = f"{parsed[1]}:{parsed[0]}"
        with w.lock:
            if str(sample.kind).endswith("PUT"):
                w.alive.add(name)
            else:
                w.alive.discard(name)

    def typed(cls: type[Message], fn: Any) -> Any:
        def handler(sample: Any) -> None:
            try:
                msg = decode(sample.payload.to_bytes(), cls)
            except DecodeError as exc:
                log.warning("ignoring bad %s: %s", cls.__name__, exc)
                return
            with w.lock:
                fn(msg)
        return handler

    def on_fsm(m: FsmState) -> None:
        prev = w.fsm
        w.fsm = m
        t = w.truth.sim_time_s if w.truth else 0.0
        if prev is None or prev.state != m.state:
            w.states_seen.append((t, m.state, m.reason))
        if w.land_sim_time_s is not None and w.contact is None and m.state not in ("LANDED", "IDLE"):
            w.max_error_after_land_m = max(w.max_error_after_land_m, m.horizontal_error_m)

    def on_truth(m: SimTruth) -> None:
        w.truth = m

    def on_contact(m: ContactEvent) -> None:
        # the landing's touchdown is the first contact after the land command (a bounce on a heaving deck during
        # takeoff is a contact too, and is not the landing)
        if w.contact is None and w.land_sim_time_s is not None and m.sim_time_s >= w.land_sim_time_s:
            w.contact = m

    def on_result(m: CommandResult) -> None:
        w.results[m.id] = m

    def on_sim_health(m: Health) -> None:
        w.sim_counters = dict(m.counters)

    return [
        session.liveliness().declare_subscriber(keys.ALL_ALIVE, on_alive, history=True),
        session.declare_subscriber(keys.fsm_state(vehicle), typed(FsmState, on_fsm)),
        session.declare_subscriber(keys.sim_truth(), typed(SimTruth, on_truth)),
        session.declare_subscriber(keys.sim_contact(), typed(ContactEvent, on_contact)),
        session.declare_subscriber(keys.fsm_command_result(vehicle), typed(CommandResult, on_result)),
        session.declare_subscriber(keys.health(keys.SIM, "sim"), typed(Health, on_sim_health)),
    ]


class Mission:
    """The scripted run: takeoff, hover, land command, wait for the end, report."""

    def __init__(self, launcher: Launcher, args: argparse.Namespace) -> None:
        self.launcher = launcher
        self.args = args
        self.vehicle = args.vehicle
        zs = ZenohSettings(mode="peer", connect=[f"tcp/127.0.0.1:{launcher.ports.router}"], multicast=False)
        self.session = open_session(zs)
        self.watch = Watch()
        self._subs = _subscribe(self.session, self.vehicle, self.watch)
        self._cmd_pub = self.session.declare_publisher(keys.fsm_command(self.vehicle))

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # session may be closing
                pass
        self.session.close()

    def command(self, name: OperatorCommandName) -> str:
        cid = f"sil-{name}-{uuid.uuid4().hex[:8]}"
        now = time.time()
        self._cmd_pub.put(encode(OperatorCommand(stamp_s=now, sample_time_s=now, id=cid, command=name,
                                                 source="deckland-sil")))
        log.info("sent %s command (%s)", name, cid)
        return cid

    def _wait(self, pred: Any, timeout_s: float, what: str) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self.launcher._stop.is_set():
            gone = [c.name for c in self.launcher.supervise()]
            if gone:
                raise RuntimeError(f"service(s) exited: {', '.join(gone)}")
            with self.watch.lock:
                if pred(self.watch):
                    return True
            time.sleep(0.05)
        if not self.launcher._stop.is_set():
            log.warning("timed out waiting for %s", what)
        return False

    def _start_route(self) -> None:
        """Airborne: the ship leaves its steady launch course for the requested route (a live sim parameter)."""
        a = self.args
        if self.launcher.launch_route() == a.route:
            return
        now = time.time()
        pid = f"sil-route-{uuid.uuid4().hex[:8]}"
        self.session.put(keys.params_set(keys.SIM, "sim"),
                         encode(ParamUpdate(stamp_s=now, sample_time_s=now, id=pid, values={"route": a.route})))
        with self.watch.lock:
            t = self.watch.truth.sim_time_s if self.watch.truth else math.nan
            self.watch.route_started_s = t
        log.info("airborne: the ship starts its %s route (sim time %.1f s)", a.route, t)

    def _send_until_accepted(self, name: OperatorCommandName, deadline: float) -> CommandResult | None:
        while time.monotonic() < deadline and not self.launcher._stop.is_set():
            cid = self.command(name)
            if self._wait(lambda w, cid=cid: cid in w.results, 3.0, f"{name} result"):
                res = self.watch.results[cid]
                if res.accepted:
                    return res
                log.warning("%s refused: %s; retrying", name, res.reason)
                time.sleep(1.0)
        return None

    def run(self) -> dict[str, Any]:
        a = self.args
        t_start = time.monotonic()
        deadline = t_start + a.timeout
        outcome: str | None = None
        detail = ""
        need = [c.alive for c in self.launcher.children if c.required]
        if not self._wait(lambda w: all(n in w.alive for n in need), min(60.0, a.timeout), "services alive"):
            missing = sorted(set(need) - self.watch.alive)
            return self._report("timeout", f"services not alive: {', '.join(missing)}")
        log.info("all services alive; waiting for valid data")
        self._wait(lambda w: w.fsm is not None and w.fsm.data_ok, min(60.0, a.timeout), "FSM data_ok")
        if self._send_until_accepted("takeoff", deadline) is None:
            return self._report("timeout", "takeoff command never accepted")
        with self.watch.lock:
            self.watch.takeoff_sim_time_s = self.watch.truth.sim_time_s if self.watch.truth else None
        hover = a.hover_height

        def at_hover(w: Watch) -> bool:
            f = w.fsm
            return bool(f and f.state == "HOVER" and abs(f.height_above_deck_m - hover) < 1.0
                        and f.horizontal_error_m < 1.5)

        if not self._wait(at_hover, deadline - time.monotonic(), "hover point"):
            return self._report("timeout", "never reached the hover point")
        self._start_route()
        log.info("at the hover point; land command in %.1f s", a.land_after)
        self._wait(lambda w: False, a.land_after, "land-after delay")
        if self._send_until_accepted("land", deadline) is None:
            return self._report("timeout", "land command never accepted")
        with self.watch.lock:
            self.watch.land_sim_time_s = self.watch.truth.sim_time_s if self.watch.truth else None
        if not a.until_landed:
            return self._report("timeout", "not waiting for the landing (--until-landed not given)")

        def ended(w: Watch) -> bool:
            if w.contact is not None:
                return True
            f = w.fsm
            return bool(f and f.state in ("HOVER", "IDLE") and not f.land_requested)

        if not self._wait(ended, deadline - time.monotonic(), "end of landing"):
            return self._report("timeout", f"no touchdown within {a.timeout:.0f} s")
        with self.watch.lock:
            c = self.watch.contact
            f = self.watch.fsm
        if c is not None:
            outcome = c.outcome
            detail = c.detail
            # give the FSM time to confirm LANDED (the land detector, then the disarm: disarm_timeout_s 8 s at most)
            self._wait(lambda w: w.fsm is not None and w.fsm.state == "LANDED", 12.0, "FSM LANDED")
        else:
            outcome = "aborted"
            detail = f.reason if f else ""
        return self._report(outcome, detail)

    def _report(self, outcome: str, detail: str) -> dict[str, Any]:
        a = self.args
        with self.watch.lock:
            c = self.watch.contact
            truth = self.watch.truth
            f = self.watch.fsm
            land_t = self.watch.land_sim_time_s
            rep: dict[str, Any] = {
                "outcome": outcome,
                "detail": detail,
                "touchdown_error_m": round(c.touchdown_error_m, 4) if c else None,
                "touchdown_rel_vz_mps": round(c.touchdown_rel_vz_mps, 4) if c else None,
                "touchdown_north_m": round(c.touchdown_north_m, 4) if c else None,
                "touchdown_east_m": round(c.touchdown_east_m, 4) if c else None,
                "deck_radius_m": truth.deck_radius_m if truth else a.deck_radius,
                "time_to_land_s": round(c.sim_time_s - land_t, 3) if (c and land_t is not None) else None,
                "wind_mps": a.wind,
                "wind_dir_deg": a.wind_dir,
                "wind_off_bow_deg": a.wind_off_bow,
                "gusts": a.gusts,
                "ship_speed_mps": a.ship_speed,
                "route": a.route,
                "autopilot": getattr(a, "autopilot", "builtin"),
                "launch_route": self.launcher.launch_route(),
                "route_started_sim_time_s": (round(self.watch.route_started_s, 2)
                                             if self.watch.route_started_s is not None else None),
                "takeoff_accepted_sim_time_s": (round(self.watch.takeoff_sim_time_s, 2)
                                                if self.watch.takeoff_sim_time_s is not None else None),
                "sea_state": a.sea_state,
                "seed": a.seed,
                "retries": f.retries if f else None,
                "max_horizontal_error_after_land_m": round(self.watch.max_error_after_land_m, 3),
                "deck_tilt_rad": round(c.deck_tilt_rad, 4) if c else None,
                # did the simulator keep real time? (resyncs: it fell behind and jumped ahead; a run with resyncs
                # had gaps in its GNSS streams, which the services rightly treat as stale data)
                "sim_realtime": {k: self.watch.sim_counters.get(k, 0) for k in ("overruns", "resyncs")},
                "fsm_states": [{"sim_time_s": round(t, 2), "state": s, "reason": r}
                               for t, s, r in self.watch.states_seen],
                "services": self.launcher.services(),
                "restarts": {c.name: c.restarts for c in self.launcher.children if c.restarts or c.exits},
            }
        return rep


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="deckland sil", description=__doc__.split("\n\n")[0])
    p.add_argument("--headless", action="store_true", help="no ground station; for scripted runs")
    p.add_argument("--land-after", type=float, default=None, metavar="S",
                   help="scripted run: take off, then send the land command S seconds after reaching the hover point")
    p.add_argument("--until-landed", action="store_true", help="scripted run: exit when the landing ends")
    p.add_argument("--timeout", type=float, default=300.0, help="scripted run: give up after this many seconds")
    p.add_argument("--report", default=None, metavar="FILE", help="write the run's report (JSON) here")
    p.add_argument("--seed", type=int, default=1, help="world seed: wind, gusts, waves, route, GNSS noise")
    p.add_argument("--wind", type=float, default=0.0, help="mean wind speed, m/s")
    p.add_argument("--wind-dir", type=float, default=None, help="direction the wind blows from, deg (default 0)")
    p.add_argument("--wind-off-bow", type=float, default=None, metavar="DEG",
                   help="the ship steered for the recovery, as the envelope's signed sweeps fly it: the wind from "
                        "DEG off the bow (0 on the bow, 180 from astern, clockwise), on a straight course (not "
                        "with --wind-dir or --route turning)")
    p.add_argument("--sea-state", type=int, default=0, help="sea state 0-7 (Pierson-Moskowitz)")
    p.add_argument("--ship-speed", type=float, default=3.0, help="ship speed, m/s (default 3, about 6 knots)")
    p.add_argument("--route", choices=["straight", "turning"], default=None,
                   help="ship route (default turning: a turn about every 50 s, as in the thesis; straight with "
                        "--wind-off-bow)")
    p.add_argument("--gusts", action=argparse.BooleanOptionalAction, default=True,
                   help="Dryden gusts on the mean wind (default on)")
    p.add_argument("--turbulence", choices=["light", "moderate"], default="light", help="Dryden intensity")
    p.add_argument("--deck-radius", type=float, default=1.5, help="deck radius, m (reported)")
    p.add_argument("--hover-height", type=float, default=15.0, help="hover height above the deck, m")
    p.add_argument("--autopilot", choices=["builtin", "ardupilot"], default="builtin",
                   help="builtin (default): the sim's ArduCopter emulation; ardupilot: a real ArduCopter SITL "
                        "(--ardupilot-sitl) flies the sim's vehicle through its JSON physics interface")
    p.add_argument("--ardupilot-sitl", default=os.environ.get(SITL_ENV) or None, metavar="PATH",
                   help=f"ArduCopter SITL binary (build/sitl/bin/arducopter of an ArduPilot tree; default "
                        f"${SITL_ENV})")
    p.add_argument("--sitl-boot", action="store_true",
                   help="built-in autopilot: boot like ArduCopter SITL (arming refused until 24 s, then until 44 s "
                        "without a position estimate), to compare with --autopilot ardupilot on the same ship")
    p.add_argument("--sitl-instance", type=int, default=0, metavar="N",
                   help="ArduPilot SITL instance -I N: MAVLink TCP 5760+10N, JSON UDP 9002+10N (default 0; "
                        "--free-ports picks a free one)")
    p.add_argument("--vehicle", default="hexa1", help="vehicle id")
    p.add_argument("--config", default=None, help="deckland TOML config passed to every service")
    p.add_argument("--free-ports", action="store_true", help="pick free ports for everything (tests, parallel runs)")
    p.add_argument("--router-port", type=int, default=7447)
    p.add_argument("--mavlink-port", type=int, default=5760)
    p.add_argument("--gnss-vehicle-port", type=int, default=52001)
    p.add_argument("--gnss-platform-port", type=int, default=52002)
    p.add_argument("--ui-port", type=int, default=8080)
    p.add_argument("--record", action=argparse.BooleanOptionalAction, default=True,
                   help="run the MCAP recorder (default on; files in --log-dir, else ./logs)")
    p.add_argument("--log-dir", default=None,
                   help="MCAP files and each service's log lines (DIR/<service>.log) go here")
    p.add_argument("--quiet", action="store_true", help="do not echo the services' log lines")
    p.add_argument("--restart", action=argparse.BooleanOptionalAction, default=True,
                   help="restart a service that exits, with a backoff, as systemd does in the field (default on; "
                        "the sim is never restarted: its exit ends the run)")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    return p


def resolve_scenario(args: argparse.Namespace) -> list[str]:
    """Fill in the scenario's defaults, the relative wind (``--wind-off-bow``) as a compass direction for the ship's
    steady heading; the options that contradict it, each with what to fix."""
    from deckland.services.sim.params import SimParams

    off = args.wind_off_bow
    if off is None:
        args.wind_dir = 0.0 if args.wind_dir is None else args.wind_dir
        args.route = args.route or "turning"
        args.ship_heading = None
        return []
    problems = []
    if not 0.0 <= off < 360.0:
        problems.append(f"--wind-off-bow {off:g}: give the relative wind in [0, 360) deg off the bow")
    if args.wind_dir is not None:
        problems.append("--wind-off-bow and --wind-dir both set: the relative wind sets the compass direction, "
                        "give one of them")
    if args.route == "turning":
        problems.append("--wind-off-bow with --route turning: a relative wind needs the ship on a steady course "
                        "(--route straight, the default with --wind-off-bow)")
    args.ship_heading = SimParams().ship_heading_deg
    args.wind_dir = (args.ship_heading + off) % 360.0
    args.route = "straight"
    return problems


def main(argv: list[str] | None = None) -> int:
    from deckland.cli import setup_logging

    args = build_parser().parse_args(argv)
    setup_logging(args.log_level)
    scripted = args.land_after is not None
    launcher = Launcher(args)
    problems = launcher.check()
    if problems:
        for msg in problems:
            log.error("cannot start %s", msg)
        log.error("nothing started: fix the option(s) above")
        return 2

    def on_signal(signum: int, _frame: Any) -> None:
        log.info("signal %d: stopping all services", signum)
        launcher._stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    report: dict[str, Any] | None = None
    mission: Mission | None = None
    try:
        launcher.start()
        if not args.headless:
            log.info("ground station: http://127.0.0.1:%d", launcher.ports.ui)
        if scripted:
            mission = Mission(launcher, args)
            try:
                report = mission.run()
            except RuntimeError as exc:
                log.error("%s", exc)
                report = mission._report("crashed" if "sim" in str(exc) else "timeout", str(exc))
        else:
            log.info("SIL running; Ctrl-C stops every service")
            reported: set[str] = set()
            while not launcher._stop.wait(0.5):
                # a service that exits is restarted after a backoff (the ground station shows it dead meanwhile);
                # one that is not (the sim, or --no-restart) is reported and the rest keeps running
                for c in launcher.supervise():
                    if c.name not in reported:
                        reported.add(c.name)
                        log.error("%s exited with code %s; the other services keep running (Ctrl-C stops all)",
                                  c.name, c.proc.returncode if c.proc else "?")
    finally:
        if mission is not None:
            mission.close()
        launcher.stop()
    if report is not None:
        text = json.dumps(report, indent=2)
        if args.report:
            Path(args.report).write_text(text + "\n")
        log.info("outcome: %s (touchdown error %s m, closing speed %s m/s, time to land %s s)",
                 report["outcome"], report["touchdown_error_m"], report["touchdown_rel_vz_mps"],
                 report["time_to_land_s"])
        print(text)
        return 0 if report["outcome"] == "landed" else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
