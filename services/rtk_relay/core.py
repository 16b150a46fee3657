"""The rtk-relay core: bytes of an RTKLIB solution stream in, :class:`RtkSolution` (NED about the origin) out.

Pure: no I/O, no clock, no zenoh. ``feed(data, now)`` buffers partial lines across calls (a line may be split
across TCP reads, an NMEA epoch across several), rejects and counts malformed lines by reason and keeps going.
Lines end in CRLF, LF or CR. ``%`` header lines are parsed (time system, format, ``% ref pos``) but never required.
Each line stands alone: a bad one is a counted rejection and costs none of the lines beside it; no exception
escapes ``feed``/``flush`` (an unexpected one is counted as ``internal_error``). Every published solution has
passed the subscribers' own checks (:func:`deckland.shared.codec.validate`: schema bounds, fix vs quality).
"""

from __future__ import annotations

import collections
import logging
import math
import re
from dataclasses import dataclass, field

from deckland.shared.codec import DecodeError, validate
from deckland.shared.geodesy import NedFrame
from deckland.shared.messages import RtkSolution
from deckland.shared.rtk import fix_at_least

from .convert import NedConverter, frame_from_ref_pos
from .parsers import (
    FORMATS,
    TIME_SYSTEMS,
    Gga,
    HeaderInfo,
    LineError,
    NmeaAssembler,
    Rmc,
    SolutionEpoch,
    parse_header_line,
    parse_nmea,
    parse_solution_fields,
    split_fields,
)

_log = logging.getLogger(__name__)

_LINE_SPLIT = re.compile(rb"[\r\n]+")
_FORBIDDEN_SEP = set("0123456789.+-/:%$eE")


@dataclass
class RelayConfig:
    """Static configuration of one relay instance.

    ``origin``: the NED origin (the RTK base); required for llh/xyz/nmea unless a header ``% ref pos`` supplies it
    (lines before that are rejected as ``no_origin``). ``time_system``: "auto" = the header's column label, else
    GPST (rtkrcv's default). ``separator``: RTKLIB ``out-fieldsep`` (None = blanks only)."""

    rover: str
    source_format: str
    origin: NedFrame | None = None
    time_system: str = "auto"
    separator: str | None = None
    max_line_bytes: int = 4096

    def __post_init__(self) -> None:
        if self.source_format not in FORMATS:
            raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {self.source_format!r}")
        if self.time_system != "auto" and self.time_system not in TIME_SYSTEMS:
            raise ValueError(f"time system must be auto, gpst, utc or jst, got {self.time_system!r}")
        if self.separator is not None:
            if self.separator == "" or set(self.separator) & _FORBIDDEN_SEP:
                raise ValueError(f"separator {self.separator!r} must be non-empty and contain no digits, "
                                 "'.', '+', '-', '/', ':', 'e', '%' or '$'")
            if self.separator.isspace():
                self.separator = None


@dataclass
class Reject:
    reason: str
    detail: str
    line: str


@dataclass
class RelayCounters:
    bytes: int = 0
    lines_ok: int = 0
    lines_rejected: int = 0
    lines_ignored: int = 0  # valid but unused: GSA/GSV, blank
    header_lines: int = 0
    epochs: int = 0
    rejected: collections.Counter[str] = field(default_factory=collections.Counter)

    def as_dict(self) -> dict[str, int]:
        d = {"bytes_rx": self.bytes, "lines_ok": self.lines_ok, "lines_rejected": self.lines_rejected,
             "lines_ignored": self.lines_ignored, "header_lines": self.header_lines, "epochs": self.epochs}
        for reason, n in self.rejected.items():
            d[f"rejected:{reason}"] = n
        return d


