"""A Zenoh router as a plain Python process (no zenohd binary exists on PyPI)."""
from __future__ import annotations

import argparse
import os
import signal
import threading

import zenoh

from common.bus import router_config


def main(argv=None):
    ap = argparse.ArgumentParser(prog="skyservo router", description="Run a Zenoh router (mode router, "
                                 "multicast scouting off) that every skyservo service connects to.")
    ap.add_argument("--listen", default="tcp/127.0.0.1:7447", help="endpoint to listen on")
    args = ap.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    session = zenoh.open(router_config(args.listen))
    print(f"router {session.info.zid()} listening on {args.listen}", flush=True)
    parent = os.getppid()
    while not stop.wait(1.0):
        if os.getppid() != parent:  # the launcher is gone: nobody will stop us
            break
    session.close()


if __name__ == "__main__":
    main()
