"""The whole system across the link in two namespaces (tests/netns.py), for the flight tests of test_deploy_*.

ground: router (TLS on the link), the simulator standing in for the world, rtk-relay for the platform, recorder;
air: router (connects to the ground over TLS, or through tests/netns_proxy.py), rtk-relay for the vehicle,
platform-estimator, fsm, controller, mavlink-gateway, and optionally the airborne recorder. The simulator's MAVLink
and vehicle GNSS reach the air side over a second veth pair that the faults never touch (in the field they are wires
on the airborne computer). The emulated autopilot is configured as deckland's vehicles are (GUID_TIMEOUT 1 s: the
gateway refuses a takeoff otherwise).
"""

from __future__ import annotations

import sys
import time
import tomllib
from pathlib import Path

import netns
from test_deploy_link import _computers, _wait

HERE = Path(__file__).resolve().parent
PY = sys.executable
V = "hexa1"
MAV, GNSS_V, GNSS_P = 5760, 52001, 52002  # private namespaces: nothing else listens there
PROXY_PORT = 7448
#: the routers' zenoh batch size as shipped (README, "The link at 1 Mbit/s"; the socket buffers are the sysctl file
#: that tests/netns.py applies in both namespaces)
BATCH = tomllib.loads((HERE.parent / "deploy" / "config" / "air.toml").read_text())["zenoh"]["router"]["tx_batch_size"]


def start(link: netns.Link, tmp: Path, *, proxy: bool = False, record_air: bool = False, fault_s: float = 8.0,
          operators: tuple[str, ...] = ()) -> dict:
    """The link settings are the shipped ones: deploy/config's batch size on the routers, deploy/sysctl's socket
    buffers in both namespaces (tests/netns.py)."""
    from deckland.deploy import Identity, make_certs
    from deckland.sil import _sim_origin, vehicle_param_args

    certs = tmp / "certs"
    make_certs(certs, [Identity("hexa1-air", "air")], [Identity("ground", "ground", [link.ground_ip])],
               [Identity(o, "operator") for o in operators], V)
    g_ep = f"tls/{link.ground_ip}:7447"
    # through the proxy: the same address (the ground certificate names it), another port
    a_ep = f"tls/{link.ground_ip}:{PROXY_PORT}" if proxy else g_ep
    g_cfg, a_cfg = _computers(tmp, certs, g_ep, a_ep)
    for cfg in (g_cfg, a_cfg):
        cfg.write_text(cfg.read_text().replace("[zenoh.router]\n", f"[zenoh.router]\ntx_batch_size = {BATCH}\n"))
    origin = _sim_origin()
    w = link.world_addr["ground"]
    run = [PY, "-m", "deckland", "run"]
    cg, ca = ["--config", str(g_cfg), "--vehicle", V], ["--config", str(a_cfg), "--vehicle", V]
    out: dict = {"link": link, "tmp": tmp, "certs": certs, "g_ep": g_ep, "g_cfg": g_cfg, "a_cfg": a_cfg}
    procs = []
    if proxy:
        out["proxy"] = link.start("ground", [PY, str(HERE / "netns_proxy.py"), "--listen",
                                             f"{link.ground_ip}:{PROXY_PORT}", "--target", f"{link.ground_ip}:7447",
                                             "--fault-s", str(fault_s)], "proxy")
        procs.append(out["proxy"])
    routers = [link.start("ground", [*run, "router", "--config", str(g_cfg)], "router"),
               link.start("air", [*run, "router", "--config", str(a_cfg), "--scope", "air"], "router")]
    for r in routers:
        _wait(lambda r=r: "running at" in r.output(), 20, f"the {r.ns} router", routers)
    procs += [*routers,
              link.start("ground", [*run, "sim", *cg, "--host", w, "--mavlink-port", str(MAV), "--gnss-vehicle-port",
                                    str(GNSS_V), "--gnss-platform-port", str(GNSS_P), "--seed", "1",
                                    "--param", "gusts=false", *vehicle_param_args()], "sim")]
    time.sleep(1.0)
    procs += [
        link.start("ground", [*run, "rtk-relay", *cg, "--rover", "platform", "--format", "llh", "--source",
                              f"tcpcli://{w}:{GNSS_P}", "--origin", origin], "rtk-relay-platform"),
        link.start("ground", [*run, "recorder", *cg, "--output-dir", str(tmp / "mcap-ground")], "recorder"),
        link.start("air", [*run, "rtk-relay", *ca, "--rover", V, "--format", "llh", "--source",
                           f"tcpcli://{w}:{GNSS_V}", "--origin", origin], "rtk-relay-vehicle"),
        link.start("air", [*run, "platform-estimator", *ca], "platform-estimator"),
        link.start("air", [*run, "controller", *ca], "controller"),
        link.start("air", [*run, "fsm", *ca], "fsm"),
        link.start("air", [*run, "mavlink-gateway", *ca, "--autopilot", f"tcp:{w}:{MAV}"], "mavlink-gateway"),
    ]
    if record_air:
        out["air_recorder"] = link.start("air", [*run, "recorder", *ca, "--scope", "air", "--output-dir",
                                                 str(tmp / "mcap-air")], "recorder")
        procs.append(out["air_recorder"])
    out["procs"] = procs
    return out


#: what the vehicle may still sink after the link goes, at the DESCENT rate (1 m/s) while braking
MAX_SINK_M = 3.5


def assert_held_then_landed_on_a_new_command(report: dict, ev: list[dict], first: list[float], later: list[float],
                                             at_fault_m: float, t_fault: float) -> None:
    """The link fault's verdict: the vehicle sank at most MAX_SINK_M while braking (``first``), then no lower
    (``later``), the FSM went FAILSAFE on the stale deck, and it landed only after a second, fresh land command."""
    assert first and later, report
    assert min(later) >= min(first) - 0.1, (at_fault_m, min(first), min(later), report)
    assert min(first) > at_fault_m - MAX_SINK_M, (at_fault_m, min(first), report)
    failsafe = [e for e in ev if e["kind"] == "state" and e["t"] > t_fault and e["state"] == "FAILSAFE"]
    assert failsafe and "deck" in failsafe[0]["reason"], report
    lands = [e["t"] for e in ev if e["kind"] == "land"]
    contacts = [e for e in ev if e["kind"] == "contact"]
    assert len(lands) >= 2, f"the landing resumed without a fresh land command: {report}"
    assert contacts and contacts[0]["t"] > lands[1], report
    assert ev[-1]["outcome"] == "landed", report
