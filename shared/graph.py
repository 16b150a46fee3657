"""The deckland dataflow, declared once: every topic (key template, schema, zenoh QoS) and every service (inputs,
outputs, rate, placement, command line).

Everything that wires services follows from these declarations instead of restating them:

- :class:`deckland.shared.service.Service` subscribes and publishes by :class:`Topic` (the schema and the QoS come
  with the key, so a key cannot be paired with the wrong class);
- :mod:`deckland.shared.keys` formats keys from the topics' templates;
- the SIL launcher's process plan, ``docker-compose.yml`` and the systemd units (:mod:`deckland.deploy_gen`) render
  :data:`INSTANCES` with one :class:`Target` each;
- the lockstep simulation routes messages on an in-process :class:`~deckland.shared.bus.LocalBus` by the same topics;
- the README's topic table (:func:`topic_table`), checked by a test;
- the recorder's and the UI's key -> schema lookup (:func:`schema_for_key`).

Adding a topic: one :class:`Topic` here (and in :data:`TOPICS`), plus the code that publishes and reads it. Adding a
service: its folder, one :class:`Node` in :data:`NODES` and its :class:`Instance` entries in :data:`INSTANCES`.
"""

from __future__ import annotations

import re
import string
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, Literal, TypedDict, TypeVar

from .messages import (
    AutopilotCommand,
    AutopilotOdometry,
    AutopilotParams,
    AutopilotStatus,
    CommandResult,
    ContactEvent,
    DeckState,
    FsmState,
    Health,
    Message,
    OperatorCommand,
    ParamState,
    ParamUpdate,
    ParamUpdateResult,
    RtkSolution,
    SimTruth,
    VelocityCommand,
)

if TYPE_CHECKING:
    import zenoh

T = TypeVar("T", bound=Message)

ROOT = "deckland"
#: a key segment standing for "every value" (a zenoh wildcard) in :meth:`Topic.pattern`
ANY = "*"
_SEGMENT_FORBIDDEN = set("/*$?#@ ")

Priority = Literal["real_time", "interactive_high", "interactive_low", "data_high", "data", "data_low", "background"]
Placement = Literal["air", "ground", "sil"]
TargetName = Literal["sil", "compose", "field"]


def check_segment(name: str) -> str:
    """Validate one key segment (vehicle id, rover name, service name)."""
    if not name or any(c in _SEGMENT_FORBIDDEN for c in name):
        raise ValueError(f"invalid key segment {name!r}: must be non-empty and contain none of '/*$?#@ '")
    return name


class PublisherOptions(TypedDict):
    """The QoS keyword arguments of ``zenoh.Session.declare_publisher`` and ``put``."""

    priority: zenoh.Priority
    congestion_control: zenoh.CongestionControl
    express: bool


@dataclass(frozen=True)
class QoS:
    """How zenoh carries a topic. Priorities matter on a thin radio link: zenoh sends higher-priority queues first."""

    priority: Priority = "data"
    congestion: Literal["drop", "block"] = "drop"
    express: bool = False  # send at once, not batched (latency over throughput)

    def publisher_options(self) -> PublisherOptions:
        """Keyword arguments for ``zenoh.Session.declare_publisher``."""
        import zenoh

        return {"priority": getattr(zenoh.Priority, self.priority.upper()),
                "congestion_control": getattr(zenoh.CongestionControl, self.congestion.upper()),
                "express": self.express}


#: operator and autopilot commands: never dropped, sent at once, above everything but setpoints
COMMAND = QoS("interactive_high", "block", express=True)
#: command results: never dropped, below the commands
RESULT = QoS("interactive_low", "block")
#: velocity setpoints at 25 Hz: the newest wins, so drop rather than queue; the most urgent traffic
SETPOINT = QoS("real_time", "drop", express=True)
#: the state the control loop runs on (RTK, deck, FSM, odometry)
CONTROL_STATE = QoS("data_high", "drop")
#: telemetry for the ground station and the logs
TELEMETRY = QoS("data", "drop")
#: health and parameter states: background, they repeat
HOUSEKEEPING = QoS("background", "drop")


