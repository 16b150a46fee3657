"""What follows from the service graph (:mod:`deckland.shared.graph`) for deployment and docs:

- ``docker-compose.yml`` (the SIL on a laptop, one container per process, the router as the meeting point);
- systemd units per placement (``air``: the airborne BeagleBone, ``ground``: the ground one);
- the README's topic table.

``deckland graph compose|units|topics|check`` writes or checks them; the committed ``docker-compose.yml`` and the
README's table are tested to equal what this module generates."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from deckland.shared import graph

COMPOSE_FILE = "docker-compose.yml"
IMAGE = "deckland:latest"
#: inside the containers: the MCAP logs volume
CONTAINER_LOG_DIR = "/var/lib/deckland/logs"
#: the field install (README's deployment section)
FIELD_PREFIX = "/opt/deckland"
FIELD_CONFIG = "/etc/deckland/deckland.toml"
#: what a BeagleBone Black leaves deckland (512 MB less Debian's base system, rtkrcv and headroom)
AIR_MEMORY_BUDGET_MB = 440
GROUND_MEMORY_BUDGET_MB = 448


def _sim_origin() -> str:
    from deckland.services.sim.params import SimParams

    p = SimParams()
    return f"{p.origin_lat_deg},{p.origin_lon_deg},{p.origin_height_m}"


def compose_target(vehicle: str = "hexa1") -> graph.Target:
    return graph.Target("compose", {
        "vehicle": vehicle, "router_listen": "tcp/0.0.0.0:7447", "router_connect": "tcp/router:7447",
        "sim_bind": "0.0.0.0", "mavlink_port": "5760", "gnss_vehicle_port": "52001", "gnss_platform_port": "52002",
        "gnss_vehicle_source": "tcpcli://sim:52001", "gnss_platform_source": "tcpcli://sim:52002",
        "origin": _sim_origin(), "autopilot": "tcp:sim:5760", "ui_bind": "0.0.0.0", "ui_port": "8080",
        "log_level": "info", "config": ""})


def field_target(vehicle: str = "hexa1") -> graph.Target:
    """The two BeagleBones: rtkrcv serves each rover's solution on the computer of its relay (README), the
    autopilot on the airborne UART (``DECKLAND_AUTOPILOT`` in /etc/default/deckland), the zenoh endpoints and TLS
    from the config file (no ``--connect``/``--listen`` on the command lines)."""
    return graph.Target("field", {
        "vehicle": vehicle, "router_listen": "", "router_connect": "",
        "gnss_vehicle_source": "tcpcli://127.0.0.1:52001", "gnss_platform_source": "tcpcli://127.0.0.1:52002",
        "origin": "${DECKLAND_ORIGIN}", "autopilot": "${DECKLAND_AUTOPILOT}", "ui_bind": "127.0.0.1",
        "ui_port": "8080", "log_level": "info", "config": FIELD_CONFIG})


def compose_extra_args(node: str) -> list[str]:
    if node == "sim":  # the emulated vehicle configured as deckland's vehicles are (as `deckland sil` does)
        from deckland.sil import vehicle_param_args

        return vehicle_param_args()
    if node == "recorder":
        return ["--output-dir", CONTAINER_LOG_DIR]
    if node == "groundstation":
        return ["--log-dir", CONTAINER_LOG_DIR]
    return []


def service_name(label: str) -> str:
    """A compose service / systemd unit name from an instance label (``rtk-relay:hexa1`` -> ``rtk-relay-hexa1``)."""
    return label.replace(":", "-")


def compose_services(vehicle: str = "hexa1") -> dict[str, dict]:
    out: dict[str, dict] = {}
    for inst, label, args in graph.command_plan(compose_target(vehicle)):
        svc: dict = {"image": IMAGE, "command": ["deckland", "run", *args, *compose_extra_args(inst.node)],
                     "restart": "unless-stopped", "stop_signal": "SIGINT"}
        if inst.node == "router":
            svc["build"] = {"context": ".", "dockerfile": "Dockerfile"}
        else:
            svc["depends_on"] = ["router"] + (["sim"] if inst.node in ("rtk-relay", "mavlink-gateway") else [])
        if inst.node == "groundstation":
            # published on the host's loopback only: the UI has no login (README: reach it through an SSH tunnel)
            svc["ports"] = ["127.0.0.1:8080:8080"]
        if inst.node in ("groundstation", "recorder"):
            svc["volumes"] = [f"./logs:{CONTAINER_LOG_DIR}"]
        svc["mem_limit"] = f"{inst.memory_max_mb}m"
        out[service_name(label)] = svc
    return out


def _yaml(value: object, indent: int = 0) -> list[str]:
    """A small deterministic YAML emitter for dicts, lists and scalars (strings JSON-quoted: valid YAML)."""
    pad = "  " * indent
    lines: list[str] = []
    if isinstance(value, dict):
        for k, v in value.items():
            if isinstance(v, dict | list) and v:
                lines.append(f"{pad}{k}:")
                lines += _yaml(v, indent + 1)
            else:
                lines.append(f"{pad}{k}: {_scalar(v)}")
    elif isinstance(value, list):
        for v in value:
            if isinstance(v, dict):
                sub = _yaml(v, indent + 1)
                lines.append(f"{pad}- {sub[0].lstrip()}")
                lines += sub[1:]
            else:
                lines.append(f"{pad}- {_scalar(v)}")
    return lines


def _scalar(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return json.dumps(v)
    if isinstance(v, list | dict):
        return json.dumps(v)
    return json.dumps(str(v))


def compose_yaml(vehicle: str = "hexa1") -> str:
    head = ["# Generated by `deckland graph compose` from the service graph (shared/graph.py): do not edit by hand.",
            "# The SIL on one machine, one container per process: `docker compose up --build`, then open",
            "# http://127.0.0.1:8080 (the ground station). Scenario: `command:` of the sim (see `deckland run sim -h`).",
            ""]
    return "\n".join(head + _yaml({"services": compose_services(vehicle)})) + "\n"


# ------------------------------------------------------------------------------------------------------ systemd
def _router_unit(placement: str) -> str:
    """The unit of the zenoh router on that computer (the meeting point of its services)."""
    label = next(i.label for i in graph.instances_for("field") if i.node == "router" and i.placement == placement)
    return f"deckland-{service_name(label)}.service"


def unit_text(inst: graph.Instance, label: str, args: list[str], placement: str) -> str:
    after = ["network-online.target"]
    router = _router_unit(placement)
    if inst.node != "router":
        after.append(router)  # the meeting point on this computer
    exec_args = " ".join(_shell_quote(a) for a in args)
    return "\n".join([
        "# Generated by `deckland graph units` from the service graph (shared/graph.py).",
        "[Unit]",
        f"Description=deckland {label} ({placement})",
        f"After={' '.join(after)}",
        "Wants=network-online.target",
        *([f"Requires={router}"] if router in after else []),
        "StartLimitIntervalSec=60",
        "StartLimitBurst=10",
        "",
        "[Service]",
        # sd_notify: READY=1 once the loop runs, WATCHDOG=1 at every heartbeat (1 Hz)
        "Type=notify",
        "NotifyAccess=main",
        "WatchdogSec=10",
        "User=deckland",
        "Group=deckland",
        "EnvironmentFile=-/etc/default/deckland",
        f"ExecStart={FIELD_PREFIX}/bin/deckland run {exec_args}",
        "Restart=always",
        "RestartSec=2",
        "KillSignal=SIGINT",
        "TimeoutStopSec=10",
        f"MemoryMax={inst.memory_max_mb}M",
        *(["Nice=-5"] if placement == "air" else []),
        "StateDirectory=deckland",
        "WorkingDirectory=/var/lib/deckland",
        "",
        "[Install]",
        "WantedBy=multi-user.target",
        "",
    ])


def _shell_quote(a: str) -> str:
    # systemd's ExecStart splits on blanks and expands ${VAR}: quote only what has blanks
    return f'"{a}"' if any(c in a for c in " \t\"'") else a


def systemd_units(placement: str, vehicle: str = "hexa1") -> dict[str, str]:
    """unit file name -> text, for one computer (``air`` or ``ground``)."""
    units = {}
    for inst, label, args in graph.command_plan(field_target(vehicle)):
        if inst.placement != placement:
            continue
        extra = ["--output-dir", "/var/lib/deckland/logs"] if inst.node == "recorder" else []
        units[f"deckland-{service_name(label)}.service"] = unit_text(inst, label, [*args, *extra], placement)
    return units


def memory_budget(placement: str) -> tuple[int, int]:
    """(sum of MemoryMax of the placement's units, the board's budget), MB."""
    total = sum(int(t.split("MemoryMax=")[1].split("M")[0]) for t in systemd_units(placement).values())
    return total, AIR_MEMORY_BUDGET_MB if placement == "air" else GROUND_MEMORY_BUDGET_MB


# -------------------------------------------------------------------------------------------------------- README
TABLE_BEGIN = "<!-- topics:begin (generated by `deckland graph topics`; tests check it) -->"
TABLE_END = "<!-- topics:end -->"


def readme_with_table(text: str) -> str:
    i, j = text.index(TABLE_BEGIN), text.index(TABLE_END)
    return text[: i + len(TABLE_BEGIN)] + "\n" + graph.topic_table() + "\n" + text[j:]


# ----------------------------------------------------------------------------------------------------------- CLI
def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="deckland graph", description="the service graph and what follows from it")
    sub = p.add_subparsers(dest="what", required=True)
    c = sub.add_parser("compose", help="write docker-compose.yml (or --check the committed one)")
    c.add_argument("--out", default=COMPOSE_FILE)
    c.add_argument("--check", action="store_true", help="exit 1 if the file differs from what the graph gives")
    u = sub.add_parser("units", help="write the systemd units of one computer")
    u.add_argument("--placement", choices=["air", "ground"], required=True)
    u.add_argument("--out", required=True, metavar="DIR")
    u.add_argument("--vehicle", default="hexa1")
    t = sub.add_parser("topics", help="print the topic table (or --readme FILE: rewrite its table in place)")
    t.add_argument("--readme", default=None)
    sub.add_parser("check", help="check the graph (every input has a publisher, keys unique, ...)")
    a = p.parse_args(argv)
    if a.what == "compose":
        text = compose_yaml()
        if a.check:
            ok = Path(a.out).is_file() and Path(a.out).read_text() == text
            print(f"{a.out}: {'up to date' if ok else 'stale: run `deckland graph compose`'}", file=sys.stderr)
            return 0 if ok else 1
        Path(a.out).write_text(text)
        return 0
    if a.what == "units":
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        for name, text in systemd_units(a.placement, a.vehicle).items():
            (out / name).write_text(text)
            print(out / name)
        total, budget = memory_budget(a.placement)
        print(f"MemoryMax total {total} MB of the {budget} MB budget for the {a.placement} computer")
        return 0
    if a.what == "topics":
        if a.readme:
            path = Path(a.readme)
            path.write_text(readme_with_table(path.read_text()))
        else:
            print(graph.topic_table())
        return 0
    problems = graph.check_graph()
    for prob in problems:
        print(prob, file=sys.stderr)
    return 1 if problems else 0
