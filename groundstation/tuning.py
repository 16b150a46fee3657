"""Live tuning: one form per service that publishes a ParamState, built from its definitions.

Inputs show the value the service reports (ParamState / ParamUpdateResult), not just what was typed: an edit marks
the field as pending; *Apply* publishes a ParamUpdate with the pending fields; the service's answer then sets every
field back to the reported values and shows accepted / the refusal message. Callbacks only record or publish."""

from __future__ import annotations

import html
import math
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import viser
from deckland.shared.messages import ParamDefinition, ParamState, ParamUpdateResult

Value = float | int | bool | str

#: tuning forms open at start (the gains a crew tunes in flight); others start collapsed
EXPANDED = {"controller"}
#: forms order in the tab: what is tuned most first
SERVICE_ORDER = {"controller": 10.0, "fsm": 20.0, "sim": 30.0, "platform-estimator": 40.0, "groundstation": 90.0}


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _hint(d: ParamDefinition) -> str:
    parts = [d.description or d.name]
    if d.unit:
        parts.append(f"unit {d.unit}")
    if d.min is not None or d.max is not None:
        parts.append(f"range [{'-inf' if d.min is None else _fmt(d.min)}, {'inf' if d.max is None else _fmt(d.max)}]")
    parts.append(f"default {_fmt(d.default)}")
    return "; ".join(parts)


def _label(d: ParamDefinition) -> str:
    return f"{d.name} [{d.unit}]" if d.unit else d.name


def _step(d: ParamDefinition) -> float:
    if d.type == "int":
        return 1
    if d.min is not None and d.max is not None and d.max > d.min:
        return float(10 ** math.floor(math.log10((d.max - d.min) / 100)))
    return 0.01


