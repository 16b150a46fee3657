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

from deckland.shared import keys
from deckland.shared.codec import DecodeError, decode, encode
from deckland.shared.messages import CommandResult, ContactEvent, FsmState, Health, OperatorCommand, SimTruth
from deckland.shared.zenoh_config import ZenohSettings, open_session

log = logging.getLogger("deckland.sil")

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


@dataclass
class Child:
    name: str
    args: list[str]
    proc: subprocess.Popen | None = None
    log_thread: threading.Thread | None = None


def _sim_origin() -> str:
    from deckland.services.sim.params import SimParams

    p = SimParams()
    return f"{p.origin_lat_deg},{p.origin_lon_deg},{p.origin_height_m}"


class Launcher:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.ports = Ports.free() if args.free_ports else Ports(args.router_port, args.mavlink_port,
                                                               args.gnss_vehicle_port, args.gnss_platform_port,
                                                               args.ui_port)
        self.vehicle = args.vehicle
        self.children: list[Child] = []
        self._stop = threading.Event()
        self._out_lock = threading.Lock()
        self.log_dir: Path | None = Path(args.log_dir) if args.log_dir else None

    # ------------------------------------------------------------------ processes
    def plan(self) -> list[Child]:
        a, p, v = self.args, self.ports, self.vehicle
        router_ep = f"tcp/127.0.0.1:{p.router}"
        common = ["--connect", router_ep, "--vehicle", v, "--log-level", a.log_level]
        if a.config:
            common += ["--config", a.config]
        run = [sys.executable, "-m", "deckland", "run"]
        origin = _sim_origin()
        sim_flags = ["--mavlink-port", str(p.mavlink), "--gnss-vehicle-port", str(p.gnss_vehicle),
                     "--gnss-platform-port", str(p.gnss_platform), "--seed", str(a.seed)]
        for flag, val in (("--wind", a.wind), ("--wind-dir", a.wind_dir), ("--sea-state", a.sea_state),
                          ("--ship-speed", a.ship_speed), ("--route", a.route)):
            if val is not None:
                sim_flags += [flag, str(val)]
        sim_flags += ["--param", f"gusts={'true' if a.gusts else 'false'}", "--param", f"turbulence={a.turbulence}"]
        plan = [
            Child("router", [*run, "router", "--listen", router_ep, "--log-level", a.log_level]),
            Child("sim", [*run, "sim", *common, *sim_flags]),
            Child(f"rtk-relay:{v}", [*run, "rtk-relay", *common, "--rover", v, "--format", "llh",
                                      "--source", f"tcpcli://127.0.0.1:{p.gnss_vehicle}", "--origin", origin]),
            Child("rtk-relay:platform", [*run, "rtk-relay", *common, "--rover", "platform", "--format", "llh",
                                         "--source", f"tcpcli://127.0.0.1:{p.gnss_platform}", "--origin", origin]),
            Child("platform-estimator", [*run, "platform-estimator", *common]),
            Child("controller", [*run, "controller", *common]),
            Child("fsm", [*run, "fsm", *common]),
            Child("mavlink-gateway", [*run, "mavlink-gateway", *common, "--autopilot", f"tcp:127.0.0.1:{p.mavlink}"]),
        ]
        if not a.headless:
            gs = [*run, "groundstation", *common, "--port", str(p.ui)]
            if self.log_dir:
                gs += ["--log-dir", str(self.log_dir)]  # the Logs tab lists the recorder's files
            plan.append(Child("groundstation", gs))
        if a.record:
            rec = [*run, "recorder", *common]
            if self.log_dir:
                rec += ["--output-dir", str(self.log_dir)]
            plan.append(Child("recorder", rec))
        return plan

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
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        for child in self.plan():
            sink = (self.log_dir / f"{child.name.replace(':', '-')}.log").open("w") if self.log_dir else None
            child.proc = subprocess.Popen(child.args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
                                          start_new_session=True)
            assert child.proc.stdout is not None
            child.log_thread = threading.Thread(target=self._pump, args=(child, child.proc.stdout, sink), daemon=True)
            child.log_thread.start()
            self.children.append(child)
            log.info("started %s (pid %d)", child.name, child.proc.pid)
            if child.name == "router":
                time.sleep(0.3)  # let the router bind before the others connect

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

    def services(self) -> list[dict[str, Any]]:
        return [{"name": c.name, "pid": c.proc.pid if c.proc else None} for c in self.children]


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

    def typed(cls: type, fn: Any) -> Any:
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


