"""`skyservo secrets init DIR`: a CA, one certificate, key and password per identity, the router's
Zenoh config (TLS listener with mutual TLS, user/password dictionary, generated access control) and
one client config per identity, each a complete Zenoh config that zenoh.Config.from_file opens.

Every identity has a role (common/topics.py ROLES); by default one identity per role, named after it.
A client must present a certificate signed by this CA whose common name is its identity *and* that
identity's password: a stolen key alone, or a stolen password alone, opens nothing. Keys and
passwords are written 0600 and never overwritten without --force; re-running adds identities and
rewrites the configs (the router's access control follows the identities).
"""
from __future__ import annotations

import datetime
import ipaddress
import json
import os
import re
import secrets
import sys
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from common import acl, topics
from common.config import DEFAULTS

DEFAULT_ENDPOINT = "tls/127.0.0.1:7447"
NAME = re.compile(r"^[a-z][a-z0-9_-]{0,31}$")
VALID_DAYS = 365
ROUTER = "router"
MANIFEST = "manifest.json"


class SecretsError(ValueError):
    """A request `secrets init` cannot honour; the message says which."""


@dataclass
class Layout:
    """Where the files are written (dir) and where the processes will read them (at: the same, or
    the path they are mounted at in a container or copied to on the vehicle)."""
    dir: Path
    at: Path

    def path(self, name: str) -> str:
        return str(self.at / name)


def parse_identities(specs: list[str]) -> dict[str, str]:
    """Identity name -> role: every role under its own name, plus `NAME=ROLE` extras (`alice=operator`)."""
    out = {r: r for r in topics.ROLES}
    for spec in specs:
        name, _, role = spec.partition("=")
        role = role or name
        if not NAME.match(name) or name in (ROUTER, "ca", "passwords", "manifest"):
            raise SecretsError(f"--roles {spec}: a name is [a-z][a-z0-9_-]*, not router, ca, passwords, manifest")
        if role not in topics.ROLES:
            raise SecretsError(f"--roles {spec}: unknown role {role!r}; roles: {', '.join(topics.ROLES)}")
        out[name] = role
    return out


def endpoint_host(endpoint: str) -> tuple[str, str]:
    m = re.match(r"^(tls|tcp|quic)/(\[[^\]]+\]|[^:/]+):(\d+)$", endpoint)
    if not m:
        raise SecretsError(f"endpoint {endpoint!r}: expected tls/HOST:PORT")
    return m.group(1), m.group(2).strip("[]")


def _write(path: Path, data: bytes, private: bool) -> None:
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _key(path: Path, force: bool) -> ec.EllipticCurvePrivateKey:
    if path.exists() and not force:
        return serialization.load_pem_private_key(path.read_bytes(), None)
    k = ec.generate_private_key(ec.SECP256R1())
    _write(path, k.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                 serialization.NoEncryption()), private=True)
    return k


def _cert(subject_cn: str, key, ca_key, ca_cert, sans: list[str] | None, client: bool) -> x509.Certificate:
    now = datetime.datetime.now(datetime.UTC)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject_cn),
                      x509.NameAttribute(NameOID.ORGANIZATION_NAME, "skyservo")])
    b = (x509.CertificateBuilder().subject_name(name).public_key(key.public_key())
         .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
         .not_valid_after(now + datetime.timedelta(days=VALID_DAYS)))
    if ca_cert is None:  # the CA itself
        usage = x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                              key_encipherment=False, data_encipherment=False, key_agreement=False,
                              encipher_only=False, decipher_only=False)
        b = (b.issuer_name(name).add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
             .add_extension(usage, critical=True))
        return b.sign(key, hashes.SHA256())
    b = b.issuer_name(ca_cert.subject).add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
    b = b.add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH if client
                                               else ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
    alt = []
    for s in sans or []:
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(s)))
        except ValueError:
            alt.append(x509.DNSName(s))
    if alt:
        b = b.add_extension(x509.SubjectAlternativeName(alt), critical=False)
    return b.sign(ca_key, hashes.SHA256())


def _pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _passwords(path: Path, names: list[str], force: bool) -> dict[str, str]:
    """name -> password; kept from the existing dictionary unless --force."""
    old = {}
    if path.exists() and not force:
        for line in path.read_text().splitlines():
            user, sep, pw = line.partition(":")
            if sep:
                old[user] = pw
    out = {n: old.get(n) or secrets.token_urlsafe(24) for n in names}
    _write(path, "".join(f"{n}:{p}\n" for n, p in out.items()).encode(), private=True)
    return out


def router_config(lay: Layout, listen: str, identities: dict[str, str], vehicles: list[str]) -> dict:
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {"tls": {"root_ca_certificate": lay.path("ca.crt"), "listen_private_key": lay.path("router.key"),
                             "listen_certificate": lay.path("router.crt"), "enable_mtls": True,
                             "close_link_on_expiration": True}},
            "auth": {"usrpwd": {"dictionary_file": lay.path("passwords.txt")}},
        },
        "access_control": acl.access_control(identities, vehicles),
    }


