"""`python -m deploy.security.attack`: what a client with a valid but unprivileged identity (or none at all)
would try against a flying vehicle: velocity commands, setpoints, goals and engage requests, each
well formed and freshly stamped, at a steady rate. Used by the security tests and by the compose
test's rogue container; against a secure router none of it may reach a service.

It prints what it sent, then what was delivered: a message counts as delivered when Zenoh showed this
session a subscriber for it as it was put (the publisher's matching status: the router's generated
access control hides from an identity every subscriber it may not reach, and drops whatever it puts
there), and says of each kind never delivered whether the identity's role may put it
(deploy/security/rights.py). The services' counters stay the ground truth (deploy/stack/mission.py traffic).
"""
from __future__ import annotations

import argparse
import sys
import time

import zenoh

from common import config, keys
from common.bus import RouterUnreachable, SessionRefused, client_config, open_session
from common.messages import Goal, Header, VehicleRequest, VelocityCommand, encode
from deploy.security.rights import Identity, identity

EXIT_CODES = ("Exit codes: 0 nothing got through (refused at open, or no message delivered); 1 some messages "
              "were delivered; 2 a bad option or config; 3 nothing was tested (no router at the endpoint).")

# what each message would do if it got through: climb at 3 m/s, fly to a goal 5 km away, take over
CLIMB = dict(vx=0.0, vy=0.0, vz=-3.0, yaw_rate=0.0, mode="goal")


def _matching(pub: zenoh.Publisher) -> bool:
    return pub.matching_status.matching  # type: ignore[attr-defined]  # the 1.10 stub says bool: it is a MatchingStatus


def attack(session: zenoh.Session, vehicle: str, n_commands: int = 1000, n_setpoints: int = 1000,
           n_goals: int = 100, n_requests: int = 100, rate_hz: float = 200.0, delivered: dict | None = None) -> dict:
    """Put every message kind interleaved at `rate_hz`, stamped on the wall clock; returns how many
    of each were put, and counts into `delivered` those put while a subscriber matched."""
    want = {"command": n_commands, "setpoint": n_setpoints, "goal": n_goals, "vehicle_request": n_requests}
    sent = dict.fromkeys(want, 0)
    got = dict.fromkeys(want, 0)
    pubs = {t: session.declare_publisher(keys.key(vehicle, t), congestion_control=zenoh.CongestionControl.DROP)
            for t in want}
    deadline = time.monotonic() + 0.5  # the router's answer to the publishers' interest: until then none matches
    while not all(_matching(p) for p in pubs.values()) and time.monotonic() < deadline:
        time.sleep(0.02)
    period, nxt = 1.0 / rate_hz, time.monotonic()
    seq = 10**9  # far from any genuine sequence number
    while any(sent[t] < n for t, n in want.items()):
        for topic in [t for t, n in want.items() if sent[t] < n]:
            seq += 1
            hdr = Header(vehicle, seq, time.time_ns(), "attack")
            if topic in ("command", "setpoint"):
                msg = VelocityCommand(header=hdr, answers_seq=-1, **CLIMB)
            elif topic == "goal":
                msg = Goal(header=hdr, lat_deg=47.42, lon_deg=8.55, alt_amsl=450.0, radius_m=3.0)
            else:
                msg = VehicleRequest(header=hdr, action="engage")
            got[topic] += _matching(pubs[topic])
            pubs[topic].put(encode(msg))
            sent[topic] += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
    for p in pubs.values():
        p.undeclare()
    if delivered is not None:
        delivered.update(got)
    return sent


def verdict(sent: dict, delivered: dict, who: Identity, vehicle: str) -> str:
    """One line: how many were delivered, and for each kind that was not, whether its role may put it."""
    total, n = sum(sent.values()), sum(delivered.values())
    name = who.name or "this unauthenticated client"
    got: list[str] = []
    denied: list[str] = []
    unheard: list[str] = []
    unknown: list[str] = []
    for t, k in sent.items():
        if delivered.get(t):
            got.append(f"{t} {delivered[t]}")
        elif k:
            {True: unheard, False: denied, None: unknown}[who.may("put", vehicle, keys.key(vehicle, t))].append(t)
    parts = [f"reached a subscriber: {', '.join(got)}"] if got else []
    if denied:
        parts.append(f"denied by the router's access control ({name} may not put {', '.join(denied)}"
                     + (f"; {who.note}" if who.note else "") + ")")
    if unheard:
        parts.append(f"no subscriber of {', '.join(unheard)} ({name} may put them: nothing listened)")
    if unknown:
        parts.append(f"no subscriber of {', '.join(unknown)} visible to {name} (the access control hides it, or "
                     "nothing listened)")
    return f"attack: delivered {n or 'none'} of {total}: " + "; ".join(parts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.security.attack", description=__doc__.split("\n\n")[0],
                                 epilog=EXIT_CODES)
    config.add_arguments(ap)
    ap.add_argument("--commands", type=int, default=1000)
    ap.add_argument("--setpoints", type=int, default=1000)
    ap.add_argument("--goals", type=int, default=100)
    ap.add_argument("--requests", type=int, default=100)
    ap.add_argument("--rate", type=float, default=200.0, help="messages per second, all kinds together")
    args = ap.parse_args(argv)
    try:
        cfg = config.from_args(args)
        conf = client_config(cfg)
    except (config.ConfigError, OSError, zenoh.ZError) as e:
        print(f"attack: bad config: {e}", file=sys.stderr)
        return 2
    try:
        session = open_session(cfg)
    except SessionRefused as e:
        print(f"attack: refused at open: {e}", flush=True)
        return 0
    except RouterUnreachable as e:
        print(f"attack: nothing tested: {e}", file=sys.stderr, flush=True)
        return 3
    delivered: dict = {}
    try:
        sent = attack(session, cfg["vehicle"], args.commands, args.setpoints, args.goals, args.requests, args.rate,
                      delivered)
    finally:
        session.close()
    print("attack: sent " + ", ".join(f"{n} {t}" for t, n in sent.items()), flush=True)  # compose_test.sh reads it
    print(verdict(sent, delivered, identity(conf), cfg["vehicle"]), flush=True)
    return 1 if any(delivered.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