@dataclass(frozen=True)
class Topic(Generic[T]):
    """One topic: key template (``{vehicle}``, ``{rover}``, ``{scope}``, ``{service}`` placeholders), schema, QoS.

    ``command``: an order to a vehicle service (operator and autopilot commands, setpoints, parameter sets); access
    control lets only the ground station's identity publish these.
    ``link_hz``: the most the radio link carries of it (the routers' zenoh downsampling on their TLS egress,
    :func:`link_downsampling`); the services and the recorder on the publishing computer keep every sample.
    """

    name: str
    key: str
    schema: type[T]
    qos: QoS
    doc: str
    command: bool = False
    link_hz: float | None = None

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(f for _, f, _, _ in string.Formatter().parse(self.key) if f)

    def key_for(self, **values: str) -> str:
        """The concrete key; every placeholder must be given (``ANY`` gives a wildcard segment)."""
        missing = [f for f in self.fields if f not in values]
        extra = [k for k in values if k not in self.fields]
        if missing or extra:
            raise TypeError(f"topic {self.name} ({self.key}) needs {', '.join(self.fields) or 'no values'}; "
                            f"missing {missing}, unexpected {extra}")
        return self.key.format(**{k: v if v == ANY else check_segment(v) for k, v in values.items()})

    def pattern(self) -> str:
        """The key with a wildcard for every placeholder (matches every instance of the topic)."""
        return self.key.format(**dict.fromkeys(self.fields, ANY))

    def matches(self, key: str) -> bool:
        parts, pp = key.split("/"), self.pattern().split("/")
        return len(parts) == len(pp) and all(p == ANY or p == k for p, k in zip(pp, parts, strict=True))


# ------------------------------------------------------------------------------------------------------------ topics
#: telemetry that crosses the 1 Mbit/s radio only for the ground station and the ground recorder (the airborne ones
#: keep every sample): at full rate (deck state 1.4 kB at 25 Hz, odometry 50 Hz, FSM state 20 Hz) it took ~0.5 Mbit/s
#: of the link, and the control state queued behind it under load (tests/test_deploy_bandwidth.py)
LINK_TELEMETRY_HZ = 10.0

RTK_SOLUTION = Topic("rtk_solution", "deckland/{rover}/rtk/solution", RtkSolution, CONTROL_STATE,
                     "one RTK rover's position and velocity, NED about the base")
DECK_STATE = Topic("deck_state", "deckland/platform/state", DeckState, CONTROL_STATE,
                   "the deck's estimated state (no lag), heave forecast", link_hz=LINK_TELEMETRY_HZ)
AUTOPILOT_ODOMETRY = Topic("autopilot_odometry", "deckland/{vehicle}/autopilot/odometry", AutopilotOdometry,
                           CONTROL_STATE, "the autopilot's local position, velocity and attitude",
                           link_hz=LINK_TELEMETRY_HZ)
AUTOPILOT_STATUS = Topic("autopilot_status", "deckland/{vehicle}/autopilot/status", AutopilotStatus, CONTROL_STATE,
                         "mode, armed, EKF and link state of the autopilot")
AUTOPILOT_COMMAND = Topic("autopilot_command", "deckland/{vehicle}/autopilot/command", AutopilotCommand, COMMAND,
                          "mode change, arm, takeoff, disarm for the autopilot", command=True)
AUTOPILOT_COMMAND_RESULT = Topic("autopilot_command_result", "deckland/{vehicle}/autopilot/command_result",
                                 CommandResult, RESULT, "the autopilot's answer to an AutopilotCommand")
AUTOPILOT_PARAMS = Topic("autopilot_params", "deckland/{vehicle}/autopilot/params", AutopilotParams, TELEMETRY,
                         "the autopilot parameters the landing depends on, and whether they allow a takeoff")
VELOCITY_COMMAND = Topic("velocity_command", "deckland/{vehicle}/controller/command", VelocityCommand, SETPOINT,
                         "NED velocity and yaw setpoint for the autopilot", command=True)
FSM_STATE = Topic("fsm_state", "deckland/{vehicle}/fsm/state", FsmState, CONTROL_STATE,
                  "landing state machine: state, references, errors", link_hz=LINK_TELEMETRY_HZ)
FSM_COMMAND = Topic("fsm_command", "deckland/{vehicle}/fsm/command", OperatorCommand, COMMAND,
                    "operator command: takeoff, land, abort, ...", command=True)
FSM_COMMAND_RESULT = Topic("fsm_command_result", "deckland/{vehicle}/fsm/command_result", CommandResult, RESULT,
                           "the FSM's answer to an OperatorCommand")
