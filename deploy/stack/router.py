"""A Zenoh router as a plain Python process (no zenohd binary exists on PyPI). It logs and counts every
connection it refused and every message its access control denied (deploy/stack/zenoh_log.py), and
answers <vehicle>/router/stats with those counts."""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
import threading
import time

import zenoh

from common import config, keys, scheduling, topics
from common.bus import router_config
from common.config import DEFAULT_ROUTER
from common.log import setup
from common.messages import Header, Stats, encode
from common.service import set_from_signal
from deploy.stack.zenoh_log import ZenohLog, capture

ENDPOINT = re.compile(r"^[a-z][a-z0-9+-]*/\S+$")  # Zenoh's <protocol>/<address>[?metadata][#config]


def zenoh_reason(e: Exception) -> str:
    """A Zenoh error on one line, without the Rust source locations it carries."""
    text = re.sub(r" at /\S+?\.rs:\d+\.?", "", str(e))
    text = re.sub(r"^\w+Err\(Message \{ msg: \"(.*?)\".*$", r"\1", text, flags=re.S)
    text = re.sub(r": \[(.*)\]", r": \1", text)  # "listener bound to X: [X: reason]"
    return " ".join(text.split()).strip(" .")


LOOPBACK = re.compile(r"^[a-z0-9+-]+/(127\.\d+\.\d+\.\d+|\[::1\]|localhost):\d+$")


def insecure_reasons(conf: zenoh.Config, listen: list[str]) -> list[str]:
    """Why this router would let an unauthenticated or unauthorised client in beyond loopback
    (empty: every listener is on loopback, or it is tls/ with authentication and a default-deny ACL)."""
    outside = [e for e in listen if not LOOPBACK.match(e.split("?")[0].split("#")[0])]
    if not outside:
        return []

    def get(path: str):
        return json.loads(conf.get_json(path))

    why = [f"{e} is not tls/" for e in outside if not e.startswith("tls/")]
    tls, acl = get("transport/link/tls"), get("access_control")
    if not (tls.get("enable_mtls") or get("transport/auth/usrpwd").get("dictionary_file")):
        why.append("no authentication (neither mutual TLS nor a user/password dictionary)")
    if not (acl.get("enabled") and acl.get("default_permission") == "deny"):
        why.append("no default-deny access control")
    return why


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The router's options: here, and under `skyservo router`."""
    ap.add_argument("--listen", default=None, metavar="ENDPOINT",
                    help="endpoint to listen on, PROTOCOL/ADDRESS (default: the --config file's, else "
                    f"{DEFAULT_ROUTER})")
    ap.add_argument("--config", metavar="FILE", help="a Zenoh JSON5 router config (listen endpoints, TLS, "
                    "authentication, access control: `skyservo secrets init` makes one); mode router and multicast "
                    "scouting off are always applied")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a setting over $SKYSERVO_CONFIG's (repeatable), e.g. --set scheduling.nice=-5")
    ap.add_argument("--insecure", action="store_true", help="listen beyond loopback without TLS, authentication "
                    "or access control anyway (anyone who reaches the port can then fly the vehicle)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="skyservo router", description="Run a Zenoh router (mode router, "
                                 "multicast scouting off) that every skyservo service connects to.")
    add_arguments(ap)
    return run(ap.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    if args.listen is not None and not ENDPOINT.match(args.listen):
        print(f"router: --listen {args.listen}: expected PROTOCOL/ADDRESS, e.g. {DEFAULT_ROUTER}", file=sys.stderr)
        return 2
    try:
        conf = router_config(args.listen, args.config)
    except (OSError, zenoh.ZError, ValueError) as e:
        print(f"router: --config {args.config}: {zenoh_reason(e)}", file=sys.stderr)
        return 2
    listen = json.loads(conf.get_json("listen/endpoints"))
    listen = listen.get("router", []) if isinstance(listen, dict) else listen
    where = ", ".join(listen)
    why = insecure_reasons(conf, listen)
    if why and not args.insecure:
        print(f"router: refusing to listen on {where}: {'; '.join(why)}. Make credentials with `skyservo secrets "
              "init DIR --endpoint tls/HOST:7447` and run `skyservo router --config DIR/router.json5`, or pass "
              "--insecure", file=sys.stderr)
        return 2
    if why:
        print(f"router: WARNING: INSECURE: {'; '.join(why)}: anyone who reaches {where} can command the vehicle",
              file=sys.stderr, flush=True)
    try:  # every message crosses the router: it is first in the chain's scheduling
        cfg = config.load(None, args.set)
        scheduled = scheduling.apply(cfg, topics.ROUTER)  # before zenoh.open starts its threads
    except config.ConfigError as e:
        for line in e.lines:
            print(f"router: bad config: {line}", file=sys.stderr)
        return 2
    except scheduling.Refused as e:
        print(f"router: cannot start: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: set_from_signal(stop))
    signal.signal(signal.SIGINT, lambda *_: set_from_signal(stop))
    log = setup(topics.ROUTER)
    zlog = capture(bool(json.loads(conf.get_json("access_control")).get("enabled")), log)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as e:
        print(f"router: cannot listen on {where}: {zenoh_reason(e)}", file=sys.stderr)
        return 1
    stats_q = session.declare_queryable(keys.stats("*", topics.ROUTER), lambda q: _answer_stats(q, zlog))
    print(f"router {session.info.zid()} listening on {where}", flush=True)
    if scheduled:  # once up: a router that cannot listen says so in one line, and "listening" comes first
        log.info("scheduling: %s", scheduled)
    parent = os.getppid()
    while not stop.wait(1.0):
        if os.getppid() != parent:  # the launcher is gone: nobody will stop us
            break
    stats_q.undeclare()
    session.close()
    return 0


def _answer_stats(query, zlog: ZenohLog) -> None:
    """The refusal and denial counts, for whichever vehicle asks (the router serves them all)."""
    key = str(query.key_expr)
    msg = Stats(header=Header(key.split("/")[1], 0, time.time_ns(), topics.ROUTER), service=topics.ROUTER,
                counters=zlog.as_dict())
    query.reply(key, encode(msg))


if __name__ == "__main__":
    sys.exit(main())
