"""The service graph (shared/graph.py) and what follows from it: the launcher's plan, docker-compose.yml, the systemd
units, the README's topic table and the lockstep's wiring."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import msgspec
import pytest
from deckland.shared import graph, messages
from deckland.shared.bus import LocalBus

from deckland import deploy_gen

REPO = Path(__file__).resolve().parent.parent


def _launcher(*flags: str):
    from deckland.sil import Launcher, build_parser

    return Launcher(build_parser().parse_args(["--free-ports", *flags]))


def test_graph_is_sound():
    assert graph.check_graph() == []


def test_keys_and_names_are_unique_and_every_schema_is_used():
    assert len({t.key for t in graph.TOPICS}) == len(graph.TOPICS)
    assert len({t.name for t in graph.TOPICS}) == len(graph.TOPICS)
    wire = {c for c in vars(messages).values()
            if isinstance(c, type) and issubclass(c, messages.Message) and c is not messages.Message}
    assert wire - {t.schema for t in graph.TOPICS} == set(), "a message class no topic carries"


def test_every_input_has_a_publisher_and_every_output_a_reader():
    for n in graph.NODES:
        for t in n.inputs:
            assert graph.publishers_of(t), f"{n.name} reads {t.name}, which nobody publishes"
    for t in graph.TOPICS:
        if t not in graph.HOUSEKEEPING_OUT:
            assert graph.subscribers_of(t) or t in graph.HOUSEKEEPING_IN, f"nobody reads {t.name}"


def test_check_graph_finds_a_dangling_input(monkeypatch):
    orphan = graph.Topic("orphan", "deckland/{vehicle}/orphan", messages.Health, graph.TELEMETRY, "test")
    bad = graph.Node("x", "m", "{vehicle}", (orphan,), (), None, "")
    monkeypatch.setattr(graph, "NODES", (*graph.NODES, bad))
    assert any("orphan" in p for p in graph.check_graph())


def test_topic_keys_schema_and_wildcards():
    assert graph.FSM_STATE.key_for(vehicle="hexa1") == "deckland/hexa1/fsm/state"
    assert graph.RTK_SOLUTION.key_for(rover=graph.ANY) == "deckland/*/rtk/solution"
    assert graph.HEALTH.pattern() == "deckland/*/health/*"
    with pytest.raises(TypeError, match="needs vehicle"):
        graph.FSM_STATE.key_for()
    with pytest.raises(ValueError, match="invalid key segment"):
        graph.FSM_STATE.key_for(vehicle="a/b")
    assert graph.schema_for_key("deckland/platform/rtk/solution") is messages.RtkSolution
    assert graph.schema_for_key("deckland/hexa1/params/fsm/set") is messages.ParamUpdate
    assert graph.schema_for_key("deckland/nope") is None


def test_control_topics_have_priority_over_telemetry_and_housekeeping():
    order = ["real_time", "interactive_high", "interactive_low", "data_high", "data", "data_low", "background"]

    def rank(t: graph.Topic) -> int:
        return order.index(t.qos.priority)

    for cmd in (graph.VELOCITY_COMMAND, graph.FSM_COMMAND, graph.AUTOPILOT_COMMAND, graph.PARAMS_SET):
        assert cmd.command
        assert rank(cmd) < rank(graph.SIM_TRUTH) < rank(graph.HEALTH)
        assert cmd is graph.VELOCITY_COMMAND or cmd.qos.congestion == "block"  # an order is never dropped
    assert rank(graph.DECK_STATE) < rank(graph.SIM_TRUTH)
    import zenoh

    opts = graph.VELOCITY_COMMAND.qos.publisher_options()
    assert opts["priority"] == zenoh.Priority.REAL_TIME and opts["express"] is True


def test_publisher_refuses_another_schema(zenoh_router):
    from deckland.shared.service import Service, ServiceContext
    from deckland.shared.zenoh_config import ZenohSettings

    svc = Service(ServiceContext(name="probe", scope="hexa1", vehicle="hexa1",
                                 zenoh=ZenohSettings(connect=[zenoh_router])))
    try:
        pub = svc.publisher(graph.FSM_COMMAND, vehicle="hexa1")
        wrong = messages.CommandResult(stamp_s=1.0, sample_time_s=1.0, id="x", command="land", accepted=True,
                                        service="fsm")
        with pytest.raises(TypeError, match="carries OperatorCommand"):
            pub.put(wrong)  # type: ignore[arg-type]
        with pytest.raises(TypeError):
            svc.put(graph.FSM_COMMAND, wrong, vehicle="hexa1")  # type: ignore[arg-type]
    finally:
        svc.close()


def test_node_modules_are_packaged_and_registered():
    from deckland.cli import SERVICES

    pkgs = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    for n in graph.NODES:
        assert SERVICES[n.name] == n.module
        assert n.module.rsplit(".", 1)[0] in pkgs, f"{n.module}'s package is missing from pyproject.toml"


def test_the_launcher_plan_is_the_graph():
    la = _launcher()
    plan = la.plan()
    want = graph.instances_for("sil")
    assert [c.name for c in plan] == [graph.label_of(i, la.target().values) for i in want]
    for c, inst in zip(plan, want, strict=True):
        base = graph.command_args(inst, la.target())
        assert c.args[4:4 + len(base)] == base  # python -m deckland run <base> <scenario options>
    headless = [c.name for c in _launcher("--headless", "--no-record").plan()]
    assert "groundstation" not in headless and "recorder" not in headless


def test_compose_is_generated_committed_valid_and_matches_the_launcher():
    committed = (REPO / "docker-compose.yml").read_text()
    assert committed == deploy_gen.compose_yaml(), "docker-compose.yml is stale: run `deckland graph compose`"
    services = deploy_gen.compose_services()
    la = _launcher()
    assert list(services) == [deploy_gen.service_name(c.name) for c in la.plan()]
    target = deploy_gen.compose_target()
    for inst in graph.instances_for("compose"):
        name = deploy_gen.service_name(graph.label_of(inst, target.values))
        base = graph.command_args(inst, target)
        assert services[name]["command"][:2 + len(base)] == ["deckland", "run", *base]
    assert services["groundstation"]["ports"] == ["127.0.0.1:8080:8080"]
    assert (REPO / "Dockerfile").is_file()
    exe = shutil.which("docker-compose")
    assert exe, "docker-compose (Debian package docker-compose) is needed to validate the file: make system-deps"
    r = subprocess.run([exe, "-f", str(REPO / "docker-compose.yml"), "config", "-q"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr


def test_compose_check_command_detects_a_stale_file(tmp_path):
    from deckland.cli import main

    f = tmp_path / "docker-compose.yml"
    assert main(["graph", "compose", "--out", str(f)]) == 0
    assert main(["graph", "compose", "--check", "--out", str(f)]) == 0
    f.write_text(f.read_text().replace("hexa1", "hexa2"))
    assert main(["graph", "compose", "--check", "--out", str(f)]) == 1


@pytest.mark.parametrize("placement", ["air", "ground"])
def test_systemd_units_are_generated_and_committed(placement):
    units = deploy_gen.systemd_units(placement)
    committed = {p.name: p.read_text() for p in (REPO / "deploy" / "systemd" / placement).glob("*.service")}
    assert committed == units, f"deploy/systemd/{placement} is stale: run `deckland graph units`"
    want = {f"deckland-{deploy_gen.service_name(graph.label_of(i, deploy_gen.field_target().values))}.service"
            for i in graph.instances_for("field") if i.placement == placement}
    assert set(units) == want
    total, budget = deploy_gen.memory_budget(placement)
    assert total <= budget
    for text in units.values():
        assert "Restart=always" in text and "User=deckland" in text and "WatchdogSec=" in text
        assert "Type=notify" in text
        exec_line = next(x for x in text.splitlines() if x.startswith("ExecStart="))
        assert "--connect" not in exec_line  # the field's endpoints (TLS) come from the config file
        if "run router" not in exec_line:
            router = "deckland-router.service" if placement == "ground" else "deckland-router-air.service"
            assert f"After=network-online.target {router}" in text and f"Requires={router}" in text


def test_readme_topic_table_is_current():
    text = (REPO / "README.md").read_text()
    assert deploy_gen.readme_with_table(text) == text, "README topic table stale: deckland graph topics --readme"


def test_lockstep_wiring_follows_the_graph():
    from deckland.envelope import load_profile
    from deckland.lockstep import Lockstep, validate_profile

    ls = Lockstep(validate_profile(load_profile("default")), wind_mps=0.0, wind_from_deg=0.0, sea_state=0, seed=1,
                  deck_radius_m=1.5, timeout_s=10.0)
    bus: LocalBus = ls.bus
    for name in ("fsm", "controller", "platform-estimator", "mavlink-gateway"):
        node = graph.NODE_BY_NAME[name]
        assert bus.subscriptions[name] == {t.name for t in node.inputs}, name
        assert bus.publications[name] == {t.name for t in node.outputs}, name
    assert bus.publications["rtk-relay"] == {t.name for t in graph.NODE_BY_NAME["rtk-relay"].outputs}


def test_local_bus_contract():
    bus = LocalBus()
    latest = bus.latest("a", graph.FSM_COMMAND, vehicle="v")
    box = bus.inbox("b", graph.FSM_COMMAND, vehicle="v")
    other = bus.latest("c", graph.FSM_COMMAND, vehicle="w")
    pub = bus.publisher("p", graph.FSM_COMMAND, vehicle="v")
    msg = messages.OperatorCommand(stamp_s=1.0, sample_time_s=1.0, id="1", command="land")
    pub.put(msg, 5.0)
    assert latest.get(5.5, 1.0) is msg and latest.get(7.0, 1.0) is None and latest.count == 1
    assert box.drain() == [msg] and box.drain() == []
    assert other.msg is None
    with pytest.raises(TypeError):
        pub.put(messages.Health(stamp_s=1.0, sample_time_s=1.0, service="x", scope="y", pid=1, uptime_s=0.0,
                                status="ok"), 5.0)


def test_adding_a_topic_is_one_declaration():
    """What DEVELOPERS.md promises: a Topic declared (and listed in TOPICS) is routable, recorded and documented."""
    t = graph.Topic("probe", "deckland/{vehicle}/probe", messages.Health, graph.TELEMETRY, "a probe")
    assert t.key_for(vehicle="hexa1") == "deckland/hexa1/probe" and t.matches("deckland/x/probe")
    assert msgspec.json.schema(t.schema)


def test_sil_refuses_a_bad_option_before_starting_anything():
    r = subprocess.run([sys.executable, "-m", "deckland", "sil", "--headless", "--free-ports", "--wind", "-50",
                        "--hover-height", "1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "wind_mps: -50.0 m/s refused" in r.stderr and "hover_height_m: 1.0 m refused" in r.stderr
    assert "started " not in r.stderr and "nothing started" in r.stderr


def test_run_check_validates_without_starting():
    from deckland.cli import check_service

    assert check_service("sim", ["--wind", "-1"]) is not None
    assert check_service("controller", ["--bogus"]) is not None
    assert check_service("fsm", ["--param", "deck_radius_m=1.0"]) is None
    r = subprocess.run([sys.executable, "-m", "deckland", "run", "sim", "--check"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "check passed" in r.stderr


def test_launcher_passes_hover_height_and_deck_radius():
    la = _launcher("--hover-height", "12", "--deck-radius", "1.0")
    args = {c.name: " ".join(c.args) for c in la.plan()}
    assert "hover_height_m=12.0" in args["fsm"] and "deck_radius_m=1.0" in args["fsm"]
    assert "deck_radius_m=1.0" in args["sim"]


def test_supervisor_restarts_with_backoff(tmp_path):
    la = _launcher("--headless", "--no-record")
    from deckland.sil import Child

    c = Child("probe", [sys.executable, "-c", "import sys; sys.exit(3)"], node="probe")
    la._spawn(c)
    la.children.append(c)
    c.proc.wait(10)
    assert la.supervise() == [] and c.exits == [3] and c.restart_at is not None
    c.restart_at = 0.0
    la.supervise()
    assert c.restarts == 1
    c.proc.wait(10)
    la.supervise()
    assert c.exits == [3, 3]
    la.args = argparse.Namespace(**{**vars(la.args), "restart": False})
    c.restart_at = None
    assert la.supervise() == [c]
    la.stop()


def test_ardupilot_variant_of_the_plan(tmp_path):
    """--autopilot ardupilot: ArduCopter SITL (an external program, from the graph) flies the sim's vehicle: the sim
    runs as its JSON physics backend (no MAVLink), the gateway talks to SITL's TCP port; the rest is unchanged."""
    from deckland.sil import ardupilot_defaults_beside, sitl_ports

    exe = tmp_path / "ardupilot" / "build" / "sitl" / "bin" / "arducopter"
    exe.parent.mkdir(parents=True)
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    parm = tmp_path / "ardupilot" / "Tools" / "autotest" / "default_params"
    parm.mkdir(parents=True)
    (parm / "copter.parm").write_text("FRAME_CLASS 1\n")
    (parm / "copter-hexa.parm").write_text("FRAME_CLASS 2\n")
    assert ardupilot_defaults_beside(exe) == [parm / "copter.parm", parm / "copter-hexa.parm"]
    builtin = _launcher("--headless", "--no-record")
    la = _launcher("--headless", "--no-record", "--autopilot", "ardupilot", "--ardupilot-sitl", str(exe),
                   "--log-dir", str(tmp_path / "logs"), "--land-after", "20")
    assert la.check() == []
    plan = {c.name: c for c in la.plan()}
    assert [c.name for c in builtin.plan()] == [n for n in plan if n != "ardupilot-sitl"]
    ports = sitl_ports(la.sitl_instance)
    sim = " ".join(plan["sim"].args)
    assert f"--physics json --json-port {ports['json']}" in sim and "--mavlink-port" not in sim
    assert "--route straight" in sim, "a scripted run launches from a ship on a steady course"
    assert "ekf_position_ok_after_s" not in sim, "SITL's own EKF decides when it can arm"
    for flags, want in ((("--sitl-boot",), True), ((), False)):
        sim_b = next(c for c in _launcher("--headless", "--land-after", "20", *flags).plan() if c.node == "sim")
        assert ("ekf_position_ok_after_s=44.0" in " ".join(sim_b.args)) is want, "--sitl-boot: boots like SITL"
    sitl = plan["ardupilot-sitl"]
    assert sitl.args[0] == str(exe) and not sitl.required and sitl.cwd == str(tmp_path / "logs" / "ardupilot-sitl")
    a = sitl.args
    assert a[a.index("--model") + 1] == "JSON:127.0.0.1" and a[a.index("--speedup") + 1] == "1"
    assert f"-I{la.sitl_instance}" in a and a[a.index("--sim-port-out") + 1] == str(ports["json"])
    lat, lon, alt, hdg = (float(x) for x in a[a.index("--home") + 1].split(","))
    snap = la._sim_world_at_start().snapshot()
    assert (lat, lon) == (pytest.approx(snap.vehicle_lat_deg, abs=1e-7), pytest.approx(snap.vehicle_lon_deg, abs=1e-7))
    assert alt == pytest.approx(snap.vehicle_alt_amsl_m, abs=1e-3) and hdg == pytest.approx(snap.heading_deg, abs=0.1)
    defaults = a[a.index("--defaults") + 1].split(",")
    assert defaults == [str(parm / "copter.parm"), str(parm / "copter-hexa.parm"), str(la.sitl_param_file())]
    la.write_sitl_params()
    text = la.sitl_param_file().read_text()
    for line in ("FRAME_CLASS 2", "FRAME_TYPE 1", "GUID_TIMEOUT 1", "SYSID_MYGCS 1", "FS_GCS_ENABLE 5"):
        assert line + "\n" in text
    from deckland.services.gateway.ap_params import Limits, check

    vals = dict(line.split() for line in text.splitlines() if not line.startswith("#"))
    assert check({k: float(v) for k, v in vals.items()}, Limits()) == [], "the gateway accepts what SITL gets"
    assert f"--autopilot tcp:127.0.0.1:{ports['mavlink']}" in " ".join(plan["mavlink-gateway"].args)
    missing = _launcher("--headless", "--autopilot", "ardupilot", "--ardupilot-sitl", str(tmp_path / "nope"))
    assert "not an executable file" in missing.check()[0]
    assert graph.check_graph() == []
    assert "ardupilot-sitl" not in [i.node for i in graph.instances_for("compose")]