SIM_TRUTH = Topic("sim_truth", "deckland/sim/truth", SimTruth, TELEMETRY, "simulator ground truth (SIL only)",
                  link_hz=LINK_TELEMETRY_HZ)
SIM_CONTACT = Topic("sim_contact", "deckland/sim/contact", ContactEvent, RESULT,
                    "a contact of the vehicle with the deck or the sea (SIL only)")
HEALTH = Topic("health", "deckland/{scope}/health/{service}", Health, HOUSEKEEPING,
               "every service at 1 Hz: status, counters")
PARAMS = Topic("params", "deckland/{scope}/params/{service}", ParamState, HOUSEKEEPING,
               "a service's parameter values and definitions (also a queryable)")
PARAMS_SET = Topic("params_set", "deckland/{scope}/params/{service}/set", ParamUpdate, COMMAND,
                   "a parameter change request", command=True)
PARAMS_RESULT = Topic("params_result", "deckland/{scope}/params/{service}/result", ParamUpdateResult, RESULT,
                      "the answer to a ParamUpdate")

TOPICS: tuple[Topic[Any], ...] = (
    RTK_SOLUTION, DECK_STATE, AUTOPILOT_ODOMETRY, AUTOPILOT_STATUS, AUTOPILOT_COMMAND, AUTOPILOT_COMMAND_RESULT,
    AUTOPILOT_PARAMS, VELOCITY_COMMAND, FSM_STATE, FSM_COMMAND, FSM_COMMAND_RESULT, SIM_TRUTH, SIM_CONTACT, HEALTH, PARAMS,
    PARAMS_SET, PARAMS_RESULT,
)
#: what every service publishes and reads through :class:`~deckland.shared.service.Service` itself
HOUSEKEEPING_OUT: tuple[Topic[Any], ...] = (HEALTH, PARAMS, PARAMS_RESULT)
HOUSEKEEPING_IN: tuple[Topic[Any], ...] = (PARAMS_SET,)
#: the liveliness token every service declares (not a data topic: no schema)
ALIVE_KEY = "deckland/{scope}/alive/{service}"


def schema_for_key(key: str) -> type[Message] | None:
    """The message class carried on a concrete key, or None if the key is not a deckland topic."""
    for t in TOPICS:
        if t.matches(key):
            return t.schema
    return None


def topic_for_key(key: str) -> Topic[Any] | None:
    for t in TOPICS:
        if t.matches(key):
            return t
    return None


# ------------------------------------------------------------------------------------------------------------- nodes
@dataclass(frozen=True)
class Node:
    """One service: ``deckland run <name>``. ``scope``: its key scope (``{vehicle}``, ``{rover}`` or a fixed one).

    ``inputs``/``outputs`` are its data topics besides the housekeeping every service has (health, params).
    ``records_all``: reads every topic (the recorder)."""

    name: str
    module: str
    scope: str
    inputs: tuple[Topic[Any], ...]
    outputs: tuple[Topic[Any], ...]
    rate_hz: float | None
    doc: str
    records_all: bool = False
    airborne_ok: bool = True  # may run on the BeagleBone (no viser, mcap, scipy, matplotlib)
    #: the instances (their labels, ``{vehicle}`` filled) whose liveliness it acts on: :func:`watched`
    watches: tuple[str, ...] = ()


