"""ArduPilot's Lua scripting (AP_Scripting) for the emulated ArduCopter: the same ``.lua`` files a field vehicle runs
from its SD card (``APM/scripts``), run by a real Lua 5.4 interpreter (lupa) with the subset of ArduPilot's bindings
deckland's scripts use.

Semantics followed (``libraries/AP_Scripting``): with SCR_ENABLE 1 every script is loaded at boot in its own
environment; its chunk runs once and returns ``(function, delay_ms)``; the scheduler calls the function when its
time comes and the function returns the next ``(function, delay_ms)`` or nothing (then the script ends). A Lua error
stops that script with a STATUSTEXT (``Lua: <error>``), as ArduPilot does; the vehicle flies on.

Bindings (names and argument order ArduPilot's, ``generator/description/bindings.desc``): ``millis()`` (a
``uint32_t`` with ``tofloat``/``toint``), ``Vector3f()``, ``vehicle:get_mode()``, ``vehicle:get_likely_flying()``,
``vehicle:set_target_velaccel_NED(vel, accel, use_yaw, yaw_deg, use_yaw_rate, yaw_rate_degs, relative_yaw)``,
``arming:is_armed()``, ``ahrs:get_velocity_NED()``, ``ahrs:get_relative_position_NED_origin()``,
``ahrs:get_yaw_rad()``, ``gcs:send_text(severity, text)``, ``param:get(name)``, ``param:set(name, value)``,
``param:add_table(key, prefix, n)``, ``param:add_param(key, i, name, default)`` (the script's parameters join the
autopilot's table: PARAM_REQUEST_READ and PARAM_SET reach them), ``mavlink:init(queue_length,
num_rx_msgid)``, ``mavlink:register_rx_msgid(id)``, ``mavlink:receive_chan()`` (the ``mavlink_message_t``
structure as a string, 291 bytes: ArduPilot 4.6's layout with a one-byte sysid; channel; ``uint32_t`` ms).
A script calling a binding outside this subset fails with Lua's own error, which stops it (the test suite runs
every shipped script, so a missing binding shows there).
"""

from __future__ import annotations

import logging
import math
import struct
from collections import deque
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from deckland.shared.native import mypyc_attr

log = logging.getLogger(__name__)

#: deckland's own scripts (package data ``deckland/ardupilot_scripts``): what a field vehicle's APM/scripts holds
PACKAGE_SCRIPTS = "ardupilot_scripts"
MAV_SEVERITY_CRITICAL = 2
#: ArduPilot's mavlink_message_t with MAVLINK_MAX_PAYLOAD_LEN 255 and a one-byte sysid (4.6): 291 bytes
_PAYLOAD64_BYTES = 33 * 8
_MAVLINK2_MAGIC = 0xFD

_PRELUDE = """
local host = ...
local U32 = {}
U32.__index = U32
function U32:tofloat() return self.v + 0.0 end
function U32:toint() return math.tointeger(self.v) end
function uint32_t(v) return setmetatable({v = math.tointeger(v or 0) & 0xFFFFFFFF}, U32) end
local V3 = {}
V3.__index = V3
local function getset(k) return function(self, v) if v == nil then return self[k] end self[k] = v end end
V3.x, V3.y, V3.z = getset("_x"), getset("_y"), getset("_z")
function V3:length() return math.sqrt(self._x * self._x + self._y * self._y + self._z * self._z) end
function Vector3f() return setmetatable({_x = 0.0, _y = 0.0, _z = 0.0}, V3) end
local function v3(x, y, z) if x == nil then return nil end local v = Vector3f() v._x, v._y, v._z = x, y, z return v end
function millis() return uint32_t(host.millis()) end
vehicle = {}
function vehicle:get_mode() return host.get_mode() end
function vehicle:get_likely_flying() return host.likely_flying() end
function vehicle:set_target_velaccel_NED(vel, acc, use_yaw, yaw_deg, use_yaw_rate, yaw_rate_degs, relative_yaw)
  return host.set_velaccel(vel._x, vel._y, vel._z, acc._x, acc._y, acc._z, use_yaw, yaw_deg, use_yaw_rate,
                           yaw_rate_degs, relative_yaw)
end
arming = {}
function arming:is_armed() return host.armed() end
ahrs = {}
function ahrs:get_velocity_NED() return v3(host.velocity_ned()) end
function ahrs:get_relative_position_NED_origin() return v3(host.position_ned()) end
function ahrs:get_yaw_rad() return host.yaw_rad() end
gcs = {}
function gcs:send_text(severity, text) host.send_text(severity, tostring(text)) end
param = {}
function param:get(name) return host.param_get(name) end
function param:set(name, value) return host.param_set(name, value) end
function param:add_table(key, prefix, num_params) return host.param_add_table(key, prefix, num_params) end
function param:add_param(key, num, name, default) return host.param_add(key, num, name, default) end
mavlink = {}
function mavlink:init(queue_length, num_rx_msgid) return host.mav_init(queue_length, num_rx_msgid) end
function mavlink:register_rx_msgid(msgid) return host.mav_register(msgid) end
function mavlink:receive_chan()
  local msg, chan, ms = host.mav_receive()
  if msg == nil then return nil end
  return msg, chan, uint32_t(ms)
end
python = nil
"""


