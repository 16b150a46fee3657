"""`deckland deploy certs`, the zenoh TLS/ACL settings, the ACL table, the reading of zenoh's ACL log lines, and the
ground station's bind guard. No network, no processes (the two-computer tests are test_deploy_link.py)."""

from __future__ import annotations

import argparse
import json
import stat
from pathlib import Path

import pytest
from deckland.groundstation.service import check_bind
from deckland.shared import keys
from deckland.shared.zenoh_config import (
    ZenohLog,
    ZenohSettings,
    access_control,
    build_config,
    default_command_keys,
    default_vehicle_keys,
    settings_from,
)

from deckland.deploy import Authority, Identity, main, make_certs

x509 = pytest.importorskip("cryptography.x509")


@pytest.fixture
def certs(tmp_path: Path) -> Path:
    out = tmp_path / "tls"
    assert main(["certs", "--out", str(out), "--air", "hexa1-air", "--ground", "ground@192.168.1.10,ground.local",
                 "--operator", "alice", "--operator", "bob"]) == 0
    return out


def _cert(path: Path):
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_files_and_modes(certs: Path):
    names = {p.name for p in certs.iterdir()}
    assert names == {"ca.pem", "ca.key", "acl.json5", *(f"{n}.{e}" for n in ("hexa1-air", "ground", "alice", "bob")
                                                         for e in ("pem", "key"))}
    for p in certs.glob("*.key"):
        assert stat.S_IMODE(p.stat().st_mode) == 0o600, p
    assert stat.S_IMODE(certs.stat().st_mode) == 0o700