NODES: tuple[Node, ...] = (
    Node("router", "deckland.services.router.service", "ground", (), (), None,
         "zenoh router: the meeting point (the ground computer in the field)"),
    Node("sim", "deckland.services.sim.service", "sim", (), (SIM_TRUTH, SIM_CONTACT), 200.0,
         "SIL only: ship, waves, wind, hexacopter, ArduCopter GUIDED emulation (MAVLink TCP), GNSS streams (TCP)"),
    Node("rtk-relay", "deckland.services.rtk_relay.service", "{rover}", (), (RTK_SOLUTION,), None,
         "one per rover: RTKLIB solution stream -> NED about the base"),
    Node("platform-estimator", "deckland.services.estimator.service", "platform", (RTK_SOLUTION,), (DECK_STATE,),
         25.0, "deck state without lag, heave forecast"),
    Node("controller", "deckland.services.controller.service", "{vehicle}",
         (FSM_STATE, DECK_STATE, RTK_SOLUTION, AUTOPILOT_ODOMETRY), (VELOCITY_COMMAND,), 25.0,
         "PID/PI+FF controllers relative to the deck, NED velocity commands",
         # a dead fsm's token goes at once: its failsafe climb starts without waiting for its state to go stale
         watches=("fsm",)),
    Node("fsm", "deckland.services.fsm.service", "{vehicle}",
         (DECK_STATE, RTK_SOLUTION, AUTOPILOT_ODOMETRY, AUTOPILOT_STATUS, FSM_COMMAND, AUTOPILOT_COMMAND_RESULT,
          AUTOPILOT_PARAMS),
         (FSM_STATE, AUTOPILOT_COMMAND, FSM_COMMAND_RESULT), 50.0, "landing state machine and land permission",
         # a killed producer of its data (the RTK relays, the estimator) or actor (controller, gateway) loses its
         # token at once: FAILSAFE without waiting for the data to go stale (0.5-1 s at a heaving deck)
         watches=("controller", "mavlink-gateway", "rtk-relay:{vehicle}", "rtk-relay:platform", "platform-estimator")),
    Node("mavlink-gateway", "deckland.services.gateway.service", "{vehicle}", (AUTOPILOT_COMMAND, VELOCITY_COMMAND),
         (AUTOPILOT_ODOMETRY, AUTOPILOT_STATUS, AUTOPILOT_COMMAND_RESULT, AUTOPILOT_PARAMS), 50.0,
         "ArduPilot's GUIDED interface over MAVLink",
         # a dead controller's token goes at once: the climb-out starts without waiting for its commands to go stale
         watches=("controller",)),
    Node("groundstation", "deckland.groundstation.service", "ground",
         (FSM_STATE, DECK_STATE, AUTOPILOT_ODOMETRY, AUTOPILOT_STATUS, AUTOPILOT_PARAMS, VELOCITY_COMMAND, SIM_TRUTH,
          RTK_SOLUTION, HEALTH, PARAMS, PARAMS_RESULT, FSM_COMMAND_RESULT, SIM_CONTACT, AUTOPILOT_COMMAND_RESULT),
         # AUTOPILOT_COMMAND: only the operator's confirmed emergency force_disarm (the gateway's rule)
         (FSM_COMMAND, PARAMS_SET, AUTOPILOT_COMMAND), 15.0, "web ground station (viser): map, tuning, land/abort, logs",
         airborne_ok=False),
    Node("recorder", "deckland.services.recorder.service", "{scope}", (), (), 5.0,
         "MCAP mission recorder of every topic", records_all=True, airborne_ok=False),
)
NODE_BY_NAME: dict[str, Node] = {n.name: n for n in NODES}


# --------------------------------------------------------------------------------------------------------- instances
@dataclass(frozen=True)
class Instance:
    """One process of a node in a deployment. ``args`` are templates filled from a :class:`Target`'s values.

    ``targets``: where it runs (``sil`` launcher, ``compose``, ``field`` systemd units); ``optional``: a launcher
    switch that leaves it out (``ui`` for the ground station in ``--headless`` runs, ``record`` for ``--no-record``,
    ``ardupilot`` for ``--autopilot builtin``); ``unless``: a switch that leaves it out when on (the sim with the
    built-in autopilot, replaced by its JSON-physics variant under ``ardupilot``). ``external``: not a deckland
    service but a program the launcher runs as is (``args`` = the program and its arguments; no zenoh, no
    liveliness): ArduPilot SITL, which the user supplies.
    """

    node: str
    label: str
    placement: Placement
    args: tuple[str, ...] = ()
    targets: frozenset[TargetName] = frozenset({"sil", "compose", "field"})
    optional: str | None = None
    memory_max_mb: int = 96  # systemd MemoryMax / compose mem_limit (the board: 512 MB)
    listens: bool = False  # the zenoh meeting point itself (listens instead of connecting)
    scope: str = ""  # its key scope template when not the node's (the rover of an rtk-relay, the recorder's)
    unless: str | None = None
    external: bool = False


