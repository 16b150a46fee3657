"""`deckland deploy`: what a field deployment needs besides the services.

``deckland deploy certs --out DIR --air hexa1-air@192.168.1.20 --ground ground@192.168.1.10 --operator alice``
makes a small certificate authority and one certificate per computer and per ground-station operator, for zenoh's
TLS with mutual authentication (``transport/link/tls``). Each ``NAME`` becomes the certificate's common name, which is
the identity zenoh's access control matches (``cert_common_names``); the addresses after ``@`` (IP addresses or DNS
names, comma-separated) become subject alternative names: a computer that others connect to needs the address they
connect to (zenoh verifies it, ``verify_name_on_connect``). The name itself is always a DNS name of its certificate.

Files (PEM; private keys mode 0600, never leave the computer they belong to):

    DIR/ca.pem, DIR/ca.key        the authority (keep ca.key offline: it is only needed to issue more certificates)
    DIR/<name>.pem, <name>.key    one per computer and per operator
    DIR/acl.json5                 the zenoh access-control table both routers load (see shared/zenoh_config.py)

``deckland deploy acl --vehicle hexa1 --ground ground --air hexa1-air --operator alice`` prints that table alone.

``deckland deploy ardupilot --out DIR`` writes what the autopilot's SD card needs: ``DIR/scripts/deckland_guard.lua``
(copy to APM/scripts; it climbs when the gateway's setpoints stop) beside ``DIR/deckland-vehicle.parm`` (the
parameters, SCR_ENABLE 1 among them; the same list as ``deploy/ardupilot/deckland-vehicle.parm``).
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import json
import logging
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deckland.shared import zenoh_config

log = logging.getLogger("deckland.deploy")

CA_DAYS = 3650
CERT_DAYS = 825


@dataclass
class Identity:
    name: str  # the certificate's common name (zenoh ACL: cert_common_names)
    role: str  # "air", "ground" or "operator"
    addresses: list[str] = field(default_factory=list)  # extra subject alternative names (IP or DNS)

    @classmethod
    def parse(cls, text: str, role: str) -> Identity:
        name, _, addrs = text.partition("@")
        name = name.strip()
        if not name or any(c in name for c in "/\\ \t*?#") or name.startswith("."):
            raise ValueError(f"invalid {role} name {text!r}: a host-like name, e.g. hexa1-air or alice")
        return cls(name, role, [a.strip() for a in addrs.split(",") if a.strip()])


def _crypto() -> Any:
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    except ModuleNotFoundError as exc:  # pragma: no cover - the ground extra installs it
        raise SystemExit("deckland deploy certs needs the 'cryptography' package: pip install 'deckland[ground]'") \
            from exc
    return x509, hashes, serialization, ec, ExtendedKeyUsageOID, NameOID


def _write_private(path: Path, data: bytes) -> None:
    """Create the file 0600 from the start (no window where it is world-readable)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.chmod(path, 0o600)  # an existing file keeps its old mode through O_CREAT


def _key_pem(key: Any) -> bytes:
    _, _, serialization, _, _, _ = _crypto()
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _san(names: list[str]) -> list[Any]:
    x509 = _crypto()[0]
    out: list[Any] = []
    seen: set[str] = set()
    for n in names:
        if n in seen:
            continue
        seen.add(n)
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            out.append(x509.DNSName(n))
    return out


@dataclass
class Authority:
    key: Any
    cert: Any

    @classmethod
    def create(cls, name: str = "deckland CA", now: dt.datetime | None = None) -> Authority:
        x509, hashes, _, ec, _, NameOID = _crypto()
        now = now or dt.datetime.now(dt.UTC)
        key = ec.generate_private_key(ec.SECP256R1())
        subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name),
                             x509.NameAttribute(NameOID.ORGANIZATION_NAME, "deckland")])
        ski = x509.SubjectKeyIdentifier.from_public_key(key.public_key())
        cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=CA_DAYS))
                .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False,
                                             key_encipherment=False, data_encipherment=False, key_agreement=False,
                                             key_cert_sign=True, crl_sign=True, encipher_only=False,
                                             decipher_only=False), critical=True)
                .add_extension(ski, critical=False)
                .sign(key, hashes.SHA256()))
        return cls(key, cert)

    @classmethod
    def load(cls, cert_path: Path, key_path: Path) -> Authority:
        x509, _, serialization, _, _, _ = _crypto()
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
        return cls(key, cert)

    def issue(self, ident: Identity, now: dt.datetime | None = None, days: int = CERT_DAYS) -> tuple[Any, Any]:
        """A leaf certificate for ``ident``: usable to listen (server) and to connect (client) in zenoh's TLS."""
        x509, hashes, _, ec, EKU, NameOID = _crypto()
        now = now or dt.datetime.now(dt.UTC)
        key = ec.generate_private_key(ec.SECP256R1())
        subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, ident.name),
                             x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, ident.role),
                             x509.NameAttribute(NameOID.ORGANIZATION_NAME, "deckland")])
        ca_ski = self.cert.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
        cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(self.cert.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=days))
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False,
                                             key_encipherment=False, data_encipherment=False, key_agreement=True,
                                             key_cert_sign=False, crl_sign=False, encipher_only=False,
                                             decipher_only=False), critical=True)
                .add_extension(x509.ExtendedKeyUsage([EKU.SERVER_AUTH, EKU.CLIENT_AUTH]), critical=False)
                .add_extension(x509.SubjectAlternativeName(_san([ident.name, *ident.addresses])), critical=False)
                .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ca_ski),
                               critical=False)
                .sign(self.key, hashes.SHA256()))
        return key, cert


