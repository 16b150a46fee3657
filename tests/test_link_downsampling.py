"""The radio link's telemetry rates (``Topic.link_hz``): two real zenoh routers joined over mutual TLS on loopback,
as the airborne and the ground computer are over the radio. A topic with a ``link_hz`` reaches the ground at most
that often; on its own computer, and for every other topic, every sample arrives."""

from __future__ import annotations

import threading
import time
from collections import Counter
from pathlib import Path

import pytest
from conftest import free_port, wait_for
from deckland.shared import graph
from deckland.shared.zenoh_config import TlsSettings, ZenohSettings, build_config

from deckland.deploy import Identity, make_certs

zenoh = pytest.importorskip("zenoh")
pytest.importorskip("cryptography.x509")

RATE_HZ, DURATION_S = 50.0, 3.0


def _router(certs: Path, name: str, listen: list[str], connect: list[str]):
    tls = TlsSettings(str(certs / "ca.pem"), str(certs / f"{name}.pem"), str(certs / f"{name}.key"))
    return zenoh.open(build_config(ZenohSettings(mode="router", listen=listen, connect=connect, tls=tls)))


def _peer(ep: str):
    return zenoh.open(build_config(ZenohSettings(connect=[ep])))


def test_router_config_carries_the_graphs_link_rates():
    conf = build_config(ZenohSettings(mode="router", listen=["tcp/127.0.0.1:0"]))
    import json

    ds = json.loads(conf.get_json("downsampling"))
    rules = {r["key_expr"]: r["freq"] for item in ds for r in item["rules"]}
    assert rules == {t.pattern(): t.link_hz for t in graph.TOPICS if t.link_hz}
    assert graph.AUTOPILOT_ODOMETRY.pattern() in rules and graph.RTK_SOLUTION.pattern() not in rules
    assert all(item["flows"] == ["egress"] and set(item["link_protocols"]) == {"tls", "quic"} for item in ds)
    # the services' own sessions are not routers: they carry every sample to their router
    assert json.loads(build_config(ZenohSettings(connect=["tcp/127.0.0.1:7447"])).get_json("downsampling")) == []


def test_telemetry_crosses_the_tls_link_at_its_link_rate_control_at_full_rate(tmp_path: Path):
    certs = tmp_path / "certs"
    make_certs(certs, [Identity("hexa1-air", "air")], [Identity("ground", "ground", ["127.0.0.1"])], [], "hexa1")
    tls_port, g_port, a_port = free_port(), free_port(), free_port()
    g_lo, a_lo = f"tcp/127.0.0.1:{g_port}", f"tcp/127.0.0.1:{a_port}"
    sessions = []
    try:
        sessions.append(_router(certs, "ground", [g_lo, f"tls/127.0.0.1:{tls_port}"], []))
        sessions.append(_router(certs, "hexa1-air", [a_lo], [f"tls/127.0.0.1:{tls_port}"]))
        ground, air, pub = _peer(g_lo), _peer(a_lo), _peer(a_lo)
        sessions += [ground, air, pub]
        odom = graph.AUTOPILOT_ODOMETRY.key_for(vehicle="hexa1")
        rtk = graph.RTK_SOLUTION.key_for(rover="hexa1")
        got: Counter[tuple[str, str]] = Counter()
        lock = threading.Lock()

        def count(side: str):
            def cb(sample) -> None:
                with lock:
                    got[(side, str(sample.key_expr))] += 1
            return cb

        subs = [s.declare_subscriber("deckland/**", count(side)) for side, s in (("ground", ground), ("air", air))]
        # the routers have met and the ground's subscription has reached the airborne side
        wait_for(lambda: (pub.put(rtk, b"{}"), got[("ground", rtk)] > 0)[1], 20.0, what="the TLS link")
        time.sleep(0.5)
        got.clear()
        n = int(RATE_HZ * DURATION_S)
        for _ in range(n):
            pub.put(odom, b"{}")
            pub.put(rtk, b"{}")
            time.sleep(1.0 / RATE_HZ)
        time.sleep(1.0)
        assert got[("air", odom)] == n and got[("air", rtk)] == n, got  # the airborne computer keeps every sample
        assert got[("ground", rtk)] == n, got  # control state is never thinned
        assert graph.AUTOPILOT_ODOMETRY.link_hz is not None
        limit = graph.AUTOPILOT_ODOMETRY.link_hz * (DURATION_S + 0.5)
        assert 0.5 * limit / 1.5 <= got[("ground", odom)] <= limit, got
        del subs
    finally:
        for s in reversed(sessions):
            s.close()
