"""MAVLink identity of the autopilot link: the autopilot's system/component id is configured, never learned, and
(optionally) every frame is MAVLink 2 signed.

Over real sockets with pymavlink peers: the link alone over UDP (exact counters: other system, unsigned, wrong
key, replayed timestamp), the gateway process against the scripted ArduCopter of test_gateway_mavlink with a
spoofer injecting frames into the same TCP stream (unsigned, then signed), and the link against the simulator's
MAVLink server with a key.
"""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import pytest
from conftest import free_port, wait_for
from deckland.services.gateway.link import (
    MavlinkLink,
    attach_signing,
    load_signing_key,
    new_signing,
    signing_timestamp,
)
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_gateway_mavlink import VEHICLE, Bus, FakeArduCopter

GUIDED, LOITER = 4, 5
KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(101, 133))


def _mav(sysid: int, compid: int, key: bytes | None = None) -> mavlink2.MAVLink:
    m = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        attach_signing(m, new_signing(key))
    return m


def _ap_heartbeat(mav, custom_mode: int = GUIDED, armed: bool = True) -> bytes:
    return mavlink2.MAVLink_heartbeat_message(13, 3, 217 if armed else 89, custom_mode, 4, 3).pack(mav)


# ---------------------------------------------------------------------------------------------- key files

