"""What the router refused and denied, read from Zenoh's own log: its Python session reports none of it.

Zenoh writes its Rust log to the process's fd 1 (zenoh.init_log_from_env_or: a tracing subscriber on
stdout, not Python's logging). In eclipse-zenoh 1.10 a refused TLS handshake is a WARN of
zenoh_link_tls::unicast that names no peer; a refused user name or password a DEBUG of
zenoh_transport::unicast::establishment::accept, after the same thread's "Accepted TLS connection on
A: PEER. Common Name: CN."; every access-control decision a TRACE of
zenoh::net::routing::interceptor::access_control, and a message it drops is followed on the same
thread by "Msg intercepted!". So the router points fd 1 at a pipe before Zenoh starts (capture), and
ZenohLog reads it: every refusal and denial is counted for the router's stats, each kind logged at
most once per period with its count, all within a line budget that a flood cannot outrun.
"""
from __future__ import annotations

import collections
import logging
import os
import re
import sys
import threading
import time
from collections.abc import Callable

import zenoh

TARGETS = ("zenoh_link_tls::unicast=debug,zenoh_link_tcp::unicast=debug,"
           "zenoh_transport::unicast::establishment::accept=debug")
ACL_TARGET = "zenoh::net::routing::interceptor=trace"  # every message's decision: only when the ACL is on
LINE = re.compile(r"^\S+\s+(TRACE|DEBUG|INFO|WARN|ERROR)\s.*?ThreadId\((\d+)\)\s.*?\b(zenoh\w*(?:::\w+)*): (.*)$")
ANSI = re.compile(r"\x1b\[[0-9;]*m")
ACCEPTED = re.compile(r"^Accepted T\w+ connection on \S+: (\S+?)\.?(?: Common Name: (.*?)\.)?$")
LINKED = re.compile(r"^New transport link accepted from (\w+) to .*?\bdst: \w+/([^,\s]+)")
DECISION = re.compile(r"^(?:Using cached result: )?(\w+)(?: on (\S+))? is (un)?authorized to (.+?) "
                      r"\((ingress|egress)\) on (\S+)$")
USRPWD = {"Invalid password": "wrong password", "Invalid user": "unknown user",
          "Expected extension": "no user name and password given"}
KEEP = 4096  # peers and names remembered, detailed counters kept: bounded whatever a client sends


def _tls_reason(text: str) -> str:
    text = text.split(". Hint:")[0]
    if "peer sent no certificates" in text:
        return "the client presented no certificate"
    if "invalid peer certificate: certificate expired" in text:
        return "the client's certificate has expired"
    if re.search(r"invalid peer certificate: (BadSignature|UnknownIssuer)", text):
        return "the client's certificate is not signed by this router's CA"
    if "received fatal alert: CertificateExpired" in text:
        return "the client refused this router's certificate: expired"
    if re.search(r"received fatal alert: (DecryptError|UnknownCA|BadCertificate)", text):
        return "the client refused this router's certificate: not signed by the CA it trusts"
    return text