def write_identity(out: Path, ca: Authority, ident: Identity) -> tuple[Path, Path]:
    serialization = _crypto()[2]
    key, cert = ca.issue(ident)
    cert_path, key_path = out / f"{ident.name}.pem", out / f"{ident.name}.key"
    _write_private(key_path, _key_pem(key))
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert_path, key_path


def make_certs(out: Path, air: list[Identity], ground: list[Identity], operators: list[Identity],
               vehicle: str, reuse_ca: bool = True) -> dict[str, Any]:
    """The CA (reused if DIR already has one), a certificate per identity, and the ACL table. Returns a summary."""
    serialization = _crypto()[2]
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    names = [i.name for i in (*air, *ground, *operators)]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes or "ca" in names:
        raise ValueError(f"identity names must be unique and not 'ca': {', '.join(dupes) or 'ca'}")
    ca_pem, ca_key = out / "ca.pem", out / "ca.key"
    if reuse_ca and ca_pem.is_file() and ca_key.is_file():
        ca = Authority.load(ca_pem, ca_key)
        log.info("reusing the CA in %s", ca_pem)
    else:
        ca = Authority.create()
        _write_private(ca_key, _key_pem(ca.key))
        ca_pem.write_bytes(ca.cert.public_bytes(serialization.Encoding.PEM))
        log.info("new CA: %s", ca_pem)
    files = {}
    for ident in (*air, *ground, *operators):
        cert_path, key_path = write_identity(out, ca, ident)
        files[ident.name] = {"role": ident.role, "certificate": cert_path.name, "key": key_path.name,
                             "subject_alt_names": [ident.name, *ident.addresses]}
        log.info("%s %s: %s, %s", ident.role, ident.name, cert_path.name, key_path.name)
    acl = zenoh_config.access_control(
        zenoh_config.default_command_keys(vehicle), zenoh_config.default_vehicle_keys(vehicle),
        commanders=[i.name for i in (*ground, *operators)], vehicles=[i.name for i in air],
        vehicle_commands=zenoh_config.default_vehicle_command_keys(vehicle))
    (out / "acl.json5").write_text(json.dumps(acl, indent=2) + "\n")
    return {"ca": ca_pem.name, "identities": files, "acl": "acl.json5"}


def _identities(values: list[str] | None, role: str) -> list[Identity]:
    return [Identity.parse(v, role) for v in values or []]


def _ardupilot(out: Path) -> int:
    from deckland.sil import copy_ardupilot_scripts, vehicle_ardupilot_params, write_sitl_params

    try:
        scripts = copy_ardupilot_scripts(out / "scripts")
        parm = write_sitl_params(out / "deckland-vehicle.parm", vehicle_ardupilot_params(), "deckland deploy ardupilot")
    except OSError as exc:
        log.error("%s", exc)
        return 2
    sys.stdout.write(json.dumps({"scripts": [str(f) for f in scripts], "parameters": str(parm)}, indent=2) + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="deckland deploy", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    c = sub.add_parser("certs", help="a CA and one certificate per computer and per operator")
    c.add_argument("--out", required=True, metavar="DIR", help="output folder (created 0700)")
    c.add_argument("--air", action="append", required=True, metavar="NAME[@ADDR,...]",
                   help="the airborne computer's identity (repeatable for several vehicles)")
    c.add_argument("--ground", action="append", required=True, metavar="NAME[@ADDR,...]",
                   help="the ground computer's identity; ADDR: the address the air side connects to")
    c.add_argument("--operator", action="append", default=None, metavar="NAME",
                   help="a ground-station operator's identity (a laptop running the ground station), repeatable")
    c.add_argument("--vehicle", default="hexa1", help="vehicle id, for the ACL table (default hexa1)")
    c.add_argument("--new-ca", action="store_true", help="make a new CA even if DIR has one (revokes nothing: "
                   "every computer must get the new ca.pem)")
    ap = sub.add_parser("ardupilot", help="the autopilot's SD card: deckland's Lua scripts and parameter file")
    ap.add_argument("--out", required=True, metavar="DIR", help="output folder (scripts/ and deckland-vehicle.parm)")
    a = sub.add_parser("acl", help="print the zenoh access-control table (JSON)")
    a.add_argument("--vehicle", default="hexa1")
    a.add_argument("--air", action="append", required=True, metavar="NAME")
    a.add_argument("--ground", action="append", required=True, metavar="NAME")
    a.add_argument("--operator", action="append", default=None, metavar="NAME")
    return p


def main(argv: list[str] | None = None) -> int:
    from deckland.cli import setup_logging

    args = build_parser().parse_args(argv)
    setup_logging("info")
    if args.what == "ardupilot":
        return _ardupilot(Path(args.out))
    try:
        air = _identities(args.air, "air")
        ground = _identities(args.ground, "ground")
        ops = _identities(args.operator, "operator")
        if args.what == "acl":
            acl = zenoh_config.access_control(
                zenoh_config.default_command_keys(args.vehicle), zenoh_config.default_vehicle_keys(args.vehicle),
                commanders=[i.name for i in (*ground, *ops)], vehicles=[i.name for i in air],
                vehicle_commands=zenoh_config.default_vehicle_command_keys(args.vehicle))
            sys.stdout.write(json.dumps(acl, indent=2) + "\n")
            return 0
        summary = make_certs(Path(args.out), air, ground, ops, args.vehicle, reuse_ca=not args.new_ca)
    except (ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
