"""Refusals that say why, and leave a trace: against a real secure router on a free loopback port with
real certificates, each way a client can be turned away gets its own one-line reason (common/diagnose.py)
instead of "no Zenoh router"."""
import datetime
import json
import subprocess
import sys
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization

from common.bus import RouterUnreachable, SessionRefused, open_session
from deploy.security.secrets import init
from deploy.stack.launcher import free_port
from tests.helpers import stack_config

ROOT = Path(__file__).resolve().parents[2]


def expired_copy(d: Path, name: str, out: Path) -> Path:
    """`name`'s certificate re-signed by d's CA with the same key, subject and extensions, expired 2 days ago."""
    ca_key = serialization.load_pem_private_key((d / "ca.key").read_bytes(), None)
    old = x509.load_pem_x509_certificate((d / f"{name}.crt").read_bytes())
    now = datetime.datetime.now(datetime.UTC)
    b = (x509.CertificateBuilder().subject_name(old.subject).issuer_name(old.issuer).public_key(old.public_key())
         .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(days=30))
         .not_valid_after(now - datetime.timedelta(days=2)))
    for ext in old.extensions:
        b = b.add_extension(ext.value, ext.critical)
    out.write_bytes(b.sign(ca_key, hashes.SHA256()).public_bytes(serialization.Encoding.PEM))
    return out


def read_json5(path: Path) -> dict:
    return json.loads("\n".join(ln for ln in path.read_text().splitlines() if not ln.startswith("//")))


def start_router(config: Path, endpoint: str, log: Path) -> subprocess.Popen:
    out = log.open("w")
    proc = subprocess.Popen([sys.executable, "-m", "deploy.stack.router", "--config", str(config), "--listen",
                             endpoint], cwd=ROOT, stdout=subprocess.PIPE, stderr=out, text=True)
    assert "listening on" in proc.stdout.readline(), log.read_text()
    return proc


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    """A secure router, its secrets, a second CA's secrets, and expired copies of certificates."""
    tmp = tmp_path_factory.mktemp("refusals")
    vehicle = stack_config("lockstep")["vehicle"]
    good, other = tmp / "good", tmp / "other"
    init(good, vehicles=[vehicle])
    init(other, vehicles=[vehicle])
    endpoint = f"tls/127.0.0.1:{free_port()}"
    proc = start_router(good / "router.json5", endpoint, tmp / "router.log")
    yield {"dir": good, "other": other, "tmp": tmp, "endpoint": endpoint, "vehicle": vehicle, "log": tmp / "router.log"}
    proc.terminate()
    proc.wait(10)


def client(secure, identity: str, edit=None, endpoint: str | None = None, name: str = "client") -> dict:
    """A service config whose Zenoh client config is `identity`'s, edited, pointing at the router."""
    c = read_json5(secure["dir"] / f"{identity}.json5")
    if edit:
        edit(c)
    path = secure["tmp"] / f"{name}.json5"
    path.write_text(json.dumps(c))
    cfg = stack_config("lockstep")
    cfg["vehicle"] = secure["vehicle"]
    cfg["zenoh"] = dict(cfg["zenoh"], router=endpoint or secure["endpoint"], config_file=str(path),
                        connect_timeout_ms=1000)
    return cfg


def refusal(cfg) -> RouterUnreachable:
    with pytest.raises(RouterUnreachable) as e:
        open_session(cfg).close()
    return e.value


def tls_of(c: dict) -> dict:
    return c["transport"]["link"]["tls"]


def test_each_refusal_says_why(secure):
    d, other = secure["dir"], secure["other"]
    expired = expired_copy(d, "control", secure["tmp"] / "control-expired.crt")

    def wrong_password(c):
        c["transport"]["auth"]["usrpwd"]["password"] += "x"

    def no_password(c):
        del c["transport"]["auth"]

    def no_certificate(c):
        del tls_of(c)["connect_certificate"], tls_of(c)["connect_private_key"]

    def other_ca_certificate(c):
        tls_of(c).update(connect_certificate=str(other / "control.crt"), connect_private_key=str(other / "control.key"))

    def expired_certificate(c):
        tls_of(c)["connect_certificate"] = str(expired)

    def trusts_another_ca(c):
        tls_of(c)["root_ca_certificate"] = str(other / "ca.crt")

    cases = {
        wrong_password: ("authentication", "TLS handshake passed (the router accepted this client's certificate, CN "
                         "control)", "user 'control' is unknown to it or its password is wrong", "router's log"),
        no_password: ("authentication", "gives no user name and password"),
        no_certificate: ("TLS", "requires a client certificate and this client presents none"),
        other_ca_certificate: ("TLS", f"refused this client's certificate {other / 'control.crt'}: not signed by the "
                               "CA it trusts"),
        expired_certificate: ("TLS", "refused this client's certificate", "expired (TLS alert: certificate expired)",
                              f"{expired} (CN control) expired on", "secrets init"),
        trusts_another_ca: ("TLS", "this client refused the router's certificate: it is not signed by the CA this "
                            f"client trusts (root_ca_certificate {other / 'ca.crt'}"),
    }
    open_session(client(secure, "control")).close()  # the genuine identity opens
    for edit, (kind, *words) in cases.items():
        e = refusal(client(secure, "control", edit, name=edit.__name__))
        assert isinstance(e, SessionRefused) and e.kind == kind, (edit.__name__, e)
        text = str(e)
        assert text.startswith(f"the Zenoh router at {secure['endpoint']} refused this client ({kind}): "), text
        assert "no Zenoh router" not in text and "\n" not in text
        for w in words:
            assert w in text, (edit.__name__, w, text)


def test_nothing_listening_and_a_tcp_client_of_a_tls_router(secure):
    ep = f"tls/127.0.0.1:{free_port()}"
    e = refusal(client(secure, "control", endpoint=ep))
    assert not isinstance(e, SessionRefused)
    assert str(e).startswith(f"no Zenoh router at {ep} (nothing listens on 127.0.0.1:") and "waited 1000 ms" in str(e)
    tcp = secure["endpoint"].replace("tls/", "tcp/")
    e = refusal(client(secure, "control", endpoint=tcp))
    assert isinstance(e, SessionRefused) and "speaks TLS: connect to tls/127.0.0.1:" in str(e), e


def test_a_router_with_an_expired_certificate_is_named(secure):
    conf = read_json5(secure["dir"] / "router.json5")
    expired = expired_copy(secure["dir"], "router", secure["tmp"] / "router-expired.crt")
    tls_of(conf)["listen_certificate"] = str(expired)
    path = secure["tmp"] / "router-expired.json5"
    path.write_text(json.dumps(conf))
    ep = f"tls/127.0.0.1:{free_port()}"
    proc = start_router(path, ep, secure["tmp"] / "router-expired.log")
    try:
        e = refusal(client(secure, "control", endpoint=ep))
    finally:
        proc.terminate()
        proc.wait(10)
    assert isinstance(e, SessionRefused) and e.kind == "TLS"
    assert "this client refused the router's certificate: it has expired" in str(e), e
