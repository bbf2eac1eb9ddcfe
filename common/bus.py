"""Zenoh set-up in one place: the router, client sessions, QoS per kind of data, liveliness.

Streams (frames, masks, flow, sensors) are latest-value: CongestionControl.DROP + express on
the publisher, a one-sample inbox on the subscriber, so a slow consumer sees the newest sample
and never a backlog. In lockstep, streams BLOCK instead: the sim waits for each answer, so no
backlog can form, and a frame dropped under a burst would cost a timeout and make the
result depend on the machine's speed. Commands are BLOCK with high priority: a setpoint is
never dropped.
Multicast scouting is off everywhere: parallel runs must never discover each other.
"""
from __future__ import annotations

import collections
import json
import struct
import threading
import time

import zenoh

from common import keys, topics
from common.config import DEFAULT_ROUTER
from common.diagnose import AUTH, NO_ROUTER, TLS, diagnose
from common.log import Counters
from common.messages import DecodeError, decode, encode


def router_config(endpoint: str | None, config_file: str | None = None) -> zenoh.Config:
    """Mode router, multicast scouting off, listening on `endpoint`; with a config file (a Zenoh
    JSON5 router config: TLS, authentication, access control), its own listen endpoints unless
    `endpoint` is given, and config.DEFAULT_ROUTER when it has none."""
    c = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    c.insert_json5("mode", '"router"')
    if endpoint is None:
        listed = json.loads(c.get_json("listen/endpoints")) if config_file else None
        # a router config may list endpoints per mode: {"router": [...]}
        listed = listed.get("router") if isinstance(listed, dict) else listed
        endpoint = None if listed else DEFAULT_ROUTER
    if endpoint is not None:
        c.insert_json5("listen/endpoints", json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


def client_config(cfg: dict) -> zenoh.Config:
    zc = cfg["zenoh"]
    c = zenoh.Config.from_file(zc["config_file"]) if zc.get("config_file") else zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([zc["router"]]))
    c.insert_json5("connect/timeout_ms", str(int(zc["connect_timeout_ms"])))
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


class RouterUnreachable(ConnectionError):
    """No Zenoh router answered at the configured endpoint within connect_timeout_ms."""


class SessionRefused(RouterUnreachable):
    """A router answered but refused this client (TLS or authentication): a RouterUnreachable, so that
    every caller that prints one line and exits 1 for one does so for this too. `kind` says which."""

    def __init__(self, text: str, kind: str):
        super().__init__(text)
        self.kind = kind


def open_session(cfg: dict) -> zenoh.Session:
    """A client session, or one line saying why not (common/diagnose.py): RouterUnreachable when nothing
    answers at the endpoint, SessionRefused when the router refused the TLS handshake or the session."""
    conf = client_config(cfg)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        zc = cfg["zenoh"]
        ep, waited = zc["router"], int(zc["connect_timeout_ms"])
        why = diagnose(conf, ep, zc.get("config_file"), timeout_s=min(1.0, max(0.2, waited / 1000)))
        if why.kind in (TLS, AUTH):
            raise SessionRefused(f"the Zenoh router at {ep} refused this client ({why.kind}): {why.text}",
                                 why.kind) from None
        said = why.text if why.kind == NO_ROUTER else str(e).split(" at ")[0]
        raise RouterUnreachable(f"no Zenoh router at {ep} ({said}; waited {waited} ms; start one with "
                                f"`skyservo router --listen {ep}`, or pass --router)") from None


class Publisher:
    """Puts encoded messages; the attachment carries the wall-clock send time, so every subscriber can
    report transport latency (decode included) whatever time base the message stamps use."""

    def __init__(self, pub: zenoh.Publisher, counters: Counters, topic: str):
        self._pub, self._counters, self._sent = pub, counters, f"sent.{topic}"

    def send(self, msg) -> None:
        payload = encode(msg)
        self._pub.put(payload, attachment=struct.pack("<q", time.time_ns()))
        self._counters.inc(self._sent)  # against the subscribers' received.<topic>: nothing lost, nothing added


class Inbox:
    """Zenoh callback handler: decodes each sample on arrival and keeps the newest `size` valid
    messages, then wakes the service loop, which sleeps on one event instead of polling every
    subscription (that polling cost each idle service 6 % of a core). Decoding here, before a
    sample takes a place, means garbage is counted and dropped and can never push a valid message
    out of a one-message inbox. A full inbox drops its oldest message, counted, and never blocks
    Zenoh's receive thread."""

    def __init__(self, size: int, wake: threading.Event, counters: Counters, topic: str, cls: type):
        self._q: collections.deque = collections.deque(maxlen=size)
        self._wake, self._counters, self._topic, self._cls = wake, counters, topic, cls

    def __call__(self, sample) -> None:
        arrived = (time.monotonic(), time.time_ns())  # for whoever must act on it
        try:
            msg = decode(sample.payload.to_bytes(), self._cls)
        except DecodeError as e:
            self._counters.reject(self._topic, str(e))
            return
        self._counters.inc(f"received.{self._topic}")
        att = sample.attachment
        if att is not None:
            raw = att.to_bytes()
            if len(raw) == 8:
                self._counters.time_ms(f"transport.{self._topic}", (arrived[1] - struct.unpack("<q", raw)[0]) * 1e-6)
        if len(self._q) == self._q.maxlen:
            self._counters.inc(f"dropped.{self._topic}")
        self._q.append((msg, arrived))
        self._wake.set()

    def try_recv(self):
        try:
            return self._q.popleft()
        except IndexError:
            return None


