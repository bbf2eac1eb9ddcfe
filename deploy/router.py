"""A Zenoh router as a plain Python process (no zenohd binary exists on PyPI)."""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
import threading

import zenoh

from common.bus import router_config

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
ENDPOINT = re.compile(r"^[a-z][a-z0-9+-]*/\S+$")  # Zenoh's <protocol>/<address>[?metadata][#config]


def zenoh_reason(e: Exception) -> str:
    """A Zenoh error on one line, without the Rust source locations it carries."""
    text = re.sub(r" at /\S+?\.rs:\d+\.?", "", str(e))
    text = re.sub(r"^\w+Err\(Message \{ msg: \"(.*?)\".*$", r"\1", text, flags=re.S)
    text = re.sub(r": \[(.*)\]", r": \1", text)  # "listener bound to X: [X: reason]"
    return " ".join(text.split()).strip(" .")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="skyservo router", description="Run a Zenoh router (mode router, "
                                 "multicast scouting off) that every skyservo service connects to.")
    ap.add_argument("--listen", default=None, metavar="ENDPOINT",
                    help=f"endpoint to listen on, PROTOCOL/ADDRESS (default: the --config file's listen/endpoints, "
                    f"else {DEFAULT_LISTEN})")
    ap.add_argument("--config", metavar="FILE", help="a Zenoh JSON5 router config (listen endpoints, and later TLS, "
                    "authentication, access control); mode router and multicast scouting off are always applied")
    args = ap.parse_args(argv)
    if args.listen is not None and not ENDPOINT.match(args.listen):
        print(f"router: --listen {args.listen}: expected PROTOCOL/ADDRESS, e.g. {DEFAULT_LISTEN}", file=sys.stderr)
        return 2
    try:
        conf = router_config(args.listen, args.config, default_listen=DEFAULT_LISTEN)
    except (OSError, zenoh.ZError, ValueError) as e:
        print(f"router: --config {args.config}: {zenoh_reason(e)}", file=sys.stderr)
        return 2
    listen = json.loads(conf.get_json("listen/endpoints"))
    where = ", ".join(listen.get("router", []) if isinstance(listen, dict) else listen)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as e:
        print(f"router: cannot listen on {where}: {zenoh_reason(e)}", file=sys.stderr)
        return 1
    print(f"router {session.info.zid()} listening on {where}", flush=True)
    parent = os.getppid()
    while not stop.wait(1.0):
        if os.getppid() != parent:  # the launcher is gone: nobody will stop us
            break
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