def test_certificates_chain_names_and_usage(certs: Path):
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    ca = _cert(certs / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    ground = _cert(certs / "ground.pem")
    ground.verify_directly_issued_by(ca)  # raises if not signed by the CA
    assert ground.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "ground"
    san = ground.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert [str(i) for i in san.get_values_for_type(x509.IPAddress)] == ["192.168.1.10"]
    assert san.get_values_for_type(x509.DNSName) == ["ground", "ground.local"]
    eku = ground.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert ExtendedKeyUsageOID.SERVER_AUTH in eku and ExtendedKeyUsageOID.CLIENT_AUTH in eku
    assert not ground.extensions.get_extension_for_class(x509.BasicConstraints).value.ca


def test_second_run_reuses_the_ca(certs: Path):
    before = (certs / "ca.pem").read_bytes()
    assert main(["certs", "--out", str(certs), "--air", "hexa1-air", "--ground", "ground",
                 "--operator", "carol"]) == 0
    assert (certs / "ca.pem").read_bytes() == before
    _cert(certs / "carol.pem").verify_directly_issued_by(_cert(certs / "ca.pem"))


def test_bad_names_refused(tmp_path: Path):
    with pytest.raises(ValueError):
        Identity.parse("a b", "operator")
    with pytest.raises(ValueError):
        make_certs(tmp_path, [Identity("x", "air")], [Identity("x", "ground")], [], "hexa1")
    assert main(["certs", "--out", str(tmp_path / "o"), "--air", "x", "--ground", "x"]) == 2


def test_foreign_ca_does_not_verify(certs: Path, tmp_path: Path):
    from cryptography.exceptions import InvalidSignature

    other = Authority.create("another")
    _, cert = other.issue(Identity("alice", "operator"))
    with pytest.raises((InvalidSignature, ValueError, TypeError)):
        cert.verify_directly_issued_by(_cert(certs / "ca.pem"))


# ---------------------------------------------------------------------------------------------------- the ACL table
def _decide(acl: dict, subjects: list[str], key: str, message: str = "put") -> bool:
    """zenoh 1.x's decision (interceptor/authorization.rs): per subject, a matching deny wins, else a matching allow,
    else the default; over the transport's subjects, allowed if any allows. Key matching here: '*' one chunk,
    '**' any chunks (enough for the table's expressions)."""
    import re

    def matches(expr: str, k: str) -> bool:
        rx = "^" + "/".join("(.*)" if c == "**" else "[^/]+" if c == "*" else re.escape(c)
                            for c in expr.split("/")) + "$"
        return re.match(rx.replace("/(.*)", "(/.*)?") if expr.endswith("/**") else rx, k) is not None or expr == "**"

    rules = {r["id"]: r for r in acl["rules"]}
    default = acl["default_permission"] == "allow"
    decision = default
    for sid in subjects:
        rs = [rules[r] for p in acl["policies"] if sid in p["subjects"] for r in p["rules"]]
        hit = [r for r in rs if message in r["messages"] and "ingress" in r["flows"]
               and any(matches(e, key) for e in r["key_exprs"])]
        if any(r["permission"] == "deny" for r in hit):
            decision = False
            continue
        if default or any(r["permission"] == "allow" for r in hit):
            return True
        decision = False
    return decision


def test_acl_table_semantics():
    acl = access_control(default_command_keys("hexa1"), default_vehicle_keys("hexa1"),
                         commanders=["ground", "alice"], vehicles=["hexa1-air"])
    assert acl["enabled"] and acl["default_permission"] == "deny"
    cn = {s["id"]: s.get("cert_common_names") for s in acl["subjects"]}
    assert cn["commanders"] == ["alice", "ground"] and cn["vehicles"] == ["hexa1-air"]
    commands = [keys.fsm_command("hexa1"), keys.autopilot_command("hexa1"), keys.controller_command("hexa1"),
                keys.params_set("hexa1", "fsm"), keys.params_set("platform", "platform-estimator"),
                keys.params_set("ground", "groundstation")]
    vehicle = [keys.fsm_state("hexa1"), keys.autopilot_status("hexa1"), keys.autopilot_odometry("hexa1"),
               keys.autopilot_command_result("hexa1"), keys.rtk_solution("hexa1"), keys.platform_state(),
               keys.health("hexa1", "fsm"), keys.params("hexa1", "controller")]
    for k in commands:
        assert _decide(acl, ["commanders"], k), k
        assert not _decide(acl, ["vehicles"], k), k
        assert not _decide(acl, [], k), k  # an identity in no list
        assert _decide(acl, ["local"], k), k
    for k in vehicle:
        assert _decide(acl, ["vehicles"], k), k
        assert not _decide(acl, ["commanders"], k), k
        assert not _decide(acl, [], k), k
    # ground-side topics flow from the ground, and declarations are free for both
    assert _decide(acl, ["commanders"], keys.rtk_solution("platform"))
    assert _decide(acl, ["vehicles"], "deckland/**", "declare_subscriber")
    assert not _decide(acl, [], "deckland/**", "declare_subscriber")


def test_acl_inputs_checked():
    with pytest.raises(ValueError):
        access_control([], ["a"], commanders=["g"], vehicles=["a"])
    with pytest.raises(ValueError):
        access_control(["c"], ["v"], commanders=["same"], vehicles=["same"])


def test_acl_file_written_and_loaded(certs: Path):
    acl = json.loads((certs / "acl.json5").read_text())
    assert {s["id"] for s in acl["subjects"]} == {"local", "commanders", "vehicles"}
    conf = build_config(ZenohSettings(mode="router", listen=["tcp/127.0.0.1:0"], acl_file=str(certs / "acl.json5")))
    assert json.loads(conf.get_json("access_control"))["enabled"] is True


# ---------------------------------------------------------------------------------------------------- settings
def test_tls_settings_from_config_file(certs: Path):
    sec = {"mode": "router", "listen": ["tcp/127.0.0.1:7447", "tls/192.168.1.10:7447"],
           "tls": {"root_ca_certificate": str(certs / "ca.pem"), "certificate": str(certs / "ground.pem"),
                   "private_key": str(certs / "ground.key")},
           "access_control": {"file": str(certs / "acl.json5")}}
    s = settings_from(argparse.Namespace(), sec)
    conf = build_config(s)
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    assert tls["listen_certificate"] == tls["connect_certificate"] == str(certs / "ground.pem")
    assert tls["root_ca_certificate"] == str(certs / "ca.pem")


def test_tls_endpoint_without_certificates_refused():
    with pytest.raises(ValueError, match="deckland deploy certs"):
        settings_from(argparse.Namespace(), {"connect": ["tls/192.168.1.10:7447"]})
    with pytest.raises(ValueError, match="unknown key"):
        settings_from(argparse.Namespace(), {"tls": {"cert": "x"}})
    with pytest.raises(ValueError, match="not found"):
        settings_from(argparse.Namespace(), {"tls": {"root_ca_certificate": "/nonexistent/ca.pem",
                                                     "certificate": "/nonexistent/a.pem",
                                                     "private_key": "/nonexistent/a.key"}})


def test_peer_listens_on_loopback_only_by_default():
    conf = build_config(ZenohSettings(connect=["tcp/127.0.0.1:7447"]))
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]