class ServiceTuning:
    """The form of one service (``scope``/``service``)."""

    def __init__(self, gui: viser.GuiApi, state: ParamState, publish: Callable[[str, str, str, dict], None]) -> None:
        self.scope, self.service = state.scope, state.service
        self._publish = publish
        self._lock = threading.Lock()
        self._pending: dict[str, Value] = {}
        self._inflight: str | None = None
        self._sent: dict[str, Value] = {}
        self._last_result_s = 0.0
        self._edited_text = ""
        self._inflight_s = 0.0
        self.defs = {d.name: d for d in state.definitions}
        self.reported: dict[str, Value] = dict(state.values)
        self.revision = state.revision
        self.inputs: dict[str, Any] = {}
        self.folder: viser.GuiFolderHandle = gui.add_folder(
            f"{self.service} ({self.scope})", expand_by_default=self.service in EXPANDED,
            order=SERVICE_ORDER.get(self.service, 50.0))
        with self.folder:
            for d in state.definitions:
                self.inputs[d.name] = self._add_input(gui, d, state.values.get(d.name, d.default))
            self.apply: viser.GuiButtonHandle = gui.add_button(f"Apply {self.service}", icon=viser.Icon.CHECK,
                                                               hint="Send the edited values to the service")
            self.status: viser.GuiHtmlHandle = gui.add_html(self._status_html(f"revision {state.revision}", "none"))
        self.apply.on_click(lambda _e: self._on_apply())

    def _add_input(self, gui: viser.GuiApi, d: ParamDefinition, value: Value) -> Any:
        label, hint = _label(d), _hint(d)
        h: Any
        if d.type == "bool":
            h = gui.add_checkbox(label, bool(value), hint=hint)
        elif d.choices:
            h = gui.add_dropdown(label, tuple(d.choices), initial_value=str(value), hint=hint)
        elif d.type in ("float", "int"):
            # no min/max on the input: the service is the authority and explains a refusal
            init = int(value) if d.type == "int" else float(value)
            h = gui.add_number(label, init, step=_step(d), hint=hint)
            if d.type == "float":
                h.precision = max(int(h.precision), 4)
        else:
            h = gui.add_text(label, str(value), hint=hint)
        name = d.name

        def edited(event: viser.GuiEvent) -> None:
            if event.client is None:  # our own write of the reported value
                return
            with self._lock:
                self._pending[name] = event.target.value

        h.on_update(edited)
        return h

    # ---- viser thread
    def _on_apply(self) -> None:
        with self._lock:
            changes = {k: (float(v) if self.defs[k].type == "float" else v) for k, v in self._pending.items()
                       if k in self.defs and v != self.reported.get(k)}
            self._pending.clear()
            if not changes:
                return
            rid = uuid.uuid4().hex[:12]
            self._inflight, self._inflight_s, self._sent = rid, time.time(), changes
        self._publish(self.scope, self.service, rid, changes)

    # ---- UI thread
    def owns(self, request_id: str) -> bool:
        return self._inflight == request_id

    def show_state(self, state: ParamState) -> None:
        self.reported = dict(state.values)
        with self._lock:
            pending = set(self._pending)
        for name, h in self.inputs.items():
            if name in state.values and name not in pending:
                self._set(h, name, state.values[name])
        if state.revision != self.revision:
            self.revision = state.revision
            if self._inflight is None and time.time() - self._last_result_s > 2.0:
                self.status.content = self._status_html(f"revision {state.revision} (changed elsewhere)", "none")

    def show_result(self, res: ParamUpdateResult) -> None:
        self._inflight = None
        self._last_result_s = time.time()
        if res.values:
            self.reported.update(res.values)
        for name in res.errors:
            with self._lock:
                self._pending.pop(name, None)
        for name, h in self.inputs.items():
            if name in self.reported:
                self._set(h, name, self.reported[name])
        if res.accepted:
            shown = ", ".join(f"{k} = {_fmt(self.reported.get(k))}" for k in self._sent)
            self.status.content = self._status_html(f"accepted: {shown}", "ok")
        else:
            self.status.content = self._status_html(
                "refused: " + "; ".join(f"{k}: {v}" for k, v in res.errors.items()), "bad")

    def tick(self, now: float) -> None:
        if self._inflight is not None and now - self._inflight_s > 3.0:
            self._inflight = None
            self.status.content = self._status_html("no answer from the service after 3 s", "bad")
        with self._lock:
            edited = sorted(k for k, v in self._pending.items() if v != self.reported.get(k))
        text = f"edited, not applied yet: {', '.join(edited)}" if edited else ""
        if text != self._edited_text and self._inflight is None:
            self._edited_text = text
            if text:
                self.status.content = self._status_html(text, "warn")

    def set_visible(self, visible: bool) -> None:
        self.folder.visible = visible

    def _set(self, h: Any, name: str, value: Value) -> None:
        d = self.defs.get(name)
        if d is None:
            return
        if d.type == "float":
            value = float(value)
        elif d.type == "int":
            value = int(value)
        elif d.type == "bool":
            value = bool(value)
        else:
            value = str(value)
        if h.value != value:
            h.value = value

    def _status_html(self, text: str, level: str) -> str:
        colour = {"ok": "#1b7f3b", "bad": "#c62828", "warn": "#b26a00"}.get(level, "#7a7a7a")
        return (f'<div class="param-status" data-service="{html.escape(self.service)}" data-level="{level}" '
                f'style="font-size:0.8em;color:{colour}">{html.escape(text)}</div>')


class TuningPanel:
    """All services' forms, keyed by (scope, service)."""

    def __init__(self, gui: viser.GuiApi, publish: Callable[[str, str, str, dict], None]) -> None:
        self.gui = gui
        self._publish = publish
        self.services: dict[tuple[str, str], ServiceTuning] = {}
        self.empty: viser.GuiMarkdownHandle = gui.add_markdown("_Waiting for services to publish their parameters..._")

    def show_state(self, state: ParamState) -> None:
        key = (state.scope, state.service)
        st = self.services.get(key)
        if st is None or set(st.defs) != {d.name for d in state.definitions}:
            if st is not None:
                st.folder.remove()
            st = self.services[key] = ServiceTuning(self.gui, state, self._publish)
            self.empty.visible = False
        else:
            st.show_state(state)

    def show_result(self, res: ParamUpdateResult) -> bool:
        for st in self.services.values():
            if st.owns(res.id):
                st.show_result(res)
                return True
        return False

    def set_alive(self, scope: str, service: str, alive: bool) -> None:
        st = self.services.get((scope, service))
        if st is not None:
            st.set_visible(alive)

    def tick(self, now: float) -> None:
        for st in self.services.values():
            st.tick(now)
