"""Concrete zenoh keys, formatted from the topics declared in :mod:`deckland.shared.graph` (the one place that
holds every key template, its schema and its QoS). These helpers are shorthands for code that needs a key string
(tests, tools); services subscribe and publish by :class:`~deckland.shared.graph.Topic`."""

from __future__ import annotations

from . import graph as g
from .graph import ROOT, check_segment

__all__ = ["ROOT", "check_segment"]

PLATFORM = "platform"
SIM = "sim"
GROUND = "ground"


def rtk_solution(rover: str) -> str:
    return g.RTK_SOLUTION.key_for(rover=rover)


def platform_state() -> str:
    return g.DECK_STATE.key_for()


def autopilot_odometry(vehicle: str) -> str:
    return g.AUTOPILOT_ODOMETRY.key_for(vehicle=vehicle)


def autopilot_status(vehicle: str) -> str:
    return g.AUTOPILOT_STATUS.key_for(vehicle=vehicle)


def autopilot_command(vehicle: str) -> str:
    return g.AUTOPILOT_COMMAND.key_for(vehicle=vehicle)


def autopilot_command_result(vehicle: str) -> str:
    return g.AUTOPILOT_COMMAND_RESULT.key_for(vehicle=vehicle)


def autopilot_params(vehicle: str) -> str:
    return g.AUTOPILOT_PARAMS.key_for(vehicle=vehicle)


def controller_command(vehicle: str) -> str:
    return g.VELOCITY_COMMAND.key_for(vehicle=vehicle)


def fsm_state(vehicle: str) -> str:
    return g.FSM_STATE.key_for(vehicle=vehicle)


def fsm_command(vehicle: str) -> str:
    return g.FSM_COMMAND.key_for(vehicle=vehicle)


def fsm_command_result(vehicle: str) -> str:
    return g.FSM_COMMAND_RESULT.key_for(vehicle=vehicle)


def sim_truth() -> str:
    return g.SIM_TRUTH.key_for()


def sim_contact() -> str:
    return g.SIM_CONTACT.key_for()


def health(scope: str, service: str) -> str:
    return g.HEALTH.key_for(scope=scope, service=service)


def alive(scope: str, service: str) -> str:
    return g.ALIVE_KEY.format(scope=check_segment(scope), service=check_segment(service))


def params(scope: str, service: str) -> str:
    return g.PARAMS.key_for(scope=scope, service=service)


def params_set(scope: str, service: str) -> str:
    return g.PARAMS_SET.key_for(scope=scope, service=service)


def params_result(scope: str, service: str) -> str:
    return g.PARAMS_RESULT.key_for(scope=scope, service=service)


# Wildcards for watchers (UI, recorder, launcher)
ALL = f"{ROOT}/**"
ALL_HEALTH = g.HEALTH.pattern()
ALL_ALIVE = g.ALIVE_KEY.format(scope=g.ANY, service=g.ANY)
ALL_PARAMS = g.PARAMS.pattern()


def parse_alive(key: str) -> tuple[str, str] | None:
    """``deckland/<scope>/alive/<service>`` -> (scope, service), else None."""
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == ROOT and parts[2] == "alive":
        return parts[1], parts[3]
    return None
