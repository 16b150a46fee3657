"""What the ground station knows, and the pure functions that turn it into what the operator sees.

:class:`Store` is written by zenoh callbacks (they only store or enqueue) and read by the single UI thread
through :meth:`Store.snapshot` / :meth:`Store.drain_events`. Everything else here is pure: no zenoh, no viser,
no clock reads (``now`` is passed in), so it is unit-tested directly.
"""

from __future__ import annotations

import collections
import html
import math
import re
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from deckland.shared.deck import within_deck
from deckland.shared.messages import (
    AutopilotOdometry,
    AutopilotStatus,
    CommandResult,
    DeckState,
    FsmState,
    Health,
    Message,
    ParamState,
    ParamUpdateResult,
    RtkSolution,
    SimTruth,
    VelocityCommand,
)

FSM_STATES = ["IDLE", "TAKEOFF", "HOVER", "DESCENT", "FINAL", "TOUCHDOWN", "LANDED", "ABORT", "FAILSAFE"]

# latest-value topic names in the store
FSM, DECK, ODOM, STATUS, VCMD, TRUTH = "fsm", "deck", "odom", "status", "vcmd", "truth"


@dataclass
class Latest:
    msg: Any
    recv_s: float


@dataclass
class Event:
    kind: str  # "command_result", "param_result", "contact", "ui"
    msg: Any
    recv_s: float
    key: str = ""


@dataclass
class Snapshot:
    """A consistent copy of the store for one UI tick."""

    latest: dict[str, Latest]
    rtk: dict[str, Latest]
    health: dict[tuple[str, str], Latest]
    alive: dict[tuple[str, str], tuple[bool, float]]
    params: dict[tuple[str, str], Latest]

    def get(self, name: str, now: float, max_age_s: float) -> Any:
        """The latest message of a topic if fresher than max_age_s, else None."""
        item = self.latest.get(name)
        if item is None or now - item.recv_s > max_age_s:
            return None
        return item.msg


class Store:
    """Thread-safe: zenoh callbacks write, the UI thread reads."""

    def __init__(self, max_events: int = 10000) -> None:
        self._lock = threading.Lock()
        self._latest: dict[str, Latest] = {}
        self._rtk: dict[str, Latest] = {}
        self._health: dict[tuple[str, str], Latest] = {}
        self._alive: dict[tuple[str, str], tuple[bool, float]] = {}
        self._params: dict[tuple[str, str], Latest] = {}
        self._events: collections.deque[Event] = collections.deque(maxlen=max_events)
        self.counts: collections.Counter[str] = collections.Counter()

    # ---- writers (any thread)
    def put(self, name: str, msg: Message, now: float) -> None:
        with self._lock:
            self._latest[name] = Latest(msg, now)
            self.counts[name] += 1

    def put_rtk(self, msg: RtkSolution, now: float) -> None:
        with self._lock:
            self._rtk[msg.rover] = Latest(msg, now)

    def put_health(self, msg: Health, now: float) -> None:
        with self._lock:
            self._health[(msg.scope, msg.service)] = Latest(msg, now)

    def set_alive(self, scope: str, service: str, alive: bool, now: float) -> None:
        with self._lock:
            self._alive[(scope, service)] = (alive, now)

    def put_params(self, msg: ParamState, now: float) -> None:
        with self._lock:
            key = (msg.scope, msg.service)
            old = self._params.get(key)
            # a late reply to the start-up query must not replace a newer state
            if old is None or msg.revision >= old.msg.revision or msg.stamp_s > old.msg.stamp_s + 1.0:
                self._params[key] = Latest(msg, now)

    def event(self, kind: str, msg: Any, now: float, key: str = "") -> None:
        self._events.append(Event(kind, msg, now, key))  # deque.append is atomic

    # ---- readers (UI thread)
    def snapshot(self) -> Snapshot:
        with self._lock:
            return Snapshot(dict(self._latest), dict(self._rtk), dict(self._health), dict(self._alive),
                            dict(self._params))

    def drain_events(self) -> list[Event]:
        out: list[Event] = []
        while True:
            try:
                out.append(self._events.popleft())
            except IndexError:
                return out


# ------------------------------------------------------------------------------------------------ status view

