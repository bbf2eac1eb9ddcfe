"""pybullet without its build banner: `from sim_bridge.pybullet_quiet import p`.

pybullet's C module prints "pybullet build time: ..." when it is imported (to stderr in the
pinned wheel, stdout in others), which lands in the middle of a service's log or a command's
output. The import runs here with fds 1 and 2 pointed at /dev/null; C stdio is flushed before
they come back (a pipe or a log file is block-buffered and would print the banner later). An
import error is still raised as usual."""
from __future__ import annotations

import ctypes
import os
import sys


def _quiet_import():
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in saved:
            os.dup2(devnull, fd)
        import pybullet
        try:
            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError):
            pass
    finally:
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
    return pybullet


p = _quiet_import()

__all__ = ["p"]