# ---------------------------------------------------------------------------------------------------- zenoh's log
_T = "2026-12-17T01:57:53.291167Z TRACE rx-0 ThreadId(09) zenoh::net::routing::interceptor::access_control: "
_SUBJ = "c3398ccad191be7031ca1f7a050b6dbc on Interface(eth0)+CertCommonName(hexa1-air)+Transport(Tls)+c339"


def test_zenoh_log_counts_refused_writes_only():
    seen: list[tuple[str, str, str]] = []
    z = ZenohLog(on_denied=lambda *a: seen.append(a))
    key = "deckland/hexa1/fsm/command"
    # zenoh fills its cache: speculative decisions for every message kind, none counted
    z.feed(_T + f"ACL (ingress): caching permissions for `{key}` ...")
    for action in ("Query (ingress)", "Put (ingress)", "Delete (ingress)"):
        z.feed(_T + f"{_SUBJ} is unauthorized to {action} on {key}")
    # then the message itself, from the cache, and two more
    for _ in range(3):
        z.feed(_T + f"Using cached result: c3398ccad191be7031ca1f7a050b6dbc is unauthorized to Put (ingress) on {key}")
    # an uncached refused write, an allowed write, a refused declaration: only the first counts
    z.feed(_T + f"{_SUBJ} is unauthorized to Put (ingress) on deckland/hexa1/params/fsm/set")
    z.feed(_T + f"{_SUBJ} is authorized to Put (ingress) on deckland/hexa1/fsm/state")
    z.feed(_T + f"{_SUBJ} is unauthorized to Declare/Undeclare Subscriber (ingress) on deckland/**")
    assert z.denied == 4
    assert seen[0] == ("c3398ccad191be7031ca1f7a050b6dbc", "put", key)
    assert seen[-1][2] == "deckland/hexa1/params/fsm/set"


def test_zenoh_log_unknown_identity_and_ansi(caplog):
    got: list[str] = []
    z = ZenohLog(on_unknown=got.append)
    z.feed("\x1b[2m2026-12-17T01:57:53Z\x1b[0m \x1b[32m INFO\x1b[0m ThreadId(03) "
           "zenoh::net::routing::interceptor::access_control: 57e6efdbcd15 did not match any configured ACL "
           "subject. Default permission `Deny` will be applied on all messages")
    assert got == ["57e6efdbcd15"] and z.unknown == 1
    assert "matches no ACL subject" in caplog.text


# ---------------------------------------------------------------------------------------------------- the web UI
def test_groundstation_binds_loopback_unless_told():
    assert check_bind("127.0.0.1", False) is None
    assert check_bind("::1", False) is None
    assert check_bind("localhost", False) is None
    why = check_bind("0.0.0.0", False)
    assert why and "no login" in why and "ssh" in why.lower()
    assert check_bind("192.168.1.10", True) is None


def test_shipped_deploy_configs_are_valid(certs: Path, tmp_path: Path):
    """deploy/config/*.toml parse into zenoh configs once their /etc/deckland/tls paths exist."""
    import tomllib

    from deckland.deploy import Identity, write_identity

    write_identity(certs, Authority.load(certs / "ca.pem", certs / "ca.key"), Identity("alice", "operator"))
    root = Path(__file__).resolve().parents[1] / "deploy" / "config"
    files = sorted(root.glob("*.toml"))
    assert {f.name for f in files} >= {"air.toml", "ground.toml", "operator.toml"}
    for f in files:
        zsec = tomllib.loads(f.read_text().replace("/etc/deckland/tls", str(certs)))["zenoh"]
        svc = settings_from(argparse.Namespace(), zsec, service="fsm")
        build_config(svc)
        assert svc.listen == [] and not svc.acl_file, f  # services listen on loopback only
        if f.name != "operator.toml":  # (the operator's laptop reaches the ground router over TLS)
            assert not svc.tls.configured, f
        if "router" in zsec:
            r = settings_from(argparse.Namespace(), zsec, service="router")
            build_config(r)
            assert r.acl_file and r.tls.configured, f
            assert all(ep.startswith(("tcp/127.0.0.1", "tls/")) for ep in r.listen + r.connect), f
