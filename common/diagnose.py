"""Why a client session did not open, in words: Zenoh's Python API says "Unable to connect ... Timeout!"
whether nothing listens, a TLS handshake failed or the router refused the user name and password.

Run only after zenoh.open failed, so the happy path costs nothing: a TCP connect to the endpoint, then
for tls/ a handshake with Python's ssl module holding the client's own CA, certificate and key, whose
verification error or alert says which side refused which certificate (expired, another CA, no
certificate), and the client certificate's dates read locally. What a client cannot see (the user name
or the password, which one was wrong) the router's log says: deploy/stack/zenoh_log.py.
"""
from __future__ import annotations

import json
import re
import socket
import ssl
import time
from dataclasses import dataclass

import zenoh

NO_ROUTER, TLS, AUTH, OTHER = "no router", "TLS", "authentication", "other"
ENDPOINT = re.compile(r"^(tcp|tls)/(\[[^\]]+\]|[^:/?#\[]+):(\d+)")
RENEW = "renew it: delete its .key and re-run `skyservo secrets init DIR`"
# OpenSSL's verify codes, for the router's certificate
OTHER_CA = (2, 7, 18, 19, 20, 21)
NAME_MISMATCH = (62, 64)
# what a router's alert means for this client's certificate; rustls answers a certificate from another CA
# of the same name (every `secrets init` names its CA alike) with decrypt_error, not unknown_ca
NOT_OURS = ("TLSV1_ALERT_UNKNOWN_CA", "TLSV1_ALERT_DECRYPT_ERROR", "SSLV3_ALERT_BAD_CERTIFICATE",
            "SSLV3_ALERT_CERTIFICATE_UNKNOWN")
NOT_TLS = ("WRONG_VERSION_NUMBER", "RECORD_LAYER_FAILURE", "UNEXPECTED_EOF_WHILE_READING", "PACKET_LENGTH_TOO_LONG")


@dataclass
class Why:
    kind: str  # NO_ROUTER, TLS, AUTH or OTHER
    text: str


def _section(conf: zenoh.Config, path: str) -> dict:
    try:
        got = json.loads(conf.get_json(path))
    except (zenoh.ZError, ValueError):
        return {}
    return got if isinstance(got, dict) else {}


def certificate(path: str) -> dict | None:
    """A PEM certificate's subject CN and validity (UNIX times), or None if unreadable. The stdlib's own
    decoder (what the ssl module's tests use): a vehicle's base install has no cryptography."""
    try:
        d = ssl._ssl._test_decode_cert(path)  # type: ignore[attr-defined]
    except (AttributeError, OSError, ssl.SSLError, ValueError):
        return None
    cn = next((v for rdn in d.get("subject", ()) for k, v in rdn if k == "commonName"), "?")
    return {"cn": cn, "not_before": ssl.cert_time_to_seconds(d["notBefore"]),
            "not_after": ssl.cert_time_to_seconds(d["notAfter"])}


def _day(t: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(t))


def own_certificate_problem(path: str | None) -> str | None:
    """This client's certificate, expired or not yet valid, from its own dates."""
    c = certificate(path) if path else None
    if c is None:
        return None
    if c["not_after"] < time.time():
        return f"this client's certificate {path} (CN {c['cn']}) expired on {_day(c['not_after'])}; {RENEW}"
    if c["not_before"] > time.time():
        return f"this client's certificate {path} (CN {c['cn']}) is valid only from {_day(c['not_before'])} " \
               "(this machine's clock?)"
    return None


def _handshake(sock: socket.socket, host: str, tls: dict, timeout_s: float) -> str | None:
    """Why the router or this client refused the TLS handshake, or None when it passed."""
    ca, cert, key = tls.get("root_ca_certificate"), tls.get("connect_certificate"), tls.get("connect_private_key")
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    try:
        ctx.load_verify_locations(ca) if ca else ctx.load_default_certs()
        if cert:
            ctx.load_cert_chain(cert, key)
    except OSError as e:
        return f"{e.filename or ca}: {e.strerror or e}"
    except ssl.SSLError:
        return f"this client's key {key} does not belong to its certificate {cert}" if cert else f"{ca}: no certificate"
    ctx.check_hostname = tls.get("verify_name_on_connect") is not False
    sock.settimeout(timeout_s)
    try:
        with ctx.wrap_socket(sock, server_hostname=host) as s:
            s.settimeout(0.3)  # TLS 1.3: the router's verdict on our certificate arrives after our Finished
            try:
                s.recv(1)
            except TimeoutError:
                pass
        return None
    except ssl.SSLCertVerificationError as e:
        why = ("it has expired (renew it with `skyservo secrets init DIR`, restart the router)" if e.verify_code == 10
               else "it is not valid yet (this machine's clock?)" if e.verify_code == 9
               else f"it does not name {host} (`skyservo secrets init --san {host}` names it)"
               if e.verify_code in NAME_MISMATCH
               else f"it is not signed by the CA this client trusts (root_ca_certificate {ca}; another `secrets init`?)"
               if e.verify_code in OTHER_CA else e.verify_message)
        return f"this client refused the router's certificate: {why}"
    except ssl.SSLError as e:
        return _alert(str(e.reason), host, cert)
    except OSError as e:
        return f"the TLS handshake with {host} failed ({e.strerror or type(e).__name__})"


