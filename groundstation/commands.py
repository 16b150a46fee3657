"""Operator commands: Take off, Land, Abort (always available), Disarm (confirmed per browser).

Button callbacks run in viser's thread pool: they only publish (zenoh ``put`` is thread-safe) or enqueue a UI
action for the UI thread (the disarm confirmation dialog)."""

from __future__ import annotations

import html
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass

import viser
from deckland.shared.messages import CommandResult, OperatorCommandName

from .state import command_result_text

ANSWER_TIMEOUT_S = 3.0


@dataclass
class Pending:
    id: str
    command: str
    sent_s: float


class CommandPanel:
    """The command buttons and the outcome of the last command. ``send(command) -> id`` publishes an
    OperatorCommand; ``enqueue_ui(fn)`` runs ``fn()`` in the UI thread."""

    def __init__(self, gui: viser.GuiApi, send: Callable[[OperatorCommandName], str],
                 enqueue_ui: Callable[[Callable[[], None]], None],
                 send_force_disarm: Callable[[], str] | None = None) -> None:
        self._send = send
        self._send_force_disarm = send_force_disarm
        self._enqueue_ui = enqueue_ui
        self.pending: Pending | None = None
        self.last_text = "no command sent yet"
        self.last_level = "none"
        self._sent: dict[str, Pending] = {}
        self.takeoff: viser.GuiButtonHandle = gui.add_button(
            "Take off", color="blue", icon=viser.Icon.PLANE_DEPARTURE, hint="FSM: arm, take off and hover over the deck")
        self.land: viser.GuiButtonHandle = gui.add_button(
            "Land", color="green", icon=viser.Icon.PLANE_ARRIVAL, hint="FSM: start the landing sequence")
        self.abort: viser.GuiButtonHandle = gui.add_button(
            "Abort", color="red", icon=viser.Icon.HAND_STOP, hint="FSM: stop the landing, climb back to hover")
        self.disarm: viser.GuiButtonHandle = gui.add_button(
            "Disarm", color="gray", icon=viser.Icon.POWER, hint="Disarm the motors (asks for confirmation)")
        self.result: viser.GuiHtmlHandle = gui.add_html(self._html())
        self.takeoff.on_click(lambda _e: self._click("takeoff"))
        self.land.on_click(lambda _e: self._click("land"))
        self.abort.on_click(lambda _e: self._click("abort"))
        self.disarm.on_click(self._on_disarm)

    # ---- callbacks (viser threads): publish or enqueue only
    def _click(self, command: OperatorCommandName) -> None:
        cid = self._send(command)
        p = Pending(cid, command, time.time())
        self._sent[cid] = p
        self._enqueue_ui(lambda: self._set_pending(p))

    def _on_disarm(self, event: viser.GuiEvent) -> None:
        client = event.client
        if client is not None:
            self._enqueue_ui(lambda: self._confirm_disarm(client))

    # ---- UI thread
    def _set_pending(self, p: Pending) -> None:
        self.pending = p
        self.last_text, self.last_level = f"{p.command}: sent, waiting for the fsm...", "warn"
        self.result.content = self._html()

    def _confirm_disarm(self, client: viser.ClientHandle) -> None:
        with client.gui.add_modal("Disarm the vehicle?") as modal:
            client.gui.add_markdown("Disarming in flight **drops the vehicle**. Disarm only on the deck or in an "
                                    "emergency.")
            yes = client.gui.add_button("Confirm disarm", color="red", icon=viser.Icon.POWER)
            kill = None
            if self._send_force_disarm is not None:
                client.gui.add_markdown("The FSM disarms only on the ground. **Emergency kill** stops the motors in "
                                        "flight (the gateway's force_disarm).")
                kill = client.gui.add_button("EMERGENCY: stop the motors in flight", color="red",
                                             icon=viser.Icon.ALERT_TRIANGLE)
            no = client.gui.add_button("Cancel")

        def confirm(_e: viser.GuiEvent) -> None:
            self._click("disarm")
            self._enqueue_ui(modal.close)

        def confirm_kill(_e: viser.GuiEvent) -> None:
            assert self._send_force_disarm is not None
            cid = self._send_force_disarm()
            p = Pending(cid, "force_disarm", time.time())
            self._sent[cid] = p
            self._enqueue_ui(lambda: self._set_pending(p))
            self._enqueue_ui(modal.close)

        yes.on_click(confirm)
        if kill is not None:
            kill.on_click(confirm_kill)
        no.on_click(lambda _e: self._enqueue_ui(modal.close))

    def on_result(self, res: CommandResult) -> None:
        if self.pending is not None and res.id == self.pending.id:
            self.pending = None
        self.last_text = command_result_text(res)
        self.last_level = "ok" if res.accepted else "bad"
        self.result.content = self._html()

    def tick(self, now: float) -> None:
        if self.pending is not None and now - self.pending.sent_s > ANSWER_TIMEOUT_S:
            self.last_text = (f"{self.pending.command}: no answer from the fsm after {ANSWER_TIMEOUT_S:.0f} s "
                              "(is it running and connected?)")
            self.last_level = "bad"
            self.pending = None
            self.result.content = self._html()

    def _html(self) -> str:
        colour = {"ok": "#1b7f3b", "warn": "#b26a00", "bad": "#c62828"}.get(self.last_level, "#7a7a7a")
        return (f'<div style="font-size:0.85em;padding:2px 0"><span style="opacity:0.7">Last command: </span>'
                f'<span id="command-result" data-level="{self.last_level}" style="color:{colour};font-weight:600">'
                f'{html.escape(self.last_text)}</span></div>')


def new_command_id() -> str:
    return uuid.uuid4().hex[:12]
