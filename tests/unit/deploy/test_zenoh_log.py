"""The router's reader of Zenoh's log (deploy/stack/zenoh_log.py), fed lines as eclipse-zenoh 1.10.2 writes
them (copied from a real router's log): what it counts, whom it names, and that a flood is counted in
full but logged within its budget. tests/integration/test_refusals.py runs it inside a real router."""
import logging

from deploy.stack.zenoh_log import KEEP, ZenohLog

T = "2026-12-20T20:14:42.520394Z"
ZID = "b61b642e8c8c1cf57039394517695a75"
SUBJECT = f"Interface(lo)+CertCommonName(camera)+Username(camera)+Transport(Tls)+{ZID}"
ACL = "zenoh::net::routing::interceptor::access_control"
ACCEPTED = (f"{T} DEBUG acc-0 ThreadId(06) zenoh_link_tls::unicast: Accepted TLS connection on 127.0.0.1:36403: "
            "127.0.0.1:52140. Common Name: control.")
BAD_PASSWORD = (f"{T} DEBUG acc-0 ThreadId(06) zenoh_transport::unicast::establishment::accept: UsrPwd extension - "
                "Recv OpenSyn. Invalid password. at /root/.cargo/git/checkouts/zenoh-9c599d5ef3e0480e/cc83980/io/"
                "zenoh-transport/src/unicast/establishment/ext/auth/usrpwd.rs:424.")
EXPIRED = (f"{T}  WARN acc-0 ThreadId(05) zenoh_link_tls::unicast: invalid peer certificate: certificate expired: "
           "verification time 1797797650 (UNIX), but certificate is not valid after 1797624843 (172807 seconds ago). "
           "Hint: increase the system open file limit.")
LINKED = (f"{T} DEBUG acc-0 ThreadId(06) zenoh_transport::unicast::establishment::accept: New transport link accepted "
          f"from {ZID} to 7bd0b1799d719a516076629e909f2845: TransportLinkUnicast {{ link: Link {{ src: "
          "tls/127.0.0.1:36403, dst: tls/127.0.0.1:47516, mtu: 49152, is_reliable: true }")
CACHING = [f"{T} TRACE  rx-1 ThreadId(10) {ACL}: ACL (ingress): caching permissions for `skyservo/uav1/control/command`"
           " ...",
           f"{T} TRACE  rx-1 ThreadId(10) {ACL}: {ZID} on {SUBJECT} is unauthorized to Query (ingress) on "
           "skyservo/uav1/control/command"]
INTERCEPTED = f"{T} TRACE  rx-1 ThreadId(10) zenoh::net::routing::interceptor: Msg intercepted!"


def put(key: str, thread: int = 10) -> list[str]:
    return [f"{T} TRACE  rx-1 ThreadId({thread}) {ACL}: Using cached result: {ZID} is unauthorized to Put (ingress) "
            f"on {key}", INTERCEPTED.replace("ThreadId(10)", f"ThreadId({thread})")]


class Lines(logging.Handler):
    def __init__(self):
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record):
        self.lines.append(record.getMessage())


def reader(**kw) -> tuple[ZenohLog, Lines, list[str]]:
    log = logging.getLogger(f"test_zenoh_log.{id(kw)}")
    log.propagate = False
    got, echoed = Lines(), []
    log.addHandler(got)
    return ZenohLog(log, echoed.append, **kw), got, echoed


def test_refusals_and_denials_are_counted_with_the_identity():
    zl, got, echoed = reader()
    for line in [ACCEPTED, BAD_PASSWORD, EXPIRED, LINKED, *CACHING, *put("skyservo/uav1/control/command")]:
        zl.feed(line)
    c = zl.as_dict()
    assert c["refused.auth"] == 1 and c["refused.auth.control"] == 1 and c["refused.tls"] == 1
    assert c["denied"] == 1 and c["denied.camera.put.ingress:skyservo/uav1/control/command"] == 1
    assert got.lines[0] == "refused a session (from 127.0.0.1:52140, certificate CN control): wrong password " \
                           "(1 refused so far)"
    assert "the client's certificate has expired" in got.lines[1] and "Hint" not in got.lines[1]
    assert got.lines[2] == "denied camera (127.0.0.1:47516): put on skyservo/uav1/control/command (1 so far)"
    assert echoed == []  # every one of those lines was ours


def test_a_decision_without_interception_is_no_denial():
    """The caching block evaluates every action ('is unauthorized to Query ...') before the message's own
    decision; only a decision followed by 'Msg intercepted!' on the same thread dropped a message."""
    zl, _, _ = reader()
    allowed = f"{T} TRACE  rx-1 ThreadId(10) {ACL}: Using cached result: {ZID} is authorized to Put (egress) on k"
    for line in [*CACHING, allowed, INTERCEPTED, put("k", thread=11)[0], INTERCEPTED]:
        zl.feed(line)
    assert "denied" not in zl.as_dict()


def test_a_flood_is_counted_in_full_but_logged_within_the_budget():
    zl, got, _ = reader(burst=5, per_s=0.0)
    zl.feed(CACHING[1])  # names the zid
    n = 20_000
    for i in range(n):
        for line in put(f"skyservo/uav1/x{i % (2 * KEEP)}"):
            zl.feed(line)
    c = zl.as_dict()
    assert c["denied"] == c["denied.camera"] == n
    assert len(c) <= KEEP + 4 and c["denied:other"] > 0  # made-up keys cannot grow the stats without bound
    assert len(got.lines) == 5 and c["log.suppressed"] > n / 2  # the rest: the same key again within the period


def test_other_lines_pass_on():
    zl, got, echoed = reader()
    warn = f"{T}  WARN net-0 ThreadId(03) zenoh::net::runtime::orchestrator: Unable to connect to tcp/10.0.0.1:7447"
    debug = f"{T} DEBUG net-0 ThreadId(03) zenoh::net::runtime::orchestrator: Try to add listener"
    for line in (warn, debug, "\x1b[2mnot zenoh at all\x1b[0m"):
        zl.feed(line)
    assert echoed == [warn, "not zenoh at all"] and got.lines == [] and zl.as_dict() == {}