Level = str  # "ok" | "warn" | "bad" | "stale" | "none"


@dataclass
class StatusRow:
    label: str
    text: str
    level: Level = "ok"


def _age(item: Latest | None, now: float) -> float | None:
    return None if item is None else now - item.recv_s


def _stale_row(label: str, item: Latest | None, now: float, stale_s: float) -> StatusRow | None:
    """A 'no data' / 'stale' row if the item is missing or too old, else None."""
    if item is None:
        return StatusRow(label, "no data", "none")
    age = now - item.recv_s
    if age > stale_s:
        return StatusRow(label, f"STALE ({age:.1f} s)", "stale")
    return None


def status_rows(snap: Snapshot, vehicle: str, now: float, stale_s: float) -> list[StatusRow]:
    """Everything the status panel shows, as rows. Stale data is shown as stale, never as its last value."""
    rows: list[StatusRow] = []
    fsm_item = snap.latest.get(FSM)
    r = _stale_row("FSM state", fsm_item, now, stale_s)
    if r is not None:
        rows.append(r)
        rows.append(StatusRow("Land permission", "-", "none"))
        rows.append(StatusRow("Horizontal error", "-", "none"))
        rows.append(StatusRow("Height above deck", "-", "none"))
    else:
        assert fsm_item is not None
        fs: FsmState = fsm_item.msg
        lvl = {"ABORT": "warn", "FAILSAFE": "bad", "LANDED": "ok"}.get(fs.state, "ok")
        rows.append(StatusRow("FSM state", f"{fs.state} ({fs.time_in_state_s:.1f} s)", lvl))
        perm = "granted" if fs.land_permission else ("waiting" if fs.land_requested else "not requested")
        rows.append(StatusRow("Land permission", perm, "ok" if fs.land_permission else "warn"))
        if fs.reason:
            rows.append(StatusRow("Last transition", fs.reason, "ok"))
        rows.append(StatusRow("Horizontal error", f"{fs.horizontal_error_m:.2f} m"
                              + (" (in small cyl.)" if fs.in_small_cylinder else
                                 " (in large cyl.)" if fs.in_large_cylinder else ""), "ok"))
        rows.append(StatusRow("Height above deck", f"{fs.height_above_deck_m:.2f} m", "ok"))
        rows.append(StatusRow("FSM data ok", "yes" if fs.data_ok else "NO", "ok" if fs.data_ok else "bad"))
        rows.append(StatusRow("Link latency", f"{(now - fs.stamp_s) * 1000:.0f} ms (fsm stamp, incl. clock offset)",
                              "ok" if now - fs.stamp_s < 0.3 else "warn"))
    deck_item = snap.latest.get(DECK)
    r = _stale_row("Deck heave rate", deck_item, now, stale_s)
    if r is not None:
        rows.append(r)
    else:
        assert deck_item is not None
        dk: DeckState = deck_item.msg
        rows.append(StatusRow("Deck heave rate", f"{-dk.vd_mps:+.2f} m/s up, heave {dk.heave_up_m:+.2f} m",
                              "ok" if dk.valid else "warn"))
        rows.append(StatusRow("Deck estimate", "valid" if dk.valid else "INVALID", "ok" if dk.valid else "bad"))
    # RTK per rover
    if not snap.rtk:
        rows.append(StatusRow("RTK", "no data", "none"))
    for rover, item in sorted(snap.rtk.items()):
        label = f"RTK {rover}"
        r = _stale_row(label, item, now, stale_s)
        if r is not None:
            rows.append(r)
            continue
        sol: RtkSolution = item.msg
        lvl = "ok" if sol.fix == "fix" else ("warn" if sol.fix == "float" else "bad")
        rows.append(StatusRow(label, f"{sol.fix} ({sol.num_sats} sats), corr. age {sol.age_s:.1f} s", lvl))
    st_item = snap.latest.get(STATUS)
    r = _stale_row("Autopilot", st_item, now, stale_s)
    if r is not None:
        rows.append(r)
    else:
        assert st_item is not None
        st: AutopilotStatus = st_item.msg
        if not st.connected:
            rows.append(StatusRow("Autopilot", "NOT CONNECTED", "bad"))
        rows.append(StatusRow("Autopilot mode", st.mode, "ok"))
        rows.append(StatusRow("Armed", "ARMED" if st.armed else "disarmed", "warn" if st.armed else "ok"))
        batt = f"{st.battery_voltage_v:.1f} V"
        if st.battery_remaining_pct >= 0:
            batt += f", {st.battery_remaining_pct:.0f} %"
        lvl = "ok" if st.battery_remaining_pct < 0 or st.battery_remaining_pct > 30 else "warn"
        rows.append(StatusRow("Battery", batt, lvl))
        if not st.forwarding and st.hold_reason:
            rows.append(StatusRow("Gateway", f"holding: {st.hold_reason}", "warn"))
    return rows