INSTANCES: tuple[Instance, ...] = (
    Instance("router", "router", "ground", ("--listen", "{router_listen}"), listens=True, memory_max_mb=48),
    # the airborne computer's own router (field only): its services meet there, so they keep talking to each other
    # when the radio link drops; it connects out to the ground router over TLS (deploy/config/air.toml)
    Instance("router", "router:air", "air", ("--scope", "air"), targets=frozenset({"field"}), listens=True,
             memory_max_mb=40, scope="air"),
    Instance("sim", "sim", "sil", ("--host", "{sim_bind}", "--mavlink-port", "{mavlink_port}",
                                    "--gnss-vehicle-port", "{gnss_vehicle_port}",
                                    "--gnss-platform-port", "{gnss_platform_port}"),
             targets=frozenset({"sil", "compose"}), unless="ardupilot"),
    # --autopilot ardupilot: the sim is the physics of a real ArduCopter SITL, which serves MAVLink itself
    Instance("sim", "sim", "sil", ("--host", "{sim_bind}", "--physics", "json", "--json-port", "{json_port}",
                                    "--gnss-vehicle-port", "{gnss_vehicle_port}",
                                    "--gnss-platform-port", "{gnss_platform_port}"),
             targets=frozenset({"sil"}), optional="ardupilot"),
    Instance("ardupilot-sitl", "ardupilot-sitl", "sil",
             ("{ardupilot_sitl}", "--model", "JSON:{sim_bind}", "--speedup", "1", "-I{sitl_instance}",
              "--home", "{sitl_home}", "--defaults", "{sitl_defaults}", "--wipe", "--sim-port-out", "{json_port}"),
             targets=frozenset({"sil"}), optional="ardupilot", external=True),
    Instance("rtk-relay", "rtk-relay:{vehicle}", "air",
             ("--rover", "{vehicle}", "--format", "llh", "--source", "{gnss_vehicle_source}", "--origin={origin}"),
             memory_max_mb=48, scope="{vehicle}"),
    Instance("rtk-relay", "rtk-relay:platform", "ground",
             ("--rover", "platform", "--format", "llh", "--source", "{gnss_platform_source}", "--origin={origin}"),
             memory_max_mb=56, scope="platform"),
    Instance("platform-estimator", "platform-estimator", "air", memory_max_mb=64),
    Instance("controller", "controller", "air", memory_max_mb=64),
    Instance("fsm", "fsm", "air", memory_max_mb=64),
    Instance("mavlink-gateway", "mavlink-gateway", "air", ("--autopilot", "{autopilot}"), memory_max_mb=96),
    Instance("groundstation", "groundstation", "ground", ("--host", "{ui_bind}", "--port", "{ui_port}"),
             optional="ui", memory_max_mb=224),
    Instance("recorder", "recorder", "ground", ("--scope", "ground"), optional="record", memory_max_mb=112,
             scope="ground"),
    # the airborne side records what it sees too: nothing is lost when the link drops (field only: in the SIL and
    # compose every process shares one network, and one recorder hears everything)
    Instance("recorder", "recorder:air", "air", ("--scope", "air"), targets=frozenset({"field"}), optional="record",
             memory_max_mb=48, scope="air"),
)


@dataclass(frozen=True)
class Target:
    """Where the graph is deployed and the values its command-line templates take there."""

    name: TargetName
    values: Mapping[str, str] = field(default_factory=dict)


def _fill(template: str, values: Mapping[str, str], where: str) -> str:
    try:
        return template.format(**values)
    except KeyError as exc:
        raise KeyError(f"{where}: no value for {{{exc.args[0]}}} in the target") from None


def instances_for(target: TargetName, *, include: Iterable[str] = ("ui", "record")) -> list[Instance]:
    inc = set(include)
    return [i for i in INSTANCES if target in i.targets and (i.optional is None or i.optional in inc)
            and (i.unless is None or i.unless not in inc)]


def label_of(inst: Instance, values: Mapping[str, str]) -> str:
    return _fill(inst.label, values, inst.label)


def _instance(label: str) -> Instance:
    return next(i for i in INSTANCES if i.label == label)


def watched(node: str, vehicle: str) -> dict[str, tuple[str, str]]:
    """What ``node`` watches (:attr:`Node.watches`): instance label -> (scope, service) of its liveliness token."""
    values = {"vehicle": vehicle, "rover": vehicle, "scope": vehicle}
    out: dict[str, tuple[str, str]] = {}
    for label in NODE_BY_NAME[node].watches:
        inst = _instance(label)
        scope = _fill(inst.scope or NODE_BY_NAME[inst.node].scope, values, label)
        out[_fill(label, values, label)] = (scope, inst.node)
    return out


