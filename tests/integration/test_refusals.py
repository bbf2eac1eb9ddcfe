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


def run(module: str, *argv: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *argv], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def as_client(secure, identity: str, edit=None, name: str | None = None) -> list[str]:
    """Options of a tool run as `identity` (its config edited) against the secure router."""
    cfg = client(secure, identity, edit, name=name or identity)
    return ["--zenoh-config", cfg["zenoh"]["config_file"], "--router", secure["endpoint"], "--vehicle-id",
            secure["vehicle"]]


def test_the_attack_reports_what_was_delivered_and_the_router_logs_and_counts_it(secure):
    """The attack tool run as a powerless identity (camera), a refused one (camera's certificate with a wrong
    password, another CA's certificate) and one that may put goals and requests (operator), against a router
    whose subscribers are real sessions: the tool's delivered counts are the subscribers' received counts,
    its exit code says whether anything got through, and the router's log and stats have every refusal and
    denial with the identity."""
    from common import keys
    v, got = secure["vehicle"], []
    subscribers = [open_session(client(secure, who, name=f"sub-{who}")) for who in ("vehicle_io", "control")]
    subs = [s.declare_subscriber(keys.key(v, t), lambda smp: got.append(str(smp.key_expr)))
            for s, t in ((subscribers[0], "command"), (subscribers[0], "vehicle_request"), (subscribers[1], "goal"))]
    few = ["--commands", "40", "--setpoints", "40", "--goals", "10", "--requests", "10", "--rate", "400"]

    def wrong_password(c):
        c["transport"]["auth"]["usrpwd"]["password"] += "x"

    def other_ca(c):
        tls_of(c).update(connect_certificate=str(secure["other"] / "camera.crt"),
                         connect_private_key=str(secure["other"] / "camera.key"))
    try:
        camera = run("deploy.security.attack", *as_client(secure, "camera"), *few)
        assert camera.returncode == 0 and got == [], (camera.stdout, camera.stderr)
        assert camera.stdout.splitlines()[-1] == "attack: delivered none of 100: denied by the router's access " \
                                                 "control (camera may not put command, setpoint, goal, vehicle_request)"
        operator = run("deploy.security.attack", *as_client(secure, "operator"), *few)
        assert operator.returncode == 1, (operator.stdout, operator.stderr)
        assert operator.stdout.splitlines()[-1].startswith("attack: delivered 20 of 100: reached a subscriber: goal "
                                                           "10, vehicle_request 10; denied by the router's access")
        assert sorted(got) == [keys.key(v, "goal")] * 10 + [keys.key(v, "vehicle_request")] * 10
        for edit, kind in ((wrong_password, "authentication"), (other_ca, "TLS")):
            r = run("deploy.security.attack", *as_client(secure, "camera", edit, name=edit.__name__), *few)
            assert r.returncode == 0 and r.stdout.startswith(f"attack: refused at open: the Zenoh router at "
                                                             f"{secure['endpoint']} refused this client ({kind})"), r
    finally:
        del subs
        for s in subscribers:
            s.close()
    health = run("deploy.cli", "health", "router", *as_client(secure, "operator"))
    assert health.returncode == 0 and health.stdout.startswith(f"router at {secure['endpoint']}: up; refused "), health
    assert "authentication" in health.stdout and "camera" in health.stdout.split("denied")[1], health.stdout
    log = secure["log"].read_text()
    assert "certificate CN camera): wrong password" in log and "refused a TLS connection" in log, log
    assert "denied camera (127.0.0.1:" in log and f": declare_subscriber on {keys.key(v, 'command')} withheld from " \
                                                  "it" in log, log
    from deploy.stack.mission import router_counts
    with open_session(client(secure, "operator", name="asks")) as s:
        c = router_counts(s, v, 2.0)
    assert c["refused.auth.camera"] >= 1 and c["refused.tls"] >= 1 and c["denied.camera"] >= 3, c
    assert c["denied.operator"] >= 1 and c["denied"] == sum(n for k, n in c.items() if k.count(".") == 1
                                                           and k.startswith("denied.")), c


def test_health_names_what_is_wrong(secure):
    ep, v = secure["endpoint"], secure["vehicle"]
    bogus = run("deploy.cli", "health", "bogus", "--router", ep)
    assert bogus.returncode == 2 and bogus.stderr.strip() == (
        "skyservo health: argument SERVICE: unknown service 'bogus'; services: sim_bridge, camera, perception, "
        "control, vehicle_io, router (see skyservo health --help)"), bogus
    r = run("deploy.cli", "health", "control", *as_client(secure, "monitor"))
    assert r.returncode == 1 and r.stderr.startswith(f"control: no answer (skyservo/{v}/control/stats on {ep}): "
                                                     "monitor may not ask it"), r
    r = run("deploy.cli", "health", "router", *as_client(secure, "monitor"))
    assert r.returncode == 0 and "monitor may not ask its refusal counts" in r.stdout, r

    def wrong_password(c):
        c["transport"]["auth"]["usrpwd"]["password"] += "x"
    r = run("deploy.cli", "health", "control", *as_client(secure, "control", wrong_password, name="wp"))
    assert r.returncode == 1 and r.stderr.startswith(f"control: the Zenoh router at {ep} refused this client "
                                                     "(authentication): ") and r.stderr.count("\n") == 1, r