class RelayCore:
    """Stream parser + converter for one rover. See the module docstring."""

    def __init__(self, cfg: RelayConfig) -> None:
        self.cfg = cfg
        self.header = HeaderInfo()
        self.counters = RelayCounters()
        self._buf = b""
        self._discarding = False
        self._nmea = NmeaAssembler()
        self._conv = NedConverter(cfg.rover, cfg.origin)
        self._origin_from_header = False
        self.rejects: collections.deque[Reject] = collections.deque(maxlen=50)  # recent, for the adapter's log
        self.last: RtkSolution | None = None

    # ---------------------------------------------------------------- state
    @property
    def origin(self) -> NedFrame | None:
        return self._conv.origin

    @property
    def time_system(self) -> str:
        if self.cfg.time_system != "auto":
            return self.cfg.time_system
        return self.header.time_system or "gpst"

    def reset_stream(self) -> None:
        """A new connection: drop the partial line and the half-assembled NMEA epoch of the old one."""
        self._buf = b""
        self._discarding = False
        self._nmea.reset()

    def take_rejects(self) -> list[Reject]:
        out = list(self.rejects)
        self.rejects.clear()
        return out

    # ---------------------------------------------------------------- input
    def feed(self, data: bytes, now: float) -> list[RtkSolution]:
        """Consume bytes; return the solutions of every complete epoch in them (in order)."""
        self.counters.bytes += len(data)
        buf = self._buf + data if self._buf else data
        parts = _LINE_SPLIT.split(buf)
        if self._discarding:  # the rest of an over-long line
            if len(parts) == 1:
                self._buf = b""
                return []
            parts[0] = b""
            self._discarding = False
        self._buf = parts.pop()  # after the last terminator: partial (b"" if buf ended with one)
        if len(self._buf) > self.cfg.max_line_bytes:
            self._reject("line_too_long", f"{len(self._buf)} bytes without a line end", self._buf[:60])
            self._buf = b""
            self._discarding = True
        out: list[RtkSolution] = []
        for raw in parts:
            if raw:
                sol = self.feed_line(raw, now)
                if sol is not None:
                    out.append(sol)
        return out

    def flush(self, now: float) -> list[RtkSolution]:
        """End of stream (file): parse a last line that had no line ending."""
        raw, self._buf = self._buf, b""
        sol = self.feed_line(raw, now) if raw.strip() else None
        return [sol] if sol is not None else []

    def _reject(self, reason: str, detail: str, raw: bytes | str) -> None:
        c = self.counters
        c.lines_rejected += 1
        c.rejected[reason] += 1
        text = raw if isinstance(raw, str) else raw.decode("ascii", "backslashreplace")
        self.rejects.append(Reject(reason, detail, text[:100]))

    def feed_line(self, raw: bytes, now: float) -> RtkSolution | None:
        """One line without its terminator. Never raises: a bad line is counted and None returned."""
        try:
            return self._feed_line(raw, now)
        except Exception as exc:  # noqa: BLE001 - last line of defence: a parser bug must not cost other lines
            _log.debug("line raised %s", type(exc).__name__, exc_info=True)
            self._reject("internal_error", f"{type(exc).__name__}: {exc}"[:80], raw[:100])
            return None

    def _feed_line(self, raw: bytes, now: float) -> RtkSolution | None:
        c = self.counters
        if len(raw) > self.cfg.max_line_bytes:
            self._reject("line_too_long", f"{len(raw)} bytes", raw[:60])
            return None
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            self._reject("not_ascii", "non-ASCII bytes", raw)
            return None
        if not line:
            c.lines_ignored += 1
            return None
        if not line.isprintable() and not line.replace("\t", " ").isprintable():
            self._reject("not_ascii", "control characters", line)
            return None
        try:
            if line[0] == "%":
                c.header_lines += 1
                self._on_header(line)
                return None
            if self.cfg.source_format == "nmea":
                return self._nmea_line(line, now)
            if line[0] == "$":
                raise LineError("format_mismatch", "NMEA sentence in a solution-line stream")
            ep = parse_solution_fields(split_fields(line, self.cfg.separator), self.cfg.source_format,
                                       self.time_system)
            c.lines_ok += 1
            return self._emit(ep, now, line)
        except LineError as exc:
            self._reject(exc.reason, exc.detail, line)
            return None

    def _on_header(self, line: str) -> None:
        h = self.header
        before = h.source_format
        parse_header_line(line, h)
        fmt = self.cfg.source_format
        if h.source_format is not None and h.source_format != before and fmt != "nmea" and h.source_format != fmt:
            self._reject("format_mismatch", f"header says {h.source_format}, configured {fmt}", line)
        if h.ref_pos is not None and "ref pos" in line:
            try:
                base = frame_from_ref_pos(h.ref_pos, h.ref_pos_is_ecef)
            except ValueError:
                return
            if self.cfg.source_format == "enu":
                self._conv.set_enu_base(base)
            if self._conv.origin is None or self._origin_from_header:
                self._origin_from_header = True
                self._conv.set_origin(base)

    def _nmea_line(self, line: str, now: float) -> RtkSolution | None:
        if line[0] != "$":
            raise LineError("format_mismatch", "not an NMEA sentence")
        s = parse_nmea(line)
        self.counters.lines_ok += 1
        if s is None:
            self.counters.lines_ignored += 1
            return None
        if isinstance(s, Rmc):
            self._nmea.on_rmc(s)
            return None
        assert isinstance(s, Gga)
        return self._emit(self._nmea.on_gga(s, now), now, line)

    def _emit(self, ep: SolutionEpoch, now: float, line: str) -> RtkSolution | None:
        if self._conv.origin is None and ep.source_format != "enu":
            self.counters.lines_ok -= 1
            raise LineError("no_origin", "no origin configured and no header ref pos yet")
        try:
            sol = self._conv.convert(ep, now)
        except (ValueError, ArithmeticError) as exc:  # non-finite after conversion, etc.
            self.counters.lines_ok -= 1
            raise LineError("conversion", str(exc)[:80]) from None
        try:
            validate(sol)  # what every subscriber checks: e.g. a rover 1000 km from the origin
        except DecodeError as exc:
            self.counters.lines_ok -= 1
            raise LineError("out_of_range", str(exc)[:80]) from None
        self.counters.epochs += 1
        self.last = sol
        return sol


# -------------------------------------------------------------------------------------------- health (pure)

def health_status(*, connected: bool, last_fix: str | None, last_epoch_recv_s: float | None, now: float,
                  stale_after_s: float, min_fix: str, source_finished: bool = False) -> tuple[str, str]:
    """(status, detail) of the relay: "degraded" while disconnected, stale, or the fix is worse than min_fix."""
    if source_finished:
        return "degraded", "source finished (end of file)"
    if not connected:
        return "degraded", "source disconnected"
    if last_epoch_recv_s is None:
        return "degraded", "connected, no solution yet"
    age = now - last_epoch_recv_s
    if not math.isfinite(age) or age > stale_after_s:
        return "degraded", f"no solution for {age:.1f} s"
    if last_fix is not None and not fix_at_least(last_fix, min_fix):
        return "degraded", f"fix {last_fix} worse than {min_fix}"
    return "ok", f"fix {last_fix}"
