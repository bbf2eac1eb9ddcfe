"""`skyservo`: the one entry point; each command group lives in its own module beside this one.

Errors a person can fix print one line on stderr, `skyservo CMD: what is wrong`, naming the file,
option or setting: exit 2 for usage errors (an option, a config file or value, a scene file), 1 for
a failure at run time (no router, a stack that did not come up, a goal control did not take).
Any other exception is a bug and keeps its traceback.
"""
from __future__ import annotations

import argparse
import sys

from common import config
from deploy.args import Parser, reported
from deploy.cli import bench, flight, mission, recording, router, settings

NO_CONFIG = frozenset({"scenes", "saliency", "router", "secrets", "latency", "config"})  # read their own, or none


def commands_and_parser() -> tuple[argparse.ArgumentParser, dict]:
    """The parser and, by command name, the function that runs it: f(args, cfg) -> exit code."""
    ap = Parser(prog="skyservo", description="Monocular obstacle avoidance among high-rises (flow-synthesis visual "
                "servoing) over Zenoh.", epilog="Errors print one line on stderr: exit 2 for a bad option, config "
                "or scene file, 1 for a failure at run time.")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    commands = {}
    for group in (flight, router, bench):
        commands.update(group.add_parsers(sub))
    from deploy.cli import saliency, scenes
    scenes.add_parser(sub)
    saliency.add_parser(sub)
    commands["scenes"] = lambda args, _cfg: scenes.run(args)
    commands["saliency"] = lambda args, _cfg: saliency.run(args)
    commands.update(mission.add_parsers(sub))
    commands.update(recording.add_parsers(sub))
    commands.update(settings.add_parsers(sub))
    return ap, commands


def build_parser() -> argparse.ArgumentParser:
    return commands_and_parser()[0]


def main(argv=None) -> int:
    ap, commands = commands_and_parser()
    args = ap.parse_args(argv)
    return reported(f"skyservo {args.cmd}",
                    lambda: commands[args.cmd](args, None if args.cmd in NO_CONFIG else config.from_args(args)))


if __name__ == "__main__":
    sys.exit(main())
