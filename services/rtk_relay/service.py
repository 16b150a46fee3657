"""rtk-relay: reads one rover's RTKLIB solution stream (rtkrcv TCP, serial, or a recorded file) and publishes
RtkSolution in NED about the RTK origin (the base) on deckland/<rover>/rtk/solution. One instance per rover.

    deckland run rtk-relay --rover NAME --source URL --format llh|xyz|enu|nmea [--origin LAT,LON,HEIGHT]

Sources (RTKLIB notation): tcpcli://HOST:PORT, tcpsvr://:PORT, tcpsvr://HOST:PORT, serial://DEVICE:BAUD,
file://PATH. The origin comes from --origin, else the config file ([rtk-relay.<rover>] origin = "lat,lon,h"),
else a recorded file's `% ref pos` header; llh/xyz/nmea need one (enu is already relative to the base).
"""

from __future__ import annotations

import argparse
import logging
import queue
import time
from functools import partial
from pathlib import Path
from typing import Any

from deckland.shared import graph, keys
from deckland.shared.geodesy import NedFrame, parse_origin
from deckland.shared.params import load
from deckland.shared.service import Service, ServiceContext

from .convert import frame_from_ref_pos
from .core import RelayConfig, RelayCore, health_status
from .params import RtkRelayParams
from .parsers import FORMATS, HeaderInfo, nmea_line_epoch_s, parse_header_line, solution_line_epoch_s
from .sources import Source, SourceEvent, SourceSpec, make_source, parse_source

log = logging.getLogger("deckland.rtk-relay")

#: options that may come from the command line or the [rtk-relay.<rover>] table (everything else = a parameter)
OPTION_KEYS = ("source", "format", "origin", "time_system", "separator", "replay_speed", "replay_fast")
TICK_HZ = 20.0


#: its live parameters (the rest of its config table)
PARAMS = RtkRelayParams
#: keys of this service's config table besides its parameters (deckland.cli checks config files with it)
CONFIG_OPTIONS = OPTION_KEYS


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("rtk-relay")
    g.add_argument("--rover", default=None, metavar="NAME",
                   help="rover name = key scope, e.g. platform or hexa1 (default: the vehicle id)")
    g.add_argument("--source", default=None, metavar="URL",
                   help="tcpcli://HOST:PORT | tcpsvr://[HOST]:PORT | serial://DEVICE:BAUD | file://PATH")
    g.add_argument("--format", default=None, choices=FORMATS, help="RTKLIB solution format of the stream")
    g.add_argument("--origin", default=None, metavar="LAT,LON,HEIGHT",
                   help="NED origin = the RTK base (deg, deg, m ellipsoidal)")
    g.add_argument("--time-system", default=None, choices=["auto", "gpst", "utc", "jst"],
                   help="time scale of the solution lines (default auto: the header's label, else GPST)")
    g.add_argument("--separator", default=None, metavar="SEP", help="RTKLIB out-fieldsep, if not blanks")
    g.add_argument("--replay-speed", type=float, default=None, metavar="FACTOR",
                   help="file:// sources: replay speed factor (default 1 = recorded speed)")
    g.add_argument("--replay-fast", action="store_true", default=None,
                   help="file:// sources: replay as fast as possible")


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return args.rover or vehicle


def _origin_from_config(value: Any) -> NedFrame:
    if isinstance(value, str):
        return parse_origin(value)
    if isinstance(value, list | tuple) and len(value) == 3:
        try:
            return NedFrame(float(value[0]), float(value[1]), float(value[2]))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"config origin must be [lat, lon, height] numbers, got {value!r}") from exc
    raise ValueError(f"config origin must be \"LAT,LON,HEIGHT\" or [lat, lon, height], got {value!r}")


def header_of_file(path: str, max_lines: int = 400) -> HeaderInfo:
    """The ``%`` header of a recorded solution file (for its ref pos)."""
    info = HeaderInfo()
    with Path(path).open("rb") as fh:
        for i, raw in enumerate(fh):
            if i >= max_lines:
                break
            line = raw.decode("ascii", "replace").strip()
            if line.startswith("%"):
                parse_header_line(line, info)
    return info


def resolve(ctx: ServiceContext) -> tuple[dict[str, Any], dict[str, Any]]:
    """Options (command line over config file) and parameter values, with clear errors."""
    args, cfg = ctx.args, dict(ctx.config)
    opts: dict[str, Any] = {k: cfg.pop(k, None) for k in OPTION_KEYS}
    for k in OPTION_KEYS:
        v = getattr(args, k, None)
        if v is not None:
            opts[k] = v
    param_names = set(RtkRelayParams.__struct_fields__)
    unknown = sorted(set(cfg) - param_names)
    if unknown:
        raise ValueError(f"unknown rtk-relay setting(s) {', '.join(unknown)}; options: {', '.join(OPTION_KEYS)}; "
                         f"parameters: {', '.join(sorted(param_names))}")
    if not opts["source"]:
        raise ValueError("no source: pass --source URL (tcpcli://HOST:PORT, tcpsvr://:PORT, serial://DEV:BAUD, "
                         "file://PATH) or set source in [rtk-relay.<rover>]")
    if not opts["format"]:
        raise ValueError("no format: pass --format llh|xyz|enu|nmea (RTKLIB outstr*-format)")
    if opts["format"] not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {opts['format']!r}")
    return opts, cfg