@mypyc_attr(native_class=False)  # an exception: compiled modules cannot derive native classes from one
class ScriptingUnavailable(RuntimeError):
    """SCR_ENABLE 1 on the emulation without the lupa package (deckland[ground] installs it)."""


def package_scripts() -> list[Path]:
    """deckland's shipped ArduPilot scripts, in name order."""
    root = resources.files("deckland") / PACKAGE_SCRIPTS
    return sorted(Path(str(f)) for f in root.iterdir() if f.name.endswith(".lua"))


@dataclass
class _Script:
    name: str
    fn: Any = None  # the Lua function to call next (None: ended)
    due_ms: int = 0


@dataclass
class _MavlinkRx:
    queue_length: int = 0
    msgids: set[int] = field(default_factory=set)
    max_msgids: int = 0
    queue: deque[tuple[bytes, int, int]] = field(default_factory=deque)
    dropped: int = 0


def _x25_table() -> tuple[int, ...]:
    """MAVLink's X.25 checksum (CRC-16/MCRF4XX) one byte at a time: the update of a zero byte from each low byte."""
    table = []
    for low in range(256):
        tmp = (low ^ (low << 4)) & 0xFF
        table.append(((tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF)
    return tuple(table)


_X25 = _x25_table()


def _x25(data: bytes, crc: int = 0xFFFF) -> int:
    # the byte-wise update depends on (byte ^ crc) & 0xFF only, so a table of 256 does it (every setpoint's message)
    table = _X25
    for b in data:
        crc = (crc >> 8) ^ table[(b ^ crc) & 0xFF]
    return crc


#: msgid -> MAVLink CRC_EXTRA (pymavlink's ardupilotmega dialect), filled on first use
_CRC_EXTRA: dict[int, int] = {}


def _crc_extra(msgid: int) -> int:
    got = _CRC_EXTRA.get(msgid)
    if got is None:
        from pymavlink.dialects.v20 import ardupilotmega as mav

        cls = mav.mavlink_map.get(msgid)
        got = _CRC_EXTRA[msgid] = int(cls.crc_extra) if cls is not None else 0
    return got


def mavlink_message_t(msgid: int, sysid: int, compid: int, payload: bytes, seq: int = 0) -> bytes:
    """The C structure ArduPilot hands ``mavlink:receive_chan()`` (MAVLink 2, unsigned), with its checksum."""
    payload = payload.rstrip(b"\0") or payload[:1]  # MAVLink 2 truncates trailing zeros (one byte stays)
    header = struct.pack("<BBBBBB", len(payload), 0, 0, seq & 0xFF, sysid & 0xFF, compid & 0xFF)
    mid = msgid.to_bytes(3, "little")
    crc = _x25(header + mid + payload + bytes([_crc_extra(msgid)]))
    return (struct.pack("<HB", crc, _MAVLINK2_MAGIC) + header + mid + payload.ljust(_PAYLOAD64_BYTES, b"\0")
            + struct.pack("<H", crc) + bytes(13))


class LuaScripting:
    """The scripting engine of one emulated autopilot (``model``: services/sim/autopilot.py ArduCopterModel)."""

    def __init__(self, model: Any, scripts: list[Path], lua: str = "lua54") -> None:
        try:
            lupa = __import__(f"lupa.{lua}", fromlist=["LuaRuntime"])
        except ImportError as exc:
            raise ScriptingUnavailable(f"SCR_ENABLE 1 needs the lupa package ({exc}): pip install 'deckland[ground]'") from exc
        self.model = model
        self.rx = _MavlinkRx()
        self.param_tables: dict[int, tuple[str, int]] = {}  # param:add_table key -> (prefix, size)
        self.errors: list[str] = []
        self.rt = lupa.LuaRuntime(unpack_returned_tuples=True, register_eval=False, register_builtins=False)
        self.rt.execute(_PRELUDE, _Host(self))
        # both wrappers always return a tuple: (chunk or false, error or false); (ok, fn or false, delay or false)
        self._load_env = self.rt.eval("function(src, name) local env = setmetatable({}, {__index = _G}) "
                                      "local f, e = load(src, '@' .. name, 't', env) return f or false, e or false end")
        self._call = self.rt.eval("function(f) local ok, a, b = pcall(f) return ok, a or false, b or false end")
        self.scripts: list[_Script] = []
        for path in scripts:
            self._load(path)

    # ------------------------------------------------------------------ the scheduler
    def _load(self, path: Path) -> None:
        s = _Script(path.name)
        self.scripts.append(s)
        chunk, err = self._load_env(path.read_text(), path.name)
        if chunk is False:
            self._fail(s, str(err))
            return
        self._run(s, chunk)

    def _run(self, s: _Script, fn: Any) -> None:
        ok, nxt, delay_ms = self._call(fn)
        if not ok:
            self._fail(s, str(nxt))
            return
        if nxt is not False and delay_ms is not False:
            s.fn, s.due_ms = nxt, self.model.time_boot_ms + max(int(delay_ms), 1)
        else:
            s.fn = None  # returned nothing: the script ends

    def _fail(self, s: _Script, err: str) -> None:
        s.fn = None
        self.errors.append(f"{s.name}: {err}")
        log.error("Lua script %s stopped: %s", s.name, err)
        self.model._text(MAV_SEVERITY_CRITICAL, f"Lua: {err}"[:50])

    def tick(self, now_ms: int) -> None:
        """Run every script whose time has come (called by the emulation every step)."""
        for s in self.scripts:
            if s.fn is not None and now_ms >= s.due_ms:
                self._run(s, s.fn)

    def received(self, msgid: int, sysid: int, compid: int, payload: bytes, now_ms: int) -> None:
        rx = self.rx
        if msgid not in rx.msgids:
            return
        if len(rx.queue) >= rx.queue_length:
            rx.dropped += 1  # ArduPilot's ObjectBuffer refuses the new one when full
            return
        rx.queue.append((mavlink_message_t(msgid, sysid, compid, payload), 0, now_ms))


class _Host:
    """What the Lua prelude calls (plain values in, plain values out)."""

    def __init__(self, eng: LuaScripting) -> None:
        self._e = eng

    @property
    def _m(self) -> Any:
        return self._e.model

    def millis(self) -> int:
        return int(self._m.time_boot_ms)

    def get_mode(self) -> int:
        return int(self._m.custom_mode)

    def likely_flying(self) -> bool:
        return bool(self._m.armed and not self._m.land_complete)

    def armed(self) -> bool:
        return bool(self._m.armed)

    def velocity_ned(self) -> tuple[float, float, float]:
        m = self._m
        return float(m.vn), float(m.ve), float(m.vd)

    def position_ned(self) -> tuple[float, float, float]:
        m = self._m
        return float(m.n), float(m.e), float(m.d)

    def yaw_rad(self) -> float:
        return float(self._m.yaw)

    def set_velaccel(self, vn: float, ve: float, vd: float, an: float, ae: float, ad: float, use_yaw: bool,
                     yaw_deg: float, use_yaw_rate: bool, yaw_rate_degs: float, relative_yaw: bool) -> bool:
        if use_yaw_rate or relative_yaw:  # not used by deckland's scripts; refused rather than half-emulated
            return False
        yaw = math.radians(float(yaw_deg)) if use_yaw else None
        return bool(self._m.script_set_velaccel(float(vn), float(ve), float(vd), float(an), float(ae), float(ad), yaw))

    def send_text(self, severity: int, text: str) -> None:
        self._m._text(int(severity), str(text)[:50])

    def param_get(self, name: str) -> float | None:
        got = self._m.ap_params.get(str(name))
        return None if got is None else float(got[2])

    def param_set(self, name: str, value: float) -> bool:
        return self._m.param_set(str(name), float(value)) is not None

    def param_add_table(self, key: int, prefix: str, num_params: int) -> bool:
        """``param:add_table``: a key (0-200) and a prefix per table, at most 63 parameters (AP_Param's limits)."""
        tables = self._e.param_tables
        if not 0 <= int(key) <= 200 or int(key) in tables or not 0 < int(num_params) <= 63:
            return False
        tables[int(key)] = (str(prefix), int(num_params))
        return True

    def param_add(self, key: int, num: int, name: str, default: float) -> bool:
        table = self._e.param_tables.get(int(key))
        if table is None or not 1 <= int(num) <= table[1]:
            return False
        return bool(self._m.ap_params.add(table[0] + str(name), float(default)))

    def mav_init(self, queue_length: int, num_rx_msgid: int) -> None:
        rx = self._e.rx
        rx.queue_length, rx.max_msgids = int(queue_length), int(num_rx_msgid)

    def mav_register(self, msgid: int) -> bool:
        rx = self._e.rx
        if len(rx.msgids) >= rx.max_msgids:
            return False
        rx.msgids.add(int(msgid))
        return True

    def mav_receive(self) -> tuple[bytes, int, int] | None:
        q = self._e.rx.queue
        return q.popleft() if q else None