class ZenohLog:
    """Reads Zenoh's log lines: counts refusals and denials, logs them rate-limited, passes the rest on."""

    def __init__(self, log: logging.Logger, echo: Callable[[str], None], echo_debug: bool = False,
                 period_s: float = 10.0, burst: int = 30, per_s: float = 0.5):
        self.log, self._echo, self._echo_debug = log, echo, echo_debug
        self.period_s, self._burst, self._per_s = period_s, burst, per_s
        self.counts: collections.Counter = collections.Counter()
        self._lock = threading.Lock()  # the stats queryable reads from a Zenoh thread
        self._accepted: dict[str, tuple[str, str | None]] = {}  # thread -> (peer, certificate CN)
        self._pending: dict[str, tuple] = {}  # thread -> its last access-control denial
        self._peer: dict[str, str] = {}  # zid -> peer address
        self._who: dict[str, str] = {}  # zid -> authenticated name
        self._last: dict[str, float] = {}
        self._tokens, self._t, self._suppressed = float(burst), time.monotonic(), 0

    def as_dict(self) -> dict:
        with self._lock:
            return dict(self.counts)

    def feed(self, raw: str) -> None:
        line = ANSI.sub("", raw)
        m = LINE.match(line)
        if not m:
            self._echo(line)  # not Zenoh's: whatever else wrote to fd 1
            return
        level, thread, target, text = m.groups()
        if not self._take(thread, target, level, text) and (level in ("WARN", "ERROR") or self._echo_debug):
            self._echo(line)

    def _take(self, thread: str, target: str, level: str, text: str) -> bool:
        """Handle one of the lines we asked for; False for a line to pass on."""
        if target.startswith(("zenoh_link_tls", "zenoh_link_tcp")) and (a := ACCEPTED.match(text)):
            self._accepted[thread] = (a.group(1), a.group(2))
            return True
        if target.startswith("zenoh_link_tls") and level == "WARN":
            self._refused("tls", None, _tls_reason(text), "Zenoh names no peer for a failed handshake")
            return True
        if target.endswith("establishment::accept"):
            if text.startswith("UsrPwd extension"):
                said = re.sub(r" at /\S+$", "", text).rstrip(".").split(". ")[-1]
                peer, cn = self._accepted.get(thread, ("?", None))
                self._refused("auth", cn or peer.rsplit(":", 1)[0], USRPWD.get(said, said),
                              f"from {peer}" + (f", certificate CN {cn}" if cn else ""))
            elif (link := LINKED.match(text)) and len(self._peer) < KEEP:
                self._peer[link.group(1)] = link.group(2)
            return level not in ("WARN", "ERROR")
        if target.endswith("access_control"):
            d = DECISION.match(text)
            if d:
                zid, subject, un, action, flow, key = d.groups()
                if subject and zid not in self._who and len(self._who) < KEEP:
                    self._who[zid] = _name(subject, zid)
                self._pending[thread] = (zid, action, flow, key) if un else ()
            return True
        if target == "zenoh::net::routing::interceptor" and text.startswith("Msg intercepted"):
            if denied := self._pending.pop(thread, ()):
                self._denied(*denied)
            return True
        return False

    def _refused(self, kind: str, who: str | None, reason: str, where: str) -> None:
        with self._lock:
            self.counts[f"refused.{kind}"] += 1
            if who:
                self._bounded(f"refused.{kind}.{who}")
            n = self.counts[f"refused.{kind}"]
        what = "a TLS connection" if kind == "tls" else "a session"
        self._say(f"refused.{kind}.{who}.{reason}", f"refused {what} ({where}): {reason} ({n} refused so far)")

    def _denied(self, zid: str, action: str, flow: str, key: str) -> None:
        who = self._who.get(zid, f"zid {zid}")
        verb = re.sub(r"\W+", "_", action.lower())
        with self._lock:
            self.counts["denied"] += 1
            self.counts[f"denied.{who}"] += 1
            n = self._bounded(f"denied.{who}.{verb}.{flow}:{key}")
        peer = f" ({self._peer[zid]})" if zid in self._peer else ""
        what = f"{verb} on {key}" + (" withheld from it" if flow == "egress" else "")
        self._say(f"denied.{who}.{verb}.{flow}:{key}", f"denied {who}{peer}: {what} ({n} so far)")

    def _bounded(self, name: str) -> int:
        """Count a detailed counter; past KEEP of them, into its kind's `:other` (a flood of made-up keys)."""
        if name not in self.counts and len(self.counts) >= KEEP:
            name = name.split(".")[0] + ":other"
        self.counts[name] += 1
        return self.counts[name]

    def _say(self, reason: str, text: str) -> None:
        """Once per reason and period, and within the budget: `burst` lines, then `per_s` a second."""
        now = time.monotonic()
        with self._lock:
            if len(self._last) >= KEEP and reason not in self._last:
                reason = reason.split(".")[0]
            if now - self._last.get(reason, -1e9) < self.period_s:
                return
            self._tokens = min(self._burst, self._tokens + (now - self._t) * self._per_s)
            self._t = now
            if self._tokens < 1:
                self._suppressed += 1
                self.counts["log.suppressed"] += 1
                return
            self._tokens -= 1
            self._last[reason] = now
            quiet, self._suppressed = self._suppressed, 0
        self.log.warning("%s%s", text, f" [{quiet} lines not logged: a flood; the stats count all]" if quiet else "")


def _name(subject: str, zid: str) -> str:
    """The identity in an ACL subject, Interface(lo)+CertCommonName(cn)+Username(user)+...+zid."""
    cn = re.search(r"CertCommonName\(([^)]*)\)", subject)
    user = re.search(r"Username\(([^)]*)\)", subject)
    names = [g.group(1) for g in (cn, user) if g]
    if not names:
        return f"zid {zid}"
    return names[0] if len(set(names)) == 1 else f"{names[0]} (user {names[1]})"


def capture(acl: bool, log: logging.Logger) -> ZenohLog:
    """Start Zenoh's log on a pipe in place of fd 1, read by a ZenohLog; Python's stdout keeps the real fd 1.
    A RUST_LOG of the caller's is kept, and what it asks for is passed on to stderr."""
    user = os.environ.get("RUST_LOG", "")
    ours = TARGETS + ("," + ACL_TARGET if acl else "")
    os.environ["RUST_LOG"] = f"{user},{ours}" if user else f"error,{ours}"  # as quiet as before, but our targets
    os.environ["NO_COLOR"] = "1"  # zenoh colours its lines even into a pipe
    sys.stdout.flush()
    real = os.dup(1)
    r, w = os.pipe()
    os.dup2(w, 1)
    os.close(w)
    sys.stdout = os.fdopen(real, "w", buffering=1)

    def echo(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    zl = ZenohLog(log, echo, echo_debug=bool(user))

    def pump() -> None:
        with os.fdopen(r, "rb") as f:
            for raw in f:
                try:
                    zl.feed(raw.decode("utf-8", "replace").rstrip("\n"))
                except Exception as e:  # noqa: BLE001  (a dead reader would fill the pipe and stall Zenoh)
                    zl.counts["log.unread"] += 1
                    if zl.counts["log.unread"] <= 3:
                        log.error("zenoh log line not understood (%s: %s): %.200s", type(e).__name__, e, raw)

    threading.Thread(target=pump, name="zenoh-log", daemon=True).start()
    zenoh.try_init_log_from_env()
    return zl