def client_config(lay: Layout, name: str, connect: str, password: str) -> dict:
    return {
        "mode": "client",
        "connect": {"endpoints": [connect]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {"tls": {"root_ca_certificate": lay.path("ca.crt"), "connect_private_key": lay.path(f"{name}.key"),
                             "connect_certificate": lay.path(f"{name}.crt"), "enable_mtls": True}},
            "auth": {"usrpwd": {"user": name, "password": password}},
        },
    }


def _json5(header: str, conf: dict) -> bytes:
    return (f"// {header}\n// Made by `skyservo secrets init`; re-run it rather than editing.\n"
            + json.dumps(conf, indent=2) + "\n").encode()


def init(out: Path, endpoint: str = DEFAULT_ENDPOINT, listen: str | None = None, roles: list[str] | None = None,
         vehicles: list[str] | None = None, sans: list[str] | None = None, installed_at: Path | None = None,
         force: bool = False) -> dict:
    """Make or complete the secrets folder; returns what it wrote (identity -> role, files)."""
    proto, host = endpoint_host(endpoint)
    if proto != "tls":
        raise SecretsError(f"--endpoint {endpoint}: the clients' endpoint must be tls/HOST:PORT")
    listen = listen or endpoint
    if endpoint_host(listen)[0] != "tls":
        raise SecretsError(f"--listen {listen}: the router listens on tls/HOST:PORT")
    manifest = out / MANIFEST  # the identities and vehicles of earlier runs stay: re-running only adds
    earlier = json.loads(manifest.read_text()) if manifest.exists() and not force else {}
    identities = earlier.get("identities", {}) | parse_identities(roles or [])
    vehicles = list(dict.fromkeys(earlier.get("vehicles", []) + (vehicles or [])) or [DEFAULTS["vehicle"]])
    for v in vehicles:
        if not NAME.match(v):
            raise SecretsError(f"--vehicle {v!r}: a vehicle id is [a-z][a-z0-9_-]*")
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    lay = Layout(out, installed_at or out.resolve())
    made = []

    ca_key_path = out / "ca.key"
    fresh_ca = force or not ca_key_path.exists() or not (out / "ca.crt").exists()
    ca_key = _key(ca_key_path, force)
    if fresh_ca:
        _write(out / "ca.crt", _pem(_cert("skyservo CA", ca_key, None, None, None, False)), private=False)
        made.append("ca")
    ca_cert = x509.load_pem_x509_certificate((out / "ca.crt").read_bytes())
    router_sans = sorted({host, "localhost", "127.0.0.1", *(sans or [])})
    for name, client in [(ROUTER, False)] + [(n, True) for n in identities]:
        key_path, crt_path = out / f"{name}.key", out / f"{name}.crt"
        if key_path.exists() and crt_path.exists() and not (force or fresh_ca or name == ROUTER):
            continue
        k = _key(key_path, force)
        _write(crt_path, _pem(_cert(name, k, ca_key, ca_cert, router_sans if not client else None, client)),
               private=False)
        made.append(name)
    pw = _passwords(out / "passwords.txt", list(identities), force)
    if force or not (out / "mavlink.key").exists():  # MAVLink 2 signing: vehicle_io and its autopilot
        _write(out / "mavlink.key", (secrets.token_hex(32) + "\n").encode(), private=True)
    _write(manifest, json.dumps({"identities": identities, "vehicles": vehicles}, indent=1).encode(), private=False)
    _write(out / "router.json5", _json5(f"Zenoh router: listens on {listen}, mTLS + user/password, default-deny ACL",
                                        router_config(lay, listen, identities, vehicles)), private=True)
    for name, role in identities.items():
        _write(out / f"{name}.json5", _json5(f"Zenoh client {name} (role {role}) -> {endpoint}",
                                             client_config(lay, name, endpoint, pw[name])), private=True)
    return {"dir": str(out), "identities": identities, "vehicles": vehicles, "endpoint": endpoint,
            "listen": listen, "router_sans": router_sans, "new_certificates": made}


def run(args) -> int:
    """`skyservo secrets init|table`."""
    if args.secrets_cmd == "table":
        print(acl.rights_table())
        return 0
    try:
        got = init(args.dir, args.endpoint, args.listen, args.roles, args.vehicles, args.san, args.installed_at,
                   args.force)
    except (SecretsError, OSError) as e:
        print(f"skyservo secrets: {e}", file=sys.stderr)
        return 2
    print(f"secrets in {got['dir']}: router listens on {got['listen']} (certificate for "
          f"{', '.join(got['router_sans'])}); clients connect to {got['endpoint']}; "
          f"vehicles {', '.join(got['vehicles'])}")
    for name, role in got["identities"].items():
        print(f"  {name + '.json5':<22} role {role}")
    new = got["new_certificates"]
    print(f"new certificates: {', '.join(new) if new else 'none (keys kept; configs rewritten)'}. Keep ca.key "
          "offline: only `secrets init` needs it.")
    return 0
