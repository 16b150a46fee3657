"""The secured link, tested as two computers: two network namespaces joined by a veth pair (tests/netns.py).

ground namespace: the ground router (loopback for its services, TLS on the link address);
air namespace: the airborne router (loopback only; it connects out to the ground over TLS), the FSM, and a trusted
observer on the airborne loopback that reports what the FSM answered and its parameters.

Proves: a peer with a certificate from another CA cannot connect; a connected peer without a commanding identity
(a certificate from our CA with another name, or the airborne computer's own) cannot command or retune the FSM, and
the ground router logs and counts it; an operator's certificate and the ground computer's own services can.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import netns
import pytest

pytestmark = [pytest.mark.process]

HERE = Path(__file__).resolve().parent
PY = sys.executable
V = "hexa1"

_reason = netns.available()
if _reason:
    pytestmark.append(pytest.mark.skip(reason=_reason))


def _computer(path: Path, *, listen: list[str], connect: list[str], certs: Path, name: str) -> Path:
    """One config file per computer, as deploy/config: the services on the local router, the router's own table."""
    path.write_text("\n".join([
        f'vehicle = "{V}"', "[zenoh]", 'mode = "peer"', 'connect = ["tcp/127.0.0.1:7447"]', "multicast = false",
        "[zenoh.router]", f"listen = {json.dumps(listen)}", f"connect = {json.dumps(connect)}",
        "[zenoh.router.tls]", f'root_ca_certificate = "{certs / "ca.pem"}"',
        f'certificate = "{certs / (name + ".pem")}"', f'private_key = "{certs / (name + ".key")}"',
        "[zenoh.router.access_control]", f'file = "{certs / "acl.json5"}"']) + "\n")
    return path


def _computers(tmp: Path, certs: Path, ground_listen: str, air_connect: str) -> tuple[Path, Path]:
    """The ground and the airborne computer's config files: each router on loopback for its services; the ground's
    listening on the link at ``ground_listen``, the air's connecting to it at ``air_connect``."""
    g_cfg = _computer(tmp / "ground.toml", listen=["tcp/127.0.0.1:7447", ground_listen], connect=[], certs=certs,
                      name="ground")
    a_cfg = _computer(tmp / "air.toml", listen=["tcp/127.0.0.1:7447"], connect=[air_connect], certs=certs,
                      name="hexa1-air")
    return g_cfg, a_cfg


def _json_lines(text: str) -> list[dict]:
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("{"):
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                pass
    return out


def _wait(pred, timeout_s: float, what: str, procs: list[netns.Proc] = ()):  # type: ignore[assignment]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        for p in procs:
            if not p.alive():
                pytest.fail(f"{p.name} exited ({p.popen.returncode}) while waiting for {what}:\n{p.output()[-3000:]}")
        time.sleep(0.1)
    pytest.fail(f"timed out waiting for {what}")


@pytest.fixture
def link(tmp_path: Path):
    with netns.Link(log_dir=tmp_path / "logs") as lk:
        yield lk


@pytest.fixture
def secured(link: netns.Link, tmp_path: Path):
    """Certificates, both routers, the airborne FSM and the airborne observer, all up and linked."""
    from deckland.deploy import Authority, Identity, make_certs, write_identity

    certs = tmp_path / "certs"
    make_certs(certs, [Identity("hexa1-air", "air")], [Identity("ground", "ground", [link.ground_ip])],
               [Identity("alice", "operator")], V)
    ca = Authority.load(certs / "ca.pem", certs / "ca.key")
    write_identity(certs, ca, Identity("visitor", "operator"))  # our CA, but not in the ACL
    other = tmp_path / "other"
    other.mkdir()
    foreign = Authority.create("another CA")
    write_identity(other, foreign, Identity("alice", "operator"))  # the right name from the wrong CA
    (other / "ca.pem").write_bytes((certs / "ca.pem").read_bytes())

    g_ep = f"tls/{link.ground_ip}:7447"
    g_cfg, a_cfg = _computers(tmp_path, certs, g_ep, g_ep)
    run = [PY, "-m", "deckland", "run"]
    ground_router = link.start("ground", [*run, "router", "--config", str(g_cfg)], "router")
    air_router = link.start("air", [*run, "router", "--config", str(a_cfg), "--scope", "air"], "router")
    for r in (ground_router, air_router):
        _wait(lambda r=r: "running at" in r.output(), 20, f"the {r.ns} router", [ground_router, air_router])
    fsm = link.start("air", [*run, "fsm", "--config", str(a_cfg)], "fsm")
    observer = link.start("air", [PY, str(HERE / "netns_client.py"), "observe", "--connect", "tcp/127.0.0.1:7447"],
                          "observer")
    procs = [ground_router, air_router, fsm, observer]
    # the observer on the airborne loopback hears the ground router's heartbeat: the TLS link is up
    _wait(lambda: any(e["kind"] == "health" for e in _json_lines(observer.output())), 30, "the TLS link", procs)
    _wait(lambda: any(e["kind"] == "params" for e in _json_lines(observer.output())), 20, "the FSM", procs)
    return {"link": link, "certs": certs, "other": other, "ground_router": ground_router, "observer": observer,
            "fsm": fsm, "procs": procs, "g_ep": g_ep}