def test_signing_key_file_formats(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    hexf = tmp_path / "hex.key"
    hexf.write_text(KEY.hex() + "\n")
    assert load_signing_key(raw) == KEY == load_signing_key(hexf)
    bad = tmp_path / "bad.key"
    bad.write_text("secret passphrase")
    with pytest.raises(ValueError) as ei:
        load_signing_key(bad)
    assert "secret" not in str(ei.value)  # never the content
    with pytest.raises(ValueError):
        load_signing_key(tmp_path / "missing.key")


# ---------------------------------------------------------------------------------------------- the link alone

class _Sink:
    def __init__(self) -> None:
        self.msgs: list = []
        self.lock = threading.Lock()

    def on_message(self, m, _t) -> None:
        with self.lock:
            self.msgs.append(m)

    def heartbeats(self) -> list:
        with self.lock:
            return [m for m in self.msgs if m.get_type() == "HEARTBEAT"]


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def udp_link(request):
    """A MavlinkLink listening on UDP (key from the test's ``key`` marker arg) and a peer socket."""
    key = getattr(request, "param", None)
    port = _udp_port()
    sink = _Sink()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", on_message=sink.on_message, signing_key=key)
    link.start()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.settimeout(3.0)
    wait_for(lambda: link.connected, 3, what="udp link up")

    def send(data: bytes) -> None:
        peer.sendto(data, ("127.0.0.1", port))
    try:
        yield link, sink, send, peer
    finally:
        link.stop()
        peer.close()


def test_frames_from_other_ids_are_dropped_and_counted(udp_link):
    link, sink, send, _ = udp_link
    ap, spoof_sys, spoof_comp = _mav(1, 1), _mav(2, 1), _mav(1, 2)
    for _ in range(5):
        send(_ap_heartbeat(spoof_sys))
        send(_ap_heartbeat(spoof_comp))
    send(_ap_heartbeat(ap, LOITER))
    wait_for(lambda: sink.heartbeats(), 3, what="the autopilot's HEARTBEAT")
    time.sleep(0.2)
    assert [(m.get_srcSystem(), m.get_srcComponent(), m.custom_mode) for m in sink.msgs] == [(1, 1, LOITER)]
    assert link.counters["rx_other_system"] == 10


@pytest.mark.parametrize("udp_link", [KEY], indirect=True)
def test_signed_link_rejects_unsigned_wrong_key_and_replayed_frames(udp_link):
    link, sink, send, peer = udp_link
    ap = _mav(1, 1, KEY)
    good = _ap_heartbeat(ap, LOITER)
    assert good[2] & 0x01  # signed
    send(good)
    wait_for(lambda: len(sink.heartbeats()) == 1, 3, what="a correctly signed HEARTBEAT")
    send(good)  # replayed: same timestamp
    send(_ap_heartbeat(_mav(1, 1), GUIDED))  # unsigned, as the autopilot
    send(_ap_heartbeat(_mav(1, 1, WRONG_KEY), GUIDED))  # signed with another key
    old = _mav(1, 1, KEY)
    old.signing.timestamp = signing_timestamp(time.time() - 3600)  # older than the stream: replay of a recording
    send(_ap_heartbeat(old, GUIDED))
    future = _mav(1, 1, WRONG_KEY)
    future.signing.timestamp = signing_timestamp(time.time() + 86400)  # forged, from the future
    send(_ap_heartbeat(future, GUIDED))
    send(_ap_heartbeat(ap, LOITER))  # the next genuine one still passes (the forgery did not move the stream)
    wait_for(lambda: len(sink.heartbeats()) == 2, 3, what="the next signed HEARTBEAT")
    time.sleep(0.2)
    assert [m.custom_mode for m in sink.heartbeats()] == [LOITER, LOITER]
    assert link.counters["rx_unsigned_rejected"] == 1
    assert link.counters["rx_bad_signature"] == 4  # replay, wrong key, old timestamp, forged future timestamp
    assert link.counters["bad_data"] == 0
    # what we send is signed with the key, and a peer holding it accepts it
    assert link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    rx = _mav(2, 2, KEY)
    rx.robust_parsing = True
    got = [m for m in rx.parse_buffer(peer.recv(1024)) or []]
    assert [m.get_type() for m in got] == ["HEARTBEAT"] and rx.signing.goodsig_count == 1


# ---------------------------------------------------------------------------------------------- the gateway process

class ScriptedArduCopter(FakeArduCopter):
    """test_gateway_mavlink's fake ArduCopter, optionally signing (and accepting only signed frames), that can go
    silent, and keeps the bytes of the HEARTBEATs it sent (for replays)."""

    def __init__(self, port: int, key: bytes | None = None) -> None:
        self.key = key
        self.silent = False
        self.sent_heartbeats: list[bytes] = []
        self._rx_signing = new_signing(key) if key is not None else None
        self._parser_obj = None
        super().__init__(port)
        if key is not None:
            attach_signing(self.mav, new_signing(key))

    @property  # the base class creates a parser per connection: give it our signing state
    def parser(self):
        return self._parser_obj

    @parser.setter
    def parser(self, p) -> None:
        if p is not None and self._rx_signing is not None:
            attach_signing(p, self._rx_signing)
        self._parser_obj = p

    def _send(self, msg) -> None:
        with self.lock:
            if self.conn is None:
                return
            buf = msg.pack(self.mav)
            if msg.get_type() == "HEARTBEAT":
                self.sent_heartbeats.append(buf)
            try:
                self.conn.sendall(buf)
            except OSError:
                self.conn = None

    def _periodic(self, now: float, dt: float, tick: int) -> None:
        if not self.silent:
            super()._periodic(now, dt, tick)


def _start_gateway(procs, zenoh_router, zsession, fake, tmp_path: Path, *params: str):
    logf = (tmp_path / "gateway.log").open("w")
    args = ["run", "mavlink-gateway", "--autopilot", f"tcp:127.0.0.1:{fake.port}", "--vehicle", VEHICLE,
            "--connect", zenoh_router, "--param", "hold_duration_s=1.0"]
    for p in params:
        args += ["--param", p]
    procs.deckland(*args, stdout=logf)
    bus = Bus(zsession)
    return bus, logf


def _spoof(fake, frames, duration_s: float, period_s: float = 0.1) -> None:
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        for f in frames():
            fake.inject(f)
        time.sleep(period_s)


@pytest.fixture
def scripted(request):
    f = ScriptedArduCopter(free_port(), key=getattr(request, "param", None))
    try:
        yield f
    finally:
        f.stop()


@pytest.mark.process
def test_another_system_never_takes_over_even_after_silence(procs, zenoh_router, zsession, scripted, tmp_path):
    bus, logf = _start_gateway(procs, zenoh_router, zsession, scripted, tmp_path)
    try:
        wait_for(lambda: any(s.connected for s in bus.status), 15, what="gateway connected to the fake autopilot")
        spoofer = _mav(2, 1)
        _spoof(scripted, lambda: [_ap_heartbeat(spoofer, GUIDED)], 1.0)  # while the real one talks
        scripted.silent = True
        t_silent = time.time()
        _spoof(scripted, lambda: [_ap_heartbeat(spoofer, GUIDED)], 6.0)  # 3 s link timeout + 3 s
        after = [s for s in bus.status if s.stamp_s > t_silent + 3.5]
        assert after and not any(s.connected for s in after), after[-1]
        assert not any(s.mode == "GUIDED" or s.armed for s in bus.status)  # the spoofer's state never shown
        assert all(m.target_system == 1 for m in scripted.messages("COMMAND_LONG"))
        assert all(m.target_system == 1 for m in scripted.messages("SET_POSITION_TARGET_LOCAL_NED"))
        wait_for(lambda: bus.health and bus.health[-1].counters.get("link_rx_other_system", 0) >= 60, 3,
                 what="the spoofer's frames counted")
        scripted.silent = False
        t_back = time.time()
        wait_for(lambda: any(s.connected and s.stamp_s > t_back for s in bus.status), 5,
                 what="the real autopilot back")
        assert bus.command("arm").accepted and scripted.armed
    finally:
        bus.close()
        procs.stop_all()
        logf.close()
        print((tmp_path / "gateway.log").read_text()[-3000:])


@pytest.mark.process
@pytest.mark.parametrize("scripted", [KEY], indirect=True)
def test_signed_link_ignores_a_spoofer_with_the_autopilots_ids(procs, zenoh_router, zsession, scripted, tmp_path):
    keyf = tmp_path / "signing.key"
    keyf.write_bytes(KEY)
    keyf.chmod(0o600)
    bus, logf = _start_gateway(procs, zenoh_router, zsession, scripted, tmp_path, f"signing_key_file={keyf}")
    try:
        wait_for(lambda: any(s.connected for s in bus.status), 15, what="gateway connected over the signed link")
        assert bus.command("arm").accepted and scripted.armed  # commands flow both ways, signed
        assert scripted.parser.signing.goodsig_count > 0 and scripted.parser.signing.reject_count == 0
        assert bus.command("disarm").accepted and not scripted.armed
        # the disarm is acknowledged before the autopilot's next HEARTBEAT shows it: start from a status that does
        # (a status stamped after t0 from the armed HEARTBEAT before it is not the spoofer's doing)
        t_disarm = time.time()
        wait_for(lambda: any(s.stamp_s > t_disarm and s.connected and not s.armed for s in bus.status), 5,
                 what="the disarm in the autopilot's status")
        unsigned, wrong = _mav(1, 1), _mav(1, 1, WRONG_KEY)
        replay = list(scripted.sent_heartbeats[:20])  # genuine frames, already seen
        t0 = time.time()
        _spoof(scripted, lambda: [_ap_heartbeat(unsigned, GUIDED), _ap_heartbeat(wrong, GUIDED), *replay[:2]], 2.0)
        scripted.silent = True
        _spoof(scripted, lambda: [_ap_heartbeat(unsigned, GUIDED), *replay], 4.5)
        assert not any(s.mode == "GUIDED" or s.armed for s in bus.status if s.stamp_s > t0)
        late = [s for s in bus.status if s.stamp_s > time.time() - 0.8]
        assert late and not any(s.connected for s in late)  # silence: replayed HEARTBEATs did not keep it alive
        c = wait_for(lambda: bus.health and bus.health[-1].counters, 3, what="health")
        wait_for(lambda: bus.health[-1].counters.get("link_rx_unsigned_rejected", 0) >= 50, 3,
                 what="unsigned frames counted")
        c = bus.health[-1].counters
        assert c.get("link_rx_bad_signature", 0) >= 100, c  # wrong key + replays
        assert "link_rx_messages" in c and c.get("link_bad_data", 0) == 0
        scripted.silent = False
        t_back = time.time()
        wait_for(lambda: any(s.connected and s.stamp_s > t_back for s in bus.status), 5,
                 what="the real autopilot back")
    finally:
        bus.close()
        procs.stop_all()
        logf.close()
        log = (tmp_path / "gateway.log").read_text()
        print(log[-3000:])
    assert KEY.hex() not in log and "signed" in log


# ---------------------------------------------------------------------------------------------- the simulator

def test_link_and_the_sim_mavlink_server_run_signed():
    """The gateway's link against the simulator's MAVLink server with the same key: HEARTBEATs both ways, and an
    unsigned client is refused by the sim."""
    from deckland.services.sim.service import SimLoop
    from pymavlink import mavutil
    from test_sim_mavlink import FakeWorld

    loop = SimLoop(FakeWorld(), mavlink_port=0, gnss_ports={"vehicle": 0, "platform": 0}, rate_hz=200.0)
    loop.mavlink.signing_key = KEY
    loop.open()
    th = threading.Thread(target=loop.run, daemon=True)
    th.start()
    sink = _Sink()
    link = MavlinkLink(f"tcp:127.0.0.1:{loop.mavlink.port}", on_message=sink.on_message, signing_key=KEY)
    link.start()
    plain = None
    try:
        wait_for(lambda: sink.heartbeats(), 5, what="a signed HEARTBEAT from the sim")
        assert link.counters["rx_bad_signature"] == link.counters["rx_unsigned_rejected"] == 0
        for _ in range(3):
            assert link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        plain = mavutil.mavlink_connection(f"tcp:127.0.0.1:{loop.mavlink.port}", source_system=255,
                                           source_component=190)
        plain.mav.heartbeat_send(6, 8, 0, 0, 4)
        wait_for(lambda: loop.counters["mavlink_rejected_signature"] >= 1, 5, what="the sim refusing unsigned")
        m = plain.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
        assert m is not None and m.get_msgbuf()[2] & 0x01  # what the sim sends is signed
    finally:
        if plain is not None:
            plain.close()
        link.stop()
        loop.stop()
        th.join(5)
        loop.close()
