"""What every `skyservo` command and every measurement tool shares on its command line: the parser with
its help formatter, number types, and the two errors a person can fix (exit 2) or that are the
world's (exit 1).
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
DEFAULT_SCENE = SCENES / "default.yaml"
SCENE_HELP = "scene file (.yaml, .yml or .json)"
SECURE_HELP = ("fly with the credentials of `skyservo secrets init DIR`: a tls/ router with mutual TLS, "
               "passwords and its access control, every process with its own role (zenoh.secrets)")
RECORD_HELP = "record every topic of the vehicle into this .mcap file (docs/recording.md)"
VEHICLE_HELP = ("sim: setpoints to the sim over Zenoh; mavlink: vehicle_io flies the sim's PX4 endpoint over "
                "MAVLink (real time)")


class UsageError(Exception):
    """A bad option value: one line on stderr, exit 2."""


class StartupFailed(Exception):
    """Something the command needs did not come up (the stack, a router): one line on stderr, exit 1."""


class HelpFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default (or says it is required)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.help is argparse.SUPPRESS or "%(default)" in text or not action.option_strings:
            return text
        if action.required:
            return f"{text} (required)"
        if action.default is None or action.default is False or action.default == [] \
                or action.default is argparse.SUPPRESS:
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """The parser of `skyservo` and all its subcommands: the help formatter above, and a usage error
    on one line (argparse prints the whole usage block first)."""

    def __init__(self, *a, **kw):
        kw.setdefault("formatter_class", HelpFormatter)
        super().__init__(*a, **kw)

    def error(self, message):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def finite(text: str) -> float:
    """argparse type: a finite float (float() accepts 'nan' and 'inf')."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def positive(text: str) -> float:
    """argparse type: a finite float > 0."""
    v = finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {text!r}")
    return v




CPUS_HELP = ("cores the vehicle-side processes (router, perception, control, vehicle_io) may use, as on a slower "
             "companion computer: N pins them to N cores, a fraction (0.5) adds a cgroup CPU quota; the sim keeps "
             "every core (scheduling.cpus; 0: all)")


def check_cpus(cpus: float) -> float:
    """--cpus, checked against the cores this process may use (the services would refuse it later)."""
    have = len(os.sched_getaffinity(0))
    if not 0 <= cpus <= have:
        raise UsageError(f"--cpus {cpus:g}: expected 0 (every core) up to the {have} cores here")
    return cpus


def out_dir(path: str) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out {path}: cannot create it ({e.strerror or e})") from None
    return out



def _terminate(*_):
    raise SystemExit(143)  # unwinds through the Stack context manager, which stops every child


def reported(prog: str, run: Callable[[], int]) -> int:
    """run()'s exit code, with the errors a person can fix as one line `PROG: what is wrong` on stderr
    and exit 2 (an option, a config file or value, a scene file, a recording), the world's failures
    exit 1 (no router, a stack that did not come up), Ctrl-C 130, SIGTERM 143. Any other exception
    is a bug and keeps its traceback."""
    from common import config
    from common.bus import RouterUnreachable
    from deploy.recording import RecordingError
    from sim_bridge.scene import SceneError
    signal.signal(signal.SIGTERM, _terminate)
    # a shell starts background jobs with SIGINT ignored, and Python keeps it so: Ctrl-C must stop us anyway
    signal.signal(signal.SIGINT, signal.default_int_handler)

    def fail(what, code: int) -> int:
        print(f"{prog}: {' '.join(str(what).split())}", file=sys.stderr, flush=True)
        return code
    try:
        return run()
    except config.ConfigError as e:
        for line in e.lines:  # one line per bad setting
            fail(f"bad config: {line}", 2)
        return 2
    except (SceneError, UsageError, RecordingError) as e:
        return fail(e, 2)
    except (RouterUnreachable, StartupFailed) as e:
        return fail(e, 1)
    except KeyboardInterrupt:
        return fail("interrupted", 130)