def watched_across_the_link(node: str, vehicle: str) -> frozenset[str]:
    """The ones of :func:`watched` placed on the other computer in the field: their token counts, not their 1 Hz
    Health, which a saturated radio link may hold back for seconds (the token goes when the process or the link
    does)."""
    own = next(i.placement for i in INSTANCES if i.node == node)
    values = {"vehicle": vehicle, "rover": vehicle, "scope": vehicle}
    return frozenset(_fill(label, values, label) for label in NODE_BY_NAME[node].watches
                     if _instance(label).placement != own)


def alive_name(inst: Instance, values: Mapping[str, str]) -> str:
    """``service:scope`` as its liveliness token says (``deckland/<scope>/alive/<service>``); "" for an external
    program (it has none)."""
    if inst.external:
        return ""
    return f"{inst.node}:{_fill(inst.scope or NODE_BY_NAME[inst.node].scope, values, inst.label)}"


def command_args(inst: Instance, target: Target) -> list[str]:
    """``deckland run <node> ...``'s arguments (after ``deckland run``) for ``inst`` on ``target``: the node, the
    instance's own options, then the shared ones (zenoh endpoints, vehicle, config, log level) the target gives."""
    v = target.values
    if inst.external:
        return [_fill(a, v, inst.label) for a in inst.args]
    args = [inst.node, *(_fill(a, v, inst.label) for a in inst.args)]
    if not inst.listens:
        args += ["--connect", v.get("router_connect", "")]
    if inst.node != "router":
        args += ["--vehicle", _fill("{vehicle}", v, inst.label)]
    args += ["--config", v.get("config", ""), "--log-level", v.get("log_level", "")]
    return _drop_empty_options(args)


def _drop_empty_options(args: list[str]) -> list[str]:
    """An option whose value the target leaves empty is left out (the config file gives it, e.g. the field's
    zenoh endpoints with TLS)."""
    out: list[str] = []
    i = 0
    while i < len(args):
        if args[i].startswith("--") and i + 1 < len(args) and args[i + 1] == "":
            i += 2
            continue
        out.append(args[i])
        i += 1
    return out


def command_plan(target: Target, *, include: Iterable[str] = ("ui", "record")) -> list[tuple[Instance, str, list[str]]]:
    """(instance, label, arguments of ``deckland run``) for every process of ``target``, in start order."""
    return [(i, label_of(i, target.values), command_args(i, target)) for i in instances_for(target.name,
                                                                                            include=include)]


# ------------------------------------------------------------------------------------------------------ radio link
#: the zenoh links that cross the radio (the routers' links to each other; the services reach their router over tcp)
LINK_PROTOCOLS = ("tls", "quic")


def link_downsampling() -> list[dict[str, Any]]:
    """zenoh ``downsampling`` for a router: every topic with a ``link_hz`` at most that often onto the radio link
    (egress on the TLS/QUIC links only: loopback and the SIL's tcp links carry every sample).

    zenoh keeps one clock per rule, not per key: a rule's rate is shared by every key it matches, which is one per
    airborne router (one vehicle per computer)."""
    rules = [{"key_expr": t.pattern(), "freq": t.link_hz} for t in TOPICS if t.link_hz]
    if not rules:
        return []
    return [{"id": "radio_link_telemetry", "link_protocols": list(LINK_PROTOCOLS), "flows": ["egress"],
             "messages": ["put"], "rules": rules}]


# ---------------------------------------------------------------------------------------------------- access control
def command_keys(vehicle: str) -> list[str]:
    """Key expressions of the orders to ``vehicle``'s services (``Topic.command``): only a commanding identity (the
    ground station, an operator) or the vehicle's own computer may publish them."""
    out = []
    for t in TOPICS:
        if t.command:
            vals = {f: ANY if f in ("scope", "service") else vehicle for f in t.fields}
            out.append(t.key_for(**vals))
    return out


