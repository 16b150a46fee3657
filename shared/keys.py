"""Every zenoh key expression deckland uses, in one place.

Layout (``<v>`` = vehicle id, ``<rover>`` = an RTK rover name such as the vehicle id or ``platform``,
``<scope>/<service>`` = where a service lives and its name):

    deckland/<rover>/rtk/solution            RtkSolution      rtk-relay  -> estimator, controller, fsm, UI
    deckland/platform/state                  DeckState        platform-estimator -> controller, fsm, UI
    deckland/<v>/autopilot/odometry          AutopilotOdometry   mavlink-gateway -> controller, UI
    deckland/<v>/autopilot/status            AutopilotStatus     mavlink-gateway -> fsm, UI
    deckland/<v>/autopilot/command           AutopilotCommand    fsm -> mavlink-gateway
    deckland/<v>/autopilot/command_result    CommandResult       mavlink-gateway -> fsm, UI
    deckland/<v>/controller/command          VelocityCommand     controller -> mavlink-gateway, UI
    deckland/<v>/fsm/state                   FsmState            fsm -> controller, UI
    deckland/<v>/fsm/command                 OperatorCommand     UI / launcher -> fsm
    deckland/<v>/fsm/command_result          CommandResult       fsm -> UI / launcher
    deckland/sim/truth                       SimTruth            sim -> UI, tests, launcher
    deckland/sim/contact                     ContactEvent        sim -> launcher, UI
    deckland/<scope>/health/<service>        Health              every service, 1 Hz
    deckland/<scope>/alive/<service>         (liveliness token)  every service
    deckland/<scope>/params/<service>        ParamState          every service: current values + definitions
                                                                 (published on change; also a queryable)
    deckland/<scope>/params/<service>/set    ParamUpdate         anyone -> the service
    deckland/<scope>/params/<service>/result ParamUpdateResult   the service -> anyone
"""

from __future__ import annotations

ROOT = "deckland"
PLATFORM = "platform"
SIM = "sim"
GROUND = "ground"

_SEGMENT_FORBIDDEN = set("/*$?#@ ")


def check_segment(name: str) -> str:
    """Validate one key segment (vehicle id, rover name, service name)."""
    if not name or any(c in _SEGMENT_FORBIDDEN for c in name):
        raise ValueError(f"invalid key segment {name!r}: must be non-empty and contain none of '/*$?#@ '")
    return name


def rtk_solution(rover: str) -> str:
    return f"{ROOT}/{check_segment(rover)}/rtk/solution"


def platform_state() -> str:
    return f"{ROOT}/{PLATFORM}/state"


def autopilot_odometry(vehicle: str) -> str:
    return f"{ROOT}/{check_segment(vehicle)}/autopilot/odometry"


def autopilot_status(vehicle: str) -> str:
    return f"{ROOT}/{check_segment(vehicle)}/autopilot/status"


def autopilot_command(vehicle: str) -> str:
    return f"{ROOT}/{check_segment(vehicle)}/autopilot/command"


def autopilot_command_result(vehicle: str) -> str:
    return f"{ROOT}/{check_segment(vehicle)}/autopilot/command_result"


def controller_command(vehicle: str) -> str:
    return f"{ROOT}/{check_segment(vehicle)}/controller/command"


def fsm_state(vehicle: str) -> str:
    return f"{ROOT}/{check_segment(vehicle)}/fsm/state"


def fsm_command(vehicle: str) -> str:
    return f"{ROOT}/{check_segment(vehicle)}/fsm/command"


def fsm_command_result(vehicle: str) -> str:
    return f"{ROOT}/{check_segment(vehicle)}/fsm/command_result"


def sim_truth() -> str:
    return f"{ROOT}/{SIM}/truth"


def sim_contact() -> str:
    return f"{ROOT}/{SIM}/contact"


def health(scope: str, service: str) -> str:
    return f"{ROOT}/{check_segment(scope)}/health/{check_segment(service)}"


def alive(scope: str, service: str) -> str:
    return f"{ROOT}/{check_segment(scope)}/alive/{check_segment(service)}"


def params(scope: str, service: str) -> str:
    return f"{ROOT}/{check_segment(scope)}/params/{check_segment(service)}"


def params_set(scope: str, service: str) -> str:
    return params(scope, service) + "/set"


def params_result(scope: str, service: str) -> str:
    return params(scope, service) + "/result"


# Wildcards for watchers (UI, recorder, launcher)
ALL = f"{ROOT}/**"
ALL_HEALTH = f"{ROOT}/*/health/*"
ALL_ALIVE = f"{ROOT}/*/alive/*"
ALL_PARAMS = f"{ROOT}/*/params/*"


def parse_alive(key: str) -> tuple[str, str] | None:
    """``deckland/<scope>/alive/<service>`` -> (scope, service), else None."""
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == ROOT and parts[2] == "alive":
        return parts[1], parts[3]
    return None
