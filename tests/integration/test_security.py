"""Secure by default, with a real router, real TLS and the generated access control:
who cannot connect, what a connected but unprivileged identity cannot do, and that every role's
own traffic still passes."""
import json
import logging
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh

from common import keys
from common.bus import open_session
from deploy.security.attack import attack
from deploy.security.secrets import init
from deploy.stack.launcher import Stack, free_port
from deploy.stack.mission import traffic
from sim_bridge.scene import load_scene
from tests.helpers import stack_config

ROOT = Path(__file__).resolve().parents[2]
HEAD_ON = ROOT / "scenes" / "head_on.yaml"


@pytest.fixture
def router(tmp_path):
    """A secure router on a free loopback port, its secrets, and a second CA's secrets."""
    cfg = stack_config("lockstep")
    good = tmp_path / "good"
    init(good, vehicles=[cfg["vehicle"]])
    init(tmp_path / "other", vehicles=[cfg["vehicle"]])
    endpoint = f"tls/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "deploy.stack.router", "--config", str(good / "router.json5"),
                             "--listen", endpoint], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    assert "listening on" in proc.stdout.readline()
    yield {"dir": good, "other": tmp_path / "other", "endpoint": endpoint, "vehicle": cfg["vehicle"]}
    proc.terminate()
    proc.wait(10)


def conf(path: Path, endpoint: str, edit=None) -> zenoh.Config:
    c = json.loads("\n".join(ln for ln in path.read_text().splitlines() if not ln.startswith("//")))
    c["connect"]["endpoints"] = [endpoint]
    c["connect"]["timeout_ms"] = 1500
    if edit:
        edit(c)
    return zenoh.Config.from_json5(json.dumps(c))


def refused(c: zenoh.Config) -> bool:
    try:
        zenoh.open(c).close()
        return False
    except zenoh.ZError:
        return True


def test_who_cannot_connect(router):
    d, ep = router["dir"], router["endpoint"]
    assert not refused(conf(d / "control.json5", ep))  # the genuine identity opens

    def no_credentials(c):
        tls = c["transport"]["link"]["tls"]
        del tls["connect_private_key"], tls["connect_certificate"], c["transport"]["auth"]

    def wrong_password(c):
        c["transport"]["auth"]["usrpwd"]["password"] += "x"

    def no_password(c):
        del c["transport"]["auth"]

    def other_ca_cert(c):  # a certificate and key from another CA, with the genuine password
        tls = c["transport"]["link"]["tls"]
        tls["connect_private_key"] = str(router["other"] / "control.key")
        tls["connect_certificate"] = str(router["other"] / "control.crt")

    for edit in (no_credentials, wrong_password, no_password, other_ca_cert):
        assert refused(conf(d / "control.json5", ep, edit)), edit.__name__
    plain = zenoh.Config()
    plain.insert_json5("mode", '"client"')
    plain.insert_json5("connect/endpoints", json.dumps([ep.replace("tls/", "tcp/")]))
    plain.insert_json5("connect/timeout_ms", "1500")
    assert refused(plain), "a plain tcp/ client got into a tls/ router"


def test_a_certificate_with_another_identitys_password_is_allowed_nothing(router):
    """The camera's certificate with control's user name and password opens a session, but matches no
    subject (the rules need both), so not even control's own rights apply."""
    d, ep, v = router["dir"], router["endpoint"], router["vehicle"]
    pw = json.loads("\n".join(ln for ln in (d / "control.json5").read_text().splitlines()
                              if not ln.startswith("//")))["transport"]["auth"]["usrpwd"]

    def mixed(c):
        c["transport"]["auth"]["usrpwd"] = pw

    got = []
    with zenoh.open(conf(d / "vehicle_io.json5", ep)) as vio, zenoh.open(conf(d / "camera.json5", ep, mixed)) as bad, \
            zenoh.open(conf(d / "control.json5", ep)) as ctl:
        sub = vio.declare_subscriber(keys.key(v, "command"), lambda s: got.append(s.payload.to_bytes()))
        pubs = [s.declare_publisher(keys.key(v, "command")) for s in (bad, ctl)]
        threading.Event().wait(0.5)
        for p, tag in zip(pubs, (b"bad", b"ctl"), strict=True):
            for _ in range(20):
                p.put(tag)
        threading.Event().wait(0.5)
        del sub
    assert got.count(b"ctl") == 20 and got.count(b"bad") == 0