class Subscription:
    """Typed subscription over an Inbox: only valid messages ever wait in it."""

    def __init__(self, sub: zenoh.Subscriber, inbox: Inbox):
        self._sub, self._inbox = sub, inbox  # the subscriber is held: undeclared when this is dropped

    def poll(self):
        """Oldest waiting message, or None."""
        got = self._inbox.try_recv()
        return None if got is None else got[0]

    def poll_timed(self):
        """(message, (arrival time.monotonic(), arrival time.time_ns())), or None."""
        return self._inbox.try_recv()

    def drain(self) -> list:
        return [m for m, _ in self.drain_timed()]

    def drain_timed(self) -> list:
        out = []
        while (m := self.poll_timed()) is not None:
            out.append(m)
        return out


class Bus:
    """One client session of one service for one vehicle."""

    def __init__(self, cfg: dict, service: str, counters: Counters):
        self.vehicle = cfg["vehicle"]
        self.service = service
        self.counters = counters
        self.lockstep = cfg["timing"]["mode"] == "lockstep"
        self.session = open_session(cfg)
        self.wake = threading.Event()
        self._token: zenoh.LivelinessToken | None = None

    def key(self, topic: str) -> str:
        return keys.key(self.vehicle, topic)

    def _may(self, verb: str, topic: str) -> None:
        """A service declares only what its role's rights allow: the router's access control is made
        from the same table (common/topics.py TOPICS), so a use missing there fails here, loudly, first."""
        if self.service in topics.SERVICES and not topics.allowed(self.service, verb, topic):
            raise PermissionError(f"{self.service} may not {verb} {topics.TOPICS[topic].key}: add the right to "
                                  "its row in common/topics.py TOPICS (the router's access control is generated "
                                  "from it)")

    def serve(self, topic: str, handler) -> zenoh.Queryable:
        self._may("serve", topic)
        return self.session.declare_queryable(self.key(topic), handler)

    def ask(self, topic: str, timeout_s: float, parameters: str = ""):
        """Replies to a query on `topic` (an iterator, as zenoh's get)."""
        self._may("ask", topic)
        sel = self.key(topic) + (f"?{parameters}" if parameters else "")
        return self.session.get(sel, timeout=timeout_s)

    def announce(self) -> None:
        """Declare the liveliness token once every subscription exists: then the launcher may start."""
        self._token = self.session.liveliness().declare_token(keys.alive(self.vehicle, self.service))

    def stream(self, topic: str) -> Publisher:
        self._may("put", topic)
        cc = zenoh.CongestionControl.BLOCK if self.lockstep else zenoh.CongestionControl.DROP
        return Publisher(self.session.declare_publisher(self.key(topic), congestion_control=cc, express=True),
                         self.counters, topic)

    def command(self, topic: str) -> Publisher:
        self._may("put", topic)
        return Publisher(self.session.declare_publisher(
            self.key(topic), congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.INTERACTIVE_HIGH, express=True), self.counters, topic)

    def latest(self, topic: str, cls: type) -> Subscription:
        return self._subscribe(topic, cls, 1)

    def queue(self, topic: str, cls: type, size: int = 256) -> Subscription:
        return self._subscribe(topic, cls, size)

    def _subscribe(self, topic: str, cls: type, size: int) -> Subscription:
        self._may("sub", topic)
        if cls is not topics.TOPICS[topic].type:  # every sample would be rejected: say so at start-up instead
            raise TypeError(f"{topic} carries {topics.TOPICS[topic].type.__name__}, not {cls.__name__} "
                            "(common/topics.py TOPICS)")
        inbox = Inbox(size, self.wake, self.counters, topic, cls)
        return Subscription(self.session.declare_subscriber(self.key(topic), inbox), inbox)

    def wait(self, timeout_s: float) -> bool:
        """Sleep until a sample arrives on any subscription (or timeout_s). Poll after it returns:
        a sample that arrives while the caller works sets the event again, so none is missed."""
        woken = self.wake.wait(timeout_s)
        self.wake.clear()
        return woken

    def wait_until(self, deadline: float, step_s: float = 0.05) -> None:
        """wait() toward a time.monotonic() deadline, in steps short enough to notice a stop."""
        self.wait(max(0.0, min(step_s, deadline - time.monotonic())))

    def close(self) -> None:
        if self._token is not None:
            self._token.undeclare()
        self.session.close()


def wait_for_tokens(session: zenoh.Session, vehicle: str, services: list[str], timeout_s: float) -> set[str]:
    """Block until every service's liveliness token is up; returns those still missing on timeout."""
    missing = set(services)
    deadline = time.monotonic() + timeout_s
    while missing and time.monotonic() < deadline:
        for reply in session.liveliness().get(keys.alive_prefix(vehicle), timeout=1.0):
            if reply.ok is not None:
                missing.discard(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        if missing:
            time.sleep(0.1)
    return missing