def placement_command_keys(placement: Placement, vehicle: str) -> list[str]:
    """Of :func:`command_keys`, those that services placed on one computer publish themselves (the airborne FSM's
    autopilot commands, the controller's setpoints): they stay on that computer (the access-control table keeps
    them from the link: :func:`deckland.shared.zenoh_config.access_control`)."""
    mine: set[str] = set()
    for inst in INSTANCES:
        if inst.placement == placement and "field" in inst.targets:
            mine.update(t.name for t in node_outputs(NODE_BY_NAME[inst.node]) if t.command)
    out = []
    for t in TOPICS:
        if t.command and t.name in mine:
            vals = {f: ANY if f in ("scope", "service") else vehicle for f in t.fields}
            out.append(t.key_for(**vals))
    return out


def placement_keys(placement: Placement, vehicle: str) -> list[str]:
    """Key expressions the services placed on one computer publish (their data topics and housekeeping), orders
    excepted: in the field only that computer's identity may publish these."""
    values = {"vehicle": vehicle}
    out: list[str] = []
    for inst in INSTANCES:
        if inst.placement != placement or "field" not in inst.targets:
            continue
        node = NODE_BY_NAME[inst.node]
        scope = _fill(inst.scope or node.scope, values, inst.label)
        for t in node_outputs(node):
            if t.command:
                continue
            vals = {"vehicle": vehicle, "rover": scope, "scope": scope, "service": inst.node}
            key = t.key_for(**{f: vals[f] for f in t.fields})
            if key not in out:
                out.append(key)
    return out


# -------------------------------------------------------------------------------------------------------- checks/docs
def node_inputs(node: Node) -> tuple[Topic[Any], ...]:
    return TOPICS if node.records_all else (*node.inputs, *HOUSEKEEPING_IN)


def node_outputs(node: Node) -> tuple[Topic[Any], ...]:
    return (*node.outputs, *HOUSEKEEPING_OUT) if node.name != "router" else node.outputs


def publishers_of(topic: Topic[Any]) -> list[str]:
    return [n.name for n in NODES if topic in node_outputs(n)] + (["(every service)"] if topic in HOUSEKEEPING_IN
                                                                  else [])


def subscribers_of(topic: Topic[Any]) -> list[str]:
    return [n.name for n in NODES if topic in n.inputs]


def check_graph() -> list[str]:
    """Problems in the declarations (empty when sound): duplicate keys or names, an input nobody publishes,
    a schema used by no topic, instances of unknown nodes."""
    problems = []
    keys_seen: dict[str, str] = {}
    for t in TOPICS:
        if t.key in keys_seen or t.name in keys_seen.values():
            problems.append(f"duplicate topic {t.name} / key {t.key}")
        keys_seen[t.key] = t.name
        if not t.key.startswith(ROOT + "/"):
            problems.append(f"{t.name}: key {t.key} outside {ROOT}/")
    for n in NODES:
        for t in n.inputs:
            if t not in TOPICS:
                problems.append(f"{n.name}: input {t.name} is not in TOPICS")
            elif not [m for m in NODES if t in node_outputs(m)] and t not in HOUSEKEEPING_IN:
                problems.append(f"{n.name}: input {t.name} has no publisher")
    for i in INSTANCES:
        if i.node not in NODE_BY_NAME and not i.external:
            problems.append(f"instance {i.label}: unknown node {i.node}")
    for t in TOPICS:
        if not publishers_of(t):
            problems.append(f"topic {t.name} has no publisher")
    return problems


def topic_table() -> str:
    """The README's topic table (markdown), from the declarations."""
    rows = ["| key | schema | QoS | from -> to |", "|---|---|---|---|"]
    for t in TOPICS:
        if t in (*HOUSEKEEPING_OUT, *HOUSEKEEPING_IN):
            continue
        key = re.sub(r"\{(\w+)\}", lambda m: {"vehicle": "<v>"}.get(m.group(1), f"<{m.group(1)}>"), t.key)
        subs = [s for s in subscribers_of(t)] + ["recorder"]
        link = f", {t.link_hz:g} Hz on the link" if t.link_hz else ""
        rows.append(f"| `{key}` | `{t.schema.__name__}` | {t.qos.priority}{', command' if t.command else ''}{link} | "
                    f"{', '.join(publishers_of(t))} -> {', '.join(subs)} |")
    rows.append("| `deckland/<scope>/health/<service>`, `params/<service>[/set\\|/result]` | `Health`, `ParamState`, "
                "`ParamUpdate`, `ParamUpdateResult` | background; set: interactive_high, command | every service "
                "(set: groundstation) |")
    return "\n".join(rows)
