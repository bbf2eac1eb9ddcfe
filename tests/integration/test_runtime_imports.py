"""Each runtime service starts with only its own dependencies: run under a meta-path blocker,
importing a package of another process (torch, the simulator, the tools...) raises, so a stray
import anywhere on the start-up path fails here. Attempts that the importer catches are reported
on stderr as well and fail the test too. Each service must get as far as its "up (" line against
a real router, and stop on SIGTERM."""
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deploy.stack.launcher import Stack
from tests.helpers import stack_config

ROOT = Path(__file__).resolve().parents[2]

BOOT = """
import importlib.abc, runpy, sys
BLOCKED = tuple(sys.argv[1].split(","))
MODULE = sys.argv[2]
def blocked(name):
    return any(name == b or name.startswith(b + ".") for b in BLOCKED)
class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if blocked(name):
            print(f"BLOCKED IMPORT {name}", file=sys.stderr, flush=True)
            raise ModuleNotFoundError(f"{MODULE} must not import {name}", name=name)
sys.meta_path.insert(0, Refuse())
sys.argv = [MODULE, *sys.argv[3:]]
runpy.run_module(MODULE, run_name="__main__", alter_sys=True)
"""

TOOLS = ["torch", "pybullet", "matplotlib", "tqdm", "sim_bridge", "deploy"]
LEARNED = ["--set", "perception.mask_backend=learned"]
CASES = {  # id: (module, forbidden, arguments)
    "perception": ("services.perception", TOOLS, [*LEARNED, "--set", "perception.inference=onnx"]),
    # the torch runtime may load torch (which tries tqdm for torch.hub), never the simulator or the tools
    "perception-torch": ("services.perception", ["pybullet", "matplotlib", "sim_bridge", "deploy"],
                         [*LEARNED, "--set", "perception.inference=torch"]),
    "control": ("services.control", [*TOOLS, "cv2", "onnxruntime"], []),
    "vehicle_io": ("services.vehicle_io", [*TOOLS, "cv2", "onnxruntime"], []),
}


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    with Stack(stack_config("realtime"), ROOT / "scenes" / "empty.yaml", tmp_path_factory.mktemp("r"),
               services=()) as stack:
        yield stack.endpoint


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_runtime_service_starts_without_the_packages_of_other_processes(case, router):
    module, forbidden, args = CASES[case]
    cmd = [sys.executable, "-c", BOOT, ",".join(forbidden), module, "--router", router, *args]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    err = ""
    try:
        deadline = time.monotonic() + 60.0
        while " up (" not in err and time.monotonic() < deadline:
            line = p.stderr.readline()
            if not line and p.poll() is not None:
                break
            err += line
        assert " up (" in err, err
        p.send_signal(signal.SIGTERM)
        err += p.stderr.read()
        assert p.wait(timeout=10) == 0, err
    finally:
        p.kill()
        p.wait()
    assert "BLOCKED IMPORT" not in err, err
    if module == "services.perception":
        runtime = args[-1].split("=")[1]
        assert "learned mask from" in err and f" on {runtime} (input" in err, err


def test_the_blocker_catches_a_forbidden_import():
    """The yardstick: perception needs OpenCV, so with cv2 forbidden it cannot even print its help."""
    p = subprocess.run([sys.executable, "-c", BOOT, "cv2", "services.perception", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode != 0 and "BLOCKED IMPORT cv2" in p.stderr, p.stderr