def _client(s: dict, side: str, who: str, connect: str, certs: Path | None, name: str, *extra: str) -> dict:
    link: netns.Link = s["link"]
    argv = [PY, str(HERE / "netns_client.py"), "send", "--who", who, "--connect", connect, "--connect-timeout", "4"]
    if certs is not None:
        argv += ["--tls-ca", str(certs / "ca.pem"), "--tls-cert", str(certs / f"{name}.pem"),
                 "--tls-key", str(certs / f"{name}.key")]
    p = link.start(side, [*argv, *extra], f"client-{who}")
    try:
        p.popen.wait(30)
    finally:
        link.stop(p)
    lines = _json_lines(p.output())
    assert lines, f"client {who} printed nothing:\n{p.output()[-2000:]}"
    return lines[-1]


def _seen(s: dict) -> list[dict]:
    return _json_lines(s["observer"].output())


def _counter(s: dict, name: str) -> int:
    """The ground router's Health counter, as the airborne observer last heard it."""
    return max([e["counters"].get(name, 0) for e in _seen(s) if e["kind"] == "health"] or [0])


def _hover(s: dict) -> float:
    states = [e for e in _seen(s) if e["kind"] == "params"]
    return states[-1]["values"]["hover_height_m"]


def test_air_listens_on_loopback_only(secured):
    """Nothing on the airborne computer answers on the link address: the air router connects out."""
    link: netns.Link = secured["link"]
    p = link.start("ground", [PY, "-c", (
        "import socket,sys\n"
        "s=socket.socket(); s.settimeout(2)\n"
        f"sys.exit(0 if s.connect_ex(('{link.air_ip}', 7447)) != 0 else 1)\n")], "probe")
    assert p.popen.wait(10) == 0, "something listens on the airborne link address"


def test_foreign_ca_cannot_connect(secured):
    out = _client(secured, "air", "foreign", secured["g_ep"], secured["other"], "alice", "--command", "land",
                  "--param", "hover_height_m=25")
    assert not out["connected"], out
    time.sleep(1.0)
    assert not [e for e in _seen(secured) if e.get("id", "").startswith("foreign")]
    assert _hover(secured) == 15.0


def test_plain_tcp_cannot_connect(secured):
    out = _client(secured, "air", "plain", f"tcp/{secured['link'].ground_ip}:7447", None, "", "--command", "land")
    assert not out["connected"], out


@pytest.mark.parametrize("name", ["visitor", "hexa1-air"])
def test_connected_non_commander_cannot_command(secured, name):
    """Our CA, connected, but not a commanding identity: land, abort and a parameter change never reach the FSM."""
    who = f"intruder-{name}"
    out = _client(secured, "air", who, secured["g_ep"], secured["certs"], name, "--command", "land",
                  "--command", "abort", "--param", "hover_height_m=25")
    assert out["connected"], out
    time.sleep(1.5)
    assert not [e for e in _seen(secured) if e.get("id", "").startswith(who)], "the FSM heard the intruder"
    assert _hover(secured) == 15.0
    gr = secured["ground_router"]
    if name == "visitor":  # no ACL subject: zenoh drops all it sends, and says so once (logged and counted)
        _wait(lambda: "matches no ACL subject" in gr.output(), 10, "the ground router's log line")
        _wait(lambda: _counter(secured, "acl_unknown_peer") >= 1, 10, "acl_unknown_peer in the router's Health")
    else:  # the airborne identity: each refused write is logged (once per key and 5 s) and counted
        _wait(lambda: "access control refused a put on deckland/hexa1/fsm/command" in gr.output(), 10,
              "the ground router's refusal log line")
        _wait(lambda: "access control refused a put on deckland/hexa1/params/fsm/set" in gr.output(), 10,
              "the ground router's refusal log line (parameters)")
        _wait(lambda: _counter(secured, "acl_denied") >= 3, 10, "acl_denied >= 3 in the router's Health")
        time.sleep(1.5)
        assert _counter(secured, "acl_denied") == 3  # exactly the three writes


def test_operator_and_ground_services_can_command(secured):
    out = _client(secured, "air", "alice", secured["g_ep"], secured["certs"], "alice", "--command", "land",
                  "--param", "hover_height_m=20")
    assert out["connected"], out
    _wait(lambda: {e["id"] for e in _seen(secured) if e["kind"] in ("command_result", "param_result")}
          >= set(out["sent"]), 10, "the FSM's answers to the operator")
    assert [e for e in _seen(secured) if e.get("id") == out["sent"][1]][0]["accepted"]
    _wait(lambda: _hover(secured) == 20.0, 10, "the new hover height")
    # the ground computer's own services (the ground station there) on its loopback
    out = _client(secured, "ground", "groundstation", "tcp/127.0.0.1:7447", None, "", "--command", "abort",
                  "--param", "hover_height_m=18")
    assert out["connected"], out
    _wait(lambda: {e["id"] for e in _seen(secured) if e["kind"] in ("command_result", "param_result")}
          >= set(out["sent"]), 10, "the FSM's answers to the ground station")
    _wait(lambda: _hover(secured) == 18.0, 10, "the new hover height")


