"""Every service turns a start-up failure into one line on stderr and a non-zero exit, quickly: a
process that half-started and hung would look alive to its supervisor and never be restarted."""
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deploy.stack.launcher import Stack, free_port
from tests.helpers import stack_config

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    with Stack(stack_config("realtime"), ROOT / "scenes" / "empty.yaml", tmp_path_factory.mktemp("r"),
               services=()) as stack:
        yield stack.endpoint


def _run(module: str, args: list[str], router: str, timeout_s: float = 30.0):
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", module, "--router", router, *args], cwd=ROOT, capture_output=True,
                       text=True, timeout=timeout_s)
    return p, time.monotonic() - t0


@pytest.mark.parametrize("module,args,expect", [
    ("sim_bridge", ["--scene", "scenes/no_such_scene.yaml"], "no_such_scene.yaml"),
    ("sim_bridge", ["--scene", "README.md"], "README.md"),
    ("services.perception", ["--set", "perception.mask_backend=foo"], "foo"),
    ("services.perception", ["--set", "perception.model_path=/nonexistent/x.pt", "--set",
                             "perception.inference=torch"], "/nonexistent/x.pt"),
    ("services.control", ["--set", "control.policy.no_such_key=1"], "no_such_key"),
    ("services.vehicle_io", ["--set", "vehicle_io.backend=warp"], "warp"),
    ("services.control", ["--set", "nodot"], "nodot"),
    ("services.control", ["--set", "foo.bar=1"], "foo"),
])
def test_a_bad_setting_or_file_exits_with_one_line(module, args, expect, router):
    p, took = _run(module, args, router)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode != 0
    assert "Traceback" not in p.stderr, p.stderr
    assert expect in lines[-1], lines
    assert sum("cannot start" in ln or "bad config" in ln for ln in lines) == 1, lines
    assert took < 25.0  # generous: perception imports OpenCV and ONNX Runtime first


def test_a_service_without_a_router_exits_with_one_line():
    ep = f"tcp/127.0.0.1:{free_port()}"
    p, took = _run("services.control", [], ep)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    assert lines == [lines[-1]] and f"no Zenoh router at {ep}" in lines[-1]
    assert took < 15.0  # the connect timeout is 2 s


def test_a_stack_with_a_bad_scene_fails_fast_and_says_why(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\n")
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="sim_bridge exited") as e:
        Stack(stack_config("lockstep"), bad, tmp_path / "out").start()
    assert time.monotonic() - t0 < 30.0  # was: 67 s and 'missing tokens'
    assert "origin" in str(e.value) or "required" in str(e.value)


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("module", ["services.control", "services.vehicle_io", "services.perception"])
def test_a_running_service_stops_on_a_signal(module, sig, router):
    import signal
    p = subprocess.Popen([sys.executable, "-m", module, "--router", router], cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0
        err = ""
        while " up (" not in err and time.monotonic() < deadline:
            err += p.stderr.readline()
        assert " up (" in err, err
        t0 = time.monotonic()
        p.send_signal(getattr(signal, sig))
        assert p.wait(timeout=10) == 0
        assert time.monotonic() - t0 < 5.0
    finally:
        p.kill()
