"""The ground station application: zenoh side (callbacks store or enqueue) and the single UI thread (``tick``).

Threads:
- zenoh callback threads: decode (via ``Service.subscribe``) and write into :class:`.state.Store`;
- viser's threads: button / input callbacks publish on zenoh or enqueue a UI action;
- the UI thread (``Service.run`` loop): drains events and actions, takes a snapshot, updates every panel.
All viser handles are written from the UI thread only (plus viser's own client echo).
"""

from __future__ import annotations

import collections
import html
import logging
import queue
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import viser
from deckland.shared import graph, keys
from deckland.shared.codec import DecodeError, decode
from deckland.shared.deck import within_deck
from deckland.shared.messages import (
    GROUNDSTATION_SOURCE,
    AutopilotCommand,
    CommandResult,
    ContactEvent,
    OperatorCommand,
    OperatorCommandName,
    ParamState,
    ParamUpdate,
    force_disarm_confirmation,
)
from deckland.shared.service import Service

from .commands import CommandPanel, new_command_id
from .logs_panel import LogsPanel
from .params import GroundstationParams
from .plots import PlotsPanel
from .scene import GroundImage, ScenePanel
from .state import (
    DECK,
    FSM,
    ODOM,
    STATUS,
    TRUTH,
    VCMD,
    Cylinders,
    History,
    Store,
    banner_html,
    cylinders_from,
    history_row,
    rows_to_html,
    scene_inputs,
    service_rows,
    status_rows,
)
from .tuning import TuningPanel

log = logging.getLogger("deckland.groundstation")

HISTORY_RATE_HZ = 10.0
LOOP_RATE_HZ = 60.0  # the UI thread wakes at this rate and refreshes at params.ui_rate_hz