def service_rows(snap: Snapshot, now: float) -> list[StatusRow]:
    """One row per service seen (liveliness first, health status as detail)."""
    names = set(snap.alive) | set(snap.health)
    rows = []
    for scope, service in sorted(names, key=lambda k: (k[1], k[0])):
        alive = snap.alive.get((scope, service))
        h = snap.health.get((scope, service))
        label = f"{service} ({scope})"
        if alive is None:
            rows.append(StatusRow(label, "unknown (no liveliness)", "warn"))
            continue
        if not alive[0]:
            rows.append(StatusRow(label, f"DEAD for {now - alive[1]:.0f} s", "bad"))
            continue
        text, lvl = "alive", "ok"
        if h is not None and now - h.recv_s < 5.0:
            hm: Health = h.msg
            if hm.status != "ok":
                text = f"alive, {hm.status}" + (f": {hm.detail}" if hm.detail else "")
                lvl = "bad" if hm.status == "error" else "warn"
        rows.append(StatusRow(label, text, lvl))
    return rows


_COLOURS = {"ok": "#1b7f3b", "warn": "#b26a00", "bad": "#c62828", "stale": "#7a7a7a", "none": "#7a7a7a"}


def rows_to_html(rows: list[StatusRow], title: str | None = None) -> str:
    """A compact table; each value carries ``data-level`` so tests and styles can find it."""
    out = ['<div style="font-size:0.85em;line-height:1.35">']
    if title:
        out.append(f'<div style="font-weight:600;margin:2px 0 4px">{html.escape(title)}</div>')
    out.append('<table style="width:100%;border-collapse:collapse">')
    for r in rows:
        colour = _COLOURS.get(r.level, "#000")
        style = "font-style:italic;" if r.level in ("stale", "none") else ("font-weight:600;" if r.level == "bad" else "")
        out.append(
            f'<tr><td style="opacity:0.75;padding-right:6px;white-space:nowrap">{html.escape(r.label)}</td>'
            f'<td data-level="{r.level}" style="color:{colour};{style}">{html.escape(r.text)}</td></tr>')
    out.append("</table></div>")
    return "".join(out)


# ------------------------------------------------------------------------------------------------ scene inputs


@dataclass
class Pose:
    north_m: float
    east_m: float
    down_m: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    source: str = ""


@dataclass
class SceneInputs:
    vehicle: Pose | None
    deck: Pose | None  # roll/pitch only when known (sim truth), yaw = ship heading
    deck_radius_m: float | None
    vel_cmd_ned_mps: tuple[float, float, float] | None
    wind_ned_mps: tuple[float, float, float] | None