def run(ctx: ServiceContext) -> int:
    opts, param_values = resolve(ctx)
    spec: SourceSpec = parse_source(str(opts["source"]))
    fmt = str(opts["format"])
    rover = ctx.scope
    keys.check_segment(rover)
    origin: NedFrame | None = None
    origin_from = ""
    if opts["origin"] is not None:
        origin = _origin_from_config(opts["origin"])
        origin_from = "--origin/config"
    elif spec.kind == "file":
        if not Path(spec.path).is_file():
            raise FileNotFoundError(f"source file not found: {spec.path}")
        h = header_of_file(spec.path)
        if h.ref_pos is not None:
            origin = frame_from_ref_pos(h.ref_pos, h.ref_pos_is_ecef)
            origin_from = "the file's % ref pos header"
    if origin is None and fmt != "enu":
        raise ValueError(f"format {fmt} needs an NED origin (the RTK base): pass --origin LAT,LON,HEIGHT "
                         "(or set origin in [rtk-relay.<rover>] of the config file)")
    speed: float | None = 1.0
    if opts["replay_fast"]:
        speed = None
    elif opts["replay_speed"] is not None:
        speed = float(opts["replay_speed"])
        if not speed > 0.0:
            raise ValueError(f"--replay-speed must be > 0, got {speed}")
    cfg = RelayConfig(rover=rover, source_format=fmt, origin=origin,
                      time_system=str(opts["time_system"] or "auto"), separator=opts["separator"])
    params = load(RtkRelayParams, param_values)
    ctx.validated()
    core = RelayCore(cfg)
    events: queue.Queue[SourceEvent] = queue.Queue(maxsize=10000)
    epoch_fn = nmea_line_epoch_s if fmt == "nmea" else partial(solution_line_epoch_s, separator=cfg.separator)
    try:
        source: Source = make_source(spec, events, epoch_of_line=epoch_fn, replay_speed=speed,
                                     backoff_min_s=params.reconnect_min_s, backoff_max_s=params.reconnect_max_s)
    except OSError as exc:
        raise ValueError(f"cannot open source {spec.describe()}: {exc}") from exc

    svc = Service(ctx, params=params)
    pub = svc.publisher(graph.RTK_SOLUTION, rover=rover)
    svc.log.info("rover %s: %s, format %s, origin %s%s", rover, spec.describe(), fmt,
                 f"{origin.lat_deg:.9f},{origin.lon_deg:.9f},{origin.height_m:.4f}" if origin else "none",
                 f" (from {origin_from})" if origin_from else "")

    def on_params(p: RtkRelayParams) -> None:
        source.backoff_min_s, source.backoff_max_s = p.reconnect_min_s, p.reconnect_max_s

    svc.on_params(on_params)
    state: dict[str, Any] = {"last_epoch_recv": None, "finished": False, "last_reject_log": 0.0,
                             "logged_rejects": 0, "disconnects": 0}
    period = 1.0 / TICK_HZ

    def handle(ev: SourceEvent) -> None:
        if ev.kind == "data":
            now = time.time()
            for sol in core.feed(ev.data, now):
                pub.put(sol)
                state["last_epoch_recv"] = now
        elif ev.kind == "connected":
            core.reset_stream()
        elif ev.kind == "disconnected":
            state["disconnects"] += 1
            core.reset_stream()
        elif ev.kind == "eof":
            for sol in core.flush(time.time()):
                pub.put(sol)
                state["last_epoch_recv"] = time.time()
            state["finished"] = True
            svc.log.info("source finished: %s (%d epochs)", ev.detail, core.counters.epochs)

    def log_rejects(now: float) -> None:
        rej = core.take_rejects()
        if not rej:
            return
        total = core.counters.lines_rejected
        if now - state["last_reject_log"] >= 5.0:
            r = rej[-1]
            svc.log.warning("rejected %d line(s) since last report (%d total, by reason %s); last: %s (%s) %r",
                            total - state["logged_rejects"], total, dict(core.counters.rejected), r.reason,
                            r.detail, r.line)
            state["last_reject_log"] = now
            state["logged_rejects"] = total

    def tick(now: float) -> None:
        deadline = time.monotonic() + period * 0.95  # wait for data most of the period: low latency
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            try:
                ev = events.get(timeout=remaining)
            except queue.Empty:
                break
            handle(ev)
        t = time.time()
        log_rejects(t)
        c = svc.counters
        for k, v in core.counters.as_dict().items():
            c[k] = v
        c["reconnects"] = source.reconnects
        c["connected"] = int(source.connected)
        c["connect_failures"] = source.failures
        c["disconnects"] = state["disconnects"]
        c["events_dropped"] = source.dropped_events
        p: RtkRelayParams = svc.params
        last = core.last
        status, detail = health_status(connected=source.connected, last_fix=last.fix if last else None,
                                       last_epoch_recv_s=state["last_epoch_recv"], now=t,
                                       stale_after_s=p.stale_after_s, min_fix=p.min_fix,
                                       source_finished=state["finished"])
        svc.set_status(status, detail)  # type: ignore[arg-type]

    for k in ("lines_ok", "lines_rejected", "epochs", "reconnects", "connected", "connect_failures"):
        svc.counters[k] = 0
    svc.set_status("degraded", "source not connected yet")
    source.start()
    try:
        return svc.run(tick, rate_hz=TICK_HZ)
    finally:
        source.stop()
        source.join(timeout=3.0)
