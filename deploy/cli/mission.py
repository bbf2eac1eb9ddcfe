"""`skyservo health | mission`: a service's liveliness as an exit code, and one flight against services
already running elsewhere (deploy/stack/mission.py)."""
from __future__ import annotations

import argparse

from common import topics
from common.config import add_arguments as config_arguments
from deploy.args import positive

HEALTHY = topics.SERVICES + (topics.ROUTER,)  # what has a liveliness token, and the router


def service_name(text: str) -> str:
    """argparse type: a service `skyservo health` can check, else a usage error naming them all."""
    if text not in HEALTHY:
        raise argparse.ArgumentTypeError(f"unknown service {text!r}; services: {', '.join(HEALTHY)}")
    return text


def _health(args, cfg) -> int:
    from deploy.stack import mission
    return mission.health(args, cfg)


def _mission(args, cfg) -> int:
    from deploy.stack import mission
    return mission.mission(args, cfg)


def add_parsers(sub) -> dict:
    """Register health and mission; returns each command's function."""
    h = sub.add_parser("health",
                       help="exit 0 while a service answers and is not stalled, 1 otherwise (a healthcheck)",
                       description="Exit 0 while SERVICE answers its stats query and is not stalled (its main loop "
                       "turned, and its newest input became a frame, within 15 s), 1 otherwise (no answer, a stall, "
                       "no router, or a router that refused this client: the line says which), within about "
                       "--timeout seconds. SERVICE `router`: healthy when a client session opens; it also prints "
                       "the connections the router refused and the messages it denied, when this identity may ask.")
    h.add_argument("service", metavar="SERVICE", type=service_name, help=", ".join(HEALTHY))
    h.add_argument("--timeout", type=positive, default=2.0, help="seconds for the whole check")
    h.add_argument("--stall-s", dest="stall_s", type=positive, metavar="S",
                   help="a main loop still, or an input without its frame, this long is a stall (default 15: a "
                   "lockstep wait of 10 s plus a loaded machine's margin)")
    h.add_argument("-q", "--quiet", action="store_true", help="no output, the exit code only")
    config_arguments(h)
    m = sub.add_parser("mission",
                       help="fly one scene against services already running (a compose stack, other hosts)",
                       description="Wait for the services' liveliness tokens, publish the scene's goal (latched "
                       "for a control that restarts), start the episode, wait for the sim's result, and write "
                       "result.json and trajectory.png into --out (the sim writes trajectory.csv and scene.yaml "
                       "into its own --out: share that folder). Exit 0 when the goal was reached without "
                       "collision, 1 otherwise.")
    m.add_argument("--scene", required=True, metavar="FILE", help="the scene the sim flies (its goal is published)")
    m.add_argument("--out", required=True, metavar="DIR", help="output folder (the sim's --out)")
    m.add_argument("--timeout", type=positive, default=600.0, help="seconds for the episode to end, after the start")
    m.add_argument("--wait", type=positive, default=120.0, help="seconds to wait for the services' tokens")
    m.add_argument("--services", default="sim_bridge,perception,control,vehicle_io",
                   help="comma-separated services whose tokens must be up before the start")
    m.add_argument("--record", metavar="FILE.mcap", help="record the flight, from the start to the result "
                   "(docs/recording.md)")
    config_arguments(m)
    return {"health": _health, "mission": _mission}
