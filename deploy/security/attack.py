"""`python -m deploy.security.attack`: what a client with a valid but unprivileged identity (or none at all)
would try against a flying vehicle: velocity commands, setpoints, goals and engage requests, each
well formed and freshly stamped, at a steady rate. Used by the security tests and by the compose
test's rogue container; against a secure router none of it may reach a service.

It prints what it sent and exits 0; whether anything arrived is for the services' counters to say.
"""
from __future__ import annotations

import argparse
import sys
import time

import zenoh

from common import config, keys
from common.bus import RouterUnreachable, open_session
from common.messages import Goal, Header, VehicleRequest, VelocityCommand, encode

# what each message would do if it got through: climb at 3 m/s, fly to a goal 5 km away, take over
CLIMB = dict(vx=0.0, vy=0.0, vz=-3.0, yaw_rate=0.0, mode="goal")


def attack(session: zenoh.Session, vehicle: str, n_commands: int = 1000, n_setpoints: int = 1000,
           n_goals: int = 100, n_requests: int = 100, rate_hz: float = 200.0) -> dict:
    """Put every message kind interleaved at `rate_hz`, stamped on the wall clock; returns how many
    of each were put."""
    want = {"command": n_commands, "setpoint": n_setpoints, "goal": n_goals, "vehicle_request": n_requests}
    sent = dict.fromkeys(want, 0)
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
            session.put(keys.key(vehicle, topic), encode(msg), congestion_control=zenoh.CongestionControl.DROP)
            sent[topic] += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
    return sent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.security.attack", description=__doc__.split("\n\n")[0])
    config.add_arguments(ap)
    ap.add_argument("--commands", type=int, default=1000)
    ap.add_argument("--setpoints", type=int, default=1000)
    ap.add_argument("--goals", type=int, default=100)
    ap.add_argument("--requests", type=int, default=100)
    ap.add_argument("--rate", type=float, default=200.0, help="messages per second, all kinds together")
    args = ap.parse_args(argv)
    cfg = config.from_args(args)
    try:
        session = open_session(cfg)
    except RouterUnreachable as e:
        print(f"attack: refused at open: {e}", flush=True)
        return 0  # being refused is a result too
    try:
        sent = attack(session, cfg["vehicle"], args.commands, args.setpoints, args.goals, args.requests, args.rate)
    finally:
        session.close()
    print("attack: sent " + ", ".join(f"{n} {t}" for t, n in sent.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