class GroundStation:
    def __init__(self, svc: Service, server: viser.ViserServer, vehicle: str, params: GroundstationParams,
                 ground_image: GroundImage | None = None, log_dir: Path | None = None) -> None:
        self.svc = svc
        self.server = server
        self.vehicle = vehicle
        self.params = params
        self.store = Store()
        self._actions: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._force_disarm_ids: set[str] = set()
        self._zenoh: list[Any] = []
        self._last_ui = 0.0
        self._last_plot = 0.0
        self._last_hist = 0.0
        self._last_query = 0.0
        self._params_seen: dict[tuple[str, str], float] = {}
        self._alive_seen: dict[tuple[str, str], bool] = {}
        self._html_cache: dict[str, str] = {}
        self._last_fsm_state: str | None = None
        self._log_lines: collections.deque[str] = collections.deque(maxlen=8)
        self.history = History(int(900 * HISTORY_RATE_HZ))
        self.ticks = 0
        self.log_dir = log_dir
        self._build_ui(ground_image)
        self._subscribe()
        self._query_params()

    # ------------------------------------------------------------------ zenoh side (callbacks store/enqueue)
    def _subscribe(self) -> None:
        s, st, v = self.svc, self.store, self.vehicle

        def latest(name: str) -> Callable[[Any, float], None]:
            return lambda msg, now: st.put(name, msg, now)

        s.subscribe(graph.FSM_STATE, latest(FSM), vehicle=v)
        s.subscribe(graph.DECK_STATE, latest(DECK))
        s.subscribe(graph.AUTOPILOT_ODOMETRY, latest(ODOM), vehicle=v)
        s.subscribe(graph.AUTOPILOT_STATUS, latest(STATUS), vehicle=v)
        s.subscribe(graph.AUTOPILOT_PARAMS, latest("autopilot_params"), vehicle=v)  # stored; not drawn yet
        s.subscribe(graph.VELOCITY_COMMAND, latest(VCMD), vehicle=v)
        s.subscribe(graph.SIM_TRUTH, latest(TRUTH))
        s.subscribe(graph.RTK_SOLUTION, lambda m, now: st.put_rtk(m, now), rover=graph.ANY)
        s.subscribe(graph.HEALTH, lambda m, now: st.put_health(m, now), scope=graph.ANY, service=graph.ANY)
        s.subscribe(graph.PARAMS, lambda m, now: st.put_params(m, now), scope=graph.ANY, service=graph.ANY)
        s.subscribe(graph.PARAMS_RESULT, lambda m, now: st.event("param_result", m, now), scope=graph.ANY,
                    service=graph.ANY)
        s.subscribe(graph.FSM_COMMAND_RESULT, lambda m, now: st.event("command_result", m, now), vehicle=v)
        s.subscribe(graph.SIM_CONTACT, lambda m, now: st.event("contact", m, now))
        s.subscribe(graph.AUTOPILOT_COMMAND_RESULT, self._on_autopilot_result, vehicle=v)
        self._zenoh.append(s.session.liveliness().declare_subscriber(keys.ALL_ALIVE, self._on_alive, history=True))

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        now = time.time()
        parsed = keys.parse_alive(str(sample.key_expr))
        if parsed is None:
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        self.store.set_alive(parsed[0], parsed[1], alive, now)
        if alive:
            self.store.event("query_params", None, now)

    def _query_params(self) -> None:
        """Ask every service for its ParamState (replies arrive on zenoh threads and are stored)."""

        def on_reply(reply: Any) -> None:
            ok = reply.ok
            if ok is None:
                return
            try:
                msg = decode(ok.payload.to_bytes(), ParamState)
            except DecodeError as exc:
                self.svc.counters["rejected"] += 1
                log.warning("bad ParamState reply on %s: %s", ok.key_expr, exc)
                return
            self.store.put_params(msg, time.time())

        self._last_query = time.time()
        try:
            self.svc.session.get(keys.ALL_PARAMS, on_reply, timeout=3.0)
        except Exception as exc:  # the session may be closing
            log.warning("params query failed: %s", exc)

    # publishers (called from viser threads)
    def send_command(self, command: OperatorCommandName) -> str:
        now = time.time()
        cid = new_command_id()
        msg = OperatorCommand(stamp_s=now, sample_time_s=now, id=cid, command=command, source="groundstation")
        self.svc.put(graph.FSM_COMMAND, msg, vehicle=self.vehicle)
        self.svc.counters["commands_sent"] += 1
        log.info("operator command %s (%s)", command, cid)
        return cid

    def send_force_disarm(self) -> str:
        """The emergency kill, after the operator confirmed it in the dialog: an AutopilotCommand straight to the
        gateway (the FSM refuses a disarm in flight), with the confirmation the gateway requires in flight."""
        now = time.time()
        cid = new_command_id()
        msg = AutopilotCommand(stamp_s=now, sample_time_s=now, id=cid, action="force_disarm",
                               source=GROUNDSTATION_SOURCE, confirmation=force_disarm_confirmation(cid))
        self._force_disarm_ids.add(cid)
        self.svc.put(graph.AUTOPILOT_COMMAND, msg, vehicle=self.vehicle)
        self.svc.counters["force_disarms_sent"] += 1
        log.warning("operator confirmed force_disarm (%s): stopping the motors", cid)
        return cid

    def _on_autopilot_result(self, m: CommandResult, now: float) -> None:
        if m.id in self._force_disarm_ids:  # the gateway answers every autopilot command; only ours are shown
            self._force_disarm_ids.discard(m.id)
            self.store.event("command_result", m, now)

    def send_params(self, scope: str, service: str, request_id: str, values: dict) -> None:
        now = time.time()
        msg = ParamUpdate(stamp_s=now, sample_time_s=now, id=request_id, values=values)
        self.svc.put(graph.PARAMS_SET, msg, scope=scope, service=service)
        self.svc.counters["param_updates_sent"] += 1
        log.info("parameter update for %s/%s: %s (%s)", scope, service, values, request_id)

    def enqueue_ui(self, fn: Callable[[], None]) -> None:
        self._actions.put(fn)

    # ------------------------------------------------------------------ UI construction
    def _build_ui(self, ground_image: GroundImage | None) -> None:
        gui = self.server.gui
        gui.configure_theme(brand_color=(30, 90, 200), dark_mode=False, show_logo=False)
        gui.set_panel_label(f"deckland - {self.vehicle}")
        self.scene = ScenePanel(self.server, self.params, ground_image)
        with gui.add_folder("Commands", expand_by_default=True):
            self.banner: viser.GuiHtmlHandle = gui.add_html("")
            self.commands = CommandPanel(gui, self.send_command, self.enqueue_ui, self.send_force_disarm)
            self.events: viser.GuiHtmlHandle = gui.add_html("")
        with gui.add_folder("Status", expand_by_default=True):
            self.status: viser.GuiHtmlHandle = gui.add_html(rows_to_html([]))
        with gui.add_folder("Services", expand_by_default=True):
            self.services: viser.GuiHtmlHandle = gui.add_html(rows_to_html([]))
        with gui.add_folder("View", expand_by_default=False):
            self.view: viser.GuiDropdownHandle = gui.add_dropdown(
                "View", ("Follow ship", "Fixed (RTK origin)"),
                initial_value="Follow ship" if self.params.follow_ship else "Fixed (RTK origin)")
        self.view.on_update(lambda e: self.enqueue_ui(lambda: self.scene.set_follow_ship(e.target.value == "Follow ship")))
        gui.main_panel.dock_left()
        gui.main_panel.set_width(340)
        side = gui.add_panel()
        self.tuning_tab = side.add_tab("Tuning", viser.Icon.ADJUSTMENTS)
        with self.tuning_tab:
            self.tuning = TuningPanel(gui, self.send_params)
        with side.add_tab("Plots", viser.Icon.CHART_LINE):
            self.plots = PlotsPanel(gui, self.params.plot_window_s)
        self.logs: LogsPanel | None = None
        if self.log_dir is not None:
            with side.add_tab("Logs", viser.Icon.DATABASE):
                self.logs = LogsPanel(gui, log_dir=self.log_dir, enqueue_ui=self.enqueue_ui)
        side.dock_right()
        side.set_width(380)
        self.side = side

    def set_params(self, params: GroundstationParams) -> None:
        """Our own parameters changed (called in the UI thread by Service)."""
        self.params = params
        self.scene.set_params(params)

    # ------------------------------------------------------------------ UI thread
    def _set_html(self, name: str, handle: viser.GuiHtmlHandle, content: str) -> None:
        if self._html_cache.get(name) != content:
            self._html_cache[name] = content
            handle.content = content

    def tick(self, now: float) -> None:
        if now - self._last_ui < 1.0 / self.params.ui_rate_hz - 0.004:
            return
        self._last_ui = now
        self.ticks += 1
        self.svc.counters["ui_ticks"] += 1
        while True:
            try:
                action = self._actions.get_nowait()
            except queue.Empty:
                break
            action()
        query = False
        for ev in self.store.drain_events():
            if ev.kind == "command_result":
                self.commands.on_result(ev.msg)
                self._log(now, f"{ev.msg.command}: {'accepted' if ev.msg.accepted else 'rejected'}"
                          + (f" ({ev.msg.reason})" if ev.msg.reason else ""))
            elif ev.kind == "param_result":
                self.tuning.show_result(ev.msg)
            elif ev.kind == "contact":
                c: ContactEvent = ev.msg
                self._log(now, f"contact: {c.outcome}, error {c.touchdown_error_m:.2f} m, "
                          f"closing {c.touchdown_rel_vz_mps:.2f} m/s")
            elif ev.kind == "query_params":
                query = True
        if query and now - self._last_query > 0.5:
            self._query_params()
        snap = self.store.snapshot()
        stale = self.params.stale_after_s
        # parameters and liveliness -> tuning forms, cylinders
        with self.tuning_tab:
            for key, item in snap.params.items():
                if self._params_seen.get(key) != item.recv_s:
                    self._params_seen[key] = item.recv_s
                    self.tuning.show_state(item.msg)
                    seen = snap.alive.get(key)
                    if seen is not None:
                        self.tuning.set_alive(*key, seen[0])
        for key, (alive, _) in snap.alive.items():
            if self._alive_seen.get(key) != alive:
                self._alive_seen[key] = alive
                self.tuning.set_alive(*key, alive)
                if key[1] != "groundstation":
                    self._log(now, f"{key[1]} ({key[0]}) {'alive' if alive else 'DEAD'}")
        self.scene.set_cylinders(self._cylinders(snap))
        fs = snap.get(FSM, now, stale)
        if fs is not None and fs.state != self._last_fsm_state:
            if self._last_fsm_state is not None:
                self._log(now, f"{self._last_fsm_state} -> {fs.state}" + (f": {fs.reason}" if fs.reason else ""))
            self._last_fsm_state = fs.state
        inputs = scene_inputs(snap, self.vehicle, now, stale)
        if inputs.deck_radius_m is None:  # no sim: the deck size the fsm works with
            fsm_params = self._fsm_params(snap)
            r = fsm_params.msg.values.get("deck_radius_m") if fsm_params is not None else None
            if isinstance(r, int | float) and not isinstance(r, bool):
                inputs.deck_radius_m = float(r)
        with self.server.atomic():
            self.scene.update(inputs, self.vehicle, now)
            self._set_html("banner", self.banner, banner_html(snap, now, stale))
            self._set_html("status", self.status, rows_to_html(status_rows(snap, self.vehicle, now, stale)))
            self._set_html("services", self.services, rows_to_html(service_rows(snap, now)))
            self._set_html("events", self.events, self._events_html())
            self.commands.tick(now)
            self.tuning.tick(now)
            if self.logs is not None:
                for (_scope, service), item in snap.health.items():
                    if service == "recorder":
                        self.logs.on_health(item.msg, item.recv_s)
                self.logs.tick(now)
        if now - self._last_hist >= 1.0 / HISTORY_RATE_HZ - 0.004:
            self._last_hist = now
            self.history.append(history_row(snap, now, stale))
        if now - self._last_plot >= 1.0 / self.params.plot_rate_hz:
            self._last_plot = now
            self.plots.update(self.history, now, self.params.plot_window_s)

    def _cylinders(self, snap: Any) -> Cylinders:
        p = self.params
        fallback = Cylinders(within_deck(p.large_cylinder_radius_m, p.deck_radius_m), p.large_cylinder_top_m,
                             within_deck(p.small_cylinder_radius_m, p.deck_radius_m), p.small_cylinder_bottom_m,
                             p.small_cylinder_top_m)
        fsm = self._fsm_params(snap)
        return cylinders_from(fsm.msg.values if fsm is not None else None, fallback)

    def _fsm_params(self, snap: Any) -> Any:
        fsm = snap.params.get((self.vehicle, "fsm"))
        if fsm is None:
            fsm = next((it for (_, svc), it in snap.params.items() if svc == "fsm"), None)
        return fsm

    def _log(self, now: float, text: str) -> None:
        self._log_lines.appendleft(f"{time.strftime('%H:%M:%S', time.localtime(now))} {text}")

    def _events_html(self) -> str:
        if not self._log_lines:
            return ""
        lines = "".join(f"<div>{html.escape(s)}</div>" for s in self._log_lines)
        return f'<div style="font-size:0.78em;opacity:0.85;max-height:9em;overflow:auto">{lines}</div>'

    def close(self) -> None:
        for obj in self._zenoh:
            try:
                obj.undeclare()
            except Exception:  # session already closed
                pass
        self._zenoh.clear()
