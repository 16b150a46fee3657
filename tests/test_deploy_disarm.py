"""force_disarm at altitude, across the secured link (two namespaces, tests/netns.py): the emergency kill needs the
ground station's identity and the operator's confirmation.

ground: router (TLS), the simulator; air: router, mavlink-gateway (the sim's MAVLink on the world veth pair). The
ground computer's loopback (the ground station's place) flies the vehicle to 12 m with autopilot commands, then:
- a certificate from our CA whose name is in no ACL list, on the link, sends a force_disarm that claims to be the
  ground station's, confirmation included: the ground router drops it (counted: ``acl_unknown_peer``), the gateway
  never hears it, the vehicle flies on;
- an operator's certificate (a commanding identity: its commands reach the vehicle) sends force_disarm without the
  confirmation: the gateway refuses it and counts it (``force_disarm_refused``);
- the airborne identity itself (``hexa1-air``: a vehicle, not a commander) on the link: refused by the ground router;
- the ground station (source ``groundstation``) with the operator's confirmation: accepted, the motors stop.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import netns
import pytest
from test_deploy_link import _computers, _json_lines, _wait

pytestmark = [pytest.mark.process]

HERE = Path(__file__).resolve().parent
PY = sys.executable
V = "hexa1"
MAV = 5760

_reason = netns.available()
if _reason:
    pytestmark.append(pytest.mark.skip(reason=_reason))


def test_force_disarm_at_altitude(tmp_path: Path):
    from deckland.deploy import Authority, Identity, make_certs, write_identity
    from deckland.sil import vehicle_param_args

    with netns.Link(log_dir=tmp_path / "logs", world=True) as link:
        certs = tmp_path / "certs"
        make_certs(certs, [Identity("hexa1-air", "air")], [Identity("ground", "ground", [link.ground_ip])],
                   [Identity("alice", "operator")], V)
        write_identity(certs, Authority.load(certs / "ca.pem", certs / "ca.key"), Identity("visitor", "operator"))
        g_ep = f"tls/{link.ground_ip}:7447"
        g_cfg, a_cfg = _computers(tmp_path, certs, g_ep, g_ep)
        run = [PY, "-m", "deckland", "run"]
        w = link.world_addr["ground"]
        routers = [link.start("ground", [*run, "router", "--config", str(g_cfg)], "router"),
                   link.start("air", [*run, "router", "--config", str(a_cfg), "--scope", "air"], "router")]
        for r in routers:
            _wait(lambda r=r: "running at" in r.output(), 20, f"the {r.ns} router", routers)
        procs = [*routers,
                 link.start("ground", [*run, "sim", "--config", str(g_cfg), "--vehicle", V, "--host", w,
                                       "--mavlink-port", str(MAV), "--seed", "1", "--param", "gusts=false",
                                       *vehicle_param_args()], "sim")]
        time.sleep(1.0)
        procs.append(link.start("air", [*run, "mavlink-gateway", "--config", str(a_cfg), "--vehicle", V,
                                        "--autopilot", f"tcp:{w}:{MAV}"], "mavlink-gateway"))
        client = [PY, str(HERE / "netns_autopilot.py")]
        watch = link.start("ground", [*client, "watch"], "watch")
        procs.append(watch)
        fly = link.start("ground", [*client, "fly", "--altitude", "12"], "fly")
        _wait(lambda: any(e["kind"] == "flying" for e in _json_lines(fly.output())) or not fly.alive(), 150,
              "the vehicle at 12 m", procs)
        assert any(e["kind"] == "flying" for e in _json_lines(fly.output())), fly.output()[-3000:]

        def status() -> dict:
            return [e for e in _json_lines(watch.output()) if e["kind"] == "status"][-1]

        def send(side: str, name: str, *extra: str, cert: str | None = None) -> dict:
            argv = [*client, "send", *extra]
            if cert is not None:
                argv += ["--connect", g_ep, "--tls-ca", str(certs / "ca.pem"), "--tls-cert",
                         str(certs / f"{cert}.pem"), "--tls-key", str(certs / f"{cert}.key")]
            p = link.start(side, argv, name)
            p.popen.wait(30)
            lines = [e for e in _json_lines(p.output()) if e["kind"] == "result"]
            assert lines, p.output()[-2000:]
            return lines[-1]

        # an identity in no ACL list, on the link, pretending to be the ground station with a confirmation
        out = send("air", "visitor", "--source", "groundstation", "--confirm", cert="visitor")
        assert not out["answered"], out
        # the airborne identity on the link: a vehicle may not command
        out = send("air", "air-identity", "--source", "groundstation", "--confirm", cert="hexa1-air")
        assert not out["answered"], out
        time.sleep(1.0)
        assert status()["armed"] and status()["alt_m"] > 10.0, status()
        assert (status()["refused"] or 0) == 0
        # an operator's certificate (commands reach the vehicle), no confirmation: the gateway refuses and counts
        out = send("air", "operator", "--source", "alice", cert="alice")
        assert out["answered"] and not out["accepted"] and "force_disarm" in out["reason"], out
        out = send("ground", "unconfirmed", "--source", "groundstation")
        assert out["answered"] and not out["accepted"] and "confirmation" in out["reason"], out
        _wait(lambda: (status()["refused"] or 0) >= 2, 5, "force_disarm_refused in the gateway's Health")
        assert status()["armed"] and status()["alt_m"] > 10.0, status()
        # the ground station, with the operator's confirmation: the motors stop
        out = send("ground", "groundstation", "--source", "groundstation", "--confirm")
        assert out["answered"] and out["accepted"], out
        _wait(lambda: not status()["armed"], 5, "the vehicle disarmed")
        assert status()["refused"] == 2
        gr = routers[0].output()
        assert "matches no ACL subject" in gr and "access control refused a put on deckland/hexa1/autopilot/command" \
            in gr, gr[-3000:]