REQUIRED = ("router:ground", "sim:sim", "platform-estimator:platform", "rtk-relay:platform")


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

    def command(self, name: str) -> str:
        cid = f"sil-{name}-{uuid.uuid4().hex[:8]}"
        now = time.time()
        self._cmd_pub.put(encode(OperatorCommand(stamp_s=now, sample_time_s=now, id=cid, command=name,
                                                 source="deckland-sil")))
        log.info("sent %s command (%s)", name, cid)
        return cid

    def _wait(self, pred: Any, timeout_s: float, what: str) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self.launcher._stop.is_set():
            dead = [c.name for c in self.launcher.dead_children()]
            if dead:
                raise RuntimeError(f"service(s) exited: {', '.join(dead)}")
            with self.watch.lock:
                if pred(self.watch):
                    return True
            time.sleep(0.05)
        if not self.launcher._stop.is_set():
            log.warning("timed out waiting for %s", what)
        return False

    def _send_until_accepted(self, name: str, deadline: float) -> CommandResult | None:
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
        vid = self.vehicle
        need = (*REQUIRED, f"rtk-relay:{vid}", f"controller:{vid}", f"fsm:{vid}", f"mavlink-gateway:{vid}")
        if not self._wait(lambda w: all(n in w.alive for n in need), min(60.0, a.timeout), "services alive"):
            missing = sorted(set(need) - self.watch.alive)
            return self._report("timeout", f"services not alive: {', '.join(missing)}")
        log.info("all services alive; waiting for valid data")
        self._wait(lambda w: w.fsm is not None and w.fsm.data_ok, min(60.0, a.timeout), "FSM data_ok")
        if self._send_until_accepted("takeoff", deadline) is None:
            return self._report("timeout", "takeoff command never accepted")
        hover = a.hover_height

        def at_hover(w: Watch) -> bool:
            f = w.fsm
            return bool(f and f.state == "HOVER" and abs(f.height_above_deck_m - hover) < 1.0
                        and f.horizontal_error_m < 1.5)

        if not self._wait(at_hover, deadline - time.monotonic(), "hover point"):
            return self._report("timeout", "never reached the hover point")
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
            # give the FSM a moment to confirm LANDED (disarm) for the record
            self._wait(lambda w: w.fsm is not None and w.fsm.state == "LANDED", 5.0, "FSM LANDED")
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
                "gusts": a.gusts,
                "ship_speed_mps": a.ship_speed,
                "route": a.route,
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
    p.add_argument("--wind-dir", type=float, default=0.0, help="direction the wind blows from, deg")
    p.add_argument("--sea-state", type=int, default=0, help="sea state 0-7 (Pierson-Moskowitz)")
    p.add_argument("--ship-speed", type=float, default=3.0, help="ship speed, m/s (default 3, about 6 knots)")
    p.add_argument("--route", choices=["straight", "turning"], default="turning",
                   help="ship route (default turning: a turn about every 50 s, as in the thesis)")
    p.add_argument("--gusts", action=argparse.BooleanOptionalAction, default=True,
                   help="Dryden gusts on the mean wind (default on)")
    p.add_argument("--turbulence", choices=["light", "moderate"], default="light", help="Dryden intensity")
    p.add_argument("--deck-radius", type=float, default=1.5, help="deck radius, m (reported)")
    p.add_argument("--hover-height", type=float, default=15.0, help="hover height above the deck, m")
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
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    return p


def main(argv: list[str] | None = None) -> int:
    from deckland.cli import setup_logging

    args = build_parser().parse_args(argv)
    setup_logging(args.log_level)
    scripted = args.land_after is not None
    launcher = Launcher(args)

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
                # a service that exits is reported (the ground station shows it dead); the rest keeps running,
                # so a service can be restarted by hand (`deckland run NAME ...`) while the SIL flies
                for c in launcher.dead_children():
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