def test_the_router_refuses_an_open_listener_without_security(tmp_path):
    port = free_port()
    bare = subprocess.run([sys.executable, "-m", "deploy.stack.router", "--listen", f"tcp/0.0.0.0:{port}"], cwd=ROOT,
                          capture_output=True, text=True, timeout=30)
    assert bare.returncode == 2 and "refusing" in bare.stderr and "not tls/" in bare.stderr
    assert "no default-deny access control" in bare.stderr
    insecure = subprocess.Popen([sys.executable, "-m", "deploy.stack.router", "--listen", f"tcp/0.0.0.0:{port}",
                                 "--insecure"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert "listening on" in insecure.stdout.readline()
    finally:
        insecure.terminate()
        _, err = insecure.communicate(timeout=10)
    assert "WARNING: INSECURE" in err


def test_unprivileged_identities_inject_nothing_into_a_secure_flight_the_recorder_records(tmp_path):
    """Two lockstep flights of head_on under the generated ACL. In the first, `skyservo record`'s
    recorder role writes every camera frame and command into its file. In the second, the camera
    identity and the recorder identity each send 1000 commands, 1000 setpoints, 100 goals and 100
    engage requests: none reaches a service, the flight flies the first one's trajectory, and every
    role's own messages all arrive."""
    from deploy.recording.reading import summary
    from deploy.recording.recorder import Recorder
    # the access control, not the airframe: head_on's oracle flight takes 44 s on the level point, 81
    # on the rigid airframe, and this test flies it twice
    cfg = stack_config("lockstep", vehicle_model="kinematic")
    cfg["sim"]["lockstep_timeout_s"] = 30.0  # a missed setpoint would hover a frame and change the path
    init(tmp_path / "secrets", vehicles=[cfg["vehicle"]])
    cfg["zenoh"]["secrets"] = str(tmp_path / "secrets")
    scene = load_scene(HEAD_ON)
    with Stack(cfg, HEAD_ON, tmp_path / "a") as stack:
        def as_role(role):
            return dict(cfg, zenoh=dict(cfg["zenoh"], router=stack.endpoint,
                                        config_file=str(tmp_path / "secrets" / f"{role}.json5")))
        with Recorder(as_role("recorder"), tmp_path / "f.mcap") as rec:
            first = stack.fly(scene, on_done_timeout_s=240)
        before = stack.stats()
        assert traffic(before, stack.sent) == {"injected": [], "lost": []}
        stack.reset(HEAD_ON, "b")
        # their own sessions: a session hears its own puts, the router aside
        rogues = {role: open_session(as_role(role)) for role in ("camera", "recorder")}
        sent: dict = {}
        threads = [threading.Thread(target=lambda r=r: sent.update({r: attack(rogues[r], cfg["vehicle"],
                                                                               rate_hz=100.0)})) for r in rogues]
        for t in threads:
            t.start()
        second = stack.fly(scene, on_done_timeout_s=240)
        for t in threads:
            t.join(60)
        after = stack.stats()
        operator_sent = dict(stack.sent)
        for session in rogues.values():
            session.close()
    frames = before["perception"]["counters"]["received.image"]
    s = summary(tmp_path / "f.mcap")
    assert s["channels"]["sensors/camera/image"]["messages"] == frames > 100
    assert s["channels"]["control/command"]["messages"] == frames
    assert s["result"]["success"] and rec.counts["scene_unavailable"] >= 1  # a reader may not ask the sim
    every = {"command": 1000, "setpoint": 1000, "goal": 100, "vehicle_request": 100}
    assert sent == {"camera": every, "recorder": every}
    assert first["success"] and second["success"], (first, second)
    assert traffic(after, operator_sent) == {"injected": [], "lost": []}
    assert after["vehicle_io"]["counters"].get("received.vehicle_request", 0) == 0
    assert after["control"]["counters"]["received.goal"] == operator_sent["goal"] > 0
    a, b = ((d / "trajectory.csv").read_text().splitlines() for d in (tmp_path / "a", tmp_path / "a" / "b"))
    first_diff = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), None)
    assert first_diff is None and len(a) == len(b), f"the attacked flight differs from line {first_diff}"


def test_a_service_cannot_declare_what_its_role_may_not(router):
    """The Bus checks the topic table before the router would: a stray use, or a subscription expecting
    another type than the topic carries, fails loudly at start-up."""
    from common import config
    from common.bus import Bus
    from common.log import Counters
    from common.messages import Image
    cfg = config.load(env={"ZENOH_CONFIG": str(router["dir"] / "perception.json5"), "SKYSERVO_ROUTER":
                           router["endpoint"], "SKYSERVO_VEHICLE": router["vehicle"]})
    bus = Bus(cfg, "perception", Counters(logging.getLogger("test")))
    try:
        bus.stream("mask")  # its own
        for make in (lambda: bus.command("command"), lambda: bus.stream("image"), lambda: bus.serve("goal", print),
                     lambda: bus.ask("goal", 0.1)):
            with pytest.raises(PermissionError, match="common/topics.py TOPICS"):
                make()
        with pytest.raises(TypeError, match="odometry carries Odometry, not Image"):
            bus.latest("odometry", Image)  # its own right, another topic's type
    finally:
        bus.close()