def scene_inputs(snap: Snapshot, vehicle: str, now: float, stale_s: float) -> SceneInputs:
    """Pick the freshest source for each scene object. Vehicle: its RTK solution (NED about the RTK origin) with
    the autopilot's attitude, else the simulator's truth. Deck: the platform estimate, else sim truth."""
    truth: SimTruth | None = snap.get(TRUTH, now, stale_s)
    odom: AutopilotOdometry | None = snap.get(ODOM, now, stale_s)
    rtk_item = snap.rtk.get(vehicle)
    veh: Pose | None = None
    if rtk_item is not None and now - rtk_item.recv_s <= stale_s:
        s: RtkSolution = rtk_item.msg
        veh = Pose(s.north_m, s.east_m, s.down_m, source="rtk")
        if odom is not None:
            veh.roll_rad, veh.pitch_rad, veh.yaw_rad = odom.roll_rad, odom.pitch_rad, odom.yaw_rad
        elif truth is not None:
            veh.roll_rad, veh.pitch_rad, veh.yaw_rad = truth.vehicle_roll_rad, truth.vehicle_pitch_rad, truth.vehicle_yaw_rad
    elif truth is not None:
        veh = Pose(truth.vehicle_north_m, truth.vehicle_east_m, truth.vehicle_down_m, truth.vehicle_roll_rad,
                   truth.vehicle_pitch_rad, truth.vehicle_yaw_rad, source="sim truth")
    deck_msg: DeckState | None = snap.get(DECK, now, stale_s)
    deck: Pose | None = None
    if deck_msg is not None:
        deck = Pose(deck_msg.north_m, deck_msg.east_m, deck_msg.down_m, yaw_rad=deck_msg.heading_rad, source="estimate")
        if truth is not None:
            deck.roll_rad, deck.pitch_rad = truth.deck_roll_rad, truth.deck_pitch_rad
    elif truth is not None:
        deck = Pose(truth.deck_north_m, truth.deck_east_m, truth.deck_down_m, truth.deck_roll_rad,
                    truth.deck_pitch_rad, truth.ship_heading_rad, source="sim truth")
    vcmd: VelocityCommand | None = snap.get(VCMD, now, stale_s)
    vel = (vcmd.vn_mps, vcmd.ve_mps, vcmd.vd_mps) if vcmd is not None and vcmd.engaged else None
    wind = (truth.wind_n_mps, truth.wind_e_mps, truth.wind_d_mps) if truth is not None else None
    return SceneInputs(veh, deck, truth.deck_radius_m if truth is not None else None, vel, wind)


@dataclass
class Cylinders:
    large_radius_m: float
    large_top_m: float
    small_radius_m: float
    small_bottom_m: float
    small_top_m: float
    source: str = "defaults"


_CYL_PATTERNS: dict[str, list[str]] = {
    "large_radius_m": [r"large.*radius", r"^cylinder_radius", r"^radius_large", r"horizontal.*limit.*large"],
    "large_top_m": [r"large.*(top|height|max)", r"hover.*height"],
    "small_radius_m": [r"small.*radius", r"^cylinder_radius", r"^radius_small"],
    "small_bottom_m": [r"small.*(bottom|low|min)", r"final.*hold.*height", r"final.*height"],
    "small_top_m": [r"small.*(top|high|max)", r"final.*start.*height", r"filter.*off.*height"],
}


def cylinders_from(values: dict[str, Any] | None, fallback: Cylinders) -> Cylinders:
    """Read the landing cylinders from the fsm's parameter values (names matched by pattern, since the fsm owns
    them), falling back to the ground station's own parameters for any that are missing."""
    if not values:
        return fallback
    out = Cylinders(**{k: getattr(fallback, k) for k in _CYL_PATTERNS}, source="fsm")
    found = 0
    for attr, pats in _CYL_PATTERNS.items():
        for pat in pats:
            hit = next((k for k in sorted(values) if re.search(pat, k) and isinstance(values[k], int | float)
                        and not isinstance(values[k], bool)), None)
            if hit is not None:
                setattr(out, attr, float(values[hit]))
                found += 1
                break
    if not found:
        return fallback
    deck = values.get("deck_radius_m")
    if isinstance(deck, int | float) and not isinstance(deck, bool):  # as the fsm uses them: never wider than the deck
        out.large_radius_m = within_deck(out.large_radius_m, float(deck))
        out.small_radius_m = within_deck(out.small_radius_m, float(deck))
    return out


# ------------------------------------------------------------------------------------------------ history


class History:
    """Fixed-rate samples for the live plots, appended by the UI thread (NaN where data was missing/stale)."""

    COLUMNS = ("t", "horizontal_error_m", "height_above_deck_m", "heave_up_m", "vn_cmd_mps", "ve_cmd_mps",
               "vd_cmd_mps", "fsm_state")

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._data = np.full((capacity, len(self.COLUMNS)), np.nan)
        self._n = 0
        self._i = 0

    def __len__(self) -> int:
        return self._n

    def append(self, row: tuple[float, ...]) -> None:
        self._data[self._i] = row
        self._i = (self._i + 1) % self.capacity
        self._n = min(self._n + 1, self.capacity)

    def columns(self, since_t: float | None = None) -> dict[str, np.ndarray]:
        if self._n < self.capacity:
            d = self._data[: self._n]
        else:
            d = np.roll(self._data, -self._i, axis=0)
        if since_t is not None and len(d):
            d = d[d[:, 0] >= since_t]
        return {c: d[:, j].copy() for j, c in enumerate(self.COLUMNS)}