def _alert(reason: str, host: str, cert: str | None) -> str:
    said = reason.split("ALERT_")[-1].replace("_", " ").lower()
    mine = f"this client's certificate {cert}"
    if reason == "TLSV13_ALERT_CERTIFICATE_REQUIRED":
        return "the router requires a client certificate and this client presents none (connect_certificate, " \
               "connect_private_key: `skyservo secrets init DIR` writes them into DIR/IDENTITY.json5)"
    if reason == "SSLV3_ALERT_CERTIFICATE_EXPIRED":
        return f"the router refused {mine}: expired (TLS alert: {said})"
    if reason in NOT_OURS:
        return f"the router refused {mine}: not signed by the CA it trusts (another `secrets init`?; TLS alert: {said})"
    if any(r in reason for r in NOT_TLS):
        return f"{host} does not speak TLS on that port (a tcp/ router?)"
    return f"the TLS handshake failed: {said}"


def _speaks_tls(sock: socket.socket, host: str) -> bool:
    """Does what listens answer a TLS ClientHello (a tls/ router reached through tcp/)?"""
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname, ctx.verify_mode = False, ssl.CERT_NONE
    sock.settimeout(0.5)  # a Zenoh tcp/ router reads our ClientHello as the start of a frame, and waits
    try:
        with ctx.wrap_socket(sock, server_hostname=host):
            return True
    except ssl.SSLError as e:
        return "ALERT" in str(e.reason)  # it answered in TLS, refusing us
    except OSError:
        return False


def diagnose(conf: zenoh.Config, endpoint: str, config_file: str | None, timeout_s: float = 1.0) -> Why:
    """Why `conf` did not open a session on `endpoint`."""
    m = ENDPOINT.match(endpoint)
    if not m:
        return Why(OTHER, f"not checked: {endpoint} is neither tcp/ nor tls/")
    proto, host, port = m.group(1), m.group(2).strip("[]"), int(m.group(3))
    tls = _section(conf, "transport/link/tls") if proto == "tls" else {}
    own = own_certificate_problem(tls.get("connect_certificate"))
    also = f"; {own}" if own else ""
    try:
        sock = socket.create_connection((host, port), timeout_s)
    except ConnectionRefusedError:
        return Why(NO_ROUTER, f"nothing listens on {host}:{port}{also}")
    except socket.gaierror as e:
        return Why(NO_ROUTER, f"cannot resolve {host}: {e.strerror}{also}")
    except TimeoutError:
        return Why(NO_ROUTER, f"{host}:{port} did not answer within {timeout_s:g} s (a host that is down, a wrong "
                   f"address or a firewall){also}")
    except OSError as e:
        return Why(NO_ROUTER, f"cannot reach {host}:{port}: {e.strerror or e}{also}")
    with sock:
        if proto == "tls":
            refused = _handshake(sock, host, tls, timeout_s)
            if refused:
                return Why(TLS, refused + also)
            mine = certificate(tls["connect_certificate"]) if tls.get("connect_certificate") else None
            passed = "the TLS handshake passed" + (f" (the router accepted this client's certificate, CN "
                                                   f"{mine['cn']})" if mine else "")
        elif _speaks_tls(sock, host):
            return Why(TLS, f"{host}:{port} speaks TLS: connect to tls/{host}:{port} with a client config that holds "
                       "a certificate (--zenoh-config DIR/IDENTITY.json5 of `skyservo secrets init`)")
        else:
            passed = f"{host}:{port} accepts connections"
    user = _section(conf, "transport/auth/usrpwd").get("user")
    where = f"transport/auth/usrpwd in {config_file}" if config_file else "transport/auth/usrpwd"
    if user:
        return Why(AUTH, f"{passed}, but the router refused the session: user {user!r} is unknown to it or its "
                   f"password is wrong ({where}; the router's log says which), unless it refused for another "
                   "reason its log names")
    return Why(AUTH, f"{passed}, but the router refused the session: this client gives no user name and password "
               f"({where}), which the router probably requires, unless it refused for another reason its log names")
