"""`skyservo health` asks the service itself: perception that answers but turns its newest input into
no frame (here: camera frames of another size than the config's, each one rejected) is unhealthy once
that input has waited the stall time (here --stall-s 2 instead of 15), though its liveliness token and
its stats queryable are up."""
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from common import keys
from common.messages import Header, Image, encode
from deploy.stack.launcher import Stack
from tests.helpers import stack_config

ROOT = Path(__file__).resolve().parents[2]


def health(*argv):
    return subprocess.run([sys.executable, "-m", "deploy.cli", "health", *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)


def test_an_input_that_never_becomes_a_frame_is_unhealthy(tmp_path):
    cfg = stack_config("realtime", mask="learned")  # no simulator: the learned mask needs none
    with Stack(cfg, ROOT / "scenes" / "head_on.yaml", tmp_path, services=("perception",), restart=None) as stack:
        where = ["perception", "--router", stack.endpoint, "--vehicle-id", cfg["vehicle"]]
        r = health(*where)
        assert r.returncode == 0 and "answering" in r.stdout, (r.stdout, r.stderr)
        wrong = Image(header=Header(cfg["vehicle"], 1, time.time_ns(), "camera"), data=np.zeros((8, 8, 3), np.uint8))
        stack.session.put(keys.key(cfg["vehicle"], "image"), encode(wrong))
        time.sleep(3.0)
        r = health(*where, "--stall-s", "2")
        assert r.returncode == 1 and "stalled" in r.stderr and "waited" in r.stderr, (r.stdout, r.stderr)