def history_row(snap: Snapshot, now: float, stale_s: float) -> tuple[float, ...]:
    nan = math.nan
    fs: FsmState | None = snap.get(FSM, now, stale_s)
    dk: DeckState | None = snap.get(DECK, now, stale_s)
    vc: VelocityCommand | None = snap.get(VCMD, now, stale_s)
    return (
        now,
        fs.horizontal_error_m if fs else (vc.horizontal_error_m if vc else nan),
        fs.height_above_deck_m if fs else (vc.height_above_deck_m if vc else nan),
        dk.heave_up_m if dk else nan,
        vc.vn_mps if vc and vc.engaged else nan,
        vc.ve_mps if vc and vc.engaged else nan,
        vc.vd_mps if vc and vc.engaged else nan,
        float(FSM_STATES.index(fs.state)) if fs and fs.state in FSM_STATES else nan,
    )


@dataclass
class Trail:
    """Positions (NED) of one object over the last ``length_s`` seconds, decimated to ``min_step_m``."""

    length_s: float
    min_step_m: float = 0.2
    points: collections.deque[tuple[float, float, float, float]] = field(default_factory=collections.deque)

    def add(self, t: float, n: float, e: float, d: float) -> bool:
        changed = False
        if not self.points or math.dist(self.points[-1][1:], (n, e, d)) >= self.min_step_m:
            self.points.append((t, n, e, d))
            changed = True
        while self.points and self.points[0][0] < t - self.length_s:
            self.points.popleft()
            changed = True
        return changed

    def segments_ned(self) -> np.ndarray:
        """(N-1, 2, 3) line segments in NED."""
        if len(self.points) < 2:
            return np.zeros((0, 2, 3))
        p = np.array([q[1:] for q in self.points])
        return np.stack([p[:-1], p[1:]], axis=1)


def param_result_text(res: ParamUpdateResult) -> str:
    if res.accepted:
        return "accepted"
    return "refused: " + "; ".join(f"{k}: {v}" for k, v in res.errors.items())


def command_result_text(res: CommandResult) -> str:
    verdict = "accepted" if res.accepted else "REJECTED"
    return f"{res.command}: {verdict}" + (f" ({res.reason})" if res.reason else "") + f" by {res.service}"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def banner_html(snap: Snapshot, now: float, stale_s: float) -> str:
    """The big line at the top: FSM state, height above the deck, horizontal error (or STALE / no data)."""
    item = snap.latest.get(FSM)
    if item is None:
        text, colour, sub = "NO FSM DATA", "#7a7a7a", "waiting for the fsm"
    elif now - item.recv_s > stale_s:
        text, colour, sub = "FSM STALE", "#7a7a7a", f"last state {now - item.recv_s:.1f} s ago"
    else:
        fs: FsmState = item.msg
        colour = {"ABORT": "#b26a00", "FAILSAFE": "#c62828", "LANDED": "#1b7f3b", "TOUCHDOWN": "#1e5ac8",
                  "FINAL": "#1e5ac8", "DESCENT": "#1e5ac8"}.get(fs.state, "#333")
        text = fs.state
        sub = (f"{fs.height_above_deck_m:.1f} m above deck, {fs.horizontal_error_m:.2f} m off centre, "
               f"permission {'YES' if fs.land_permission else 'no'}")
    return (f'<div id="fsm-banner" style="border-left:6px solid {colour};padding:2px 8px;margin:2px 0 6px">'
            f'<div style="font-size:1.5em;font-weight:700;color:{colour};letter-spacing:0.5px">{html.escape(text)}</div>'
            f'<div style="font-size:0.8em;opacity:0.8">{html.escape(sub)}</div></div>')
